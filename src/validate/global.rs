//! Validation of the global fit on mocks with known truth (issue 4 item 10):
//! `velmap validate --mock paper-2d --global`.
//!
//! For each S/N(0) level and seed the mock is simulated, mapped with the anchors technique and
//! its default edge graph estimated with the local method (real pair estimates, not the
//! synthetic errors of [`crate::global::synth`]); the graph is cached as an edge CSV
//! ([`graph_cache_name`]) because building it is by far the slowest step. Each model is fitted
//! and compared with the truth (re-based to the graph's reference spaxel):
//!
//! - coverage of the 68% and 95% credible intervals over the fit spaxels (the reference excluded);
//! - the posterior-mean rms over the fit spaxels, and over the spaxels that the local anchor map
//!   also has a velocity for, against the local map's rms on those same spaxels (the ratio);
//! - the numbers of spaxels fit by each.
//!
//! The local anchor map is rebuilt from the graph's own edges ([`local_map_from_graph`]): the
//! graph reuses the map's pair estimates, so this is the map itself, and it works from a cached
//! graph. The corrupted-edge experiment adds `corrupt_kms` to a random `corrupt_fraction` of the
//! usable edges of the first seed of each level and refits every model: rms change against the
//! clean fit, and how many of the corrupted edges the posterior predictive check flags.
//! Everything is deterministic given the seeds.

use crate::error::{Error, Result};
use crate::global::graph::{EdgeKind, EdgeSetConfig, Graph};
use crate::global::model::ModelSpec;
use crate::global::{fit, FitConfig, FitResult, Method};
use crate::mock::{MockConfig, MockModel};
use crate::output::figures::{error_bar_plot, Series};
use crate::progress::NoProgress;
use crate::technique::MapConfig;
use rand::{RngExt, SeedableRng};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Settings of the global validation.
#[derive(Debug, Clone, Serialize)]
pub struct GlobalValidationConfig {
    /// The mock (a `hexagon` layout, e.g. `paper-2d`).
    pub mock: MockConfig,
    /// S/N(0) levels. Default 7, 12.3, 25.
    pub levels: Vec<f64>,
    /// Seeds (noise realisations) per level. Default 5.
    pub seeds: usize,
    /// First seed; a level uses seeds first, first+1, ... Default 1.
    pub first_seed: u64,
    /// Models to fit; the first is the one the requirements are checked on. Default robust,
    /// gaussian.
    pub models: Vec<ModelSpec>,
    /// Fit settings (method, sampler) of every fit. Default: Laplace.
    pub fit: FitConfig,
    /// Also fit the first model with NUTS on the first seed of each level, to compare with the
    /// Laplace runs. Default true.
    pub nuts_check: bool,
    /// Fraction of usable edges corrupted in the corrupted-edge experiment (0 = skip it).
    /// Default 0.05.
    pub corrupt_fraction: f64,
    /// Offset added to a corrupted edge, km/s. Default 200.
    pub corrupt_kms: f64,
    /// Local-method settings of the maps and edges (smoother, estimator, anchors). Default
    /// `MapConfig::default()`, as `velmap map`.
    pub map: MapConfig,
    /// Directory of the cached edge graphs. Default `DIR/graphs`.
    pub cache_dir: PathBuf,
}

impl GlobalValidationConfig {
    /// The defaults for `mock`, caching graphs in `cache_dir`.
    pub fn new(mock: MockConfig, cache_dir: PathBuf) -> Result<Self> {
        let mut fit = FitConfig::default();
        fit.method = Method::Laplace;
        Ok(Self {
            mock,
            levels: vec![7.0, 12.3, 25.0],
            seeds: 5,
            first_seed: 1,
            models: vec![
                ModelSpec::builtin("robust")?,
                ModelSpec::builtin("gaussian")?,
            ],
            fit,
            nuts_check: true,
            corrupt_fraction: 0.05,
            corrupt_kms: 200.0,
            map: MapConfig::default(),
            cache_dir,
        })
    }
}

