//! Iterative smoothing (Shafieloo et al. 2006, 2007), exactly evaluable at any wavelength.
//!
//! With a Gaussian kernel `K(d) = exp(−d² / 2Δ²)` in the log-grid coordinate `u` (pixels,
//! [`super::LogGrid`]), truncated to `|d| ≤ T·Δ`, and weights `w_i = 1/σ_i²` (0 for unusable
//! pixels), the iteration is
//!
//! ```text
//! S_{n+1}(u) = S_n(u) + Σ_i K(u − u_i) w_i (F_i − S_n(u_i)) / Σ_i K(u − u_i) w_i ,
//! ```
//!
//! started from the one-pass kernel smooth `S_0(u) = Σ_i K w_i F_i / Σ_i K w_i`. Because the
//! kernel and weights never change, every iterate has the form
//! `S_n(u) = Σ_i K(u − u_i) w_i R_i^{(n)} / Σ_i K(u − u_i) w_i` with the accumulated residuals
//! `R^{(0)} = F`, `R^{(n+1)} = R^{(n)} + F − S_n(u_i)`. So after the `N_it` iterations only the
//! `R_i` are stored, and `S_{N_it}` is evaluated exactly at any `u` in O(kernel width) — no
//! interpolation between pixels. Each iteration costs O(n · kernel width).
//!
//! Why Δ in log-λ pixels: a Doppler shift is a constant shift in ln λ, so a kernel of fixed
//! width in ln λ smooths every spectral feature by the same velocity width (Δ = 1.5 pixels =
//! 104 km/s on MaNGA, below the instrumental σ of about 70 km/s × √2 for two features), which
//! keeps the smoothing from distorting the shift. A kernel fixed in Å would smooth the blue end
//! by more velocity than the red end.

use super::{check_inputs, LogGrid, SmoothConfig, Smoother};
use crate::Result;

/// The iterative smoother's result: the accumulated residuals and the kernel.
#[derive(Debug, Clone)]
pub struct IterativeSmoother {
    grid: LogGrid,
    /// Kernel standard deviation Δ, pixels.
    delta: f64,
    /// Kernel cut radius T·Δ, pixels.
    cut: f64,
    /// 1 / (2Δ²).
    inv2d2: f64,
    /// Padding on each side of `a_pad`, `w_pad`.
    pad: usize,
    /// w_i R_i, zero-padded by `pad` on both sides.
    a_pad: Vec<f64>,
    /// w_i, zero-padded by `pad` on both sides.
    w_pad: Vec<f64>,
}

impl IterativeSmoother {
    /// Run the iteration on `flux` with weights `weight` over the usable pixels of `grid`,
    /// with Δ = `cfg.delta_pix`, N_it = `cfg.n_iter`, truncation `cfg.kernel_trunc`.
    pub fn new(grid: LogGrid, flux: &[f64], weight: &[f64], cfg: &SmoothConfig) -> Result<Self> {
        check_inputs(&grid, flux, weight)?;
        let n = grid.len();
        let delta = cfg.delta_pix;
        let cut = cfg.kernel_trunc * delta;
        let inv2d2 = 1.0 / (2.0 * delta * delta);
        let pad = cut.ceil() as usize + 2;
        let mut w_pad = vec![0.0; n + 2 * pad];
        let mut f = vec![0.0; n];
        for i in 0..n {
            if grid.usable[i] {
                w_pad[pad + i] = weight[i];
                f[i] = flux[i];
            }
        }
        let mut s = IterativeSmoother {
            grid,
            delta,
            cut,
            inv2d2,
            pad,
            a_pad: vec![0.0; n + 2 * pad],
            w_pad,
        };
        // R^{(0)} = F.
        let mut r = f.clone();
        let mut sm = vec![0.0; n];
        let den = s.pixel_sums_den();
        for _ in 0..cfg.n_iter {
            for i in 0..n {
                s.a_pad[s.pad + i] = s.w_pad[s.pad + i] * r[i];
            }
            s.pixel_smooth(&den, &mut sm);
            for i in 0..n {
                if s.grid.usable[i] {
                    r[i] += f[i] - sm[i];
                }
            }
        }
        for i in 0..n {
            s.a_pad[s.pad + i] = s.w_pad[s.pad + i] * r[i];
        }
        Ok(s)
    }

    /// Kernel standard deviation Δ, pixels.
    pub fn delta_pix(&self) -> f64 {
        self.delta
    }

    #[inline]
    fn kern(&self, d: f64) -> f64 {
        if d.abs() <= self.cut {
            (-d * d * self.inv2d2).exp()
        } else {
            0.0
        }
    }

