//! Learnt modulation of the edge error scale by edge kind and S/N.
//!
//! With a single learnt scale s, every edge's error is s σ̂_e: the local σ (the spread of
//! the 2-4 passing bins) is assumed to be wrong by the same factor everywhere. On the
//! realistic mocks it is not: against the truth, the standardised residuals of spaxel-anchor
//! and spaxel-centre edges have a robust sd of 1.7-2.1 at S/N < 5 and 0.7-1.2 at S/N 12-20,
//! and neighbour edges differ from both (docs/global.md, "Error scale by edge kind and
//! S/N"). The modulation lets the cycles learn that:
//!
//! σ_e = s σ̂_e g_e,   ln g_e = γ_group(e) + β x_e,   x_e = ln(S/N_e / 10),
//!
//! with S/N_e = (S/N_a⁻² + S/N_b⁻²)^(−1/2) the S/N of the difference of the two spectra
//! (x_e = 0 where a spaxel's S/N is unknown), γ one log scale ratio per edge group
//! relative to the spaxel-anchor edges (γ = 0 there, so that s keeps its meaning), and β
//! the slope of ln σ_e against ln S/N_e at the pivot S/N_e = 10 (β < 0: the local σ
//! underestimates the error of low-S/N edges). γ and β have normal priors N(0, prior_sd²).
//! They are learnt from the cycle closures like s: edges of different groups and S/N close
//! cycles with each other (spaxel-anchor-centre and spaxel-neighbour-anchor triangles), so
//! each group's and each S/N's share of the closure scatter is identified.

use serde::{Deserialize, Serialize};

use super::super::graph::EdgeKind;

/// Number of edge groups (one γ for each group after the first).
pub const N_GROUPS: usize = 4;

/// The names of the learnt scale ratios exp(γ_g) of groups 1.. (outputs, `HYPER` HDU).
pub const RATIO_NAMES: [&str; N_GROUPS - 1] = [
    "scale_ratio_centre",
    "scale_ratio_neighbour",
    "scale_ratio_network",
];

/// The name of the learnt S/N slope β.
pub const SLOPE_NAME: &str = "scale_snr_slope";

/// The pivot S/N of x_e = ln(S/N_e / pivot) (dimensionless).
pub const SNR_PIVOT: f64 = 10.0;

/// The group of an edge kind: 0 spaxel-anchor (the reference group, γ = 0), 1 spaxel-centre,
/// 2 spaxel-spaxel (neighbour and within-patch), 3 the anchor network (anchor-centre and
/// anchor-anchor).
pub fn group(kind: EdgeKind) -> u8 {
    match kind {
        EdgeKind::SpaxelAnchor => 0,
        EdgeKind::SpaxelCentre => 1,
        EdgeKind::SpaxelNeighbour | EdgeKind::WithinPatch => 2,
        EdgeKind::AnchorCentre | EdgeKind::AnchorAnchor => 3,
    }
}

/// x_e = ln(S/N_e / 10) of an edge between spectra of S/N `sa` and `sb` (0 if either is
/// unknown or not positive).
pub fn snr_covariate(sa: f64, sb: f64) -> f64 {
    if sa.is_finite() && sa > 0.0 && sb.is_finite() && sb > 0.0 {
        let snr = (1.0 / (sa * sa) + 1.0 / (sb * sb)).powf(-0.5);
        (snr / SNR_PIVOT).ln()
    } else {
        0.0
    }
}

/// The model file's `[error_model.modulation]` table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ScaleModulation {
    /// Learn one scale ratio exp(γ_g) per edge group (spaxel-centre, spaxel-spaxel, anchor
    /// network) relative to the spaxel-anchor edges (switch). Default false.
    pub by_kind: bool,
    /// Learn the slope β of ln σ_e against ln(S/N_e / 10) (switch). Default false.
    pub by_snr: bool,
    /// Sd of the normal prior on each γ_g and on β (dimensionless; 0.5: a factor of 1.65
    /// either way per prior sd, and per e-fold of S/N for β). Default 0.5.
    pub prior_sd: f64,
}

impl Default for ScaleModulation {
    fn default() -> Self {
        ScaleModulation {
            by_kind: false,
            by_snr: false,
            prior_sd: 0.5,
        }
    }
}

impl ScaleModulation {
    /// Whether any modulation parameter is learnt.
    pub fn any(&self) -> bool {
        self.by_kind || self.by_snr
    }

    /// Log prior of one γ or β (normal, up to a constant), its derivative and −(second
    /// derivative).
    pub fn prior(&self, u: f64) -> (f64, f64, f64) {
        let v = self.prior_sd * self.prior_sd;
        (-0.5 * u * u / v, -u / v, 1.0 / v)
    }
}

/// Per-edge covariates of the modulation, aligned with the model's edges.
#[derive(Debug, Clone, Default)]
pub struct EdgeCovariates {
    /// Group of each edge (see [`group`]).
    pub group: Vec<u8>,
    /// x_e of each edge (see [`snr_covariate`]).
    pub x: Vec<f64>,
}

impl EdgeCovariates {
    /// ln g_e of edge `k` with the log ratios `gamma` (groups 1..; `None`: all 0) and the
    /// slope `beta` (`None`: 0).
    #[inline]
    pub fn log_g(&self, k: usize, gamma: Option<&[f64]>, beta: Option<f64>) -> f64 {
        let g = self.group[k] as usize;
        let lg = match gamma {
            Some(gm) if g > 0 => gm[g - 1],
            _ => 0.0,
        };
        lg + beta.map_or(0.0, |b| b * self.x[k])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariate_is_the_difference_snr() {
        // Two spectra of S/N 10 each: the difference has S/N 10/√2.
        let x = snr_covariate(10.0, 10.0);
        assert!((x - (1.0 / 2f64.sqrt()).ln()).abs() < 1e-12);
        assert_eq!(snr_covariate(f64::NAN, 5.0), 0.0);
        assert_eq!(snr_covariate(0.0, 5.0), 0.0);
    }

    #[test]
    fn log_g_by_group_and_slope() {
        let c = EdgeCovariates {
            group: vec![0, 1, 2, 3],
            x: vec![0.5, -1.0, 0.0, 2.0],
        };
        let gm = [0.1, 0.2, 0.3];
        assert_eq!(c.log_g(0, Some(&gm), None), 0.0);
        assert!((c.log_g(1, Some(&gm), Some(-0.5)) - (0.1 + 0.5)).abs() < 1e-15);
        assert!((c.log_g(3, Some(&gm), Some(0.25)) - (0.3 + 0.5)).abs() < 1e-15);
        assert!((c.log_g(0, None, Some(2.0)) - 1.0).abs() < 1e-15);
    }
}
