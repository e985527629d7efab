//! Template spectra for the mocks, and their accurate evaluation at shifted wavelengths.
//!
//! A mock spectrum is the template evaluated at `lambda / ((1 + z)(1 + v / c))`, off the
//! template's pixel grid. Linear interpolation there would imprint a pixel-phase pattern on the
//! spectrum and bias velocities measured from it towards whole pixels (DESIGN §4, "pixel
//! locking"). A cubic spline alone is not enough either: a noiseless MaStar SSP has lines as
//! narrow as the instrument (sigma ≈ 1 pixel), where a cubic spline through the pixels errs by
//! ~1% of the continuum. Templates on a uniform grid (in ln lambda, or in lambda) are therefore
//! first upsampled [`UPSAMPLE`]-fold by band-limited (Fourier) interpolation of their
//! mirror-extended pixels, and the natural cubic spline ([`CubicSpline`]) runs through the
//! upsampled points: exact for a band-limited spectrum up to the spline's error on the fine grid,
//! which is ~UPSAMPLE⁴ times smaller (below 1e-4 of the continuum, and < 0.01 km/s in a
//! velocity fit). Templates on other grids get the spline through their pixels.

use crate::cube::{Cube, Spectrum};
use crate::error::{Error, Result};
use std::path::Path;

/// The templates embedded in the binary: (name = file stem, gzip FITS bytes).
/// See `models/templates/README.md` for their origin and licence (BSD 3-Clause, SDSS).
pub const BUNDLED_TEMPLATES: &[(&str, &[u8])] = &[
    (
        "MaStar-SSP-A09.000-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A09.000-Z+0.00.fits.gz"),
    ),
    (
        "MaStar-SSP-A03.000-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A03.000-Z+0.00.fits.gz"),
    ),
    (
        "MaStar-SSP-A01.000-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A01.000-Z+0.00.fits.gz"),
    ),
];

/// Upsampling factor of the band-limited interpolation applied to uniformly sampled templates.
pub const UPSAMPLE: usize = 8;

/// Band-limited upsampling of uniformly spaced samples `y` by `k`: returns `k (n - 1) + 1`
/// values at spacing `1/k` (in pixels), agreeing with `y` at every `k`-th point. The samples are
/// mirror-extended to length `2n` (continuous periodic extension) and zero-padded in Fourier space.
pub fn upsample_bandlimited(y: &[f64], k: usize) -> Vec<f64> {
    use realfft::RealFftPlanner;
    let n = y.len();
    if k <= 1 || n < 4 {
        return y.to_vec();
    }
    let big_n = 2 * n;
    let m = k * big_n;
    let mut planner = RealFftPlanner::<f64>::new();
    let fwd = planner.plan_fft_forward(big_n);
    let inv = planner.plan_fft_inverse(m);
    let mut ext: Vec<f64> = y.iter().copied().chain(y.iter().rev().copied()).collect();
    let mut spec = fwd.make_output_vec();
    fwd.process(&mut ext, &mut spec).expect("FFT sizes match");
    let mut padded = inv.make_input_vec();
    padded[..n].copy_from_slice(&spec[..n]);
    // The Nyquist bin of the short transform is shared by +n and -n in the long one.
    padded[n] = realfft::num_complex::Complex::new(0.5 * spec[n].re, 0.0);
    padded[0].im = 0.0;
    let mut out = inv.make_output_vec();
    inv.process(&mut padded, &mut out).expect("FFT sizes match");
    let scale = 1.0 / big_n as f64;
    out.truncate(k * (n - 1) + 1);
    out.iter_mut().for_each(|v| *v *= scale);
    out
}

/// A natural cubic interpolating spline through `(x_i, y_i)`, `x` strictly increasing.
#[derive(Debug, Clone)]
pub struct CubicSpline {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
}

