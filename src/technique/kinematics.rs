//! The kinematic position angle and centre of a velocity field, fitted by point-symmetry (the
//! idea of Krajnović et al. 2006, MNRAS 366, 787, appendix C): a rotating disc's field is
//! symmetric about its major axis and antisymmetric about its minor axis, so for the right
//! PA and centre the field equals its own symmetrised version
//!
//! ```text
//! v_sym(p, q) = [v(p, q) + v(p, −q) − v(−p, q) − v(−p, −q)] / 4,
//! ```
//!
//! with (p, q) the coordinates along the trial major and minor axes from the trial centre and
//! v measured from the systemic velocity at that centre (the median of `[v(p, q) + v(−p, −q)]/2`:
//! a map is relative to its reference spaxel, which need not be at rest).
//! The fit minimises `χ²(PA, centre) = Σ_i (v_i − v_sym,i)²` over the measured spaxels, with the
//! mirrored values interpolated (bilinearly, on the grid of the measured field) and residuals
//! clipped at 3 × the current fit's rms residual (a few wrong velocities must not turn the axis). The PA is
//! scanned in 1° steps over [0°, 180°) and refined by a parabola through the best three; the
//! centre on a grid of step `centre_step` within `max_centre_offset` of the starting point (both
//! in the field's grid units). Its sense (which
//! side recedes) follows from the sign of Σ v·p.
//!
//! The amplitude of the symmetrised field against the residual scatter says whether there is
//! rotation at all ([`KinematicFit::rotation_snr`]): a slow rotator's field has no meaningful PA.

use super::geometry::pa_direction;

/// A velocity field sampled on spaxel positions.
#[derive(Debug, Clone)]
pub struct Field {
    /// Grid size.
    pub nx: usize,
    pub ny: usize,
    /// Velocity per spaxel, km/s, row-major `y * nx + x`; NaN where not measured.
    pub v_kms: Vec<f64>,
}

impl Field {
    fn at(&self, x: i64, y: i64) -> f64 {
        if x < 0 || y < 0 || x >= self.nx as i64 || y >= self.ny as i64 {
            f64::NAN
        } else {
            self.v_kms[y as usize * self.nx + x as usize]
        }
    }

    /// Bilinear interpolation at (x, y); the nearest measured corner when a corner is missing;
    /// NaN when none is measured.
    fn interp(&self, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor() as i64, y.floor() as i64);
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let c = [
            (self.at(x0, y0), (1.0 - fx) * (1.0 - fy)),
            (self.at(x0 + 1, y0), fx * (1.0 - fy)),
            (self.at(x0, y0 + 1), (1.0 - fx) * fy),
            (self.at(x0 + 1, y0 + 1), fx * fy),
        ];
        if c.iter().all(|(v, _)| v.is_finite()) {
            return c.iter().map(|(v, w)| v * w).sum();
        }
        c.iter()
            .filter(|(v, _)| v.is_finite())
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(v, _)| *v)
            .unwrap_or(f64::NAN)
    }
}

/// The fitted kinematic geometry.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct KinematicFit {
    /// Position angle of the receding half of the major axis, degrees east of north, [0, 360).
    pub pa_deg: f64,
    /// Kinematic centre, spaxels (grid coordinates).
    pub x0: f64,
    pub y0: f64,
    /// rms of the symmetrised field over the rms of the residual v − v_sym: ≫ 1 for a
    /// rotating disc, ≲ 1 when there is no coherent rotation.
    pub rotation_snr: f64,
    /// Spaxels used.
    pub n: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// χ² (clipped) and the symmetrised values for PA `pa_deg` and centre (x0, y0).
fn chi2(
    f: &Field,
    pts: &[(f64, f64, f64)],
    pa_deg: f64,
    x0: f64,
    y0: f64,
    clip: f64,
) -> (f64, f64, usize) {
    let (ux, uy) = pa_direction(pa_deg);
    let (vx, vy) = (-uy, ux);
    let pq = |x: f64, y: f64| {
        let (dx, dy) = (x - x0, y - y0);
        (dx * ux + dy * uy, dx * vx + dy * vy)
    };
    let at = |p: f64, q: f64| f.interp(x0 + p * ux + q * vx, y0 + p * uy + q * vy);
    // The systemic velocity at this centre: point-symmetric pairs average to it.
    let vsys = median(
        pts.iter()
            .filter_map(|&(x, y, v)| {
                let (p, q) = pq(x, y);
                let m = at(-p, -q);
                m.is_finite().then(|| 0.5 * (v + m))
            })
            .collect(),
    );
    let vsys = if vsys.is_finite() { vsys } else { 0.0 };
    let (mut s, mut ssym, mut n) = (0.0, 0.0, 0usize);
    for &(x, y, v) in pts {
        let (p, q) = pq(x, y);
        let v = v - vsys;
        let m = [at(p, -q) - vsys, vsys - at(-p, q), vsys - at(-p, -q)];
        let (mut sum, mut k) = (v, 1.0);
        for mv in m {
            if mv.is_finite() {
                sum += mv;
                k += 1.0;
            }
        }
        if k < 2.0 {
            continue;
        }
        let vs = sum / k;
        let r = (v - vs).min(clip).max(-clip);
        s += r * r;
        ssym += vs * vs;
        n += 1;
    }
    (s, ssym, n)
}

