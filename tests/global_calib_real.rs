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
        edge_diagnostics(&graph, &truth, nx);
        let loc = velmap::validate::global::local_map_from_graph(&graph);
        for name in models.split(',') {
            let spec = ModelSpec::builtin(name).expect("model");
            let cfg = FitConfig {
                method,
                ..Default::default()
            };
            let r = fit(&graph, &spec, None, &cfg, None).expect("fit");
            let (mut c68, mut c95, mut se, mut zz, mut n) = (0usize, 0usize, 0.0, 0.0, 0usize);
            let (mut se_c, mut sl_c, mut n_c) = (0.0, 0.0, 0usize);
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
                if loc[i].is_finite() {
                    se_c += (r.nodes.mean[i] - t).powi(2);
                    sl_c += (loc[i] - t).powi(2);
                    n_c += 1;
                }
            }
            let hyp: Vec<String> = r
                .summary
                .hypers
                .iter()
                .map(|h| format!("{}={:.3}", h.name, h.mean))
                .collect();
            println!(
                "snr0 {snr0} seed {seed} model {name} {method:?}: n {n} edges {} cov68 {:.3} cov95 {:.3} rms {:.2} km/s rms(z) {:.3} {} | on {n_c} local-fit spaxels: global rms {:.2} local rms {:.2}",
                graph.edges.len(),
                c68 as f64 / n as f64,
                c95 as f64 / n as f64,
                (se / n as f64).sqrt(),
                (zz / n as f64).sqrt(),
                hyp.join(" "),
                (se_c / n_c as f64).sqrt(),
                (sl_c / n_c as f64).sqrt()
            );
        }
    }
}

/// Edge errors against the truth, by bins passed and by the pair's lower S/N, and the
/// profile of the Student-t (ν = 4) likelihood in (s, τ) at the true velocities.
fn edge_diagnostics(g: &Graph, truth: &[f64], nx: usize) {
    let flat = |i: usize| g.nodes[i].y as usize * nx + g.nodes[i].x as usize;
    let n = g.nodes.len();
    let mut errs = Vec::new();
    for e in &g.edges {
        if !e.usable(n) {
            continue;
        }
        let t = truth[flat(e.b)] - truth[flat(e.a)];
        if t.is_finite() {
            let smin = g.nodes[e.a].snr.min(g.nodes[e.b].snr);
            errs.push((e.dv_kms - t, e.sigma_kms, e.n_bins_pass, smin));
        }
    }
    println!("   edges vs truth: {} usable", errs.len());
    for nb in 1..=8u32 {
        let sel: Vec<_> = errs.iter().filter(|x| x.2 == nb).collect();
        if sel.is_empty() {
            continue;
        }
        let rms = (sel.iter().map(|x| x.0 * x.0).sum::<f64>() / sel.len() as f64).sqrt();
        let mut z: Vec<f64> = sel.iter().map(|x| (x.0 / x.1).abs()).collect();
        z.sort_by(f64::total_cmp);
        let big = sel.iter().filter(|x| x.0.abs() > 100.0).count();
        let msig = sel.iter().map(|x| x.1).sum::<f64>() / sel.len() as f64;
        println!("   nbins {nb}: n {:5} rms err {:7.1} mean sigma {:6.1} median|z| {:5.2} q90|z| {:6.2} |err|>100: {}", sel.len(), rms, msig, z[z.len()/2], z[z.len()*9/10], big);
    }
    for (lo, hi) in [(0.0, 2.0), (2.0, 3.0), (3.0, 5.0), (5.0, 8.0), (8.0, 1e9)] {
        let sel: Vec<_> = errs.iter().filter(|x| x.3 >= lo && x.3 < hi).collect();
        if sel.is_empty() {
            continue;
        }
        let rms = (sel.iter().map(|x| x.0 * x.0).sum::<f64>() / sel.len() as f64).sqrt();
        let mut z: Vec<f64> = sel.iter().map(|x| (x.0 / x.1).abs()).collect();
        z.sort_by(f64::total_cmp);
        let big = sel.iter().filter(|x| x.0.abs() > 100.0).count();
        println!("   min S/N [{lo},{hi}): n {:5} rms err {:7.1} median|z| {:5.2} q90|z| {:6.2} |err|>100: {}", sel.len(), rms, z[z.len()/2], z[z.len()*9/10], big);
    }
    let nu = 4.0;
    let (mut best, mut arg) = (f64::NEG_INFINITY, (0.0, 0.0));
    for is in 0..40 {
        let s = 0.2 * 1.08f64.powi(is);
        for it in 0..40 {
            let tau = 0.5 * 1.25f64.powi(it);
            let l: f64 = errs
                .iter()
                .map(|x| {
                    let v = s * s * x.1 * x.1 + tau * tau;
                    -0.5 * (nu + 1.0) * (x.0 * x.0 / (nu * v)).ln_1p() - 0.5 * v.ln()
                })
                .sum();
            if l > best {
                best = l;
                arg = (s, tau);
            }
        }
    }
    println!(
        "   t4 profile at the truth: best s {:.3} tau {:.2} km/s",
        arg.0, arg.1
    );
    let loc = velmap::validate::global::local_map_from_graph(g);
    let tref = truth[flat(g.reference)];
    let e: Vec<f64> = (0..n)
        .filter(|&i| i != g.reference && loc[i].is_finite() && truth[flat(i)].is_finite())
        .map(|i| loc[i] - (truth[flat(i)] - tref))
        .collect();
    let rms = (e.iter().map(|x| x * x).sum::<f64>() / e.len() as f64).sqrt();
    println!(
        "   local map (from the graph): {} spaxels with a velocity, rms {:.2} km/s",
        e.len(),
        rms
    );
}
