#!/usr/bin/env python3
"""Peer comparison: pPXF set up like the MaNGA DAP on the spaxels of a velmap mock cube.

Not part of CI (it needs pPXF and the sdss-mangadap wheel from PyPI). Set-up:

    python3 -m venv /work/venv-peers
    /work/venv-peers/bin/pip install sdss-mangadap        # for MILESHC (pins ppxf 8.1)
    /work/venv-peers/bin/pip install -U 'ppxf>=9'         # pPXF 9.x (9.5.2 used here)
    velmap simulate --mock realistic-disc --seed 1 --out m
    /work/venv-peers/bin/python benches/peers/ppxf_compare.py m --out m/ppxf.json

The fit follows the DAP's stellar-kinematics module as far as its documented choices go:
- templates: MILESHC (the DAP's key for the hierarchically clustered MILES spectra that ship in
  the sdss-mangadap wheel under data/spectral_templates/miles_cluster, BSD-3; FWHM 2.50 A, air
  wavelengths, mangadap/config/spectral_templates/miles_hc.ini), converted to vacuum (IAU formula,
  Morton 2000) and convolved to the cube's resolution where it is lower than MILES's (sigma_diff
  = sqrt(max(0, FWHM_cube^2 - 2.50^2)) / 2.3548 per wavelength, FWHM_cube = lambda / SPECRES;
  where MaNGA's resolution is higher than MILES's nothing is done, as in the DAP), then
  log-rebinned to the cube's velocity scale;
- additive Legendre polynomial of degree 8, no multiplicative one, 2 moments (V, sigma);
- the fit range is the DAP's MILESHC wave_limit, 3575-7400 A rest;
- emission lines masked (+-750 km/s about each line of velmap's gas list at the galaxy's
  redshift), pixels flagged in the cube's MASK excluded; sky residuals are not masked (the DAP
  does not mask them either);
- noise from IVAR.

Velocities: pPXF's V (ln-lambda convention, fitted to the spectrum de-redshifted by the mock's
1 + z) is turned into the mock's (1 + z)(1 + v/c) convention, v = c (exp(V/c) - 1), and taken
relative to the fit of the reference spaxel (REFX, REFY of truth.fits), like TRUE_VEL.
Output: a JSON file with every fitted spaxel and the rms per S/N bin against TRUE_VEL, and a
markdown table on stdout, with the seconds per spectrum.
"""

import argparse
import glob
import json
import os
import sys
import time

# One BLAS thread: pPXF's small least-squares problems run 20x slower with several (measured
# 4.2 against 0.21 s per spectrum on the shared 2-core machine).
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import numpy as np
from astropy.io import fits

C_KMS = 299792.458
BINS = [(2, 3), (3, 4), (4, 5), (5, 7), (7, 10), (10, 20), (20, np.inf)]
# Vacuum rest wavelengths (A) of the gas lines velmap masks (src/spectrum/lines.rs).
GAS_LINES = [3727.092, 3729.875, 4102.892, 4341.692, 4862.683, 4960.295, 5008.240, 5877.249,
             5891.583, 5897.558, 6302.046, 6365.535, 6549.86, 6564.608, 6585.27, 6718.295,
             6732.674]
MILES_FWHM_AA = 2.50


def air_to_vac(lam_air):
    """IAU air-to-vacuum conversion (Morton 2000), by iteration."""
    lam = np.array(lam_air, dtype=float)
    vac = lam.copy()
    for _ in range(4):
        s2 = (1e4 / vac) ** 2
        n = 1 + 8.34254e-5 + 2.406147e-2 / (130 - s2) + 1.5998e-4 / (38.9 - s2)
        vac = lam * n
    return vac


def mileshc_files():
    import mangadap
    root = os.path.dirname(mangadap.__file__)
    files = sorted(glob.glob(os.path.join(root, "data", "spectral_templates", "miles_cluster", "*.fits")))
    if not files:
        sys.exit("ppxf_compare: the sdss-mangadap package has no MILESHC templates "
                 f"under {root}/data/spectral_templates/miles_cluster")
    return files


