//! Spaxel selection: which spaxels of a cube have enough good pixels to be used, why the
//! others were dropped, and the DER_SNR of each.
//!
//! A pixel counts as good when the cube's `good` flag is set and its flux is finite and its
//! inverse variance finite and > 0 (the readers already guarantee this; it is checked again
//! so that cubes built in code obey the same rule). A spaxel is selected when
//!
//! 1. its number of good pixels is at least [`SelectionConfig::min_good`] of the grid, and
//! 2. its DER_SNR ([`crate::spectrum::snr::der_snr`]) is defined, and
//! 3. that S/N is at least [`SelectionConfig::min_snr`] when such a cut is set.
//!
//! The paper uses spaxels with at least 3780 of MaNGA's 4563 pixels good. velmap expresses
//! that as a fraction of the grid, 3780/4563 = 0.8284, so that the same rule means the same
//! on a MUSE grid (3681 pixels: at least 3050 good) or a trimmed grid; an absolute count can
//! be given instead.

use super::Cube;
use crate::error::{Error, Result};
use crate::spectrum::snr::der_snr_f32;
use rayon::prelude::*;

/// The paper's minimum number of good pixels on the MaNGA grid.
pub const PAPER_MIN_GOOD: usize = 3780;
/// Number of pixels of the MaNGA LOGCUBE grid.
pub const MANGA_NWAVE: usize = 4563;
/// Default minimum fraction of good pixels: 3780 / 4563 = 0.82840...
pub const DEFAULT_MIN_GOOD_FRACTION: f64 = PAPER_MIN_GOOD as f64 / MANGA_NWAVE as f64;

/// Rules for selecting spaxels.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectionConfig {
    /// Minimum fraction of the wavelength grid's pixels that must be good, in [0, 1].
    /// Default 3780/4563 = 0.8284 (the paper's 3780 of MaNGA's 4563). The count required is
    /// `ceil(fraction × nwave)` (3780 on the MaNGA grid).
    pub min_good_fraction: f64,
    /// Minimum number of good pixels; when set it replaces `min_good_fraction`.
    /// Default: unset.
    pub min_good_pixels: Option<usize>,
    /// Minimum DER_SNR of a selected spaxel (dimensionless). Default: unset (no cut).
    pub min_snr: Option<f64>,
}

impl Default for SelectionConfig {
    fn default() -> Self {
        SelectionConfig {
            min_good_fraction: DEFAULT_MIN_GOOD_FRACTION,
            min_good_pixels: None,
            min_snr: None,
        }
    }
}

impl SelectionConfig {
    /// Check the values; a bad value is a configuration error naming the option.
    pub fn validate(&self) -> Result<()> {
        if !(self.min_good_fraction.is_finite() && (0.0..=1.0).contains(&self.min_good_fraction)) {
            return Err(Error::config(format!(
                "min_good_fraction must be between 0 and 1, not {}",
                self.min_good_fraction
            )));
        }
        if let Some(s) = self.min_snr {
            if !s.is_finite() {
                return Err(Error::config(format!(
                    "min_snr must be a finite number, not {s}"
                )));
            }
        }
        Ok(())
    }

    /// The number of good pixels required on a grid of `nwave` pixels (at least 1).
    pub fn min_good(&self, nwave: usize) -> usize {
        match self.min_good_pixels {
            Some(n) => n.max(1),
            // The small allowance keeps 3780/4563 × 4563 from rounding up to 3781.
            None => {
                ((self.min_good_fraction * nwave as f64 - 1e-9)
                    .ceil()
                    .max(1.0)) as usize
            }
        }
    }
}

/// Why a spaxel was not selected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RejectReason {
    /// Not one good pixel (e.g. outside the IFU footprint, or all DONOTUSE).
    NoGoodPixels,
    /// Some good pixels, but fewer than the minimum.
    TooFewGoodPixels,
    /// DER_SNR undefined: no three good pixels two apart, or zero noise (constant spectrum).
    SnrUndefined,
    /// DER_SNR below `min_snr`.
    BelowMinSnr,
}

