//! Simulation-based calibration (Talts et al. 2018, arXiv:1804.06788) of the global fit on a
//! given graph structure.
//!
//! Each replicate draws the hyperparameters from their priors and the edge estimates from
//! the model itself, on the nodes, edges, local σ and bins passed of `graph`: s from its
//! prior, η_i ~ N(0, ω_i(s)²), ξ_e ~ N(0, (s σ̂_e)²) or t_ν(0, s σ̂_e), and
//! d_e = (v_b + η_b) − (v_a + η_a) + ξ_e around a fixed velocity field v (the velocities'
//! prior is flat, and the posterior of a location parameter under a flat prior is
//! translation-equivariant, so any fixed field, here v = 0, gives the same rank distribution). The fit's
//! thinned draws then rank the true value of one velocity (a node drawn per replicate, so
//! the ranks are independent across replicates) and of s. If the sampler and the model code
//! are right, the ranks are uniform: a χ² test on `bins` bins gives the p-values.
//!
//! This checks the inference (the sampler, the Laplace approximation, the η draws) against
//! the model's own generative process, not the model against real data: the coverage on
//! mocks with known truth ([`crate::validate::global`]) does that.

use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, StandardNormal, StudentT};
use serde::Serialize;
use statrs::distribution::{ChiSquared, ContinuousCDF};

use super::graph::Graph;
use super::model::modulation::N_GROUPS;
use super::model::{HyperPrior, Likelihood, Model, ModelSpec};
use super::{fit, FitConfig};
use crate::{Error, Result};

/// One SBC run's ranks and uniformity tests.
#[derive(Debug, Clone, Serialize)]
pub struct SbcResult {
    /// Model name.
    pub model: String,
    /// Replicates fitted.
    pub replicates: usize,
    /// Posterior draws each rank is taken among (after thinning): ranks are 0..=n_draws.
    pub n_draws: usize,
    /// Histogram bins.
    pub bins: usize,
    /// Rank histogram of one velocity per replicate (counts per bin).
    pub hist_velocity: Vec<u64>,
    /// χ² uniformity p-value of the velocity ranks.
    pub p_velocity: f64,
    /// Rank histogram of the edge scale s (empty if s is fixed).
    pub hist_scale: Vec<u64>,
    /// χ² uniformity p-value of the s ranks (NaN if s is fixed).
    pub p_scale: f64,
    /// Replicates whose fit failed (reported, not ranked), with the reason.
    pub failures: Vec<String>,
    /// Wall time, seconds.
    pub time_s: f64,
}

/// χ² uniformity p-value of a histogram.
pub fn uniformity_p(hist: &[u64]) -> f64 {
    let n: u64 = hist.iter().sum();
    let k = hist.len();
    if n == 0 || k < 2 {
        return f64::NAN;
    }
    let e = n as f64 / k as f64;
    let chi2: f64 = hist.iter().map(|&o| (o as f64 - e).powi(2) / e).sum();
    ChiSquared::new((k - 1) as f64).map_or(f64::NAN, |d| 1.0 - d.cdf(chi2))
}

fn draw_prior(p: HyperPrior, rng: &mut impl rand::Rng) -> f64 {
    let z: f64 = StandardNormal.sample(rng);
    match p {
        HyperPrior::Fixed { value } => value,
        HyperPrior::Lognormal { mu, sigma } => (mu + sigma * z).exp(),
        HyperPrior::Halfnormal { scale } => (scale * z).abs(),
    }
}

