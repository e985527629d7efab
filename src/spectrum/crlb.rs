//! The precision limit of one spectrum's velocity: the Cramér-Rao lower bound (CRLB) of a
//! Doppler shift, from the spectrum's own inverse variance and the derivative of a smoothed
//! version of it.
//!
//! A spectrum shifted by v is `F_i(v) = S(u_i − v/c)`, u = ln λ, so with Gaussian noise of
//! inverse variance `w_i` the Fisher information on v is
//!
//! ```text
//! I = Σ_i w_i (∂F_i/∂v)² = Σ_i w_i S'(u_i)² / c²,     σ_v ≥ 1/√I,
//! ```
//!
//! the bound reached by a maximum-likelihood fit against the noiseless spectrum itself (no
//! template mismatch, no noise in the reference). Any estimator from noisy data only — a pair
//! of noisy spaxels, a template that does not match — sits above it; `rms / CRLB` says how far.
//!
//! S' is unknown; it is estimated at each usable pixel by a Gaussian-weighted local linear
//! fit of the flux against u over the usable pixels within ±3 s (s = [`CrlbConfig::width_px`]
//! pixels), whose slope b_i is linear in the data. The noise inflates E[b_i²] by Var(b_i),
//! which the fit gives exactly from the ivar, so each pixel contributes the unbiased
//! `w_i (b_i² − Var b_i)`; the sum is then the information of the slightly smoothed spectrum.
//! Measured on lines of Gaussian width 1, 1.5 and 2.5 pixels (MaNGA: 69 km/s per pixel, an
//! instrumental dispersion of about one pixel, so 1.5-2.5 pixels with a galaxy's LOSVD), with
//! s = 0.6 the bound comes out 1.30, 1.14 and 1.05 times the exact one at S/N 10-50: a
//! conservative (larger) bound for the narrowest lines. Pixels that are not usable (bad,
//! ivar ≤ 0, line-masked) carry no information.
//!
//! At S/N ≲ 5 one spectrum's estimate is noisy (the debiased sum can even be negative).
//! The information per unit continuum S/N, `ρ = I / (L² Σ w_i)` with L the spectrum's mean
//! flux, is a property of the spectral shape, which changes slowly across a galaxy; a map
//! therefore averages ρ over the spaxels within [`CrlbConfig::radius_spaxels`]
//! ([`spatial_crlb_kms`]) and scales it back by each spaxel's own `L² Σ w_i`. Each term is
//! unbiased, so the average is too, whatever the noise correlation between spaxels.

use crate::consts::C_KMS;

/// Settings of the bound.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CrlbConfig {
    /// Width s of the Gaussian weights of the local slope fit, pixels. Default 0.6 (see the
    /// module docs for the loss it implies; wider windows smooth MaNGA's lines away).
    pub width_px: f64,
    /// Radius of the spatial average of the information per unit S/N in a map, spaxels
    /// (0 = each spaxel on its own). Default 2 (13 spaxels).
    pub radius_spaxels: f64,
}

impl Default for CrlbConfig {
    fn default() -> Self {
        Self {
            width_px: 0.6,
            radius_spaxels: 2.0,
        }
    }
}

/// The velocity information of one spectrum: `info` = I (km/s)⁻², and `norm` = L² Σ w_i, the
/// squared continuum S/N summed over the usable pixels (dimensionless).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ShiftInformation {
    pub info: f64,
    pub norm: f64,
}

impl ShiftInformation {
    /// The bound `1/√I`, km/s (∞ when I ≤ 0).
    pub fn crlb_kms(&self) -> f64 {
        if self.info > 0.0 {
            1.0 / self.info.sqrt()
        } else {
            f64::INFINITY
        }
    }
}

/// The CRLB of the velocity of one spectrum on its own, km/s: `1/√I` with I estimated as above
/// over the pixels where `usable` is true; ∞ when the estimate is not positive.
pub fn velocity_crlb_kms(
    wave_aa: &[f64],
    flux: &[f64],
    ivar: &[f64],
    usable: &[bool],
    cfg: &CrlbConfig,
) -> f64 {
    let ln_wave: Vec<f64> = wave_aa.iter().map(|w| w.ln()).collect();
    shift_information(&ln_wave, flux, ivar, usable, cfg).crlb_kms()
}