/// One fit of one graph against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub snr0: f64,
    pub seed: u64,
    pub model: String,
    /// `laplace` or `nuts`.
    pub method: Method,
    /// Graph nodes (selected spaxels), edges, and usable edges.
    pub n_nodes: usize,
    pub n_edges: usize,
    pub n_usable_edges: usize,
    /// Spaxels with a velocity (reference excluded) in the global fit and in the local map.
    pub n_fit_global: usize,
    pub n_fit_local: usize,
    /// Coverage of the 68% / 95% intervals over the global fit's spaxels.
    pub cover68: f64,
    pub cover95: f64,
    /// Posterior-mean rms over the global fit's spaxels, km/s.
    pub rms_kms: f64,
    /// rms over the spaxels both fit, of the global fit and of the local map, km/s, and
    /// their ratio (global / local).
    pub n_common: usize,
    pub rms_common_kms: f64,
    pub rms_local_kms: f64,
    pub rms_ratio: f64,
    /// rms of (mean − truth)/sd over the global fit's spaxels (1 when calibrated).
    pub z_rms: f64,
    /// Learnt hyperparameters (posterior mean).
    pub hypers: Vec<(String, f64)>,
    /// NUTS only: max R̂, min bulk ESS over velocities, divergences.
    pub max_rhat: Option<f64>,
    pub min_ess_bulk: Option<f64>,
    pub divergences: Option<u64>,
    /// Fit wall time, s.
    pub fit_s: f64,
}

/// Mean and sd over the seeds of a level, for one model and method.
#[derive(Debug, Clone, Serialize)]
pub struct LevelSummary {
    pub snr0: f64,
    pub model: String,
    pub method: Method,
    pub runs: usize,
    pub cover68: f64,
    pub cover68_sd: f64,
    pub cover95: f64,
    pub cover95_sd: f64,
    pub rms_ratio: f64,
    pub rms_ratio_sd: f64,
    pub rms_kms: f64,
    pub n_fit_global: f64,
    pub n_fit_local: f64,
}

/// The corrupted-edge experiment on one graph, one model.
#[derive(Debug, Clone, Serialize)]
pub struct CorruptResult {
    pub snr0: f64,
    pub seed: u64,
    pub model: String,
    /// Edges corrupted (of the usable ones).
    pub n_corrupted: usize,
    /// rms over the fit spaxels of the clean and the corrupted fit, km/s, and the relative change.
    pub rms_clean_kms: f64,
    pub rms_corrupt_kms: f64,
    pub rms_change: f64,
    /// Coverage of the corrupted fit.
    pub cover68: f64,
    pub cover95: f64,
    /// Edges flagged by the PPC, and of those, corrupted ones.
    pub n_flagged: usize,
    pub n_flagged_corrupted: usize,
    /// Fraction of the corrupted edges that are flagged.
    pub recall: f64,
    /// Corrupted edges whose offset is at least `outlier_z` times the fitted model's own edge
    /// scale σ̂_e (the detectable ones), and of those, flagged ones. Where σ̂_e exceeds
    /// offset/outlier_z, the offset is hidden in the edge's noise: no residual test at the
    /// model's scale can single it out without flagging many clean edges.
    pub n_detectable: usize,
    pub n_detectable_flagged: usize,
    /// n_detectable_flagged / n_detectable.
    pub recall_detectable: f64,
}

/// One pass/fail check of issue 4.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub what: String,
    pub value: String,
    pub pass: bool,
}

/// Everything `velmap validate --global` measures.
#[derive(Debug, Clone, Serialize)]
pub struct GlobalValidation {
    pub settings: GlobalValidationConfig,
    pub runs: Vec<RunResult>,
    pub levels: Vec<LevelSummary>,
    pub corrupted: Vec<CorruptResult>,
    pub checks: Vec<Check>,
    /// Seconds spent building graphs (not cached) and fitting.
    pub graph_s: f64,
    pub fit_s: f64,
}

