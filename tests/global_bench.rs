//! Measurements of the global fit on the synthetic MaNGA-size graph (≈2650 spaxels,
//! ≈10k edges, shared per-spaxel noise). Heavy: ignored by default. Run with
//!
//! ```text
//! cargo test --release --test global_bench -- --ignored --nocapture --test-threads 1
//! ```
//!
//! Prints the figures quoted in docs/global.md.

use velmap::global::model::ModelSpec;
use velmap::global::nuts::Integrator;
use velmap::global::synth::{synthetic_graph, SynthConfig};
use velmap::global::{fit, initial_map, FitConfig, FitResult, Method};

fn coverage(r: &FitResult, truth: &[f64], reference: usize) -> (f64, f64, f64, usize) {
    let (mut c68, mut c95, mut se, mut n) = (0usize, 0usize, 0.0, 0usize);
    for i in 0..truth.len() {
        if i == reference || !r.nodes.fitted[i] {
            continue;
        }
        let t = truth[i];
        if r.nodes.q160[i] <= t && t <= r.nodes.q840[i] {
            c68 += 1;
        }
        if r.nodes.q025[i] <= t && t <= r.nodes.q975[i] {
            c95 += 1;
        }
        se += (r.nodes.mean[i] - t).powi(2);
        n += 1;
    }
    (
        c68 as f64 / n as f64,
        c95 as f64 / n as f64,
        (se / n as f64).sqrt(),
        n,
    )
}

fn rms_local(truth: &[f64], v: &[f64], reference: usize) -> f64 {
    let (mut se, mut n) = (0.0, 0);
    for i in 0..truth.len() {
        if i != reference && v[i].is_finite() {
            se += (v[i] - truth[i]).powi(2);
            n += 1;
        }
    }
    (se / n as f64).sqrt()
}

fn report(label: &str, r: &FitResult, truth: &[f64], reference: usize) {
    let s = &r.summary;
    let (c68, c95, rms, n) = coverage(r, truth, reference);
    println!(
        "== {label}: model {} method {:?}",
        s.model.name, s.settings.method
    );
    println!(
        "   graph: {} nodes, {} edges {:?}, cycles {}, components {}",
        s.graph.n_nodes,
        s.graph.n_usable_edges,
        s.graph.edges_by_kind,
        s.graph.n_independent_cycles,
        s.graph.n_components
    );
    println!(
        "   warm start: {:.3} s, {} iterations, |g| {:.2e}, objective {:.3}",
        s.warm_start.time_s,
        s.warm_start.iterations,
        s.warm_start.grad_norm,
        s.warm_start.objective
    );
    println!(
        "   laplace: {:.3} s, {} Newton steps, |g| {:.2e}, dim {}, nnz(H) {}, nnz(L) {}",
        s.laplace.time_s,
        s.laplace.newton_steps,
        s.laplace.grad_norm,
        s.laplace.dim,
        s.laplace.nnz_hessian,
        s.laplace.nnz_factor
    );
    if let Some(ss) = &s.sampler {
        println!(
            "   nuts: {:.2} s wall ({} chains x {} tune + {} draws), min bulk ESS {:.0}, min tail ESS {:.0}, max R-hat {:.4}, divergences {}, min ESS/s {:.0}",
            ss.time_s, ss.settings.chains, ss.settings.tune, ss.settings.draws, ss.min_ess_bulk, ss.min_ess_tail, ss.max_rhat, ss.divergences, ss.min_ess_bulk_per_s
        );
        for c in &ss.chains {
            println!(
                "     chain: step {:.3}, mean depth {:.2}, grads/draw {:.1}, E-BFMI {:.2}, div {}",
                c.step_size, c.mean_tree_depth, c.mean_gradients, c.ebfmi, c.divergences
            );
        }
    }
    for h in &s.hypers {
        println!(
            "   hyper {}: {:.3} ± {:.3} [{:.3}, {:.3}] rhat {:.4} ess {:.0}",
            h.name, h.mean, h.sd, h.q025, h.q975, h.rhat, h.ess_bulk
        );
    }
    println!(
        "   ppc: rms z {:.3}, |z|>3 {:.4}, triangles {} (fail {:.4}), outliers {}",
        s.ppc.residual_rms,
        s.ppc.frac_abs_gt3,
        s.ppc.n_triangles,
        s.ppc.closure_frac_failed,
        s.ppc.outliers.len()
    );
    println!("   truth: {n} spaxels, rms {rms:.3} km/s, coverage 68% {c68:.3}, 95% {c95:.3}");
    println!("   warm start termination: {}", s.warm_start.termination);
    println!("   warnings: {:?}", s.warnings);
}

