//! The paper's two techniques (§4) for turning pairwise estimates into a map:
//!
//! - **centre**: every selected spaxel against the reference spaxel, `v_i = dv(ref → i)`;
//! - **anchors**: nine anchors (the reference, and pairs along the major axis, minor axis
//!   and both diagonals); each spaxel belongs to its nearest anchor's patch and
//!   `v_i = dv(ref → anchor) + dv(anchor → i)`, variances added (vector addition).
//!
//! [`map::run_map`] runs the whole local stage on a cube: selection, the redshift for the
//! line mask, the reference, anchor placement, one smoothing per spaxel and every pair
//! estimate, in parallel.

pub mod anchors;
pub mod geometry;
pub mod graph;
pub mod kinematics;
pub mod map;
pub mod network;
pub mod noise;
pub mod population;
pub mod reference;

pub use anchors::{Anchor, AnchorConfig};
pub use map::{run_map, LocalMap, MapConfig, PairKind, PairRecord, SpaxelResult};

/// Which technique builds the map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Technique {
    /// Every spaxel against the reference spaxel.
    Center,
    /// Anchors and patches, with vector addition (the default).
    #[default]
    Anchors,
}

impl std::str::FromStr for Technique {
    type Err = crate::Error;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "center" | "centre" => Ok(Technique::Center),
            "anchors" | "anchor" => Ok(Technique::Anchors),
            _ => Err(crate::Error::config(format!(
                "unknown technique '{s}': expected 'center' or 'anchors'"
            ))),
        }
    }
}

impl std::fmt::Display for Technique {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Technique::Center => "center",
            Technique::Anchors => "anchors",
        })
    }
}

/// Vector addition of two velocity differences with independent errors:
/// `(dv1 + dv2, sqrt(σ1² + σ2²))`, km/s.
pub fn vector_add(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (a.0 + b.0, a.1.hypot(b.1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_addition_adds_differences_and_variances() {
        let (v, s) = vector_add((120.0, 3.0), (-45.5, 4.0));
        assert!((v - 74.5).abs() < 1e-12);
        assert!((s - 5.0).abs() < 1e-12);
    }
}
