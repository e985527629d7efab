//! Smoothers of one spectrum, each evaluable at any wavelength.
//!
//! The pairwise estimator (paper eq. 1) correlates a *smoothed and shifted* spectrum with a raw
//! one. The shifted wavelengths fall between pixels, and interpolating the smoothed spectrum
//! linearly between its pixel values pulls the estimate towards whole-pixel shifts ("pixel
//! locking", DESIGN §4). So every smoother here is a function of wavelength that is evaluated
//! exactly where it is needed:
//!
//! - [`iterative::IterativeSmoother`]: the iterative smoothing of Shafieloo et al. (2006, 2007)
//!   with a Gaussian kernel in ln λ (Δ in pixels of the log grid);
//! - [`spline::SplineSmoother`]: a Reinsch cubic smoothing spline whose χ² per point is s.
//!
//! Both work in the coordinate `u = (ln λ − ln λ_0) / h`, the pixel index on the log grid
//! (`h` = the median step in ln λ, 2.302585e-4 for MaNGA, i.e. 69.03 km/s per pixel), see [`LogGrid`].
//!
//! Coverage: between data pixels k and k+1 (`u = k + f`, 0 ≤ f < 1) the model's *coverage* is
//! `(1 − f)·[k usable] + f·[k+1 usable]`, the linear interpolation of the usable flags: 1 where
//! both bracketing pixels are usable, 0 inside a masked gap or beyond the data, and a ramp in the
//! one interval at each edge of a gap. The estimator weights each shifted pixel by it, so that a
//! pixel leaves the correlation *continuously* as a trial shift moves it into a gap. (A hard
//! valid/invalid rule makes r(ΔV) jump whenever the shift crosses a whole pixel, which locks
//! the estimate onto whole-pixel shifts: seen on real spectra with line masks, 138.1 km/s =
//! 2.000 pixels in two bins.) The model is evaluated wherever the coverage is > 0 and is `None`
//! (NaN in the bulk evaluators) elsewhere.

pub mod equivalent;
pub mod iterative;
pub(crate) mod simd;
pub mod spline;

pub use equivalent::EquivalentKernel;
pub use iterative::IterativeSmoother;
pub use spline::SplineSmoother;

use crate::{Error, Result};

/// Which smoother to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SmoothingKind {
    /// Iterative Gaussian-kernel smoothing (Shafieloo et al.), the paper's main method.
    #[default]
    Iterative,
    /// Cubic smoothing spline with χ² per point ≤ s (the paper's faster alternative).
    Spline,
}

impl std::str::FromStr for SmoothingKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "iterative" => Ok(SmoothingKind::Iterative),
            "spline" | "cubic" => Ok(SmoothingKind::Spline),
            _ => Err(Error::config(format!(
                "unknown smoothing '{s}': expected 'iterative' or 'spline'"
            ))),
        }
    }
}

impl std::fmt::Display for SmoothingKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SmoothingKind::Iterative => "iterative",
            SmoothingKind::Spline => "spline",
        })
    }
}

/// Settings of the smoother. Defaults are the paper's (§2): iterative, Δ = 1.5, N_it = 10;
/// spline s = 0.5 per point (see `spline_s`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct SmoothConfig {
    /// Which smoother. Default: iterative.
    pub kind: SmoothingKind,
    /// Iterative smoothing length Δ: the standard deviation of the Gaussian kernel, in pixels
    /// of the log-λ grid (1 pixel = 69.03 km/s on MaNGA, so 1.5 ≈ 104 km/s). Default 1.5.
    pub delta_pix: f64,
    /// Number of iterations N_it after the initial kernel smooth S_0. Default 10.
    pub n_iter: usize,
    /// Kernel truncation radius in units of Δ (the kernel is zero beyond `kernel_trunc · Δ`
    /// pixels; its value there is exp(−trunc²/2) = 3.7e-6 at the default). Default 5.
    pub kernel_trunc: f64,
    /// Spline smoothing bound s: the spline has Σ w_i (F_i − g(x_i))² = s · m over its m usable
    /// pixels (χ² per point = s; the smoothest cubic spline that meets the bound). Default 0.5:
    /// the paper's "χ² per degree of freedom ≤ 1" counts the spline's own degrees of freedom
    /// out of m; per point, s = 1 lets the spline flatten the absorption lines of low-S/N
    /// spectra, and the criterion then passes few, biased pairs (docs/validation.md: on
    /// paper-1d at median S/N 7, s = 1 fits 47% of pairs with κ = +8%, s = 0.5 fits 100% with
    /// κ = −0.4 ± 0.7%).
    pub spline_s: f64,
    /// Continuum division before smoothing and correlating: half-width, in log-λ pixels, of
    /// the broad continuum (a boxcar mean over the usable pixels applied twice, i.e. a
    /// triangular kernel of half-width 2 × this); flux is divided by it and ivar multiplied
    /// by its square. 0 = off (the paper's raw spectra). Default 100 (6900 km/s): on real
    /// spectra the spaxels' continua differ in shape and, undivided, dominate r(ΔV) (see
    /// docs/method.md).
    pub continuum_pix: f64,
}