def read_template(path):
    with fits.open(path) as h:
        hdr = h[0].header
        flux = np.asarray(h[0].data, dtype=float).ravel()
        crval, cdelt = hdr["CRVAL1"], hdr.get("CDELT1", hdr.get("CD1_1"))
        crpix = hdr.get("CRPIX1", 1.0)
        wave = crval + cdelt * (np.arange(flux.size) + 1 - crpix)
        if hdr.get("CTYPE1", "").upper().startswith("WAVE-LOG") or wave[0] < 10:
            wave = 10 ** wave
    return wave, flux


def prepare_templates(wave_gal_rest, fwhm_gal_rest, velscale):
    """MILESHC in vacuum, matched to the cube's resolution, log-rebinned at velscale."""
    from ppxf import ppxf_util
    temps = []
    lam_range = None
    for f in mileshc_files():
        w_air, fl = read_template(f)
        w = air_to_vac(w_air)
        # Convolve to the cube's resolution where it is lower (linear grid of the template).
        fwhm_cube = np.interp(w, wave_gal_rest, fwhm_gal_rest)
        sig_aa = np.sqrt(np.clip(fwhm_cube**2 - MILES_FWHM_AA**2, 0, None)) / 2.3548
        step = np.median(np.diff(w))
        wl = np.linspace(w[0], w[-1], int(round((w[-1] - w[0]) / step)) + 1)
        fl = np.interp(wl, w, fl)
        sig_pix = np.interp(wl, w, sig_aa) / step
        fl = ppxf_util.varsmooth(np.arange(wl.size), fl, np.maximum(sig_pix, 1e-3))
        lam_range = [wl[0], wl[-1]]
        t, ln_lam_t, _ = ppxf_util.log_rebin(lam_range, fl, velscale=velscale)
        temps.append(t / np.median(t))
    return np.array(temps).T, ln_lam_t, lam_range


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mockdir", help="directory written by velmap simulate (cube.fits, truth.fits, mock.json)")
    ap.add_argument("--out", help="JSON output (default MOCKDIR/ppxf.json)")
    ap.add_argument("--per-bin", type=int, default=150,
                    help="at most this many spaxels per S/N bin, every k-th in index order (default 150; 0 = all)")
    args = ap.parse_args()
    from ppxf.ppxf import ppxf

    cube = fits.open(os.path.join(args.mockdir, "cube.fits"))
    truth = fits.open(os.path.join(args.mockdir, "truth.fits"))
    z = json.load(open(os.path.join(args.mockdir, "mock.json")))["config"]["redshift"]
    flux, ivar, mask = cube["FLUX"].data, cube["IVAR"].data, cube["MASK"].data
    wave = cube["WAVE"].data.astype(float)
    specres = cube["SPECRES"].data.astype(float)
    tv, snr, fp = truth["TRUE_VEL"].data, truth["TRUE_SNR"].data, truth["FOOTPRINT"].data
    refx, refy = truth[0].header["REFX"], truth[0].header["REFY"]
    ln_wave = np.log(wave)
    velscale = C_KMS * np.median(np.diff(ln_wave))
    wave_rest = wave / (1 + z)
    templates, ln_lam_t, lam_range_t = prepare_templates(wave_rest, wave / specres / (1 + z), velscale)

    # Fit range: the DAP's MILESHC limits, 3575-7400 A rest (inside the templates' range less
    # 50 A at each end for the LOSVD).
    lo_fit, hi_fit = max(3575.0, lam_range_t[0] + 50), min(7400.0, lam_range_t[1] - 50)
    sel = (wave_rest > lo_fit) & (wave_rest < hi_fit)
    ln_gal = ln_wave[sel] - np.log(1 + z)
    emis = np.zeros(sel.sum(), bool)
    for lam in GAS_LINES:
        emis |= np.abs(C_KMS * (ln_gal - np.log(lam))) < 750
    # pPXF's vsyst: the offset of the template grid's start from the galaxy's, km/s.
    vsyst = C_KMS * (ln_lam_t[0] - ln_gal[0])

    def fit(x, y):
        f = flux[sel, y, x].astype(float)
        iv = ivar[sel, y, x].astype(float)
        good = (mask[sel, y, x] == 0) & (iv > 0) & ~emis & np.isfinite(f)
        noise = np.where(iv > 0, 1 / np.sqrt(np.where(iv > 0, iv, 1)), 1e10)
        med = np.median(f[good])
        pp = ppxf(templates, f / med, noise / med, velscale, [0.0, 100.0], goodpixels=np.flatnonzero(good),
                  degree=8, mdegree=0, moments=2, vsyst=vsyst, quiet=True)
        v = C_KMS * np.expm1(pp.sol[0] / C_KMS)
        return v, pp.sol[1], pp.error[0] * np.sqrt(pp.chi2)

    vref, sref, _ = fit(refx, refy)
    rows = []
    t0 = time.time()
    nfit = 0
    for lo, hi in BINS:
        idx = [(x, y) for y in range(tv.shape[0]) for x in range(tv.shape[1])
               if fp[y, x] == 1 and lo <= snr[y, x] < hi and (x, y) != (refx, refy)]
        if args.per_bin and len(idx) > args.per_bin:
            k = int(np.ceil(len(idx) / args.per_bin))
            idx = idx[::k]
        for x, y in idx:
            try:
                v, s, e = fit(x, y)
            except Exception as err:  # a failed fit counts as not fitted
                rows.append(dict(x=x, y=y, snr=float(snr[y, x]), v_true=float(tv[y, x]), fit=False, reason=str(err)))
                continue
            nfit += 1
            rows.append(dict(x=x, y=y, snr=float(snr[y, x]), v_true=float(tv[y, x]), fit=True,
                             v_kms=float(v - vref), sigma_kms=float(s), err_kms=float(e)))
    secs = (time.time() - t0) / max(1, len(rows))
    summary = []
    for lo, hi in BINS:
        r = [q for q in rows if lo <= q["snr"] < hi]
        d = np.array([q["v_kms"] - q["v_true"] for q in r if q["fit"]])
        summary.append(dict(bin=[lo, None if np.isinf(hi) else hi], n=len(r), n_fit=int(d.size),
                            rms_kms=float(np.sqrt(np.mean(d**2))) if d.size else None,
                            median_abs_kms=float(np.median(np.abs(d))) if d.size else None,
                            mean_kms=float(np.mean(d)) if d.size else None))
    out = dict(mock=args.mockdir, redshift=z, velscale_kms=velscale, reference=[int(refx), int(refy)],
               reference_fit=dict(v_kms=float(vref), sigma_kms=float(sref)),
               setup="pPXF, MILESHC (vacuum, matched to SPECRES), additive degree 8, 2 moments, emission lines masked +-750 km/s",
               seconds_per_spectrum=secs, bins=summary, spaxels=rows)
    path = args.out or os.path.join(args.mockdir, "ppxf.json")
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1)
    print(f"pPXF on {args.mockdir}: {nfit} of {len(rows)} spaxels fitted, {secs:.3f} s per spectrum")
    print("| S/N bin | spaxels | fitted | rms (km/s) | median abs (km/s) | mean (km/s) |")
    print("|---|---|---|---|---|---|")
    for b in summary:
        lo, hi = b["bin"]
        name = f"[{lo}, {hi})" if hi is not None else f">= {lo}"
        fmt = lambda v: "-" if v is None else f"{v:.1f}"
        print(f"| {name} | {b['n']} | {b['n_fit']} | {fmt(b['rms_kms'])} | {fmt(b['median_abs_kms'])} | {fmt(b['mean_kms'])} |")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
