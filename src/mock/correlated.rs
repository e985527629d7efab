//! Spatially correlated noise, as in MaNGA's datacubes.
//!
//! MaNGA cubes are built from dithered fibre exposures by a Gaussian-weighted reconstruction, so
//! neighbouring spaxels share photons: their noise is correlated with, empirically,
//! `rho(D) = exp(-(D / L)^2 / 2)` at a spaxel distance D, `L = 1.92` spaxels (Westfall et al.
//! 2019, AJ 158, 231, §6.2: rho = 0.87 at D = 1, 0.58 at 2, 0.30 at 3). The cube's IVAR gives
//! the per-spaxel variance only.
//!
//! A mock makes it by convolving independent per-spaxel white noise `z_j` (each spaxel's own
//! random stream) with a Gaussian spatial kernel of standard deviation `L / sqrt(2)` (two such
//! kernels convolve to one of standard deviation L, hence the target rho on an infinite grid),
//! over the spaxels with data within `4 L / sqrt(2)`, and renormalising so that every spaxel
//! keeps unit variance (also near the footprint's edge and dead fibres, where fewer spaxels
//! contribute):
//!
//! ```text
//! n_i = sum_j K(D_ij) z_j / sqrt(sum_j K(D_ij)^2),   K(D) = exp(-D^2 / L^2).
//! ```
//!
//! The noise stays white along the wavelength axis (so DER_SNR is unchanged). The sums run in a
//! fixed order per output spaxel, so the result does not depend on the thread count.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The `[noise_correlation]` section of a mock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseCorrelation {
    /// Correlation length L of `rho(D) = exp(-(D / L)^2 / 2)`, spaxels (MaNGA: 1.92, Westfall
    /// et al. 2019). No default (the section is off when absent).
    pub length_spaxels: f64,
}

impl NoiseCorrelation {
    /// The correlation between two spaxels `d_spaxels` apart on an infinite grid.
    pub fn rho(&self, d_spaxels: f64) -> f64 {
        (-0.5 * (d_spaxels / self.length_spaxels).powi(2)).exp()
    }

    /// Check the value; a sentence naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.length_spaxels.is_finite()
            && self.length_spaxels > 0.0
            && self.length_spaxels <= 10.0)
        {
            return Err(format!(
                "noise_correlation.length_spaxels must be in (0, 10] spaxels, not {}",
                self.length_spaxels
            ));
        }
        Ok(())
    }

    /// Correlate `white` (one unit-variance vector per spaxel, flat index `y * nx + x`, empty for
    /// spaxels without data; all non-empty vectors of one length) over the `nx × ny` grid.
    /// Returns the correlated vectors (empty where `white` is).
    pub fn correlate(&self, white: &[Vec<f64>], nx: usize, ny: usize) -> Vec<Vec<f64>> {
        assert_eq!(white.len(), nx * ny, "one noise vector per spaxel");
        let s2 = self.length_spaxels * self.length_spaxels; // K(D) = exp(-D^2 / L^2)
        let reach = (4.0 * self.length_spaxels / std::f64::consts::SQRT_2).ceil() as i64;
        // Offsets within reach, in a fixed order, with their weights.
        let mut taps: Vec<(i64, i64, f64)> = Vec::new();
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let d2 = (dx * dx + dy * dy) as f64;
                if d2 <= (reach * reach) as f64 {
                    taps.push((dx, dy, (-d2 / s2).exp()));
                }
            }
        }
        (0..nx * ny)
            .into_par_iter()
            .map(|i| {
                if white[i].is_empty() {
                    return Vec::new();
                }
                let (x, y) = ((i % nx) as i64, (i / nx) as i64);
                let mut out = vec![0.0; white[i].len()];
                let mut norm = 0.0;
                for &(dx, dy, w) in &taps {
                    let (u, v) = (x + dx, y + dy);
                    if u < 0 || v < 0 || u >= nx as i64 || v >= ny as i64 {
                        continue;
                    }
                    let src = &white[v as usize * nx + u as usize];
                    if src.is_empty() {
                        continue;
                    }
                    norm += w * w;
                    out.iter_mut().zip(src).for_each(|(o, z)| *o += w * z);
                }
                let scale = 1.0 / norm.sqrt();
                out.iter_mut().for_each(|o| *o *= scale);
                out
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_isolated_spaxel_keeps_its_own_noise() {
        // One spaxel with data: the kernel has only itself, the noise is unchanged.
        let c = NoiseCorrelation {
            length_spaxels: 1.92,
        };
        let mut white = vec![Vec::new(); 9];
        white[4] = vec![0.5, -1.25, 2.0];
        let out = c.correlate(&white, 3, 3);
        assert_eq!(out[4], white[4]);
        assert!(out[0].is_empty());
    }
}
