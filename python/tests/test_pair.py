"""velmap.pair on numpy arrays: known shifts, the CLI's numbers, vectorisation."""

import json
import subprocess
import time

import numpy as np
import pytest

import velmap
from conftest import REPO, velmap_bin

C_KMS = 299792.458
A = REPO / "tests" / "data" / "spaxel-38-38.txt"
B = REPO / "tests" / "data" / "spaxel-38-26.txt"


def real_spectrum(path):
    c = velmap.read_cube(path)
    return c.wave, *c.spectrum(0, 0)


def shifted(wave, flux, ivar, v_kms):
    """The spectrum moved to v_kms more redshift: B(lambda) = A(lambda / (1 + v/c))."""
    src = wave / (1.0 + v_kms / C_KMS)
    fb = np.interp(np.log(src), np.log(wave), flux)
    ib = np.interp(np.log(src), np.log(wave), ivar)
    return fb, ib


def test_known_shifts_are_recovered():
    wave, f, i, g = real_spectrum(A)
    vs = np.array([-300.0, -120.0, 0.0, 45.0, 250.0])
    fb, ib = zip(*(shifted(wave, f, i, v) for v in vs))
    r = velmap.pair(wave, f, i, np.array(fb), np.array(ib), z=0.0282)
    assert r.fit.all()
    assert r.dv_kms.shape == (5,) and r.bin_dv_ab_kms.shape == (5, 4)
    np.testing.assert_allclose(r.dv_kms, vs, atol=3.0)
    assert abs(r.dv_kms[2]) < 1e-3  # identical spectra
    assert r.line_mask_z == 0.0282


def test_same_numbers_as_the_cli():
    wave, fa, ia, ga = real_spectrum(A)
    _, fb, ib, gb = real_spectrum(B)
    r = velmap.pair(wave, fa, ia, fb, ib, good_a=ga, good_b=gb, z=0.0282)
    out = subprocess.run(
        [velmap_bin(), "pair", str(A), str(B), "--z", "0.0282", "--json"],
        check=True, capture_output=True, text=True, timeout=120,
    )
    cli = json.loads(out.stdout)
    assert r.fit[0] == cli["fit"]
    assert r.dv_kms[0] == pytest.approx(cli["dv_kms"], abs=1e-9)
    assert r.sigma_kms[0] == pytest.approx(cli["sigma_kms"], abs=1e-9)
    assert r.n_bins_pass[0] == cli["n_bins_pass"]
    assert [b["pass"] for b in cli["bins"]] == list(r.bin_pass[0].astype(bool))


def test_options_change_the_estimate():
    wave, f, i, _ = real_spectrum(A)
    fb, ib = shifted(wave, f, i, 100.0)
    r2 = velmap.pair(wave, f, i, fb, ib, z=0.0282, n_bins=2)
    assert r2.bin_dv_ab_kms.shape == (1, 2)
    r = velmap.pair(wave, f, i, fb, ib, z=0.0282, search_kms=50.0)
    assert not r.fit[0]  # 100 km/s is outside a 50 km/s search range


def test_vectorised_equals_one_by_one_and_threads_do_not_matter(cube):
    wave = cube.wave
    ref = cube.spectrum(cube.nx // 2, cube.ny // 2)
    inside = cube.good.reshape(-1, cube.nwave).mean(axis=1) > 0.8  # spaxels in the footprint
    flux = cube.flux.reshape(-1, cube.nwave)[inside][::5]
    ivar = cube.ivar.reshape(-1, cube.nwave)[inside][::5]
    good = cube.good.reshape(-1, cube.nwave)[inside][::5]
    many = velmap.pair(wave, ref[0], ref[1], flux, ivar, good_a=ref[2], good_b=good,
                       z=0.0282, threads=2)
    one = velmap.pair(wave, ref[0], ref[1], flux, ivar, good_a=ref[2], good_b=good,
                      z=0.0282, threads=1)
    np.testing.assert_array_equal(many.dv_kms, one.dv_kms)
    for k in (0, len(flux) // 2, len(flux) - 1):
        single = velmap.pair(wave, ref[0], ref[1], flux[k], ivar[k], good_a=ref[2],
                             good_b=good[k], z=0.0282)
        np.testing.assert_array_equal(single.dv_kms, many.dv_kms[k : k + 1])
    assert many.fit.sum() > 0.8 * len(flux)


def test_bad_shapes_are_one_sentence():
    wave, f, i, _ = real_spectrum(A)
    with pytest.raises(ValueError, match="wavelength pixels"):
        velmap.pair(wave, f[:-1], i[:-1], f, i, z=0.0282)
    with pytest.raises(ValueError, match="3 spectra and B 2"):
        velmap.pair(wave, np.tile(f, (3, 1)), np.tile(i, (3, 1)), np.tile(f, (2, 1)),
                    np.tile(i, (2, 1)), z=0.0282)


def test_progress_reports_every_pair():
    wave, f, i, _ = real_spectrum(A)
    fb, ib = zip(*(shifted(wave, f, i, v) for v in np.linspace(-200, 200, 40)))
    seen = []
    velmap.pair(wave, f, i, np.array(fb), np.array(ib), z=0.0282,
                progress=lambda s, d, t: seen.append((s, d, t)))
    assert seen[-1] == ("pairs", 40, 40)
    assert all(d <= t for _, d, t in seen)


def test_interrupt_from_the_callback_stops_quickly():
    # Progress is polled every 0.1 s, so the pairs stage must last many polls: the time from
    # the interrupt (raised at the first poll that sees a pair done) to the return is then
    # compared with the length of that stage in an uninterrupted run (from its first poll).
    wave, f, i, _ = real_spectrum(A)
    n = 2000
    fb = np.tile(f, (n, 1)) * (1 + 0.01 * np.random.default_rng(0).standard_normal((n, f.size)))
    ib = np.tile(i, (n, 1))
    mark = {}

    def stop(stage, done, total):
        if stage == "pairs" and done > 0:
            mark["raised"] = time.monotonic()
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        velmap.pair(wave, f, i, fb, ib, z=0.0282, threads=1, progress=stop)
    latency = time.monotonic() - mark["raised"]

    def watch(stage, done, total):
        if stage == "pairs":
            mark.setdefault("pairs", time.monotonic())

    velmap.pair(wave, f, i, fb, ib, z=0.0282, threads=1, progress=watch)
    pairs_stage = time.monotonic() - mark["pairs"]
    assert pairs_stage > 0.2, pairs_stage
    assert latency < 0.25 * pairs_stage, (latency, pairs_stage)
