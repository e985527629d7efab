//! The mock-galaxy configuration ([`MockConfig`]), read from `models/mocks/*.toml`.
//!
//! Every field is documented, with its unit, in the bundled files `models/mocks/paper-1d.toml`
//! and `models/mocks/paper-2d.toml`; the doc comments here repeat the unit and meaning. The
//! realistic mocks (`models/mocks/realistic-*.toml`, docs/mocks.md) add optional sections, each
//! off when absent so that the paper mocks are unchanged: `[losvd]` ([`Losvd`]), population
//! `stops` ([`PopulationStop`]), `[noise_correlation]` ([`NoiseCorrelation`]), `[gas]` ([`Gas`]),
//! `[sky_residuals]` ([`SkyResiduals`]), `[light]` ([`Light`]), the disc's
//! `centre_offset_spaxels` and the rotation curve's `shape`.

pub use super::correlated::NoiseCorrelation;
pub use super::gas::Gas;
pub use super::losvd::Losvd;
pub use super::sky_residuals::SkyResiduals;
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// A mock galaxy: geometry, kinematics, S/N profile, populations and defects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MockConfig {
    /// Name of the mock (echoed in `mock.json` and the cube header).
    pub name: String,
    /// One line saying what the mock is.
    #[serde(default)]
    pub description: String,
    /// Redshift z of the galaxy centre (dimensionless).
    pub redshift: f64,
    pub wavelength: WavelengthGrid,
    pub rotation: RotationCurve,
    pub snr: SnrProfile,
    pub layout: Layout,
    /// Disc geometry; required by the `hexagon` layout, not used by `major-axis`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disc: Option<Disc>,
    pub population: Population,
    pub flux: FluxProfile,
    pub defects: Defects,
    pub sky: Sky,
    /// Gauss-Hermite LOSVD per spaxel; absent = no broadening beyond the templates' own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub losvd: Option<Losvd>,
    /// Spatial correlation of the noise; absent = independent spaxels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_correlation: Option<NoiseCorrelation>,
    /// Gas emission lines; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gas: Option<Gas>,
    /// Unflagged sky-line residuals; absent = none.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sky_residuals: Option<SkyResiduals>,
    /// Shape of the light (isophotes) independent of the disc; absent = the disc's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub light: Option<Light>,
}

/// The observed wavelength grid: `lambda_i = start_aa * 10^(i * log10_step)`, vacuum.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WavelengthGrid {
    /// First wavelength, Angstrom (MaNGA: 3621.596).
    pub start_aa: f64,
    /// Step in log10(lambda) (MaNGA: 1e-4).
    pub log10_step: f64,
    /// Number of pixels (MaNGA: 4563).
    pub npix: usize,
}

impl WavelengthGrid {
    /// The wavelengths, Angstrom.
    pub fn wavelengths_aa(&self) -> Vec<f64> {
        (0..self.npix)
            .map(|i| self.start_aa * 10f64.powf(i as f64 * self.log10_step))
            .collect()
    }
}

/// Line-of-sight rotation curve `V(r) = vc_kms f(r / rt_spaxels) + s_out_kms_per_spaxel r`,
/// `f` = tanh (the paper's) or (2/pi) arctan ([`CurveShape`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationCurve {
    /// Asymptotic amplitude V_c, km/s (line of sight: includes sin i).
    pub vc_kms: f64,
    /// Turnover radius R_t, spaxels.
    pub rt_spaxels: f64,
    /// Outer slope s_out, km/s per spaxel.
    pub s_out_kms_per_spaxel: f64,
    /// Shape f of the rise. Default "tanh".
    #[serde(default, skip_serializing_if = "CurveShape::is_tanh")]
    pub shape: CurveShape,
}

/// Shape of a rotation curve's rise to V_c.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CurveShape {
    /// tanh(r / R_t): rises linearly and flattens within ~2 R_t (the paper's).
    #[default]
    Tanh,
    /// (2/pi) arctan(r / R_t) (Courteau 1997): reaches V_c only slowly (64% at 2 R_t).
    Arctan,
}

impl CurveShape {
    fn is_tanh(&self) -> bool {
        *self == CurveShape::Tanh
    }
}

impl RotationCurve {
    /// V(r), km/s, at signed radius `r_spaxels` (odd in r).
    pub fn v_kms(&self, r_spaxels: f64) -> f64 {
        let x = r_spaxels / self.rt_spaxels;
        let f = match self.shape {
            CurveShape::Tanh => x.tanh(),
            CurveShape::Arctan => std::f64::consts::FRAC_2_PI * x.atan(),
        };
        self.vc_kms * f + self.s_out_kms_per_spaxel * r_spaxels
    }
}