/// Runs `replicates` SBC replicates of `spec` on the structure of `graph` (its usable edges
/// between nodes connected to the reference), fitting each with `cfg` and ranking among every
/// `thin`-th draw, in `bins` histogram bins. The true velocity field is 0 everywhere (any
/// fixed field gives the same ranks, see the module header). Models with the spatial prior are refused (their velocity prior is not
/// flat, so a fixed field is not a draw from it).
pub fn sbc(
    graph: &Graph,
    spec: &ModelSpec,
    cfg: &FitConfig,
    replicates: usize,
    thin: usize,
    bins: usize,
    seed: u64,
) -> Result<SbcResult> {
    if spec.smoothness.enabled {
        return Err(Error::config(format!(
            "SBC needs a model with a flat velocity prior; {} has the spatial (CAR) prior",
            spec.name
        )));
    }
    if replicates == 0 || bins < 2 || thin == 0 {
        return Err(Error::config(
            "SBC needs at least 1 replicate, 2 bins and thinning ≥ 1",
        ));
    }
    let t0 = std::time::Instant::now();
    let model = Model::new(spec, graph)?;
    let m = model.active.len();
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let (mut hv, mut hs) = (vec![0u64; bins], vec![0u64; bins]);
    let learnt_s = !matches!(spec.error_model.scale, HyperPrior::Fixed { .. });
    let mut failures = Vec::new();
    let mut n_draws = 0;
    for rep in 0..replicates {
        let s = draw_prior(spec.error_model.scale, &mut rng);
        let tau = draw_prior(spec.error_model.floor_kms, &mut rng);
        // θ of the drawn hyperparameters (the velocities are 0, see above).
        let mut theta = vec![0.0; model.dim()];
        if let Some(i) = model.layout.log_s {
            theta[i] = s.ln();
        }
        if let Some(i) = model.layout.log_tau {
            theta[i] = tau.ln();
        }
        let n_mod = model.layout.log_ratio.map_or(0, |_| N_GROUPS - 1);
        let mod_slots = model
            .layout
            .log_ratio
            .map(|i| i..i + n_mod)
            .into_iter()
            .flatten();
        for i in mod_slots.chain(model.layout.snr_slope) {
            let z: f64 = StandardNormal.sample(&mut rng);
            theta[i] = spec.error_model.modulation.prior_sd * z;
        }
        let omega = model.omegas(&theta);
        let psi = model.posthoc_unit(&mut rng);
        let eta: Vec<f64> = (0..m).map(|k| omega[k] * psi[k]).collect();
        let mut g = graph.clone();
        for (k, e) in model.edges.iter().enumerate() {
            let sd = model.edge_sigma(&theta, k);
            let xi = match spec.likelihood {
                Likelihood::Gaussian => {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    z
                }
                Likelihood::StudentT { nu } => StudentT::new(nu)
                    .map_err(|e| Error::config(format!("Student-t ν: {e}")))?
                    .sample(&mut rng),
            };
            // v_true = 0: the edge sees only the η difference and its own error.
            g.edges[e.graph_edge].dv_kms = eta[e.b] - eta[e.a] + sd * xi;
        }
        let mut c = *cfg;
        c.nuts.seed = cfg.nuts.seed.wrapping_add(rep as u64);
        let r = match fit(&g, spec, None, &c, None) {
            Ok(r) => r,
            Err(e) => {
                failures.push(format!("replicate {rep}: {e}"));
                continue;
            }
        };
        let d = &r.draws;
        let nd = d.n_chains * d.n_draws;
        let kept: Vec<usize> = (0..nd).step_by(thin).collect();
        n_draws = kept.len();
        let rank_bin = |rank: usize| ((rank * bins) / (kept.len() + 1)).min(bins - 1);
        // One non-reference velocity per replicate.
        let cols: Vec<usize> = (0..d.nodes.len())
            .filter(|&j| d.nodes[j] != graph.reference)
            .collect();
        if cols.is_empty() {
            return Err(Error::data("SBC graph has no node besides the reference"));
        }
        let j = cols[rng.random_range(0..cols.len())];
        // The true v_i − v_ref is 0 (see above).
        let rank = kept
            .iter()
            .filter(|&&t| d.velocities[t * d.nodes.len() + j] < 0.0)
            .count();
        hv[rank_bin(rank)] += 1;
        if learnt_s {
            if let Some(h) = d.hyper_names.iter().position(|n| n == "scale") {
                let nh = d.hyper_names.len();
                let rank = kept.iter().filter(|&&t| d.hypers[t * nh + h] < s).count();
                hs[rank_bin(rank)] += 1;
            }
        }
    }
    Ok(SbcResult {
        model: spec.name.clone(),
        replicates,
        n_draws,
        bins,
        p_velocity: uniformity_p(&hv),
        hist_velocity: hv,
        p_scale: if learnt_s {
            uniformity_p(&hs)
        } else {
            f64::NAN
        },
        hist_scale: if learnt_s { hs } else { Vec::new() },
        failures,
        time_s: t0.elapsed().as_secs_f64(),
    })
}
