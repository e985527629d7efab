#!/usr/bin/env python3
"""Peer comparison: NumPyro's NUTS against velmap's on the same edges, gaussian model.

Purpose: the issue's requirement "NUTS on the gaussian model stays >= 150x NumPyro's ESS/s on
the same edges". velmap samples in coordinates whitened by the Laplace factor; NumPyro's NUTS
with its default diagonal mass matrix sees the raw velocities, whose posterior is strongly
correlated (far spaxels are tied to the reference through chains of edges). This script runs
NumPyro on exactly the posterior velmap's `gaussian` model defines for an edge file, and puts
the bulk ESS per second of both side by side, after checking that both sample the same
distribution (against each other and against the closed-form posterior).

Not part of CI (it needs NumPyro, JAX and ArviZ from PyPI). Set-up and use:

    python3.12 -m venv /tmp/venv-numpyro     # ArviZ 1.x needs Python >= 3.12
    /tmp/venv-numpyro/bin/pip install numpyro jax arviz astropy numpy
    velmap simulate --mock realistic-disc --seed 6 --out C
    velmap fit C/cube.fits --model gaussian --out F      # F/edges.csv, fit_summary.json, ...
    /tmp/venv-numpyro/bin/python benches/peers/numpyro_compare.py F --out F/numpyro.json

The first argument is an edge file as velmap writes it (`# velmap-edges v1`, `# reference=R`,
`# n_nodes=N`, then a,b,dv_kms,sigma_kms,n_bins_pass,kind,ax,ay,bx,by,a_snr,b_snr,a_patch,
b_patch), or a `velmap fit` output directory holding one (edges.csv). velmap's own numbers
are read from the fit directory (--velmap-fit; default: the directory of the edge file, if it
has fit_summary.json); that fit must be the `gaussian` model on these edges.

The model (models/global/gaussian.toml, docs/global.md section 2), reproduced term by term:
- an edge e = (a, b) is usable when dv_kms and sigma_kms are finite, sigma_kms > 0 and a != b
  (graph.rs `Edge::usable`); a file whose given dv has sigma outside [1e-3, c/2] km/s or
  |dv| > c/2 is refused, as velmap's reader refuses it;
- only nodes connected to the reference through usable edges are fit; velocities are relative
  to the reference, v_ref = 0, so the dimension is m - 1;
- dv_e ~ N(v_b - v_a, sigma_e^2) with sigma_e = sigma_kms exactly: the scale s is fixed at 1,
  the floor tau fixed at 0, sigma_prior_dof = 0 (no shrinkage of the local sigma), no
  error-of-mean division, no modulation, shared-noise fraction phi = 0 and sigma_sys = 0 (so
  the shared offsets eta are identically 0 and the observed velocities are the velocities),
  no spatial prior; the velocities have a flat (improper) prior.
The script checks that the fit directory's fit_summary.json names exactly these settings.

What is measured: NumPyro NUTS (diagonal mass matrix, default window adaptation, target
acceptance 0.8, maximum tree depth 10, velmap's defaults), --chains chains run with
--chain-method (default sequential, one chain after the other in one process), float64, the
default initialisation (uniform in [-2, 2] km/s). Warm-up (NumPyro's `MCMC.warmup`) and
sampling (`MCMC.run` from the warmed-up state) are timed separately by wall clock. NumPyro
traces and compiles again on every such call (a second call on the same object costs as much
as the first); that fixed cost per call is measured on a run of 2 warm-up iterations and
2 draws (the second of two such runs) and subtracted (velmap has none; the raw times are in
the JSON). Bulk ESS per velocity with ArviZ 1.x (`arviz.ess(array, method="bulk")`,
rank-normalised split chains). Reported: min
and median bulk ESS over velocities, per second of the sampling phase and of warm-up plus
sampling, for NumPyro and for velmap (velmap's ESS_BULK from posterior.fits and its times
from fit_summary.json; velmap's `sampler.draws_time_s` is the slowest chain's own draws phase,
which understates the wall time of the draws of all chains when chains outnumber threads, so
the all-chain draws wall time is also estimated from its gradient counts), and the ratios.
Posterior agreement: the closed-form posterior (precision H = sum_e sigma_e^-2 (e_b - e_a)
(e_b - e_a)^T, mean H^-1 sum_e sigma_e^-2 d_e (e_b - e_a), dense Cholesky) against both
samplers' means and sds, and the two samplers against each other: max |difference of means|
in units of the exact posterior sd, the same standardised by the Monte Carlo standard errors
(ArviZ mean ESS), and the ratios of sds.

Output: a JSON file (--out) with all numbers, and a text summary on stdout. With
--numpyro-draws FILE.npz NumPyro's draws and timings are saved, and when the file exists they
are read instead of running NumPyro again (to set several velmap fits of the same edges, e.g.
with --threads 1, against one NumPyro run). Measured results: docs/performance.md, "NumPyro
peer: ESS per second on the same edges".

Provenance: written for velmap (no code copied). Model semantics from velmap's
src/global/graph.rs (read_csv, Edge::usable, connected_to_reference) and src/global/model/
(Model::new, gaussian.rs); NumPyro's documented MCMC/NUTS API (numpyro.infer.MCMC.warmup and
.run, NUTS(dense_mass=False)); ArviZ 1.x's arviz.ess / arviz.rhat on (chain, draw, ...)
arrays.
"""

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

