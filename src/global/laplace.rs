//! Laplace approximation: the sparse Hessian at the posterior mode, factorised by faer's
//! sparse Cholesky with an AMD fill-reducing ordering.
//!
//! With H the (Fisher) Hessian of the negative log posterior at the mode θ̂ and P the AMD
//! permutation, P H Pᵀ = L Lᵀ. The approximate posterior is N(θ̂, H⁻¹): marginal variances
//! are ‖L⁻¹ P e_i‖² (one sparse forward solve per parameter, in parallel), and
//! θ = θ̂ + Pᵀ L⁻ᵀ z with z ~ N(0, I) has exactly that distribution — the whitening that
//! the NUTS sampler uses.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::simplicial;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::model::Model;
use crate::{Error, Result};

/// A sparse Cholesky factor P H Pᵀ = L Lᵀ (L lower triangular, CSC, diagonal first in each
/// column), with `perm[new] = old`.
#[derive(Debug, Clone)]
pub struct SparseFactor {
    /// Dimension.
    pub n: usize,
    /// Fill-reducing permutation: position `new` of the factor holds parameter `perm[new]`.
    pub perm: Vec<usize>,
    /// Inverse permutation.
    pub perm_inv: Vec<usize>,
    col_ptr: Vec<usize>,
    row_idx: Vec<u32>,
    values: Vec<f64>,
    /// 1 / L_jj.
    inv_diag: Vec<f64>,
    /// The strictly lower part of L by columns and by rows, for the dense-vector solves.
    lower_cols: Gather,
    lower_rows: Gather,
    /// Non-zeros of the upper triangle of H.
    pub nnz_h: usize,
}

/// Upper-triangle CSC (sorted rows, duplicates summed) from triplets with row ≤ col.
fn csc_upper(n: usize, mut t: Vec<(usize, usize, f64)>) -> (Vec<usize>, Vec<usize>, Vec<f64>) {
    t.sort_unstable_by(|a, b| (a.1, a.0).cmp(&(b.1, b.0)));
    let mut col_ptr = vec![0usize; n + 1];
    let mut rows = Vec::with_capacity(t.len());
    let mut vals: Vec<f64> = Vec::with_capacity(t.len());
    let mut last: Option<(usize, usize)> = None;
    for (r, c, v) in t {
        if last == Some((r, c)) {
            *vals.last_mut().unwrap() += v;
        } else {
            rows.push(r);
            vals.push(v);
            col_ptr[c + 1] += 1;
            last = Some((r, c));
        }
    }
    for c in 0..n {
        col_ptr[c + 1] += col_ptr[c];
    }
    (col_ptr, rows, vals)
}

/// Lists of (index, value) pairs, one list per row or column, each padded with zero
/// values to a multiple of four entries: the inner loop of a dense triangular solve then has
/// no remainder and four independent partial sums (no long dependency chain).
#[derive(Debug, Clone)]
struct Gather {
    ptr: Vec<usize>,
    idx: Vec<u32>,
    val: Vec<f64>,
}

impl Gather {
    /// From one list per row or column `i`; padding entries point at `i` itself.
    fn new(lists: &[Vec<(u32, f64)>]) -> Gather {
        let mut g = Gather {
            ptr: vec![0],
            idx: Vec::new(),
            val: Vec::new(),
        };
        for (i, list) in lists.iter().enumerate() {
            for &(k, v) in list {
                g.idx.push(k);
                g.val.push(v);
            }
            for _ in 0..(4 - list.len() % 4) % 4 {
                g.idx.push(i as u32);
                g.val.push(0.0);
            }
            g.ptr.push(g.idx.len());
        }
        g
    }

