"""Each wavelength bin's velocities against a mock's truth, through the anchors chain.

Usage: python3 bins_against_truth.py MOCKDIR MAPDIR [MOCKDIR MAPDIR ...]

MOCKDIR is `velmap simulate --out MOCKDIR` (truth.fits), MAPDIR the `velmap map
MOCKDIR/cube.fits --out MAPDIR` of it (pairs.csv with every bin's two estimates, maps.fits
for the reference). For every spaxel reached by a ref-anchor and an anchor-spaxel pair, the
velocity is rebuilt from the bins' estimates (all bins, all but bin 0, each bin alone; a
bin's estimate is the mean of its two mirrored values) and compared with TRUE_VEL_MEAN (the
LOSVD mean, what a cross-correlation measures; docs/method.md "Which velocity") relative to
the reference, per S/N band: mean, median and rms error and the amplitude bias A. Used for
docs/global.md, "Session 6": bin 0 (the bluest) carries a one-signed population offset.
"""
import csv
import sys

import numpy as np
from astropy.io import fits

BANDS = [(4, 7), (7, 15), (15, 1e9)]
CHOICES = [((0, 1, 2, 3), 'all'), ((1, 2, 3), 'no bin 0'), ((0,), 'bin 0'),
           ((1,), 'bin 1'), ((2,), 'bin 2'), ((3,), 'bin 3')]


def estimate(row, use):
    vals = []
    for i in use:
        if row[f'bin{i}_pass'] == '1':
            vals += [float(row[f'bin{i}_dv_ab_kms']), -float(row[f'bin{i}_dv_ba_kms'])]
    return np.mean(vals) if len(vals) >= 2 else np.nan


def main(args):
    for mock, mapdir in zip(args[::2], args[1::2]):
        t = fits.open(f'{mock}/truth.fits')
        h = fits.open(f'{mapdir}/maps.fits')[0].header
        rx, ry = h['REFX'], h['REFY']
        tv = t['TRUE_VEL_MEAN'].data
        tv = tv - tv[ry, rx]
        snr = t['TRUE_SNR'].data
        rows = list(csv.DictReader(open(f'{mapdir}/pairs.csv')))
        for use, name in CHOICES:
            anchor = {(int(r['b_x']), int(r['b_y'])): estimate(r, use)
                      for r in rows if r['kind'] == 'ref-anchor' and r['fit'] == '1'}
            v = np.full(tv.shape, np.nan)
            for r in rows:
                a = (int(r['a_x']), int(r['a_y']))
                if r['kind'] == 'anchor-spaxel' and r['fit'] == '1' and a in anchor:
                    v[int(r['b_y']), int(r['b_x'])] = anchor[a] + estimate(r, use)
            e = v - tv
            line = f'{mock:28s} {name:8s}'
            for lo, hi in BANDS:
                s = np.isfinite(e) & (snr >= lo) & (snr < hi)
                big = s & (np.abs(tv) >= 20)
                amp = np.sum(v[big] * tv[big]) / np.sum(tv[big] ** 2) - 1 if big.any() else np.nan
                line += (f' | S/N [{lo},{hi if hi < 1e9 else ""}) n {s.sum():4d} mean {np.mean(e[s]):+5.1f}'
                         f' median {np.median(e[s]):+5.1f} rms {np.sqrt(np.mean(e[s] ** 2)):5.1f} A {100 * amp:+5.1f}%')
            print(line)


if __name__ == '__main__':
    main(sys.argv[1:])
