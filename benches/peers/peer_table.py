#!/usr/bin/env python3
"""Pool `ppxf_compare.py` outputs into the peer table `velmap validate --mock realistic --peer`
reads: per configuration (the mock's name in each mock directory's mock.json) and S/N bin, the
rms of every fitted spaxel of every seed against TRUE_VEL, and their number.

Not part of CI. For the held-out seeds 6-8 of every configuration:

    for c in disc young round slow edge; do for s in 6 7 8; do
        velmap simulate --mock realistic-$c --seed $s --out peers/$c-$s
        /work/venv-peers/bin/python benches/peers/ppxf_compare.py peers/$c-$s --per-bin 60
    done; done
    python3 benches/peers/peer_table.py peers/*/ppxf.json --out peers/ppxf-seeds6-8.json
    velmap validate --mock realistic --first-seed 6 --seeds 3 --global-method nuts \\
        --peer peers/ppxf-seeds6-8.json --out val

More seeds later: `--add` an earlier table, whose bins are pooled with the new files' by
their rms and counts (e.g. seeds 9-10 added to the table of seeds 6-8):

    python3 benches/peers/peer_table.py peers/*-9/ppxf.json peers/*-10/ppxf.json \
        --add docs/validation/ppxf-held-out-seeds6-8-session16.json --out peers/ppxf-seeds6-10.json

The S/N bins are ppxf_compare.py's (the same as velmap's report); a bin without a fitted
spaxel is null.
"""

import argparse
import json
import os

import numpy as np

BINS = [(2, 3), (3, 4), (4, 5), (5, 7), (7, 10), (10, 20), (20, np.inf)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("files", nargs="*", help="ppxf.json files written by ppxf_compare.py")
    ap.add_argument("--out", required=True, help="the peer table (JSON) to write")
    ap.add_argument("--add", action="append", default=[], metavar="TABLE",
                    help="an earlier peer table to pool with the files (repeatable)")
    args = ap.parse_args()
    if not args.files and not args.add:
        ap.error("give ppxf.json files, --add tables, or both")
    # Per configuration and bin: the sum of squared errors and their number.
    sums = {}
    seconds = []
    files = list(args.files)
    for path in args.add:
        t = json.load(open(path))
        files += t["files"]
        seconds.append(t["seconds_per_spectrum"])
        for name, c in t["configs"].items():
            per_bin = sums.setdefault(name, [[0.0, 0] for _ in BINS])
            for k, (rms, n) in enumerate(zip(c["rms_kms"], c["n"])):
                if n:
                    per_bin[k][0] += n * rms * rms
                    per_bin[k][1] += n
    for path in args.files:
        r = json.load(open(path))
        mockdir = r["mock"] if os.path.isdir(r["mock"]) else os.path.dirname(path)
        name = json.load(open(os.path.join(mockdir, "mock.json")))["config"]["name"]
        per_bin = sums.setdefault(name, [[0.0, 0] for _ in BINS])
        for q in r["spaxels"]:
            if not q["fit"]:
                continue
            for k, (lo, hi) in enumerate(BINS):
                if lo <= q["snr"] < hi:
                    per_bin[k][0] += (q["v_kms"] - q["v_true"]) ** 2
                    per_bin[k][1] += 1
        seconds.append(r["seconds_per_spectrum"])
    configs = {}
    for name, per_bin in sorted(sums.items()):
        configs[name] = dict(
            rms_kms=[float(np.sqrt(ss / n)) if n else None for ss, n in per_bin],
            n=[n for _, n in per_bin],
        )
    table = dict(
        name="pPXF (MILESHC, additive degree 8, 2 moments, emission lines masked)",
        files=files,
        seconds_per_spectrum=float(np.mean(seconds)),
        configs=configs,
    )
    with open(args.out, "w") as fh:
        json.dump(table, fh, indent=1)
    print("| configuration | " + " | ".join(f"[{lo},{hi})" if np.isfinite(hi) else f">={lo}" for lo, hi in BINS) + " |")
    print("|---|" + "---|" * len(BINS))
    for name, c in configs.items():
        cells = [("-" if v is None else f"{v:.1f} ({n})") for v, n in zip(c["rms_kms"], c["n"])]
        print(f"| {name} | " + " | ".join(cells) + " |")
    print(f"wrote {args.out} ({np.mean(seconds):.3f} s per spectrum)")


if __name__ == "__main__":
    main()