impl Default for SmoothConfig {
    fn default() -> Self {
        SmoothConfig {
            kind: SmoothingKind::Iterative,
            delta_pix: 1.5,
            n_iter: 10,
            kernel_trunc: 5.0,
            spline_s: 0.5,
            continuum_pix: 100.0,
        }
    }
}

impl SmoothConfig {
    /// Check the values; one sentence naming the bad option.
    pub fn validate(&self) -> Result<()> {
        if !(self.delta_pix.is_finite() && self.delta_pix > 0.05 && self.delta_pix < 1000.0) {
            return Err(Error::config(format!(
                "smoothing length delta must be in (0.05, 1000) pixels, got {}",
                self.delta_pix
            )));
        }
        if self.n_iter > 10_000 {
            return Err(Error::config(format!(
                "n_iter must be at most 10000, got {}",
                self.n_iter
            )));
        }
        if !(self.kernel_trunc.is_finite() && self.kernel_trunc >= 1.0 && self.kernel_trunc <= 20.0)
        {
            return Err(Error::config(format!(
                "kernel truncation must be in [1, 20] smoothing lengths, got {}",
                self.kernel_trunc
            )));
        }
        if !(self.spline_s.is_finite() && self.spline_s >= 0.0) {
            return Err(Error::config(format!(
                "spline smoothing bound s must be finite and >= 0, got {}",
                self.spline_s
            )));
        }
        if !(self.continuum_pix.is_finite() && self.continuum_pix >= 0.0) {
            return Err(Error::config(format!(
                "continuum half-width must be finite and >= 0 pixels, got {}",
                self.continuum_pix
            )));
        }
        Ok(())
    }
}

/// The broad continuum of `flux` over its `usable` pixels: a boxcar mean of half-width
/// `half_width` pixels (over usable pixels only, equal weights), applied twice. Pixels with no
/// usable pixel within reach get the nearest defined value. O(n).
pub fn continuum(flux: &[f64], usable: &[bool], half_width: usize) -> Vec<f64> {
    let n = flux.len();
    let pass = |vals: &[f64], have: &[bool]| -> Vec<f64> {
        // prefix sums of value and count
        let mut sv = vec![0.0; n + 1];
        let mut sc = vec![0.0; n + 1];
        for i in 0..n {
            let ok = have[i] && vals[i].is_finite();
            sv[i + 1] = sv[i] + if ok { vals[i] } else { 0.0 };
            sc[i + 1] = sc[i] + if ok { 1.0 } else { 0.0 };
        }
        let mut out = vec![f64::NAN; n];
        for i in 0..n {
            let lo = i.saturating_sub(half_width);
            let hi = (i + half_width + 1).min(n);
            let c = sc[hi] - sc[lo];
            if c > 0.0 {
                out[i] = (sv[hi] - sv[lo]) / c;
            }
        }
        out
    };
    let first = pass(flux, usable);
    let have: Vec<bool> = first.iter().map(|v| v.is_finite()).collect();
    let mut out = pass(&first, &have);
    // Fill any undefined ends from the nearest defined value.
    let mut last = f64::NAN;
    for v in out.iter_mut() {
        if v.is_finite() {
            last = *v;
        } else {
            *v = last;
        }
    }
    let mut next = f64::NAN;
    for v in out.iter_mut().rev() {
        if v.is_finite() {
            next = *v;
        } else {
            *v = next;
        }
    }
    out
}