C_KMS = 299792.458
MAX_ABS_DV_KMS = 0.5 * C_KMS  # graph.rs MAX_ABS_DV_KMS
MIN_SIGMA_KMS = 1e-3  # graph.rs MIN_SIGMA_KMS


# ---------------------------------------------------------------------------------------------
# Edges and the gaussian model's posterior
# ---------------------------------------------------------------------------------------------

def read_edges(path):
    """The edge file's reference, node count, nodes' (x, y) and its edges (all rows)."""
    reference = n_nodes = None
    header = False
    rows = []
    with open(path) as fh:
        for lineno, line in enumerate(fh, 1):
            line = line.strip()
            if not line:
                continue
            if line.startswith("#"):
                c = line[1:].strip()
                if c.startswith("reference="):
                    reference = int(c.split("=", 1)[1])
                elif c.startswith("n_nodes="):
                    n_nodes = int(c.split("=", 1)[1])
                continue
            if not header:
                if not line.startswith("a,b,dv_kms,sigma_kms"):
                    sys.exit(f"numpyro_compare: {path} is not a velmap edge file")
                header = True
                continue
            f = line.split(",")
            if len(f) != 14:
                sys.exit(f"numpyro_compare: {path} line {lineno}: expected 14 columns, found {len(f)}")
            a, b = int(f[0]), int(f[1])
            dv, sg = float(f[2]), float(f[3])  # float() reads NaN as velmap does
            if not math.isnan(dv):
                if not abs(dv) <= MAX_ABS_DV_KMS or not (MIN_SIGMA_KMS <= sg <= MAX_ABS_DV_KMS):
                    sys.exit(f"numpyro_compare: {path} line {lineno}: dv {dv} / sigma {sg} "
                             "would be refused by velmap's reader")
            rows.append((a, b, dv, sg, int(f[4]), f[5].strip(),
                         int(float(f[6])), int(float(f[7])), int(float(f[8])), int(float(f[9]))))
    if reference is None:
        sys.exit(f"numpyro_compare: {path} has no '# reference=' line")
    n = max(n_nodes or 0, 1 + max(max(r[0], r[1]) for r in rows))
    xy = np.full((n, 2), -1, dtype=np.int64)
    for r in rows:
        xy[r[0]] = r[6], r[7]
        xy[r[1]] = r[8], r[9]
    return reference, n, xy, rows


def usable(r, n):
    a, b, dv, sg = r[:4]
    return math.isfinite(dv) and math.isfinite(sg) and sg > 0 and a != b and a < n and b < n


def build_problem(path):
    """Active nodes, parameter index per node (-1 = reference) and the usable edges."""
    reference, n, xy, rows = read_edges(path)
    edges = [r for r in rows if usable(r, n)]
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for r in edges:
        ra, rb = find(r[0]), find(r[1])
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    rc = find(reference)
    active = [i for i in range(n) if find(i) == rc]
    param = np.full(n, -2, dtype=np.int64)  # -2 = not fit
    k = 0
    for i in active:
        if i == reference:
            param[i] = -1
        else:
            param[i] = k
            k += 1
    used = [r for r in edges if param[r[0]] != -2 and param[r[1]] != -2]
    a = np.array([param[r[0]] for r in used])
    b = np.array([param[r[1]] for r in used])
    d = np.array([r[2] for r in used], dtype=float)
    s = np.array([r[3] for r in used], dtype=float)
    return dict(reference=reference, n_nodes=n, xy=xy, active=np.array(active), param=param,
                dim=k, a=a, b=b, d=d, sigma=s, n_rows=len(rows), n_usable=len(edges),
                n_used=len(used))


