"""velmap.read_cube, velmap.map and velmap.fit on the small mock with known truth, and the
DAP reading conventions on their products."""

import os
import signal
import time

import numpy as np
import pytest
from astropy.io import fits

import velmap


def test_read_cube(cube, small_mock):
    assert (cube.nx, cube.ny) == (21, 21)
    assert cube.flux.shape == (21, 21, cube.nwave) and cube.flux.dtype == np.float32
    assert np.all(np.diff(cube.wave) > 0)
    assert cube.redshift == pytest.approx(0.0282)
    f, i, g = cube.spectrum(10, 10)
    np.testing.assert_array_equal(f, cube.flux[10, 10])
    # The spatial WCS is the file's: the same sky position for a pixel as astropy's own.
    from astropy.wcs import WCS

    with fits.open(small_mock / "cube.fits") as h:
        ref = WCS(h["FLUX"].header).celestial
    np.testing.assert_allclose(cube.wcs.pixel_to_world_values(3, 7), ref.pixel_to_world_values(3, 7))
    with pytest.raises(IndexError):
        cube.spectrum(21, 0)
    with pytest.raises(OSError, match="no-such-cube.fits"):
        velmap.read_cube(small_mock / "no-such-cube.fits")


def test_map_recovers_the_truth(local_map, truth):
    vel = local_map.velocity
    rx, ry = local_map.reference
    assert vel.shape == truth.shape and vel[ry, rx] == 0.0
    good = local_map.mask == 0
    assert good.sum() > 150
    err = vel[good] - (truth[good] - truth[ry, rx])
    assert np.sqrt(np.mean(err**2)) < 15.0, np.sqrt(np.mean(err**2))
    assert np.all(np.isnan(vel[~good]))


def test_maps_read_the_dap_way(local_map, tmp_path):
    """As a DAP user reads a MAPS file: extensions by name, bits by name from the header."""
    files = local_map.write(tmp_path / "m")
    assert any(f.endswith("maps.fits") for f in files)
    with fits.open(tmp_path / "m" / "maps.fits") as hdu:
        vel = hdu["STELLAR_VEL"].data
        ivar = hdu["STELLAR_VEL_IVAR"].data
        mask = hdu["STELLAR_VEL_MASK"].data
        snr = hdu["SPX_SNR"].data
        binid = hdu["BINID"].data
        assert hdu["STELLAR_VEL"].header["HDUCLASS"] == "SDSS"
        assert hdu["STELLAR_VEL"].header["ERRDATA"] == "STELLAR_VEL_IVAR"
        mh = hdu["STELLAR_VEL_MASK"].header
        assert mh["MASKNAME"] == "MANGA_DAPPIXMASK"
        bits = {mh[k]: int(k[3:]) for k in mh if k.startswith("BIT") and k[3:].isdigit()}
        # The DAP's own numbers for the DAP's names.
        assert {k: bits[k] for k in ("NOCOV", "NOVALUE", "FITFAILED", "NEARBOUND", "DONOTUSE")} == {
            "NOCOV": 0, "NOVALUE": 4, "FITFAILED": 7, "NEARBOUND": 8, "DONOTUSE": 30}
        donotuse = (mask & (1 << bits["DONOTUSE"])) != 0
        assert np.array_equal(donotuse, mask != 0)
        assert np.all(np.isfinite(vel[~donotuse])) and np.all(ivar[donotuse] == 0)
        nocov = (mask & (1 << bits["NOCOV"])) != 0
        assert nocov.sum() > 0 and np.all(binid[nocov] == -1)
        used = binid >= 0
        assert len(np.unique(binid[used])) == used.sum()
        assert np.all(np.isfinite(snr[used]))
        # Sky coordinates: arcsec offsets from the reference, +x east.
        sky = hdu["SPX_SKYCOO"].data
        rx, ry = hdu[0].header["REFX"], hdu[0].header["REFY"]
        assert sky.shape == (2, 21, 21) and sky[0, ry, rx] == 0.0
        assert sky[0, ry, rx + 1] == pytest.approx(-0.5) and sky[1, ry + 1, rx] == pytest.approx(0.5)
        r = hdu["SPX_ELLCOO"].data[0]
        assert r[ry, rx] == 0.0 and np.all(r >= np.hypot(sky[0], sky[1]) - 1e-9)
        # The velocity products carry REFCZ, and the DRP-style primary keywords of the input.
        assert hdu[0].header["REFCZ"] == pytest.approx(0.0282 * 299792.458, rel=1e-6)
        assert hdu[0].header["OBJECT"].startswith("MOCK")
        with fits.open(hdu[0].header["INFILE"]) as cube_file:
            drp = cube_file[0].header
        for key in ("PLATEIFU", "Z", "AIRORVAC", "CREATOR"):  # the cube's primary cards, copied
            assert hdu[0].header[key] == drp[key], key


