//! The cube simulator: a [`MockModel`] (geometry, truth, noiseless spectra) and its noisy
//! realisation for a seed ([`Mock`]).
//!
//! A spaxel's noiseless spectrum is its stellar spectrum (the templates shifted, or, with an
//! LOSVD or a population sequence, synthesised by [`super::stellar`]) times its continuum level,
//! plus its gas lines ([`super::gas`]). Its noise is white Gaussian from its own random stream,
//! optionally correlated across spaxels ([`super::correlated`]), scaled to the sigma of its
//! target S/N; sky residuals ([`super::sky_residuals`]) and bad pixels come last.

use super::config::{MockConfig, NoiseCalibration};
use super::correlated::{R_BAND_AA, TABLE_CUTOFF};
use super::galaxy::{grid, spaxel_geometry, SpaxelGeometry};
use super::gas::{add_line, ha_continuum, pixel_edges, GAS_LINE_RATIOS};
use super::losvd::mean_shift_kms;
use super::noise::{sigma_for_der_snr, sigma_for_median_snr};
use super::sky_residuals::{SKY_LINES_AA, SKY_STREAM};
use super::stellar::StellarSynthesis;
use crate::consts::C_KMS;
use crate::cube::correlation::{CorrelationSource, CorrelationTable};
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
    /// Fraction of the outer (young) template in the spectrum (NaN outside); with population
    /// stops, the fraction of the light not in the central mix.
    pub outer_fraction: Vec<f64>,
    /// The Gaussian noise sigma per pixel, flux units (0 where there is no data).
    pub noise_sigma: Vec<f64>,
    /// Inside the footprint.
    pub inside: Vec<bool>,
    /// Inside, but lost to a dead fibre.
    pub dead: Vec<bool>,
    /// LOSVD dispersion, km/s (0 without an LOSVD; NaN outside).
    pub sigma_kms: Vec<f64>,
    /// Gauss-Hermite h3 (NaN outside).
    pub h3: Vec<f64>,
    /// Gauss-Hermite h4 (NaN outside).
    pub h4: Vec<f64>,
    /// Mean velocity of the LOSVD relative to the reference spaxel's, km/s (equal to `vel_kms`
    /// without h3; NaN outside).
    pub vel_mean_kms: Vec<f64>,
    /// Radius of the light profile (the S/N, population, LOSVD and gas profiles), spaxels.
    pub light_radius_spaxels: Vec<f64>,
    /// Per template (in the order of [`Mock::templates`]), its weight per spaxel (NaN outside).
    pub weights: Vec<Vec<f64>>,
    /// Gas Halpha equivalent width, Å rest frame (0 without gas; NaN outside).
    pub gas_ew_aa: Vec<f64>,
    /// Gas line-of-sight velocity relative to the reference spaxel's stellar velocity, km/s
    /// (NaN outside, and where there is no gas).
    pub gas_vel_kms: Vec<f64>,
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
    /// The exact spatial correlation of the noise as a DRP `RCORREL` table, with
    /// `[noise_correlation]`; `None` without (the paper mocks). `cube.meta.noise_correlation`
    /// is its summary, as reading the written cube gives.
    pub correlation: Option<CorrelationTable>,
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
    spectra: Stellar,
    /// Pixel edges of `wave_aa`, Å.
    edges: Vec<f64>,
}

