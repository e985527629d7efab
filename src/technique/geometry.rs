//! On-sky geometry from the cube itself: the white-light image, its flux-weighted centre
//! and second moments, and the position angle of the major axis.
//!
//! Orientation convention: the cube is taken to have north along +y (FITS NAXIS2) and east
//! along −x, as MaNGA and MUSE cubes are delivered. A position angle (PA) is measured from
//! north through east, in degrees, as astronomers quote it; the major-axis direction on the
//! grid is then `(−sin PA, cos PA)`. A PA is defined modulo 180°.

/// A unit direction on the spaxel grid, `(dx, dy)`.
pub type Direction = (f64, f64);

/// The grid direction of position angle `pa_deg` (north = +y, east = −x).
pub fn pa_direction(pa_deg: f64) -> Direction {
    let t = pa_deg.to_radians();
    (-t.sin(), t.cos())
}

/// Flux-weighted moments of an image given as `(x, y, weight)` samples.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Moments {
    /// Weighted centre, spaxels.
    pub x0: f64,
    pub y0: f64,
    /// Position angle of the major axis, degrees east of north in `[0, 180)`.
    pub pa_deg: f64,
    /// Axis ratio b/a of the second-moment ellipse, in `(0, 1]`.
    pub axis_ratio: f64,
}

/// Centre, PA and axis ratio from flux-weighted second moments. Samples with a
/// non-positive or non-finite weight are ignored; `None` when nothing is left.
pub fn moments(samples: &[(f64, f64, f64)]) -> Option<Moments> {
    let good = || samples.iter().filter(|s| s.2.is_finite() && s.2 > 0.0);
    let w: f64 = good().map(|s| s.2).sum();
    if w <= 0.0 {
        return None;
    }
    let x0 = good().map(|s| s.0 * s.2).sum::<f64>() / w;
    let y0 = good().map(|s| s.1 * s.2).sum::<f64>() / w;
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for &(x, y, wi) in good() {
        let (dx, dy) = (x - x0, y - y0);
        sxx += wi * dx * dx;
        syy += wi * dy * dy;
        sxy += wi * dx * dy;
    }
    sxx /= w;
    syy /= w;
    sxy /= w;
    // Major-axis angle from +x, counter-clockwise.
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let tr = sxx + syy;
    let det = (sxx * syy - sxy * sxy).max(0.0);
    let disc = (tr * tr / 4.0 - det).max(0.0).sqrt();
    let (l1, l2) = (tr / 2.0 + disc, (tr / 2.0 - disc).max(0.0));
    let axis_ratio = if l1 > 0.0 { (l2 / l1).sqrt() } else { 1.0 };
    // Direction (cos θ, sin θ) = (−sin PA, cos PA)  ⇒  PA = θ − 90°.
    let pa = (theta.to_degrees() - 90.0).rem_euclid(180.0);
    Some(Moments {
        x0,
        y0,
        pa_deg: pa,
        axis_ratio,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An elliptical Gaussian blob with known orientation gives back its PA and axis ratio.
    #[test]
    fn moments_recover_pa_and_axis_ratio_of_an_elliptical_blob() {
        for &pa in &[0.0, 30.0, 90.0, 135.0, 170.0] {
            let (ux, uy) = pa_direction(pa);
            let (vx, vy) = (-uy, ux);
            let (a, b) = (8.0, 4.0);
            let mut s = Vec::new();
            for y in 0..74 {
                for x in 0..74 {
                    let (dx, dy) = (x as f64 - 36.0, y as f64 - 37.0);
                    let (p, q) = (dx * ux + dy * uy, dx * vx + dy * vy);
                    s.push((
                        x as f64,
                        y as f64,
                        (-0.5 * (p * p / (a * a) + q * q / (b * b))).exp(),
                    ));
                }
            }
            let m = moments(&s).unwrap();
            assert!(
                (m.x0 - 36.0).abs() < 1e-3 && (m.y0 - 37.0).abs() < 1e-3,
                "centre {} {}",
                m.x0,
                m.y0
            );
            let d = (m.pa_deg - pa).rem_euclid(180.0);
            assert!(d.min(180.0 - d) < 0.01, "pa {pa}: got {}", m.pa_deg);
            assert!((m.axis_ratio - 0.5).abs() < 1e-3, "q = {}", m.axis_ratio);
        }
    }

    #[test]
    fn pa_zero_points_north_and_ninety_points_east() {
        let (x, y) = pa_direction(0.0);
        assert!(x.abs() < 1e-12 && (y - 1.0).abs() < 1e-12);
        let (x, y) = pa_direction(90.0);
        assert!((x + 1.0).abs() < 1e-12 && y.abs() < 1e-12);
    }
}
