//! The cube simulator: a [`MockModel`] (geometry, truth, noiseless spectra) and its noisy
//! realisation for a seed ([`Mock`]).

use super::config::{MockConfig, NoiseCalibration};
use super::galaxy::{grid, spaxel_geometry, SpaxelGeometry};
use super::noise::{sigma_for_der_snr, sigma_for_median_snr};
use crate::consts::C_KMS;
use crate::cube::{Cube, CubeKind, CubeMeta, HeaderValue, Spectrum, WaveMedium};
use crate::error::{Error, Result};
use crate::templates::Template;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use rand_distr::StandardNormal;
use rayon::prelude::*;

/// The true state of a mock, per spaxel in flat index order `y * nx + x`.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    pub nx: usize,
    pub ny: usize,
    /// Reference (centre) spaxel x; the truth is relative to it.
    pub ref_x: usize,
    /// Reference spaxel y.
    pub ref_y: usize,
    /// Line-of-sight velocity relative to the reference spaxel, km/s (NaN outside the footprint).
    pub vel_kms: Vec<f64>,
    /// Target S/N (DER_SNR) the noise was set to (NaN outside the footprint; the target also
    /// where a dead fibre left no data).
    pub snr: Vec<f64>,
    /// Deprojected radius, spaxels (NaN outside the footprint).
    pub radius_spaxels: Vec<f64>,
    /// Fraction of the outer (young) template in the spectrum (NaN outside).
    pub outer_fraction: Vec<f64>,
    /// The Gaussian noise sigma per pixel, flux units (0 where there is no data).
    pub noise_sigma: Vec<f64>,
    /// Inside the footprint.
    pub inside: Vec<bool>,
    /// Inside, but lost to a dead fibre.
    pub dead: Vec<bool>,
}

/// A simulated cube with its truth.
#[derive(Debug, Clone)]
pub struct Mock {
    /// The configuration it was made from (with any `snr0` override applied).
    pub config: MockConfig,
    pub seed: u64,
    /// Names of the templates used (centre, then outer if any).
    pub templates: Vec<String>,
    pub cube: Cube,
    pub truth: Truth,
}

/// A mock galaxy before noise: the geometry and kinematics of every spaxel and its templates.
/// Building it once and realising it for many seeds (or S/N levels) is what
/// `velmap validate` does.
#[derive(Debug, Clone)]
pub struct MockModel {
    pub config: MockConfig,
    pub nx: usize,
    pub ny: usize,
    pub ref_x: usize,
    pub ref_y: usize,
    /// Observed wavelengths, Angstrom (vacuum).
    pub wave_aa: Vec<f64>,
    /// Per spaxel, flat index order.
    pub geometry: Vec<SpaxelGeometry>,
    centre: Template,
    outer: Option<Template>,
}

/// The per-spaxel random stream: ChaCha8 seeded by `seed`, stream = spaxel index, so every
/// spaxel's noise depends only on (seed, index), whatever the thread count.
pub fn spaxel_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

impl MockModel {
    /// Build the model. `template`: replaces the configured populations with this one template
    /// everywhere (no population gradient); `None` uses the bundled templates the config names.
    pub fn new(cfg: &MockConfig, template: Option<&Template>) -> Result<Self> {
        cfg.validate()
            .map_err(|m| Error::config(format!("mock '{}': {m}", cfg.name)))?;
        let (centre, outer) = match template {
            Some(t) => (t.clone(), None),
            None => {
                let c = Template::bundled(&cfg.population.centre_template)?;
                let o = if cfg.population.outer_template.is_empty() {
                    None
                } else {
                    Some(Template::bundled(&cfg.population.outer_template)?)
                };
                (c, o)
            }
        };
        let ((nx, ny), (ref_x, ref_y)) = grid(&cfg.layout);
        let mut geometry = spaxel_geometry(cfg);
        if outer.is_none() {
            geometry.iter_mut().for_each(|g| g.outer_fraction = 0.0);
        }
        let wave_aa = cfg.wavelength.wavelengths_aa();
        Ok(Self {
            config: cfg.clone(),
            nx,
            ny,
            ref_x,
            ref_y,
            wave_aa,
            geometry,
            centre,
            outer,
        })
    }

    /// Names of the templates in use (centre, then outer).
    pub fn template_names(&self) -> Vec<String> {
        let mut v = vec![self.centre.name.clone()];
        if let Some(o) = &self.outer {
            v.push(o.name.clone());
        }
        v
    }

