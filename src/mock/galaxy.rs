//! Galaxy geometry: the footprint (a major-axis line or a MaNGA-size hexagon), the thin
//! inclined disc, and what each spaxel sees of them.

use super::config::{Disc, Layout, MockConfig};

/// What the model says about one spaxel.
#[derive(Debug, Clone, PartialEq)]
pub struct SpaxelGeometry {
    /// Zero-based x (NAXIS1).
    pub x: usize,
    /// Zero-based y (NAXIS2).
    pub y: usize,
    /// Inside the footprint (outside: no data at all).
    pub inside: bool,
    /// Covered by a dead fibre (inside, but every pixel is DONOTUSE).
    pub dead: bool,
    /// Signed distance along the +major axis, spaxels (sky plane).
    pub major_spaxels: f64,
    /// Deprojected (in-plane) radius R, spaxels.
    pub radius_spaxels: f64,
    /// cos of the in-plane azimuth from the +major axis (1 on the +major axis; 0 at R = 0).
    pub cos_phi: f64,
    /// Line-of-sight velocity, km/s, V(R) cos(phi) (relative to the centre, where it is 0).
    pub v_kms: f64,
    /// Target S/N.
    pub snr_target: f64,
    /// Continuum level, 1e-17 erg/s/cm^2/A/spaxel.
    pub flux_level: f64,
    /// Fraction of the outer template in the spectrum.
    pub outer_fraction: f64,
}

/// True when the offset `(dx, dy)` (spaxels) lies in the regular hexagon of centre-to-vertex
/// radius `radius` with one vertex at `orient_deg` counter-clockwise from +x.
pub fn in_hexagon(dx: f64, dy: f64, radius: f64, orient_deg: f64) -> bool {
    let apothem = radius * 3f64.sqrt() / 2.0;
    (0..3).all(|k| {
        let t = (orient_deg + 30.0 + 60.0 * k as f64).to_radians();
        (dx * t.cos() + dy * t.sin()).abs() <= apothem + 1e-9
    })
}

/// Sky offset `(dx, dy)` (spaxels) to disc-plane coordinates: returns (signed distance along
/// the +major axis on the sky, deprojected radius R, cos phi).
pub fn deproject(dx: f64, dy: f64, disc: &Disc) -> (f64, f64, f64) {
    let pa = disc.pa_deg.to_radians();
    // +major axis: from +y (north) towards -x (east).
    let (ux, uy) = (-pa.sin(), pa.cos());
    let (wx, wy) = (pa.cos(), pa.sin());
    let a = dx * ux + dy * uy;
    let b = (dx * wx + dy * wy) / disc.inclination_deg.to_radians().cos();
    let r = a.hypot(b);
    let cos_phi = if r > 0.0 { a / r } else { 0.0 };
    (a, r, cos_phi)
}

/// Grid size `(nx, ny)` and reference spaxel `(x, y)` of a layout.
pub fn grid(layout: &Layout) -> ((usize, usize), (usize, usize)) {
    match layout {
        Layout::MajorAxis { r_min, r_max } => {
            (((r_max - r_min + 1) as usize, 1), ((-r_min) as usize, 0))
        }
        Layout::Hexagon {
            nx,
            ny,
            centre_x,
            centre_y,
            ..
        } => ((*nx, *ny), (*centre_x, *centre_y)),
    }
}

/// The geometry of every spaxel of the mock, in flat index order `y * nx + x`.
pub fn spaxel_geometry(cfg: &MockConfig) -> Vec<SpaxelGeometry> {
    let ((nx, ny), (cx, cy)) = grid(&cfg.layout);
    let mut out = Vec::with_capacity(nx * ny);
    for y in 0..ny {
        for x in 0..nx {
            let (dx, dy) = (x as f64 - cx as f64, y as f64 - cy as f64);
            let (inside, major, radius, cos_phi) = match &cfg.layout {
                Layout::MajorAxis { .. } => {
                    (true, dx, dx.abs(), dx.signum() * (dx != 0.0) as i32 as f64)
                }
                Layout::Hexagon {
                    hex_radius_spaxels,
                    hex_orient_deg,
                    ..
                } => {
                    let disc = cfg
                        .disc
                        .as_ref()
                        .expect("validated: hexagon layout has a disc");
                    let (a, r, c) = deproject(dx, dy, disc);
                    (
                        in_hexagon(dx, dy, *hex_radius_spaxels, *hex_orient_deg),
                        a,
                        r,
                        c,
                    )
                }
            };
            let dead = inside
                && cfg.defects.dead_fibre_radius_spaxels > 0.0
                && cfg.defects.dead_fibres.iter().any(|[fx, fy]| {
                    (dx - fx).hypot(dy - fy) <= cfg.defects.dead_fibre_radius_spaxels
                });
            // V is odd in the signed radius, so V(R) cos(phi) on the -major axis is V(-R).
            let v_kms = cfg.rotation.v_kms(radius) * cos_phi;
            out.push(SpaxelGeometry {
                x,
                y,
                inside,
                dead,
                major_spaxels: major,
                radius_spaxels: radius,
                cos_phi,
                v_kms,
                snr_target: cfg.snr.snr(radius),
                flux_level: cfg.flux.level(radius),
                outer_fraction: cfg.population.outer_fraction(radius),
            });
        }
    }
    out
}