/// Per-spaxel bounds of a map, km/s: ρ = info / norm averaged over the spaxels within
/// `cfg.radius_spaxels` of each (positions in spaxels), times the spaxel's own `norm`.
pub fn spatial_crlb_kms(
    positions: &[(f64, f64)],
    infos: &[ShiftInformation],
    cfg: &CrlbConfig,
) -> Vec<f64> {
    let rho: Vec<f64> = infos
        .iter()
        .map(|s| {
            if s.norm > 0.0 {
                s.info / s.norm
            } else {
                f64::NAN
            }
        })
        .collect();
    let r2 = cfg.radius_spaxels * cfg.radius_spaxels;
    // A grid index of the positions keeps this linear in the number of spaxels.
    let cell = cfg.radius_spaxels.max(1.0);
    let key = |p: (f64, f64)| ((p.0 / cell).floor() as i64, (p.1 / cell).floor() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (i, &p) in positions.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i);
    }
    positions
        .iter()
        .zip(infos)
        .map(|(&p, s)| {
            let (kx, ky) = key(p);
            let (mut sum, mut n) = (0.0, 0usize);
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for &j in grid.get(&(kx + dx, ky + dy)).into_iter().flatten() {
                        let q = positions[j];
                        let d2 = (q.0 - p.0).powi(2) + (q.1 - p.1).powi(2);
                        if d2 <= r2 + 1e-9 && rho[j].is_finite() {
                            sum += rho[j];
                            n += 1;
                        }
                    }
                }
            }
            let info = if n > 0 {
                sum / n as f64 * s.norm
            } else {
                s.info
            };
            ShiftInformation { info, norm: s.norm }.crlb_kms()
        })
        .collect()
}

