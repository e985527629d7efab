//! Warm start: the posterior mode by L-BFGS (argmin), from an initial map.
//!
//! As in argmin, the problem (cost and gradient of the negative log posterior, [`Objective`])
//! is separate from the solver (L-BFGS with a Moré–Thuente line search) and the executor.

use argmin::core::{CostFunction, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use serde::{Deserialize, Serialize};

use super::model::Model;
use crate::{Error, Result};

/// Settings of the warm start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WarmStartConfig {
    /// Maximum L-BFGS iterations. Default 5000.
    pub max_iters: u64,
    /// L-BFGS history length (pairs of vectors). Default 20.
    pub memory: usize,
    /// Stop when the gradient's Euclidean norm (of the negative log posterior, per unit of θ)
    /// is below this. Default 1e-6.
    pub tol_grad: f64,
}

impl Default for WarmStartConfig {
    fn default() -> Self {
        WarmStartConfig { max_iters: 5000, memory: 20, tol_grad: 1e-6 }
    }
}

/// What the warm start did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WarmStartReport {
    /// L-BFGS iterations.
    pub iterations: u64,
    /// Negative log posterior at the start (up to a constant).
    pub initial_objective: f64,
    /// Negative log posterior at the end.
    pub objective: f64,
    /// Euclidean norm of its gradient at the end.
    pub grad_norm: f64,
    /// argmin's termination reason.
    pub termination: String,
    /// Wall time, seconds.
    pub time_s: f64,
}

/// The negative log posterior of a [`Model`], as an argmin problem.
pub struct Objective<'a> {
    /// The model.
    pub model: &'a Model,
}

impl CostFunction for Objective<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, p: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        let mut g = vec![0.0; p.len()];
        let lp = self.model.logp_grad(p, &mut g);
        if lp.is_finite() {
            Ok(-lp)
        } else {
            Ok(f64::INFINITY)
        }
    }
}

impl Gradient for Objective<'_> {
    type Param = Vec<f64>;
    type Gradient = Vec<f64>;
    fn gradient(&self, p: &Vec<f64>) -> std::result::Result<Vec<f64>, argmin::core::Error> {
        let mut g = vec![0.0; p.len()];
        self.model.logp_grad(p, &mut g);
        g.iter_mut().for_each(|x| *x = -*x);
        Ok(g)
    }
}

fn norm(g: &[f64]) -> f64 {
    g.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Runs L-BFGS from `theta0`; returns the mode and the report.
pub fn warm_start(model: &Model, theta0: Vec<f64>, cfg: &WarmStartConfig) -> Result<(Vec<f64>, WarmStartReport)> {
    let t0 = std::time::Instant::now();
    let mut g = vec![0.0; theta0.len()];
    let lp0 = model.logp_grad(&theta0, &mut g);
    if !lp0.is_finite() {
        return Err(Error::data("the log posterior is not finite at the initial map"));
    }
    let ls = MoreThuenteLineSearch::new();
    let solver = LBFGS::new(ls, cfg.memory.max(1))
        .with_tolerance_grad(cfg.tol_grad)
        .and_then(|s| s.with_tolerance_cost(0.0))
        .map_err(|e| Error::config(format!("warm start settings: {e}")))?;
    let res = Executor::new(Objective { model }, solver)
        .configure(|state| state.param(theta0.clone()).max_iters(cfg.max_iters))
        .run();
    let (theta, iterations, termination) = match res {
        Ok(r) => {
            let st = r.state();
            let p = st.get_best_param().cloned().unwrap_or_else(|| theta0.clone());
            (p, st.get_iter(), format!("{:?}", st.get_termination_status()))
        }
        Err(e) => return Err(Error::data(format!("the warm-start optimiser failed: {e}"))),
    };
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