/// A smooth model of one spectrum, evaluable at any wavelength.
pub trait Smoother: Send + Sync + std::fmt::Debug {
    /// The data grid the model was built on.
    fn grid(&self) -> &LogGrid;

    /// The model at grid coordinate `u` (pixel units, see [`LogGrid`]) in the interval
    /// `(k, f)` that [`LogGrid::locate`] gives for `u`; `None` where the coverage is 0.
    fn eval_at(&self, u: f64, k: usize, f: f64) -> Option<f64>;

    /// The model at grid coordinate `u` (pixel units, see [`LogGrid`]); `None` where the
    /// coverage is 0.
    fn eval_u(&self, u: f64) -> Option<f64> {
        let (k, f) = self.grid().locate(u)?;
        self.eval_at(u, k, f)
    }

    /// The model and its coverage at the increasing coordinates `u` (any spacing), written to
    /// `out` (NaN where the coverage is 0) and `cov` (same length as `u`): [`Self::eval_u`]
    /// and [`Self::coverage_u`] point by point, locating each point by a walk from the
    /// previous one ([`LogGrid::locate_from`]) instead of a binary search.
    fn eval_u_increasing(&self, u: &[f64], out: &mut [f64], cov: &mut [f64]) {
        let g = self.grid();
        let mut hint = 0;
        for ((&ui, o), c) in u.iter().zip(out.iter_mut()).zip(cov.iter_mut()) {
            match g.locate_from(ui, hint) {
                Some((k, f)) => {
                    hint = k;
                    match self.eval_at(ui, k, f) {
                        Some(v) => {
                            *o = v;
                            *c = g.coverage(k, f);
                        }
                        None => {
                            *o = f64::NAN;
                            *c = 0.0;
                        }
                    }
                }
                None => {
                    *o = f64::NAN;
                    *c = 0.0;
                }
            }
        }
    }

    /// The coverage at `u` (see the module docs), in [0, 1].
    fn coverage_u(&self, u: f64) -> f64 {
        let g = self.grid();
        match g.locate(u) {
            Some((k, f)) => g.coverage(k, f),
            None => 0.0,
        }
    }

    /// The model at `x = ln(λ / Å)`; `None` where invalid.
    fn eval_ln(&self, x: f64) -> Option<f64> {
        self.eval_u(self.grid().u_of_ln(x))
    }

    /// The model at wavelength `lambda_aa` (Å); `None` where invalid.
    fn eval_aa(&self, lambda_aa: f64) -> Option<f64> {
        if lambda_aa > 0.0 {
            self.eval_ln(lambda_aa.ln())
        } else {
            None
        }
    }

    /// The model and its coverage at the uniformly spaced coordinates `u_start + k · du`,
    /// k = 0..out.len(), written to `out` (NaN where the coverage is 0) and `cov` (same
    /// length). Implementations make this fast when `du` = 1 (a target on the same log grid
    /// step), the case of every pair on one cube.
    fn eval_u_uniform(&self, u_start: f64, du: f64, out: &mut [f64], cov: &mut [f64]) {
        eval_pointwise(self, u_start, du, out, cov);
    }
}

/// The wavelength grid of one spectrum in the smoothers' coordinate
/// `u = (ln λ − x0) / h`: `x0` = ln of the first wavelength, `h` = median step in ln λ.
/// On a log-uniform grid (MaNGA) `u_i = i` exactly; otherwise `u_i` is computed per pixel.
#[derive(Debug, Clone, PartialEq)]
pub struct LogGrid {
    /// ln of the first wavelength (ln Å).
    pub x0: f64,
    /// Step in ln λ (median over the grid); one unit of `u`.
    pub h: f64,
    /// Pixel coordinates u_i (= i on a uniform grid).
    pub u: Vec<f64>,
    /// Whether the grid is log-uniform (|ln λ_i − x0 − i h| < 1e-3 h for every pixel).
    pub uniform: bool,
    /// Usable pixels (good, unmasked, weight > 0).
    pub usable: Vec<bool>,
}

