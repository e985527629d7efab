"""Pool the global fit's interval coverage of `velmap validate --mock realistic` runs.

Usage: python3 pool_coverage.py RUN1/validation-realistic.json[,RUN2/...json ...] [--configs A,B]

Each run's JSON holds, per configuration, the coverage of the 68% and 95% intervals per S/N
bin with its spaxel count and (since session 10) its cluster-robust standard error
(`cover68_se`, `cover95_se`: 8-spaxel sky tiles as clusters). This weights them by the counts
over the given runs (e.g. runs of different seeds), prints every (configuration, S/N bin)
cell with PASS/FAIL against the issue's bands (0.68 +- 0.05, 0.95 +- 0.03; cells of >= 100
spaxels counted), and the pooled coverage of every S/N bin over the configurations (all, or
those named by --configs, e.g. realistic-disc,realistic-round). Runs and configurations are
independent cubes, so the pooled standard error is sqrt(sum (n_c / N)^2 se_c^2); it is
printed where every pooled cell has one. Used for docs/global.md, "Session 6" and "Session 10".
"""
import json
import math
import sys


def main(paths, only=None):
    acc = {}
    for path in paths:
        d = json.load(open(path))
        for c in d['result']['configs']:
            if only and c['name'] not in only:
                continue
            g = [m for m in c['methods'] if m['method'] == 'global'][0]
            for b in g['coverage']:
                if b['by'] != 'snr' or b['n'] == 0:
                    continue
                a = acc.setdefault((c['name'], b['lo'], b['hi']), [])
                a.append((b['n'], b['cover68'], b['cover95'],
                          b.get('cover68_se', math.nan), b.get('cover95_se', math.nan)))
    n_pass = n_cells = 0
    pooled = {}
    for (name, lo, hi), runs in sorted(acc.items()):
        n, c68, c95, s68, s95 = pool(runs)
        ok = abs(c68 - 0.68) <= 0.05 and abs(c95 - 0.95) <= 0.03
        if n >= 100:
            n_cells += 1
            n_pass += ok
        top = '' if hi is None else hi
        print(f'{name:16s} S/N [{lo:g},{top}) n {n:5d}  {c68:.3f} ± {s68:.3f} / {c95:.3f} ± {s95:.3f}  '
              f'{"PASS" if ok else "FAIL"}')
        pooled.setdefault((lo, hi), []).append((n, c68, c95, s68, s95))
    print(f'cells passing: {n_pass} of {n_cells}')
    which = 'configurations ' + ','.join(sorted(only)) if only else 'all configurations'
    for (lo, hi), cells in sorted(pooled.items()):
        n, a, b, sa, sb = pool(cells)
        top = '' if hi is None else hi
        print(f'{which} S/N [{lo:g},{top}) n {n:5d}  {a:.3f} ± {sa:.3f} / {b:.3f} ± {sb:.3f}')


def pool(cells):
    """Count-weighted coverage of independent cells (n, c68, c95, se68, se95) and its
    standard error (NaN if a cell has none)."""
    n = sum(c[0] for c in cells)
    c68 = sum(c[0] * c[1] for c in cells) / n
    c95 = sum(c[0] * c[2] for c in cells) / n
    s68 = math.sqrt(sum((c[0] / n) ** 2 * c[3] ** 2 for c in cells))
    s95 = math.sqrt(sum((c[0] / n) ** 2 * c[4] ** 2 for c in cells))
    return n, c68, c95, s68, s95


if __name__ == '__main__':
    args = sys.argv[1:]
    only = None
    if '--configs' in args:
        i = args.index('--configs')
        only = set(args[i + 1].split(','))
        del args[i:i + 2]
    main([p for a in args for p in a.split(',')], only)
