#!/usr/bin/env python3
"""The bias A of pPXF and of velmap's global fit on the same spaxels of realistic mocks.

Not part of CI. `velmap validate --mock realistic` reports A, the mean relative error
(v - v_t) / v_t over the fit spaxels at S/N >= 4 with |v_t| >= 20 km/s (src/validate/realistic.rs,
`A_MIN_TRUTH_KMS`), for velmap only; its requirement is |A| <= 3%. This script computes the
same A for pPXF (`ppxf_compare.py`, set up like the MaNGA DAP) and for a `velmap fit CUBE` of
the same cube, over the spaxels pPXF fitted, each against the truth (TRUE_VEL, the
Gauss-Hermite V; or --truth TRUE_VEL_MEAN, the LOSVD mean) re-referenced to its own reference
spaxel, and prints A with its standard error (spaxels taken as independent: a lower bound).

Usage:
  python3 benches/peers/peer_amplitude.py MOCK_DIR:FIT_DIR [...] [--truth TRUE_VEL_MEAN]

MOCK_DIR holds truth.fits and ppxf.json (`ppxf_compare.py MOCK_DIR --out MOCK_DIR/ppxf.json`);
FIT_DIR is `velmap fit MOCK_DIR/cube.fits --out FIT_DIR`. S/N is the one ppxf_compare.py
records per spaxel (the mock's TRUE_SNR). Needs numpy and astropy.
"""

import argparse
import json

import numpy as np
from astropy.io import fits

A_MIN_TRUTH_KMS = 20.0
MIN_SNR = 4.0


def relative_errors(mock, fit_dir, truth_hdu):
    peer = json.load(open(f"{mock}/ppxf.json"))
    truth = fits.open(f"{mock}/truth.fits")[truth_hdu].data.astype(float)
    post = fits.open(f"{fit_dir}/posterior.fits")
    v = post["STELLAR_VEL"].data.astype(float)
    v[post["STELLAR_VEL_MASK"].data > 0] = np.nan
    rx, ry = post[0].header["REFX"], post[0].header["REFY"]
    px, py = peer["reference"]
    t_v, t_p = truth - truth[ry, rx], truth - truth[py, px]
    rel_p, rel_v = [], []
    for q in peer["spaxels"]:
        x, y = q["x"], q["y"]
        if not q["fit"] or q["snr"] < MIN_SNR:
            continue
        if abs(t_p[y, x]) >= A_MIN_TRUTH_KMS:
            rel_p.append((q["v_kms"] - t_p[y, x]) / t_p[y, x])
        if abs(t_v[y, x]) >= A_MIN_TRUTH_KMS and np.isfinite(v[y, x]):
            rel_v.append((v[y, x] - t_v[y, x]) / t_v[y, x])
    return rel_p, rel_v


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pairs", nargs="+", help="MOCK_DIR:FIT_DIR")
    ap.add_argument("--truth", default="TRUE_VEL", choices=["TRUE_VEL", "TRUE_VEL_MEAN"])
    a = ap.parse_args()
    rel_p, rel_v = [], []
    for pair in a.pairs:
        mock, fit_dir = pair.split(":")
        p, v = relative_errors(mock, fit_dir, a.truth)
        rel_p += p
        rel_v += v
    for name, r in (("pPXF", rel_p), ("velmap global", rel_v)):
        r = np.array(r)
        print(f"{name:14s} A = {100 * r.mean():+6.2f}% +- {100 * r.std() / np.sqrt(len(r)):.2f} "
              f"({len(r)} spaxels at S/N >= {MIN_SNR:g}, |v_t| >= {A_MIN_TRUTH_KMS:g} km/s, against {a.truth})")


if __name__ == "__main__":
    main()
