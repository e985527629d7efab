//! Absolute redshifts: the pairwise estimator between a spectrum and a rest-frame template.
//!
//! `cz` is c·z with 1 + z = λ_obs / λ_rest (the MaNGA DAP's convention; pPXF's V = c ln(1+z)
//! differs by hundreds of km/s at z = 0.05). With A = the template (rest frame) and B = the
//! spectrum, the pair estimate dv = v_B − v_A, defined by λ_B/λ_A = 1 + dv/c, *is* cz.
//!
//! Steps of [`measure_cz`]:
//! 1. The template is prepared with no line mask and weights for a per-pixel S/N of
//!    [`RedshiftConfig::template_snr`] (it is noiseless; its own ivar, if any, is ignored), and
//!    smoothed like any spectrum.
//! 2. Wide scan: one correlation over the whole overlap (smoothed template shifted against the
//!    raw spectrum, weights 1/σ² of the spectrum) on a grid of `wide_step_kms` over
//!    `[cz_min_kms, cz_max_kms]`; the spectrum here has the sky lines masked, and the gas lines
//!    at `z_guess` if one is given. Its highest peak gives cz₀ (a peak at either end of the
//!    range rejects the spectrum).
//! 3. Refinement: the spectrum is re-prepared with the gas lines masked at z = cz₀/c (masks
//!    move with the redshift: they are applied at the current estimate and iterated), and the
//!    full 4-bin mirror estimator runs over cz₀ ± `refine_range_kms`. If the result moved by
//!    more than `remask_tol_kms`, the mask is rebuilt there and the estimator run again
//!    (at most `max_iter` times).
//! 4. Status "ok" when the estimator fits (≥ 2 bins pass), else "rejected" with the reason.

use super::{brent_min, estimate_pair, prepare, PairConfig, PairEstimate, Prepared};
use crate::consts::C_KMS;
use crate::smooth::SmoothConfig;
use crate::spectrum::lines::{LineMask, LineMaskConfig};
use crate::Spectrum;

/// Settings of the redshift measurement.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RedshiftConfig {
    /// Lower end of the wide scan, cz in km/s. Default 0.
    pub cz_min_kms: f64,
    /// Upper end of the wide scan, cz in km/s. Default 30000.
    pub cz_max_kms: f64,
    /// Step of the wide scan, km/s. Default 25.
    pub wide_step_kms: f64,
    /// Fewest overlapping pixels for a wide-scan trial. Default 500.
    pub wide_min_pixels: usize,
    /// Half-width of the refinement search around the wide-scan peak, km/s. Default 500.
    pub refine_range_kms: f64,
    /// Re-mask and re-estimate when the estimate moves by more than this, km/s. Default 30.
    pub remask_tol_kms: f64,
    /// Maximum number of refinement passes. Default 3.
    pub max_iter: usize,
    /// Per-pixel S/N given to the noiseless template (its weights are (snr / median|F|)²).
    /// Default 1000.
    pub template_snr: f64,
    /// A first redshift guess (e.g. the file's Z) for the gas mask of the wide scan; `None`
    /// (default) = the wide scan masks sky lines only.
    pub z_guess: Option<f64>,
    /// The smoother for both spectra. Default: the paper's iterative smoothing.
    pub smooth: SmoothConfig,
    /// The line mask (applied to the spectrum, not the template). Default: gas and sky.
    pub mask: LineMaskConfig,
    /// Mask nothing (`--no-line-mask`). Default false.
    pub no_line_mask: bool,
    /// The pair estimator's settings for the refinement; its `center_kms` and `range_kms`
    /// are set by the measurement. Default: [`PairConfig::default`].
    pub pair: PairConfig,
}

impl Default for RedshiftConfig {
    fn default() -> Self {
        RedshiftConfig {
            cz_min_kms: 0.0,
            cz_max_kms: 30000.0,
            wide_step_kms: 25.0,
            wide_min_pixels: 500,
            refine_range_kms: 500.0,
            remask_tol_kms: 30.0,
            max_iter: 3,
            template_snr: 1000.0,
            z_guess: None,
            smooth: SmoothConfig::default(),
            mask: LineMaskConfig::default(),
            no_line_mask: false,
            pair: PairConfig::default(),
        }
    }
}