def exact_posterior(p):
    """Closed-form posterior of the gaussian model: mean and sd per parameter."""
    k = p["dim"]
    w = 1.0 / p["sigma"] ** 2
    h = np.zeros((k + 1, k + 1))  # index k collects the reference, dropped below
    g = np.zeros(k + 1)
    a = np.where(p["a"] < 0, k, p["a"])
    b = np.where(p["b"] < 0, k, p["b"])
    np.add.at(h, (a, a), w)
    np.add.at(h, (b, b), w)
    np.add.at(h, (a, b), -w)
    np.add.at(h, (b, a), -w)
    np.add.at(g, b, w * p["d"])
    np.add.at(g, a, -w * p["d"])
    h, g = h[:k, :k], g[:k]
    lchol = np.linalg.cholesky(h)
    mean = np.linalg.solve(lchol.T, np.linalg.solve(lchol, g))
    linv = np.linalg.inv(lchol)  # H^-1 = L^-T L^-1, diag = column sums of squares of L^-1
    sd = np.sqrt(np.einsum("ij,ij->j", linv, linv))
    dg = np.sqrt(np.diag(h))
    hn = h / np.outer(dg, dg)  # what a perfectly adapted diagonal mass matrix leaves
    ev = np.linalg.eigvalsh(hn)
    return mean, sd, float(ev[-1] / ev[0])


# ---------------------------------------------------------------------------------------------
# NumPyro
# ---------------------------------------------------------------------------------------------

def run_numpyro(p, chains, warmup, draws, seed, chain_method, x64):
    import jax
    import jax.numpy as jnp
    import numpyro
    import numpyro.distributions as dist
    from numpyro.infer import MCMC, NUTS

    if x64:
        numpyro.enable_x64()  # velmap works in f64
    if chain_method == "parallel":
        numpyro.set_host_device_count(chains)
    k = p["dim"]
    # Index k of the padded vector is the reference (v_ref = 0).
    ia = jnp.asarray(np.where(p["a"] < 0, k, p["a"]))
    ib = jnp.asarray(np.where(p["b"] < 0, k, p["b"]))
    d = jnp.asarray(p["d"])
    s = jnp.asarray(p["sigma"])

    def model():
        v = numpyro.sample("v", dist.ImproperUniform(dist.constraints.real, (), (k,)))
        vp = jnp.concatenate([v, jnp.zeros(1, dtype=v.dtype)])
        numpyro.sample("dv", dist.Normal(vp[ib] - vp[ia], s), obs=d)

    def mcmc(nw, ns):
        kern = NUTS(model, dense_mass=False, target_accept_prob=0.8, max_tree_depth=10)
        return MCMC(kern, num_warmup=nw, num_samples=ns, num_chains=chains, chain_method=chain_method,
                    progress_bar=False)

    fields = ("num_steps", "diverging", "adapt_state.step_size")

    def timed(f):
        c0, t0 = time.process_time(), time.perf_counter()
        out = f()
        jax.block_until_ready(out)
        return out, time.perf_counter() - t0, time.process_time() - c0

    # The fixed cost of one MCMC.warmup and one MCMC.run call (tracing and JAX compilation:
    # NumPyro compiles again on every call, measured: a second call on the same object costs
    # the same) is measured on a run of 2 warm-up iterations and 2 draws (its second calls) and
    # subtracted.
    tiny = mcmc(2, 2)
    def tiny_warmup():
        tiny.warmup(jax.random.PRNGKey(seed + 1), extra_fields=fields)
        return tiny.post_warmup_state.z

    def tiny_draws():
        tiny.run(tiny.post_warmup_state.rng_key, extra_fields=fields)
        return tiny.get_samples()["v"]

    timed(tiny_warmup), timed(tiny_draws)  # first calls: JAX's one-off set-up, not counted
    _, ow, _ = timed(tiny_warmup)
    _, od, _ = timed(tiny_draws)
    mc = mcmc(warmup, draws)

    def do_warmup():
        mc.warmup(jax.random.PRNGKey(seed), extra_fields=fields, collect_warmup=True)
        return mc.get_extra_fields(group_by_chain=True)

    def do_draws():
        mc.run(mc.post_warmup_state.rng_key, extra_fields=fields)
        return mc.get_samples(group_by_chain=True)["v"]

    warm, tw, cw = timed(do_warmup)
    v, td, cd = timed(do_draws)
    v = np.asarray(v, dtype=float)
    ex = mc.get_extra_fields(group_by_chain=True)
    steps = np.asarray(ex["num_steps"])
    steps_w = np.asarray(warm["num_steps"])
    return dict(
        draws=v,  # (chain, draw, k)
        warmup_s=tw - ow, draws_s=td - od, total_s=tw - ow + td - od,
        warmup_raw_s=tw, draws_raw_s=td, overhead_warmup_s=ow, overhead_draws_s=od,
        cpu_warmup_s=cw, cpu_draws_s=cd,
        mean_steps_draws=float(steps.mean()), mean_steps_warmup=float(steps_w.mean()),
        frac_draws_at_max_depth=float((steps >= 1023).mean()),
        divergences=int(np.asarray(ex["diverging"]).sum()),
        step_size=[float(x) for x in np.asarray(ex["adapt_state.step_size"])[:, -1]],
    )


