//! The rotation-curve summary of one galaxy: the projected rotation speed at 1 and 2
//! effective radii, with errors, and the folded major-axis curve.
//!
//! Coordinates are taken from the reference spaxel (the velocities' zero, the kinematic
//! centre of the maps): `u` along the major axis (position angle `pa`, north = +y, east = −x,
//! as [`crate::technique::geometry::pa_direction`]) and `w` across it. At radius `R` the
//! speed is half the difference of the mean velocities of the spaxels within
//! [`BAND_SPAXELS`] of the major axis and of `u = +R` and of `u = −R`:
//! `V(R) = (v̄(+R) − v̄(−R)) / 2`, line of sight (not corrected for inclination). Its sign is
//! chosen so that the folded curve is positive on average (a PA is defined modulo 180°).
//! With posterior draws `V(R)` is computed per draw and summarised by its mean and sd, which
//! keeps the correlations between spaxels; with a local map the spaxel errors are taken as
//! independent.
//!
//! The effective radius is the manifest's `re` when given, else the half-light radius of
//! the white-light image within the footprint, in ellipses of the white-light axis ratio
//! about the reference (the footprint truncates the light, so this is a lower bound on
//! the galaxy's R_e when the bundle does not reach about 2.5 R_e).

use crate::technique::geometry::pa_direction;

/// Half-width of the strip around the major axis, and of the radial window, spaxels.
pub const BAND_SPAXELS: f64 = 1.0;

/// Velocities at the spaxels of one galaxy.
#[derive(Debug, Clone, Copy)]
pub enum Velocities<'a> {
    /// Posterior draws: `values[row * n + j]` is the velocity of spaxel `j` (km/s) in draw `row`.
    Draws { values: &'a [f64], n: usize },
    /// Independent Gaussian values: mean and 1σ, km/s.
    Gaussian { mean: &'a [f64], sd: &'a [f64] },
}

/// `V(R)` and its error, km/s, before the sign convention; `None` when either side of the
/// major axis has no spaxel at `R`.
fn speed_at(
    pos: &[(f64, f64)],
    u: &[f64],
    w: &[f64],
    vel: Velocities,
    r: f64,
) -> Option<(f64, f64)> {
    // A spaxel exactly on the band's edge is in (rounding of the rotation must not decide).
    const BAND: f64 = BAND_SPAXELS;
    const EPS: f64 = 1e-9;
    let side = |s: f64| -> Vec<usize> {
        (0..pos.len())
            .filter(|&j| w[j].abs() <= BAND + EPS && (u[j] - s * r).abs() <= BAND + EPS)
            .collect()
    };
    let (plus, minus) = (side(1.0), side(-1.0));
    if plus.is_empty() || minus.is_empty() {
        return None;
    }
    match vel {
        Velocities::Draws { values, n } => {
            let rows = values.len() / n.max(1);
            if rows == 0 {
                return None;
            }
            let mean_of = |row: &[f64], set: &[usize]| {
                set.iter().map(|&j| row[j]).sum::<f64>() / set.len() as f64
            };
            let v: Vec<f64> = values
                .chunks_exact(n)
                .map(|row| 0.5 * (mean_of(row, &plus) - mean_of(row, &minus)))
                .collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let var = if v.len() > 1 {
                v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64
            } else {
                f64::NAN
            };
            Some((m, var.sqrt()))
        }
        Velocities::Gaussian { mean, sd } => {
            let m = |set: &[usize]| set.iter().map(|&j| mean[j]).sum::<f64>() / set.len() as f64;
            let v = |set: &[usize]| {
                set.iter().map(|&j| sd[j] * sd[j]).sum::<f64>() / (set.len() * set.len()) as f64
            };
            Some((
                0.5 * (m(&plus) - m(&minus)),
                0.5 * (v(&plus) + v(&minus)).sqrt(),
            ))
        }
    }
}