    /// Σ_j K(u_i − u_j) w_j at every pixel.
    fn pixel_sums_den(&self) -> Vec<f64> {
        let n = self.grid.len();
        let mut den = vec![0.0; n];
        if self.grid.uniform {
            let taps = self.integer_taps();
            let m = taps.len() / 2;
            for (i, d) in den.iter_mut().enumerate() {
                if !self.grid.usable[i] {
                    continue;
                }
                let base = self.pad + i - m;
                let mut acc = 0.0;
                for (t, &k) in taps.iter().enumerate() {
                    acc += k * self.w_pad[base + t];
                }
                *d = acc;
            }
        } else {
            for (i, d) in den.iter_mut().enumerate() {
                if self.grid.usable[i] {
                    *d = self.sums_general(self.grid.u[i], i).1;
                }
            }
        }
        den
    }

    /// Smooth the current `a_pad` (= w R) onto the pixels: out_i = Σ K a / den_i.
    fn pixel_smooth(&self, den: &[f64], out: &mut [f64]) {
        let n = self.grid.len();
        if self.grid.uniform {
            let taps = self.integer_taps();
            let m = taps.len() / 2;
            for i in 0..n {
                if !self.grid.usable[i] {
                    continue;
                }
                let base = self.pad + i - m;
                let mut acc = 0.0;
                for (t, &k) in taps.iter().enumerate() {
                    acc += k * self.a_pad[base + t];
                }
                out[i] = acc / den[i];
            }
        } else {
            for i in 0..n {
                if self.grid.usable[i] {
                    out[i] = self.sums_general(self.grid.u[i], i).0 / den[i];
                }
            }
        }
    }

    /// Kernel values at integer offsets −M..=M, M = floor(cut).
    fn integer_taps(&self) -> Vec<f64> {
        let m = self.cut.floor() as i64;
        (-m..=m).map(|d| self.kern(d as f64)).collect()
    }

    /// (Σ K a, Σ K w) at coordinate `u`, scanning outwards from pixel `k` (general grid).
    fn sums_general(&self, u: f64, k: usize) -> (f64, f64) {
        let n = self.grid.len();
        let (mut num, mut den) = (0.0, 0.0);
        let mut j = k as i64;
        while j >= 0 {
            let d = u - self.grid.u[j as usize];
            if d > self.cut {
                break;
            }
            let kk = self.kern(d);
            num += kk * self.a_pad[self.pad + j as usize];
            den += kk * self.w_pad[self.pad + j as usize];
            j -= 1;
        }
        let mut j = k + 1;
        while j < n {
            let d = self.grid.u[j] - u;
            if d > self.cut {
                break;
            }
            let kk = self.kern(d);
            num += kk * self.a_pad[self.pad + j];
            den += kk * self.w_pad[self.pad + j];
            j += 1;
        }
        (num, den)
    }
}

impl Smoother for IterativeSmoother {
    fn grid(&self) -> &LogGrid {
        &self.grid
    }

    fn eval_u(&self, u: f64) -> Option<f64> {
        let (k, f) = self.grid.locate(u)?;
        if self.grid.coverage(k, f) <= 0.0 {
            return None;
        }
        let (num, den) = self.sums_general(u, k);
        if den > 0.0 {
            Some(num / den)
        } else {
            None
        }
    }

    fn eval_u_uniform(&self, u_start: f64, du: f64, out: &mut [f64], cov: &mut [f64]) {
        if !(self.grid.uniform && (du - 1.0).abs() < 1e-9) {
            return super::eval_pointwise(self, u_start, du, out, cov);
        }
        // Target points u_start + k all share the fraction f: one set of kernel taps.
        let n = self.grid.len() as i64;
        let k0 = u_start.floor();
        let f = u_start - k0;
        let k0 = k0 as i64;
        let m_lo = (f - self.cut).ceil() as i64;
        let m_hi = (f + self.cut).floor() as i64;
        let taps: Vec<f64> = (m_lo..=m_hi).map(|m| self.kern(f - m as f64)).collect();
        let usable = &self.grid.usable;
        for (k, o) in out.iter_mut().enumerate() {
            let p = k0 + k as i64;
            let c = if p >= 0 && p < n {
                let a = if usable[p as usize] { 1.0 - f } else { 0.0 };
                let b = if f > 0.0 && p + 1 < n && usable[p as usize + 1] {
                    f
                } else {
                    0.0
                };
                a + b
            } else {
                0.0
            };
            if c <= 0.0 {
                *o = f64::NAN;
                cov[k] = 0.0;
                continue;
            }
            // p + m_lo >= -pad since |m_lo| <= cut + 1 < pad.
            let base = (self.pad as i64 + p + m_lo) as usize;
            let a = &self.a_pad[base..base + taps.len()];
            let w = &self.w_pad[base..base + taps.len()];
            let (mut num, mut den) = (0.0, 0.0);
            for t in 0..taps.len() {
                num += taps[t] * a[t];
                den += taps[t] * w[t];
            }
            if den > 0.0 {
                *o = num / den;
                cov[k] = c;
            } else {
                *o = f64::NAN;
                cov[k] = 0.0;
            }
        }
    }
}