#[test]
#[ignore]
fn manga_size_measurements() {
    let which = std::env::var("VELMAP_BENCH").unwrap_or_else(|_| "all".into());
    let synth = synthetic_graph(&SynthConfig::default(), 7);
    let g = &synth.graph;
    let local = initial_map(g);
    println!(
        "local (min-variance vector addition) rms {:.3} km/s",
        rms_local(&synth.v_true, &local, g.reference)
    );
    let gaussian = ModelSpec::builtin("gaussian").unwrap();
    let robust = ModelSpec::builtin("robust").unwrap();
    if which == "all" || which.contains("lap") {
        for spec in [&gaussian, &robust] {
            let cfg = FitConfig {
                method: Method::Laplace,
                ..Default::default()
            };
            let r = fit(g, spec, None, &cfg, None).unwrap();
            report("laplace", &r, &synth.v_true, g.reference);
        }
    }
    if which.contains("calib") {
        // Coverage of the Laplace approximation under variants of the simulated errors.
        for (label, sc) in [
            (
                "exact sigma, no shared noise",
                SynthConfig {
                    sigma_dof: 1e6,
                    sigma_bias: 1.0,
                    shared_fraction: 0.0,
                    ..Default::default()
                },
            ),
            (
                "exact sigma, shared 0.35",
                SynthConfig {
                    sigma_dof: 1e6,
                    sigma_bias: 1.0,
                    ..Default::default()
                },
            ),
            ("default synth", SynthConfig::default()),
        ] {
            let sy = synthetic_graph(&sc, 7);
            let mut gshared = robust.clone();
            gshared.name = "gaussian+shared(s,tau learnt)".into();
            gshared.likelihood = velmap::global::model::Likelihood::Gaussian;
            let mut t8 = robust.clone();
            t8.name = "robust nu=8".into();
            t8.likelihood = velmap::global::model::Likelihood::StudentT { nu: 8.0 };
            for spec in [&gaussian, &robust, &gshared, &t8] {
                let cfg = FitConfig {
                    method: Method::Laplace,
                    ..Default::default()
                };
                let r = fit(&sy.graph, spec, None, &cfg, None).unwrap();
                let (c68, c95, rms, _) = coverage(&r, &sy.v_true, sy.graph.reference);
                let hy: Vec<String> = r
                    .summary
                    .hypers
                    .iter()
                    .map(|h| format!("{}={:.3}", h.name, h.q500))
                    .collect();
                println!(
                    "calib [{label}] {}: rms {rms:.2}, cov68 {c68:.3}, cov95 {c95:.3}, {hy:?}",
                    spec.name
                );
            }
        }
    }
    if which == "all" || which.contains("gauss") {
        for (integ, ta, jit) in [
            (Integrator::Leapfrog, 0.8, 0.0),
            (Integrator::Leapfrog, 0.65, 0.0),
            (Integrator::ExactNormal, 0.8, 0.5),
        ] {
            let mut cfg = FitConfig::default();
            cfg.nuts.integrator = integ;
            cfg.nuts.target_accept = ta;
            cfg.nuts.step_jitter = jit;
            let r = fit(g, &gaussian, None, &cfg, None).unwrap();
            report(
                &format!("nuts gaussian {integ:?} target_accept {ta} jitter {jit}"),
                &r,
                &synth.v_true,
                g.reference,
            );
        }
    }
    if which == "all" || which.contains("robust") {
        let cfg = FitConfig::default();
        let r = fit(g, &robust, None, &cfg, None).unwrap();
        report("nuts robust (default)", &r, &synth.v_true, g.reference);
    }
    if which == "all" || which.contains("smooth") {
        let cfg = FitConfig::default();
        let r = fit(g, &ModelSpec::builtin("smooth").unwrap(), None, &cfg, None).unwrap();
        report("nuts smooth", &r, &synth.v_true, g.reference);
    }
    if which == "all" || which.contains("corrupt") {
        let sc = SynthConfig {
            corrupt_fraction: 0.05,
            ..Default::default()
        };
        let bad = synthetic_graph(&sc, 7);
        let n_bad = bad.corrupted.iter().filter(|&&b| b).count();
        println!("corrupted edges: {n_bad} of {}", bad.graph.edges.len());
        for spec in [&gaussian, &robust] {
            let cfg = FitConfig::default();
            let r = fit(&bad.graph, spec, None, &cfg, None).unwrap();
            report(
                &format!("corrupted 5% {}", spec.name),
                &r,
                &bad.v_true,
                bad.graph.reference,
            );
            let flagged: std::collections::HashSet<usize> =
                r.summary.ppc.outliers.iter().map(|o| o.edge).collect();
            let hit = bad
                .corrupted
                .iter()
                .enumerate()
                .filter(|(k, &b)| b && flagged.contains(k))
                .count();
            println!(
                "   flagged {} edges, of which corrupted {hit} of {n_bad}",
                flagged.len()
            );
        }
    }
}

