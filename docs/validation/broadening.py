"""Relative broadening of a local map against a mock's truth (docs/method.md, "Relative
broadening (Tonry & Davis)").

    python3 docs/validation/broadening.py MOCKDIR MAPDIR [--json OUT.json]

MOCKDIR holds the mock's truth.fits (TRUE_SIGMA, km/s), MAPDIR the `velmap map` output
(maps.fits: STELLAR_SIGMA2_REL, its _IVAR and _MASK, SPX_SNR). For the spaxels with a good
mask, per S/N bin: the slope of measured sigma^2 - sigma_ref^2 against the true
TRUE_SIGMA^2 - TRUE_SIGMA_ref^2 (least squares with an intercept), the median offset, the
scatter (1.4826 x the median absolute deviation of measured - true, km^2/s^2) and the median
of the reported errors. Needs numpy and astropy.
"""

import argparse
import json

import numpy as np
from astropy.io import fits

SNR_EDGES = [0, 5, 10, 20, 40, np.inf]


def stats(meas, true, err):
    n = meas.size
    if n < 3:
        return {"n": int(n)}
    slope, icpt = np.polyfit(true, meas, 1)
    res = meas - true
    return {
        "n": int(n),
        "slope": float(slope),
        "intercept_kms2": float(icpt),
        "median_offset_kms2": float(np.median(res)),
        "scatter_kms2": float(1.4826 * np.median(np.abs(res - np.median(res)))),
        "median_error_kms2": float(np.median(err)),
        "true_range_kms2": [float(true.min()), float(true.max())],
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mock")
    ap.add_argument("map")
    ap.add_argument("--json")
    a = ap.parse_args()
    with fits.open(f"{a.mock}/truth.fits") as t:
        sig = t["TRUE_SIGMA"].data.astype(float)
    with fits.open(f"{a.map}/maps.fits") as m:
        s2 = m["STELLAR_SIGMA2_REL"].data
        iv = m["STELLAR_SIGMA2_REL_IVAR"].data
        mask = m["STELLAR_SIGMA2_REL_MASK"].data
        snr = m["SPX_SNR"].data
        rx, ry = m[0].header["REFX"], m[0].header["REFY"]
    true = sig**2 - sig[ry, rx] ** 2
    good = (mask == 0) & np.isfinite(s2) & (iv > 0)
    good[ry, rx] = False  # 0 by definition
    err = np.where(iv > 0, 1 / np.sqrt(np.where(iv > 0, iv, 1)), np.nan)
    out = {
        "reference_sigma_kms": float(sig[ry, rx]),
        "n_selected": int(np.isfinite(snr).sum()),
        "n_measured": int(good.sum()),
        "all": stats(s2[good], true[good], err[good]),
        "snr_bins": [],
    }
    for lo, hi in zip(SNR_EDGES[:-1], SNR_EDGES[1:]):
        sel = good & (snr >= lo) & (snr < hi)
        out["snr_bins"].append({"snr": [lo, None if hi == np.inf else hi]} | stats(s2[sel], true[sel], err[sel]))
    text = json.dumps(out, indent=1)
    print(text)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