    /// Σ_k v_k x[idx_k] over list `i`.
    #[inline]
    fn dot(&self, i: usize, x: &[f64]) -> f64 {
        let r = self.ptr[i]..self.ptr[i + 1];
        let mut acc = [0.0f64; 4];
        for (v4, i4) in self.val[r.clone()]
            .chunks_exact(4)
            .zip(self.idx[r].chunks_exact(4))
        {
            for l in 0..4 {
                acc[l] += v4[l] * x[i4[l] as usize];
            }
        }
        (acc[0] + acc[1]) + (acc[2] + acc[3])
    }
}

impl SparseFactor {
    /// Factorises the symmetric matrix given by its upper-triangle triplets (row ≤ col,
    /// duplicates summed). Every diagonal entry must be present (add a zero if needed).
    pub fn new(n: usize, triplets: Vec<(usize, usize, f64)>) -> Result<SparseFactor> {
        let (cp, ri, va) = csc_upper(n, triplets);
        let nnz = ri.len();
        let sym = SymbolicSparseColMatRef::<usize>::new_checked(n, n, &cp, None, &ri);
        let mut perm = vec![0usize; n];
        let mut perm_inv = vec![0usize; n];
        {
            let mut mem = MemBuffer::new(amd::order_scratch::<usize>(n, nnz));
            amd::order(
                &mut perm,
                &mut perm_inv,
                sym,
                amd::Control::default(),
                MemStack::new(&mut mem),
            )
            .map_err(|e| Error::data(format!("AMD ordering failed: {e:?}")))?;
        }
        // Permuted upper triangle: entry (r, c) goes to (inv[r], inv[c]), swapped if needed.
        let mut pt = Vec::with_capacity(nnz);
        for c in 0..n {
            for p in cp[c]..cp[c + 1] {
                let (a, b) = (perm_inv[ri[p]], perm_inv[c]);
                pt.push((a.min(b), a.max(b), va[p]));
            }
        }
        let (pcp, pri, pva) = csc_upper(n, pt);
        let psym = SymbolicSparseColMatRef::<usize>::new_checked(n, n, &pcp, None, &pri);
        let symbolic = {
            let mut mem = MemBuffer::new(StackReq::any_of(&[
                simplicial::prefactorize_symbolic_cholesky_scratch::<usize>(n, nnz),
                simplicial::factorize_simplicial_symbolic_cholesky_scratch::<usize>(n),
            ]));
            let stack = MemStack::new(&mut mem);
            let mut etree = vec![0isize; n];
            let mut col_counts = vec![0usize; n];
            simplicial::prefactorize_symbolic_cholesky(&mut etree, &mut col_counts, psym, stack);
            simplicial::factorize_simplicial_symbolic_cholesky(
                psym,
                // SAFETY: `etree` was filled by `prefactorize_symbolic_cholesky` on `psym`.
                unsafe { simplicial::EliminationTreeRef::from_inner(&etree) },
                &col_counts,
                stack,
            )
            .map_err(|e| Error::data(format!("symbolic Cholesky failed: {e:?}")))?
        };
        let mut values = vec![0.0f64; symbolic.len_val()];
        {
            let mut mem = MemBuffer::new(simplicial::factorize_simplicial_numeric_llt_scratch::<
                usize,
                f64,
            >(n));
            simplicial::factorize_simplicial_numeric_llt::<usize, f64>(
                &mut values,
                SparseColMatRef::new(psym, &pva),
                LltRegularization::default(),
                &symbolic,
                MemStack::new(&mut mem),
            )
            .map_err(|_| {
                Error::data(
                    "the Laplace approximation failed: the Hessian of the log posterior at its mode is not positive definite (the edges do not pin down every velocity)",
                )
            })?;
        }
        let col_ptr = symbolic.col_ptr().to_vec();
        let row_idx = symbolic.row_idx().to_vec();
        // Check the layout we rely on: the diagonal first in each column.
        for j in 0..n {
            if col_ptr[j] == col_ptr[j + 1] || row_idx[col_ptr[j]] != j {
                return Err(Error::data(
                    "unexpected Cholesky factor layout (diagonal not first)",
                ));
            }
        }
        // Row and column indices are stored as u32.
        if n > u32::MAX as usize {
            return Err(Error::data(format!(
                "the fit has {n} parameters, more than the sparse factor supports (2^32)"
            )));
        }
        let inv_diag = (0..n).map(|j| 1.0 / values[col_ptr[j]]).collect();
        // Strictly lower entries by column (for Lᵀ solves) and by row (for L solves).
        let (mut by_col, mut by_row) = (vec![Vec::new(); n], vec![Vec::new(); n]);
        for j in 0..n {
            for p in col_ptr[j] + 1..col_ptr[j + 1] {
                by_col[j].push((row_idx[p] as u32, values[p]));
                by_row[row_idx[p]].push((j as u32, values[p]));
            }
        }
        let (lower_cols, lower_rows) = (Gather::new(&by_col), Gather::new(&by_row));
        let row_idx = row_idx.iter().map(|&i| i as u32).collect();
        Ok(SparseFactor {
            n,
            perm,
            perm_inv,
            col_ptr,
            row_idx,
            values,
            inv_diag,
            lower_cols,
            lower_rows,
            nnz_h: nnz,
        })
    }