/// Fit the kinematic PA and centre of `field`, starting from centre (x0, y0) and searching the
/// centre within `max_centre_offset` spaxels. `None` with fewer than 20 measured spaxels.
pub fn fit_kinematic_pa(
    field: &Field,
    x0: f64,
    y0: f64,
    max_centre_offset: f64,
    centre_step: f64,
) -> Option<KinematicFit> {
    let pts: Vec<(f64, f64, f64)> = (0..field.ny)
        .flat_map(|y| (0..field.nx).map(move |x| (x, y)))
        .filter_map(|(x, y)| {
            let v = field.v_kms[y * field.nx + x];
            v.is_finite().then_some((x as f64, y as f64, v))
        })
        .collect();
    if pts.len() < 20 {
        return None;
    }
    // Clipping scale: first 3 × the field's own spread (no PA known yet), then 3 × the rms
    // residual of the current fit.
    let vmed = median(pts.iter().map(|p| p.2).collect());
    let spread = 1.4826 * median(pts.iter().map(|p| (p.2 - vmed).abs()).collect());
    let mut clip = 3.0 * spread.max(1.0);
    let scan = |clip: f64, cx: f64, cy: f64| -> (f64, f64) {
        let mut best = (f64::INFINITY, 0.0);
        let vals: Vec<f64> = (0..180)
            .map(|k| chi2(field, &pts, k as f64, cx, cy, clip).0)
            .collect();
        for (k, &c) in vals.iter().enumerate() {
            if c < best.0 {
                best = (c, k as f64);
            }
        }
        // Parabola through the best and its neighbours (circular in 180°).
        let k = best.1 as usize;
        let (a, b, c) = (vals[(k + 179) % 180], vals[k], vals[(k + 1) % 180]);
        let den = a - 2.0 * b + c;
        let off = if den > 0.0 { 0.5 * (a - c) / den } else { 0.0 };
        (best.0, (best.1 + off.clamp(-0.5, 0.5)).rem_euclid(180.0))
    };
    let (_, mut pa) = scan(clip, x0, y0);
    let (mut cx, mut cy) = (x0, y0);
    for _ in 0..2 {
        let (s, _, n) = chi2(field, &pts, pa, cx, cy, f64::INFINITY);
        let rms = (s / n.max(1) as f64).sqrt();
        clip = 3.0 * rms.max(1.0);
        // Centre on a grid of `centre_step` at this PA.
        let steps = (max_centre_offset / centre_step).round() as i64;
        let mut best = (f64::INFINITY, cx, cy);
        for i in -steps..=steps {
            for j in -steps..=steps {
                let (tx, ty) = (x0 + centre_step * i as f64, y0 + centre_step * j as f64);
                let c = chi2(field, &pts, pa, tx, ty, clip).0;
                if c < best.0 {
                    best = (c, tx, ty);
                }
            }
        }
        cx = best.1;
        cy = best.2;
        pa = scan(clip, cx, cy).1;
    }
    let (s, ssym, n) = chi2(field, &pts, pa, cx, cy, clip);
    // Sense: the receding side has v·p > 0.
    let (ux, uy) = pa_direction(pa);
    let sense: f64 = pts
        .iter()
        .map(|&(x, y, v)| (v - vmed) * ((x - cx) * ux + (y - cy) * uy))
        .sum();
    let pa = if sense >= 0.0 { pa } else { pa + 180.0 };
    Some(KinematicFit {
        pa_deg: pa.rem_euclid(360.0),
        x0: cx,
        y0: cy,
        rotation_snr: (ssym / s.max(1e-12)).sqrt(),
        n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A thin disc with rotation curve V tanh(R / 5) at PA, centre (cx, cy), inclination 50°.
    fn disc(pa: f64, cx: f64, cy: f64, noise: f64) -> Field {
        let (nx, ny) = (41, 41);
        let (ux, uy) = pa_direction(pa);
        let cosi = 50f64.to_radians().cos();
        let mut v = vec![f64::NAN; nx * ny];
        let mut k = 0u64;
        for y in 0..ny {
            for x in 0..nx {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                if dx.hypot(dy) > 18.0 {
                    continue;
                }
                let (p, q) = (dx * ux + dy * uy, (-dx * uy + dy * ux) / cosi);
                let r = p.hypot(q);
                let cosphi = if r > 0.0 { p / r } else { 0.0 };
                // Deterministic pseudo-noise.
                k = k
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let e = (2.0 * (k >> 33) as f64 / (1u64 << 31) as f64 - 1.0) * noise;
                // A systemic offset: the map is relative to a reference spaxel, not the centre.
                v[y * nx + x] = 12.0 + 150.0 * (r / 5.0).tanh() * cosphi + e;
            }
        }
        Field { nx, ny, v_kms: v }
    }

    #[test]
    fn recovers_pa_and_an_off_grid_centre() {
        for &pa in &[20.0, 75.0, 140.0, 250.0, 330.0] {
            let f = disc(pa, 20.4, 19.7, 10.0);
            let k = fit_kinematic_pa(&f, 20.0, 20.0, 2.0, 0.25).unwrap();
            let d = (k.pa_deg - pa).rem_euclid(360.0);
            assert!(d.min(360.0 - d) < 2.0, "pa {pa}: got {:.2}", k.pa_deg);
            assert!(
                (k.x0 - 20.4).abs() <= 0.3 && (k.y0 - 19.7).abs() <= 0.3,
                "centre {} {}",
                k.x0,
                k.y0
            );
            assert!(k.rotation_snr > 5.0, "rotation S/N {}", k.rotation_snr);
        }
    }

    /// Noise alone has no rotation: its rotation S/N is low.
    #[test]
    fn pure_noise_has_no_rotation() {
        let mut f = disc(30.0, 20.0, 20.0, 40.0);
        let g = disc(30.0, 20.0, 20.0, 0.0);
        for (a, b) in f.v_kms.iter_mut().zip(&g.v_kms) {
            *a -= b; // noise only
        }
        let k = fit_kinematic_pa(&f, 20.0, 20.0, 1.0, 0.25).unwrap();
        assert!(k.rotation_snr < 1.5, "rotation S/N {}", k.rotation_snr);
    }
}