/// Outcome of one spectrum.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RedshiftResult {
    /// Index of the spectrum in its file (0 for a single spectrum).
    pub index: usize,
    /// cz, km/s (1 + z = λ_obs/λ_rest); NaN when rejected.
    pub cz_kms: f64,
    /// Standard deviation of the passing bin estimates, km/s; NaN when rejected.
    pub sigma_kms: f64,
    /// "ok" or "rejected".
    pub status: String,
    /// Why it was rejected (empty when ok).
    pub reason: String,
    /// Bins passing the criterion in the final estimate.
    pub n_bins_pass: usize,
    /// Highest correlation of the wide scan (NaN if none).
    pub wide_r: f64,
    /// cz at the wide-scan peak, km/s (NaN if none).
    pub wide_cz_kms: f64,
    /// The final pair estimate (template = A, spectrum = B), when one was made.
    pub estimate: Option<PairEstimate>,
}

impl RedshiftResult {
    fn rejected(reason: impl Into<String>) -> Self {
        RedshiftResult {
            index: 0,
            cz_kms: f64::NAN,
            sigma_kms: f64::NAN,
            status: "rejected".into(),
            reason: reason.into(),
            n_bins_pass: 0,
            wide_r: f64::NAN,
            wide_cz_kms: f64::NAN,
            estimate: None,
        }
    }
}

/// Prepare the template: no mask, weights for S/N `snr` per pixel.
pub fn prepare_template(template: &Spectrum, cfg: &RedshiftConfig) -> crate::Result<Prepared> {
    let mut t = template.clone();
    let mut absf: Vec<f64> = t
        .flux
        .iter()
        .zip(&t.good)
        .filter(|(f, &g)| g && f.is_finite())
        .map(|(f, _)| f.abs())
        .collect();
    if absf.is_empty() {
        return Err(crate::Error::data("the template has no good pixel"));
    }
    absf.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let med = absf[absf.len() / 2];
    if !(med > 0.0) {
        return Err(crate::Error::data("the template's median flux is zero"));
    }
    let w = (cfg.template_snr / med).powi(2);
    for i in 0..t.len() {
        t.ivar[i] = if t.good[i] && t.flux[i].is_finite() {
            w
        } else {
            0.0
        };
    }
    prepare(&t, &cfg.smooth, &LineMask::none())
}

fn mask_at(z: Option<f64>, cfg: &RedshiftConfig) -> LineMask {
    if cfg.no_line_mask {
        return LineMask::none();
    }
    match z {
        Some(z) => LineMask::with_config(z, &cfg.mask),
        None => LineMask::with_config(f64::NAN, &cfg.mask), // gas lines need a z: sky only
    }
}

/// The wide scan: (cz at the best grid point refined, r there, at_edge).
fn wide_scan(tpl: &Prepared, spec: &Prepared, cfg: &RedshiftConfig) -> Option<(f64, f64, bool)> {
    let lo = spec.wave_aa[0];
    let hi = spec.wave_aa[spec.len() - 1] * (1.0 + 1e-9);
    let ng = ((cfg.cz_max_kms - cfg.cz_min_kms) / cfg.wide_step_kms).ceil() as usize + 1;
    let step = (cfg.cz_max_kms - cfg.cz_min_kms) / (ng - 1) as f64;
    let mut best = (f64::NEG_INFINITY, usize::MAX);
    let r_at = |cz: f64| super::correlation(tpl, spec, lo, hi, cz, cfg.wide_min_pixels);
    for g in 0..ng {
        let r = r_at(cfg.cz_min_kms + g as f64 * step);
        if r.is_finite() && r > best.0 {
            best = (r, g);
        }
    }
    let (rb, g) = best;
    if g == usize::MAX {
        return None;
    }
    let x0 = cfg.cz_min_kms + g as f64 * step;
    if g == 0 || g == ng - 1 {
        return Some((x0, rb, true));
    }
    let mut f = |cz: f64| {
        let r = r_at(cz);
        if r.is_finite() {
            -r
        } else {
            f64::INFINITY
        }
    };
    let (x, fx) = brent_min(&mut f, x0 - step, x0, x0 + step, -rb, 0.5);
    Some((x, -fx, false))
}

/// Measure cz of `spec` against the rest-frame `template` (see the module docs).
pub fn measure_cz(spec: &Spectrum, template: &Spectrum, cfg: &RedshiftConfig) -> RedshiftResult {
    if spec.n_good() == 0 {
        return RedshiftResult::rejected(
            "no good pixel (every pixel flagged DONOTUSE or ivar = 0)",
        );
    }
    let tpl = match prepare_template(template, cfg) {
        Ok(t) => t,
        Err(e) => return RedshiftResult::rejected(format!("template: {e}")),
    };
    measure_cz_prepared(spec, &tpl, cfg)
}