    /// Non-zeros of L.
    pub fn nnz_l(&self) -> usize {
        self.values.len()
    }

    /// Solves L u = b in place (permuted ordering) for a sparse b, zero above row `from`:
    /// column by column, skipping columns whose solution entry is zero, so the cost is that
    /// of the non-zeros reached (the elimination-tree path for a unit vector).
    fn forward_sparse(&self, b: &mut [f64], from: usize) {
        for j in from..self.n {
            let p0 = self.col_ptr[j];
            let x = b[j] * self.inv_diag[j];
            b[j] = x;
            if x != 0.0 {
                for p in p0 + 1..self.col_ptr[j + 1] {
                    b[self.row_idx[p] as usize] -= self.values[p] * x;
                }
            }
        }
    }

    /// Solves L u = b in place (permuted ordering) for a dense b, row by row.
    fn forward(&self, b: &mut [f64]) {
        for i in 0..self.n {
            b[i] = (b[i] - self.lower_rows.dot(i, b)) * self.inv_diag[i];
        }
    }

    /// Solves Lᵀ u = b in place (permuted ordering).
    fn backward(&self, b: &mut [f64]) {
        for j in (0..self.n).rev() {
            b[j] = (b[j] - self.lower_cols.dot(j, b)) * self.inv_diag[j];
        }
    }

    /// θ = origin + Pᵀ L⁻ᵀ z (whitened → parameter coordinates). `work` has length n.
    pub fn unwhiten(&self, origin: &[f64], z: &[f64], out: &mut [f64], work: &mut [f64]) {
        work.copy_from_slice(z);
        self.backward(work);
        for (new, &old) in self.perm.iter().enumerate() {
            out[old] = origin[old] + work[new];
        }
    }

    /// g_z = L⁻¹ P g_θ (a gradient in parameter coordinates → whitened coordinates).
    pub fn whiten_grad(&self, g: &[f64], out: &mut [f64]) {
        for (new, &old) in self.perm.iter().enumerate() {
            out[new] = g[old];
        }
        self.forward(out);
    }

    /// z = Lᵀ P dθ (parameter → whitened coordinates).
    pub fn whiten(&self, d: &[f64], out: &mut [f64]) {
        let mut u = vec![0.0; self.n];
        for (new, &old) in self.perm.iter().enumerate() {
            u[new] = d[old];
        }
        for j in 0..self.n {
            let mut s = 0.0;
            for p in self.col_ptr[j]..self.col_ptr[j + 1] {
                s += self.values[p] * u[self.row_idx[p] as usize];
            }
            out[j] = s;
        }
    }

