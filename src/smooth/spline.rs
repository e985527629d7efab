//! Cubic smoothing spline with a χ² bound (Reinsch 1967), exactly evaluable at any wavelength.
//!
//! The paper (§3) uses `scipy.interpolate.splrep` with "χ² per degree of freedom ≤ s, s = 1".
//! velmap uses the Reinsch form of that bound, which the paper's words equally describe: over
//! the m usable pixels (knots at every one of them, coordinate `u` in log-grid pixels) the
//! natural cubic spline `g` that minimises `∫ g''(u)² du` subject to
//!
//! ```text
//! χ²(g) = Σ_i w_i (F_i − g(u_i))² ≤ s · m,      w_i = 1/σ_i²,
//! ```
//!
//! i.e. the smoothest spline whose χ² per point is at most `s`. It is the penalised fit
//! `min Σ w (F − g)² + α ∫ g''²` with the multiplier α chosen so that χ² = s·m (χ² grows
//! monotonically with α; if even the straight-line limit has χ² < s·m the line is used).
//! For a given α the fit is one pentadiagonal solve, O(m) (Green & Silverman 1994, §2.3):
//! `(R + α Qᵀ W⁻¹ Q) γ = Qᵀ F`, `g = F − α W⁻¹ Q γ`, with γ the second derivatives at the
//! interior knots. α is found by bracketing and an Illinois regula falsi on ln χ² against ln α
//! to a relative χ² tolerance of 1e-4.
//!
//! Why not splrep's fewest-knots spline: its knot placement is a greedy, data-dependent
//! discrete search, so a tiny change in one pixel can move knots and jump the model; the
//! Reinsch spline is a continuous function of the data, and it is O(m) with no knot search.

use super::{check_inputs, LogGrid, Smoother};
use crate::{Error, Result};

/// The fitted smoothing spline: values and second derivatives at the knots (usable pixels).
#[derive(Debug, Clone)]
pub struct SplineSmoother {
    grid: LogGrid,
    /// Knot coordinates (u of the usable pixels).
    t: Vec<f64>,
    /// Spline values at the knots.
    g: Vec<f64>,
    /// Second derivatives d²g/du² at the knots (0 at both ends: natural spline).
    gam: Vec<f64>,
    /// Knot index of each pixel (`u32::MAX` for unusable pixels).
    knot_of: Vec<u32>,
    /// The multiplier α that was used (0 = interpolating spline).
    alpha: f64,
    /// The χ² that was reached.
    chi2: f64,
}

/// Result of one penalised solve.
struct Fit {
    g: Vec<f64>,
    gam: Vec<f64>,
    chi2: f64,
}

impl SplineSmoother {
    /// Fit the spline to `flux` with weights `weight` over the usable pixels of `grid`, with
    /// the bound χ² = `s` · (number of usable pixels).
    pub fn new(grid: LogGrid, flux: &[f64], weight: &[f64], s: f64) -> Result<Self> {
        let m = check_inputs(&grid, flux, weight)?;
        let n = grid.len();
        let mut t = Vec::with_capacity(m);
        let mut y = Vec::with_capacity(m);
        let mut w = Vec::with_capacity(m);
        let mut knot_of = vec![u32::MAX; n];
        for i in 0..n {
            if grid.usable[i] {
                knot_of[i] = t.len() as u32;
                t.push(grid.u[i]);
                y.push(flux[i]);
                w.push(weight[i]);
            }
        }
        let target = s * m as f64;
        let solver = Penalised::new(&t, &w);
        let (alpha, fit) = if target <= 0.0 {
            (0.0, solver.solve(&y, 0.0))
        } else {
            find_alpha(&solver, &y, target)?
        };
        Ok(SplineSmoother {
            grid,
            t,
            g: fit.g,
            gam: fit.gam,
            knot_of,
            alpha,
            chi2: fit.chi2,
        })
    }

    /// The multiplier α of the penalised fit (0 = interpolating spline).
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// The fit's χ² = Σ w (F − g)².
    pub fn chi2(&self) -> f64 {
        self.chi2
    }

    /// Number of knots (usable pixels).
    pub fn n_knots(&self) -> usize {
        self.t.len()
    }

