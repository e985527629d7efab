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

super::simd::multiversion! {
    /// `out[k] = Σ_t taps[t] · x[k + t]` for every k of `out`, tap by tap over contiguous
    /// slices (each point's sum in tap order).
    fn tap_sums(taps: &[f64], x: &[f64], out: &mut [f64]) = tap_sums_body;
}

#[inline(always)]
fn tap_sums_body(taps: &[f64], x: &[f64], out: &mut [f64]) {
    let m = out.len();
    out.fill(0.0);
    for (t, &kt) in taps.iter().enumerate() {
        let x = &x[t..t + m];
        for k in 0..m {
            out[k] += kt * x[k];
        }
    }
}

super::simd::multiversion! {
    /// [`tap_sums`] of two inputs at once: `num` from `a`, `den` from `w`.
    fn tap_sums2(taps: &[f64], a: &[f64], w: &[f64], num: &mut [f64], den: &mut [f64]) = tap_sums2_body;
}

#[inline(always)]
fn tap_sums2_body(taps: &[f64], a: &[f64], w: &[f64], num: &mut [f64], den: &mut [f64]) {
    let m = num.len();
    let den = &mut den[..m];
    num.fill(0.0);
    den.fill(0.0);
    for (t, &kt) in taps.iter().enumerate() {
        let (a, w) = (&a[t..t + m], &w[t..t + m]);
        for k in 0..m {
            num[k] += kt * a[k];
            den[k] += kt * w[k];
        }
    }
}

/// The kernel between the pixels of a non-uniform grid, K(u_i − u_j) for the j within the
/// cut of each pixel i, in the order [`IterativeSmoother::sums_general`] sums them at u = u_i
/// (j = i, i − 1, … then i + 1, …): computed once per spectrum, so that each iteration's
/// pixel sums are the same numbers as [`IterativeSmoother::sums_general`]'s without an `exp`
/// per tap.
struct PixelTaps {
    /// Pixel i's taps are `k[off[i]..off[i + 1]]`.
    off: Vec<usize>,
    /// Number of taps j ≤ i (scanned downwards from i) of each pixel.
    left: Vec<usize>,
    /// Kernel values.
    k: Vec<f64>,
}

impl PixelTaps {
    fn new(s: &IterativeSmoother) -> Self {
        let u = &s.grid.u;
        let n = u.len();
        let (mut off, mut left, mut k) = (vec![0], Vec::with_capacity(n), Vec::new());
        for i in 0..n {
            let mut j = i as i64;
            while j >= 0 && u[i] - u[j as usize] <= s.cut {
                k.push(s.kern(u[i] - u[j as usize]));
                j -= 1;
            }
            left.push((i as i64 - j) as usize);
            let mut j = i + 1;
            while j < n && u[j] - u[i] <= s.cut {
                k.push(s.kern(u[j] - u[i]));
                j += 1;
            }
            off.push(k.len());
        }
        PixelTaps { off, left, k }
    }

