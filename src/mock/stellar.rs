//! Stellar spectra of a realistic mock: a mix of templates convolved with the spaxel's LOSVD,
//! evaluated at its Doppler-shifted wavelengths.
//!
//! All templates of a mock share one uniform ln(lambda) grid (the bundled MaStar SSPs do). Per
//! spaxel, the templates' mirror-extended Fourier spectra (computed once) are mixed with the
//! spaxel's weights (convolution is linear, so mixing before broadening equals broadening each),
//! multiplied by the analytic transform of the Gauss-Hermite LOSVD ([`super::losvd`]), upsampled
//! [`UPSAMPLE`]-fold by zero padding and interpolated by a natural cubic spline at
//! `ln(lambda / ((1 + z)(1 + v / c)))`: the same band-limited evaluation as an unbroadened
//! template's ([`crate::templates`]), with the broadening exact at any sigma.
//!
//! A pixel is covered when its rest wavelength lies within the templates' range less the
//! LOSVD's reach (5 sigma + 2 pixels, where the mirror extension would otherwise enter), and no
//! template pixel within that reach is bad.

use super::losvd::losvd_ft;
use crate::consts::C_KMS;
use crate::error::{Error, Result};
use crate::templates::{CubicSpline, Template, Upsampler, UPSAMPLE};
use realfft::num_complex::Complex;

/// The templates of a mock, prepared for broadening.
#[derive(Debug, Clone)]
pub struct StellarSynthesis {
    /// The templates, in the order of the weights.
    pub templates: Vec<Template>,
    /// ln of the first rest wavelength (Å).
    ln0: f64,
    /// Step in ln(lambda) per template pixel.
    dln: f64,
    n: usize,
    up: Upsampler,
    spectra: Vec<Vec<Complex<f64>>>,
    /// Number of bad template pixels (in any template) before each pixel index (prefix counts).
    bad_before: Vec<usize>,
}

impl StellarSynthesis {
    /// Prepare `templates` (at least one, all on one uniform ln(lambda) grid).
    pub fn new(templates: Vec<Template>) -> Result<Self> {
        let first = templates
            .first()
            .ok_or_else(|| Error::config("a mock needs at least one template"))?;
        let n = first.rest_wave_aa.len();
        let ln: Vec<f64> = first.rest_wave_aa.iter().map(|w| w.ln()).collect();
        let dln = (ln[n - 1] - ln[0]) / (n - 1) as f64;
        if ln
            .windows(2)
            .any(|w| ((w[1] - w[0]) - dln).abs() > 1e-3 * dln)
        {
            return Err(Error::config(format!(
                "template {} is not on a uniform ln(lambda) grid, which LOSVD broadening needs",
                first.name
            )));
        }
        for t in &templates[1..] {
            let same = t.rest_wave_aa.len() == n
                && t.rest_wave_aa
                    .iter()
                    .zip(&first.rest_wave_aa)
                    .all(|(a, b)| (a / b - 1.0).abs() < 1e-9);
            if !same {
                return Err(Error::config(format!(
                    "templates {} and {} are not on one wavelength grid; a population mix needs one",
                    first.name, t.name
                )));
            }
        }
        let up = Upsampler::new(n, UPSAMPLE);
        let spectra = templates.iter().map(|t| up.spectrum(&t.flux)).collect();
        let mut bad_before = Vec::with_capacity(n + 1);
        let mut c = 0;
        bad_before.push(0);
        for p in 0..n {
            if templates.iter().any(|t| !t.good[p]) {
                c += 1;
            }
            bad_before.push(c);
        }
        Ok(Self {
            ln0: ln[0],
            dln,
            n,
            up,
            spectra,
            bad_before,
            templates,
        })
    }

    /// Velocity per template pixel, km/s (c times the ln(lambda) step).
    pub fn velscale_kms(&self) -> f64 {
        C_KMS * self.dln
    }

    /// Spectral resolution R of the first template at rest wavelength `lambda_rest_aa`, if known.
    pub fn specres_at(&self, lambda_rest_aa: f64) -> Option<f64> {
        self.templates[0].specres_at(lambda_rest_aa)
    }

    /// The mix `weights` of the templates, convolved with the LOSVD (`sigma_kms`, `h3`, `h4`),
    /// at the rest wavelengths `lambda_rest_aa` (increasing): values into `out`, coverage into
    /// `good`.
    pub fn eval_rest(
        &self,
        weights: &[f64],
        sigma_kms: f64,
        h3: f64,
        h4: f64,
        lambda_rest_aa: &[f64],
        out: &mut [f64],
        good: &mut [bool],
    ) {
        assert_eq!(
            weights.len(),
            self.templates.len(),
            "one weight per template"
        );
        let n = self.n;
        let sig_pix = sigma_kms / self.velscale_kms();
        let mut spec = vec![Complex::new(0.0, 0.0); n + 1];
        for (w, s) in weights.iter().zip(&self.spectra) {
            if *w != 0.0 {
                spec.iter_mut().zip(s).for_each(|(a, b)| *a += *b * *w);
            }
        }
        if sig_pix > 0.0 {
            // Bin j of the 2n-point transform: angular frequency pi j / n per pixel.
            for (j, c) in spec.iter_mut().enumerate() {
                let (re, im) =
                    losvd_ft(std::f64::consts::PI * j as f64 / n as f64, sig_pix, h3, h4);
                *c *= Complex::new(re, im);
            }
        }
        let fine = self.up.upsample(&spec);
        let k = UPSAMPLE as f64;
        let x: Vec<f64> = (0..fine.len())
            .map(|m| self.ln0 + self.dln * m as f64 / k)
            .collect();
        let spline = CubicSpline::new(x, fine);
        let reach = (5.0 * sig_pix).ceil() as usize + 2;
        let last = (n - 1) as f64;
        for (j, &lam) in lambda_rest_aa.iter().enumerate() {
            let p = (lam.ln() - self.ln0) / self.dln;
            if !(p >= reach as f64 && p <= last - reach as f64) {
                out[j] = 0.0;
                good[j] = false;
                continue;
            }
            let t = lam.ln();
            out[j] = spline.eval(t);
            let pi = p.floor() as usize;
            let (a, b) = (pi.saturating_sub(reach), (pi + reach + 1).min(n));
            good[j] = self.bad_before[b] == self.bad_before[a];
        }
    }
}
