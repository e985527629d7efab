//! Gas emission lines of a realistic mock (`[gas]`), unflagged in the cube's mask as in real
//! cubes.
//!
//! Each spaxel with gas gets the lines of [`GAS_LINE_RATIOS`] (vacuum rest wavelengths from
//! [`crate::spectrum::lines::GAS_LINES_AA`], the MaNGA DAP's), with fluxes fixed relative to
//! Halpha and an Halpha equivalent width (rest frame, emission positive)
//!
//! ```text
//! EW(R) = ha_ew_out_aa + (ha_ew_centre_aa - ha_ew_out_aa) exp(-R / ew_r_spaxels)
//! ```
//!
//! against the spaxel's own (noiseless, broadened) stellar continuum: the mean of the DAP's
//! Halpha sidebands, 6483-6513 and 6623-6653 Å rest ([`HA_SIDEBANDS_AA`]). Line flux
//! `F = EW (1 + z)(1 + v_gas / c) C`, C that continuum in observed flux density. Each line is a
//! Gaussian in ln(lambda) of `sigma^2 = sigma_kms^2 + sigma_inst^2` (sigma_inst from the
//! templates' spectral resolution R at the line, `c / (2.3548 R)`), integrated over each pixel
//! (so the flux is exact at any sampling).
//!
//! The gas rotates with the stars' curve scaled by `velocity_scale` (1 co-rotating, -1
//! counter-rotating), in a disc of the same inclination whose position angle is offset by
//! `pa_offset_deg`.

use serde::{Deserialize, Serialize};
use statrs::function::erf::erf;

/// Line fluxes relative to Halpha (dimensionless), by name in
/// [`crate::spectrum::lines::GAS_LINES_AA`]. Typical of a star-forming to composite MaNGA disc
/// (BPT: log [NII]/Halpha = -0.4, log [OIII]/Hbeta = -0.2; Halpha/Hbeta = 3.3, a mildly
/// reddened Case-B decrement; [SII]6718/6733 = 1.4, low density); the doublets' fixed atomic
/// ratios [OIII]5008/4960 = 2.98 and [NII]6585/6550 = 3.05 (Storey & Zeippen 2000), [OI]
/// 6302/6365 = 3.1.
pub const GAS_LINE_RATIOS: [(&str, f64); 12] = [
    ("Halpha", 1.0),
    ("Hbeta", 0.30),
    ("[OIII]5008", 0.19),
    ("[OIII]4960", 0.19 / 2.98),
    ("[NII]6585", 0.40),
    ("[NII]6550", 0.40 / 3.05),
    ("[SII]6718", 0.21),
    ("[SII]6733", 0.15),
    ("[OII]3727", 0.28),
    ("[OII]3729", 0.38),
    ("[OI]6302", 0.06),
    ("[OI]6365", 0.06 / 3.1),
];

/// Blue and red sidebands of the Halpha continuum, vacuum rest Å (the MaNGA DAP's Halpha
/// equivalent-width bands).
pub const HA_SIDEBANDS_AA: [(f64, f64); 2] = [(6483.0, 6513.0), (6623.0, 6653.0)];

/// The `[gas]` section of a mock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gas {
    /// Halpha equivalent width at the centre, Å, rest frame, emission positive (>= 0).
    pub ha_ew_centre_aa: f64,
    /// Halpha equivalent width far out, Å (>= 0; MaNGA star-forming discs: ~5-30 Å).
    pub ha_ew_out_aa: f64,
    /// Scale length of the change from centre to outside, spaxels (> 0).
    pub ew_r_spaxels: f64,
    /// Gas rotation = this times the stellar rotation curve (1 co-rotating, -1
    /// counter-rotating, dimensionless). Default 1.
    #[serde(default = "one")]
    pub velocity_scale: f64,
    /// Position angle of the gas disc minus the stellar disc's, degrees. Default 0.
    #[serde(default)]
    pub pa_offset_deg: f64,
    /// Intrinsic velocity dispersion of the gas, km/s (added in quadrature to the instrument's).
    /// Default 40.
    #[serde(default = "forty")]
    pub sigma_kms: f64,
}

fn one() -> f64 {
    1.0
}

fn forty() -> f64 {
    40.0
}

impl Gas {
    /// Halpha EW (Å, rest frame) at radius `r_spaxels`.
    pub fn ha_ew_aa(&self, r_spaxels: f64) -> f64 {
        self.ha_ew_out_aa
            + (self.ha_ew_centre_aa - self.ha_ew_out_aa)
                * (-r_spaxels.abs() / self.ew_r_spaxels).exp()
    }

