//! Galaxy geometry: the footprint (a major-axis line or a MaNGA-size hexagon), the thin
//! inclined disc, and what each spaxel sees of them.
//!
//! The galaxy's centre is the layout centre plus `disc.centre_offset_spaxels` (off the spaxel
//! grid when fractional). The velocity field is the disc's, `V(R) cos(phi)` in its deprojected
//! radius R; every other profile (S/N, surface brightness, populations, LOSVD, gas EW) uses the
//! *light radius*: R itself, or the elliptical radius of the `[light]` isophotes when given.

use super::config::{Disc, Layout, Light, MockConfig};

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
    /// Radius of the light profile, spaxels (R, or the `[light]` elliptical radius).
    pub light_radius_spaxels: f64,
    /// Weights of the population's templates ([`super::config::Population::template_names`]).
    pub weights: Vec<f64>,
    /// LOSVD dispersion, km/s (0 without `[losvd]`).
    pub sigma_kms: f64,
    /// Gauss-Hermite h3, h4 (0 without `[losvd]`).
    pub h3: f64,
    pub h4: f64,
    /// Halpha equivalent width of the gas, Å rest frame (0 without `[gas]`).
    pub gas_ew_aa: f64,
    /// Line-of-sight gas velocity relative to the galaxy centre, km/s (0 without `[gas]`).
    pub gas_v_kms: f64,
}

/// The elliptical radius of an offset `(dx, dy)` (spaxels) for isophotes of `light`.
pub fn light_radius(dx: f64, dy: f64, light: &Light) -> f64 {
    let pa = light.pa_deg.to_radians();
    let a = -dx * pa.sin() + dy * pa.cos();
    let b = dx * pa.cos() + dy * pa.sin();
    a.hypot(b / light.axis_ratio)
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
            let (gx, gy) = (x as f64 - cx as f64, y as f64 - cy as f64);
            let [ox, oy] = cfg
                .disc
                .as_ref()
                .map_or([0.0, 0.0], |d| d.centre_offset_spaxels);
            // Offsets from the galaxy centre (equal to (gx, gy) without an offset).
            let (dx, dy) = if ox == 0.0 && oy == 0.0 {
                (gx, gy)
            } else {
                (gx - ox, gy - oy)
            };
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
                        in_hexagon(gx, gy, *hex_radius_spaxels, *hex_orient_deg),
                        a,
                        r,
                        c,
                    )
                }
            };
            let dead = inside
                && cfg.defects.dead_fibre_radius_spaxels > 0.0
                && cfg.defects.dead_fibres.iter().any(|[fx, fy]| {
                    (gx - fx).hypot(gy - fy) <= cfg.defects.dead_fibre_radius_spaxels
                });
            // V is odd in the signed radius, so V(R) cos(phi) on the -major axis is V(-R).
            let v_kms = cfg.rotation.v_kms(radius) * cos_phi;
            let light_r = cfg
                .light
                .as_ref()
                .map_or(radius, |l| light_radius(dx, dy, l));
            let (sigma_kms, h3, h4) = cfg.losvd.as_ref().map_or((0.0, 0.0, 0.0), |l| {
                let s = l.sigma_kms(light_r);
                (s, l.h3_at(v_kms, s), l.h4)
            });
            let (gas_ew_aa, gas_v_kms) = cfg.gas.as_ref().map_or((0.0, 0.0), |g| {
                let vg = match &cfg.disc {
                    Some(d) if g.pa_offset_deg != 0.0 => {
                        let gd = Disc {
                            pa_deg: d.pa_deg + g.pa_offset_deg,
                            ..d.clone()
                        };
                        let (_, r, c) = deproject(dx, dy, &gd);
                        cfg.rotation.v_kms(r) * c
                    }
                    _ => v_kms,
                };
                (g.ha_ew_aa(light_r), g.velocity_scale * vg)
            });
            out.push(SpaxelGeometry {
                x,
                y,
                inside,
                dead,
                major_spaxels: major,
                radius_spaxels: radius,
                cos_phi,
                v_kms,
                snr_target: cfg.snr.snr(light_r),
                flux_level: cfg.flux.level(light_r),
                outer_fraction: cfg.population.outer_fraction(light_r),
                light_radius_spaxels: light_r,
                weights: cfg.population.weights_at(light_r),
                sigma_kms,
                h3,
                h4,
                gas_ew_aa,
                gas_v_kms,
            });
        }
    }
    out
}
