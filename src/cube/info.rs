//! What `velmap info` reports about a file: what was read, the wavelength grid, the identity
//! in its headers, which spaxels would be used and why the others would not, and the S/N
//! distribution. [`InfoReport`] serialises to JSON (`velmap info --json`) and prints as text.

use super::select::{select, RejectReason, RejectedSpaxel, RejectionCounts, SelectionConfig};
use super::write::{sampling_with_tolerance, Sampling};
use super::{Cube, CubeKind, WaveMedium};
use crate::consts::C_KMS;
use crate::error::Result;
use std::fmt;

/// Relative step tolerance for describing a grid as log-uniform or linear (text files
/// print wavelengths to a few decimals).
pub const SAMPLING_TOLERANCE: f64 = 1e-3;
/// Cubes with at most this many spaxels are listed spaxel by spaxel.
pub const LIST_SPAXELS_UP_TO: usize = 64;
/// For larger cubes, at most this many rejected spaxels are listed.
pub const LIST_REJECTED_UP_TO: usize = 20;

/// The report of `velmap info`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct InfoReport {
    pub path: String,
    pub kind: CubeKind,
    pub nx: usize,
    pub ny: usize,
    pub nwave: usize,
    pub nspaxels: usize,
    pub wavelength: WaveInfo,
    pub identity: Identity,
    /// Spectral resolution R = λ/FWHM over the grid, when the file gives it.
    pub specres: Option<Range>,
    /// The spatial correlation of the noise (`RCORREL` …, else the Westfall et al. 2019 length).
    pub noise_correlation: super::correlation::SpatialCorrelation,
    /// Fraction of all pixels of the cube that are good.
    pub good_pixel_fraction: f64,
    pub selection: SelectionInfo,
    /// DER_SNR quantiles over the selected spaxels (`None` when none is selected).
    pub snr: Option<Quantiles>,
    /// Every spaxel, when there are at most [`LIST_SPAXELS_UP_TO`].
    pub spaxels: Vec<SpaxelLine>,
    /// The first [`LIST_REJECTED_UP_TO`] spaxels of a larger cube rejected for a reason other
    /// than having no good pixel at all.
    pub rejected_examples: Vec<RejectedSpaxel>,
}

/// The wavelength grid.
#[derive(Debug, Clone, serde::Serialize)]
pub struct WaveInfo {
    pub min_aa: f64,
    pub max_aa: f64,
    pub medium: WaveMedium,
    pub sampling: Sampling,
    /// Velocity step per pixel, c·ln(λ_{i+1}/λ_i) km/s: median, smallest, largest.
    pub kms_per_pixel: f64,
    pub kms_per_pixel_min: f64,
    pub kms_per_pixel_max: f64,
}

/// Header identity.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Identity {
    pub object: Option<String>,
    pub ra_deg: Option<f64>,
    pub dec_deg: Option<f64>,
    pub bunit: Option<String>,
    pub redshift: Option<f64>,
    /// Whether a spatial WCS was found.
    pub spatial_wcs: bool,
}

/// Smallest, median and largest of a quantity.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Range {
    pub min: f64,
    pub median: f64,
    pub max: f64,
}

/// Quantiles (linear interpolation between order statistics).
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Quantiles {
    pub n: usize,
    pub min: f64,
    pub p10: f64,
    pub p25: f64,
    pub median: f64,
    pub p75: f64,
    pub p90: f64,
    pub max: f64,
}

/// Selection summary.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SelectionInfo {
    pub config: SelectionConfig,
    /// Good pixels a spaxel needed.
    pub min_good: usize,
    pub n_selected: usize,
    pub n_rejected: usize,
    pub rejected: RejectionCounts,
}

/// One spaxel of a small cube.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SpaxelLine {
    pub index: usize,
    pub x: usize,
    pub y: usize,
    pub n_good: usize,
    pub snr: Option<f64>,
    pub selected: bool,
    pub reason: Option<RejectReason>,
    /// The redshift the file gives for this spaxel (DAP test spectra's Z), if any.
    pub redshift: Option<f64>,
}

