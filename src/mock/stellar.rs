//! Stellar spectra of a realistic mock: a mix of templates convolved with the spaxel's LOSVD,
//! evaluated at its Doppler-shifted wavelengths.
//!
//! All templates of a mock share one uniform ln(lambda) grid (the bundled MaStar SSPs do), and
//! the mock's observed grid has the same step (MaNGA's 1e-4 in log10). Per spaxel, the
//! templates' mirror-extended Fourier spectra (computed once) are mixed with the spaxel's weights
//! (convolution is linear, so mixing before broadening equals broadening each), multiplied by the
//! analytic transform of the Gauss-Hermite LOSVD ([`super::losvd`]) and by the phase
//! `exp(i pi k f / n)` of the sub-pixel offset f between the observed pixels' rest wavelengths
//! `lambda / ((1 + z)(1 + v / c))` and the template pixels, and transformed back: the
//! band-limited spectrum ([`crate::templates`] evaluates the same signal by upsampling and a
//! spline), broadened and shifted exactly at any sigma and velocity, at every observed pixel.
//!
//! A pixel is covered when its rest wavelength lies within the templates' range less the
//! LOSVD's reach (5 sigma + 2 pixels, where the mirror extension would otherwise enter), and no
//! template pixel within that reach is bad.

use super::losvd::losvd_ft;
use crate::consts::C_KMS;
use crate::error::{Error, Result};
use crate::templates::{Template, Upsampler};
use realfft::num_complex::Complex;
use std::sync::Arc;

/// The templates of a mock, prepared for broadening.
#[derive(Clone)]
pub struct StellarSynthesis {
    /// The templates, in the order of the weights.
    pub templates: Vec<Template>,
    /// ln of the first rest wavelength (Å).
    ln0: f64,
    /// Step in ln(lambda) per template pixel.
    dln: f64,
    n: usize,
    inv: Arc<dyn realfft::ComplexToReal<f64>>,
    spectra: Vec<Vec<Complex<f64>>>,
    /// Number of bad template pixels (in any template) before each pixel index (prefix counts).
    bad_before: Vec<usize>,
}

impl StellarSynthesis {
    /// Prepare `templates` (at least one, all on one uniform ln(lambda) grid) for an observed
    /// grid of step `obs_dln` in ln(lambda) (an error unless it is the templates' step).
    pub fn new(templates: Vec<Template>, obs_dln: f64) -> Result<Self> {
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
        if !((obs_dln / dln - 1.0).abs() < 1e-7) {
            return Err(Error::config(format!(
                "an LOSVD or a population sequence needs the mock's wavelength step to be the \
                 templates' (log10 step {:.6e}), not {:.6e}",
                dln / std::f64::consts::LN_10,
                obs_dln / std::f64::consts::LN_10
            )));
        }
        let up = Upsampler::new(n, 1);
        let spectra = templates.iter().map(|t| up.spectrum(&t.flux)).collect();
        let inv = realfft::RealFftPlanner::<f64>::new().plan_fft_inverse(2 * n);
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
            inv,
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
    /// at the observed pixels `ln(lambda_j) = obs_ln0 + j dln` (j < `out.len()`) of a spaxel whose
    /// spectrum is redshifted by the factor `exp(ln_shift)`: values into `out`, coverage into
    /// `good`.
    #[allow(clippy::too_many_arguments)]
    pub fn eval_observed(
        &self,
        weights: &[f64],
        sigma_kms: f64,
        h3: f64,
        h4: f64,
        ln_shift: f64,
        obs_ln0: f64,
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
        // Template-pixel position of observed pixel j: p0 + j = (m0 + j) + f.
        let p0 = (obs_ln0 - ln_shift - self.ln0) / self.dln;
        let m0 = p0.floor();
        let f = p0 - m0;
        let mut spec = vec![Complex::new(0.0, 0.0); n + 1];
        for (w, s) in weights.iter().zip(&self.spectra) {
            if *w != 0.0 {
                spec.iter_mut().zip(s).for_each(|(a, b)| *a += *b * *w);
            }
        }
        // Bin k of the 2n-point transform: angular frequency pi k / n per pixel.
        for (k, c) in spec.iter_mut().enumerate() {
            let w = std::f64::consts::PI * k as f64 / n as f64;
            let (re, im) = if sig_pix > 0.0 {
                losvd_ft(w, sig_pix, h3, h4)
            } else {
                (1.0, 0.0)
            };
            *c *= Complex::new(re, im) * Complex::from_polar(1.0, w * f);
        }
        // The Nyquist term of a band-limited signal is S_n cos(pi p): real, cos(pi f) (-1)^m.
        spec[0].im = 0.0;
        let nyq = spec[n].re;
        spec[n] = Complex::new(nyq, 0.0);
        let mut y = self.inv.make_output_vec();
        self.inv
            .process(&mut spec, &mut y)
            .expect("FFT sizes match");
        let scale = 1.0 / (2 * n) as f64;
        let reach = (5.0 * sig_pix).ceil() + 2.0;
        let last = (n - 1) as f64;
        for j in 0..out.len() {
            let m = m0 + j as f64;
            let p = m + f;
            if !(p >= reach && p <= last - reach) {
                out[j] = 0.0;
                good[j] = false;
                continue;
            }
            let mi = m as usize;
            out[j] = y[mi] * scale;
            let r = reach as usize;
            let (a, b) = (mi.saturating_sub(r), (mi + r + 2).min(n));
            good[j] = self.bad_before[b] == self.bad_before[a];
        }
    }
}

impl std::fmt::Debug for StellarSynthesis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self.templates.iter().map(|t| t.name.as_str()).collect();
        write!(f, "StellarSynthesis({})", names.join(", "))
    }
}
