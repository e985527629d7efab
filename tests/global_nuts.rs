//! Global fit: NUTS against the exact posterior of the `gaussian` model, the Laplace
//! approximation against it, and determinism under a fixed seed whatever the thread count.

use nalgebra::{DMatrix, DVector};
use velmap::global::model::ModelSpec;
use velmap::global::synth::{synthetic_graph, SynthConfig};
use velmap::global::{fit, FitConfig, Method};

/// Exact posterior of the gaussian model (flat prior, v_ref = 0): precision H = Σ_e (1/σ²)
/// (e_b − e_a)(e_b − e_a)ᵀ over the non-reference nodes, mean H⁻¹ Σ_e (dv/σ²)(e_b − e_a).
fn exact(g: &velmap::global::graph::Graph) -> (Vec<f64>, Vec<f64>) {
    let n = g.nodes.len();
    let idx = |i: usize| {
        if i == g.reference {
            None
        } else if i < g.reference {
            Some(i)
        } else {
            Some(i - 1)
        }
    };
    let mut h = DMatrix::<f64>::zeros(n - 1, n - 1);
    let mut b = DVector::<f64>::zeros(n - 1);
    for e in &g.edges {
        let w = 1.0 / (e.sigma_kms * e.sigma_kms);
        let (ia, ib) = (idx(e.a), idx(e.b));
        if let Some(i) = ib {
            h[(i, i)] += w;
            b[i] += w * e.dv_kms;
        }
        if let Some(i) = ia {
            h[(i, i)] += w;
            b[i] -= w * e.dv_kms;
        }
        if let (Some(i), Some(j)) = (ia, ib) {
            h[(i, j)] -= w;
            h[(j, i)] -= w;
        }
    }
    let chol = h.cholesky().expect("connected graph");
    let mean = chol.solve(&b);
    let cov = chol.inverse();
    let mut m = vec![0.0; n];
    let mut sd = vec![0.0; n];
    for i in 0..n {
        if let Some(k) = idx(i) {
            m[i] = mean[k];
            sd[i] = cov[(k, k)].sqrt();
        }
    }
    (m, sd)
}

fn small() -> velmap::global::synth::Synth {
    synthetic_graph(
        &SynthConfig {
            radius_spaxels: 5.0,
            ..Default::default()
        },
        5,
    )
}

#[test]
fn nuts_matches_the_exact_gaussian_posterior() {
    let s = small();
    let (m, sd) = exact(&s.graph);
    let spec = ModelSpec::builtin("gaussian").unwrap();
    let mut cfg = FitConfig::default();
    cfg.nuts.tune = 500;
    cfg.nuts.seed = 3;
    let r = fit(&s.graph, &spec, None, &cfg, None).unwrap();
    let (mut n, mut ok_mean, mut worst_sd): (usize, usize, f64) = (0, 0, 0.0);
    for i in 0..m.len() {
        if i == s.graph.reference {
            assert_eq!(r.nodes.mean[i], 0.0);
            continue;
        }
        n += 1;
        let z = (r.nodes.mean[i] - m[i]) / r.nodes.mcse_mean[i];
        if z.abs() <= 4.0 {
            ok_mean += 1;
        }
        worst_sd = worst_sd.max((r.nodes.sd[i] / sd[i] - 1.0).abs());
    }
    assert!(
        ok_mean as f64 >= 0.99 * n as f64,
        "{ok_mean} of {n} means within 4 MCSE"
    );
    assert!(worst_sd < 0.10, "worst relative sd error {worst_sd}");
    let ss = r.summary.sampler.as_ref().unwrap();
    assert_eq!(ss.divergences, 0);
    assert!(ss.max_rhat < 1.01, "max R-hat {}", ss.max_rhat);
}