# ---------------------------------------------------------------------------------------------
# velmap's fit
# ---------------------------------------------------------------------------------------------

def read_velmap(fitdir, p):
    from astropy.io import fits

    summ = json.load(open(os.path.join(fitdir, "fit_summary.json")))
    mod = summ["model"]
    em, sn, sm = mod["error_model"], mod["shared_noise"], mod["smoothness"]
    mod_ok = (mod["likelihood"]["family"] == "gaussian"
              and em["scale"] == {"prior": "fixed", "value": 1.0}
              and em["floor_kms"] == {"prior": "fixed", "value": 0.0}
              and em.get("sigma_prior_dof", 0.0) == 0.0 and not em.get("error_of_mean", False)
              and not any(v for k, v in em.get("modulation", {}).items() if k != "prior_sd")
              and sn["fraction"] == 0.0 and sn.get("sys_kms", 0.0) == 0.0 and not sm["enabled"])
    if not mod_ok:
        sys.exit(f"numpyro_compare: {fitdir} is not a fit with the gaussian model's settings "
                 f"(model {mod['name']!r}); refit with --model gaussian")
    sam = summ["sampler"]
    post = fits.open(os.path.join(fitdir, "posterior.fits"))
    drw = fits.open(os.path.join(fitdir, "draws.fits"))
    nodes = drw["NODES"].data
    col = {int(nd): j for j, nd in enumerate(nodes["NODE"])}
    k = p["dim"]
    order = np.full(k, -1)
    for i in p["active"]:
        if p["param"][i] >= 0:
            order[p["param"][i]] = col[int(i)]
    if (order < 0).any():
        sys.exit("numpyro_compare: draws.fits lacks some fitted nodes of the edge file")
    nodes_of = np.empty(k, dtype=np.int64)
    for i in p["active"]:
        if p["param"][i] >= 0:
            nodes_of[p["param"][i]] = i
    nx, ny = nodes["X"][order], nodes["Y"][order]
    if not (np.array_equal(nx, p["xy"][nodes_of, 0]) and np.array_equal(ny, p["xy"][nodes_of, 1])):
        sys.exit("numpyro_compare: the fit's nodes are not the edge file's spaxels")
    draws = np.asarray(drw["DRAWS"].data, dtype=float)[:, :, order]
    mean = post["STELLAR_VEL"].data[ny, nx].astype(float)
    sd = post["STELLAR_VEL_SD"].data[ny, nx].astype(float)
    ess = post["ESS_BULK"].data[ny, nx].astype(float)
    st = sam["settings"]
    ch = sam["chains"]
    # Gradient evaluations of the kept draws and of tuning, all chains: the draws' share of the
    # sampler's wall time (each gradient costs the same in both phases).
    g_draws = sum(c["mean_gradients"] for c in ch) * st["draws"]
    g_tune = sum(c["mean_gradients_tune"] for c in ch) * st["tune"]
    return dict(
        summary=summ, settings=st, draws=draws, mean=mean, sd=sd, ess_bulk=ess,
        time_s=sam["time_s"], draws_time_s_reported=sam["draws_time_s"],
        draws_time_s_all_chains_est=sam["time_s"] * g_draws / (g_draws + g_tune),
        min_ess_bulk_reported=sam["min_ess_bulk"], max_rhat=sam["max_rhat"],
        divergences=sam["divergences"],
        mean_gradients_draws=float(np.mean([c["mean_gradients"] for c in ch])),
        mean_gradients_tune=float(np.mean([c["mean_gradients_tune"] for c in ch])),
        n_edges_fit=summ["graph"]["n_usable_edges"], n_fitted=summ["n_fitted"],
    )