/// How the Gaussian noise level is set from a target S/N.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NoiseCalibration {
    /// sigma such that the expected DER_SNR of the noisy spectrum equals the target.
    DerSnr,
    /// sigma = median(flux) / target.
    Median,
}

/// Target S/N profile `S/N(R) = snr0 exp(-R / rc_spaxels)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SnrProfile {
    /// Central S/N (DER_SNR per pixel).
    pub snr0: f64,
    /// Scale length r_c, spaxels.
    pub rc_spaxels: f64,
    /// How sigma follows from the target S/N.
    pub noise: NoiseCalibration,
}

impl SnrProfile {
    /// Target S/N at (unsigned) radius `r_spaxels`.
    pub fn snr(&self, r_spaxels: f64) -> f64 {
        self.snr0 * (-r_spaxels.abs() / self.rc_spaxels).exp()
    }
}

/// Spatial layout of the spaxels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Layout {
    /// One row of spaxels along the major axis at signed radii `r_min ..= r_max` (spaxels);
    /// the cube has `nx = r_max - r_min + 1`, `ny = 1`.
    MajorAxis {
        /// First spaxel's signed distance from the centre, spaxels.
        r_min: i64,
        /// Last spaxel's signed distance, spaxels.
        r_max: i64,
    },
    /// An `nx × ny` grid with a regular hexagonal footprint centred on the galaxy.
    Hexagon {
        /// Grid size along x (NAXIS1), spaxels.
        nx: usize,
        /// Grid size along y (NAXIS2), spaxels.
        ny: usize,
        /// Zero-based x of the centre (the reference spaxel).
        centre_x: usize,
        /// Zero-based y of the centre.
        centre_y: usize,
        /// Centre-to-vertex distance, spaxels.
        hex_radius_spaxels: f64,
        /// Direction of one vertex, degrees counter-clockwise from +x.
        hex_orient_deg: f64,
    },
}

/// Thin inclined disc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Disc {
    /// Position angle of the +r half of the major axis, degrees from +y towards -x.
    pub pa_deg: f64,
    /// Inclination, degrees (0 = face on, < 90).
    pub inclination_deg: f64,
    /// Offset `[dx, dy]` of the galaxy's centre (kinematics and light) from the layout centre
    /// (the reference spaxel and the hexagon's centre), spaxels; fractional values put the
    /// kinematic centre off the spaxel grid. Default [0, 0].
    #[serde(default, skip_serializing_if = "is_zero_offset")]
    pub centre_offset_spaxels: [f64; 2],
}

fn is_zero_offset(v: &[f64; 2]) -> bool {
    v[0] == 0.0 && v[1] == 0.0
}

/// The light's own shape `[light]`: elliptical isophotes with their own position angle and axis
/// ratio, centred on the galaxy centre. With it, the S/N, surface-brightness, population,
/// LOSVD and gas-EW profiles use the elliptical radius `R_light = sqrt(a^2 + (b / q)^2)` (a, b
/// the offsets along and across the light's major axis, spaxels) instead of the disc's
/// deprojected radius; the velocity field stays the disc's. Needs the hexagon layout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Light {
    /// Position angle of the light's major axis, degrees from +y towards -x (as `disc.pa_deg`).
    pub pa_deg: f64,
    /// Axis ratio q = b/a of the isophotes, in (0, 1] (1 = round light, whose PA is meaningless).
    pub axis_ratio: f64,
}

/// Stellar populations, in one of two forms:
/// - the paper's: a centre template, optionally mixed towards an outer one with radius
///   (`centre_template`, `outer_template`, `mix_r_in_spaxels`, `mix_r_out_spaxels`);
/// - a radial sequence of `stops` (realistic mocks), each a mix of bundled templates at a
///   radius, mixed linearly between neighbouring stops and constant beyond the first and last.
///
/// Templates are normalised to median 1 before mixing, so the weights are fractions of the
/// light at that normalisation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Population {
    /// Bundled template (file stem) of the centre (paper form; empty with `stops`).
    #[serde(default)]
    pub centre_template: String,
    /// Bundled template of the outskirts; empty = one population.
    #[serde(default)]
    pub outer_template: String,
    /// Deprojected radius, spaxels, inside which the outer fraction is 0.
    #[serde(default)]
    pub mix_r_in_spaxels: f64,
    /// Deprojected radius, spaxels, beyond which the outer fraction is 1 (linear in between).
    #[serde(default)]
    pub mix_r_out_spaxels: f64,
    /// The radial sequence (realistic form), radii strictly increasing; empty = paper form.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub stops: Vec<PopulationStop>,
}

