//! NUTS (nuts-rs) in coordinates whitened by the Laplace factor.
//!
//! The sampler sees z with θ = θ̂ + Pᵀ L⁻ᵀ z (see [`super::laplace`]): under the Laplace
//! approximation z ~ N(0, I), so the graph's strong correlations (every velocity is tied to
//! the reference through chains of edges) are removed before sampling, and a diagonal mass
//! matrix near the identity suffices. Gradients map back as ∇_z = L⁻¹ P ∇_θ: two sparse
//! triangular solves per evaluation.
//!
//! Chains run in parallel (rayon), each with its own generator seeded from (seed, chain), so
//! the draws depend on the seed only, not on the number of threads.

use std::ops::ControlFlow;
use std::sync::Arc;

use nuts_rs::{
    Chain, CpuLogpFunc, CpuMath, CpuMathError, DiagNutsSettings, HasDims, KineticEnergyKind,
    LogpError, Settings,
};
use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::laplace::SparseFactor;
use super::model::{Model, Scratch};
use crate::{Error, Result};

/// Integrator of the Hamiltonian trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Integrator {
    /// Standard leapfrog (Euclidean kinetic energy).
    Leapfrog,
    /// nuts-rs's geodesic integrator, exact for a standard normal: in whitened coordinates
    /// the posterior is close to one, so trajectories are nearly exact.
    ExactNormal,
}

/// Settings of the sampler.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NutsConfig {
    /// Number of chains (run in parallel). Default 4.
    pub chains: usize,
    /// Tuning (warm-up) iterations per chain, discarded. Default 500: the sampler runs in
    /// coordinates whitened by the Laplace factor, where the posterior is close to N(0, I),
    /// so warm-up has only the step size and a near-identity diagonal metric to learn (the
    /// long metric adaptation behind Stan's and PyMC's 1000 is done analytically). On the
    /// paper-2d demo graph 500 and 1000 give the same R̂, bulk/tail ESS and divergences for
    /// both `gaussian` and `robust`, and the same coverage over 5 seeds × 3 S/N levels
    /// (docs/global.md, "Warm-up length").
    pub tune: u64,
    /// Kept draws per chain. Default 1000.
    pub draws: u64,
    /// Seed of all randomness of the sampler. Default 0.
    pub seed: u64,
    /// Target mean acceptance probability of the step-size adaptation. Default 0.8.
    pub target_accept: f64,
    /// Maximum tree depth (at most 2^max_depth leapfrog steps per draw). Default 10.
    pub max_depth: u64,
    /// Integrator. Default leapfrog.
    pub integrator: Integrator,
    /// Step-size jitter j: each draw's step is multiplied by a uniform factor in
    /// [1 − j, 1 + j] (0 ≤ j < 1; 0 = none). Breaks the periodicity of nearly exact
    /// trajectories (the `exact-normal` integrator). Default 0.1 (nuts-rs's own default, which
    /// every fit so far has used: the recorded configurations that say 0 predate this field's
    /// being passed through).
    pub step_jitter: f64,
}

impl Default for NutsConfig {
    fn default() -> Self {
        NutsConfig {
            chains: 4,
            tune: 500,
            draws: 1000,
            seed: 0,
            target_accept: 0.8,
            max_depth: 10,
            integrator: Integrator::Leapfrog,
            step_jitter: 0.1,
        }
    }
}

/// A progress report, sent after every iteration of every chain.
#[derive(Debug, Clone, Copy)]
pub struct ProgressUpdate {
    /// Chain index.
    pub chain: usize,
    /// Iterations done by this chain (tuning included).
    pub done: u64,
    /// Iterations this chain will do.
    pub total: u64,
    /// Whether the chain is still tuning.
    pub tuning: bool,
    /// Divergences of this chain so far (after tuning).
    pub divergences: u64,
}

/// Per-chain sampler facts (kept draws only).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainStats {
    /// Divergent transitions.
    pub divergences: u64,
    /// Mean tree depth.
    pub mean_tree_depth: f64,
    /// Draws that hit the maximum tree depth.
    pub max_depth_hits: u64,
    /// Step size after tuning.
    pub step_size: f64,
    /// Energy Bayesian fraction of missing information.
    pub ebfmi: f64,
    /// Mean number of gradient evaluations per draw.
    pub mean_gradients: f64,
    /// Mean number of gradient evaluations per tuning iteration.
    pub mean_gradients_tune: f64,
}