/// Quantile `q` in [0, 1] of sorted values (linear interpolation, as numpy's default).
pub fn quantile_sorted(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let h = q * (v.len() - 1) as f64;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(v.len() - 1);
    v[lo] + (h - lo as f64) * (v[hi] - v[lo])
}

fn quantiles(mut v: Vec<f64>) -> Option<Quantiles> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |p| quantile_sorted(&v, p);
    Some(Quantiles {
        n: v.len(),
        min: v[0],
        p10: q(0.1),
        p25: q(0.25),
        median: q(0.5),
        p75: q(0.75),
        p90: q(0.9),
        max: v[v.len() - 1],
    })
}

/// Build the report for `cube` with selection rules `cfg`.
pub fn info(cube: &Cube, cfg: &SelectionConfig) -> Result<InfoReport> {
    let sel = select(cube, cfg)?;
    let w = &cube.wave_aa;
    let mut steps: Vec<f64> = w.windows(2).map(|p| C_KMS * (p[1] / p[0]).ln()).collect();
    steps.sort_by(f64::total_cmp);
    let wavelength = WaveInfo {
        min_aa: w[0],
        max_aa: w[w.len() - 1],
        medium: cube.medium,
        sampling: sampling_with_tolerance(w, SAMPLING_TOLERANCE),
        kms_per_pixel: if steps.is_empty() {
            f64::NAN
        } else {
            quantile_sorted(&steps, 0.5)
        },
        kms_per_pixel_min: steps.first().copied().unwrap_or(f64::NAN),
        kms_per_pixel_max: steps.last().copied().unwrap_or(f64::NAN),
    };
    let specres = cube.specres.as_ref().and_then(|s| {
        let mut v: Vec<f64> = s
            .iter()
            .copied()
            .filter(|x| x.is_finite() && *x > 0.0)
            .collect();
        v.sort_by(f64::total_cmp);
        (!v.is_empty()).then(|| Range {
            min: v[0],
            median: quantile_sorted(&v, 0.5),
            max: v[v.len() - 1],
        })
    });
    let ngood = cube.good.iter().filter(|&&g| g).count();
    let mut spaxels = Vec::new();
    if cube.nspaxels() <= LIST_SPAXELS_UP_TO {
        for s in &sel.spaxels {
            spaxels.push(SpaxelLine {
                index: s.index,
                x: s.x,
                y: s.y,
                n_good: s.n_good,
                snr: Some(s.snr),
                selected: true,
                reason: None,
                redshift: None,
            });
        }
        for r in &sel.rejections {
            spaxels.push(SpaxelLine {
                index: r.index,
                x: r.x,
                y: r.y,
                n_good: r.n_good,
                snr: r.snr,
                selected: false,
                reason: Some(r.reason),
                redshift: None,
            });
        }
        spaxels.sort_by_key(|s| s.index);
        for s in &mut spaxels {
            s.redshift = cube.meta.spaxel_redshift.get(s.index).copied();
        }
    }
    // Spaxels without any good pixel (outside the footprint, dead fibres) are only counted;
    // the examples are the informative rejections.
    let rejected_examples = if cube.nspaxels() > LIST_SPAXELS_UP_TO {
        sel.rejections
            .iter()
            .filter(|r| r.reason != RejectReason::NoGoodPixels)
            .take(LIST_REJECTED_UP_TO)
            .copied()
            .collect()
    } else {
        Vec::new()
    };
    Ok(InfoReport {
        path: cube.meta.path.clone(),
        kind: cube.kind,
        nx: cube.nx,
        ny: cube.ny,
        nwave: cube.nwave(),
        nspaxels: cube.nspaxels(),
        wavelength,
        identity: Identity {
            object: cube.meta.object.clone(),
            ra_deg: cube.meta.ra_deg,
            dec_deg: cube.meta.dec_deg,
            bunit: cube.meta.bunit.clone(),
            redshift: cube.meta.redshift,
            spatial_wcs: !cube.meta.spatial_wcs.is_empty(),
        },
        specres,
        noise_correlation: cube.meta.noise_correlation.clone(),
        good_pixel_fraction: if cube.good.is_empty() {
            0.0
        } else {
            ngood as f64 / cube.good.len() as f64
        },
        selection: SelectionInfo {
            config: cfg.clone(),
            min_good: sel.min_good,
            n_selected: sel.spaxels.len(),
            n_rejected: sel.rejections.len(),
            rejected: sel.rejected,
        },
        snr: quantiles(sel.spaxels.iter().map(|s| s.snr).collect()),
        spaxels,
        rejected_examples,
    })
}