    /// x = H⁻¹ b.
    pub fn solve(&self, b: &[f64]) -> Vec<f64> {
        let mut u = vec![0.0; self.n];
        for (new, &old) in self.perm.iter().enumerate() {
            u[new] = b[old];
        }
        self.forward(&mut u);
        self.backward(&mut u);
        let mut x = vec![0.0; self.n];
        for (new, &old) in self.perm.iter().enumerate() {
            x[old] = u[new];
        }
        x
    }

    /// diag(H⁻¹), by one sparse forward solve per parameter (rayon; exact, deterministic).
    pub fn inverse_diagonal(&self) -> Vec<f64> {
        (0..self.n)
            .into_par_iter()
            .map_init(
                || vec![0.0; self.n],
                |u, i| {
                    let p = self.perm_inv[i];
                    u.iter_mut().for_each(|x| *x = 0.0);
                    u[p] = 1.0;
                    self.forward_sparse(u, p);
                    u[p..].iter().map(|x| x * x).sum::<f64>()
                },
            )
            .collect()
    }

    /// ln det H = 2 Σ ln L_jj.
    pub fn log_det(&self) -> f64 {
        (0..self.n)
            .map(|j| 2.0 * self.values[self.col_ptr[j]].ln())
            .sum()
    }
}

/// Settings of the Laplace step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LaplaceConfig {
    /// Fisher-scoring (Newton) steps after the warm start to polish the mode. Default 20.
    pub max_newton_steps: usize,
    /// Stop the polishing when the Newton decrement ½ gᵀ F⁻¹ g (F the Fisher information:
    /// the log-density gain the next step predicts, in nats) is below this. Scale-free: at
    /// 10⁻⁶ the next step would move the mode by ~10⁻³ posterior sd, whatever the graph's
    /// size (Fisher scoring converges only linearly for Student-t edges, so a gradient-norm
    /// target costs many refactorisations on large graphs for no visible change). Default 1e-6.
    pub tol_decrement: f64,
}

impl Default for LaplaceConfig {
    fn default() -> Self {
        LaplaceConfig {
            max_newton_steps: 20,
            tol_decrement: 1e-6,
        }
    }
}

/// What the Laplace step did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaplaceReport {
    /// Fisher-scoring steps taken to polish the mode.
    pub newton_steps: usize,
    /// Gradient norm at the final mode.
    pub grad_norm: f64,
    /// Negative log posterior at the final mode.
    pub objective: f64,
    /// Dimension of θ.
    pub dim: usize,
    /// Non-zeros of the upper triangle of H.
    pub nnz_hessian: usize,
    /// Non-zeros of the Cholesky factor.
    pub nnz_factor: usize,
    /// Shift added to ln s and ln τ by the degrees-of-freedom correction (0 if none).
    pub dof_shift: f64,
    /// Wall time, seconds (polishing, factorisation and marginal variances).
    pub time_s: f64,
}

/// The Laplace approximation N(θ̂, H⁻¹).
#[derive(Debug, Clone)]
pub struct Laplace {
    /// The mode θ̂.
    pub mode: Vec<f64>,
    /// The factor of H at the mode.
    pub factor: SparseFactor,
    /// Marginal sd of each θ component.
    pub sd: Vec<f64>,
    /// What was done.
    pub report: LaplaceReport,
}

/// Factor of the Fisher information of `model` at `theta`.
pub fn fisher_factor(model: &Model, theta: &[f64]) -> Result<SparseFactor> {
    let n = model.dim();
    let mut t = model.fisher_triplets(theta);
    // Guarantee every diagonal entry exists (zero contribution).
    t.extend((0..n).map(|i| (i, i, 0.0)));
    SparseFactor::new(n, t)
}