#[test]
fn laplace_is_exact_for_the_gaussian_model() {
    let s = small();
    let (m, sd) = exact(&s.graph);
    let spec = ModelSpec::builtin("gaussian").unwrap();
    let cfg = FitConfig {
        method: Method::Laplace,
        ..Default::default()
    };
    let r = fit(&s.graph, &spec, None, &cfg, None).unwrap();
    for i in 0..m.len() {
        assert!(
            (r.nodes.mean[i] - m[i]).abs() < 1e-6,
            "node {i}: {} vs {}",
            r.nodes.mean[i],
            m[i]
        );
        assert!(
            (r.nodes.sd[i] - sd[i]).abs() < 1e-8 * sd[i].max(1.0),
            "node {i}: sd {} vs {}",
            r.nodes.sd[i],
            sd[i]
        );
    }
    // Symmetric Gaussian quantiles.
    let i = (s.graph.reference + 1) % m.len();
    assert!(((r.nodes.q975[i] - r.nodes.mean[i]) - 1.959964 * sd[i]).abs() < 1e-4 * sd[i]);
}

/// The gaussian model plus a per-spaxel systematic offset σ_sys: the edges' posterior of w is
/// unchanged, so v_i − v_ref has exact variance sd_i² + 2 σ_sys²; Laplace's sd and NUTS's
/// post-hoc draws must both give it.
#[test]
fn systematic_offset_widens_laplace_and_nuts_alike() {
    let s = small();
    let (m, sd) = exact(&s.graph);
    let mut spec = ModelSpec::builtin("gaussian").unwrap();
    let sys = 5.0;
    spec.shared_noise.sys_kms = sys;
    let lap = fit(
        &s.graph,
        &spec,
        None,
        &FitConfig {
            method: Method::Laplace,
            ..Default::default()
        },
        None,
    )
    .unwrap();
    let mut cfg = FitConfig::default();
    cfg.nuts.tune = 500;
    cfg.nuts.seed = 5;
    let nuts = fit(&s.graph, &spec, None, &cfg, None).unwrap();
    let (mut n, mut worst): (usize, f64) = (0, 0.0);
    for i in 0..m.len() {
        if i == s.graph.reference {
            continue;
        }
        n += 1;
        let want = (sd[i] * sd[i] + 2.0 * sys * sys).sqrt();
        assert!(
            (lap.nodes.mean[i] - m[i]).abs() < 1e-6,
            "node {i}: Laplace mean"
        );
        assert!(
            (lap.nodes.sd[i] - want).abs() < 1e-8 * want,
            "node {i}: Laplace sd {} vs {want}",
            lap.nodes.sd[i]
        );
        worst = worst.max((nuts.nodes.sd[i] / want - 1.0).abs());
    }
    assert!(n > 10);
    assert!(worst < 0.10, "worst relative NUTS sd error {worst}");
}

#[test]
fn same_seed_same_draws_whatever_the_thread_count() {
    let s = synthetic_graph(
        &SynthConfig {
            radius_spaxels: 4.0,
            ..Default::default()
        },
        9,
    );
    let spec = ModelSpec::builtin("robust").unwrap();
    let mut cfg = FitConfig::default();
    cfg.nuts.tune = 200;
    cfg.nuts.draws = 100;
    cfg.nuts.seed = 42;
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| fit(&s.graph, &spec, None, &cfg, None).unwrap())
    };
    let a = run(1);
    let b = run(3);
    assert_eq!(a.draws.velocities, b.draws.velocities);
    assert_eq!(a.draws.hypers, b.draws.hypers);
    assert_eq!(a.nodes.mean, b.nodes.mean);
    cfg.nuts.seed = 43;
    let c = pool_free(&s.graph, &spec, &cfg);
    assert_ne!(a.draws.velocities, c.draws.velocities);
}

fn pool_free(
    g: &velmap::global::graph::Graph,
    spec: &ModelSpec,
    cfg: &FitConfig,
) -> velmap::global::FitResult {
    fit(g, spec, None, cfg, None).unwrap()
}
