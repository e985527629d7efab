//! The global fit: all spaxel velocities together from many pairwise estimates.
//!
//! ```text
//! Graph (nodes = spaxels, edges = pair estimates) + ModelSpec (models/global/*.toml)
//!   ─▶ Model (log posterior, gradient, Fisher Hessian)
//!   ─▶ warm start (argmin L-BFGS) ─▶ Laplace (faer sparse Cholesky, AMD)
//!   ─▶ NUTS (nuts-rs, whitened by the Laplace factor) ─▶ diagnostics, PPC ─▶ FitResult
//! ```
//!
//! [`fit`] runs the whole chain; each step is also a plain public function. The
//! mathematics, and how to add a model, are in `docs/global.md`.
//!
//! ```no_run
//! use velmap::global::{self, synth, FitConfig, Method};
//! let s = synth::synthetic_graph(&synth::SynthConfig::default(), 1);
//! let spec = global::model::ModelSpec::builtin("robust").unwrap();
//! let cfg = FitConfig { method: Method::Laplace, ..Default::default() };
//! let r = global::fit(&s.graph, &spec, None, &cfg, None).unwrap();
//! println!("{} warnings; v[10] = {} ± {}", r.summary.warnings.len(), r.nodes.mean[10], r.nodes.sd[10]);
//! ```

pub mod diagnostics;
pub mod graph;
pub mod laplace;
pub mod model;
pub mod modes;
pub mod nuts;
pub mod ppc;
pub mod sbc;
pub mod synth;
pub mod warmstart;

use std::collections::BinaryHeap;
use std::sync::Arc;

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use self::diagnostics::{quantile_sorted, Diagnoser};
use self::graph::{Graph, GraphReport};
use self::laplace::{LaplaceConfig, LaplaceReport};
use self::model::{Model, ModelSpec};
pub use self::modes::{
    best_two_group_split, coupled_to_modes, posterior_multimodal, unmixed, TwoGroupSplit,
    MIN_MODE_FRACTION, MODE_SEPARATION_SDS,
};
use self::nuts::{ChainStats, NutsConfig, ProgressUpdate};
use self::ppc::PpcSummary;
use self::warmstart::{WarmStartConfig, WarmStartReport};
use crate::Result;

/// How the posterior is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The Laplace approximation only (seconds).
    Laplace,
    /// NUTS around the Laplace approximation (the default).
    Nuts,
}

/// Settings of a fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FitConfig {
    /// Laplace or NUTS. Default NUTS.
    pub method: Method,
    /// Warm-start settings.
    pub warm_start: WarmStartConfig,
    /// Laplace settings.
    pub laplace: LaplaceConfig,
    /// Sampler settings (for the Laplace method: `draws` and `seed` set its draws).
    pub nuts: NutsConfig,
    /// Warn when R̂ exceeds this. Default 1.01.
    pub rhat_warn: f64,
    /// Warn when a bulk or tail ESS is below this. Default 400.
    pub ess_warn: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        FitConfig {
            method: Method::Nuts,
            warm_start: WarmStartConfig::default(),
            laplace: LaplaceConfig::default(),
            nuts: NutsConfig::default(),
            rhat_warn: 1.01,
            ess_warn: 400.0,
        }
    }
}

/// Per-node posterior summaries, indexed by graph node (NaN where masked).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NodeSummaries {
    /// Posterior mean, km/s.
    pub mean: Vec<f64>,
    /// Posterior sd, km/s.
    pub sd: Vec<f64>,
    /// 2.5% quantile, km/s.
    pub q025: Vec<f64>,
    /// 16% quantile, km/s.
    pub q160: Vec<f64>,
    /// 50% quantile, km/s.
    pub q500: Vec<f64>,
    /// 84% quantile, km/s.
    pub q840: Vec<f64>,
    /// 97.5% quantile, km/s.
    pub q975: Vec<f64>,
    /// R̂ (NaN for the Laplace method and for the reference, which is fixed at 0).
    pub rhat: Vec<f64>,
    /// Bulk ESS.
    pub ess_bulk: Vec<f64>,
    /// Tail ESS.
    pub ess_tail: Vec<f64>,
    /// Monte Carlo standard error of the mean, km/s.
    pub mcse_mean: Vec<f64>,
    /// Whether the node was fit (connected to the reference).
    pub fitted: Vec<bool>,
    /// Whether the node's posterior is multimodal (NUTS only; see [`posterior_multimodal`]):
    /// its mean and sd then summarise several modes and should not be used as one value.
    #[serde(default)]
    pub multimodal: Vec<bool>,
}