def test_to_hdulist_equals_the_written_file(local_map, tmp_path):
    local_map.write(tmp_path / "w")
    with fits.open(tmp_path / "w" / "maps.fits") as f:
        mem = local_map.to_hdulist()
        assert [h.name for h in f] == [h.name for h in mem]
        np.testing.assert_array_equal(f["STELLAR_VEL"].data, mem["STELLAR_VEL"].data)
    with pytest.raises(OSError, match="exist"):
        local_map.write(tmp_path / "w")
    local_map.write(tmp_path / "w", force=True)


def test_map_progress_and_ctrl_c(cube):
    seen = []
    velmap.map(cube, threads=1, progress=lambda s, d, t: seen.append((s, d, t)))
    stages = {s for s, _, _ in seen}
    assert {"pairs", "precision limit"} <= stages
    # Every stage is reported complete, even one that ended between two polls.
    for stage in stages:
        last = [x for x in seen if x[0] == stage][-1]
        assert last[1] == last[2], last
    assert [x for x in seen if x[0] == "pairs"][-1][2] > 0

    # A real SIGINT at the first progress report (during the map's first stage): the call
    # raises KeyboardInterrupt once the work has stopped, and it stops at the next checkpoint,
    # well before the map would end (every stage of the map checks for a stop).
    t0 = time.monotonic()
    velmap.map(cube, threads=1)
    full = time.monotonic() - t0
    reports = []

    def interrupt(stage, done, total):
        reports.append((stage, done, total))
        if len(reports) == 1:
            os.kill(os.getpid(), signal.SIGINT)

    t0 = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        velmap.map(cube, threads=1, progress=interrupt)
    stopped = time.monotonic() - t0
    assert len(reports) == 1, reports  # no report after the interrupt
    assert stopped < 0.6 * full, (stopped, full, reports)
    # And the library is usable afterwards.
    assert velmap.map(cube, threads=1, technique="center").velocity.shape == (21, 21)


def test_fit_recovers_the_truth(fit_result, local_map, truth):
    mean, sd = fit_result.mean, fit_result.sd
    rx, ry = local_map.reference
    good = fit_result.mask == 0
    assert good.sum() > 150
    z = (mean[good] - (truth[good] - truth[ry, rx]))
    assert np.sqrt(np.mean(z**2)) < 15.0
    # Calibrated uncertainties: most spaxels' truth inside the 95% interval.
    lo, hi = fit_result.q025[good], fit_result.q975[good]
    t = (truth - truth[ry, rx])[good]
    assert np.mean((t >= lo) & (t <= hi)) > 0.85
    assert fit_result.wcs is not None
    assert fit_result.to_hdulist()[0].header["REFCZ"] == pytest.approx(0.0282 * 299792.458, rel=1e-6)


def test_fit_from_a_cube_equals_fit_from_its_map(cube, fit_result):
    from conftest import FIT_OPTS

    direct = velmap.fit(cube, threads=2, **FIT_OPTS)
    np.testing.assert_array_equal(direct.mean, fit_result.mean)


def test_draws_and_sample_stats(fit_result):
    d = fit_result.draws
    assert d.shape[:2] == (4, 300) and d.shape[2] == len(fit_result.node_xy)
    h = fit_result.draws_hdulist()
    t = h["SAMPLE_STATS"].data
    assert set(t.columns.names) >= {"CHAIN", "DRAW", "diverging", "energy", "tree_depth",
                                     "step_size", "n_steps", "lp"}
    assert len(t) == 4 * 300
    assert np.all((t["tree_depth"] >= 1) & (t["tree_depth"] <= 10))
    assert np.all(t["n_steps"] >= 1) and set(np.unique(t["diverging"])) <= {0.0, 1.0}
    # A NUTS tree of depth d has between d and 2^(d+1) - 1 leapfrog steps.
    assert np.all((t["n_steps"] >= t["tree_depth"]) & (t["n_steps"] < 2.0 ** (t["tree_depth"] + 1)))
    # The adapted step size of each chain, jittered per draw by at most ±10% (nuts-rs).
    for c in range(4):
        st = t["step_size"][t["CHAIN"] == c]
        assert np.all(st > 0) and st.max() / st.min() <= 1.1 / 0.9 + 1e-9
    assert h[0].header["REFCZ"] > 0


def test_edges_are_the_observed_data(fit_result):
    e = fit_result.edges
    s = fit_result.summary
    assert len(e["dv_kms"]) == s["graph"]["n_edges"]
    u = e["usable"]
    assert u.sum() > 0 and np.all(np.isfinite(e["dv_kms"][u])) and np.all(e["sigma_kms"][u] > 0)
    assert {"spaxel-anchor", "anchor-centre"} <= set(e["kind"])