/// File name of the cached graph of a mock at S/N(0) `snr0` and seed `seed`, built with the
/// local-method settings `map` and the default edge sets (with the distances of the mock
/// cube's noise correlation, a function of the mock and seed): the name carries a hash of those
/// settings, so a graph estimated with other settings (another estimator version's defaults, a
/// different criterion) is never read back by mistake.
pub fn graph_cache_name(mock: &str, snr0: f64, seed: u64, map: &MapConfig) -> String {
    let key = serde_json::to_string(&(map, EdgeSetConfig::default()))
        .expect("map and edge settings serialise");
    // FNV-1a, 64 bit: stable across runs and platforms (std's hasher is not).
    let h = key.bytes().fold(0xcbf2_9ce4_8422_2325_u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3)
    });
    format!("{mock}_snr{snr0}_seed{seed}_{h:016x}.csv")
}

/// The edge graph of `cfg` at `snr0`, `seed`: read from the cache, or simulated, mapped and
/// estimated with the local-method settings `map` and the default edge sets with the distances
/// of the mock cube's noise correlation ([`EdgeSetConfig::with_noise_correlation`]; and cached).
/// Returns the graph and the seconds spent building it (0 when cached).
pub fn mock_graph(
    cfg: &MockConfig,
    snr0: f64,
    seed: u64,
    map: &MapConfig,
    cache: &Path,
) -> Result<(Graph, f64)> {
    let path = cache.join(graph_cache_name(&cfg.name, snr0, seed, map));
    if path.exists() {
        return Ok((Graph::read_csv(&path)?, 0.0));
    }
    let t0 = std::time::Instant::now();
    let mut c = cfg.clone();
    c.snr.snr0 = snr0;
    let mock = crate::mock::simulate(&c, seed, None)?;
    let local = crate::technique::run_map(&mock.cube, map, &NoProgress)?;
    let sets = EdgeSetConfig::default().with_noise_correlation(&mock.cube.meta.noise_correlation);
    let g = crate::technique::graph::build_graph(&mock.cube, &local, &sets, &NoProgress)?;
    std::fs::create_dir_all(cache).map_err(|e| Error::output(cache, e.to_string()))?;
    g.write_csv(&path)?;
    Ok((g, t0.elapsed().as_secs_f64()))
}

/// The anchors technique's local map rebuilt from the graph's edges (the graph reuses the
/// map's pair estimates): v = dv(ref→anchor) + dv(anchor→spaxel) in an anchor's patch,
/// dv(ref→spaxel) in the centre patch, 0 at the reference; NaN where the map has no
/// velocity (a pair not fit, or its anchor's pair not fit).
pub fn local_map_from_graph(g: &Graph) -> Vec<f64> {
    let n = g.nodes.len();
    let mut v = vec![f64::NAN; n];
    v[g.reference] = 0.0;
    let mut anchor_of_patch = std::collections::HashMap::new();
    for e in &g.edges {
        if e.kind == EdgeKind::AnchorCentre && e.a == g.reference {
            if let Some(p) = g.nodes[e.b].patch {
                anchor_of_patch.insert(p, e.b);
            }
            if e.usable(n) {
                v[e.b] = e.dv_kms;
            }
        }
    }
    for e in &g.edges {
        if !e.usable(n) {
            continue;
        }
        let p = g.nodes[e.b].patch.unwrap_or(0);
        match e.kind {
            EdgeKind::SpaxelCentre if p == 0 && e.a == g.reference => v[e.b] = e.dv_kms,
            EdgeKind::SpaxelAnchor if anchor_of_patch.get(&p) == Some(&e.a) => {
                v[e.b] = v[e.a] + e.dv_kms
            }
            _ => {}
        }
    }
    v
}

/// Truth of every graph node, relative to the graph's reference (NaN where unknown).
fn node_truth(g: &Graph, truth: &crate::mock::Truth) -> Vec<f64> {
    let at = |i: usize| {
        let (x, y) = (g.nodes[i].x as usize, g.nodes[i].y as usize);
        if x < truth.nx && y < truth.ny {
            truth.vel_kms[y * truth.nx + x]
        } else {
            f64::NAN
        }
    };
    let t_ref = at(g.reference);
    (0..g.nodes.len()).map(|i| at(i) - t_ref).collect()
}

struct Scores {
    n: usize,
    cover68: f64,
    cover95: f64,
    rms: f64,
    z_rms: f64,
    n_common: usize,
    rms_common: f64,
    rms_local: f64,
}

