//! CI guard of the global fit's calibration on a small cached realistic edge graph.
//!
//! `tests/data/global-realistic/edges.csv` is a subgraph (the spaxels within 12 spaxels of
//! the reference, every edge between them) of the default edge graph of the
//! `realistic-edge` mock (seed 101, a configuration and seed never used to tune the global
//! model), estimated by the local method from the simulated cube (default edge set, the
//! population offset removed; regenerated in session 9); `truth.csv` has the true
//! velocity of each node relative to the reference. The test fits it with the `realistic` model
//! and the default method and asserts the coverage of the 68% and 95% intervals, so a model change that
//! breaks the calibration fails CI. It also fits the `gaussian` model (local σ taken at face
//! value), whose intervals must be far too narrow on the same edges: the data can tell.
//!
//! Regenerate the data (minutes; the mock, map and edges are deterministic):
//! ```text
//! cargo test --release --test global_calib_cached -- --ignored --nocapture
//! ```

use std::path::{Path, PathBuf};
use velmap::global::graph::{EdgeSetConfig, Graph};
use velmap::global::model::ModelSpec;
use velmap::global::{fit, FitConfig, Method};
use velmap::progress::NoProgress;

const MOCK: &str = "realistic-edge";
const SEED: u64 = 101;
const RADIUS: f64 = 12.0;

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/global-realistic")
}

fn read_truth(path: &Path, n: usize) -> Vec<f64> {
    let text = std::fs::read_to_string(path).expect("truth.csv");
    let mut v = vec![f64::NAN; n];
    for line in text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with("node"))
    {
        let f: Vec<&str> = line.split(',').collect();
        let i: usize = f[0].parse().expect("node");
        v[i] = f[1].parse().unwrap_or(f64::NAN);
    }
    v
}

/// Coverage of the 68% and 95% intervals over the fit nodes with a truth (reference out).
fn coverage(g: &Graph, r: &velmap::global::FitResult, truth: &[f64]) -> (f64, f64, usize) {
    let ns = &r.nodes;
    let (mut c68, mut c95, mut n) = (0usize, 0usize, 0usize);
    for i in 0..g.nodes.len() {
        if i == g.reference || !ns.fitted[i] || !truth[i].is_finite() || !ns.mean[i].is_finite() {
            continue;
        }
        n += 1;
        let t = truth[i];
        c68 += (ns.q160[i] <= t && t <= ns.q840[i]) as usize;
        c95 += (ns.q025[i] <= t && t <= ns.q975[i]) as usize;
    }
    (c68 as f64 / n as f64, c95 as f64 / n as f64, n)
}

/// The `realistic` model (φ and σ_sys tuned on four other configurations, seeds 1-3 each;
/// see its file) on this held-out configuration: 0.661 / 0.943 in session 9. The default
/// `robust` model (φ 0.06, σ_sys 5 km/s, independent η, for spectra that differ only by
/// noise) covers 0.552 / 0.834 here: too narrow, as expected, and outside the bands below.
#[test]
fn realistic_model_covers_the_truth_on_a_cached_realistic_graph() {
    let g = Graph::read_csv(&data_dir().join("edges.csv")).expect("cached edges");
    let truth = read_truth(&data_dir().join("truth.csv"), g.nodes.len());
    let mut cfg = FitConfig::default();
    cfg.nuts.tune = 300;
    cfg.nuts.draws = 500;
    // VELMAP_CALIB_MODEL: another model file to try on the same edges (exploration).
    let spec = ModelSpec::load(
        &std::env::var("VELMAP_CALIB_MODEL").unwrap_or_else(|_| "realistic".into()),
    )
    .unwrap();
    let r = fit(&g, &spec, None, &cfg, None).expect("fit");
    let (c68, c95, n) = coverage(&g, &r, &truth);
    println!("NUTS: {n} spaxels, coverage {c68:.3} / {c95:.3}");
    assert!(n >= 300, "enough spaxels: {n}");
    // Binomial sd at n ≈ 400 is 0.023 / 0.011; neighbouring spaxels' errors are correlated,
    // so the bands are about twice the issue's (0.68 ± 0.05, 0.95 ± 0.03).
    assert!((0.58..=0.80).contains(&c68), "68% coverage {c68:.3}");
    assert!((0.89..=0.99).contains(&c95), "95% coverage {c95:.3}");

    let mut lap = cfg;
    lap.method = Method::Laplace;
    let gauss = ModelSpec::builtin("gaussian").unwrap();
    let r = fit(&g, &gauss, None, &lap, None).expect("gaussian fit");
    let (g68, g95, _) = coverage(&g, &r, &truth);
    println!("gaussian, Laplace: coverage {g68:.3} / {g95:.3}");
    assert!(
        g68 < c68 - 0.1 && g95 < c95 - 0.1,
        "the local σ at face value must under-cover: {g68:.3} / {g95:.3}"
    );
}

/// Writes `tests/data/global-realistic/{edges,truth}.csv` (see the module header).
#[test]
#[ignore]
fn make_cached_realistic_graph() {
    let cfg = velmap::mock::load_mock(MOCK).expect("mock");
    let mock = velmap::mock::simulate(&cfg, SEED, None).expect("simulate");
    let map = velmap::technique::run_map(&mock.cube, &Default::default(), &NoProgress).unwrap();
    let full = velmap::technique::graph::build_graph(
        &mock.cube,
        &map,
        &EdgeSetConfig::default(),
        &NoProgress,
    )
    .unwrap();
    let g = full.within_radius(RADIUS);
    let dir = data_dir();
    std::fs::create_dir_all(&dir).unwrap();
    g.write_csv(&dir.join("edges.csv")).unwrap();
    let t = &mock.truth;
    let at = |n: &velmap::global::graph::Node| t.vel_kms[n.y as usize * t.nx + n.x as usize];
    let t_ref = at(&g.nodes[g.reference]);
    let mut s = format!(
        "# velmap test data: true velocity (km/s, relative to the reference node) of each node of edges.csv; mock {MOCK}, seed {SEED}, spaxels within {RADIUS} of the reference\nnode,v_true_kms\n"
    );
    for (k, n) in g.nodes.iter().enumerate() {
        s.push_str(&format!("{k},{:.4}\n", at(n) - t_ref));
    }
    std::fs::write(dir.join("truth.csv"), s).unwrap();
    println!(
        "{} nodes, {} edges -> {}",
        g.nodes.len(),
        g.edges.len(),
        dir.display()
    );
}
