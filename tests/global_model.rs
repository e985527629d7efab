//! Global fit: graph construction, edge files, model files, and the analytic gradient of
//! every model against finite differences.

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use velmap::global::graph::{
    base_pairs, edge_pairs, Edge, EdgeKind, EdgeSetConfig, Graph, Node, WithinPatchPairs,
};
use velmap::global::initial_map;
use velmap::global::model::{Model, ModelSpec};
use velmap::global::synth::{synthetic_graph, SynthConfig};

fn small() -> velmap::global::synth::Synth {
    synthetic_graph(
        &SynthConfig {
            radius_spaxels: 6.0,
            corrupt_fraction: 0.05,
            ..Default::default()
        },
        3,
    )
}

/// Central finite differences of the log density along every coordinate.
fn check_gradient(name: &str) {
    check_gradient_of(name, &ModelSpec::builtin(name).unwrap());
}

fn check_gradient_of(name: &str, spec: &ModelSpec) {
    let s = small();
    let model = Model::new(spec, &s.graph).unwrap();
    let mut th = model.initial_theta(&initial_map(&s.graph));
    // Move away from any special point: velocities ± 20 km/s, ζ, hyperparameters ± 0.3.
    let mut rng = rand::rngs::StdRng::seed_from_u64(11);
    for (i, t) in th.iter_mut().enumerate() {
        let z: f64 = StandardNormal.sample(&mut rng);
        *t += if i < model.active.len() - 1 {
            20.0 * z
        } else {
            0.3 * z
        };
    }
    let mut g = vec![0.0; th.len()];
    model.logp_grad(&th, &mut g);
    let mut scratch = vec![0.0; th.len()];
    let mut worst: f64 = 0.0;
    for i in 0..th.len() {
        let h = 1e-5 * th[i].abs().max(1.0);
        let mut p = th.clone();
        p[i] += h;
        let fp = model.logp_grad(&p, &mut scratch);
        p[i] -= 2.0 * h;
        let fm = model.logp_grad(&p, &mut scratch);
        let fd = (fp - fm) / (2.0 * h);
        let err = (fd - g[i]).abs() / (g[i].abs().max(1e-2));
        worst = worst.max(err);
        assert!(
            err < 1e-4,
            "{name}: coordinate {i}: analytic {} vs finite difference {fd}",
            g[i]
        );
    }
    assert!(worst.is_finite());
}

#[test]
fn gradient_gaussian_matches_finite_differences() {
    check_gradient("gaussian");
}

#[test]
fn gradient_robust_matches_finite_differences() {
    check_gradient("robust");
}

#[test]
fn gradient_smooth_matches_finite_differences() {
    check_gradient("smooth");
}

/// The sampled shared offsets η = ω ζ with ω² = (s c)² + σ_sys²: the ln s derivative of ω
/// with σ_sys alone (φ = 0, ω independent of s), with φ alone, and with both.
#[test]
fn gradient_smooth_with_systematic_offsets_matches_finite_differences() {
    let base = ModelSpec::builtin("smooth").unwrap();
    for (phi, sys) in [(0.0, 5.0), (0.3, 0.0), (0.3, 40.0)] {
        let mut spec = base.clone();
        spec.shared_noise.fraction = phi;
        spec.shared_noise.sys_kms = sys;
        check_gradient_of(&format!("smooth phi {phi} sys {sys}"), &spec);
    }
}

/// `robust` with the error-scale modulation by edge kind and S/N switched on.
fn modulated(likelihood: Option<velmap::global::model::Likelihood>) -> ModelSpec {
    let mut spec = ModelSpec::builtin("robust").unwrap();
    spec.error_model.modulation.by_kind = true;
    spec.error_model.modulation.by_snr = true;
    if let Some(l) = likelihood {
        spec.likelihood = l;
    }
    spec
}

#[test]
fn gradient_with_scale_modulation_matches_finite_differences() {
    check_gradient_of("robust + modulation", &modulated(None));
    check_gradient_of(
        "gaussian edges + modulation",
        &modulated(Some(velmap::global::model::Likelihood::Gaussian)),
    );
}