fn scores(g: &Graph, r: &FitResult, truth: &[f64], local: &[f64]) -> Scores {
    let ns = &r.nodes;
    let (mut n, mut c68, mut c95, mut se, mut zz) = (0usize, 0usize, 0usize, 0.0, 0.0);
    let (mut nc, mut sc, mut sl) = (0usize, 0.0, 0.0);
    for (i, &t) in truth.iter().enumerate() {
        if i == g.reference || !ns.fitted[i] || !t.is_finite() || !ns.mean[i].is_finite() {
            continue;
        }
        let e = ns.mean[i] - t;
        n += 1;
        c68 += (ns.q160[i] <= t && t <= ns.q840[i]) as usize;
        c95 += (ns.q025[i] <= t && t <= ns.q975[i]) as usize;
        se += e * e;
        zz += (e / ns.sd[i]).powi(2);
        if local[i].is_finite() {
            nc += 1;
            sc += e * e;
            sl += (local[i] - t).powi(2);
        }
    }
    let nf = n.max(1) as f64;
    let ncf = nc.max(1) as f64;
    Scores {
        n,
        cover68: c68 as f64 / nf,
        cover95: c95 as f64 / nf,
        rms: (se / nf).sqrt(),
        z_rms: (zz / nf).sqrt(),
        n_common: nc,
        rms_common: (sc / ncf).sqrt(),
        rms_local: (sl / ncf).sqrt(),
    }
}

/// A copy of `g` with `frac` of its usable edges (chosen with `seed`) offset by `kms`; the
/// second value marks the corrupted edges.
pub fn corrupt_edges(g: &Graph, frac: f64, kms: f64, seed: u64) -> (Graph, Vec<bool>) {
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed ^ 0x636f_7272_7570_7421);
    let n = g.nodes.len();
    let mut out = g.clone();
    let mut bad = vec![false; g.edges.len()];
    for (k, e) in out.edges.iter_mut().enumerate() {
        if e.usable(n) && rng.random::<f64>() < frac {
            e.dv_kms += kms;
            bad[k] = true;
        }
    }
    (out, bad)
}

fn mean_sd(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let m = x.iter().sum::<f64>() / n;
    let v = if x.len() > 1 {
        x.iter().map(|a| (a - m).powi(2)).sum::<f64>() / (n - 1.0)
    } else {
        0.0
    };
    (m, v.sqrt())
}