impl LogGrid {
    /// Build the grid from wavelengths (Å, strictly increasing, > 0) and usable flags.
    pub fn new(wave_aa: &[f64], usable: &[bool]) -> Result<LogGrid> {
        let n = wave_aa.len();
        if n < 4 {
            return Err(Error::data(format!(
                "a spectrum needs at least 4 pixels, got {n}"
            )));
        }
        if usable.len() != n {
            return Err(Error::data("usable flags and wavelengths differ in length"));
        }
        let mut steps = Vec::with_capacity(n - 1);
        let mut ln = Vec::with_capacity(n);
        for i in 0..n {
            let w = wave_aa[i];
            if !(w.is_finite() && w > 0.0) {
                return Err(Error::data(format!(
                    "wavelength {i} is {w}: wavelengths must be finite and positive"
                )));
            }
            ln.push(w.ln());
            if i > 0 {
                if w <= wave_aa[i - 1] {
                    return Err(Error::data(format!(
                        "wavelengths must be strictly increasing (pixel {i}: {w} after {})",
                        wave_aa[i - 1]
                    )));
                }
                steps.push(ln[i] - ln[i - 1]);
            }
        }
        let x0 = ln[0];
        // Least-squares step through all pixels (robust to rounded text wavelengths).
        let (mut sxy, mut sxx) = (0.0, 0.0);
        for (i, &l) in ln.iter().enumerate() {
            let di = i as f64;
            sxy += di * (l - x0);
            sxx += di * di;
        }
        let h_ls = sxy / sxx;
        let uniform = ln
            .iter()
            .enumerate()
            .all(|(i, &l)| ((l - x0) - i as f64 * h_ls).abs() < 1e-3 * h_ls);
        let (h, u) = if uniform {
            (h_ls, (0..n).map(|i| i as f64).collect())
        } else {
            steps.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let h = steps[steps.len() / 2];
            (h, ln.iter().map(|l| (l - x0) / h).collect())
        };
        Ok(LogGrid {
            x0,
            h,
            u,
            uniform,
            usable: usable.to_vec(),
        })
    }

    /// The same grid with usable flags `usable` (one per pixel).
    pub fn with_usable(&self, usable: &[bool]) -> LogGrid {
        assert_eq!(usable.len(), self.len(), "one usable flag per pixel");
        LogGrid {
            x0: self.x0,
            h: self.h,
            u: self.u.clone(),
            uniform: self.uniform,
            usable: usable.to_vec(),
        }
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.u.len()
    }

    /// True if there is no pixel (never, for a built grid).
    pub fn is_empty(&self) -> bool {
        self.u.is_empty()
    }

    /// ln λ of pixel `i`.
    pub fn ln_of(&self, i: usize) -> f64 {
        self.x0 + self.u[i] * self.h
    }

    /// Grid coordinate of `x = ln λ`.
    pub fn u_of_ln(&self, x: f64) -> f64 {
        (x - self.x0) / self.h
    }

    /// The interval holding `u`: `(k, f)` with `u_k ≤ u < u_{k+1}` and `f` the fraction in
    /// `[0, 1)`, or `(n−1, 0)` at the last pixel; `None` outside `[u_0, u_{n−1}]`.
    pub fn locate(&self, u: f64) -> Option<(usize, f64)> {
        let n = self.u.len();
        if !(u >= self.u[0] && u <= self.u[n - 1]) {
            return None;
        }
        if self.uniform {
            let k = (u.floor() as usize).min(n - 1);
            return Some((k, u - k as f64));
        }
        // Binary search for the last u_k <= u.
        let k = match self.u.binary_search_by(|p| p.partial_cmp(&u).unwrap()) {
            Ok(k) => k,
            Err(k) => k - 1,
        };
        if k >= n - 1 {
            return Some((n - 1, 0.0));
        }
        Some((k, (u - self.u[k]) / (self.u[k + 1] - self.u[k])))
    }

    /// [`Self::locate`] by a walk from pixel `hint` (the interval of a nearby earlier point):
    /// the same `(k, f)`, in O(distance) instead of O(log n) on a non-uniform grid.
    #[inline]
    pub fn locate_from(&self, u: f64, hint: usize) -> Option<(usize, f64)> {
        if self.uniform {
            return self.locate(u);
        }
        let n = self.u.len();
        if !(u >= self.u[0] && u <= self.u[n - 1]) {
            return None;
        }
        let mut k = hint.min(n - 1);
        while self.u[k] > u {
            k -= 1;
        }
        while k + 1 < n && self.u[k + 1] <= u {
            k += 1;
        }
        if k >= n - 1 {
            return Some((n - 1, 0.0));
        }
        Some((k, (u - self.u[k]) / (self.u[k + 1] - self.u[k])))
    }