fn kind_text(k: CubeKind) -> &'static str {
    match k {
        CubeKind::MangaLogcube => "MaNGA DRP LOGCUBE",
        CubeKind::MuseCube => "MUSE-style cube (DATA/STAT/DQ)",
        CubeKind::SpectrumRows => "spectra as rows (MaNGA DAP test-spectra layout)",
        CubeKind::TextSpectrum => "text spectrum",
        CubeKind::Template => "template spectrum (1-D, e.g. MaStar SSP)",
    }
}

fn opt<T: fmt::Display>(v: &Option<T>) -> String {
    v.as_ref()
        .map(|x| x.to_string())
        .unwrap_or_else(|| "-".into())
}

impl fmt::Display for InfoReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "file        {}", self.path)?;
        writeln!(f, "kind        {}", kind_text(self.kind))?;
        let what = if self.nspaxels == 1 {
            "spectrum"
        } else if matches!(self.kind, CubeKind::SpectrumRows) {
            "spectra"
        } else {
            "spaxels"
        };
        writeln!(
            f,
            "dimensions  {} × {} = {} {what}, {} wavelength pixels",
            self.nx, self.ny, self.nspaxels, self.nwave
        )?;
        let w = &self.wavelength;
        let samp = match w.sampling {
            Sampling::Log { dlnl } => format!(
                "log-uniform, Δlog10 λ = {:.4e}",
                dlnl / std::f64::consts::LN_10
            ),
            Sampling::Linear { step_aa } => format!("linear, Δλ = {step_aa:.4} Å"),
            Sampling::Irregular => "irregular".to_string(),
        };
        let med = match w.medium {
            WaveMedium::Vacuum => "vacuum",
            WaveMedium::Air => "air",
        };
        writeln!(
            f,
            "wavelength  {:.3} .. {:.3} Å ({med}), {samp}",
            w.min_aa, w.max_aa
        )?;
        if (w.kms_per_pixel_max - w.kms_per_pixel_min).abs() < 1e-3 * w.kms_per_pixel.abs() {
            writeln!(f, "sampling    {:.2} km/s per pixel", w.kms_per_pixel)?;
        } else {
            writeln!(
                f,
                "sampling    {:.2} km/s per pixel (median; {:.2} .. {:.2})",
                w.kms_per_pixel, w.kms_per_pixel_min, w.kms_per_pixel_max
            )?;
        }
        if let Some(r) = &self.specres {
            writeln!(
                f,
                "resolution  R = {:.0} .. {:.0} (median {:.0})",
                r.min, r.max, r.median
            )?;
        }
        let id = &self.identity;
        writeln!(
            f,
            "identity    object {}, RA {}, Dec {}, unit {}, z {}, spatial WCS {}",
            opt(&id.object),
            opt(&id.ra_deg.map(|v| format!("{v:.6}"))),
            opt(&id.dec_deg.map(|v| format!("{v:.6}"))),
            opt(&id.bunit),
            opt(&id.redshift),
            if id.spatial_wcs { "yes" } else { "no" }
        )?;
        if matches!(self.kind, CubeKind::MangaLogcube | CubeKind::MuseCube) {
            let c = &self.noise_correlation;
            writeln!(
                f,
                "correlation L = {:.3} spaxels ({}): edges and patches ≥ {} spaxels apart, anchors ≥ {} out",
                c.length_spaxels,
                c.source.name(),
                c.independent_distance(),
                c.anchor_distance()
            )?;
            let measured = match c.measured_adjacent_rho {
                Some(r) => {
                    format!(", adjacent spaxels' noise rho {r:.2} measured from the spectra")
                }
                None => String::new(),
            };
            writeln!(
                f,
                "noise {} between spaxels{measured}",
                if c.correlated() {
                    "correlated"
                } else {
                    "independent"
                },
            )?;
        }
        writeln!(
            f,
            "good pixels {:.1}% of all",
            100.0 * self.good_pixel_fraction
        )?;
        let s = &self.selection;
        let rule = match s.config.min_good_pixels {
            Some(n) => format!("at least {n} good pixels"),
            None => format!(
                "at least {} good pixels ({:.4} of {})",
                s.min_good, s.config.min_good_fraction, self.nwave
            ),
        };
        let snr_rule = s
            .config
            .min_snr
            .map(|m| format!(", DER_SNR ≥ {m}"))
            .unwrap_or_default();
        writeln!(
            f,
            "selection   {} of {} {what} selected ({rule}{snr_rule})",
            s.n_selected, self.nspaxels
        )?;
        let r = &s.rejected;
        if s.n_rejected > 0 {
            let mut parts = Vec::new();
            for (n, reason) in [
                (r.no_good_pixels, RejectReason::NoGoodPixels),
                (r.too_few_good_pixels, RejectReason::TooFewGoodPixels),
                (r.snr_undefined, RejectReason::SnrUndefined),
                (r.below_min_snr, RejectReason::BelowMinSnr),
            ] {
                if n > 0 {
                    parts.push(format!("{n} {}", reason.describe()));
                }
            }
            writeln!(f, "rejected    {} ({})", s.n_rejected, parts.join(", "))?;
        }
        if let Some(q) = self.snr.as_ref().filter(|q| q.n == 1) {
            writeln!(f, "DER_SNR     {:.1}", q.median)?;
        } else if let Some(q) = &self.snr {
            writeln!(
                f,
                "DER_SNR     min {:.1}  10% {:.1}  25% {:.1}  median {:.1}  75% {:.1}  90% {:.1}  max {:.1}  (selected {what})",
                q.min, q.p10, q.p25, q.median, q.p75, q.p90, q.max
            )?;
        }
        if !self.spaxels.is_empty() {
            writeln!(f)?;
            let has_z = self.spaxels.iter().any(|s| s.redshift.is_some());
            writeln!(
                f,
                "{:>5} {:>4} {:>4} {:>7} {:>8}{}  status",
                "index",
                "x",
                "y",
                "n_good",
                "DER_SNR",
                if has_z { "        z" } else { "" }
            )?;
            for s in &self.spaxels {
                let snr = s
                    .snr
                    .map(|v| format!("{v:.1}"))
                    .unwrap_or_else(|| "-".into());
                let z = if has_z {
                    s.redshift
                        .map(|z| format!(" {z:>8.5}"))
                        .unwrap_or_else(|| format!(" {:>8}", "-"))
                } else {
                    String::new()
                };
                let status = match s.reason {
                    None => "selected".to_string(),
                    Some(r) => format!("rejected: {}", r.describe()),
                };
                writeln!(
                    f,
                    "{:>5} {:>4} {:>4} {:>7} {:>8}{z}  {status}",
                    s.index, s.x, s.y, s.n_good, snr
                )?;
            }
        }
        if !self.rejected_examples.is_empty() {
            writeln!(f)?;
            writeln!(
                f,
                "first rejected spaxels that have data (x, y: good pixels, reason):"
            )?;
            for r in &self.rejected_examples {
                writeln!(
                    f,
                    "  ({}, {}): {}, {}",
                    r.x,
                    r.y,
                    r.n_good,
                    r.reason.describe()
                )?;
            }
        }
        Ok(())
    }
}