/// The per-draw sampler statistics, with ArviZ's `sample_stats` names: `diverging` (1 if
/// the trajectory diverged, else 0), `energy` (Hamiltonian at the draw), `tree_depth`,
/// `step_size` (after adaptation), `n_steps` (leapfrog steps of the trajectory) and `lp`
/// (log posterior density at the draw, up to a constant).
pub const SAMPLE_STATS: [&str; 6] = [
    "diverging",
    "energy",
    "tree_depth",
    "step_size",
    "n_steps",
    "lp",
];

/// Raw output of the sampler: θ-space quantities already mapped to velocities.
#[derive(Debug, Clone)]
pub struct NutsOutput {
    /// Velocities of the active nodes, `[chain][draw][node]` flattened, km/s.
    pub velocities: Vec<f64>,
    /// Hyperparameters (constrained), `[chain][draw][hyper]` flattened.
    pub hypers: Vec<f64>,
    /// Hyperparameter names.
    pub hyper_names: Vec<String>,
    /// Per-chain facts.
    pub chains: Vec<ChainStats>,
    /// Kept draws per chain.
    pub n_draws: usize,
    /// Per-draw sampler statistics of the kept draws, `[chain][draw]` flattened, in the
    /// order and with the names of [`SAMPLE_STATS`].
    pub sample_stats: Vec<Vec<f64>>,
    /// Wall time of all chains (tuning and sampling), seconds.
    pub time_s: f64,
    /// Wall time of the kept draws only (max over chains of its sampling phase), seconds.
    pub sampling_time_s: f64,
}

#[derive(Debug, thiserror::Error)]
#[error("the log density is not finite at this point")]
struct NonFinite;

impl LogpError for NonFinite {
    fn is_recoverable(&self) -> bool {
        true
    }
}

struct WhitenedLogp {
    model: Arc<Model>,
    mode: Arc<Vec<f64>>,
    factor: Arc<SparseFactor>,
    theta: Vec<f64>,
    gtheta: Vec<f64>,
    work: Vec<f64>,
    scratch: Scratch,
}

impl HasDims for WhitenedLogp {
    fn dim_sizes(&self) -> std::collections::HashMap<String, u64> {
        std::collections::HashMap::from([
            (
                "unconstrained_parameter".to_string(),
                self.mode.len() as u64,
            ),
            ("dim".to_string(), self.mode.len() as u64),
        ])
    }
}

impl CpuLogpFunc for WhitenedLogp {
    type LogpError = NonFinite;
    type FlowParameters = ();
    type ExpandedVector = Vec<f64>;

    fn dim(&self) -> usize {
        self.mode.len()
    }

    fn logp(&mut self, z: &[f64], grad: &mut [f64]) -> std::result::Result<f64, NonFinite> {
        self.factor
            .unwhiten(&self.mode, z, &mut self.theta, &mut self.work);
        let lp = self
            .model
            .logp_grad_with(&self.theta, &mut self.gtheta, &mut self.scratch);
        // One non-finite component makes the sum non-finite (a vectorised pass).
        if !lp.is_finite() || !self.gtheta.iter().sum::<f64>().is_finite() {
            return Err(NonFinite);
        }
        self.factor.whiten_grad(&self.gtheta, grad);
        Ok(lp)
    }

    fn expand_vector<R>(
        &mut self,
        _rng: &mut R,
        array: &[f64],
    ) -> std::result::Result<Vec<f64>, CpuMathError>
    where
        R: rand::Rng + ?Sized,
    {
        Ok(array.to_vec())
    }
}