/// Runs the validation; `log` gets one line per fit.
pub fn global_validation(
    cfg: &GlobalValidationConfig,
    log: &dyn Fn(&str),
) -> Result<GlobalValidation> {
    if cfg.models.is_empty() || cfg.levels.is_empty() || cfg.seeds == 0 {
        return Err(Error::config(
            "the global validation needs at least one model, one level and one seed",
        ));
    }
    if !(0.0..1.0).contains(&cfg.corrupt_fraction) {
        return Err(Error::config(format!(
            "the corrupted fraction must be in [0, 1), got {}",
            cfg.corrupt_fraction
        )));
    }
    if !matches!(cfg.mock.layout, crate::mock::config::Layout::Hexagon { .. }) {
        return Err(Error::config(format!(
            "the global validation needs a 2-D (hexagon) mock such as paper-2d; {} is not one",
            cfg.mock.name
        )));
    }
    let truth_model = MockModel::new(&cfg.mock, None)?;
    let truth = truth_model.truth();
    let (mut runs, mut corrupted) = (Vec::new(), Vec::new());
    let (mut graph_s, mut fit_s) = (0.0, 0.0);
    let one = |g: &Graph, spec: &ModelSpec, fc: &FitConfig| -> Result<(FitResult, f64)> {
        let t = std::time::Instant::now();
        let r = fit(g, spec, None, fc, None)?;
        Ok((r, t.elapsed().as_secs_f64()))
    };
    for &snr0 in &cfg.levels {
        for k in 0..cfg.seeds {
            let seed = cfg.first_seed + k as u64;
            let (g, gs) = mock_graph(&cfg.mock, snr0, seed, &cfg.map, &cfg.cache_dir)?;
            graph_s += gs;
            if gs > 0.0 {
                log(&format!(
                    "S/N(0) {snr0} seed {seed}: graph built in {gs:.0} s"
                ));
            }
            let t = node_truth(&g, &truth);
            let local = local_map_from_graph(&g);
            let n_fit_local = (0..g.nodes.len())
                .filter(|&i| i != g.reference && local[i].is_finite() && t[i].is_finite())
                .count();
            let n_usable = g.edges.iter().filter(|e| e.usable(g.nodes.len())).count();
            let mut methods = vec![cfg.fit.method];
            if cfg.nuts_check && k == 0 && cfg.fit.method != Method::Nuts {
                methods.push(Method::Nuts);
            }
            for (mi, spec) in cfg.models.iter().enumerate() {
                for &method in &methods {
                    if method == Method::Nuts && cfg.fit.method != Method::Nuts && mi > 0 {
                        continue;
                    }
                    let fc = FitConfig { method, ..cfg.fit };
                    let (r, secs) = one(&g, spec, &fc)?;
                    fit_s += secs;
                    let s = scores(&g, &r, &t, &local);
                    let smp = r.summary.sampler.as_ref();
                    let run = RunResult {
                        snr0,
                        seed,
                        model: spec.name.clone(),
                        method,
                        n_nodes: g.nodes.len(),
                        n_edges: g.edges.len(),
                        n_usable_edges: n_usable,
                        n_fit_global: s.n,
                        n_fit_local,
                        cover68: s.cover68,
                        cover95: s.cover95,
                        rms_kms: s.rms,
                        n_common: s.n_common,
                        rms_common_kms: s.rms_common,
                        rms_local_kms: s.rms_local,
                        rms_ratio: s.rms_common / s.rms_local,
                        z_rms: s.z_rms,
                        hypers: r
                            .summary
                            .hypers
                            .iter()
                            .map(|h| (h.name.clone(), h.mean))
                            .collect(),
                        max_rhat: smp.map(|x| x.max_rhat),
                        min_ess_bulk: smp.map(|x| x.min_ess_bulk),
                        divergences: smp.map(|x| x.divergences),
                        fit_s: secs,
                    };
                    log(&format!(
                        "S/N(0) {snr0:>5} seed {seed} {:<9} {:<7} cov {:.3}/{:.3}  rms {:6.2} km/s  vs local {:.3} ({:.2}/{:.2} on {})  fit {} vs {}  z-rms {:.2}  {}  {:.1} s",
                        spec.name,
                        format!("{method:?}").to_lowercase(),
                        run.cover68,
                        run.cover95,
                        run.rms_kms,
                        run.rms_ratio,
                        run.rms_common_kms,
                        run.rms_local_kms,
                        run.n_common,
                        run.n_fit_global,
                        run.n_fit_local,
                        run.z_rms,
                        run.hypers
                            .iter()
                            .map(|(n, v)| format!("{n}={v:.3}"))
                            .collect::<Vec<_>>()
                            .join(" "),
                        secs
                    ));
                    runs.push(run);
                }
            }
            if cfg.corrupt_fraction > 0.0 && k == 0 {
                let (gc, bad) = corrupt_edges(&g, cfg.corrupt_fraction, cfg.corrupt_kms, seed);
                let nbad = bad.iter().filter(|&&b| b).count();
                for spec in &cfg.models {
                    let clean = runs
                        .iter()
                        .find(|r| {
                            r.snr0 == snr0
                                && r.seed == seed
                                && r.model == spec.name
                                && r.method == cfg.fit.method
                        })
                        .map(|r| r.rms_kms)
                        .unwrap_or(f64::NAN);
                    let (r, secs) = one(&gc, spec, &cfg.fit)?;
                    fit_s += secs;
                    let s = scores(&gc, &r, &t, &local);
                    let flagged = &r.summary.ppc.outliers;
                    let hit = flagged.iter().filter(|f| bad[f.edge]).count();
                    let sig_max = cfg.corrupt_kms / spec.ppc.outlier_z;
                    let mut detectable = vec![false; gc.edges.len()];
                    for &(k, _, sig) in &r.summary.ppc.residuals {
                        detectable[k] = bad[k] && sig <= sig_max;
                    }
                    let n_det = detectable.iter().filter(|&&d| d).count();
                    let hit_det = flagged.iter().filter(|f| detectable[f.edge]).count();
                    let c = CorruptResult {
                        snr0,
                        seed,
                        model: spec.name.clone(),
                        n_corrupted: nbad,
                        rms_clean_kms: clean,
                        rms_corrupt_kms: s.rms,
                        rms_change: s.rms / clean - 1.0,
                        cover68: s.cover68,
                        cover95: s.cover95,
                        n_flagged: flagged.len(),
                        n_flagged_corrupted: hit,
                        recall: hit as f64 / nbad.max(1) as f64,
                        n_detectable: n_det,
                        n_detectable_flagged: hit_det,
                        recall_detectable: hit_det as f64 / n_det.max(1) as f64,
                    };
                    log(&format!(
                        "S/N(0) {snr0:>5} seed {seed} {:<9} corrupted {} edges: rms {:.2} -> {:.2} km/s ({:+.1}%), cov {:.3}/{:.3}, flagged {} of which corrupted {} ({:.0}% of corrupted; {} of the {} detectable, {:.0}%)",
                        spec.name,
                        nbad,
                        clean,
                        s.rms,
                        100.0 * c.rms_change,
                        c.cover68,
                        c.cover95,
                        c.n_flagged,
                        hit,
                        100.0 * c.recall,
                        hit_det,
                        n_det,
                        100.0 * c.recall_detectable
                    ));
                    corrupted.push(c);
                }
            }
        }
    }
    let mut levels = Vec::new();
    for &snr0 in &cfg.levels {
        for spec in &cfg.models {
            for method in [Method::Laplace, Method::Nuts] {
                let sel: Vec<&RunResult> = runs
                    .iter()
                    .filter(|r| r.snr0 == snr0 && r.model == spec.name && r.method == method)
                    .collect();
                if sel.is_empty() {
                    continue;
                }
                let col = |f: &dyn Fn(&RunResult) -> f64| {
                    mean_sd(&sel.iter().map(|r| f(r)).collect::<Vec<_>>())
                };
                let (c68, c68s) = col(&|r| r.cover68);
                let (c95, c95s) = col(&|r| r.cover95);
                let (rr, rrs) = col(&|r| r.rms_ratio);
                levels.push(LevelSummary {
                    snr0,
                    model: spec.name.clone(),
                    method,
                    runs: sel.len(),
                    cover68: c68,
                    cover68_sd: c68s,
                    cover95: c95,
                    cover95_sd: c95s,
                    rms_ratio: rr,
                    rms_ratio_sd: rrs,
                    rms_kms: col(&|r| r.rms_kms).0,
                    n_fit_global: col(&|r| r.n_fit_global as f64).0,
                    n_fit_local: col(&|r| r.n_fit_local as f64).0,
                });
            }
        }
    }
    let checks = checks(cfg, &levels, &corrupted);
    Ok(GlobalValidation {
        settings: cfg.clone(),
        runs,
        levels,
        corrupted,
        checks,
        graph_s,
        fit_s,
    })
}