/// The modulation adds three log ratios and one slope after ln s, and is refused where its
/// likelihood would not be the precomputed one (a learnt or non-zero floor, a fixed scale)
/// or with the spatial prior.
#[test]
fn scale_modulation_layout_and_refusals() {
    let s = small();
    let r = Model::new(&ModelSpec::builtin("robust").unwrap(), &s.graph).unwrap();
    let m = Model::new(&modulated(None), &s.graph).unwrap();
    assert_eq!(m.dim(), r.dim() + 4);
    let names: Vec<&str> = m
        .hyper_values(&vec![0.0; m.dim()])
        .iter()
        .map(|h| h.0)
        .collect();
    assert_eq!(
        names,
        [
            "scale",
            "scale_ratio_centre",
            "scale_ratio_neighbour",
            "scale_ratio_network",
            "scale_snr_slope"
        ]
    );
    let text = include_str!("../models/global/robust.toml").replacen(
        "[shared_noise]",
        "[error_model.modulation]\nby_snr = true\n\n[shared_noise]",
        1,
    );
    let ok = ModelSpec::parse(&text, std::path::Path::new("mod.toml")).unwrap();
    assert!(ok.error_model.modulation.by_snr && !ok.error_model.modulation.by_kind);
    assert_eq!(ok.error_model.modulation.prior_sd, 0.5);
    for bad in [
        text.replace("by_snr = true", "by_snr = true\nprior_sd = 0.0"),
        text.replace(
            "floor_kms = { prior = \"fixed\", value = 0.0 }",
            "floor_kms = { prior = \"fixed\", value = 2.0 }",
        ),
        text.replace(
            "scale = { prior = \"lognormal\", mu = 0.0, sigma = 0.5 }",
            "scale = { prior = \"fixed\", value = 1.0 }",
        ),
    ] {
        assert_ne!(bad, text, "the test's replacement must apply");
        let e = ModelSpec::parse(&bad, std::path::Path::new("bad.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains("modulation"), "{e}");
    }
}

/// Cycle closures identify the modulation: edges simulated with known per-group ratios and
/// S/N slope (Gaussian errors, the model exactly right) give them back within a few
/// posterior sds, and a model without modulation cannot describe them (its single s is a
/// compromise between the groups).
#[test]
fn scale_modulation_recovers_known_ratios_and_slope() {
    use velmap::global::model::modulation::{group, snr_covariate};
    let mut syn = synthetic_graph(
        &SynthConfig {
            radius_spaxels: 16.0,
            snr_scale_spaxels: 12.0,
            ..Default::default()
        },
        5,
    );
    let (s_true, gamma, beta) = (0.9f64, [1.5f64.ln(), 0.7f64.ln(), 1.2f64.ln()], -0.4f64);
    let mut rng = rand::rngs::StdRng::seed_from_u64(17);
    let g = &mut syn.graph;
    for e in g.edges.iter_mut() {
        if !(e.sigma_kms.is_finite() && e.dv_kms.is_finite()) {
            continue;
        }
        let k = group(e.kind) as usize;
        let x = snr_covariate(g.nodes[e.a].snr, g.nodes[e.b].snr);
        let lg = if k > 0 { gamma[k - 1] } else { 0.0 } + beta * x;
        let z: f64 = StandardNormal.sample(&mut rng);
        e.dv_kms = syn.v_true[e.b] - syn.v_true[e.a] + s_true * e.sigma_kms * lg.exp() * z;
    }
    let mut spec = modulated(Some(velmap::global::model::Likelihood::Gaussian));
    spec.shared_noise.fraction = 0.0;
    spec.shared_noise.sys_kms = 0.0;
    spec.error_model.sigma_prior_dof = 0.0;
    let cfg = velmap::global::FitConfig {
        method: velmap::global::Method::Laplace,
        ..Default::default()
    };
    let fit = velmap::global::fit(&syn.graph, &spec, None, &cfg, None).unwrap();
    let h = |name: &str| {
        fit.summary
            .hypers
            .iter()
            .find(|h| h.name == name)
            .unwrap()
            .clone()
    };
    let truth = [
        ("scale", s_true),
        ("scale_ratio_centre", gamma[0].exp()),
        ("scale_ratio_neighbour", gamma[1].exp()),
        ("scale_ratio_network", gamma[2].exp()),
        ("scale_snr_slope", beta),
    ];
    for (name, t) in truth {
        let hs = h(name);
        assert!(
            (hs.mean - t).abs() < 4.0 * hs.sd + 0.02,
            "{name}: {} ± {} against the true {t}",
            hs.mean,
            hs.sd
        );
    }
    // The slope is measured, not left at its prior: its sd is well below the prior's 0.5.
    assert!(h("scale_snr_slope").sd < 0.15, "{:?}", h("scale_snr_slope"));
}

/// Coherent η (`shared_noise.correlation_length_spaxels`): near the reference the η part of
/// v_i = w_i − η_i + η_ref has variance ω_i² + ω_ref² − 2ρ ω_i ω_ref, so the Laplace sd
/// there falls below the independent-η sd by exactly that term, far away it does not
/// change, and the Laplace draws (made through the field) have the analytic spread.
#[test]
fn coherent_eta_reduce_the_variance_near_the_reference_only() {
    let s = synthetic_graph(
        &SynthConfig {
            radius_spaxels: 16.0,
            ..Default::default()
        },
        3,
    );
    let mut spec = ModelSpec::builtin("robust").unwrap();
    spec.shared_noise.sys_kms = 10.0;
    let cfg = velmap::global::FitConfig {
        method: velmap::global::Method::Laplace,
        nuts: velmap::global::nuts::NutsConfig {
            draws: 4000,
            ..Default::default()
        },
        ..Default::default()
    };
    let white = velmap::global::fit(&s.graph, &spec, None, &cfg, None).unwrap();
    spec.shared_noise.correlation_length_spaxels =
        velmap::global::model::CorrelationLength::Spaxels(1.92);
    let coh = velmap::global::fit(&s.graph, &spec, None, &cfg, None).unwrap();
    let model = Model::new(&spec, &s.graph).unwrap();
    let r = s.graph.reference;
    let (rx, ry) = (s.graph.nodes[r].x, s.graph.nodes[r].y);
    let (mut near, mut far) = (0, 0);
    for (k, &i) in model.active.iter().enumerate() {
        if i == r {
            continue;
        }
        let d = ((s.graph.nodes[i].x - rx).powi(2) + (s.graph.nodes[i].y - ry).powi(2)).sqrt();
        let (sw, sc) = (white.nodes.sd[i], coh.nodes.sd[i]);
        if d <= 1.0 {
            near += 1;
            assert!(sc < 0.9 * sw, "node {i} at D = {d}: {sc} against {sw}");
        }
        if model.posthoc_correlation(k, model.ref_active) == 0.0 {
            far += 1;
            assert!(
                (sc - sw).abs() < 1e-6 * sw,
                "node {i} at D = {d}: {sc} against {sw}"
            );
        }
        // The draws: their sd is the analytic one (4000 draws: 1.1% sampling error).
        let col: Vec<f64> = (0..coh.draws.n_draws * coh.draws.n_chains)
            .map(|t| coh.draws.velocities[t * coh.draws.nodes.len() + k])
            .collect();
        let mean = col.iter().sum::<f64>() / col.len() as f64;
        let sd =
            (col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (col.len() - 1) as f64).sqrt();
        assert!(
            (sd / sc - 1.0).abs() < 0.06,
            "node {i}: draws sd {sd} against {sc}"
        );
    }
    assert!(near >= 4 && far >= 20, "near {near}, far {far}");
    let e = ModelSpec::parse(
        &include_str!("../models/global/smooth.toml").replacen(
            "[shared_noise]",
            "[shared_noise]\ncorrelation_length_spaxels = 2.0",
            1,
        ),
        std::path::Path::new("coh.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("coh.toml") && e.contains("correlation_length"),
        "{e}"
    );
}

#[test]
fn systematic_offset_enters_omega_in_quadrature_unscaled_by_s() {
    let s = small();
    let mut spec = ModelSpec::builtin("robust").unwrap();
    spec.shared_noise.fraction = 0.2;
    spec.shared_noise.sys_kms = 0.0;
    let m0 = Model::new(&spec, &s.graph).unwrap();
    spec.shared_noise.sys_kms = 5.0;
    let m5 = Model::new(&spec, &s.graph).unwrap();
    for k in 0..m0.active.len() {
        for sc in [0.4, 1.0, 2.0] {
            let (w0, d0) = m0.omega(k, sc);
            let (w5, d5) = m5.omega(k, sc);
            assert!(
                (w5 * w5 - w0 * w0 - 25.0).abs() < 1e-9 * w5 * w5,
                "node {k}"
            );
            // ω0 ∝ s, so dω0/d ln s = ω0; σ_sys adds no s dependence: ω5 dω5 = ω0 dω0.
            assert!((d0 - w0).abs() < 1e-12 * w0.max(1.0));
            assert!((w5 * d5 - w0 * d0).abs() < 1e-9 * (w0 * d0).max(1.0));
        }
    }
    let e = ModelSpec::parse(
        &include_str!("../models/global/robust.toml").replace("sys_kms = 5.0", "sys_kms = -1.0"),
        std::path::Path::new("neg.toml"),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("sys_kms"), "{e}");
}

#[test]
fn layouts_match_the_models() {
    let s = small();
    let m = s.graph.nodes.len();
    let g = Model::new(&ModelSpec::builtin("gaussian").unwrap(), &s.graph).unwrap();
    assert_eq!(
        g.dim(),
        m - 1,
        "gaussian: one velocity per non-reference spaxel, no hyperparameters"
    );
    let r = Model::new(&ModelSpec::builtin("robust").unwrap(), &s.graph).unwrap();
    assert_eq!(
        r.dim(),
        m,
        "robust: velocities + ln s (the floor is fixed at 0)"
    );
    assert!(r.eta_posthoc());
    let sm = Model::new(&ModelSpec::builtin("smooth").unwrap(), &s.graph).unwrap();
    assert_eq!(
        sm.dim(),
        (m - 1) + m + 2,
        "smooth: velocities + zeta + ln s, ln lambda"
    );
    assert!(!sm.car_pairs.is_empty());
}

#[test]
fn model_files_parse_and_bad_ones_are_named() {
    for n in ModelSpec::builtin_names() {
        let spec = ModelSpec::builtin(n).unwrap();
        assert_eq!(spec.name, n);
    }
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(&p, "name = \"x\"\n[likelihood]\nfamily = \"cauchy\"\n").unwrap();
    let e = ModelSpec::load(p.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml"), "{e}");
    let e = ModelSpec::load("nonesuch").unwrap_err().to_string();
    assert!(e.contains("gaussian, robust, realistic, smooth"), "{e}");
    // A user's copy of a built-in model loads from its path.
    let p2 = dir.path().join("mine.toml");
    std::fs::write(
        &p2,
        include_str!("../models/global/robust.toml").replace("nu = 4.0", "nu = 6.0"),
    )
    .unwrap();
    let spec = ModelSpec::load(p2.to_str().unwrap()).unwrap();
    assert_eq!(
        spec.likelihood,
        velmap::global::model::Likelihood::StudentT { nu: 6.0 }
    );
}

#[test]
fn edge_sets_are_switchable_and_distinct() {
    let s = small();
    let pos: Vec<(f64, f64)> = s.graph.nodes.iter().map(|n| (n.x, n.y)).collect();
    let patch: Vec<usize> = s.graph.nodes.iter().map(|n| n.patch.unwrap()).collect();
    let centre = s.graph.reference;
    let snr: Vec<f64> = s.graph.nodes.iter().map(|n| n.snr).collect();
    let only = |f: fn(&mut EdgeSetConfig)| {
        let mut c = EdgeSetConfig {
            spaxel_anchor: false,
            anchor_centre: false,
            anchor_anchor: false,
            spaxel_centre: false,
            spaxel_neighbour: false,
            neighbour_k: 4,
            neighbour_min_distance: 1.0,
            bright_min_distance: 0.0,
            within_patch: false,
            ..EdgeSetConfig::default()
        };
        f(&mut c);
        base_pairs(&pos, &snr, &s.anchors, centre, &patch, &c)
    };
    let n = pos.len();
    let na = s
        .anchors
        .iter()
        .collect::<std::collections::HashSet<_>>()
        .len();
    assert_eq!(na, 9, "nine distinct anchors");
    assert_eq!(only(|c| c.spaxel_anchor = true).len(), n - na);
    assert_eq!(only(|c| c.anchor_centre = true).len(), na - 1);
    // All pairs of the nine when anchor-centre is off.
    assert_eq!(only(|c| c.anchor_anchor = true).len(), na * (na - 1) / 2);
    assert_eq!(only(|c| c.spaxel_centre = true).len(), n - na);
    let nb = only(|c| c.spaxel_neighbour = true);
    assert!(nb
        .iter()
        .all(|&(a, b, k)| k == EdgeKind::SpaxelNeighbour && patch[a] == patch[b] && a < b));
    assert!(
        nb.len() >= n && nb.len() <= 4 * n / 2 + n,
        "k = 4 gives about 2 edges per spaxel: {}",
        nb.len()
    );
    // Neighbours beyond the noise-correlation length: every edge at least 4 spaxels long.
    let far = only(|c| {
        c.spaxel_neighbour = true;
        c.neighbour_min_distance = 4.0;
    });
    let dist = |a: usize, b: usize| (pos[a].0 - pos[b].0).hypot(pos[a].1 - pos[b].1);
    assert!(far.iter().all(|&(a, b, _)| dist(a, b) >= 4.0 - 1e-9));
    assert!(!far.is_empty(), "some neighbours at distance >= 4");
    // Nearest first: a spaxel's shortest far edge is as short as its patch allows.
    assert!(
        far.iter().any(|&(a, b, _)| dist(a, b) < 4.0 + 1e-9),
        "some far neighbours at exactly 4"
    );
    assert!(nb.iter().any(|&(a, b, _)| dist(a, b) < 1.5), "nearest at 1");
    // Default: each unordered pair once.
    let all = edge_pairs(
        &pos,
        &snr,
        &s.anchors,
        centre,
        &patch,
        &EdgeSetConfig::default(),
    );
    let mut keys: Vec<(usize, usize)> = all.iter().map(|&(a, b, _)| (a.min(b), a.max(b))).collect();
    keys.sort_unstable();
    let before = keys.len();
    keys.dedup();
    assert_eq!(before, keys.len());
    // Every pair within patches, streamed: Σ N_p (N_p − 1)/2 in total.
    let wp = WithinPatchPairs::new(&patch, Default::default());
    let total = wp.total();
    assert_eq!(wp.count(), total);
    let cfg = EdgeSetConfig {
        within_patch: true,
        ..Default::default()
    };
    let with = edge_pairs(&pos, &snr, &s.anchors, centre, &patch, &cfg);
    let base_in_patch = all
        .iter()
        .filter(|&&(a, b, _)| patch[a] == patch[b])
        .count();
    assert_eq!(with.len(), all.len() + total - base_in_patch);
}

#[test]
fn report_counts_components_cycles_and_masks() {
    let node = |x: f64| Node {
        x,
        y: 0.0,
        snr: 10.0,
        patch: None,
    };
    let e = |a, b| Edge {
        a,
        b,
        dv_kms: 1.0,
        sigma_kms: 5.0,
        n_bins_pass: 4,
        kind: EdgeKind::SpaxelNeighbour,
    };
    let mut bad = e(4, 5);
    bad.dv_kms = f64::NAN;
    // Triangle 0-1-2 plus a tail 2-3 (one cycle); 4-5 only through an unusable edge; 6-7 apart.
    let g = Graph {
        nodes: (0..8).map(|i| node(i as f64)).collect(),
        edges: vec![e(0, 1), e(1, 2), e(2, 0), e(2, 3), bad, e(6, 7)],
        reference: 0,
    };
    let r = g.report();
    assert_eq!(r.n_usable_edges, 5);
    assert_eq!(r.n_components, 4); // {0,1,2,3}, {4}, {5}, {6,7}
    assert_eq!(r.n_independent_cycles, 5 + 4 - 8);
    assert_eq!(r.reference_component_size, 4);
    let masked: Vec<usize> = r.masked.iter().map(|m| m.node).collect();
    assert_eq!(masked, vec![4, 5, 6, 7]);
    assert!(r.masked[0].reason.contains("no usable"));
    assert!(r.masked[2].reason.contains("not connected"));
    let model = Model::new(&ModelSpec::builtin("gaussian").unwrap(), &g).unwrap();
    assert_eq!(model.active, vec![0, 1, 2, 3]);
}

#[test]
fn edge_csv_round_trip() {
    let s = small();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("edges.csv");
    s.graph.write_csv(&p).unwrap();
    let g = Graph::read_csv(&p).unwrap();
    assert_eq!(g.reference, s.graph.reference);
    assert_eq!(g.nodes.len(), s.graph.nodes.len());
    assert_eq!(g.edges.len(), s.graph.edges.len());
    for (a, b) in g.edges.iter().zip(&s.graph.edges) {
        assert_eq!(
            (a.a, a.b, a.kind, a.n_bins_pass),
            (b.a, b.b, b.kind, b.n_bins_pass)
        );
        assert!((a.dv_kms - b.dv_kms).abs() <= 1e-12 * b.dv_kms.abs().max(1.0));
        assert!((a.sigma_kms - b.sigma_kms).abs() <= 1e-12 * b.sigma_kms);
    }
    for (a, b) in g.nodes.iter().zip(&s.graph.nodes) {
        assert_eq!((a.x, a.y, a.patch), (b.x, b.y, b.patch));
    }
    // Bad files: one sentence naming the file.
    std::fs::write(&p, "hello\n").unwrap();
    let e = Graph::read_csv(&p).unwrap_err().to_string();
    assert!(
        e.contains("edges.csv") && e.contains("not a velmap edge file"),
        "{e}"
    );
    std::fs::write(&p, "# reference=0\na,b,dv_kms,sigma_kms,n_bins_pass,kind,ax,ay,bx,by,a_snr,b_snr,a_patch,b_patch\n0,1,2.0\n").unwrap();
    let e = Graph::read_csv(&p).unwrap_err().to_string();
    assert!(e.contains("line 3") && e.contains("14 columns"), "{e}");
    let e = Graph::read_csv(&dir.path().join("missing.csv"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.csv"), "{e}");
}

#[test]
fn local_sigma_is_shrunk_towards_its_snr_prediction_by_bins_passed() {
    use velmap::global::graph::{Edge, EdgeKind, Graph, Node};
    // A star around node 0: node i has S/N 10, so every edge has S/N⁻² sum 0.01 + 0.01.
    let nodes: Vec<Node> = (0..6)
        .map(|i| Node {
            x: i as f64,
            y: 0.0,
            snr: 10.0,
            patch: Some(0),
        })
        .collect();
    let sig = [10.0, 20.0, 20.0, 20.0, 40.0];
    let bins = [2u32, 4, 4, 4, 8];
    let edges: Vec<Edge> = (0..5)
        .map(|k| Edge {
            a: 0,
            b: k + 1,
            dv_kms: 1.0,
            sigma_kms: sig[k],
            n_bins_pass: bins[k],
            kind: EdgeKind::SpaxelCentre,
        })
        .collect();
    let g = Graph {
        nodes,
        edges,
        reference: 0,
    };
    let mut spec = ModelSpec::builtin("robust").unwrap();
    let nu0 = spec.error_model.sigma_prior_dof;
    assert!(nu0 > 0.0, "the default model shrinks the local sigma");
    let m = Model::new(&spec, &g).unwrap();
    // a² = median of σ²/0.02 = 400/0.02, so σ_pred² = 400 for every edge.
    // Model edges are in their own (scrambled) order: graph_edge is the graph's index.
    for e in &m.edges {
        let k = e.graph_edge;
        let kk = bins[k] as f64 - 1.0;
        let want = (kk * sig[k] * sig[k] + nu0 * 400.0) / (kk + nu0);
        assert!(
            (e.sl2 - want).abs() < 1e-9 * want,
            "edge {k}: {} vs {want}",
            e.sl2
        );
    }
    // The 2-bin edge's tiny sigma moves most, the 8-bin edge's least.
    let moved = |k: usize| {
        let e = m.edges.iter().find(|e| e.graph_edge == k).unwrap();
        (e.sl2.sqrt() / sig[k]).ln().abs()
    };
    assert!(moved(0) > moved(4));
    spec.error_model.sigma_prior_dof = 0.0;
    let m0 = Model::new(&spec, &g).unwrap();
    for e in &m0.edges {
        let k = e.graph_edge;
        assert_eq!(e.sl2, sig[k] * sig[k], "nu0 = 0 keeps the local sigma");
    }
}

/// The precomputed fast path of the log density (`EdgeScale::Precomputed`, with the
/// Student-t sum taken as the logarithm of running products) gives the same value and
/// gradient as the per-edge reference formulas (`EdgeScale::General`).
#[test]
fn fast_edge_paths_match_the_general_formulas() {
    use velmap::global::model::{EdgeScale, HyperPrior};
    let s = small();
    // Gaussian edges with a learnt scale: the learnt-scale Gaussian branch.
    let mut gauss_s = ModelSpec::builtin("gaussian").unwrap();
    gauss_s.error_model.scale = HyperPrior::Lognormal {
        mu: 0.0,
        sigma: 0.5,
    };
    gauss_s.name = "gaussian-learnt-s".into();
    let specs = [
        ModelSpec::builtin("gaussian").unwrap(),
        ModelSpec::builtin("robust").unwrap(),
        gauss_s,
    ];
    for spec in &specs {
        let name = &spec.name;
        let fast = Model::new(spec, &s.graph).unwrap();
        let mut general = fast.clone();
        general.edge_scale = EdgeScale::General;
        let mut th = fast.initial_theta(&initial_map(&s.graph));
        let mut rng = rand::rngs::StdRng::seed_from_u64(5);
        for t in th.iter_mut() {
            // Residuals far into the Student-t's tails too (±300 km/s).
            let z: f64 = StandardNormal.sample(&mut rng);
            *t += 100.0 * z;
        }
        let (mut g1, mut g2) = (vec![0.0; th.len()], vec![0.0; th.len()]);
        let l1 = fast.logp_grad(&th, &mut g1);
        let l2 = general.logp_grad(&th, &mut g2);
        assert!(
            !matches!(fast.edge_scale, EdgeScale::General),
            "{name}: a fast path is in use"
        );
        assert!((l1 - l2).abs() < 1e-9 * l2.abs(), "{name}: {l1} vs {l2}");
        for (a, b) in g1.iter().zip(&g2) {
            assert!(
                (a - b).abs() <= 1e-9 * (1.0 + b.abs()),
                "{name}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn separate_modes_are_told_from_one_mode() {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    use velmap::global::{posterior_multimodal, unmixed};
    // Above the R̂ gate, so the shape decides.
    let multimodal = |c: &[&[f64]]| posterior_multimodal(c, unmixed(1.05, 1000.0, 1.01, 400.0));
    let mut rng = rand::rngs::StdRng::seed_from_u64(3);
    let mut chain = |mu: f64| -> Vec<f64> {
        (0..500)
            .map(|_| {
                let z: f64 = StandardNormal.sample(&mut rng);
                mu + z
            })
            .collect()
    };
    let one: Vec<Vec<f64>> = (0..4).map(|_| chain(0.0)).collect();
    let refs: Vec<&[f64]> = one.iter().map(|c| c.as_slice()).collect();
    assert!(!multimodal(&refs), "four chains in one mode");
    // Slow mixing within one mode: chain means 1 sd apart is still one mode.
    let slow: Vec<Vec<f64>> = [0.0, 1.0, -0.5, 0.5].iter().map(|&m| chain(m)).collect();
    let refs: Vec<&[f64]> = slow.iter().map(|c| c.as_slice()).collect();
    assert!(!multimodal(&refs), "offset chains, one mode");
    let two: Vec<Vec<f64>> = [0.0, 0.0, 12.0, 12.0].iter().map(|&m| chain(m)).collect();
    let refs: Vec<&[f64]> = two.iter().map(|c| c.as_slice()).collect();
    assert!(multimodal(&refs), "two chains per mode, 12 sd apart");
    // One chain hopping between the two modes.
    let mut hop = chain(0.0);
    hop.extend(chain(12.0));
    assert!(multimodal(&[hop.as_slice()]), "a gap within one chain");
}

/// A spaxel's neighbour edges go to spaxels at least `neighbour_min_distance` from it and
/// from each other, nearest first: where the axis spaxels on one side are missing, spaxel 0
/// picks (14, 10) but not the adjacent (14, 9), (14, 11), whose noise it shares. The edge set
/// is checked against the rule computed here by brute force, and differs from the rule
/// without the spacing (which would pick 0's four nearest).
#[test]
fn a_spaxels_neighbours_are_apart_from_each_other_too() {
    let pos: [(f64, f64); 7] = [
        (10.0, 10.0), // spaxel 0
        (14.0, 10.0), // 4
        (14.0, 9.0),  // √17, 1 from (14, 10)
        (14.0, 11.0), // √17, 1 from (14, 10)
        (10.0, 14.0), // 4
        (5.0, 10.0),  // 5
        (10.0, 4.0),  // 6
    ];
    let d2 = |a: usize, b: usize| (pos[a].0 - pos[b].0).powi(2) + (pos[a].1 - pos[b].1).powi(2);
    // The rule by brute force: each spaxel's nearest first (ties by index), at least `dmin`
    // from it and, when `apart`, from every pick before.
    let rule = |k: usize, dmin: f64, apart: bool| -> Vec<(usize, usize)> {
        let mut e = Vec::new();
        for i in 0..pos.len() {
            let mut c: Vec<usize> = (0..pos.len())
                .filter(|&j| j != i && d2(i, j) >= dmin * dmin - 1e-9)
                .collect();
            c.sort_by(|&a, &b| d2(i, a).total_cmp(&d2(i, b)).then(a.cmp(&b)));
            let mut picked: Vec<usize> = Vec::new();
            for j in c {
                if picked.len() < k
                    && (!apart || picked.iter().all(|&q| d2(j, q) >= dmin * dmin - 1e-9))
                {
                    picked.push(j);
                }
            }
            e.extend(picked.into_iter().map(|j| (i.min(j), i.max(j))));
        }
        e.sort_unstable();
        e.dedup();
        e
    };
    let cfg = EdgeSetConfig {
        spaxel_anchor: false,
        anchor_centre: false,
        anchor_anchor: false,
        spaxel_centre: false,
        spaxel_neighbour: true,
        neighbour_k: 4,
        neighbour_min_distance: 4.0,
        within_patch: false,
        ..EdgeSetConfig::default()
    };
    let edges = |cfg: &EdgeSetConfig| -> Vec<(usize, usize)> {
        let mut v: Vec<(usize, usize)> = edge_pairs(&pos, &[f64::NAN; 7], &[0], 0, &[0; 7], cfg)
            .into_iter()
            .map(|(a, b, _)| (a.min(b), a.max(b)))
            .collect();
        v.sort_unstable();
        v
    };
    assert_eq!(edges(&cfg), rule(4, 4.0, true));
    assert_ne!(
        rule(4, 4.0, true),
        rule(4, 4.0, false),
        "the spacing matters here"
    );
    // Spaxel 0 alone (k = 4 of 6 candidates): (14, 10), (10, 14), then (5, 10), (10, 4).
    let own: Vec<(usize, usize)> = rule(4, 4.0, true);
    assert!(own.contains(&(0, 5)) && own.contains(&(0, 6)), "{own:?}");
    // At distance 1 (independent noise) the rule is the nearest spaxels, as before.
    let near = EdgeSetConfig {
        neighbour_min_distance: 1.0,
        ..cfg
    };
    assert_eq!(edges(&near), rule(4, 1.0, false));
}

/// Bright pairs (both spectra at DER_SNR ≥ `bright_snr`) keep their neighbour and
/// spaxel-centre edges at least `bright_min_distance` long; pairs with a faint spectrum keep
/// `neighbour_min_distance`; a cube whose noise is not correlated gets no bright rule.
#[test]
fn bright_pairs_are_held_farther_apart() {
    // A 25 × 25 grid, bright (S/N 30) within 8 spaxels of the centre (12, 12), faint (3) outside.
    let mut pos = Vec::new();
    let mut snr = Vec::new();
    for y in 0..25 {
        for x in 0..25 {
            pos.push((x as f64, y as f64));
            let r = ((x as f64 - 12.0).powi(2) + (y as f64 - 12.0).powi(2)).sqrt();
            snr.push(if r <= 8.0 { 30.0 } else { 3.0 });
        }
    }
    let centre = 12 * 25 + 12;
    let patch = vec![0; pos.len()];
    // The default has no bright rule (a cube not known to share noise); MaNGA's gives 6.
    assert_eq!(EdgeSetConfig::default().bright_min_distance, 0.0);
    let cfg = EdgeSetConfig {
        spaxel_anchor: false,
        anchor_centre: false,
        anchor_anchor: false,
        within_patch: false,
        bright_min_distance: 6.0,
        ..EdgeSetConfig::default()
    };
    assert_eq!((cfg.neighbour_min_distance, cfg.bright_snr), (4.0, 10.0));
    let dist = |a: usize, b: usize| (pos[a].0 - pos[b].0).hypot(pos[a].1 - pos[b].1);
    let bright = |a: usize, b: usize| snr[a] >= 10.0 && snr[b] >= 10.0;
    let pairs = base_pairs(&pos, &snr, &[centre], centre, &patch, &cfg);
    let neighbours: Vec<_> = pairs
        .iter()
        .filter(|p| p.2 == EdgeKind::SpaxelNeighbour)
        .collect();
    let centres: Vec<_> = pairs
        .iter()
        .filter(|p| p.2 == EdgeKind::SpaxelCentre)
        .collect();
    for &&(a, b, _) in &neighbours {
        let dmin = if bright(a, b) { 6.0 } else { 4.0 };
        assert!(
            dist(a, b) >= dmin - 1e-9,
            "neighbour edge {a}-{b} of length {}",
            dist(a, b)
        );
    }
    assert!(neighbours
        .iter()
        .any(|&&(a, b, _)| bright(a, b) && dist(a, b) < 6.0 + 1e-9));
    assert!(neighbours
        .iter()
        .any(|&&(a, b, _)| !bright(a, b) && dist(a, b) < 4.0 + 1e-9));
    // The centre keeps its edges to faint spaxels and to bright ones at least 6 away only.
    for &&(a, b, _) in &centres {
        assert_eq!(a, centre);
        assert!(!bright(a, b) || dist(a, b) >= 6.0 - 1e-9);
    }
    let near_bright = (0..pos.len())
        .filter(|&i| i != centre && dist(i, centre) < 6.0 - 1e-9)
        .count();
    assert_eq!(centres.len(), pos.len() - 1 - near_bright);
    // Rule off: every spaxel has its centre edge, every neighbour edge is ≥ 4 only.
    let off = EdgeSetConfig {
        bright_min_distance: 0.0,
        ..cfg
    };
    let pairs_off = base_pairs(&pos, &snr, &[centre], centre, &patch, &off);
    assert_eq!(
        pairs_off
            .iter()
            .filter(|p| p.2 == EdgeKind::SpaxelCentre)
            .count(),
        pos.len() - 1
    );
    assert!(pairs_off
        .iter()
        .any(|&(a, b, k)| k == EdgeKind::SpaxelNeighbour && bright(a, b) && dist(a, b) < 4.5));
    // From a cube's correlation: MaNGA's (measured from the spectra, L = 1.92) gives 4 and 6,
    // an uncorrelated cube, or one whose correlation is not known, no bright rule.
    use velmap::cube::correlation::SpatialCorrelation;
    let measured = |rho: Option<f64>| {
        let mut c = SpatialCorrelation::westfall();
        c.measured_adjacent_rho = rho;
        let e = EdgeSetConfig::default().with_noise_correlation(&c);
        (e.neighbour_min_distance, e.bright_min_distance)
    };
    assert_eq!(measured(Some(0.85)), (4.0, 6.0));
    assert_eq!(measured(None), (4.0, 0.0));
    assert_eq!(measured(Some(0.005)), (4.0, 0.0));
    let mut independent = SpatialCorrelation::westfall();
    independent.measured_adjacent_rho = Some(0.005);
    // An explicit distance is kept over the cube's.
    let given = velmap::global::graph::GivenDistances {
        neighbour: Some(1.0),
        bright: Some(8.0),
    };
    let g = EdgeSetConfig::default().for_cube(&independent, given);
    assert_eq!(
        (g.neighbour_min_distance, g.bright_min_distance),
        (1.0, 8.0)
    );
}

/// Neighbour edges stay within a spaxel's patch by default; with `neighbour_across_patches`
/// they are the same edges as in a cube of one patch, so some of them join two patches.
#[test]
fn neighbour_edges_cross_patches_only_when_asked() {
    // A 16 × 12 grid split into two patches at x = 8.
    let pos: Vec<(f64, f64)> = (0..12)
        .flat_map(|y| (0..16).map(move |x| (x as f64, y as f64)))
        .collect();
    let patch: Vec<usize> = pos.iter().map(|p| usize::from(p.0 >= 8.0)).collect();
    let cfg = EdgeSetConfig {
        spaxel_anchor: false,
        anchor_centre: false,
        anchor_anchor: false,
        spaxel_centre: false,
        within_patch: false,
        ..EdgeSetConfig::default()
    };
    let neighbours = |cfg: &EdgeSetConfig, patch: &[usize]| -> Vec<(usize, usize)> {
        let mut v: Vec<(usize, usize)> =
            edge_pairs(&pos, &vec![f64::NAN; pos.len()], &[0, 8], 0, patch, cfg)
                .into_iter()
                .filter(|e| e.2 == EdgeKind::SpaxelNeighbour)
                .map(|(a, b, _)| (a.min(b), a.max(b)))
                .collect();
        v.sort_unstable();
        v
    };
    let crossing = |e: &[(usize, usize)]| e.iter().filter(|&&(a, b)| patch[a] != patch[b]).count();
    let within = neighbours(&cfg, &patch);
    assert!(!within.is_empty());
    assert_eq!(crossing(&within), 0, "no edge joins the patches by default");
    let across = EdgeSetConfig {
        neighbour_across_patches: true,
        ..cfg
    };
    let joined = neighbours(&across, &patch);
    assert_eq!(
        joined,
        neighbours(&cfg, &vec![0; pos.len()]),
        "as one patch"
    );
    assert!(crossing(&joined) > 0, "{joined:?}");
}