    /// The coverage in interval `(k, f)`: `(1 − f)·[k usable] + f·[k+1 usable]`.
    #[inline]
    pub fn coverage(&self, k: usize, f: f64) -> f64 {
        let a = if self.usable[k] { 1.0 - f } else { 0.0 };
        let b = if f > 0.0 && k + 1 < self.usable.len() && self.usable[k + 1] {
            f
        } else {
            0.0
        };
        a + b
    }
}

/// A built smoother of either kind.
#[derive(Debug, Clone)]
pub enum SmoothModel {
    Iterative(IterativeSmoother),
    Spline(SplineSmoother),
}

impl SmoothModel {
    /// Smooth flux `flux` with weights `weight` (1/σ², 0 where not usable) on the grid `grid`
    /// (whose `usable` flags say which pixels count).
    pub fn build(grid: LogGrid, flux: &[f64], weight: &[f64], cfg: &SmoothConfig) -> Result<Self> {
        cfg.validate()?;
        Ok(match cfg.kind {
            SmoothingKind::Iterative => {
                SmoothModel::Iterative(IterativeSmoother::new(grid, flux, weight, cfg)?)
            }
            SmoothingKind::Spline => {
                SmoothModel::Spline(SplineSmoother::new(grid, flux, weight, cfg.spline_s)?)
            }
        })
    }

    fn inner(&self) -> &dyn Smoother {
        match self {
            SmoothModel::Iterative(s) => s,
            SmoothModel::Spline(s) => s,
        }
    }
}

impl Smoother for SmoothModel {
    fn grid(&self) -> &LogGrid {
        self.inner().grid()
    }
    fn eval_at(&self, u: f64, k: usize, f: f64) -> Option<f64> {
        self.inner().eval_at(u, k, f)
    }
    fn eval_u_increasing(&self, u: &[f64], out: &mut [f64], cov: &mut [f64]) {
        match self {
            SmoothModel::Iterative(s) => s.eval_u_increasing(u, out, cov),
            SmoothModel::Spline(s) => s.eval_u_increasing(u, out, cov),
        }
    }
    fn eval_u_uniform(&self, u_start: f64, du: f64, out: &mut [f64], cov: &mut [f64]) {
        match self {
            SmoothModel::Iterative(s) => s.eval_u_uniform(u_start, du, out, cov),
            SmoothModel::Spline(s) => s.eval_u_uniform(u_start, du, out, cov),
        }
    }
}

/// [`Smoother::eval_u_uniform`] point by point: the general case, and the fallback of the
/// smoothers' fast uniform-grid versions when the grid or the step is not uniform.
pub(crate) fn eval_pointwise<S: Smoother + ?Sized>(
    s: &S,
    u_start: f64,
    du: f64,
    out: &mut [f64],
    cov: &mut [f64],
) {
    for (k, o) in out.iter_mut().enumerate() {
        let u = u_start + k as f64 * du;
        *o = s.eval_u(u).unwrap_or(f64::NAN);
        cov[k] = if o.is_nan() { 0.0 } else { s.coverage_u(u) };
    }
}

/// Check the inputs shared by the smoothers.
pub(crate) fn check_inputs(grid: &LogGrid, flux: &[f64], weight: &[f64]) -> Result<usize> {
    let n = grid.len();
    if flux.len() != n || weight.len() != n {
        return Err(Error::data(
            "flux, weights and wavelengths differ in length",
        ));
    }
    let mut m = 0;
    for i in 0..n {
        if grid.usable[i] {
            if !(flux[i].is_finite() && weight[i].is_finite() && weight[i] > 0.0) {
                return Err(Error::data(format!(
                    "pixel {i} is marked usable but has flux {} and weight {}",
                    flux[i], weight[i]
                )));
            }
            m += 1;
        }
    }
    if m < 4 {
        return Err(Error::data(format!(
            "only {m} usable pixels: at least 4 are needed to smooth"
        )));
    }
    Ok(m)
}