/// As [`measure_cz`], with the template already prepared by [`prepare_template`].
pub fn measure_cz_prepared(
    spec: &Spectrum,
    tpl: &Prepared,
    cfg: &RedshiftConfig,
) -> RedshiftResult {
    if spec.n_good() == 0 {
        return RedshiftResult::rejected(
            "no good pixel (every pixel flagged DONOTUSE or ivar = 0)",
        );
    }
    let first = match prepare(spec, &cfg.smooth, &mask_at(cfg.z_guess, cfg)) {
        Ok(p) => p,
        Err(e) => return RedshiftResult::rejected(e.to_string()),
    };
    let (cz0, r0, edge) = match wide_scan(tpl, &first, cfg) {
        Some(v) => v,
        None => {
            return RedshiftResult::rejected(
                "the template and spectrum never overlap enough over the cz range",
            )
        }
    };
    if edge {
        let mut r = RedshiftResult::rejected(format!(
            "the wide-scan correlation peaks at the edge of the cz range ({cz0:.0} km/s)"
        ));
        r.wide_r = r0;
        r.wide_cz_kms = cz0;
        return r;
    }
    let mut cz = cz0;
    let mut last: Option<PairEstimate> = None;
    for _ in 0..cfg.max_iter.max(1) {
        let p = match prepare(spec, &cfg.smooth, &mask_at(Some(cz / C_KMS), cfg)) {
            Ok(p) => p,
            Err(e) => return RedshiftResult::rejected(e.to_string()),
        };
        let pc = PairConfig {
            center_kms: cz,
            range_kms: cfg.refine_range_kms,
            ..cfg.pair.clone()
        };
        let est = estimate_pair(tpl, &p, &pc);
        let moved = if est.fit {
            (est.dv_kms - cz).abs()
        } else {
            0.0
        };
        let new_cz = if est.fit { est.dv_kms } else { cz };
        last = Some(est);
        if moved <= cfg.remask_tol_kms {
            break;
        }
        cz = new_cz;
    }
    let est = last.unwrap();
    let mut res = if est.fit {
        RedshiftResult {
            index: 0,
            cz_kms: est.dv_kms,
            sigma_kms: est.sigma_kms,
            status: "ok".into(),
            reason: String::new(),
            n_bins_pass: est.n_bins_pass,
            wide_r: r0,
            wide_cz_kms: cz0,
            estimate: None,
        }
    } else {
        let n_edge = est
            .bins
            .iter()
            .filter(|b| b.at_edge_ab || b.at_edge_ba)
            .count();
        let mut r = RedshiftResult::rejected(format!(
            "only {} of {} bins pass the symmetry criterion (need {}){}",
            est.n_bins_pass,
            est.bins.len(),
            cfg.pair.min_bins_pass,
            if n_edge > 0 {
                format!("; {n_edge} bins peak at the search-range edge")
            } else {
                String::new()
            }
        ));
        r.n_bins_pass = est.n_bins_pass;
        r.wide_r = r0;
        r.wide_cz_kms = cz0;
        r
    };
    res.estimate = Some(est);
    res
}

/// The bundled template used when none is given (an old population, as suits a galaxy centre).
pub const DEFAULT_TEMPLATE: &str = "MaStar-SSP-A09.000-Z+0.00";

/// Read a template spectrum: a bundled template by name
/// ([`crate::templates::BUNDLED_TEMPLATES`]), else any spectrum file
/// [`crate::cube::read`] opens (its first spectrum).
pub fn read_template(name_or_path: &str) -> crate::Result<Spectrum> {
    if crate::templates::is_bundled(name_or_path) {
        return Ok(crate::templates::bundled_cube(name_or_path)?.spectrum(0));
    }
    let path = std::path::Path::new(name_or_path);
    if !path.exists() {
        return Err(crate::Error::input(
            path,
            format!(
                "no such file, and not a bundled template ({})",
                crate::templates::bundled_names()
            ),
        ));
    }
    let cube = crate::cube::read(path)?;
    if cube.nspaxels() != 1 {
        return Err(crate::Error::input(
            path,
            format!(
                "holds {} spectra; a template must hold exactly one",
                cube.nspaxels()
            ),
        ));
    }
    Ok(cube.spectrum(0))
}