impl CubicSpline {
    /// Build the spline (O(n), tridiagonal solve). Panics if lengths differ or n < 2.
    pub fn new(x: Vec<f64>, y: Vec<f64>) -> Self {
        let n = x.len();
        assert!(
            n >= 2 && y.len() == n,
            "CubicSpline needs at least two matching points"
        );
        let mut m = vec![0.0; n];
        if n > 2 {
            // Solve h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = 6 (s_i - s_{i-1}),
            // M_0 = M_{n-1} = 0 (Thomas algorithm).
            let k = n - 2;
            let mut diag = vec![0.0; k];
            let mut rhs = vec![0.0; k];
            let mut upper = vec![0.0; k];
            for j in 0..k {
                let i = j + 1;
                let h0 = x[i] - x[i - 1];
                let h1 = x[i + 1] - x[i];
                diag[j] = 2.0 * (h0 + h1);
                upper[j] = h1;
                rhs[j] = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0);
            }
            for j in 1..k {
                let lower = x[j + 1] - x[j]; // h_{i-1} for row i = j + 1
                let w = lower / diag[j - 1];
                diag[j] -= w * upper[j - 1];
                rhs[j] -= w * rhs[j - 1];
            }
            m[k] = rhs[k - 1] / diag[k - 1];
            for j in (0..k - 1).rev() {
                m[j + 1] = (rhs[j] - upper[j] * m[j + 2]) / diag[j];
            }
        }
        Self { x, y, m }
    }

    /// The knots.
    pub fn knots(&self) -> &[f64] {
        &self.x
    }

    /// Index `i` of the interval `[x_i, x_{i+1}]` holding `t` (clamped to the ends).
    pub fn interval(&self, t: f64) -> usize {
        let n = self.x.len();
        match self.x.partition_point(|&v| v <= t) {
            0 => 0,
            p if p >= n => n - 2,
            p => p - 1,
        }
    }

    /// Value at `t` (extrapolates the end cubics outside the knots).
    pub fn eval(&self, t: f64) -> f64 {
        self.eval_in(self.interval(t), t)
    }

    /// Value at `t` in interval `i` (no search).
    pub fn eval_in(&self, i: usize, t: f64) -> f64 {
        let h = self.x[i + 1] - self.x[i];
        let a = (self.x[i + 1] - t) / h;
        let b = 1.0 - a;
        a * self.y[i]
            + b * self.y[i + 1]
            + ((a * a * a - a) * self.m[i] + (b * b * b - b) * self.m[i + 1]) * h * h / 6.0
    }
}

/// A template spectrum in its rest frame, normalised to median 1 over its good pixels.
#[derive(Debug, Clone)]
pub struct Template {
    /// Name (bundled file stem, or the file path).
    pub name: String,
    /// Rest-frame wavelengths, Angstrom, increasing.
    pub rest_wave_aa: Vec<f64>,
    /// Flux normalised to median 1 (bad pixels filled by linear interpolation).
    pub flux: Vec<f64>,
    /// Good-pixel flags of the source.
    pub good: Vec<bool>,
    /// Spectral resolution R per pixel, when the source has it.
    pub specres: Option<Vec<f64>>,
    spline: CubicSpline,
    /// Knots of the spline per template pixel ([`UPSAMPLE`] for a uniform grid, else 1).
    knots_per_pixel: usize,
}