/// How the stellar spectra are made.
#[derive(Debug, Clone)]
enum Stellar {
    /// The templates shifted and mixed (the paper mocks).
    Shifted {
        centre: Template,
        outer: Option<Template>,
    },
    /// Mixed and LOSVD-broadened ([`StellarSynthesis`]).
    Synthesised(StellarSynthesis),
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
        let ((nx, ny), (ref_x, ref_y)) = grid(&cfg.layout);
        let mut geometry = spaxel_geometry(cfg);
        let spectra = if cfg.needs_synthesis() {
            let templates = match template {
                Some(t) => {
                    geometry.iter_mut().for_each(|g| {
                        g.outer_fraction = 0.0;
                        g.weights = vec![1.0];
                    });
                    vec![t.clone()]
                }
                None => cfg
                    .population
                    .template_names()
                    .iter()
                    .map(|n| Template::bundled(n))
                    .collect::<Result<_>>()?,
            };
            let obs_dln = cfg.wavelength.log10_step * std::f64::consts::LN_10;
            Stellar::Synthesised(StellarSynthesis::new(templates, obs_dln)?)
        } else {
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
            if outer.is_none() {
                geometry.iter_mut().for_each(|g| {
                    g.outer_fraction = 0.0;
                    g.weights = vec![1.0];
                });
            }
            Stellar::Shifted { centre, outer }
        };
        let wave_aa = cfg.wavelength.wavelengths_aa();
        let edges = pixel_edges(&wave_aa);
        Ok(Self {
            config: cfg.clone(),
            nx,
            ny,
            ref_x,
            ref_y,
            wave_aa,
            geometry,
            spectra,
            edges,
        })
    }

    /// Names of the templates in use (in the order of the truth's weights).
    pub fn template_names(&self) -> Vec<String> {
        match &self.spectra {
            Stellar::Shifted { centre, outer } => {
                let mut v = vec![centre.name.clone()];
                if let Some(o) = outer {
                    v.push(o.name.clone());
                }
                v
            }
            Stellar::Synthesised(s) => s.templates.iter().map(|t| t.name.clone()).collect(),
        }
    }

    /// The first template (the centre's), whose resolution the cube carries.
    fn first_template(&self) -> &Template {
        match &self.spectra {
            Stellar::Shifted { centre, .. } => centre,
            Stellar::Synthesised(s) => &s.templates[0],
        }
    }

    /// Instrumental FWHM, Å, at observed wavelength `lambda_aa` (from the templates' R; 2.5 Å
    /// when they have none).
    pub fn fwhm_aa(&self, lambda_aa: f64) -> f64 {
        match self
            .first_template()
            .specres_at(lambda_aa / (1.0 + self.config.redshift))
        {
            Some(r) if r > 0.0 => lambda_aa / r,
            _ => 2.5,
        }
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
        match &self.spectra {
            Stellar::Shifted { centre, outer } => {
                let rest: Vec<f64> = self.wave_aa.iter().map(|w| w / shift).collect();
                centre.eval_rest(&rest, &mut flux, &mut good);
                if let Some(o) = outer {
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
            }
            Stellar::Synthesised(s) => s.eval_observed(
                &g.weights,
                g.sigma_kms,
                g.h3,
                g.h4,
                shift.ln(),
                self.config.wavelength.start_aa.ln(),
                &mut flux,
                &mut good,
            ),
        }
        flux.iter_mut().for_each(|f| *f *= g.flux_level);
        if self.config.gas.is_some() && g.gas_ew_aa > 0.0 {
            self.add_gas(g, shift, &mut flux, &good);
        }
        (flux, good)
    }

    /// Add the gas lines of spaxel `g` (stellar redshift factor `shift`) to `flux`.
    fn add_gas(&self, g: &SpaxelGeometry, shift: f64, flux: &mut [f64], good: &[bool]) {
        let Some(gas) = &self.config.gas else {
            return;
        };
        let Some(cont) = ha_continuum(&self.wave_aa, flux, good, shift) else {
            return;
        };
        let z1 = (1.0 + self.config.redshift) * (1.0 + g.gas_v_kms / C_KMS);
        let ha_flux = g.gas_ew_aa * z1 * cont;
        for (name, ratio) in GAS_LINE_RATIOS {
            let rest = crate::spectrum::lines::GAS_LINES_AA
                .iter()
                .find(|(n, _)| *n == name)
                .map(|(_, w)| *w)
                .expect("every gas line ratio names a line of GAS_LINES_AA");
            let centre = rest * z1;
            let inst = C_KMS / ((8f64 * 2f64.ln()).sqrt() * (centre / self.fwhm_aa(centre)));
            let sigma = gas.sigma_kms.hypot(inst);
            add_line(flux, &self.edges, centre, sigma, ha_flux * ratio);
        }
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
    /// data, are bad with ivar 0. (Spatially correlated noise and sky residuals need all
    /// spaxels: [`Self::realise`] adds them.)
    pub fn realise_spaxel(
        &self,
        i: usize,
        seed: u64,
        noiseless: &(Vec<f64>, Vec<bool>),
        sigma: f64,
    ) -> Spectrum {
        if self.has_data(i) && sigma > 0.0 {
            let (z, bad) = self.white_noise(i, seed);
            self.assemble(i, noiseless, sigma, &z, &bad, None)
        } else {
            self.assemble(i, noiseless, 0.0, &[], &[], None)
        }
    }

    /// The white N(0, 1) noise of spaxel `i` for `seed` and its random bad pixels, one of each
    /// per pixel, drawn in turn from the spaxel's own stream.
    fn white_noise(&self, i: usize, seed: u64) -> (Vec<f64>, Vec<bool>) {
        let n = self.wave_aa.len();
        let mut rng = spaxel_rng(seed, i);
        let frac = self.config.defects.bad_pixel_fraction;
        let mut z = Vec::with_capacity(n);
        let mut bad = Vec::with_capacity(n);
        for _ in 0..n {
            z.push(rng.sample::<f64, _>(StandardNormal));
            let u: f64 = rng.random();
            bad.push(u < frac);
        }
        (z, bad)
    }

    /// The spectrum of spaxel `i`: `noiseless` + `sigma` × `noise` (+ `sky`) on covered pixels,
    /// spikes and ivar 0 on the `bad` ones. Without data (or `sigma` = 0) all pixels are bad.
    fn assemble(
        &self,
        i: usize,
        noiseless: &(Vec<f64>, Vec<bool>),
        sigma: f64,
        noise: &[f64],
        bad: &[bool],
        sky: Option<&[f64]>,
    ) -> Spectrum {
        let (f0, cov) = noiseless;
        let n = f0.len();
        let mut flux = vec![0.0; n];
        let mut ivar = vec![0.0; n];
        let mut good = vec![false; n];
        if self.has_data(i) && sigma > 0.0 {
            let level = self.geometry[i].flux_level;
            let d = &self.config.defects;
            let iv = 1.0 / (sigma * sigma);
            for k in 0..n {
                if !cov[k] {
                    continue;
                }
                flux[k] = f0[k] + sigma * noise[k];
                if let Some(s) = sky {
                    flux[k] += s[k];
                }
                if bad[k] {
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

    /// The sky residuals of spaxel `i` (noise `sigma`) for `seed`, or None without them.
    fn sky_residual(&self, i: usize, seed: u64, sigma: f64) -> Option<Vec<f64>> {
        let sr = self.config.sky_residuals.as_ref()?;
        let mut rng = spaxel_rng(seed, 0);
        rng.set_stream(SKY_STREAM + i as u64);
        let z: Vec<f64> = (0..SKY_LINES_AA.len())
            .map(|_| rng.sample::<f64, _>(StandardNormal))
            .collect();
        let mut out = vec![0.0; self.wave_aa.len()];
        sr.add(&mut out, &self.wave_aa, &z, sigma, |l| self.fwhm_aa(l));
        Some(out)
    }

    /// The truth (without the per-spaxel noise sigma, which [`Self::realise`] fills in).
    pub fn truth(&self) -> Truth {
        let gref = &self.geometry[self.ref_index()];
        let vref = gref.v_kms;
        let mref = vref + mean_shift_kms(gref.sigma_kms, gref.h3, gref.h4);
        let nan_out = |g: &SpaxelGeometry, v: f64| if g.inside { v } else { f64::NAN };
        let map = |f: &dyn Fn(&SpaxelGeometry) -> f64| -> Vec<f64> {
            self.geometry.iter().map(|g| nan_out(g, f(g))).collect()
        };
        let ntempl = self.template_names().len();
        let gas = self.config.gas.is_some();
        Truth {
            nx: self.nx,
            ny: self.ny,
            ref_x: self.ref_x,
            ref_y: self.ref_y,
            vel_kms: map(&|g| g.v_kms - vref),
            snr: map(&|g| g.snr_target),
            radius_spaxels: map(&|g| g.radius_spaxels),
            outer_fraction: map(&|g| g.outer_fraction),
            noise_sigma: vec![0.0; self.geometry.len()],
            inside: self.geometry.iter().map(|g| g.inside).collect(),
            dead: self.geometry.iter().map(|g| g.dead).collect(),
            sigma_kms: map(&|g| g.sigma_kms),
            h3: map(&|g| g.h3),
            h4: map(&|g| g.h4),
            vel_mean_kms: map(&|g| g.v_kms + mean_shift_kms(g.sigma_kms, g.h3, g.h4) - mref),
            light_radius_spaxels: map(&|g| g.light_radius_spaxels),
            weights: (0..ntempl).map(|t| map(&|g| g.weights[t])).collect(),
            gas_ew_aa: map(&|g| g.gas_ew_aa),
            gas_vel_kms: map(&|g| {
                if gas && g.gas_ew_aa > 0.0 {
                    g.gas_v_kms - vref
                } else {
                    f64::NAN
                }
            }),
        }
    }

    /// The noisy cube for `seed`, with its truth. Spaxels are simulated in parallel, each from
    /// its own random stream (and the spatial correlation summed in a fixed order), so the result
    /// does not depend on the thread count.
    pub fn realise(&self, seed: u64) -> Result<Mock> {
        let n = self.wave_aa.len();
        let per: Vec<Result<(Spectrum, f64)>> =
            if self.config.noise_correlation.is_none() && self.config.sky_residuals.is_none() {
                (0..self.geometry.len())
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
                    .collect()
            } else {
                self.realise_all(seed)?.into_iter().map(Ok).collect()
            };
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
        let mut meta = self.meta();
        let correlation = self.config.noise_correlation.as_ref().map(|c| {
            let has_data: Vec<bool> = (0..ns).map(|i| self.has_data(i)).collect();
            let bbindex = self
                .wave_aa
                .iter()
                .enumerate()
                .min_by(|a, b| (a.1 - R_BAND_AA).abs().total_cmp(&(b.1 - R_BAND_AA).abs()))
                .map_or(0, |(k, _)| k);
            c.table(&has_data, self.nx, self.ny, TABLE_CUTOFF, bbindex)
        });
        if let Some(t) = &correlation {
            meta.noise_correlation = t
                .estimate(CorrelationSource::Rcorrel)
                .map_err(|m| Error::data(format!("the mock's noise correlation table: {m}")))?;
        }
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
            meta,
        };
        Ok(Mock {
            config: self.config.clone(),
            seed,
            templates: self.template_names(),
            cube,
            truth,
            correlation,
        })
    }

    /// Every spaxel's spectrum and noise sigma with the features that couple spaxels or need
    /// the sigma: spatially correlated noise, sky residuals.
    fn realise_all(&self, seed: u64) -> Result<Vec<(Spectrum, f64)>> {
        let n = self.wave_aa.len();
        struct One {
            nl: (Vec<f64>, Vec<bool>),
            sigma: f64,
            z: Vec<f64>,
            bad: Vec<bool>,
        }
        let ones: Vec<One> = (0..self.geometry.len())
            .into_par_iter()
            .map(|i| {
                if !self.has_data(i) {
                    return Ok(One {
                        nl: (vec![0.0; n], vec![false; n]),
                        sigma: 0.0,
                        z: Vec::new(),
                        bad: Vec::new(),
                    });
                }
                let nl = self.noiseless(i);
                let sigma = self.noise_sigma(&nl.0, &nl.1, self.geometry[i].snr_target)?;
                let (z, bad) = self.white_noise(i, seed);
                Ok(One { nl, sigma, z, bad })
            })
            .collect::<Result<_>>()?;
        let mut ones = ones;
        if let Some(c) = &self.config.noise_correlation {
            let white: Vec<Vec<f64>> = ones.iter_mut().map(|o| std::mem::take(&mut o.z)).collect();
            for (o, z) in ones.iter_mut().zip(c.correlate(&white, self.nx, self.ny)) {
                o.z = z;
            }
        }
        Ok(ones
            .par_iter()
            .enumerate()
            .map(|(i, o)| {
                if o.z.is_empty() || o.sigma <= 0.0 {
                    return (self.assemble(i, &o.nl, 0.0, &[], &[], None), 0.0);
                }
                let sky = self.sky_residual(i, seed, o.sigma);
                (
                    self.assemble(i, &o.nl, o.sigma, &o.z, &o.bad, sky.as_deref()),
                    o.sigma,
                )
            })
            .collect())
    }

    /// Spectral resolution on the observed grid (R is unchanged by redshift), from the centre
    /// template, when it has one.
    fn specres(&self) -> Option<Vec<f64>> {
        let t = self.first_template();
        t.specres.as_ref()?;
        let z1 = 1.0 + self.config.redshift;
        self.wave_aa.iter().map(|w| t.specres_at(w / z1)).collect()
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