    /// dg/du at knot `j`.
    fn slope_at(&self, j: usize) -> f64 {
        let m = self.t.len();
        if j + 1 < m {
            let h = self.t[j + 1] - self.t[j];
            (self.g[j + 1] - self.g[j]) / h - h * (2.0 * self.gam[j] + self.gam[j + 1]) / 6.0
        } else {
            let h = self.t[j] - self.t[j - 1];
            (self.g[j] - self.g[j - 1]) / h + h * (self.gam[j - 1] + 2.0 * self.gam[j]) / 6.0
        }
    }

    #[inline]
    fn eval_interval(&self, j: usize, u: f64) -> f64 {
        let h = self.t[j + 1] - self.t[j];
        let a = (self.t[j + 1] - u) / h;
        let b = 1.0 - a;
        a * self.g[j]
            + b * self.g[j + 1]
            + ((a * a * a - a) * self.gam[j] + (b * b * b - b) * self.gam[j + 1]) * h * h / 6.0
    }
}

impl Smoother for SplineSmoother {
    fn grid(&self) -> &LogGrid {
        &self.grid
    }

    fn eval_at(&self, u: f64, k: usize, f: f64) -> Option<f64> {
        if self.grid.coverage(k, f) <= 0.0 {
            return None;
        }
        let us = &self.grid.usable;
        let next_usable = k + 1 < us.len() && us[k + 1];
        if us[k] && (f == 0.0 || next_usable) {
            let j = self.knot_of[k] as usize;
            return Some(if f == 0.0 {
                self.g[j]
            } else {
                self.eval_interval(j, u)
            });
        }
        // Partial coverage at the edge of a gap or of the data: first-order extrapolation from
        // the usable side's knot (C¹ there), not the cubic across the gap, whose excursions
        // over a long masked stretch are unconstrained.
        let j = if us[k] {
            self.knot_of[k] as usize
        } else {
            self.knot_of[k + 1] as usize
        };
        Some(self.g[j] + self.slope_at(j) * (u - self.t[j]))
    }

    fn eval_u_uniform(&self, u_start: f64, du: f64, out: &mut [f64], cov: &mut [f64]) {
        if !(self.grid.uniform && (du - 1.0).abs() < 1e-9) {
            return super::eval_pointwise(self, u_start, du, out, cov);
        }
        // On a uniform grid every target point has the same fraction f; between adjacent
        // usable pixels h = 1 and the cubic's coefficients are shared.
        let n = self.grid.len() as i64;
        let k0 = u_start.floor();
        let f = u_start - k0;
        let k0 = k0 as i64;
        let (a, b) = (1.0 - f, f);
        let (c3, c4) = ((a * a * a - a) / 6.0, (b * b * b - b) / 6.0);
        let usable = &self.grid.usable;
        for (k, o) in out.iter_mut().enumerate() {
            let p = k0 + k as i64;
            if p < 0 || p >= n {
                *o = f64::NAN;
                cov[k] = 0.0;
                continue;
            }
            let pu = p as usize;
            let up = usable[pu];
            let un = f > 0.0 && pu + 1 < n as usize && usable[pu + 1];
            if up && (f == 0.0 || un) {
                let j = self.knot_of[pu] as usize;
                *o = if f == 0.0 {
                    self.g[j]
                } else {
                    a * self.g[j] + b * self.g[j + 1] + c3 * self.gam[j] + c4 * self.gam[j + 1]
                };
                cov[k] = 1.0;
            } else if up || un {
                // Interval at the edge of a gap: extrapolated from the usable side, partial coverage.
                let u = u_start + k as f64;
                match self.eval_u(u) {
                    Some(v) => {
                        *o = v;
                        cov[k] = if up { a } else { b };
                    }
                    None => {
                        *o = f64::NAN;
                        cov[k] = 0.0;
                    }
                }
            } else {
                *o = f64::NAN;
                cov[k] = 0.0;
            }
        }
    }
}