/// The sampler's progress callback reporting to `progress`: one stage, `sampling`, over all
/// chains' iterations (`chains * per_chain`), and a stop when `progress` is cancelled.
pub fn progress_callback(
    progress: &dyn crate::progress::Progress,
    chains: usize,
    per_chain: u64,
) -> impl Fn(ProgressUpdate) -> ControlFlow<()> + Sync + '_ {
    progress.stage("sampling", chains as u64 * per_chain);
    let done = std::sync::Mutex::new(vec![0u64; chains]);
    move |u| {
        let mut d = done.lock().expect("progress lock");
        if u.chain < d.len() && u.done > d[u.chain] {
            progress.inc(u.done - d[u.chain]);
            d[u.chain] = u.done;
        }
        if progress.cancelled() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

/// A 64-bit mix (splitmix64) to derive per-chain seeds.
pub fn mix_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed
        ^ stream
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Runs `cfg.chains` chains in parallel around the Laplace approximation (`mode`, `factor`).
pub fn sample(
    model: &Arc<Model>,
    mode: &[f64],
    factor: &Arc<SparseFactor>,
    cfg: &NutsConfig,
    progress: Option<&(dyn Fn(ProgressUpdate) -> ControlFlow<()> + Sync)>,
) -> Result<NutsOutput> {
    if cfg.chains == 0 || cfg.draws == 0 {
        return Err(Error::config("--chains and --draws must be at least 1"));
    }
    if !(cfg.target_accept > 0.0 && cfg.target_accept < 1.0) {
        return Err(Error::config(format!(
            "--target-accept must be in (0, 1), got {}",
            cfg.target_accept
        )));
    }
    if cfg.max_depth == 0 || cfg.max_depth > 20 {
        return Err(Error::config(format!(
            "--max-depth must be in 1..=20, got {}",
            cfg.max_depth
        )));
    }
    let t0 = std::time::Instant::now();
    let dim = mode.len();
    let m = model.active.len();
    let slots = model.hyper_slots();
    let hyper_names: Vec<String> = slots.iter().map(|s| s.0.to_string()).collect();
    let nh = slots.len();
    let mode = Arc::new(mode.to_vec());
    let mut settings = DiagNutsSettings {
        num_tune: cfg.tune,
        num_draws: cfg.draws,
        maxdepth: cfg.max_depth,
        num_chains: cfg.chains,
        seed: cfg.seed,
        ..Default::default()
    };
    settings.adapt_options.step_size_settings.target_accept = cfg.target_accept;
    if !(0.0..1.0).contains(&cfg.step_jitter) {
        return Err(Error::config(format!(
            "step jitter must be in [0, 1), got {}",
            cfg.step_jitter
        )));
    }
    settings.adapt_options.step_size_settings.jitter =
        (cfg.step_jitter > 0.0).then_some(cfg.step_jitter);
    settings.trajectory_kind = match cfg.integrator {
        Integrator::Leapfrog => KineticEnergyKind::Euclidean,
        Integrator::ExactNormal => KineticEnergyKind::ExactNormal,
    };
    type ChainOut = (Vec<f64>, Vec<f64>, Vec<Vec<f64>>, ChainStats, f64);
    let run_chain = |c: usize| -> Result<ChainOut> {
        let logp = WhitenedLogp {
            model: model.clone(),
            mode: mode.clone(),
            factor: factor.clone(),
            theta: vec![0.0; dim],
            gtheta: vec![0.0; dim],
            work: vec![0.0; dim],
            scratch: Scratch::default(),
        };
        let mut rng = rand::rngs::StdRng::seed_from_u64(mix_seed(cfg.seed, 2 * c as u64));
        let mut eta_rng = rand::rngs::StdRng::seed_from_u64(mix_seed(cfg.seed, 2 * c as u64 + 1));
        let mut chain = settings
            .new_chain(c as u64, CpuMath::new(logp), &mut rng)
            .map_err(|e| Error::config(format!("sampler settings: {e}")))?;
        // Start at a draw of the Laplace approximation (shrunk a little).
        let z0: Vec<f64> = (0..dim)
            .map(|_| {
                let x: f64 = StandardNormal.sample(&mut rng);
                0.5 * x
            })
            .collect();
        chain
            .set_position(&z0)
            .map_err(|e| {
                Error::data(format!(
                    "the sampler could not start at the Laplace mode ({}); the model may not suit these edges (try --model gaussian)",
                    first_line(&e.to_string())
                ))
            })?;
        let total = cfg.tune + cfg.draws;
        let nd = cfg.draws as usize;
        let mut vel = Vec::with_capacity(nd * m);
        let mut hyp = Vec::with_capacity(nd * nh);
        let mut energies = Vec::with_capacity(nd);
        let mut per_draw: Vec<Vec<f64>> = vec![Vec::with_capacity(nd); SAMPLE_STATS.len()];
        let (mut div, mut depth_sum, mut depth_hits, mut grads, mut step) =
            (0u64, 0u64, 0u64, 0u64, f64::NAN);
        let mut grads_tune = 0u64;
        let mut theta = vec![0.0; dim];
        let mut work = vec![0.0; dim];
        let mut xi = vec![0.0; m];
        let mut t_sample = None;
        for it in 0..total {
            let tuning = it < cfg.tune;
            if !tuning && t_sample.is_none() {
                t_sample = Some(std::time::Instant::now());
            }
            let (z, _, stats, prog) = chain.expanded_draw().map_err(|e| {
                Error::data(format!(
                    "the sampler failed in chain {c} ({})",
                    first_line(&e.to_string())
                ))
            })?;
            if tuning {
                grads_tune += prog.num_gradients;
            } else {
                if prog.diverging {
                    div += 1;
                }
                depth_sum += stats.depth;
                if stats.maxdepth_reached {
                    depth_hits += 1;
                }
                grads += prog.num_gradients;
                step = prog.step_size;
                energies.push(stats.point.energy);
                for (v, x) in per_draw.iter_mut().zip([
                    f64::from(u8::from(prog.diverging)),
                    stats.point.energy,
                    stats.depth as f64,
                    prog.step_size,
                    prog.num_steps as f64,
                    stats.point.logp,
                ]) {
                    v.push(x);
                }
                factor.unwhiten(&mode, &z, &mut theta, &mut work);
                let xis = if model.eta_posthoc() {
                    xi = model.posthoc_unit(&mut eta_rng);
                    Some(&xi[..])
                } else {
                    None
                };
                let v = model.node_velocities(&theta, xis);
                vel.extend(model.active.iter().map(|&node| v[node]));
                hyp.extend(slots.iter().map(|(_, i, f, _)| f(theta[*i])));
            }
            if let Some(p) = progress {
                let flow = p(ProgressUpdate {
                    chain: c,
                    done: it + 1,
                    total,
                    tuning,
                    divergences: div,
                });
                if flow.is_break() {
                    return Err(Error::Interrupted);
                }
            }
        }
        let ebfmi = {
            let n = energies.len();
            let mean = energies.iter().sum::<f64>() / n as f64;
            let var: f64 = energies.iter().map(|e| (e - mean).powi(2)).sum();
            let num: f64 = energies.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum();
            if var > 0.0 {
                num / var
            } else {
                f64::NAN
            }
        };
        let st = ChainStats {
            divergences: div,
            mean_tree_depth: depth_sum as f64 / nd as f64,
            max_depth_hits: depth_hits,
            step_size: step,
            ebfmi,
            mean_gradients: grads as f64 / nd as f64,
            mean_gradients_tune: grads_tune as f64 / cfg.tune.max(1) as f64,
        };
        Ok((
            vel,
            hyp,
            per_draw,
            st,
            t_sample.map_or(0.0, |t| t.elapsed().as_secs_f64()),
        ))
    };
    let results: Vec<Result<ChainOut>> = (0..cfg.chains).into_par_iter().map(run_chain).collect();
    let mut velocities = Vec::with_capacity(cfg.chains * cfg.draws as usize * m);
    let mut hypers = Vec::new();
    let mut chains = Vec::new();
    let mut sample_stats = vec![Vec::new(); SAMPLE_STATS.len()];
    let mut sampling_time_s: f64 = 0.0;
    for r in results {
        let (v, h, ps, s, t) = r?;
        velocities.extend(v);
        hypers.extend(h);
        for (all, one) in sample_stats.iter_mut().zip(ps) {
            all.extend(one);
        }
        chains.push(s);
        sampling_time_s = sampling_time_s.max(t);
    }
    Ok(NutsOutput {
        velocities,
        hypers,
        hyper_names,
        chains,
        n_draws: cfg.draws as usize,
        sample_stats,
        time_s: t0.elapsed().as_secs_f64(),
        sampling_time_s,
    })
}

/// The first line of a sampler error (nuts-rs appends a backtrace to some of them).
fn first_line(s: &str) -> &str {
    s.lines().next().unwrap_or("").trim_end_matches(':')
}