    /// Σ_j K(u_i − u_j) x_j for an unpadded `x` (same order as `sums_general`).
    #[inline]
    fn sum(&self, i: usize, x: &[f64]) -> f64 {
        let taps = &self.k[self.off[i]..self.off[i + 1]];
        let (l, r) = taps.split_at(self.left[i]);
        let mut acc = 0.0;
        for (t, &kt) in l.iter().enumerate() {
            acc += kt * x[i - t];
        }
        for (t, &kt) in r.iter().enumerate() {
            acc += kt * x[i + 1 + t];
        }
        acc
    }
}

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
        let taps = (!s.grid.uniform).then(|| PixelTaps::new(&s));
        // 1 / Σ_j K w_j at the usable pixels (0 elsewhere).
        let inv_den: Vec<f64> = s
            .pixel_sums_den(taps.as_ref())
            .iter()
            .zip(&s.grid.usable)
            .map(|(&d, &u)| if u { 1.0 / d } else { 0.0 })
            .collect();
        for _ in 0..cfg.n_iter {
            for i in 0..n {
                s.a_pad[s.pad + i] = s.w_pad[s.pad + i] * r[i];
            }
            s.pixel_smooth(taps.as_ref(), &inv_den, &mut sm);
            // f = 0 and sm = 0 (inv_den = 0) where not usable: r stays 0 there.
            for ((ri, &fi), &si) in r.iter_mut().zip(&f).zip(&sm) {
                *ri += fi - si;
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

    /// Σ_j K(u_i − u_j) w_j at every pixel (`taps`: the pixel-to-pixel kernel of a
    /// non-uniform grid, `None` on a uniform one).
    fn pixel_sums_den(&self, taps: Option<&PixelTaps>) -> Vec<f64> {
        let n = self.grid.len();
        let mut den = vec![0.0; n];
        match taps {
            None => self.integer_smooth(&self.w_pad, &mut den),
            Some(t) => {
                for (i, d) in den.iter_mut().enumerate() {
                    if self.grid.usable[i] {
                        *d = t.sum(i, &self.w_pad[self.pad..]);
                    }
                }
            }
        }
        den
    }

    /// Smooth the current `a_pad` (= w R) onto the pixels: out_i = Σ K a · inv_den_i
    /// (`inv_den` = 1 / Σ K w at the usable pixels, 0 elsewhere; `taps` as in
    /// [`Self::pixel_sums_den`]).
    fn pixel_smooth(&self, taps: Option<&PixelTaps>, inv_den: &[f64], out: &mut [f64]) {
        let n = self.grid.len();
        match taps {
            None => {
                self.integer_smooth(&self.a_pad, out);
                for (o, &id) in out[..n].iter_mut().zip(&inv_den[..n]) {
                    *o *= id;
                }
            }
            Some(t) => {
                for i in 0..n {
                    if self.grid.usable[i] {
                        out[i] = t.sum(i, &self.a_pad[self.pad..]) * inv_den[i];
                    }
                }
            }
        }
    }

    /// Kernel values at integer offsets −M..=M, M = floor(cut).
    fn integer_taps(&self) -> Vec<f64> {
        let m = self.cut.floor() as i64;
        (-m..=m).map(|d| self.kern(d as f64)).collect()
    }

    /// out_i = Σ_d K(d) x_{i+d} over the integer offsets (uniform grid), for a padded `x`
    /// (`a_pad` or `w_pad`), at every pixel; tap by tap over contiguous slices, each pixel's
    /// sum in tap order.
    fn integer_smooth(&self, x_pad: &[f64], out: &mut [f64]) {
        let n = self.grid.len();
        let taps = self.integer_taps();
        let base = self.pad - taps.len() / 2;
        tap_sums(&taps, &x_pad[base..], &mut out[..n]);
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

    fn eval_at(&self, u: f64, k: usize, f: f64) -> Option<f64> {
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
        // Points with a data pixel p = k0 + k in 0..n: k in k_lo..k_hi; the others have no
        // coverage.
        let len = out.len() as i64;
        let k_lo = (-k0).clamp(0, len) as usize;
        let k_hi = (n - k0).clamp(k_lo as i64, len) as usize;
        out[..k_lo].fill(f64::NAN);
        cov[..k_lo].fill(0.0);
        out[k_hi..].fill(f64::NAN);
        cov[k_hi..].fill(0.0);
        if k_hi == k_lo {
            return;
        }
        // Σ_t K_t a_{p+m_lo+t} into `out` and Σ_t K_t w_{p+m_lo+t} into `cov`, tap by tap
        // over contiguous slices (each point's sum still in tap order).
        // p + m_lo >= -pad since |m_lo| <= cut + 1 < pad.
        let base = (self.pad as i64 + k0 + k_lo as i64 + m_lo) as usize;
        let m = k_hi - k_lo;
        let (num, den) = (&mut out[k_lo..k_hi], &mut cov[k_lo..k_hi]);
        tap_sums2(&taps, &self.a_pad[base..], &self.w_pad[base..], num, den);
        let usable = &self.grid.usable;
        for k in 0..m {
            let p = (k0 + (k_lo + k) as i64) as usize;
            let a = if usable[p] { 1.0 - f } else { 0.0 };
            let b = if f > 0.0 && p + 1 < n as usize && usable[p + 1] {
                f
            } else {
                0.0
            };
            let c = a + b;
            if c > 0.0 && den[k] > 0.0 {
                num[k] /= den[k];
                den[k] = c;
            } else {
                num[k] = f64::NAN;
                den[k] = 0.0;
            }
        }
    }
}