/// Issue 4's requirements, on the first model with the configured method.
fn checks(
    cfg: &GlobalValidationConfig,
    levels: &[LevelSummary],
    corrupted: &[CorruptResult],
) -> Vec<Check> {
    let main = &cfg.models[0].name;
    let mut out = Vec::new();
    for l in levels
        .iter()
        .filter(|l| &l.model == main && l.method == cfg.fit.method)
    {
        out.push(Check {
            what: format!("S/N(0) {}: 68% coverage in 0.68 ± 0.05", l.snr0),
            value: format!(
                "{:.3} ± {:.3} over {} seeds",
                l.cover68, l.cover68_sd, l.runs
            ),
            pass: (l.cover68 - 0.68).abs() <= 0.05,
        });
        out.push(Check {
            what: format!("S/N(0) {}: 95% coverage in 0.95 ± 0.03", l.snr0),
            value: format!("{:.3} ± {:.3}", l.cover95, l.cover95_sd),
            pass: (l.cover95 - 0.95).abs() <= 0.03,
        });
        out.push(Check {
            what: format!(
                "S/N(0) {}: rms ≤ the local map's on the same spaxels",
                l.snr0
            ),
            value: format!("ratio {:.3} ± {:.3}", l.rms_ratio, l.rms_ratio_sd),
            pass: l.rms_ratio <= 1.0,
        });
        out.push(Check {
            what: format!("S/N(0) {}: more spaxels fit than the local map", l.snr0),
            value: format!("{:.0} vs {:.0}", l.n_fit_global, l.n_fit_local),
            pass: l.n_fit_global > l.n_fit_local,
        });
    }
    for c in corrupted.iter().filter(|c| &c.model == main) {
        out.push(Check {
            what: format!(
                "S/N(0) {} corrupted edges: rms degrades < 20% and most corrupted edges flagged",
                c.snr0
            ),
            value: format!(
                "{:+.1}%, {} of {} flagged ({} of the {} with σ̂_e ≤ offset/outlier_z)",
                100.0 * c.rms_change,
                c.n_flagged_corrupted,
                c.n_corrupted,
                c.n_detectable_flagged,
                c.n_detectable
            ),
            pass: c.rms_change < 0.2 && c.recall > 0.5,
        });
        out.push(Check {
            what: format!(
                "S/N(0) {} corrupted edges: most detectable ones (offset ≥ outlier_z σ̂_e) flagged",
                c.snr0
            ),
            value: format!(
                "{} of {} ({:.0}%)",
                c.n_detectable_flagged,
                c.n_detectable,
                100.0 * c.recall_detectable
            ),
            pass: c.recall_detectable > 0.5,
        });
        if let Some(g) = corrupted
            .iter()
            .find(|o| o.snr0 == c.snr0 && o.model == "gaussian" && o.model != *main)
        {
            out.push(Check {
                what: format!("S/N(0) {} corrupted edges: gaussian model worse", c.snr0),
                value: format!("{:.2} vs {:.2} km/s", g.rms_corrupt_kms, c.rms_corrupt_kms),
                pass: g.rms_corrupt_kms > c.rms_corrupt_kms,
            });
        }
    }
    out
}