    /// Flat index of the reference spaxel.
    pub fn ref_index(&self) -> usize {
        self.ref_y * self.nx + self.ref_x
    }

    /// Whether spaxel `i` holds data (inside the footprint, not dead).
    pub fn has_data(&self, i: usize) -> bool {
        self.geometry[i].inside && !self.geometry[i].dead
    }

    /// The noiseless spectrum of spaxel `i` in flux units and its coverage (false where the
    /// template does not reach or depends on a bad template pixel). All zero/false without data.
    pub fn noiseless(&self, i: usize) -> (Vec<f64>, Vec<bool>) {
        let n = self.wave_aa.len();
        let mut flux = vec![0.0; n];
        let mut good = vec![false; n];
        if !self.has_data(i) {
            return (flux, good);
        }
        let g = &self.geometry[i];
        let shift = (1.0 + self.config.redshift) * (1.0 + g.v_kms / C_KMS);
        let rest: Vec<f64> = self.wave_aa.iter().map(|w| w / shift).collect();
        self.centre.eval_rest(&rest, &mut flux, &mut good);
        if let Some(o) = &self.outer {
            if g.outer_fraction > 0.0 {
                let mut f2 = vec![0.0; n];
                let mut g2 = vec![false; n];
                o.eval_rest(&rest, &mut f2, &mut g2);
                let w = g.outer_fraction;
                for k in 0..n {
                    flux[k] = (1.0 - w) * flux[k] + w * f2[k];
                    good[k] &= g2[k];
                }
            }
        }
        flux.iter_mut().for_each(|f| *f *= g.flux_level);
        (flux, good)
    }

    /// The noise sigma (flux units) that gives the noiseless spectrum (`flux`, `good`) the S/N
    /// `snr`, by the configured calibration.
    pub fn noise_sigma(&self, flux: &[f64], good: &[bool], snr: f64) -> Result<f64> {
        match self.config.snr.noise {
            NoiseCalibration::Median => Ok(sigma_for_median_snr(flux, good, snr)),
            NoiseCalibration::DerSnr => sigma_for_der_snr(flux, good, snr).map_err(|max| {
                Error::config(format!(
                    "mock '{}': target S/N {snr:.2} is above the noiseless spectrum's own DER_SNR {max:.2}; \
                     lower snr0 or set snr.noise = \"median\"",
                    self.config.name
                ))
            }),
        }
    }

    /// One noisy realisation of spaxel `i`: `noiseless` (from [`Self::noiseless`]) plus white
    /// Gaussian noise of `sigma`, with the configured random bad pixels, from the spaxel's own
    /// random stream for `seed`. Pixels without coverage, and every pixel of a spaxel without
    /// data, are bad with ivar 0.
    pub fn realise_spaxel(
        &self,
        i: usize,
        seed: u64,
        noiseless: &(Vec<f64>, Vec<bool>),
        sigma: f64,
    ) -> Spectrum {
        let (f0, cov) = noiseless;
        let n = f0.len();
        let mut flux = vec![0.0; n];
        let mut ivar = vec![0.0; n];
        let mut good = vec![false; n];
        if self.has_data(i) && sigma > 0.0 {
            let mut rng = spaxel_rng(seed, i);
            let level = self.geometry[i].flux_level;
            let d = &self.config.defects;
            let iv = 1.0 / (sigma * sigma);
            for k in 0..n {
                let z: f64 = rng.sample(StandardNormal);
                let u: f64 = rng.random();
                if !cov[k] {
                    continue;
                }
                flux[k] = f0[k] + sigma * z;
                if u < d.bad_pixel_fraction {
                    flux[k] += d.bad_pixel_spike * level;
                } else {
                    ivar[k] = iv;
                    good[k] = true;
                }
            }
        }
        Spectrum {
            wave_aa: self.wave_aa.clone(),
            flux,
            ivar,
            good,
        }
    }

    /// The truth (without the per-spaxel noise sigma, which [`Self::realise`] fills in).
    pub fn truth(&self) -> Truth {
        let vref = self.geometry[self.ref_index()].v_kms;
        let nan_out = |g: &SpaxelGeometry, v: f64| if g.inside { v } else { f64::NAN };
        Truth {
            nx: self.nx,
            ny: self.ny,
            ref_x: self.ref_x,
            ref_y: self.ref_y,
            vel_kms: self
                .geometry
                .iter()
                .map(|g| nan_out(g, g.v_kms - vref))
                .collect(),
            snr: self
                .geometry
                .iter()
                .map(|g| nan_out(g, g.snr_target))
                .collect(),
            radius_spaxels: self
                .geometry
                .iter()
                .map(|g| nan_out(g, g.radius_spaxels))
                .collect(),
            outer_fraction: self
                .geometry
                .iter()
                .map(|g| nan_out(g, g.outer_fraction))
                .collect(),
            noise_sigma: vec![0.0; self.geometry.len()],
            inside: self.geometry.iter().map(|g| g.inside).collect(),
            dead: self.geometry.iter().map(|g| g.dead).collect(),
        }
    }