/// One stop of a population sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PopulationStop {
    /// Radius of the stop, spaxels (the radius of the light profile: see [`Light`]).
    pub radius_spaxels: f64,
    /// Weights of bundled templates (by file stem) at this radius, >= 0; normalised to sum 1.
    pub weights: BTreeMap<String, f64>,
}

impl Population {
    /// The templates in use, in a fixed order (centre then outer; or sorted by name for `stops`).
    pub fn template_names(&self) -> Vec<String> {
        if self.stops.is_empty() {
            let mut v = vec![self.centre_template.clone()];
            if !self.outer_template.is_empty() {
                v.push(self.outer_template.clone());
            }
            return v;
        }
        let mut v: Vec<String> = self
            .stops
            .iter()
            .flat_map(|s| s.weights.keys().cloned())
            .collect();
        v.sort();
        v.dedup();
        v
    }

    /// Weights of [`Self::template_names`] at radius `r_spaxels` (summing to 1).
    pub fn weights_at(&self, r_spaxels: f64) -> Vec<f64> {
        let names = self.template_names();
        if self.stops.is_empty() {
            let f = self.outer_fraction(r_spaxels);
            return if names.len() == 2 {
                vec![1.0 - f, f]
            } else {
                vec![1.0]
            };
        }
        let of = |s: &PopulationStop| -> Vec<f64> {
            let total: f64 = s.weights.values().sum();
            names
                .iter()
                .map(|n| s.weights.get(n).copied().unwrap_or(0.0) / total)
                .collect()
        };
        let st = &self.stops;
        let j = st.partition_point(|s| s.radius_spaxels <= r_spaxels);
        if j == 0 {
            return of(&st[0]);
        }
        if j == st.len() {
            return of(&st[j - 1]);
        }
        let (a, b) = (&st[j - 1], &st[j]);
        let t = (r_spaxels - a.radius_spaxels) / (b.radius_spaxels - a.radius_spaxels);
        of(a)
            .iter()
            .zip(of(b))
            .map(|(x, y)| (1.0 - t) * x + t * y)
            .collect()
    }

    /// Fraction of the light not in the central population: the outer template's weight (paper
    /// form), or `1 - sum_j min(w_j, w_j(centre))` for `stops` (0 at the centre, 1 where no
    /// template of the centre is left).
    pub fn outer_fraction(&self, r_spaxels: f64) -> f64 {
        if !self.stops.is_empty() {
            let c = self.weights_at(0.0);
            let w = self.weights_at(r_spaxels);
            return (1.0 - c.iter().zip(&w).map(|(a, b)| a.min(*b)).sum::<f64>()).max(0.0);
        }
        if self.outer_template.is_empty() {
            return 0.0;
        }
        let w =
            (r_spaxels - self.mix_r_in_spaxels) / (self.mix_r_out_spaxels - self.mix_r_in_spaxels);
        w.clamp(0.0, 1.0)
    }
}

/// Continuum level and surface-brightness profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FluxProfile {
    /// Continuum level of the centre, 1e-17 erg/s/cm^2/A/spaxel (template median = 1 times this).
    pub centre: f64,
    /// Exponential scale length of the surface brightness, deprojected spaxels; 0 = flat.
    pub scale_length_spaxels: f64,
}

impl FluxProfile {
    /// Continuum level at deprojected radius `r_spaxels`.
    pub fn level(&self, r_spaxels: f64) -> f64 {
        if self.scale_length_spaxels > 0.0 {
            self.centre * (-r_spaxels.abs() / self.scale_length_spaxels).exp()
        } else {
            self.centre
        }
    }
}

/// Bad pixels and dead fibres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Defects {
    /// Fraction of pixels flagged DONOTUSE (with a spike), independently per pixel.
    pub bad_pixel_fraction: f64,
    /// Spike height in a bad pixel, in units of the spaxel's continuum level.
    pub bad_pixel_spike: f64,
    /// Radius of a dead fibre's footprint, spaxels.
    pub dead_fibre_radius_spaxels: f64,
    /// Dead-fibre centres as `[dx, dy]` offsets from the centre, spaxels.
    #[serde(default)]
    pub dead_fibres: Vec<[f64; 2]>,
}

/// Spatial WCS.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sky {
    /// Right ascension of the centre spaxel, degrees.
    pub ra_deg: f64,
    /// Declination of the centre spaxel, degrees.
    pub dec_deg: f64,
    /// Spaxel size, arcsec.
    pub spaxel_arcsec: f64,
}