/// The figures: coverage vs S/N(0) (`coverage_vs_snr.png`) and the rms ratio to the local map
/// vs S/N(0) (`rms_ratio_vs_snr.png`), per model and method, with the seed-to-seed sd.
pub fn global_figures(v: &GlobalValidation, coverage: &Path, ratio: &Path) -> Result<()> {
    let mut cov = Vec::new();
    let mut rat = Vec::new();
    let mut groups: Vec<(String, Method)> = Vec::new();
    for l in &v.levels {
        if !groups.contains(&(l.model.clone(), l.method)) {
            groups.push((l.model.clone(), l.method));
        }
    }
    for (ci, (model, method)) in groups.iter().enumerate() {
        let l: Vec<&LevelSummary> = v
            .levels
            .iter()
            .filter(|l| &l.model == model && l.method == *method)
            .collect();
        let x: Vec<f64> = l.iter().map(|l| l.snr0).collect();
        let name = format!("{model} ({})", format!("{method:?}").to_lowercase());
        cov.push(
            Series::line(
                format!("{name}: 68%"),
                x.clone(),
                l.iter().map(|l| l.cover68).collect(),
            )
            .with_errors(l.iter().map(|l| l.cover68_sd).collect())
            .line_points()
            .colour(2 * ci),
        );
        cov.push(
            Series::line(
                format!("{name}: 95%"),
                x.clone(),
                l.iter().map(|l| l.cover95).collect(),
            )
            .with_errors(l.iter().map(|l| l.cover95_sd).collect())
            .dashed()
            .colour(2 * ci + 1),
        );
        rat.push(
            Series::line(name, x, l.iter().map(|l| l.rms_ratio).collect())
                .with_errors(l.iter().map(|l| l.rms_ratio_sd).collect())
                .line_points()
                .colour(ci),
        );
    }
    error_bar_plot(
        coverage,
        &cov,
        "global fit: credible-interval coverage of the truth (targets 0.68, 0.95)",
        "S/N(0)",
        "coverage",
        Some(0.68),
    )?;
    error_bar_plot(
        ratio,
        &rat,
        "global fit: posterior-mean rms / local anchor map rms (same spaxels)",
        "S/N(0)",
        "rms ratio",
        Some(1.0),
    )
}
