//! Unflagged sky-line residuals of a realistic mock (`[sky_residuals]`).
//!
//! Sky subtraction leaves residuals at the strong night-sky lines, at the same *observed*
//! wavelength in every spaxel, with an amplitude and sign that change from spaxel to spaxel;
//! DRP cubes do not flag them. A mock adds, for each line l of [`SKY_LINES_AA`] (vacuum,
//! observed frame: the strong lines of [`crate::spectrum::lines::SKY_LINES_AA`] plus strong OH
//! lines from 7300 to 9000 Å, Osterbrock et al. 1996, converted from air with the IAU formula,
//! Morton 2000), a Gaussian of the instrumental width (the templates' resolution R at that
//! wavelength, `sigma = lambda / (2.3548 R)`; 2.5 Å FWHM when unknown) and of peak amplitude
//!
//! ```text
//! a_il = amplitude_sigma * weight_l * z_il * sigma_i,   z_il ~ N(0, 1),
//! ```
//!
//! `sigma_i` the spaxel's noise sigma per pixel, `z_il` from the spaxel's own random stream
//! ([`super::simulate::spaxel_rng`] with stream `SKY_STREAM + i`, independent of its noise).

use serde::{Deserialize, Serialize};

/// Observed vacuum wavelength (Å) and relative weight of each residual line.
pub const SKY_LINES_AA: [(&str, f64, f64); 18] = [
    ("[OI]5577", 5578.887, 1.0),
    ("NaI5890", 5891.582, 0.5),
    ("NaI5896", 5897.558, 0.5),
    ("[OI]6300", 6302.046, 0.8),
    ("[OI]6364", 6365.535, 0.4),
    ("OH7316", 7318.298, 0.6),
    ("OH7341", 7342.907, 0.6),
    ("OH7751", 7752.773, 0.6),
    ("OH7794", 7796.257, 0.7),
    ("OH7914", 7915.885, 0.7),
    ("OH7993", 7995.531, 0.7),
    ("OH8345", 8346.896, 0.8),
    ("OH8399", 8401.478, 0.9),
    ("OH8430", 8432.491, 0.9),
    ("OH8827", 8829.520, 1.0),
    ("OH8886", 8888.290, 1.0),
    ("OH8920", 8922.073, 0.9),
    ("OH8958", 8960.542, 0.9),
];

/// Offset of the sky-residual random streams from the noise streams (one per spaxel index).
pub const SKY_STREAM: u64 = 1 << 40;

/// The `[sky_residuals]` section of a mock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SkyResiduals {
    /// RMS peak amplitude of a weight-1 residual, in units of the spaxel's noise sigma per
    /// pixel (>= 0; a few: residuals of 2-5 sigma are common in MaNGA cubes' red halves).
    pub amplitude_sigma: f64,
}

impl SkyResiduals {
    /// Check the value; a sentence naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.amplitude_sigma.is_finite() && (0.0..=100.0).contains(&self.amplitude_sigma)) {
            return Err(format!(
                "sky_residuals.amplitude_sigma must be between 0 and 100, not {}",
                self.amplitude_sigma
            ));
        }
        Ok(())
    }

    /// Add the residuals of one spaxel to `flux` on `wave_aa`: `z` holds the spaxel's N(0, 1)
    /// draws (one per line of [`SKY_LINES_AA`]), `sigma` its noise sigma, `fwhm_aa(lambda)` the
    /// instrumental FWHM at an observed wavelength.
    pub fn add(
        &self,
        flux: &mut [f64],
        wave_aa: &[f64],
        z: &[f64],
        sigma: f64,
        fwhm_aa: impl Fn(f64) -> f64,
    ) {
        for ((_, lam, weight), zl) in SKY_LINES_AA.iter().zip(z) {
            let s = fwhm_aa(*lam) / (8f64 * 2f64.ln()).sqrt();
            let a = self.amplitude_sigma * weight * zl * sigma;
            let lo = wave_aa.partition_point(|&w| w < lam - 6.0 * s);
            let hi = wave_aa.partition_point(|&w| w <= lam + 6.0 * s);
            for k in lo..hi {
                let t = (wave_aa[k] - lam) / s;
                flux[k] += a * (-0.5 * t * t).exp();
            }
        }
    }
}