/// The mocks bundled in the binary: (name, TOML text).
pub const BUNDLED_MOCKS: &[(&str, &str)] = &[
    ("paper-1d", include_str!("../../models/mocks/paper-1d.toml")),
    ("paper-2d", include_str!("../../models/mocks/paper-2d.toml")),
    (
        "realistic-disc",
        include_str!("../../models/mocks/realistic-disc.toml"),
    ),
    (
        "realistic-young",
        include_str!("../../models/mocks/realistic-young.toml"),
    ),
    (
        "realistic-round",
        include_str!("../../models/mocks/realistic-round.toml"),
    ),
    (
        "realistic-slow",
        include_str!("../../models/mocks/realistic-slow.toml"),
    ),
    (
        "realistic-edge",
        include_str!("../../models/mocks/realistic-edge.toml"),
    ),
];

impl MockConfig {
    /// Parse a configuration from TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self> {
        let cfg: MockConfig = toml::from_str(text).map_err(|e| {
            Error::input(
                origin,
                format!("is not a valid mock configuration: {}", e.message()),
            )
        })?;
        cfg.validate().map_err(|msg| Error::input(origin, msg))?;
        Ok(cfg)
    }

    /// Check the values; returns a sentence describing the first problem.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let pos = |v: f64, what: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{what} must be a positive number, not {v}"))
            }
        };
        if !(self.redshift.is_finite() && self.redshift > -0.5 && self.redshift < 10.0) {
            return Err(format!(
                "redshift must be between -0.5 and 10, not {}",
                self.redshift
            ));
        }
        pos(self.wavelength.start_aa, "wavelength.start_aa")?;
        pos(self.wavelength.log10_step, "wavelength.log10_step")?;
        if self.wavelength.npix < 16 || self.wavelength.npix > 200_000 {
            return Err(format!(
                "wavelength.npix must be between 16 and 200000, not {}",
                self.wavelength.npix
            ));
        }
        if !self.rotation.vc_kms.is_finite() || !self.rotation.s_out_kms_per_spaxel.is_finite() {
            return Err("rotation.vc_kms and rotation.s_out_kms_per_spaxel must be finite".into());
        }
        pos(self.rotation.rt_spaxels, "rotation.rt_spaxels")?;
        pos(self.snr.snr0, "snr.snr0")?;
        pos(self.snr.rc_spaxels, "snr.rc_spaxels")?;
        match &self.layout {
            Layout::MajorAxis { r_min, r_max } => {
                if r_min > &0 || r_max < &0 || r_max - r_min > 10_000 {
                    return Err(format!(
                        "layout r_min..r_max must include 0 and span at most 10000 spaxels, not {r_min}..{r_max}"
                    ));
                }
            }
            Layout::Hexagon {
                nx,
                ny,
                centre_x,
                centre_y,
                hex_radius_spaxels,
                hex_orient_deg,
            } => {
                if *nx == 0 || *ny == 0 || nx * ny > 250_000 {
                    return Err(format!(
                        "layout nx × ny must be between 1 and 250000 spaxels, not {nx} × {ny}"
                    ));
                }
                if centre_x >= nx || centre_y >= ny {
                    return Err(format!(
                        "layout centre ({centre_x}, {centre_y}) lies outside the {nx} × {ny} grid"
                    ));
                }
                pos(*hex_radius_spaxels, "layout.hex_radius_spaxels")?;
                if !hex_orient_deg.is_finite() {
                    return Err("layout.hex_orient_deg must be finite".into());
                }
                let Some(d) = &self.disc else {
                    return Err(
                        "the hexagon layout needs a [disc] section (pa_deg, inclination_deg)"
                            .into(),
                    );
                };
                if !d.pa_deg.is_finite() || !(d.inclination_deg >= 0.0 && d.inclination_deg < 89.0)
                {
                    return Err(format!(
                        "disc.pa_deg must be finite and disc.inclination_deg in [0, 89), not {} and {}",
                        d.pa_deg, d.inclination_deg
                    ));
                }
            }
        }
        let p = &self.population;
        if p.stops.is_empty() {
            if p.centre_template.is_empty() {
                return Err(
                    "population.centre_template must name a bundled template (or give population.stops)"
                        .into(),
                );
            }
            if !p.outer_template.is_empty() && !(p.mix_r_out_spaxels > p.mix_r_in_spaxels) {
                return Err(
                    "population.mix_r_out_spaxels must be larger than mix_r_in_spaxels".into(),
                );
            }
        } else {
            if !p.centre_template.is_empty() || !p.outer_template.is_empty() {
                return Err(
                    "population: give either centre_template/outer_template or stops, not both"
                        .into(),
                );
            }
            let mut last = f64::NEG_INFINITY;
            for (k, s) in p.stops.iter().enumerate() {
                if !(s.radius_spaxels.is_finite()
                    && s.radius_spaxels >= 0.0
                    && s.radius_spaxels > last)
                {
                    return Err(format!(
                        "population.stops radii must be >= 0 and strictly increasing (stop {k}: {})",
                        s.radius_spaxels
                    ));
                }
                last = s.radius_spaxels;
                if s.weights.is_empty()
                    || s.weights.values().any(|w| !(w.is_finite() && *w >= 0.0))
                    || !(s.weights.values().sum::<f64>() > 0.0)
                {
                    return Err(format!(
                        "population.stops[{k}].weights must be >= 0 with a positive sum"
                    ));
                }
            }
        }
        pos(self.flux.centre, "flux.centre")?;
        if !(self.flux.scale_length_spaxels >= 0.0) {
            return Err("flux.scale_length_spaxels must be >= 0".into());
        }
        let d = &self.defects;
        if !(0.0..0.5).contains(&d.bad_pixel_fraction) {
            return Err(format!(
                "defects.bad_pixel_fraction must be in [0, 0.5), not {}",
                d.bad_pixel_fraction
            ));
        }
        if !d.bad_pixel_spike.is_finite() || !(d.dead_fibre_radius_spaxels >= 0.0) {
            return Err(
                "defects.bad_pixel_spike must be finite and dead_fibre_radius_spaxels >= 0".into(),
            );
        }
        if d.dead_fibres.iter().flatten().any(|v| !v.is_finite()) {
            return Err("defects.dead_fibres must hold finite [dx, dy] offsets".into());
        }
        if !(self.sky.ra_deg.is_finite() && self.sky.dec_deg.abs() <= 90.0) {
            return Err("sky.ra_deg must be finite and sky.dec_deg within ±90".into());
        }
        pos(self.sky.spaxel_arcsec, "sky.spaxel_arcsec")?;
        let hexagon = matches!(self.layout, Layout::Hexagon { .. });
        if let Some(d) = &self.disc {
            if d.centre_offset_spaxels
                .iter()
                .any(|v| !(v.is_finite() && v.abs() <= 10.0))
            {
                return Err(
                    "disc.centre_offset_spaxels must hold two offsets within ±10 spaxels".into(),
                );
            }
        }
        if let Some(l) = &self.light {
            if !hexagon {
                return Err("the [light] section needs the hexagon layout".into());
            }
            if !l.pa_deg.is_finite() || !(l.axis_ratio > 0.0 && l.axis_ratio <= 1.0) {
                return Err(format!(
                    "light.pa_deg must be finite and light.axis_ratio in (0, 1], not {} and {}",
                    l.pa_deg, l.axis_ratio
                ));
            }
        }
        if let Some(l) = &self.losvd {
            l.validate()?;
        }
        if let Some(c) = &self.noise_correlation {
            c.validate()?;
        }
        if let Some(g) = &self.gas {
            g.validate()?;
            if !hexagon && g.pa_offset_deg != 0.0 {
                return Err("gas.pa_offset_deg needs the hexagon layout (a disc)".into());
            }
        }
        if let Some(s) = &self.sky_residuals {
            s.validate()?;
        }
        Ok(())
    }

    /// True when the spectra need the broadening synthesis ([`super::stellar`]): an LOSVD or a
    /// population sequence. Otherwise they are the templates shifted, as in the paper mocks.
    pub fn needs_synthesis(&self) -> bool {
        self.losvd.is_some() || !self.population.stops.is_empty()
    }
}

/// Load a mock by bundled name ([`BUNDLED_MOCKS`]) or from a TOML file path.
pub fn load_mock(name_or_path: &str) -> Result<MockConfig> {
    if let Some((_, text)) = BUNDLED_MOCKS.iter().find(|(n, _)| *n == name_or_path) {
        return MockConfig::from_toml(
            text,
            Path::new(&format!("models/mocks/{name_or_path}.toml")),
        );
    }
    let path = Path::new(name_or_path);
    if !path.exists() {
        let names: Vec<&str> = BUNDLED_MOCKS.iter().map(|(n, _)| *n).collect();
        return Err(Error::input(
            path,
            format!(
                "is neither a bundled mock ({}) nor an existing file",
                names.join(", ")
            ),
        ));
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::input(path, format!("cannot be read: {e}")))?;
    MockConfig::from_toml(&text, path)
}