/// Posterior summary of a hyperparameter (constrained scale).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HyperSummary {
    /// `scale` (s, dimensionless), `floor_kms` (τ, km/s) or `car_sd_kms` (σ_car, km/s).
    pub name: String,
    /// Posterior mean.
    pub mean: f64,
    /// Posterior sd.
    pub sd: f64,
    /// 2.5% quantile.
    pub q025: f64,
    /// Median.
    pub q500: f64,
    /// 97.5% quantile.
    pub q975: f64,
    /// R̂.
    pub rhat: f64,
    /// Bulk ESS.
    pub ess_bulk: f64,
    /// Tail ESS.
    pub ess_tail: f64,
}

/// Posterior draws: `velocities[(chain * n_draws + draw) * nodes.len() + j]` is the velocity
/// (km/s) of graph node `nodes[j]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Draws {
    /// Chains.
    pub n_chains: usize,
    /// Draws per chain.
    pub n_draws: usize,
    /// Graph node of each column (the fitted nodes).
    pub nodes: Vec<usize>,
    /// Velocity draws, km/s.
    pub velocities: Vec<f64>,
    /// Hyperparameter names.
    pub hyper_names: Vec<String>,
    /// `hypers[(chain * n_draws + draw) * hyper_names.len() + h]`.
    pub hypers: Vec<f64>,
    /// Per-draw sampler statistics (NUTS only; empty for Laplace draws): `(name, values)`
    /// with the names of [`nuts::SAMPLE_STATS`], values `[chain * n_draws + draw]`.
    pub sample_stats: Vec<(String, Vec<f64>)>,
}

/// Column `k` of draws stored `[chain][draw][column]` flattened (`width` columns), one vector
/// per chain.
pub fn chain_columns(
    flat: &[f64],
    n_chains: usize,
    n_draws: usize,
    width: usize,
    k: usize,
) -> Vec<Vec<f64>> {
    (0..n_chains)
        .map(|c| {
            (0..n_draws)
                .map(|d| flat[(c * n_draws + d) * width + k])
                .collect()
        })
        .collect()
}

/// Sampler facts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SamplerSummary {
    /// Settings used.
    pub settings: NutsConfig,
    /// Per chain.
    pub chains: Vec<ChainStats>,
    /// Total divergences.
    pub divergences: u64,
    /// Smallest bulk ESS over velocities.
    pub min_ess_bulk: f64,
    /// Smallest tail ESS over velocities.
    pub min_ess_tail: f64,
    /// Largest R̂ over velocities.
    pub max_rhat: f64,
    /// Wall time of the sampler (tuning and draws, all chains), seconds.
    pub time_s: f64,
    /// Wall time of the kept draws only (tuning excluded; the slowest chain), seconds.
    pub draws_time_s: f64,
    /// min_ess_bulk / time_s.
    pub min_ess_bulk_per_s: f64,
}

/// Wall times, seconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Timings {
    /// Model set-up and graph report.
    pub setup_s: f64,
    /// Warm start.
    pub warm_start_s: f64,
    /// Laplace.
    pub laplace_s: f64,
    /// Sampler.
    pub nuts_s: f64,
    /// Summaries, diagnostics, PPC.
    pub summaries_s: f64,
    /// Everything.
    pub total_s: f64,
}

