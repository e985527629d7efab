//! The paper's anchor technique (§4): nine anchor spaxels — the reference (centre) and
//! pairs along the major axis, the minor axis and the two diagonals (major ± 45°) — and
//! the patch of spaxels that belongs to each (nearest anchor on the grid).

use super::geometry::{pa_direction, Direction};
use crate::cube::correlation::SpatialCorrelation;

/// How anchors are placed.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct AnchorConfig {
    /// Position angle of the major axis, degrees east of north (north = +y, east = −x).
    /// Default: measured (see `kinematic_pa`).
    pub pa_deg: Option<f64>,
    /// Measure the PA from the kinematics too (not in the paper): a first-pass velocity field
    /// (a coarse grid of spaxels against the reference, `technique::map::first_pass_stride`) is fitted by point symmetry
    /// ([`super::kinematics`]); the white-light PA is kept where it agrees within
    /// `pa_agree_deg` and the light is elongated (axis ratio < `round_axis_ratio`), the
    /// kinematic PA is used otherwise, unless the field shows no rotation (rotation S/N <
    /// `min_rotation_snr`), where the light's PA stays. `false` = the light's PA only (the
    /// paper). Default true.
    pub kinematic_pa: bool,
    /// See `kinematic_pa`. Default 20 degrees.
    pub pa_agree_deg: f64,
    /// See `kinematic_pa`. Default 0.85 (dimensionless b/a).
    pub round_axis_ratio: f64,
    /// See `kinematic_pa`. Default 3 (dimensionless).
    pub min_rotation_snr: f64,
    /// Anchor distances from the reference, spaxels, as `[major, minor, diagonal +45°,
    /// diagonal −45°]` (the same on both sides). Default: automatic (see below). For
    /// 7991-12701 the paper used `[16, 8, 7, 7]`.
    pub radii: Option<[f64; 4]>,
    /// Automatic placement: the largest radius, at most `max_radius_frac` of the footprint's
    /// extent along that ray and at least `min_radius`, whose spaxel has S/N ≥
    /// max(`min_snr`, `snr_frac` × S/N of the reference) and whose estimate against the
    /// reference is fit with at least `min_bins` bins passing and a bin scatter ≤
    /// `max_sigma_kms` ("the anchor spectra should have good S/N", paper §4); failing that, the
    /// farthest such spaxel whose estimate is fit at all. Default 0.5 (dimensionless).
    pub max_radius_frac: f64,
    /// See `max_radius_frac`. Default 0.5 (dimensionless): on 7991-12701 (S/N ≈ 44 at the
    /// centre, scale length 25 spaxels) it puts the major-axis anchors near the paper's ±16.
    pub snr_frac: f64,
    /// See `max_radius_frac`. Default 5 (DER_SNR).
    pub min_snr: f64,
    /// See `max_radius_frac`. Default 3 of the 4 bins: a population or dispersion different
    /// from the reference's often costs one bin (usually the reddest).
    pub min_bins: usize,
    /// See `max_radius_frac`. Default 25 km/s: the bin-to-bin scatter of a good S/N pair of
    /// different populations (a scatter of 10 km/s, the earlier default, kept every anchor of
    /// the realistic mocks within 2-4 spaxels of the reference, where the noise it shares with
    /// the reference fakes the agreement).
    pub max_sigma_kms: f64,
    /// Automatic anchors lie at least this far from the reference, spaxels (on a footprint
    /// too small for it, at least `max_radius_frac` of the ray's extent). A pair sharing its
    /// noise is pulled towards zero shift, so this is the distance at which the noise
    /// correlation falls to 0.03 ([`SpatialCorrelation::anchor_distance`], 2.65 L rounded).
    /// Default 5, from MaNGA's ρ(D) = exp(−(D/1.92)²/2) (Westfall et al. 2019, §6.2; 0.58 at
    /// 2 spaxels, 0.03 at 5); `velmap map` takes L from the cube's `RCORREL` table when it has
    /// one ([`Self::with_noise_correlation`]).
    pub min_radius: f64,
    /// Patches leave out spaxels closer than this to their anchor, spaxels: such a spaxel is
    /// measured against the nearest anchor (the reference included) at least this far away,
    /// for the same reason as `min_radius`: the distance at which the noise correlation falls
    /// to 0.11 ([`SpatialCorrelation::independent_distance`], 2.1 L rounded). 0 = the paper's
    /// nearest-anchor patches. Default 4 (MaNGA's ρ(4) = 0.11); `velmap map` takes L from the
    /// cube as for `min_radius`, unless `--min-pair-distance` is given.
    pub min_pair_distance: f64,
}

