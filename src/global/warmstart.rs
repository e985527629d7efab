//! Warm start: the posterior mode by L-BFGS (argmin), from an initial map.
//!
//! As in argmin, the problem (cost and gradient of the negative log posterior, [`Objective`])
//! is separate from the solver (L-BFGS with a Moré–Thuente line search) and the executor.
//!
//! The graph makes the problem badly conditioned (velocities far from the reference are
//! tied to it through chains of edges; plain L-BFGS needed ~600 iterations on the MaNGA-size
//! graph). So L-BFGS runs in coordinates preconditioned by the Fisher information at the
//! initial point, θ = θ₀ + Pᵀ L₀⁻ᵀ z (see [`super::laplace`]); for the `gaussian` model the
//! problem is then exactly isotropic and one line search finds the mode.

use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use serde::{Deserialize, Serialize};

use super::laplace::{fisher_factor, SparseFactor};
use super::model::Model;
use crate::{Error, Result};

/// Settings of the warm start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WarmStartConfig {
    /// Maximum L-BFGS iterations (all rounds). Default 300.
    pub max_iters: u64,
    /// L-BFGS history length (pairs of vectors). Default 20.
    pub memory: usize,
    /// Iterations per round; each round refreshes the Fisher preconditioner. Default 25.
    pub iters_per_round: u64,
    /// Stop when the Euclidean norm of the gradient in the preconditioned coordinates
    /// (dimensionless: in units of the posterior sd) is below this. Default 1e-3: the
    /// Laplace step's Fisher-scoring iterations then polish the mode to 1e-8.
    pub tol_grad: f64,
}

impl Default for WarmStartConfig {
    fn default() -> Self {
        WarmStartConfig {
            max_iters: 300,
            memory: 20,
            iters_per_round: 25,
            tol_grad: 1e-3,
        }
    }
}

/// What the warm start did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarmStartReport {
    /// L-BFGS iterations (all rounds).
    pub iterations: u64,
    /// Negative log posterior at the start (up to a constant).
    pub initial_objective: f64,
    /// Negative log posterior at the end.
    pub objective: f64,
    /// Euclidean norm of its gradient (with respect to θ) at the end.
    pub grad_norm: f64,
    /// argmin's termination reason.
    pub termination: String,
    /// Wall time, seconds.
    pub time_s: f64,
}

/// The negative log posterior of a [`Model`] in preconditioned coordinates z, as an argmin
/// problem: θ = θ₀ + Pᵀ L₀⁻ᵀ z.
pub struct Objective<'a> {
    /// The model.
    pub model: &'a Model,
    /// θ₀.
    pub theta0: &'a [f64],
    /// The preconditioner's factor.
    pub factor: &'a SparseFactor,
}

impl Objective<'_> {
    /// θ at z.
    pub fn theta(&self, z: &[f64]) -> Vec<f64> {
        let n = z.len();
        let (mut th, mut work) = (vec![0.0; n], vec![0.0; n]);
        self.factor.unwhiten(self.theta0, z, &mut th, &mut work);
        th
    }
}

impl CostFunction for Objective<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, z: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        let th = self.theta(z);
        let mut g = vec![0.0; z.len()];
        let lp = self.model.logp_grad(&th, &mut g);
        Ok(if lp.is_finite() { -lp } else { f64::INFINITY })
    }
}

impl Gradient for Objective<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, z: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        let th = self.theta(z);
        let mut g = vec![0.0; z.len()];
        self.model.logp_grad(&th, &mut g);
        g.iter_mut().for_each(|x| *x = -*x);
        let mut gz = vec![0.0; z.len()];
        self.factor.whiten_grad(&g, &mut gz);
        Ok(gz)
    }
}

fn norm(g: &[f64]) -> f64 {
    g.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Runs preconditioned L-BFGS from `theta0`; returns the mode and the report.
pub fn warm_start(
    model: &Model,
    theta0: Vec<f64>,
    cfg: &WarmStartConfig,
) -> Result<(Vec<f64>, WarmStartReport)> {
    let t0 = std::time::Instant::now();
    let mut g = vec![0.0; theta0.len()];
    let lp0 = model.logp_grad(&theta0, &mut g);
    if !lp0.is_finite() {
        return Err(Error::data(
            "the log posterior is not finite at the initial map",
        ));
    }
    // Rounds of L-BFGS, each preconditioned by the Fisher information at its start point:
    // the preconditioner is refreshed as the hyperparameters (and the Student-t weights)
    // move, which keeps every round well conditioned.
    let mut theta = theta0;
    let (mut iterations, mut rounds, mut evals) = (0u64, 0usize, 0u64);
    let mut termination = String::new();
    let per_round = cfg.iters_per_round.max(1);
    while iterations < cfg.max_iters {
        let factor = fisher_factor(model, &theta)?;
        let ls = MoreThuenteLineSearch::new();
        let solver = LBFGS::new(ls, cfg.memory.max(1))
            .with_tolerance_grad(cfg.tol_grad)
            .and_then(|s| s.with_tolerance_cost(0.0))
            .map_err(|e| Error::config(format!("warm start settings: {e}")))?;
        let budget = per_round.min(cfg.max_iters - iterations);
        let start = theta.clone();
        let obj = Objective {
            model,
            theta0: &start,
            factor: &factor,
        };
        let res = Executor::new(obj, solver)
            .configure(|state| {
                state
                    .param(vec![0.0; start.len()])
                    .max_iters(budget)
                    .counting(true)
            })
            .run();
        let obj = Objective {
            model,
            theta0: &start,
            factor: &factor,
        };
        let (z, it, status) = match res {
            Ok(r) => {
                let st = r.state();
                evals += st.get_func_counts().values().sum::<u64>();
                let z = st
                    .get_best_param()
                    .cloned()
                    .unwrap_or_else(|| vec![0.0; start.len()]);
                (
                    z,
                    st.get_iter(),
                    format!("{:?}", st.get_termination_status()),
                )
            }
            Err(e) => return Err(Error::data(format!("the warm-start optimiser failed: {e}"))),
        };
        theta = obj.theta(&z);
        iterations += it.max(1);
        rounds += 1;
        // Converged in these coordinates: the gradient in whitened units is small.
        let mut gz = vec![0.0; theta.len()];
        model.logp_grad(&theta, &mut g);
        factor.whiten_grad(&g, &mut gz);
        termination = format!("{status} after {rounds} rounds, {evals} cost/gradient evaluations");
        if norm(&gz) <= cfg.tol_grad || it < budget {
            break;
        }
    }
    let lp = model.logp_grad(&theta, &mut g);
    Ok((
        theta,
        WarmStartReport {
            iterations,
            initial_objective: -lp0,
            objective: -lp,
            grad_norm: norm(&g),
            termination,
            time_s: t0.elapsed().as_secs_f64(),
        },
    ))
}