fn norm(g: &[f64]) -> f64 {
    g.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Polishes the mode from `theta` by Fisher scoring with backtracking, then factorises H.
pub fn laplace(model: &Model, theta: Vec<f64>, cfg: &LaplaceConfig) -> Result<Laplace> {
    let t0 = std::time::Instant::now();
    let n = model.dim();
    let mut th = theta;
    let mut g = vec![0.0; n];
    let mut lp = model.logp_grad(&th, &mut g);
    let mut steps = 0;
    let mut factor = fisher_factor(model, &th)?;
    while steps < cfg.max_newton_steps {
        let dir = factor.solve(&g);
        let decrement = 0.5 * g.iter().zip(&dir).map(|(a, b)| a * b).sum::<f64>();
        if !(decrement > cfg.tol_decrement) {
            break;
        }
        let mut alpha = 1.0;
        let mut improved = false;
        let mut g2 = vec![0.0; n];
        for _ in 0..30 {
            let cand: Vec<f64> = th.iter().zip(&dir).map(|(t, d)| t + alpha * d).collect();
            let lp2 = model.logp_grad(&cand, &mut g2);
            if lp2.is_finite() && lp2 >= lp - 1e-12 * lp.abs().max(1.0) {
                improved = lp2 > lp || norm(&g2) < norm(&g);
                th = cand;
                lp = lp2;
                std::mem::swap(&mut g, &mut g2);
                break;
            }
            alpha *= 0.5;
        }
        steps += 1;
        if !improved {
            break;
        }
        factor = fisher_factor(model, &th)?;
    }
    let sd: Vec<f64> = factor
        .inverse_diagonal()
        .into_iter()
        .map(f64::sqrt)
        .collect();
    let report = LaplaceReport {
        newton_steps: steps,
        grad_norm: norm(&g),
        objective: -lp,
        dim: n,
        nnz_hessian: factor.nnz_h,
        nnz_factor: factor.nnz_l(),
        dof_shift: 0.0,
        time_s: t0.elapsed().as_secs_f64(),
    };
    let lap = Laplace {
        mode: th,
        factor,
        sd,
        report,
    };
    dof_correct(model, lap, t0)
}

/// Degrees-of-freedom correction of the error-model hyperparameters.
///
/// At the joint mode of (velocities, ln s, ln τ) the edge variances are underestimated by
/// the fraction of edges the velocities use up: the residual sum of squares has E − V
/// degrees of freedom, not E (E edges, V = m − 1 free velocities; the REML argument). The
/// marginal posterior of the variance scale sits at the joint mode times E/(E − V). On the
/// MaNGA-size synthetic graph the joint mode gave s = 0.70 where the truth is 0.806, and
/// 0.70 · sqrt(10781/8135) = 0.806. The correction multiplies s and τ by sqrt(E/(E − V))
/// (ln s, ln τ += ½ ln(E/(E − V))); the velocities' mode does not depend on a common
/// variance scale for Gaussian edges (and little for Student-t ones). The Fisher factor
/// is recomputed there. Without it the Laplace intervals are too narrow and NUTS starts
/// many Laplace sd away from where the hyperparameters' posterior lies.
fn dof_correct(model: &Model, mut lap: Laplace, t0: std::time::Instant) -> Result<Laplace> {
    let e = model.edges.len() as f64;
    let v = (model.active.len() - 1) as f64;
    let (ls, lt) = (model.layout.log_s, model.layout.log_tau);
    if e <= v + 1.0 || (ls.is_none() && lt.is_none()) {
        return Ok(lap);
    }
    let shift = 0.5 * (e / (e - v)).ln();
    for i in [ls, lt].into_iter().flatten() {
        lap.mode[i] += shift;
    }
    lap.factor = fisher_factor(model, &lap.mode)?;
    lap.sd = lap
        .factor
        .inverse_diagonal()
        .into_iter()
        .map(f64::sqrt)
        .collect();
    let mut g = vec![0.0; lap.mode.len()];
    let lp = model.logp_grad(&lap.mode, &mut g);
    lap.report.objective = -lp;
    lap.report.grad_norm = norm(&g);
    lap.report.dof_shift = shift;
    lap.report.nnz_factor = lap.factor.nnz_l();
    lap.report.time_s = t0.elapsed().as_secs_f64();
    Ok(lap)
}