/// The serialisable summary of a fit (`fit_summary.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitSummary {
    /// The model file used.
    pub model: ModelSpec,
    /// Settings.
    pub settings: FitConfig,
    /// Graph structure.
    pub graph: GraphReport,
    /// Nodes fit.
    pub n_fitted: usize,
    /// Warm start.
    pub warm_start: WarmStartReport,
    /// Laplace.
    pub laplace: LaplaceReport,
    /// Sampler (NUTS method only).
    pub sampler: Option<SamplerSummary>,
    /// Hyperparameters.
    pub hypers: Vec<HyperSummary>,
    /// Posterior predictive checks.
    pub ppc: PpcSummary,
    /// Velocities whose posterior is multimodal ([`posterior_multimodal`], or
    /// [`coupled_to_modes`]: their chains disagree only through a multimodal neighbour's
    /// modes; NUTS only).
    #[serde(default)]
    pub n_multimodal: usize,
    /// Of `n_multimodal`, those reported through a neighbour's modes ([`coupled_to_modes`]).
    #[serde(default)]
    pub n_multimodal_coupled: usize,
    /// ℓ, spaxels: the correlation length of the η field drawn after the sampler
    /// ([`model::Model::eta_correlation_length`]; 0 = independent η or none drawn).
    #[serde(default)]
    pub eta_correlation_length_spaxels: f64,
    /// Warnings (thresholds exceeded, masked nodes, ...).
    pub warnings: Vec<String>,
    /// Timings.
    pub timings: Timings,
}

/// Everything a fit produces.
#[derive(Debug, Clone)]
pub struct FitResult {
    /// The summary.
    pub summary: FitSummary,
    /// Per-node summaries.
    pub nodes: NodeSummaries,
    /// Draws (NUTS: chains × draws; Laplace: one chain of draws from the approximation).
    pub draws: Draws,
    /// The model as bound to the graph.
    pub model: Arc<Model>,
    /// The posterior point used for the PPC (θ mean for NUTS, mode for Laplace).
    pub theta_point: Vec<f64>,
}