impl Template {
    /// A template from a spectrum observed at redshift `z` (0 for a rest-frame model such as a
    /// MaStar SSP; e.g. 0.0282 for the real central spaxel of 7991-12701).
    pub fn from_spectrum(
        name: &str,
        spec: &Spectrum,
        z: f64,
        specres: Option<Vec<f64>>,
    ) -> Result<Self> {
        let n = spec.len();
        let bad = |msg: String| Error::input(name, msg);
        if n < 16 {
            return Err(bad(format!("has {n} pixels; a template needs at least 16")));
        }
        if !(z.is_finite() && z > -0.5) {
            return Err(bad(format!("template redshift {z} is not valid")));
        }
        if spec.wave_aa.windows(2).any(|w| !(w[1] > w[0]))
            || spec.wave_aa.iter().any(|w| !(*w > 0.0))
        {
            return Err(bad(
                "wavelengths are not positive and strictly increasing".into()
            ));
        }
        let good: Vec<bool> = (0..n)
            .map(|i| spec.good[i] && spec.flux[i].is_finite())
            .collect();
        let ng = good.iter().filter(|&&g| g).count();
        if ng < 16 {
            return Err(bad(format!(
                "has only {ng} good pixels; a template needs at least 16"
            )));
        }
        let mut vals: Vec<f64> = (0..n).filter(|&i| good[i]).map(|i| spec.flux[i]).collect();
        vals.sort_by(f64::total_cmp);
        let med = vals[vals.len() / 2];
        if !(med > 0.0) {
            return Err(bad(format!("median flux {med} is not positive")));
        }
        // Fill bad pixels linearly between good neighbours (they stay flagged bad; mock pixels
        // that depend on them are masked), so the spline sees no wild values.
        let mut flux: Vec<f64> = spec.flux.iter().map(|f| f / med).collect();
        let idx: Vec<usize> = (0..n).filter(|&i| good[i]).collect();
        for i in 0..n {
            if !good[i] {
                let p = idx.partition_point(|&j| j < i);
                flux[i] = match (p.checked_sub(1).map(|q| idx[q]), idx.get(p).copied()) {
                    (Some(a), Some(b)) => {
                        let t = (i - a) as f64 / (b - a) as f64;
                        flux[a] * (1.0 - t) + flux[b] * t
                    }
                    (Some(a), None) => flux[a],
                    (None, Some(b)) => flux[b],
                    (None, None) => unreachable!("at least 16 good pixels"),
                };
            }
        }
        let rest_wave_aa: Vec<f64> = spec.wave_aa.iter().map(|w| w / (1.0 + z)).collect();
        let ln: Vec<f64> = rest_wave_aa.iter().map(|w| w.ln()).collect();
        let uniform = |x: &[f64]| {
            let step = (x[n - 1] - x[0]) / (n - 1) as f64;
            x.windows(2)
                .all(|w| ((w[1] - w[0]) - step).abs() <= 1e-3 * step)
        };
        let (knots, values, knots_per_pixel) = if uniform(&ln) || uniform(&rest_wave_aa) {
            let k = UPSAMPLE;
            let fine = upsample_bandlimited(&flux, k);
            let x: Vec<f64> = if uniform(&ln) {
                let step = (ln[n - 1] - ln[0]) / (n - 1) as f64;
                (0..fine.len())
                    .map(|m| ln[0] + step * m as f64 / k as f64)
                    .collect()
            } else {
                let (w0, w1) = (rest_wave_aa[0], rest_wave_aa[n - 1]);
                let step = (w1 - w0) / (n - 1) as f64;
                (0..fine.len())
                    .map(|m| (w0 + step * m as f64 / k as f64).ln())
                    .collect()
            };
            (x, fine, k)
        } else {
            (ln, flux.clone(), 1)
        };
        let spline = CubicSpline::new(knots, values);
        Ok(Self {
            name: name.to_string(),
            rest_wave_aa,
            flux,
            good,
            specres,
            spline,
            knots_per_pixel,
        })
    }

    /// A template from a cube holding exactly one spectrum (a MaStar template, a text spectrum).
    pub fn from_cube(name: &str, cube: &Cube, z: f64) -> Result<Self> {
        if cube.nspaxels() != 1 {
            return Err(Error::input(
                name,
                format!(
                    "holds {} spectra; a template file must hold exactly one",
                    cube.nspaxels()
                ),
            ));
        }
        Self::from_spectrum(name, &cube.spectrum(0), z, cube.specres.clone())
    }

    /// Read a template from any spectrum file velmap reads, observed at redshift `z`.
    pub fn from_file(path: &Path, z: f64) -> Result<Self> {
        let cube = crate::cube::read(path)?;
        Self::from_cube(&path.display().to_string(), &cube, z)
    }