impl RejectReason {
    /// A phrase for reports.
    pub fn describe(&self) -> &'static str {
        match self {
            RejectReason::NoGoodPixels => "no good pixel",
            RejectReason::TooFewGoodPixels => "too few good pixels",
            RejectReason::SnrUndefined => "S/N undefined",
            RejectReason::BelowMinSnr => "S/N below the minimum",
        }
    }
}

/// Number of spaxels rejected for each reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RejectionCounts {
    pub no_good_pixels: usize,
    pub too_few_good_pixels: usize,
    pub snr_undefined: usize,
    pub below_min_snr: usize,
}

impl RejectionCounts {
    /// All rejected spaxels.
    pub fn total(&self) -> usize {
        self.no_good_pixels + self.too_few_good_pixels + self.snr_undefined + self.below_min_snr
    }
    fn add(&mut self, r: RejectReason) {
        match r {
            RejectReason::NoGoodPixels => self.no_good_pixels += 1,
            RejectReason::TooFewGoodPixels => self.too_few_good_pixels += 1,
            RejectReason::SnrUndefined => self.snr_undefined += 1,
            RejectReason::BelowMinSnr => self.below_min_snr += 1,
        }
    }
}

/// A selected spaxel.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SelectedSpaxel {
    /// Flat spaxel index, `y * nx + x`.
    pub index: usize,
    pub x: usize,
    pub y: usize,
    /// Number of good pixels.
    pub n_good: usize,
    /// DER_SNR over the good pixels.
    pub snr: f64,
}

/// A rejected spaxel and why.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RejectedSpaxel {
    pub index: usize,
    pub x: usize,
    pub y: usize,
    pub n_good: usize,
    /// DER_SNR when defined.
    pub snr: Option<f64>,
    pub reason: RejectReason,
}

/// The outcome of [`select`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Selection {
    /// Good pixels a spaxel needed.
    pub min_good: usize,
    /// Pixels per spectrum.
    pub nwave: usize,
    /// Selected spaxels, in flat-index order.
    pub spaxels: Vec<SelectedSpaxel>,
    /// Counts of rejected spaxels by reason.
    pub rejected: RejectionCounts,
    /// Every rejected spaxel, in flat-index order.
    pub rejections: Vec<RejectedSpaxel>,
}

impl Selection {
    /// Number of spaxels examined.
    pub fn n_total(&self) -> usize {
        self.spaxels.len() + self.rejections.len()
    }
}

/// Number of good pixels of spaxel `i` (flag set, flux finite, ivar finite and > 0).
pub fn n_good(cube: &Cube, i: usize) -> usize {
    let (f, v, g) = (cube.flux_of(i), cube.ivar_of(i), cube.good_of(i));
    (0..f.len())
        .filter(|&k| g[k] && f[k].is_finite() && v[k].is_finite() && v[k] > 0.0)
        .count()
}

