#!/usr/bin/env python3
"""Coverage of the global fit's intervals for every (phi, sigma_sys, sigma_kappa) from two fits per cube.

The per-spaxel offsets eta of the global model (docs/global.md, "Observed velocities and
shared noise") are drawn after the sampler: the posterior of the observed velocities w does
not depend on the shared fraction phi or on sigma_sys, and each velocity draw is
v_i = w_i - eta_i + eta_ref. So two fits of one cube give every (phi, sigma_sys) in the
marginals that coverage needs:

  F  a fit with the model's phi (`--phi-fitted`, default 0.12) and sigma_sys = 0,
  P  a fit with phi = 0 and sigma_sys = 0 (draws of w alone).

For each spaxel, var_F - var_P is the variance of the phi part at phi_F; it scales with
phi/(1 - phi). sigma_sys adds 2 sigma_sys^2 (1 - rho(D)) (D the distance to the reference,
rho the cube's noise correlation of length --ell, as the coherent eta of the `realistic`
model). sigma_kappa (--scale, default 0) emulates a coherent scale error of the whole map,
a term the fit does not have (tried in session 15 and not adopted: docs/global.md): each
draw's velocities relative to the reference times 1 + kappa, one kappa ~ N(0,
sigma_kappa^2) per draw. Each emulated draw is a draw of P plus a Gaussian with that
variance, then scaled; 68% and 95% intervals are the draws' quantiles, as in the fit's
outputs.

Usage:
  python3 benches/analysis/shared_noise_grid.py MOCK_DIR:F_DIR:P_DIR [...] \
      [--phi 0.02,0.04,...] [--sys 5,6,7,...] [--scale 0,0.05,...]

MOCK_DIR holds truth.fits (`velmap simulate`; the truth is its TRUE_VEL, the Gauss-Hermite V that
`velmap validate --mock realistic` judges the intervals against, or with --truth TRUE_VEL_MEAN the
LOSVD mean, which the cross-correlation approaches where the LOSVD is narrower than the reference's, docs/method.md "Which velocity"); F_DIR and P_DIR are `velmap fit` output
directories (posterior.fits, draws.fits). Prints, per (phi, sigma_sys, sigma_kappa), the criterion
sum over the pooled S/N bins of ((c68 - 0.68)/0.05)^2 + ((c95 - 0.95)/0.03)^2, the pooled
coverage and each cube's coverage per S/N bin ([2,4), [4,7), [7,15), >= 15: the bins of
`velmap validate --global`). With --per-config the criterion sums over the (configuration,
S/N bin) cells instead, and each configuration's coverage is printed instead of each
cube's. Needs numpy and astropy.
"""

import argparse
import itertools
import re

import numpy as np
from astropy.io import fits

BINS = [(2, 4), (4, 7), (7, 15), (15, np.inf)]