    /// One of the [`BUNDLED_TEMPLATES`], by name.
    pub fn bundled(name: &str) -> Result<Self> {
        let Some((_, bytes)) = BUNDLED_TEMPLATES.iter().find(|(n, _)| *n == name) else {
            let names: Vec<&str> = BUNDLED_TEMPLATES.iter().map(|(n, _)| *n).collect();
            return Err(Error::config(format!(
                "template '{name}' is not bundled; bundled templates: {}",
                names.join(", ")
            )));
        };
        // The reader works on files: write the embedded bytes to a private temporary file.
        static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let tmp = std::env::temp_dir().join(format!(
            "velmap-template-{}-{k}-{name}.fits.gz",
            std::process::id()
        ));
        std::fs::write(&tmp, bytes).map_err(|e| Error::output(&tmp, e.to_string()))?;
        let cube = crate::cube::read(&tmp);
        let _ = std::fs::remove_file(&tmp);
        let cube = cube
            .map_err(|e| Error::data(format!("bundled template {name} could not be read: {e}")))?;
        Self::from_cube(name, &cube, 0.0)
    }

    /// Evaluate at the rest wavelengths `lambda_rest_aa` (increasing), writing values into `out`
    /// and into `good` whether each value is trustworthy: inside the template's range, and not
    /// depending on a bad template pixel (the two knots of its interval and their neighbours).
    pub fn eval_rest(&self, lambda_rest_aa: &[f64], out: &mut [f64], good: &mut [bool]) {
        let knots = self.spline.knots();
        let n = knots.len();
        let (lo, hi) = (knots[0], knots[n - 1]);
        for (k, &lam) in lambda_rest_aa.iter().enumerate() {
            let t = lam.ln();
            if !(t >= lo && t <= hi) {
                out[k] = 0.0;
                good[k] = false;
                continue;
            }
            let i = self.spline.interval(t);
            out[k] = self.spline.eval_in(i, t);
            let p = i / self.knots_per_pixel;
            let np = self.good.len();
            good[k] = (p.saturating_sub(1)..=(p + 2).min(np - 1)).all(|j| self.good[j]);
        }
    }

    /// Spectral resolution R at rest wavelength `lambda_rest_aa` (nearest pixel), if known.
    pub fn specres_at(&self, lambda_rest_aa: f64) -> Option<f64> {
        let r = self.specres.as_ref()?;
        let p = self
            .rest_wave_aa
            .partition_point(|&w| w < lambda_rest_aa)
            .min(r.len() - 1);
        Some(r[p])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bandlimited_upsampling_is_exact_for_band_limited_signals() {
        // A cosine series with an even extension is band limited: reproduced exactly between pixels.
        let n = 200;
        let f = |u: f64| {
            let w = std::f64::consts::PI / n as f64;
            1.0 + 0.3 * (w * 17.0 * (u + 0.5)).cos() - 0.2 * (w * 90.0 * (u + 0.5)).cos()
        };
        let y: Vec<f64> = (0..n).map(|i| f(i as f64)).collect();
        let up = upsample_bandlimited(&y, 8);
        assert_eq!(up.len(), 8 * (n - 1) + 1);
        for (m, v) in up.iter().enumerate() {
            assert!((v - f(m as f64 / 8.0)).abs() < 1e-10, "m = {m}");
        }
    }

    #[test]
    fn spline_reproduces_cubics_and_knots() {
        // A natural spline interpolates its knots, and is exact for straight lines.
        let x: Vec<f64> = (0..20)
            .map(|i| i as f64 * 0.7 + (i as f64 * 0.3).sin() * 0.1)
            .collect();
        let y: Vec<f64> = x.iter().map(|v| 3.0 - 2.0 * v).collect();
        let s = CubicSpline::new(x.clone(), y.clone());
        for (a, b) in x.iter().zip(&y) {
            assert!((s.eval(*a) - b).abs() < 1e-12);
        }
        assert!((s.eval(4.321) - (3.0 - 2.0 * 4.321)).abs() < 1e-12);
        // Smooth function: fourth-order accurate in the interior.
        let x: Vec<f64> = (0..200).map(|i| i as f64 * 0.05).collect();
        let y: Vec<f64> = x.iter().map(|v| v.sin()).collect();
        let s = CubicSpline::new(x, y);
        for k in 0..100 {
            let t = 2.0 + k as f64 * 0.0537;
            assert!((s.eval(t) - t.sin()).abs() < 1e-6, "t = {t}");
        }
    }
}