impl Default for AnchorConfig {
    fn default() -> Self {
        Self {
            pa_deg: None,
            kinematic_pa: true,
            pa_agree_deg: 20.0,
            round_axis_ratio: 0.85,
            min_rotation_snr: 3.0,
            radii: None,
            max_radius_frac: 0.5,
            snr_frac: 0.5,
            min_snr: 5.0,
            min_bins: 3,
            max_sigma_kms: 25.0,
            min_radius: SpatialCorrelation::westfall().anchor_distance(),
            min_pair_distance: SpatialCorrelation::westfall().independent_distance(),
        }
    }
}

impl AnchorConfig {
    /// These settings with `min_radius` and `min_pair_distance` at the distances the noise
    /// correlation `c` sets; with the Westfall default they are the defaults (5 and 4).
    pub fn with_noise_correlation(self, c: &SpatialCorrelation) -> Self {
        AnchorConfig {
            min_radius: c.anchor_distance(),
            min_pair_distance: c.independent_distance(),
            ..self
        }
    }
}

/// The eight rays on which anchors sit, by name, with their offset from the major axis in
/// degrees and which entry of [`AnchorConfig::radii`] they use.
pub const RAYS: [(&str, f64, usize); 8] = [
    ("major+", 0.0, 0),
    ("major-", 180.0, 0),
    ("minor+", 90.0, 1),
    ("minor-", 270.0, 1),
    ("diag+45+", 45.0, 2),
    ("diag+45-", 225.0, 2),
    ("diag-45+", -45.0, 3),
    ("diag-45-", 135.0, 3),
];

/// One anchor spaxel.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Anchor {
    /// "centre", or one of the [`RAYS`] names.
    pub name: String,
    /// Index of the anchor among the selected spaxels.
    pub node: usize,
    pub x: usize,
    pub y: usize,
    /// Distance from the reference, spaxels.
    pub radius: f64,
}

/// The direction of a ray at `offset_deg` from the major axis of position angle `pa_deg`.
pub fn ray_direction(pa_deg: f64, offset_deg: f64) -> Direction {
    pa_direction(pa_deg + offset_deg)
}

/// Selected spaxels that lie on a ray from `(x0, y0)` along `dir`, as `(radius, node)`,
/// one per whole-spaxel step, sorted by radius: the spaxel nearest to each point
/// `r · dir` (r = 1, 2, ...) if it is within half a spaxel of it. `lookup(x, y)` gives the
/// node at a grid position, if selected. The walk stops at the first step off the grid.
pub fn ray_candidates(
    x0: usize,
    y0: usize,
    dir: Direction,
    nx: usize,
    ny: usize,
    lookup: &dyn Fn(usize, usize) -> Option<usize>,
) -> Vec<(f64, usize)> {
    let mut out: Vec<(f64, usize)> = Vec::new();
    for step in 1.. {
        let r = step as f64;
        let (px, py) = (x0 as f64 + r * dir.0, y0 as f64 + r * dir.1);
        let (ix, iy) = (px.round(), py.round());
        if ix < 0.0 || iy < 0.0 || ix >= nx as f64 || iy >= ny as f64 {
            break;
        }
        if (ix - px).hypot(iy - py) > 0.5 + 1e-9 {
            continue;
        }
        if let Some(node) = lookup(ix as usize, iy as usize) {
            if out.last().map(|l| l.1) != Some(node) {
                let rr = (ix - x0 as f64).hypot(iy - y0 as f64);
                out.push((rr, node));
            }
        }
    }
    out
}

