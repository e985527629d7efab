//! The line-of-sight velocity distribution (LOSVD) of a realistic mock: a Gauss-Hermite
//! profile (van der Marel & Franx 1993; Gerhard 1993) per spaxel, with a radial dispersion
//! gradient, and its exact convolution with a template in ln(lambda).
//!
//! The LOSVD of a spaxel in the velocity `u` (km/s) relative to its Gauss-Hermite velocity `V`,
//! with `y = u / sigma`, is
//!
//! ```text
//! L(u) = exp(-y^2/2) / (sqrt(2 pi) sigma) [1 + h3 H3(y) + h4 H4(y)] / (1 + h4 sqrt(3/8)),
//! H3(y) = (2 y^3 - 3 y) / sqrt(3),   H4(y) = (4 y^4 - 12 y^2 + 3) / sqrt(24),
//! ```
//!
//! normalised to unit integral (the last factor, `1 + h4 H4(0)`), so the convolution conserves
//! flux. Its mean is `V + sqrt(3) sigma h3 / (1 + h4 sqrt(3/8))` ([`mean_shift_kms`]): a
//! positive h3 is a tail towards positive (receding) velocities.
//!
//! The Hermite functions are eigenfunctions of the Fourier transform, so `L` has the analytic
//! transform (Cappellari 2017, MNRAS 466, 798, §3.2, written here for the forward convention
//! `F(w) = int f(u) exp(-i w u) du`)
//!
//! ```text
//! L^(w) = exp(-(w sigma)^2 / 2) [1 + i h3 H3(w sigma) + h4 H4(w sigma)] / (1 + h4 sqrt(3/8)).
//! ```
//!
//! A template on a uniform ln(lambda) grid is band limited (the MaStar SSPs are at MaNGA's
//! resolution), so multiplying its mirror-extended discrete spectrum by `L^` at each frequency is
//! its exact convolution with `L`, at any sigma: no kernel sampled on pixels (too coarse at
//! sigma ~ 50 km/s, below MaNGA's 69 km/s pixel) and no truncation. The product is then
//! upsampled 8-fold by zero padding and evaluated by a cubic spline at the spaxel's Doppler-shifted
//! wavelengths, exactly as an unbroadened template is ([`crate::templates`]).
//!
//! The templates already carry MaNGA's instrumental resolution, so `sigma` here is the extra,
//! physical broadening.

use serde::{Deserialize, Serialize};

/// `H4(0) = 3 / sqrt(24) = sqrt(3/8)`: the integral of the unnormalised profile is `1 + h4 H4(0)`.
pub const H4_AT_ZERO: f64 = 0.612_372_435_695_794_5;

/// The LOSVD section `[losvd]` of a mock: a Gauss-Hermite LOSVD per spaxel.
///
/// `sigma(R) = sigma_out_kms + (sigma0_kms - sigma_out_kms) exp(-R / r_sigma_spaxels)`, R the
/// radius the light profile uses (see [`super::galaxy`]); `h3 = h3 + h3_per_v_over_sigma V/sigma`
/// (V the spaxel's line-of-sight rotation velocity relative to the kinematic centre), clipped to
/// ±[`Losvd::H3_MAX`]; `h4` constant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Losvd {
    /// Central dispersion sigma_0, km/s (>= 0). No default (the section is off when absent).
    pub sigma0_kms: f64,
    /// Dispersion far out, sigma_out, km/s (>= 0).
    pub sigma_out_kms: f64,
    /// Scale length R_sigma of the exponential fall from sigma_0 to sigma_out, spaxels (> 0).
    pub r_sigma_spaxels: f64,
    /// Constant part of the Gauss-Hermite h3 (dimensionless). Default 0.
    #[serde(default)]
    pub h3: f64,
    /// Slope of h3 with V/sigma (dimensionless; fast rotators: about -0.1 to -0.2, an
    /// anti-correlation, Krajnović et al. 2011). Default 0.
    #[serde(default)]
    pub h3_per_v_over_sigma: f64,
    /// Gauss-Hermite h4 (dimensionless; > 0 peakier with wider wings). Default 0.
    #[serde(default)]
    pub h4: f64,
}

impl Losvd {
    /// Largest |h3| and |h4| allowed (beyond, the Gauss-Hermite profile goes far negative).
    pub const H3_MAX: f64 = 0.3;

    /// Dispersion at radius `r_spaxels`, km/s.
    pub fn sigma_kms(&self, r_spaxels: f64) -> f64 {
        self.sigma_out_kms
            + (self.sigma0_kms - self.sigma_out_kms)
                * (-r_spaxels.abs() / self.r_sigma_spaxels).exp()
    }