/// Microseconds per call of `f`: the minimum over 30 rounds of 100 calls (robust to load).
fn us_per_call(mut f: impl FnMut()) -> f64 {
    (0..30)
        .map(|_| {
            let t = std::time::Instant::now();
            for _ in 0..100 {
                f();
            }
            t.elapsed().as_secs_f64() * 1e4
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
#[ignore]
fn logp_timing() {
    let synth = synthetic_graph(&SynthConfig::default(), 7);
    for name in ["gaussian", "robust", "smooth"] {
        let spec = ModelSpec::builtin(name).unwrap();
        let m = velmap::global::model::Model::new(&spec, &synth.graph).unwrap();
        let th = m.initial_theta(&initial_map(&synth.graph));
        let mut g = vec![0.0; th.len()];
        let mut sc = velmap::global::model::Scratch::default();
        let t = us_per_call(|| {
            m.logp_grad_with(&th, &mut g, &mut sc);
        });
        println!("{name}: logp_grad {t:.1} us");
        let f = velmap::global::laplace::fisher_factor(&m, &th).unwrap();
        let z: Vec<f64> = (0..th.len()).map(|i| (i as f64).sin()).collect();
        let (mut out, mut work) = (vec![0.0; th.len()], vec![0.0; th.len()]);
        let t = us_per_call(|| f.unwhiten(&th, &z, &mut out, &mut work));
        let t2 = us_per_call(|| f.whiten_grad(&z, &mut g));
        println!(
            "{name}: unwhiten {t:.1} us, whiten_grad {t2:.1} us (nnz(L) {})",
            f.nnz_l()
        );
    }
}

/// The Laplace fit of the default model on a MUSE-size synthetic graph (hexagon of radius 186
/// spaxels, ≈ 90 000 nodes, the default edge sets, the S/N profile stretched with the
/// radius): the timing of issue 5's "Laplace fit on a MUSE-size cube at most 2 minutes",
/// given the edges.
#[test]
#[ignore]
fn laplace_muse_size() {
    let t = std::time::Instant::now();
    let synth = synthetic_graph(
        &SynthConfig {
            radius_spaxels: 186.0,
            snr_scale_spaxels: 25.0 * 186.0 / 32.0,
            ..SynthConfig::default()
        },
        7,
    );
    let g = &synth.graph;
    println!(
        "synthetic graph: {} nodes, {} edges in {:.1} s",
        g.nodes.len(),
        g.edges.len(),
        t.elapsed().as_secs_f64()
    );
    let spec = ModelSpec::builtin("robust").unwrap();
    let cfg = FitConfig {
        method: Method::Laplace,
        ..Default::default()
    };
    let r = fit(g, &spec, None, &cfg, None).unwrap();
    println!("timings {:?}", r.summary.timings);
    report("laplace MUSE-size", &r, &synth.v_true, g.reference);
}