# ---------------------------------------------------------------------------------------------

def agreement(mean_x, sd_x, essm_x, mean_y, sd_y, essm_y, sd_exact):
    """Means and sds of two estimates of the same posterior."""
    dm = mean_x - mean_y
    mcse = np.sqrt(sd_x**2 / essm_x + (0 if essm_y is None else sd_y**2 / essm_y))
    r = sd_x / sd_y
    return dict(
        max_abs_dmean_over_sd=float(np.max(np.abs(dm) / sd_exact)),
        rms_dmean_over_sd=float(np.sqrt(np.mean((dm / sd_exact) ** 2))),
        max_abs_dmean_over_mcse=float(np.max(np.abs(dm) / mcse)),
        rms_dmean_over_mcse=float(np.sqrt(np.mean((dm / mcse) ** 2))),
        sd_ratio_median=float(np.median(r)), sd_ratio_min=float(r.min()), sd_ratio_max=float(r.max()),
        sd_ratio_p01=float(np.quantile(r, 0.01)), sd_ratio_p99=float(np.quantile(r, 0.99)),
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("edges", help="edges.csv written by velmap, or a velmap fit directory holding one")
    ap.add_argument("--velmap-fit", help="velmap fit directory (gaussian model, these edges); "
                    "default: the edge file's directory if it has fit_summary.json")
    ap.add_argument("--out", required=True, help="JSON output")
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--warmup", type=int, default=500, help="warm-up iterations per chain (velmap's --tune default: 500)")
    ap.add_argument("--draws", type=int, default=1000, help="kept draws per chain (velmap's default: 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--chain-method", default="sequential", choices=["sequential", "vectorized", "parallel"])
    ap.add_argument("--float32", action="store_true", help="JAX's default float32 instead of float64")
    ap.add_argument("--numpyro-draws", help="NPZ file: NumPyro's draws and timings are saved there, or, if it "
                    "exists, read from it instead of running NumPyro again")
    args = ap.parse_args()

    edges = args.edges
    if os.path.isdir(edges):
        edges = os.path.join(edges, "edges.csv")
    fitdir = args.velmap_fit
    if fitdir is None and os.path.exists(os.path.join(os.path.dirname(edges) or ".", "fit_summary.json")):
        fitdir = os.path.dirname(edges) or "."

    import arviz as az
    import jax
    import numpyro

    p = build_problem(edges)
    print(f"edges {edges}: {p['n_rows']} rows, {p['n_usable']} usable, {p['n_used']} between the "
          f"{p['dim'] + 1} nodes connected to the reference (node {p['reference']}); dimension {p['dim']}")
    t0 = time.perf_counter()
    ex_mean, ex_sd, cond = exact_posterior(p)
    t_exact = time.perf_counter() - t0
    print(f"closed-form posterior in {t_exact:.1f} s; condition number of the diagonally scaled "
          f"precision {cond:.3g} (what a diagonal mass matrix leaves to the integrator)")

    vm = read_velmap(fitdir, p) if fitdir else None
    if vm is not None and vm["n_edges_fit"] != p["n_usable"]:
        sys.exit(f"numpyro_compare: velmap's fit used {vm['n_edges_fit']} usable edges, the edge file has {p['n_usable']}")

    if args.numpyro_draws and os.path.exists(args.numpyro_draws):
        # A previous run's draws and timings (to set several velmap fits against one NumPyro run).
        z = np.load(args.numpyro_draws)
        dr, npy = z["draws"], json.loads(str(z["meta"]))
        if dr.shape[2] != p["dim"] or npy["settings"]["edges"] != os.path.abspath(edges):
            sys.exit(f"numpyro_compare: {args.numpyro_draws} is not a run on these edges")
        print(f"NumPyro's draws and timings read from {args.numpyro_draws} (settings {npy['settings']})")
        settings = npy.pop("settings")
    else:
        print(f"NumPyro {numpyro.__version__}, JAX {jax.__version__}: NUTS, diagonal mass, "
              f"{args.chains} chains ({args.chain_method}) x ({args.warmup} warm-up + {args.draws} draws)")
        settings = dict(chains=args.chains, warmup=args.warmup, draws=args.draws, seed=args.seed,
                        chain_method=args.chain_method, dense_mass=False, target_accept=0.8,
                        max_tree_depth=10, x64=not args.float32, init="uniform(-2, 2) (NumPyro default)",
                        edges=os.path.abspath(edges), loadavg_start=list(os.getloadavg()))
        npy = run_numpyro(p, args.chains, args.warmup, args.draws, args.seed, args.chain_method, not args.float32)
        dr = npy.pop("draws")
        settings["loadavg_end"] = list(os.getloadavg())
        if args.numpyro_draws:
            np.savez(args.numpyro_draws, draws=dr, meta=json.dumps(dict(npy, settings=settings)))
    n_ess = np.asarray(az.ess(dr, method="bulk"))
    n_essm = np.asarray(az.ess(dr, method="mean"))
    n_rhat = np.asarray(az.rhat(dr))
    n_mean, n_sd = dr.mean(axis=(0, 1)), dr.std(axis=(0, 1), ddof=1)

    def rates(ess, draws_s, total_s):
        return dict(min_ess_bulk=float(ess.min()), median_ess_bulk=float(np.median(ess)),
                    min_per_s_draws=float(ess.min() / draws_s), median_per_s_draws=float(np.median(ess) / draws_s),
                    min_per_s_total=float(ess.min() / total_s), median_per_s_total=float(np.median(ess) / total_s))

    out = dict(
        edges=edges, velmap_fit=fitdir,
        graph=dict(rows=p["n_rows"], usable=p["n_usable"], used=p["n_used"], dim=p["dim"],
                   reference=p["reference"], cond_diag_scaled_precision=cond),
        versions=dict(numpyro=numpyro.__version__, jax=jax.__version__, arviz=az.__version__,
                      numpy=np.__version__, python=platform.python_version()),
        machine=dict(cpus=os.cpu_count(), loadavg_end=list(os.getloadavg()), platform=platform.platform()),
        numpyro=dict(settings=settings, **npy, **rates(n_ess, npy["draws_s"], npy["total_s"]),
                     max_rhat=float(n_rhat.max())),
        exact=dict(time_s=t_exact),
    )
    ag = dict(numpyro_vs_exact=agreement(n_mean, n_sd, n_essm, ex_mean, ex_sd, None, ex_sd))
    if vm is not None:
        v_essa = np.asarray(az.ess(vm["draws"], method="bulk"))
        v_essm = np.asarray(az.ess(vm["draws"], method="mean"))
        vrates = rates(vm["ess_bulk"], vm["draws_time_s_all_chains_est"], vm["time_s"])
        vrates["min_per_s_draws_reported"] = float(vm["ess_bulk"].min() / vm["draws_time_s_reported"])
        vrates["median_per_s_draws_reported"] = float(np.median(vm["ess_bulk"]) / vm["draws_time_s_reported"])
        out["velmap"] = dict(
            settings=vm["settings"], time_s=vm["time_s"], draws_time_s_reported=vm["draws_time_s_reported"],
            draws_time_s_all_chains_est=vm["draws_time_s_all_chains_est"],
            min_ess_bulk_reported=vm["min_ess_bulk_reported"], max_rhat=vm["max_rhat"],
            divergences=vm["divergences"], mean_gradients_draws=vm["mean_gradients_draws"],
            mean_gradients_tune=vm["mean_gradients_tune"],
            arviz_ess_bulk_of_draws=dict(min=float(v_essa.min()), median=float(np.median(v_essa)),
                                         max_rel_diff_vs_ESS_BULK=float(np.max(np.abs(v_essa / vm["ess_bulk"] - 1)))),
            **vrates)
        ag["velmap_vs_exact"] = agreement(vm["mean"], vm["sd"], v_essm, ex_mean, ex_sd, None, ex_sd)
        ag["velmap_vs_numpyro"] = agreement(vm["mean"], vm["sd"], v_essm, n_mean, n_sd, n_essm, ex_sd)
        n, v = out["numpyro"], out["velmap"]
        out["ratio_velmap_over_numpyro"] = dict(
            min_ess_per_s_draws=v["min_per_s_draws"] / n["min_per_s_draws"],
            median_ess_per_s_draws=v["median_per_s_draws"] / n["median_per_s_draws"],
            min_ess_per_s_total=v["min_per_s_total"] / n["min_per_s_total"],
            median_ess_per_s_total=v["median_per_s_total"] / n["median_per_s_total"],
            min_ess_per_s_draws_reported=v["min_per_s_draws_reported"] / n["min_per_s_draws"],
        )
    out["agreement"] = ag
    out["expected_max_abs_z_if_same"] = float(math.sqrt(2 * math.log(p["dim"])))
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)

    n = out["numpyro"]
    print(f"NumPyro: warm-up {n['warmup_s']:.1f} s, draws {n['draws_s']:.1f} s (net of the per-call compilation "
          f"{n['overhead_warmup_s']:.1f} + {n['overhead_draws_s']:.1f} s; raw {n['warmup_raw_s']:.1f} + {n['draws_raw_s']:.1f} s, "
          f"CPU {n['cpu_warmup_s'] + n['cpu_draws_s']:.1f} s), {n['mean_steps_draws']:.0f} leapfrog steps per draw "
          f"({100 * n['frac_draws_at_max_depth']:.0f}% at max depth), {n['divergences']} divergences, max R-hat {n['max_rhat']:.3f}")
    rows = [("NumPyro", n["min_ess_bulk"], n["median_ess_bulk"], n["draws_s"], n["total_s"],
             n["min_per_s_draws"], n["median_per_s_draws"], n["min_per_s_total"], n["median_per_s_total"])]
    if vm is not None:
        v = out["velmap"]
        rows.append(("velmap", v["min_ess_bulk"], v["median_ess_bulk"], v["draws_time_s_all_chains_est"], v["time_s"],
                     v["min_per_s_draws"], v["median_per_s_draws"], v["min_per_s_total"], v["median_per_s_total"]))
    print("| sampler | min ESS | median ESS | draws s | total s | min ESS/s draws | median ESS/s draws | min ESS/s total | median ESS/s total |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]:.0f} | {r[2]:.0f} | {r[3]:.1f} | {r[4]:.1f} | {r[5]:.3g} | {r[6]:.3g} | {r[7]:.3g} | {r[8]:.3g} |")
    if vm is not None:
        q = out["ratio_velmap_over_numpyro"]
        print(f"velmap's draws s is estimated for all chains from gradient counts; its reported draws_time_s "
              f"(slowest chain) is {v['draws_time_s_reported']:.1f} s, min ESS/s {v['min_per_s_draws_reported']:.0f}")
        print(f"ratio velmap/NumPyro: min ESS/s draws {q['min_ess_per_s_draws']:.0f}x, median {q['median_ess_per_s_draws']:.0f}x; "
              f"total {q['min_ess_per_s_total']:.0f}x, median {q['median_ess_per_s_total']:.0f}x; "
              f"issue's definition (velmap draws_time_s) {q['min_ess_per_s_draws_reported']:.0f}x")
    for name, a in ag.items():
        print(f"{name}: max |dmean|/sd {a['max_abs_dmean_over_sd']:.3f} (max/rms over MCSE {a['max_abs_dmean_over_mcse']:.2f}/"
              f"{a['rms_dmean_over_mcse']:.2f}; {out['expected_max_abs_z_if_same']:.1f}/1 if the same), sd ratio median "
              f"{a['sd_ratio_median']:.3f}, 1-99% {a['sd_ratio_p01']:.3f}-{a['sd_ratio_p99']:.3f}, range {a['sd_ratio_min']:.3f}-{a['sd_ratio_max']:.3f}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
