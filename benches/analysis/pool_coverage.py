"""Pool the global fit's interval coverage of `velmap validate --mock realistic` runs.

Usage: python3 pool_coverage.py RUN1/validation-realistic.json[,RUN2/...json ...]

Each run's JSON holds, per configuration, the coverage of the 68% and 95% intervals per S/N
bin with its spaxel count. This weights them by the counts over the given runs (e.g. runs of
different seeds), prints every (configuration, S/N bin) cell with PASS/FAIL against the
issue's bands (0.68 +- 0.05, 0.95 +- 0.03; cells of >= 100 spaxels counted), and the pooled
coverage of every S/N bin over all configurations. Used for docs/global.md, "Session 6".
"""
import json
import sys


def main(paths):
    acc = {}
    for path in paths:
        d = json.load(open(path))
        for c in d['result']['configs']:
            g = [m for m in c['methods'] if m['method'] == 'global'][0]
            for b in g['coverage']:
                if b['by'] != 'snr' or b['n'] == 0:
                    continue
                a = acc.setdefault((c['name'], b['lo'], b['hi']), [0, 0.0, 0.0])
                a[0] += b['n']
                a[1] += b['n'] * b['cover68']
                a[2] += b['n'] * b['cover95']
    n_pass = n_cells = 0
    pooled = {}
    for (name, lo, hi), (n, c68, c95) in sorted(acc.items()):
        c68, c95 = c68 / n, c95 / n
        ok = abs(c68 - 0.68) <= 0.05 and abs(c95 - 0.95) <= 0.03
        if n >= 100:
            n_cells += 1
            n_pass += ok
        top = '' if hi is None else hi
        print(f'{name:16s} S/N [{lo:g},{top}) n {n:5d}  {c68:.3f} / {c95:.3f}  {"PASS" if ok else "FAIL"}')
        p = pooled.setdefault((lo, hi), [0, 0.0, 0.0])
        p[0] += n
        p[1] += n * c68
        p[2] += n * c95
    print(f'cells passing: {n_pass} of {n_cells}')
    for (lo, hi), (n, a, b) in sorted(pooled.items()):
        top = '' if hi is None else hi
        print(f'all configurations S/N [{lo:g},{top}) n {n:5d}  {a / n:.3f} / {b / n:.3f}')


if __name__ == '__main__':
    main([p for a in sys.argv[1:] for p in a.split(',')])