/// Select the usable spaxels of `cube` (see the module docs). Spaxels are examined in
/// parallel; the result does not depend on the thread count.
pub fn select(cube: &Cube, cfg: &SelectionConfig) -> Result<Selection> {
    cfg.validate()?;
    let nw = cube.nwave();
    let min_good = cfg.min_good(nw);
    let per: Vec<(usize, Option<f64>, Option<RejectReason>)> = (0..cube.nspaxels())
        .into_par_iter()
        .map(|i| {
            let (f, v, g) = (cube.flux_of(i), cube.ivar_of(i), cube.good_of(i));
            let ok: Vec<bool> = (0..nw)
                .map(|k| g[k] && f[k].is_finite() && v[k].is_finite() && v[k] > 0.0)
                .collect();
            let n = ok.iter().filter(|&&b| b).count();
            if n == 0 {
                return (0, None, Some(RejectReason::NoGoodPixels));
            }
            let snr = der_snr_f32(f, &ok);
            let reason = if n < min_good {
                Some(RejectReason::TooFewGoodPixels)
            } else if snr.is_none() {
                Some(RejectReason::SnrUndefined)
            } else if cfg.min_snr.is_some_and(|m| snr.unwrap() < m) {
                Some(RejectReason::BelowMinSnr)
            } else {
                None
            };
            (n, snr, reason)
        })
        .collect();
    let mut sel = Selection {
        min_good,
        nwave: nw,
        spaxels: Vec::new(),
        rejected: RejectionCounts::default(),
        rejections: Vec::new(),
    };
    for (i, (n, snr, reason)) in per.into_iter().enumerate() {
        let (x, y) = cube.xy(i);
        match reason {
            None => sel.spaxels.push(SelectedSpaxel {
                index: i,
                x,
                y,
                n_good: n,
                snr: snr.unwrap_or(f64::NAN),
            }),
            Some(r) => {
                sel.rejected.add(r);
                sel.rejections.push(RejectedSpaxel {
                    index: i,
                    x,
                    y,
                    n_good: n,
                    snr,
                    reason: r,
                });
            }
        }
    }
    Ok(sel)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cube::{CubeKind, CubeMeta, WaveMedium};

    /// 5 spaxels of 100 pixels: 0 all good, 1 no good pixel, 2 with 50 good, 3 constant
    /// flux (S/N undefined), 4 all good but noisy (low S/N).
    fn cube() -> Cube {
        let nw = 100;
        let mut flux = Vec::new();
        let mut good = Vec::new();
        for s in 0..5 {
            for k in 0..nw {
                let ripple = if k % 3 == 0 { 1.0 } else { 0.0 };
                flux.push(match s {
                    3 => 10.0,
                    4 => 1.0 + 20.0 * ripple,
                    _ => 100.0 + ripple,
                });
                good.push(match s {
                    1 => false,
                    2 => k < 50,
                    _ => true,
                });
            }
        }
        Cube {
            kind: CubeKind::SpectrumRows,
            nx: 5,
            ny: 1,
            wave_aa: (0..nw).map(|k| 4000.0 + k as f64).collect(),
            medium: WaveMedium::Vacuum,
            ivar: vec![1.0; 5 * nw],
            flux,
            good,
            specres: None,
            meta: CubeMeta::default(),
        }
    }

    #[test]
    fn every_rejection_reason_is_counted() {
        let c = cube();
        let sel = select(&c, &SelectionConfig::default()).unwrap();
        assert_eq!(sel.min_good, 83); // ceil(0.8284 × 100)
        let idx: Vec<usize> = sel.spaxels.iter().map(|s| s.index).collect();
        assert_eq!(idx, vec![0, 4]);
        assert_eq!(
            sel.rejected,
            RejectionCounts {
                no_good_pixels: 1,
                too_few_good_pixels: 1,
                snr_undefined: 1,
                below_min_snr: 0
            }
        );
        let r: Vec<(usize, RejectReason)> =
            sel.rejections.iter().map(|r| (r.index, r.reason)).collect();
        assert_eq!(
            r,
            vec![
                (1, RejectReason::NoGoodPixels),
                (2, RejectReason::TooFewGoodPixels),
                (3, RejectReason::SnrUndefined)
            ]
        );
        assert_eq!(sel.rejections[1].n_good, 50);
        // Spaxel 0: signal 100.33 (median of 100 / 101 values, 34 of them 101 -> 100),
        // second differences |2F_i - F_{i-2} - F_{i+2}| are 0, 1 or 2 with median 1.
        assert!(sel.spaxels[0].snr > 100.0);
        let cut = SelectionConfig {
            min_snr: Some(5.0),
            ..Default::default()
        };
        let sel = select(&c, &cut).unwrap();
        assert_eq!(sel.spaxels.len(), 1);
        assert_eq!(sel.rejected.below_min_snr, 1);
        let loose = SelectionConfig {
            min_good_pixels: Some(50),
            ..Default::default()
        };
        assert_eq!(select(&c, &loose).unwrap().spaxels.len(), 3);
    }

    #[test]
    fn paper_threshold_on_the_manga_grid_is_3780() {
        let c = SelectionConfig::default();
        assert_eq!(c.min_good(4563), 3780);
        assert_eq!(c.min_good(3681), 3050); // 0.82840 × 3681 = 3049.3 -> 3050
        let c = SelectionConfig {
            min_good_pixels: Some(100),
            ..Default::default()
        };
        assert_eq!(c.min_good(4563), 100);
        assert!(SelectionConfig {
            min_good_fraction: 1.5,
            ..Default::default()
        }
        .validate()
        .is_err());
    }
}