/// The fixed parts of the penalised system for knots `t` and weights `w`: everything of
/// `A = R + α QᵀW⁻¹Q` and of the fit that does not depend on α, so that one solve is a few
/// multiplications per knot and the banded Cholesky.
struct Penalised<'a> {
    t: &'a [f64],
    w: &'a [f64],
    /// 1 / h_i, h_i = t_{i+1} − t_i the knot spacings.
    inv_h: Vec<f64>,
    /// 1 / w_i.
    inv_w: Vec<f64>,
    /// Band of A per interior knot c = 1..=m−2 (stored at c − 1): the R part and the
    /// QᵀW⁻¹Q part of the diagonal (`d0`, `d1`), of the first off-diagonal (`e0`, `e1`)
    /// and the QᵀW⁻¹Q part of the second (`f1`).
    d0: Vec<f64>,
    d1: Vec<f64>,
    e0: Vec<f64>,
    e1: Vec<f64>,
    f1: Vec<f64>,
}

impl<'a> Penalised<'a> {
    fn new(t: &'a [f64], w: &'a [f64]) -> Self {
        let m = t.len();
        let h: Vec<f64> = t.windows(2).map(|p| p[1] - p[0]).collect();
        let inv_h: Vec<f64> = h.iter().map(|v| 1.0 / v).collect();
        let inv_w: Vec<f64> = w.iter().map(|v| 1.0 / v).collect();
        let nn = m - 2; // interior knots c = 1..=m-2, stored at c-1
        let (mut d0, mut d1) = (vec![0.0; nn], vec![0.0; nn]);
        let (mut e0, mut e1, mut f1) = (vec![0.0; nn], vec![0.0; nn], vec![0.0; nn]);
        for c in 1..=m - 2 {
            let k = c - 1;
            let q_lo = inv_h[c - 1];
            let q_mid = -(inv_h[c - 1] + inv_h[c]);
            let q_hi = inv_h[c];
            d0[k] = (h[c - 1] + h[c]) / 3.0;
            d1[k] =
                q_lo * q_lo * inv_w[c - 1] + q_mid * q_mid * inv_w[c] + q_hi * q_hi * inv_w[c + 1];
            if c + 1 <= m - 2 {
                let q_mid_next = -(inv_h[c] + inv_h[c + 1]);
                e0[k] = h[c] / 6.0;
                e1[k] = q_mid * q_hi * inv_w[c] + q_hi * q_mid_next * inv_w[c + 1];
            }
            if c + 2 <= m - 2 {
                f1[k] = q_hi * inv_h[c + 1] * inv_w[c + 1];
            }
        }
        Penalised {
            t,
            w,
            inv_h,
            inv_w,
            d0,
            d1,
            e0,
            e1,
            f1,
        }
    }

    /// Solve for one α.
    fn solve(&self, y: &[f64], alpha: f64) -> Fit {
        let m = self.t.len();
        let ih = &self.inv_h;
        let w = self.w;
        let nn = m - 2;
        let d: Vec<f64> = (0..nn).map(|k| self.d0[k] + alpha * self.d1[k]).collect();
        let e: Vec<f64> = (0..nn).map(|k| self.e0[k] + alpha * self.e1[k]).collect();
        let f: Vec<f64> = (0..nn).map(|k| alpha * self.f1[k]).collect();
        let rhs: Vec<f64> = (1..=m - 2)
            .map(|c| (y[c + 1] - y[c]) * ih[c] - (y[c] - y[c - 1]) * ih[c - 1])
            .collect();
        let gi = penta_solve(&d, &e, &f, &rhs);
        let mut gam = vec![0.0; m];
        gam[1..m - 1].copy_from_slice(&gi);
        let mut g = vec![0.0; m];
        let mut chi2 = 0.0;
        for i in 0..m {
            let mut qg = 0.0;
            if i + 1 < m {
                qg += (gam[i + 1] - gam[i]) * ih[i];
            }
            if i >= 1 {
                qg -= (gam[i] - gam[i - 1]) * ih[i - 1];
            }
            let r = alpha * qg * self.inv_w[i];
            g[i] = y[i] - r;
            chi2 += w[i] * r * r;
        }
        Fit { g, gam, chi2 }
    }
}