/// A first map by vector addition along minimum-variance paths from the reference
/// (Dijkstra with edge cost σ_local²): the global analogue of the anchors technique.
pub fn initial_map(graph: &Graph) -> Vec<f64> {
    let n = graph.nodes.len();
    let mut adj: Vec<Vec<(usize, f64, f64)>> = vec![Vec::new(); n];
    for e in graph.edges.iter().filter(|e| e.usable(n)) {
        let w = e.sigma_kms * e.sigma_kms;
        adj[e.a].push((e.b, e.dv_kms, w));
        adj[e.b].push((e.a, -e.dv_kms, w));
    }
    let mut v = vec![f64::NAN; n];
    let mut cost = vec![f64::INFINITY; n];
    #[derive(PartialEq)]
    struct Item(f64, usize);
    impl Eq for Item {}
    impl PartialOrd for Item {
        fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Item {
        fn cmp(&self, o: &Self) -> std::cmp::Ordering {
            o.0.total_cmp(&self.0).then(o.1.cmp(&self.1))
        }
    }
    let r = graph.reference;
    if r >= n {
        return v;
    }
    v[r] = 0.0;
    cost[r] = 0.0;
    let mut heap = BinaryHeap::new();
    heap.push(Item(0.0, r));
    while let Some(Item(c, u)) = heap.pop() {
        if c > cost[u] {
            continue;
        }
        for &(x, dv, w) in &adj[u] {
            if c + w < cost[x] {
                cost[x] = c + w;
                v[x] = v[u] + dv;
                heap.push(Item(c + w, x));
            }
        }
    }
    v
}

fn summarise_scalar(
    chains: &[&[f64]],
    dg: Option<&Diagnoser>,
) -> (f64, f64, [f64; 5], diagnostics::ScalarDiagnostics) {
    let mut all: Vec<f64> = chains.iter().flat_map(|c| c.iter().copied()).collect();
    let n = all.len() as f64;
    let mean = all.iter().sum::<f64>() / n;
    let sd = (all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    all.sort_by(f64::total_cmp);
    let q = [0.025, 0.16, 0.5, 0.84, 0.975].map(|p| quantile_sorted(&all, p));
    let d = match dg {
        Some(dg) => dg.scalar(chains),
        None => diagnostics::ScalarDiagnostics {
            rhat: f64::NAN,
            ess_bulk: f64::NAN,
            ess_tail: f64::NAN,
            ess_mean: f64::NAN,
            mcse_mean: f64::NAN,
        },
    };
    (mean, sd, q, d)
}

/// How far (in prior sds of ln x) a learnt hyperparameter may sit from its prior centre
/// before the fit is refused as run to a bound: 8 (a prior density e⁻³² below its peak).
pub const HYPER_BOUND_SDS: f64 = 8.0;

/// Refuses a mode that is not a posterior, with one sentence saying why and what to do: a
/// non-finite objective, parameter or marginal sd (the step diverged), or a learnt
/// hyperparameter run to a bound (more than [`HYPER_BOUND_SDS`] prior sds of ln x from the
/// prior centre: the data say nothing about it and the prior alone holds it, e.g. the edge
/// scale s collapsing towards 0 on a graph with too few cycles).
fn check_mode(
    model: &Model,
    theta: &[f64],
    objective: f64,
    sd: Option<&[f64]>,
    stage: &str,
    report: &GraphReport,
) -> Result<()> {
    use self::model::HyperPrior;
    let bad_sd = sd.is_some_and(|sd| sd.iter().any(|x| !x.is_finite()));
    if !objective.is_finite() || theta.iter().any(|x| !x.is_finite()) || bad_sd {
        return Err(crate::Error::data(format!(
            "the global fit's {stage} diverged (non-finite {}) on a graph of {} usable edges and {} independent cycles: check the edges for absurd values or fit with more edge sets (a cube or a map directory)",
            if bad_sd { "marginal variances" } else { "log posterior or parameters" },
            report.n_usable_edges,
            report.n_independent_cycles
        )));
    }
    let spec = &model.spec;
    for (name, i, f, _) in model.hyper_slots() {
        let x = if name == model::modulation::SLOPE_NAME {
            f(theta[i]).exp()
        } else {
            f(theta[i])
        };
        let mod_prior = HyperPrior::Lognormal {
            mu: 0.0,
            sigma: spec.error_model.modulation.prior_sd,
        };
        let (prior, what) = match name {
            "scale" => (spec.error_model.scale, "edge-error scale s"),
            "floor_kms" => (spec.error_model.floor_kms, "edge-error floor tau (km/s)"),
            n if n.starts_with("scale_ratio_") => (mod_prior, "edge-error scale ratio"),
            // β enters as g = exp(β x): checked as the ratio exp(β).
            model::modulation::SLOPE_NAME => (mod_prior, "edge-error S/N slope (as exp)"),
            _ => (
                HyperPrior::Halfnormal {
                    scale: spec.smoothness.sd_prior_scale_kms,
                },
                "CAR sd (km/s)",
            ),
        };
        // ln x in prior sds from the prior centre (half-normal: ln of x/scale, sd 1).
        let dist = match prior {
            HyperPrior::Lognormal { mu, sigma } => (x.ln() - mu) / sigma,
            HyperPrior::Halfnormal { scale } => {
                let z = (x / scale).ln();
                if z > 0.0 {
                    x / scale
                } else {
                    z
                }
            }
            HyperPrior::Fixed { .. } => 0.0,
        };
        if !(dist.abs() <= HYPER_BOUND_SDS) {
            return Err(crate::Error::data(format!(
                "the global fit's {stage} ran the learnt {what} to a bound ({x:.3e}, {:.0} prior sds from its prior centre): the graph's {} usable edges and {} independent cycles cannot determine it, so no posterior is written; fit a cube or a `velmap map` directory (all edge sets) or fix it in the model file",
                dist.abs(),
                report.n_usable_edges,
                report.n_independent_cycles
            )));
        }
    }
    Ok(())
}

/// Fits `graph` with the model `spec`, from the initial map `init` (km/s per node; the
/// minimum-variance vector-addition map of [`initial_map`] if `None`).
pub fn fit(
    graph: &Graph,
    spec: &ModelSpec,
    init: Option<&[f64]>,
    cfg: &FitConfig,
    progress: Option<&(dyn Fn(ProgressUpdate) -> std::ops::ControlFlow<()> + Sync)>,
) -> Result<FitResult> {
    let t_all = std::time::Instant::now();
    let mut timings = Timings::default();
    let t = std::time::Instant::now();
    let report = graph.report();
    let model = Arc::new(Model::new(spec, graph)?);
    let v0 = match init {
        Some(v) if v.len() == graph.nodes.len() => v.to_vec(),
        Some(v) => {
            return Err(crate::Error::config(format!(
                "the initial map has {} values for {} nodes",
                v.len(),
                graph.nodes.len()
            )))
        }
        None => initial_map(graph),
    };
    let theta0 = model.initial_theta(&v0);
    timings.setup_s = t.elapsed().as_secs_f64();

    let (theta_ws, ws) = warmstart::warm_start(&model, theta0, &cfg.warm_start)?;
    timings.warm_start_s = ws.time_s;
    check_mode(&model, &theta_ws, ws.objective, None, "warm start", &report)?;
    let lap = laplace::laplace(&model, theta_ws, &cfg.laplace)?;
    timings.laplace_s = lap.report.time_s;
    check_mode(
        &model,
        &lap.mode,
        lap.report.objective,
        Some(&lap.sd),
        "Laplace step",
        &report,
    )?;
    let factor = Arc::new(lap.factor.clone());

    let m = model.active.len();
    let nn = graph.nodes.len();
    let slots = model.hyper_slots();
    let nh = slots.len();
    let mut warnings = Vec::new();
    if !report.masked.is_empty() {
        warnings.push(format!(
            "{} of {} spaxels are not connected to the reference and are masked (see graph.masked)",
            report.masked.len(),
            nn
        ));
    }
    if ws.grad_norm > 1e-3 && lap.report.grad_norm > 1e-3 && lap.report.dof_shift == 0.0 {
        warnings.push(format!(
            "the optimiser did not converge (gradient norm {:.3e})",
            lap.report.grad_norm
        ));
    }

    let mut nodes = NodeSummaries {
        mean: vec![f64::NAN; nn],
        sd: vec![f64::NAN; nn],
        q025: vec![f64::NAN; nn],
        q160: vec![f64::NAN; nn],
        q500: vec![f64::NAN; nn],
        q840: vec![f64::NAN; nn],
        q975: vec![f64::NAN; nn],
        rhat: vec![f64::NAN; nn],
        ess_bulk: vec![f64::NAN; nn],
        ess_tail: vec![f64::NAN; nn],
        mcse_mean: vec![f64::NAN; nn],
        fitted: (0..nn).map(|i| model.node_to_active[i].is_some()).collect(),
        multimodal: vec![false; nn],
    };
    let mut n_mode_coupled = 0;
    let t = std::time::Instant::now();
    let (draws, sampler, hypers, theta_point) = match cfg.method {
        Method::Laplace => {
            // Analytic Gaussian summaries; draws from the approximation for the outputs.
            let vmode = model.node_velocities(&lap.mode, None);
            let omega = model.omegas(&lap.mode);
            let zq = [
                -1.959963984540054,
                -0.994457883209753,
                0.0,
                0.994457883209753,
                1.959963984540054,
            ];
            let cref = omega[model.ref_active];
            for (k, &node) in model.active.iter().enumerate() {
                let var_w = model.layout.vel[k].map_or(0.0, |i| lap.sd[i].powi(2));
                let var = if model.eta_posthoc() && k != model.ref_active {
                    var_w + omega[k].powi(2) + cref * cref
                        - 2.0 * model.posthoc_correlation(k, model.ref_active) * omega[k] * cref
                } else {
                    var_w
                };
                let sd = var.sqrt();
                nodes.mean[node] = vmode[node];
                nodes.sd[node] = sd;
                let q: Vec<f64> = zq.iter().map(|z| vmode[node] + z * sd).collect();
                nodes.q025[node] = q[0];
                nodes.q160[node] = q[1];
                nodes.q500[node] = q[2];
                nodes.q840[node] = q[3];
                nodes.q975[node] = q[4];
            }
            let nd = cfg.nuts.draws as usize;
            let mut rng =
                rand::rngs::StdRng::seed_from_u64(nuts::mix_seed(cfg.nuts.seed, u64::MAX));
            let dim = model.dim();
            let (mut z, mut work, mut th) = (vec![0.0; dim], vec![0.0; dim], vec![0.0; dim]);
            let mut vel = Vec::with_capacity(nd * m);
            let mut hyp = Vec::with_capacity(nd * nh);
            for _ in 0..nd {
                z.iter_mut()
                    .for_each(|x| *x = StandardNormal.sample(&mut rng));
                factor.unwhiten(&lap.mode, &z, &mut th, &mut work);
                let xi = model.posthoc_unit(&mut rng);
                let v = model.node_velocities(&th, Some(&xi));
                vel.extend(model.active.iter().map(|&node| v[node]));
                hyp.extend(slots.iter().map(|(_, i, f, _)| f(th[*i])));
            }
            let hypers = slots
                .iter()
                .map(|(name, i, f, _)| {
                    let (mu, sd) = (lap.mode[*i], lap.sd[*i]);
                    let (a, b) = (
                        f(mu - 1.959963984540054 * sd),
                        f(mu + 1.959963984540054 * sd),
                    );
                    let col: Vec<f64> = (0..nd)
                        .map(|d| hyp[d * nh + slots.iter().position(|s| s.1 == *i).unwrap()])
                        .collect();
                    let mean = col.iter().sum::<f64>() / nd.max(1) as f64;
                    let sdv = (col.iter().map(|x| (x - mean).powi(2)).sum::<f64>()
                        / (nd.max(2) - 1) as f64)
                        .sqrt();
                    HyperSummary {
                        name: name.to_string(),
                        mean,
                        sd: sdv,
                        q025: a.min(b),
                        q500: f(mu),
                        q975: a.max(b),
                        rhat: f64::NAN,
                        ess_bulk: f64::NAN,
                        ess_tail: f64::NAN,
                    }
                })
                .collect();
            let draws = Draws {
                n_chains: 1,
                n_draws: nd,
                nodes: model.active.clone(),
                velocities: vel,
                hyper_names: slots.iter().map(|s| s.0.to_string()).collect(),
                hypers: hyp,
                sample_stats: Vec::new(),
            };
            (draws, None, hypers, lap.mode.clone())
        }
        Method::Nuts => {
            let out = nuts::sample(&model, &lap.mode, &factor, &cfg.nuts, progress)?;
            timings.nuts_s = out.time_s;
            let t2 = std::time::Instant::now();
            let nc = cfg.nuts.chains;
            let nd = out.n_draws;
            let dg = Diagnoser::new(nd / 2);
            #[allow(clippy::type_complexity)]
            // (summary, multimodal, unmixed) of each velocity.
            let per_node: Vec<(
                (f64, f64, [f64; 5], diagnostics::ScalarDiagnostics),
                bool,
                bool,
            )> = (0..m)
                .into_par_iter()
                .map(|k| {
                    let cols = chain_columns(&out.velocities, nc, nd, m, k);
                    let refs: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
                    let summ = summarise_scalar(
                        &refs,
                        if k == model.ref_active {
                            None
                        } else {
                            Some(&dg)
                        },
                    );
                    let unmixed_k =
                        unmixed(summ.3.rhat, summ.3.ess_bulk, cfg.rhat_warn, cfg.ess_warn);
                    let multi = k != model.ref_active && posterior_multimodal(&refs, unmixed_k);
                    (summ, multi, unmixed_k)
                })
                .collect();
            // Velocities whose chains disagree only through a multimodal neighbour's modes.
            let multimodal: Vec<bool> = per_node.iter().map(|p| p.1).collect();
            let unmixed_k: Vec<bool> = per_node.iter().map(|p| p.2).collect();
            let coupled = if multimodal.iter().any(|&b| b) {
                // The reference is fixed at 0: it passes no coupling on, so its edges are
                // left out of the walk.
                let mut neighbours = vec![Vec::new(); m];
                for e in graph.edges.iter().filter(|e| e.usable(nn)) {
                    if let (Some(a), Some(b)) =
                        (model.node_to_active[e.a], model.node_to_active[e.b])
                    {
                        if a == model.ref_active || b == model.ref_active {
                            continue;
                        }
                        neighbours[a].push(b);
                        neighbours[b].push(a);
                    }
                }
                neighbours.iter_mut().for_each(|v| {
                    v.sort_unstable();
                    v.dedup();
                });
                let chains = |k: usize| chain_columns(&out.velocities, nc, nd, m, k);
                coupled_to_modes(
                    &neighbours,
                    &chains,
                    &unmixed_k,
                    &multimodal,
                    &dg,
                    cfg.rhat_warn,
                    cfg.ess_warn,
                )
            } else {
                vec![false; m]
            };
            n_mode_coupled = coupled.iter().filter(|&&b| b).count();
            for (k, &node) in model.active.iter().enumerate() {
                let ((mean, sd, q, d), multi, _) = per_node[k];
                nodes.multimodal[node] = multi || coupled[k];
                nodes.mean[node] = mean;
                nodes.sd[node] = sd;
                nodes.q025[node] = q[0];
                nodes.q160[node] = q[1];
                nodes.q500[node] = q[2];
                nodes.q840[node] = q[3];
                nodes.q975[node] = q[4];
                nodes.rhat[node] = d.rhat;
                nodes.ess_bulk[node] = d.ess_bulk;
                nodes.ess_tail[node] = d.ess_tail;
                nodes.mcse_mean[node] = d.mcse_mean;
            }
            let hypers: Vec<HyperSummary> = (0..nh)
                .map(|h| {
                    let cols = chain_columns(&out.hypers, nc, nd, nh, h);
                    let refs: Vec<&[f64]> = cols.iter().map(|c| c.as_slice()).collect();
                    let (mean, sd, q, d) = summarise_scalar(&refs, Some(&dg));
                    HyperSummary {
                        name: out.hyper_names[h].clone(),
                        mean,
                        sd,
                        q025: q[0],
                        q500: q[2],
                        q975: q[4],
                        rhat: d.rhat,
                        ess_bulk: d.ess_bulk,
                        ess_tail: d.ess_tail,
                    }
                })
                .collect();
            let fin = |v: &Vec<f64>| {
                v.iter()
                    .copied()
                    .filter(|x| x.is_finite())
                    .collect::<Vec<f64>>()
            };
            let min_ess_bulk = fin(&nodes.ess_bulk)
                .into_iter()
                .fold(f64::INFINITY, f64::min);
            let min_ess_tail = fin(&nodes.ess_tail)
                .into_iter()
                .fold(f64::INFINITY, f64::min);
            let max_rhat = fin(&nodes.rhat)
                .into_iter()
                .fold(f64::NEG_INFINITY, f64::max);
            let divergences: u64 = out.chains.iter().map(|c| c.divergences).sum();
            let ss = SamplerSummary {
                settings: cfg.nuts,
                chains: out.chains.clone(),
                divergences,
                min_ess_bulk,
                min_ess_tail,
                max_rhat,
                time_s: out.time_s,
                draws_time_s: out.sampling_time_s,
                min_ess_bulk_per_s: min_ess_bulk / out.time_s,
            };
            // Warnings.
            let n_multi = nodes.multimodal.iter().filter(|&&b| b).count();
            if n_multi > 0 {
                warnings.push(format!(
                    "{n_multi} velocities have a multimodal posterior (separate modes, {n_mode_coupled} of them through a neighbour's modes; VEL_MASK bit MULTIMODAL): their mean and sd average the modes"
                ));
            }
            let n_rhat = nodes.rhat.iter().filter(|&&r| r > cfg.rhat_warn).count();
            if n_rhat > 0 {
                warnings.push(format!(
                    "{n_rhat} velocities have R-hat > {} (max {:.4})",
                    cfg.rhat_warn, max_rhat
                ));
            }
            let n_ess = (0..nn)
                .filter(|&i| nodes.ess_bulk[i] < cfg.ess_warn || nodes.ess_tail[i] < cfg.ess_warn)
                .count();
            if n_ess > 0 {
                warnings.push(format!(
                    "{n_ess} velocities have bulk or tail ESS < {} (min bulk {:.0}, min tail {:.0})",
                    cfg.ess_warn, min_ess_bulk, min_ess_tail
                ));
            }
            for h in &hypers {
                if h.rhat > cfg.rhat_warn || h.ess_bulk < cfg.ess_warn || h.ess_tail < cfg.ess_warn
                {
                    warnings.push(format!(
                        "hyperparameter {} mixes poorly (R-hat {:.4}, bulk ESS {:.0}, tail ESS {:.0})",
                        h.name, h.rhat, h.ess_bulk, h.ess_tail
                    ));
                }
            }
            if divergences > 0 {
                warnings.push(format!("{divergences} divergent transitions after tuning"));
            }
            for (c, st) in out.chains.iter().enumerate() {
                if st.ebfmi < 0.3 {
                    warnings.push(format!("chain {c}: E-BFMI {:.2} < 0.3", st.ebfmi));
                }
                if st.max_depth_hits > 0 {
                    warnings.push(format!(
                        "chain {c}: {} draws hit the maximum tree depth",
                        st.max_depth_hits
                    ));
                }
            }
            // θ at the posterior mean of the hyperparameters and velocities for the PPC.
            let mut th = lap.mode.clone();
            for (k, sl) in model.layout.vel.iter().enumerate() {
                if let Some(i) = sl {
                    th[*i] = nodes.mean[model.active[k]];
                }
            }
            for (h, (_, i, _, inverse)) in slots.iter().enumerate() {
                // Back-transform the posterior median of the constrained value.
                th[*i] = inverse(hypers[h].q500);
            }
            let draws = Draws {
                n_chains: nc,
                n_draws: nd,
                nodes: model.active.clone(),
                velocities: out.velocities,
                hyper_names: out.hyper_names,
                hypers: out.hypers,
                sample_stats: nuts::SAMPLE_STATS
                    .iter()
                    .map(|n| n.to_string())
                    .zip(out.sample_stats)
                    .collect(),
            };
            timings.summaries_s += t2.elapsed().as_secs_f64();
            (draws, Some(ss), hypers, th)
        }
    };
    let t3 = std::time::Instant::now();
    let ppc = ppc::ppc(&model, graph, &theta_point);
    if !ppc.outliers.is_empty() {
        warnings.push(format!(
            "{} edges flagged as outliers by the posterior predictive checks",
            ppc.outliers.len()
        ));
    }
    timings.summaries_s += t3.elapsed().as_secs_f64();
    if cfg.method == Method::Laplace {
        timings.summaries_s += t.elapsed().as_secs_f64() - t3.elapsed().as_secs_f64();
    }
    timings.total_s = t_all.elapsed().as_secs_f64();
    let summary = FitSummary {
        model: spec.clone(),
        settings: *cfg,
        graph: report,
        n_fitted: m,
        warm_start: ws,
        laplace: lap.report.clone(),
        sampler,
        hypers,
        ppc,
        n_multimodal: nodes.multimodal.iter().filter(|&&b| b).count(),
        n_multimodal_coupled: n_mode_coupled,
        eta_correlation_length_spaxels: model.eta_correlation_length(),
        warnings,
        timings,
    };
    Ok(FitResult {
        summary,
        nodes,
        draws,
        model,
        theta_point,
    })
}
