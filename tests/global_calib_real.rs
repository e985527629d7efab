//! Calibration of the global fit on REAL local-method edges (issue 4's decisive test):
//! simulate the paper-2d mock, build the anchor map and the default edge graph with the
//! local method, fit it and count how often the 68% / 95% intervals cover the truth.
//! Heavy (building a graph takes minutes): ignored by default. Graphs are cached in
//! `VELMAP_CALIB_DIR` (default `/tmp/velmap_calib`) as edge CSVs and reused.
//!
//! ```text
//! VELMAP_CALIB="12.3:1,7:1,25:1" VELMAP_CALIB_METHOD=laplace \
//!   cargo test --release --test global_calib_real -- --ignored --nocapture
//! ```
//! `VELMAP_CALIB` lists `snr0:seed` pairs; `VELMAP_CALIB_METHOD` is `laplace` or `nuts`;
//! `VELMAP_CALIB_MODELS` lists models (default `robust,gaussian`).

use std::path::PathBuf;
use velmap::global::graph::{EdgeSetConfig, Graph};
use velmap::global::model::ModelSpec;
use velmap::global::{fit, FitConfig, Method};
use velmap::progress::NoProgress;

fn graph_for(snr0: f64, seed: u64, dir: &PathBuf) -> (Graph, Vec<f64>, usize) {
    let mut cfg = velmap::mock::load_mock("paper-2d").expect("paper-2d mock");
    cfg.snr.snr0 = snr0;
    let mock = velmap::mock::simulate(&cfg, seed, None).expect("simulate");
    let nx = mock.cube.nx;
    let path = dir.join(format!("paper2d_snr{snr0}_seed{seed}.csv"));
    let graph = if path.exists() {
        Graph::read_csv(&path).expect("cached graph")
    } else {
        let t0 = std::time::Instant::now();
        let map =
            velmap::technique::run_map(&mock.cube, &Default::default(), &NoProgress).expect("map");
        let g = velmap::technique::graph::build_graph(
            &mock.cube,
            &map,
            &EdgeSetConfig::default(),
            &NoProgress,
        )
        .expect("graph");
        g.write_csv(&path).expect("write graph");
        println!(
            "   built graph in {:.1} s -> {}",
            t0.elapsed().as_secs_f64(),
            path.display()
        );
        g
    };
    (graph, mock.truth.vel_kms.clone(), nx)
}

#[test]
#[ignore]
fn calibration_on_real_edges() {
    let list = std::env::var("VELMAP_CALIB").unwrap_or_else(|_| "12.3:1".into());
    let method = match std::env::var("VELMAP_CALIB_METHOD").as_deref() {
        Ok("nuts") => Method::Nuts,
        _ => Method::Laplace,
    };
    let models = std::env::var("VELMAP_CALIB_MODELS").unwrap_or_else(|_| "robust,gaussian".into());
    let dir = PathBuf::from(
        std::env::var("VELMAP_CALIB_DIR").unwrap_or_else(|_| "/tmp/velmap_calib".into()),
    );
    std::fs::create_dir_all(&dir).expect("cache dir");
    for item in list.split(',') {
        let (s, seed) = item.split_once(':').expect("snr0:seed");
        let (snr0, seed): (f64, u64) = (s.parse().unwrap(), seed.parse().unwrap());
        let (graph, truth, nx) = graph_for(snr0, seed, &dir);
        let flat = |i: usize| graph.nodes[i].y as usize * nx + graph.nodes[i].x as usize;
        let t_ref = truth[flat(graph.reference)];
        for name in models.split(',') {
            let spec = ModelSpec::builtin(name).expect("model");
            let cfg = FitConfig {
                method,
                ..Default::default()
            };
            let r = fit(&graph, &spec, None, &cfg, None).expect("fit");
            let (mut c68, mut c95, mut se, mut zz, mut n) = (0usize, 0usize, 0.0, 0.0, 0usize);
            for i in 0..graph.nodes.len() {
                if i == graph.reference || !r.nodes.fitted[i] {
                    continue;
                }
                let t = truth[flat(i)] - t_ref;
                if !t.is_finite() {
                    continue;
                }
                c68 += (r.nodes.q160[i] <= t && t <= r.nodes.q840[i]) as usize;
                c95 += (r.nodes.q025[i] <= t && t <= r.nodes.q975[i]) as usize;
                se += (r.nodes.mean[i] - t).powi(2);
                zz += ((r.nodes.mean[i] - t) / r.nodes.sd[i]).powi(2);
                n += 1;
            }
            let hyp: Vec<String> = r
                .summary
                .hypers
                .iter()
                .map(|h| format!("{}={:.3}", h.name, h.mean))
                .collect();
            println!(
                "snr0 {snr0} seed {seed} model {name} {method:?}: n {n} edges {} cov68 {:.3} cov95 {:.3} rms {:.2} km/s rms(z) {:.3} {}",
                graph.edges.len(),
                c68 as f64 / n as f64,
                c95 as f64 / n as f64,
                (se / n as f64).sqrt(),
                (zz / n as f64).sqrt(),
                hyp.join(" ")
            );
        }
    }
}