/// Find α with χ²(α) = target (relative tolerance 1e-4), or the near-linear limit.
fn find_alpha(solver: &Penalised, y: &[f64], target: f64) -> Result<(f64, Fit)> {
    let wmean = solver.w.iter().sum::<f64>() / solver.w.len() as f64;
    // α scales like w (g − y = α W⁻¹ Q γ): start at the natural scale.
    let mut lo = wmean * 1e-3;
    let mut fit_lo = solver.solve(y, lo);
    let mut tries = 0;
    while fit_lo.chi2 > target {
        lo /= 100.0;
        fit_lo = solver.solve(y, lo);
        tries += 1;
        if tries > 30 {
            return Ok((lo, fit_lo));
        }
    }
    let mut hi = lo * 100.0;
    let mut fit_hi = solver.solve(y, hi);
    tries = 0;
    while fit_hi.chi2 < target {
        lo = hi;
        fit_lo = fit_hi;
        hi *= 100.0;
        // Beyond ~1e12 × w the system is effectively the straight-line limit and becomes
        // ill-conditioned: stop there and use it.
        if hi > wmean * 1e12 || tries > 30 {
            return Ok((lo, fit_lo));
        }
        fit_hi = solver.solve(y, hi);
        tries += 1;
    }
    if fit_lo.chi2 <= 0.0 {
        // Data on a line already; any α reproduces them.
        return Ok((lo, fit_lo));
    }
    // Illinois regula falsi on φ(ln α) = ln χ² − ln target.
    let lt = target.ln();
    let (mut xa, mut fa) = (lo.ln(), fit_lo.chi2.ln() - lt);
    let (mut xb, mut fb) = (hi.ln(), fit_hi.chi2.ln() - lt);
    let mut best = if fa.abs() < fb.abs() {
        (lo, fit_lo)
    } else {
        (hi, fit_hi)
    };
    let mut side = 0i32;
    for _ in 0..100 {
        if (best.1.chi2 / target - 1.0).abs() < 1e-4 {
            return Ok(best);
        }
        let x = (xa * fb - xb * fa) / (fb - fa);
        if !x.is_finite() {
            break;
        }
        let alpha = x.exp();
        let fit = solver.solve(y, alpha);
        let fx = fit.chi2.ln() - lt;
        if fx.abs() < (best.1.chi2.ln() - lt).abs() {
            best = (alpha, fit);
        }
        if fx * fb > 0.0 {
            xb = x;
            fb = fx;
            if side == 1 {
                fa /= 2.0;
            }
            side = 1;
        } else {
            xa = x;
            fa = fx;
            if side == -1 {
                fb /= 2.0;
            }
            side = -1;
        }
    }
    if (best.1.chi2 / target - 1.0).abs() < 1e-2 {
        Ok(best)
    } else {
        Err(Error::data(format!(
            "smoothing spline: could not reach chi2 = {target:.1} (best {:.1})",
            best.1.chi2
        )))
    }
}

/// Solve the symmetric positive definite pentadiagonal system with diagonal `d`, first
/// off-diagonal `e` (e[i] = A[i][i+1]) and second `f` (f[i] = A[i][i+2]) by banded Cholesky.
fn penta_solve(d: &[f64], e: &[f64], f: &[f64], b: &[f64]) -> Vec<f64> {
    let n = d.len();
    // L has diagonal l0 (kept as 1 / l0, so that each row has one division), sub-diagonal
    // l1 (L[i][i-1]) and l2 (L[i][i-2]).
    let mut l1 = vec![0.0; n];
    let mut l2 = vec![0.0; n];
    let mut il0 = vec![0.0; n];
    let mut z = vec![0.0; n];
    for i in 0..n {
        if i >= 2 {
            l2[i] = f[i - 2] * il0[i - 2];
        }
        if i >= 1 {
            let mut v = e[i - 1];
            if i >= 2 {
                v -= l2[i] * l1[i - 1];
            }
            l1[i] = v * il0[i - 1];
        }
        let v = d[i] - l1[i] * l1[i] - l2[i] * l2[i];
        il0[i] = 1.0 / v.max(1e-300).sqrt();
        // Forward substitution L z = b in the same pass (row i of L is complete).
        let mut v = b[i];
        if i >= 1 {
            v -= l1[i] * z[i - 1];
        }
        if i >= 2 {
            v -= l2[i] * z[i - 2];
        }
        z[i] = v * il0[i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let mut v = z[i];
        if i + 1 < n {
            v -= l1[i + 1] * x[i + 1];
        }
        if i + 2 < n {
            v -= l2[i + 2] * x[i + 2];
        }
        x[i] = v * il0[i];
    }
    x
}