/// Patch of every node: the index (into `anchors`) of the nearest anchor on the grid at
/// least `min_distance` spaxels away (an anchor's own spaxel is always its own patch); with
/// no anchor that far, the nearest. Ties go to the earlier anchor (the centre first).
pub fn assign_patches(
    positions: &[(usize, usize)],
    anchors: &[Anchor],
    min_distance: f64,
) -> Vec<usize> {
    positions
        .iter()
        .map(|&(x, y)| {
            let mut best = (f64::INFINITY, 0usize);
            let mut far = (f64::INFINITY, usize::MAX);
            for (k, a) in anchors.iter().enumerate() {
                let d = (x as f64 - a.x as f64).hypot(y as f64 - a.y as f64);
                if d == 0.0 {
                    return k;
                }
                if d < best.0 - 1e-12 {
                    best = (d, k);
                }
                if d >= min_distance - 1e-9 && d < far.0 - 1e-12 {
                    far = (d, k);
                }
            }
            if far.1 != usize::MAX {
                far.1
            } else {
                best.1
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_along_north_visits_each_spaxel_once_in_order() {
        let lookup = |x: usize, y: usize| {
            if x < 10 && y < 10 {
                Some(y * 10 + x)
            } else {
                None
            }
        };
        let c = ray_candidates(5, 2, pa_direction(0.0), 10, 10, &lookup);
        let ys: Vec<usize> = c.iter().map(|&(_, n)| n / 10).collect();
        assert_eq!(ys, vec![3, 4, 5, 6, 7, 8, 9]);
        assert!(c.iter().all(|&(_, n)| n % 10 == 5));
        assert_eq!(c[0].0, 1.0);
    }

    #[test]
    fn patches_go_to_the_nearest_anchor() {
        let a = |name: &str, x, y| Anchor {
            name: name.into(),
            node: 0,
            x,
            y,
            radius: 0.0,
        };
        let anchors = vec![a("centre", 10, 10), a("major+", 10, 20), a("major-", 10, 0)];
        let p = assign_patches(
            &[(10, 10), (10, 14), (10, 16), (11, 3), (10, 15)],
            &anchors,
            0.0,
        );
        assert_eq!(p, vec![0, 0, 1, 2, 0]);
        // With a minimum distance of 5, (10, 14) is 4 from the centre and 6 from major+: it
        // goes to major+; (10, 16) is 4 from major+: the centre; the anchors keep their own.
        let p = assign_patches(&[(10, 10), (10, 14), (10, 16), (10, 20)], &anchors, 5.0);
        assert_eq!(p, vec![0, 1, 0, 1]);
    }
}

/// A slice through `(x0, y0)` along the ray at `offset_deg` from the major axis and its
/// opposite: `(signed radius, node)` from the far negative side to the far positive side,
/// the reference itself (`centre_node`) at radius 0. Used for rotation-curve slices
/// (the paper's Fig. rcs: the major axis and both diagonals).
#[allow(clippy::too_many_arguments)]
pub fn slice(
    x0: usize,
    y0: usize,
    centre_node: usize,
    pa_deg: f64,
    offset_deg: f64,
    nx: usize,
    ny: usize,
    lookup: &dyn Fn(usize, usize) -> Option<usize>,
) -> Vec<(f64, usize)> {
    let plus = ray_candidates(x0, y0, ray_direction(pa_deg, offset_deg), nx, ny, lookup);
    let minus = ray_candidates(
        x0,
        y0,
        ray_direction(pa_deg, offset_deg + 180.0),
        nx,
        ny,
        lookup,
    );
    let mut out: Vec<(f64, usize)> = minus.into_iter().rev().map(|(r, n)| (-r, n)).collect();
    out.push((0.0, centre_node));
    out.extend(plus);
    out
}

/// The rotation-curve slices of the paper's Fig. rcs through the reference node: the major
/// axis and the diagonals at ±45°, each as `(title, [(signed radius, node)])`. `positions`
/// are the nodes' grid positions on an `nx × ny` grid.
pub fn major_and_diagonal_slices(
    positions: &[(usize, usize)],
    reference: usize,
    pa_deg: f64,
    nx: usize,
    ny: usize,
) -> Vec<(String, Vec<(f64, usize)>)> {
    let mut node_at = vec![usize::MAX; nx * ny];
    for (n, &(x, y)) in positions.iter().enumerate() {
        if x < nx && y < ny {
            node_at[y * nx + x] = n;
        }
    }
    let lookup = |x: usize, y: usize| {
        let n = node_at[y * nx + x];
        (n != usize::MAX).then_some(n)
    };
    let (x0, y0) = positions[reference];
    [
        ("major axis", 0.0),
        ("diagonal +45°", 45.0),
        ("diagonal −45°", -45.0),
    ]
    .iter()
    .map(|&(name, off)| {
        let s = slice(x0, y0, reference, pa_deg, off, nx, ny, &lookup);
        (format!("{name} (PA {pa_deg:.0}°{off:+.0}°)"), s)
    })
    .collect()
}