/// The summary: `(V(1 R_e), err, V(2 R_e), err, folded curve r, folded curve V)`, km/s
/// and spaxels. `positions` are the spaxels' `(x, y)`, `centre` the reference's.
pub fn summarise(
    positions: &[(f64, f64)],
    centre: (f64, f64),
    pa_deg: f64,
    re_spaxels: f64,
    vel: Velocities,
) -> (f64, f64, f64, f64, Vec<f64>, Vec<f64>) {
    let (dx, dy) = pa_direction(pa_deg);
    let u: Vec<f64> = positions
        .iter()
        .map(|&(x, y)| (x - centre.0) * dx + (y - centre.1) * dy)
        .collect();
    let w: Vec<f64> = positions
        .iter()
        .map(|&(x, y)| -(x - centre.0) * dy + (y - centre.1) * dx)
        .collect();
    // The folded curve from the central values (draw means, or the Gaussian means).
    let centre_vals: Vec<f64>;
    let means = match vel {
        Velocities::Draws { values, n } => {
            let rows = (values.len() / n.max(1)).max(1);
            let mut m = vec![0.0; n];
            for row in values.chunks_exact(n) {
                for (a, b) in m.iter_mut().zip(row) {
                    *a += b / rows as f64;
                }
            }
            centre_vals = m;
            &centre_vals
        }
        Velocities::Gaussian { mean, .. } => mean,
    };
    let zero = vec![0.0; means.len()];
    let central = Velocities::Gaussian {
        mean: means,
        sd: &zero,
    };
    let r_max = u.iter().fold(0.0f64, |a, b| a.max(b.abs())).floor() as usize;
    let (mut cr, mut cv) = (Vec::new(), Vec::new());
    for r in 1..=r_max {
        if let Some((v, _)) = speed_at(positions, &u, &w, central, r as f64) {
            cr.push(r as f64);
            cv.push(v);
        }
    }
    let sign = if cv.iter().sum::<f64>() < 0.0 {
        -1.0
    } else {
        1.0
    };
    for v in &mut cv {
        *v *= sign;
    }
    let at = |k: f64| match speed_at(positions, &u, &w, vel, k * re_spaxels) {
        Some((v, e)) => (sign * v, e),
        None => (f64::NAN, f64::NAN),
    };
    let (v1, e1) = at(1.0);
    let (v2, e2) = at(2.0);
    (v1, e1, v2, e2, cr, cv)
}