    /// Check the values; a sentence naming the first bad field.
    pub fn validate(&self) -> Result<(), String> {
        for (v, what) in [
            (self.ha_ew_centre_aa, "gas.ha_ew_centre_aa"),
            (self.ha_ew_out_aa, "gas.ha_ew_out_aa"),
        ] {
            if !(v.is_finite() && (0.0..=500.0).contains(&v)) {
                return Err(format!("{what} must be between 0 and 500 Å, not {v}"));
            }
        }
        if !(self.ew_r_spaxels.is_finite() && self.ew_r_spaxels > 0.0) {
            return Err(format!(
                "gas.ew_r_spaxels must be a positive number, not {}",
                self.ew_r_spaxels
            ));
        }
        if !(self.velocity_scale.is_finite() && self.velocity_scale.abs() <= 3.0) {
            return Err(format!(
                "gas.velocity_scale must be within ±3, not {}",
                self.velocity_scale
            ));
        }
        if !self.pa_offset_deg.is_finite() {
            return Err("gas.pa_offset_deg must be finite".into());
        }
        if !(self.sigma_kms.is_finite() && (0.0..=500.0).contains(&self.sigma_kms)) {
            return Err(format!(
                "gas.sigma_kms must be between 0 and 500 km/s, not {}",
                self.sigma_kms
            ));
        }
        Ok(())
    }
}

/// The Halpha continuum of `flux` (observed flux density on `wave_aa`, `good` where valid) for a
/// galaxy at total redshift factor `z1` = (1 + z)(1 + v/c): the mean of the two sideband means.
/// None when a sideband holds no valid pixel.
pub fn ha_continuum(wave_aa: &[f64], flux: &[f64], good: &[bool], z1: f64) -> Option<f64> {
    let mut total = 0.0;
    for (lo, hi) in HA_SIDEBANDS_AA {
        let (mut s, mut n) = (0.0, 0usize);
        for k in 0..wave_aa.len() {
            let w = wave_aa[k] / z1;
            if good[k] && w >= lo && w <= hi {
                s += flux[k];
                n += 1;
            }
        }
        if n == 0 {
            return None;
        }
        total += s / n as f64;
    }
    Some(0.5 * total)
}

/// Edges of the pixels of a wavelength grid (geometric midpoints; the ends mirrored).
pub fn pixel_edges(wave_aa: &[f64]) -> Vec<f64> {
    let n = wave_aa.len();
    let mut e = Vec::with_capacity(n + 1);
    e.push(wave_aa[0] * (wave_aa[0] / wave_aa[1]).sqrt());
    for k in 0..n - 1 {
        e.push((wave_aa[k] * wave_aa[k + 1]).sqrt());
    }
    e.push(wave_aa[n - 1] * (wave_aa[n - 1] / wave_aa[n - 2]).sqrt());
    e
}

/// Add to `flux` (flux density per Å on pixels with `edges`, from [`pixel_edges`]) a line of
/// total flux `line_flux` (flux density × Å), Gaussian in ln(lambda) about `centre_aa` with
/// `sigma_kms`, each pixel receiving its exact share.
pub fn add_line(flux: &mut [f64], edges: &[f64], centre_aa: f64, sigma_kms: f64, line_flux: f64) {
    let s = sigma_kms / crate::consts::C_KMS * std::f64::consts::SQRT_2;
    let (lo, hi) = (centre_aa * (-8.0 * s).exp(), centre_aa * (8.0 * s).exp());
    let k0 = edges.partition_point(|&e| e < lo).saturating_sub(1);
    let k1 = edges.partition_point(|&e| e <= hi).min(flux.len());
    let cdf = |e: f64| 0.5 * erf((e / centre_aa).ln() / s);
    let mut prev = cdf(edges[k0]);
    for k in k0..k1 {
        let next = cdf(edges[k + 1]);
        flux[k] += line_flux * (next - prev) / (edges[k + 1] - edges[k]);
        prev = next;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pixel_integrated_line_keeps_its_flux() {
        // A line of 55 km/s on the MaNGA grid (69 km/s pixels): the sum of density × width is
        // the line flux to rounding, whatever the sub-pixel centre.
        let wave: Vec<f64> = (0..2000)
            .map(|i| 6000.0 * 10f64.powf(1e-4 * i as f64))
            .collect();
        let edges = pixel_edges(&wave);
        for c in [6500.0, 6500.37, 6501.11] {
            let mut f = vec![0.0; wave.len()];
            add_line(&mut f, &edges, c, 55.0, 7.5);
            let total: f64 = (0..f.len()).map(|k| f[k] * (edges[k + 1] - edges[k])).sum();
            assert!((total - 7.5).abs() < 1e-9, "{total}");
            let mean: f64 = (0..f.len())
                .map(|k| f[k] * (edges[k + 1] - edges[k]) * wave[k])
                .sum::<f64>()
                / total;
            assert!((mean - c).abs() < 0.05, "{mean} vs {c}");
        }
    }
}