    /// h3 of a spaxel with rotation velocity `v_kms` and dispersion `sigma_kms`.
    pub fn h3_at(&self, v_kms: f64, sigma_kms: f64) -> f64 {
        let v_over_sigma = if sigma_kms > 0.0 {
            v_kms / sigma_kms
        } else {
            0.0
        };
        (self.h3 + self.h3_per_v_over_sigma * v_over_sigma).clamp(-Self::H3_MAX, Self::H3_MAX)
    }

    /// Check the values; a sentence naming the first bad field.
    pub fn validate(&self) -> Result<(), String> {
        for (v, what) in [
            (self.sigma0_kms, "losvd.sigma0_kms"),
            (self.sigma_out_kms, "losvd.sigma_out_kms"),
        ] {
            if !(v.is_finite() && (0.0..=1000.0).contains(&v)) {
                return Err(format!("{what} must be between 0 and 1000 km/s, not {v}"));
            }
        }
        if !(self.r_sigma_spaxels.is_finite() && self.r_sigma_spaxels > 0.0) {
            return Err(format!(
                "losvd.r_sigma_spaxels must be a positive number, not {}",
                self.r_sigma_spaxels
            ));
        }
        for (v, what) in [
            (self.h3, "losvd.h3"),
            (self.h4, "losvd.h4"),
            (self.h3_per_v_over_sigma, "losvd.h3_per_v_over_sigma"),
        ] {
            if !(v.is_finite() && v.abs() <= Self::H3_MAX) {
                return Err(format!("{what} must be within ±{}, not {v}", Self::H3_MAX));
            }
        }
        Ok(())
    }
}

/// The van der Marel & Franx Hermite polynomials H3 and H4 at `y`.
pub fn hermite34(y: f64) -> (f64, f64) {
    let y2 = y * y;
    (
        (2.0 * y2 - 3.0) * y / 3f64.sqrt(),
        ((4.0 * y2 - 12.0) * y2 + 3.0) / 24f64.sqrt(),
    )
}

/// The normalised Gauss-Hermite LOSVD at `u_kms` from its velocity (`sigma_kms` > 0).
pub fn losvd_density(u_kms: f64, sigma_kms: f64, h3: f64, h4: f64) -> f64 {
    let y = u_kms / sigma_kms;
    let (a3, a4) = hermite34(y);
    (-0.5 * y * y).exp() / ((2.0 * std::f64::consts::PI).sqrt() * sigma_kms)
        * (1.0 + h3 * a3 + h4 * a4)
        / (1.0 + h4 * H4_AT_ZERO)
}

/// The Fourier transform of the normalised LOSVD (zero velocity) at angular frequency `w`
/// (radians per unit of sigma's variable): `(re, im)`.
pub fn losvd_ft(w: f64, sigma: f64, h3: f64, h4: f64) -> (f64, f64) {
    let t = w * sigma;
    let g = (-0.5 * t * t).exp() / (1.0 + h4 * H4_AT_ZERO);
    let (a3, a4) = hermite34(t);
    (g * (1.0 + h4 * a4), g * h3 * a3)
}

/// Mean velocity of the LOSVD minus its Gauss-Hermite velocity V, km/s.
pub fn mean_shift_kms(sigma_kms: f64, h3: f64, h4: f64) -> f64 {
    3f64.sqrt() * sigma_kms * h3 / (1.0 + h4 * H4_AT_ZERO)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fourier_transform_matches_numerical_integral() {
        // The analytic transform against a direct quadrature of the density, h3 and h4 on.
        let (s, h3, h4) = (1.7, 0.12, -0.08);
        let du = 0.005;
        for &w in &[0.0, 0.3, 0.9, 1.6] {
            let (mut re, mut im) = (0.0, 0.0);
            let mut u = -12.0 * s;
            while u <= 12.0 * s {
                let l = losvd_density(u, s, h3, h4);
                re += l * (w * u).cos() * du;
                im -= l * (w * u).sin() * du;
                u += du;
            }
            let (a, b) = losvd_ft(w, s, h3, h4);
            assert!(
                (re - a).abs() < 1e-6 && (im - b).abs() < 1e-6,
                "w {w}: {re} {im} vs {a} {b}"
            );
        }
    }

    #[test]
    fn mean_shift_is_the_first_moment() {
        let (s, h3, h4) = (120.0, 0.1, 0.05);
        let du = 0.5;
        let (mut m0, mut m1) = (0.0, 0.0);
        let mut u = -1500.0;
        while u <= 1500.0 {
            let l = losvd_density(u, s, h3, h4);
            m0 += l * du;
            m1 += l * u * du;
            u += du;
        }
        assert!((m0 - 1.0).abs() < 1e-9, "{m0}");
        assert!((m1 / m0 - mean_shift_kms(s, h3, h4)).abs() < 1e-6);
        assert!(mean_shift_kms(s, h3, h4) > 0.0);
    }
}