    /// The noisy cube for `seed`, with its truth. Spaxels are simulated in parallel, each from
    /// its own random stream, so the result does not depend on the thread count.
    pub fn realise(&self, seed: u64) -> Result<Mock> {
        let n = self.wave_aa.len();
        let per: Vec<Result<(Spectrum, f64)>> = (0..self.geometry.len())
            .into_par_iter()
            .map(|i| {
                if !self.has_data(i) {
                    let empty = (vec![0.0; n], vec![false; n]);
                    return Ok((self.realise_spaxel(i, seed, &empty, 0.0), 0.0));
                }
                let nl = self.noiseless(i);
                let sigma = self.noise_sigma(&nl.0, &nl.1, self.geometry[i].snr_target)?;
                Ok((self.realise_spaxel(i, seed, &nl, sigma), sigma))
            })
            .collect();
        let mut truth = self.truth();
        let ns = self.geometry.len();
        let mut flux = Vec::with_capacity(ns * n);
        let mut ivar = Vec::with_capacity(ns * n);
        let mut good = Vec::with_capacity(ns * n);
        for (i, r) in per.into_iter().enumerate() {
            let (s, sigma) = r?;
            truth.noise_sigma[i] = sigma;
            flux.extend(s.flux.iter().map(|&v| v as f32));
            ivar.extend(s.ivar.iter().map(|&v| v as f32));
            good.extend_from_slice(&s.good);
        }
        let specres = self.specres();
        let cube = Cube {
            kind: CubeKind::MangaLogcube,
            nx: self.nx,
            ny: self.ny,
            wave_aa: self.wave_aa.clone(),
            medium: WaveMedium::Vacuum,
            flux,
            ivar,
            good,
            specres,
            meta: self.meta(),
        };
        Ok(Mock {
            config: self.config.clone(),
            seed,
            templates: self.template_names(),
            cube,
            truth,
        })
    }

    /// Spectral resolution on the observed grid (R is unchanged by redshift), from the centre
    /// template, when it has one.
    fn specres(&self) -> Option<Vec<f64>> {
        self.centre.specres.as_ref()?;
        let z1 = 1.0 + self.config.redshift;
        self.wave_aa
            .iter()
            .map(|w| self.centre.specres_at(w / z1))
            .collect()
    }

    fn meta(&self) -> CubeMeta {
        let s = &self.config.sky;
        let deg = s.spaxel_arcsec / 3600.0;
        let f = HeaderValue::Float;
        let t = |v: &str| HeaderValue::Str(v.to_string());
        let spatial_wcs = vec![
            ("CTYPE1".to_string(), t("RA---TAN")),
            ("CTYPE2".to_string(), t("DEC--TAN")),
            ("CUNIT1".to_string(), t("deg")),
            ("CUNIT2".to_string(), t("deg")),
            ("CRPIX1".to_string(), f(self.ref_x as f64 + 1.0)),
            ("CRPIX2".to_string(), f(self.ref_y as f64 + 1.0)),
            ("CRVAL1".to_string(), f(s.ra_deg)),
            ("CRVAL2".to_string(), f(s.dec_deg)),
            ("CD1_1".to_string(), f(-deg)),
            ("CD1_2".to_string(), f(0.0)),
            ("CD2_1".to_string(), f(0.0)),
            ("CD2_2".to_string(), f(deg)),
        ];
        CubeMeta {
            path: String::new(),
            object: Some(format!("MOCK-{}", self.config.name)),
            ra_deg: Some(s.ra_deg),
            dec_deg: Some(s.dec_deg),
            bunit: Some("1E-17 erg/s/cm^2/Angstrom/spaxel".to_string()),
            redshift: Some(self.config.redshift),
            spatial_wcs,
            ..Default::default()
        }
    }
}

/// Simulate `cfg` with `seed`: build the model (bundled templates, or `template` everywhere)
/// and realise it.
pub fn simulate(cfg: &MockConfig, seed: u64, template: Option<&Template>) -> Result<Mock> {
    MockModel::new(cfg, template)?.realise(seed)
}