def load(mock, f_dir, p_dir, thin, truth_hdu, ref_crlb=0.0):
    truth = fits.open(f"{mock}/truth.fits")
    post = fits.open(f"{f_dir}/posterior.fits")
    rx, ry = post[0].header["REFX"], post[0].header["REFY"]
    tv = truth[truth_hdu].data - truth[truth_hdu].data[ry, rx]
    snr = truth["TRUE_SNR"].data
    df, dp = fits.open(f"{f_dir}/draws.fits"), fits.open(f"{p_dir}/draws.fits")
    x, y = df["NODES"].data.field(1), df["NODES"].data.field(2)
    if not (np.array_equal(x, dp["NODES"].data.field(1)) and np.array_equal(y, dp["NODES"].data.field(2))):
        raise SystemExit(f"{f_dir} and {p_dir} have different nodes: fit the same cube with the same graph")
    draws_f = df["DRAWS"].data.astype(float)
    draws_p = dp["DRAWS"].data.astype(float)
    draws_f = draws_f.reshape(-1, draws_f.shape[-1])[::thin]
    draws_p = draws_p.reshape(-1, draws_p.shape[-1])[::thin]
    dist = np.hypot(x - rx, y - ry)
    keep = np.isfinite(tv[y, x]) & (dist > 0)
    phi_var = np.clip(draws_f.var(0) - draws_p.var(0), 0.0, None)
    return dict(name=mock, w=draws_p[:, keep], phi_var=phi_var[keep], truth=tv[y, x][keep],
                snr=snr[y, x][keep], dist=dist[keep], ref_crlb=float(ref_crlb))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("triples", nargs="+",
                    help="MOCK_DIR:F_DIR:P_DIR, or MOCK_DIR:F_DIR:P_DIR:CRLB with the reference spaxel's "
                         "VEL_CRLB (km/s, from `velmap map`'s maps.fits) for --ref-crlb")
    ap.add_argument("--ref-crlb", default="0",
                    help="factors k to try of an emulated error of the reference's own velocity, "
                         "sd k x CRLB_ref, common to every velocity of a cube (0 = the model's)")
    ap.add_argument("--phi", default="0.02,0.04,0.06,0.08,0.12", help="shared fractions to try")
    ap.add_argument("--sys", default="4,5,6,7,8,9", help="sigma_sys values to try, km/s")
    ap.add_argument("--scale", default="0", help="sigma_kappa values to try (an emulated scale error; 0 = the model's)")
    ap.add_argument("--phi-fitted", type=float, default=0.12, help="phi of the F fits")
    ap.add_argument("--ell", type=float, default=1.929, help="noise-correlation length, spaxels")
    ap.add_argument("--sys-ell", type=float, default=None,
                    help="correlation length of the sigma_sys part, spaxels (default --ell; 0 = independent)")
    ap.add_argument("--overall", action="store_true",
                    help="one bin of every spaxel instead of the S/N bins (the paper-2d validation's coverage)")
    ap.add_argument("--per-config", action="store_true",
                    help="score the (configuration, S/N bin) cells instead of the pooled bins: the seeds of "
                         "one configuration pooled, a configuration being MOCK_DIR's name less a trailing "
                         "-s<seed> (the cells of `velmap validate --mock realistic`'s requirement)")
    ap.add_argument("--thin", type=int, default=4, help="keep every n-th draw")
    ap.add_argument("--seed", type=int, default=0, help="seed of the emulated eta")
    ap.add_argument("--truth", default="TRUE_VEL", choices=["TRUE_VEL", "TRUE_VEL_MEAN"],
                    help="the truth the intervals are judged against: the Gauss-Hermite V, as "
                         "`velmap validate` (default), or the LOSVD mean")
    a = ap.parse_args()
    bins = [(0, np.inf)] if a.overall else BINS
    def parse(t):
        f = t.split(":")
        return load(*f[:3], a.thin, a.truth, *f[3:4])
    cubes = [parse(t) for t in a.triples]
    rng = np.random.default_rng(a.seed)
    odds = lambda p: p / (1.0 - p)
    for phi, sys_kms, kappa, kref in itertools.product([float(v) for v in a.phi.split(",")],
                                                       [float(v) for v in a.sys.split(",")],
                                                       [float(v) for v in a.scale.split(",")],
                                                       [float(v) for v in a.ref_crlb.split(",")]):
        pooled = {b: ([], []) for b in bins}
        cells_of = {}
        per_cube = []
        for c in cubes:
            sys_ell = a.ell if a.sys_ell is None else a.sys_ell
            rho = np.exp(-c["dist"] ** 2 / (2.0 * sys_ell**2)) if sys_ell > 0 else np.zeros_like(c["dist"])
            var = (odds(phi) / odds(a.phi_fitted) * c["phi_var"] + 2.0 * sys_kms**2 * (1.0 - rho)
                   + (kref * c["ref_crlb"]) ** 2)
            draws = c["w"] + rng.standard_normal(c["w"].shape) * np.sqrt(var)
            if kappa > 0:
                draws *= 1.0 + kappa * rng.standard_normal((draws.shape[0], 1))
            q = np.quantile(draws, [0.025, 0.16, 0.84, 0.975], axis=0)
            t = c["truth"]
            in68, in95 = (q[1] <= t) & (t <= q[2]), (q[0] <= t) & (t <= q[3])
            cells = []
            for b in bins:
                sel = (c["snr"] >= b[0]) & (c["snr"] < b[1])
                pooled[b][0].append(in68[sel])
                pooled[b][1].append(in95[sel])
                cfg = re.sub(r"-s[0-9]+$", "", c["name"].rstrip("/").split("/")[-1])
                cell = cells_of.setdefault((cfg, b), ([], []))
                cell[0].append(in68[sel])
                cell[1].append(in95[sel])
                cells.append(f"{in68[sel].mean():.2f}/{in95[sel].mean():.2f}" if sel.any() else "-")
            per_cube.append(f"{c['name']} " + " ".join(cells))
        c68 = [np.concatenate(pooled[b][0]).mean() for b in bins]
        c95 = [np.concatenate(pooled[b][1]).mean() for b in bins]
        if a.per_config:
            pairs = [(np.concatenate(v[0]).mean(), np.concatenate(v[1]).mean())
                     for v in cells_of.values() if sum(len(x) for x in v[0]) > 0]
            per_cube = []
            for cfg in dict.fromkeys(k[0] for k in cells_of):
                cov_cfg = []
                for b in bins:
                    u, v = (np.concatenate(x) for x in cells_of[(cfg, b)])
                    cov_cfg.append(f"{u.mean():.3f}/{v.mean():.3f}" if len(u) else "-")
                per_cube.append(f"{cfg} " + " ".join(cov_cfg))
        else:
            pairs = list(zip(c68, c95))
        score = sum(((u - 0.68) / 0.05) ** 2 + ((v - 0.95) / 0.03) ** 2 for u, v in pairs)
        cov = " ".join(f"{u:.3f}/{v:.3f}" for u, v in zip(c68, c95))
        print(f"phi {phi:.2f} sys {sys_kms:4.1f} scale {kappa:.3f} refcrlb {kref:.2f}  score {score:6.2f}  pooled {cov}  || " + " | ".join(per_cube),
              flush=True)


if __name__ == "__main__":
    main()