/// Half-light radius, spaxels, of `(x, y, flux)` samples in ellipses of axis ratio `q` and
/// position angle `pa_deg` about `centre`; `None` without positive flux.
pub fn half_light_radius(
    samples: &[(f64, f64, f64)],
    centre: (f64, f64),
    pa_deg: f64,
    q: f64,
) -> Option<f64> {
    let (dx, dy) = pa_direction(pa_deg);
    let q = if q.is_finite() && q > 0.0 {
        q.min(1.0)
    } else {
        1.0
    };
    let mut r: Vec<(f64, f64)> = samples
        .iter()
        .filter(|s| s.2.is_finite() && s.2 > 0.0)
        .map(|&(x, y, f)| {
            let (a, b) = (x - centre.0, y - centre.1);
            let u = a * dx + b * dy;
            let w = -a * dy + b * dx;
            ((u * u + (w / q) * (w / q)).sqrt(), f)
        })
        .collect();
    let total: f64 = r.iter().map(|p| p.1).sum();
    if r.is_empty() || total <= 0.0 {
        return None;
    }
    r.sort_by(|a, b| a.0.total_cmp(&b.0));
    // The light within a spaxel's radius counts half of that spaxel (midpoint rule), so the
    // grid's discreteness does not bias R_e low; interpolate linearly between spaxels.
    let half = 0.5 * total;
    let (mut cum, mut prev_r, mut prev_mid) = (0.0, 0.0, 0.0);
    for (ri, f) in r {
        let mid = cum + 0.5 * f;
        if mid >= half {
            let t = if mid > prev_mid {
                (half - prev_mid) / (mid - prev_mid)
            } else {
                1.0
            };
            return Some(prev_r + t * (ri - prev_r));
        }
        cum += f;
        prev_r = ri;
        prev_mid = mid;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: i32) -> Vec<(f64, f64)> {
        let mut p = Vec::new();
        for y in -n..=n {
            for x in -n..=n {
                p.push((x as f64, y as f64));
            }
        }
        p
    }

    #[test]
    fn solid_body_rotation_is_recovered_and_draw_offsets_cancel() {
        // v = A u along PA 0 (north = +y): u = y. Receding side at +y; V(R) = A R.
        let pos = grid(12);
        let a = -3.0; // the +PA side approaches: the sign convention makes V positive
        let v: Vec<f64> = pos.iter().map(|p| a * p.1).collect();
        let rows = 5;
        let mut draws = Vec::new();
        for k in 0..rows {
            // a per-draw common offset (the gauge) must cancel in V
            draws.extend(v.iter().map(|x| x + 10.0 * k as f64));
        }
        let (v1, e1, v2, e2, cr, cv) = summarise(
            &pos,
            (0.0, 0.0),
            0.0,
            4.0,
            Velocities::Draws {
                values: &draws,
                n: pos.len(),
            },
        );
        assert!((v1 - 12.0).abs() < 1e-9, "{v1}");
        assert!((v2 - 24.0).abs() < 1e-9, "{v2}");
        assert!(e1.abs() < 1e-9 && e2.abs() < 1e-9);
        assert_eq!(cr.len(), 12);
        assert!((cv[4] - 15.0).abs() < 1e-9);
        // beyond the grid: NaN
        let (v1, ..) = summarise(
            &pos,
            (0.0, 0.0),
            0.0,
            20.0,
            Velocities::Draws {
                values: &draws,
                n: pos.len(),
            },
        );
        assert!(v1.is_nan());
    }

    #[test]
    fn gaussian_errors_add_in_quadrature() {
        // PA 90 (east = -x): u = -x.
        let pos = grid(6);
        let mean: Vec<f64> = pos.iter().map(|p| 2.0 * -p.0).collect();
        let sd = vec![4.0; pos.len()];
        let (v1, e1, ..) = summarise(
            &pos,
            (0.0, 0.0),
            90.0,
            3.0,
            Velocities::Gaussian {
                mean: &mean,
                sd: &sd,
            },
        );
        assert!((v1 - 6.0).abs() < 1e-9);
        // each side: |w| <= 1 and |u -+ 3| <= 1: 3 x 3 = 9 spaxels; sd = 0.5 sqrt(2 * 16 / 9)
        assert!(
            (e1 - 0.5 * (2.0 * 16.0 / 9.0f64).sqrt()).abs() < 1e-12,
            "{e1}"
        );
    }

    #[test]
    fn half_light_radius_of_an_exponential_disc() {
        // Face-on exponential of scale h: R_e = 1.6783 h (half the light of an infinite disc).
        let h = 4.0;
        let s: Vec<(f64, f64, f64)> = grid(80)
            .into_iter()
            .map(|(x, y)| (x, y, (-(x * x + y * y).sqrt() / h).exp()))
            .collect();
        let re = half_light_radius(&s, (0.0, 0.0), 0.0, 1.0).unwrap();
        assert!((re / h - 1.6783).abs() < 0.02, "{}", re / h);
        // Inclined (q = 0.5, major axis along PA 0 = +y): the same R_e along the major axis
        // (a longer scale, as the minor axis samples the disc at 2 spaxels per unit).
        let h = 8.0;
        let s: Vec<(f64, f64, f64)> = grid(100)
            .into_iter()
            .map(|(x, y)| (x, y, (-(y * y + (x / 0.5).powi(2)).sqrt() / h).exp()))
            .collect();
        let re = half_light_radius(&s, (0.0, 0.0), 0.0, 0.5).unwrap();
        assert!((re / h - 1.6783).abs() < 0.05, "{}", re / h);
        assert!(half_light_radius(&[(0.0, 0.0, 0.0)], (0.0, 0.0), 0.0, 1.0).is_none());
    }
}
