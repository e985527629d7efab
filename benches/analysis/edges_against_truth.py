"""A global fit's edges against a mock's truth, by edge kind and S/N.

Usage: python3 edges_against_truth.py MOCKDIR MAPDIR FITDIR [MOCKDIR MAPDIR FITDIR ...]

For each usable edge of FITDIR/edges.csv (`velmap fit MAPDIR --out FITDIR`), the residual
against the truth, z = (dv − (v_b − v_a)_true) / (s σ̂_e), with s the posterior mean scale and
σ̂_e the local σ, and against the posterior mean; robust sd (1.4826 MAD) and median per edge
kind and band of the lower S/N of the two spaxels ([0,3), [3,5), [5,8), [8,12), [12,20),
≥ 20). The truth is TRUE_VEL_MEAN relative to the map's reference. Used for docs/global.md,
"Session 6": how the local σ's calibration depends on kind and S/N.
"""
import csv
import json
import sys

import numpy as np
from astropy.io import fits


def robust_sd(x):
    return 1.4826 * np.median(np.abs(x - np.median(x)))


def main(args):
    for mock, mapdir, fitdir in zip(args[::3], args[1::3], args[2::3]):
        pv = fits.open(f'{fitdir}/posterior.fits')['STELLAR_VEL'].data
        h = fits.open(f'{mapdir}/maps.fits')[0].header
        tv = fits.open(f'{mock}/truth.fits')['TRUE_VEL_MEAN'].data
        tv = tv - tv[h['REFY'], h['REFX']]
        hyp = json.load(open(f'{fitdir}/fit_summary.json'))['hypers']
        s = [x for x in hyp if x['name'] == 'scale'][0]['mean']
        lines = [ln for ln in open(f'{fitdir}/edges.csv') if not ln.startswith('#')]
        out = {}
        for r in csv.DictReader(lines):
            dv, sg = float(r['dv_kms']), float(r['sigma_kms'])
            if not (np.isfinite(dv) and np.isfinite(sg) and sg > 0):
                continue
            ax, ay, bx, by = (int(r[c]) for c in ('ax', 'ay', 'bx', 'by'))
            band = int(np.digitize(min(float(r['a_snr']), float(r['b_snr'])), [3, 5, 8, 12, 20]))
            z_truth = (dv - (tv[by, bx] - tv[ay, ax])) / (s * sg)
            z_post = (dv - (pv[by, bx] - pv[ay, ax])) / (s * sg)
            out.setdefault((r['kind'], band), []).append((z_truth, z_post))
        print(f'{fitdir}: scale {s:.3f}')
        for (kind, band), z in sorted(out.items()):
            if len(z) < 40:
                continue
            z = np.array(z)
            print(f'  {kind:17s} S/N band {band} n {len(z):5d}  z against truth: robust sd {robust_sd(z[:, 0]):4.2f}'
                  f' median {np.median(z[:, 0]):+5.2f} | against the posterior: robust sd {robust_sd(z[:, 1]):4.2f}')


if __name__ == '__main__':
    main(sys.argv[1:])