/// The velocity information of one spectrum (module docs) over its `usable` pixels, from
/// `ln_wave` = ln λ (λ in Å) of its pixels (computed once for all the spectra of a cube),
/// `flux`, `ivar` and `usable` (all as long as `ln_wave`).
pub fn shift_information(
    ln_wave: &[f64],
    flux: &[f64],
    ivar: &[f64],
    usable: &[bool],
    cfg: &CrlbConfig,
) -> ShiftInformation {
    let n = ln_wave.len();
    let s = cfg.width_px.max(0.25);
    let half = (3.0 * s).ceil() as usize;
    let u = ln_wave;
    let taps: Vec<f64> = (0..=2 * half)
        .map(|k| {
            let d = (k as f64 - half as f64) / s;
            (-0.5 * d * d).exp()
        })
        .collect();
    let ok: Vec<bool> = (0..n)
        .map(|j| usable[j] && ivar[j] > 0.0 && ivar[j].is_finite() && flux[j].is_finite())
        .collect();
    let mut info = 0.0;
    let (mut sw, mut swf, mut nw) = (0.0, 0.0, 0usize);
    for i in 0..n {
        if !ok[i] {
            continue;
        }
        sw += ivar[i];
        swf += flux[i];
        nw += 1;
        let (lo, hi) = (i.saturating_sub(half), (i + half + 1).min(n));
        // Gaussian weights in pixel distance (tabulated once); the fit is over u.
        let g = |j: usize| taps[j + half - i];
        let (mut sg, mut sgu) = (0.0, 0.0);
        for j in lo..hi {
            if ok[j] {
                sg += g(j);
                sgu += g(j) * u[j];
            }
        }
        let ubar = sgu / sg;
        let (mut sxx, mut sxy, mut var_num) = (0.0, 0.0, 0.0);
        for j in lo..hi {
            if ok[j] {
                let (g, dx) = (g(j), u[j] - ubar);
                sxx += g * dx * dx;
                sxy += g * dx * flux[j];
                var_num += g * g * dx * dx / ivar[j];
            }
        }
        if !(sxx > 0.0) {
            continue;
        }
        let b = sxy / sxx;
        let var_b = var_num / (sxx * sxx);
        info += ivar[i] * (b * b - var_b);
    }
    let level = if nw > 0 { swf / nw as f64 } else { 0.0 };
    ShiftInformation {
        info: info / (C_KMS * C_KMS),
        norm: level * level * sw,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_distr::StandardNormal;

    /// A MaNGA-like log grid and a spectrum of Gaussian absorption lines of known slope.
    fn lines(n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let dlog = 1e-4 * std::f64::consts::LN_10;
        let wave: Vec<f64> = (0..n).map(|i| 4000.0 * (i as f64 * dlog).exp()).collect();
        let u: Vec<f64> = wave.iter().map(|w| w.ln()).collect();
        let sig = 1.5 * dlog; // 1.5 pixels
        let centres: Vec<f64> = (0..n / 40).map(|k| u[20 + 40 * k]).collect();
        let f = |x: f64| {
            1.0 - centres
                .iter()
                .map(|&c| 0.4 * (-0.5 * ((x - c) / sig).powi(2)).exp())
                .sum::<f64>()
        };
        let df = |x: f64| {
            centres
                .iter()
                .map(|&c| 0.4 * (x - c) / (sig * sig) * (-0.5 * ((x - c) / sig).powi(2)).exp())
                .sum::<f64>()
        };
        (
            wave,
            u.iter().map(|&x| f(x)).collect(),
            u.iter().map(|&x| df(x)).collect(),
        )
    }

    /// With noise, the debiased estimate agrees with the exact bound of the noiseless
    /// spectrum (within the loss of the slope fit, about 14 % for 1.5-pixel lines, and the
    /// scatter) at S/N 10 and 50; without the debiasing it would be far too small at S/N 10.
    #[test]
    fn noisy_estimate_matches_the_exact_bound() {
        let n = 2000;
        let (wave, flux, dflux) = lines(n);
        for &snr in &[10.0, 50.0] {
            let sigma = 1.0 / snr;
            let ivar = vec![1.0 / (sigma * sigma); n];
            let exact = {
                let i: f64 = dflux.iter().map(|d| d * d / (sigma * sigma)).sum::<f64>();
                C_KMS / i.sqrt()
            };
            let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(7);
            let noisy: Vec<f64> = flux
                .iter()
                .map(|f| f + sigma * rng.sample::<f64, _>(StandardNormal))
                .collect();
            let usable = vec![true; n];
            let est = velocity_crlb_kms(&wave, &noisy, &ivar, &usable, &CrlbConfig::default());
            let ratio = est / exact;
            assert!(
                (1.0..1.3).contains(&ratio),
                "S/N {snr}: estimate {est:.3} km/s vs exact {exact:.3} (ratio {ratio:.3})"
            );
        }
    }

    /// Masked pixels carry no information: masking half the spectrum raises the bound by
    /// about √2.
    #[test]
    fn masking_half_the_pixels_raises_the_bound_by_root_two() {
        let n = 2000;
        let (wave, flux, _) = lines(n);
        let ivar = vec![1e4; n];
        let all = vec![true; n];
        let half: Vec<bool> = (0..n).map(|i| i < n / 2).collect();
        let a = velocity_crlb_kms(&wave, &flux, &ivar, &all, &CrlbConfig::default());
        let b = velocity_crlb_kms(&wave, &flux, &ivar, &half, &CrlbConfig::default());
        assert!(((b / a) - 2f64.sqrt()).abs() < 0.05, "ratio {}", b / a);
    }

    /// A flat spectrum has no velocity information.
    #[test]
    fn a_flat_spectrum_has_an_infinite_bound() {
        let n = 500;
        let (wave, _, _) = lines(n);
        let v = velocity_crlb_kms(
            &wave,
            &vec![1.0; n],
            &vec![1.0; n],
            &vec![true; n],
            &CrlbConfig::default(),
        );
        assert!(v.is_infinite() || v > 1e6, "{v}");
    }
}
