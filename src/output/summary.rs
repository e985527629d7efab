//! The JSON summary of a local map (`summary.json`) and the pass-fraction statistics the
//! paper's figures show (Figs. gapsv2 and dfxb).

use crate::cube::CubeMeta;
use crate::technique::LocalMap;

/// Counts of selected spaxels in one unit S/N bin `[lo, lo + 1)`.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SnrBin {
    /// Lower edge of the bin, DER_SNR.
    pub snr_lo: f64,
    /// Selected spaxels in the bin (the reference excluded).
    pub n: usize,
    /// Of them, fit (at least two bins passing, and the anchor chain fit).
    pub n_fit: usize,
    /// `n_fit / n`.
    pub fit_fraction: f64,
    /// Spaxels by number of bins passing in their own pair: entry k = k bins passed.
    pub by_bins_passed: Vec<usize>,
}

/// Fraction of spaxels fit at S/N ≥ T, for integer thresholds T (Fig. dfxb, left).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CumulativePass {
    pub snr_min: f64,
    pub n: usize,
    pub fit_fraction: f64,
}

/// Pass statistics by S/N: per unit bin and cumulative above each threshold.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PassStats {
    /// Fit fraction over all selected spaxels except the reference.
    pub fit_fraction: f64,
    pub per_snr_bin: Vec<SnrBin>,
    pub cumulative: Vec<CumulativePass>,
}

/// Pass statistics of `map` (the reference spaxel is left out: it is fit by definition).
pub fn pass_stats(map: &LocalMap) -> PassStats {
    let nb = map.config.pair.n_bins;
    let items: Vec<(f64, bool, usize)> = map
        .spaxels
        .iter()
        .enumerate()
        .filter(|(i, s)| *i != map.reference && s.snr.is_finite())
        .map(|(_, s)| (s.snr, s.fit, s.n_bins_pass.min(nb)))
        .collect();
    let max_snr = items.iter().map(|t| t.0).fold(0.0_f64, f64::max);
    let nbins = (max_snr.floor() as usize + 1).min(10_000);
    let mut per: Vec<SnrBin> = (0..nbins)
        .map(|k| SnrBin {
            snr_lo: k as f64,
            n: 0,
            n_fit: 0,
            fit_fraction: f64::NAN,
            by_bins_passed: vec![0; nb + 1],
        })
        .collect();
    for &(snr, fit, nbp) in &items {
        let k = (snr.max(0.0).floor() as usize).min(nbins - 1);
        per[k].n += 1;
        per[k].n_fit += fit as usize;
        per[k].by_bins_passed[nbp] += 1;
    }
    for b in per.iter_mut() {
        b.fit_fraction = frac(b.n_fit, b.n);
    }
    let cumulative = (0..nbins)
        .map(|k| {
            let t = k as f64;
            let sel: Vec<&(f64, bool, usize)> = items.iter().filter(|i| i.0 >= t).collect();
            CumulativePass {
                snr_min: t,
                n: sel.len(),
                fit_fraction: frac(sel.iter().filter(|i| i.1).count(), sel.len()),
            }
        })
        .collect();
    PassStats {
        fit_fraction: frac(items.iter().filter(|i| i.1).count(), items.len()),
        per_snr_bin: per,
        cumulative,
    }
}

fn frac(a: usize, b: usize) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

/// `summary.json` of a local map.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MapSummary<'a> {
    pub velmap_version: &'static str,
    pub input: &'a CubeMeta,
    pub settings: &'a crate::technique::MapConfig,
    pub nx: usize,
    pub ny: usize,
    /// Spaxels in the grid, selected, rejected (by reason), fit.
    pub n_spaxels: usize,
    pub n_selected: usize,
    pub rejected: &'a crate::cube::select::RejectionCounts,
    pub n_fit: usize,
    pub n_pairs: usize,
    pub reference_xy: (usize, usize),
    pub reference_snr: f64,
    pub redshift: Option<f64>,
    pub redshift_source: crate::technique::map::RedshiftSource,
    pub pa_deg: Option<f64>,
    /// Where the PA came from (`given`, `light`, `kinematic`, `not-needed`).
    pub pa_source: crate::technique::map::PaSource,
    /// The kinematic PA (receding side, degrees east of north), centre (spaxels) and rotation
    /// S/N of the first-pass velocity field, when measured.
    pub kinematic: Option<crate::technique::kinematics::KinematicFit>,
    pub white_light: Option<crate::technique::geometry::Moments>,
    pub anchors: &'a [crate::technique::Anchor],
    pub pass: PassStats,
    pub timings: &'a crate::technique::map::MapTimings,
    pub threads: usize,
    pub warnings: &'a [String],
}

/// Build the summary of `map` computed from a cube with header facts `meta`.
pub fn map_summary<'a>(map: &'a LocalMap, meta: &'a CubeMeta) -> MapSummary<'a> {
    let r = &map.spaxels[map.reference];
    MapSummary {
        velmap_version: env!("CARGO_PKG_VERSION"),
        input: meta,
        settings: &map.config,
        nx: map.nx,
        ny: map.ny,
        n_spaxels: map.nx * map.ny,
        n_selected: map.spaxels.len(),
        rejected: &map.selection.rejected,
        n_fit: map.n_fit(),
        n_pairs: map.pairs.len(),
        reference_xy: (r.x, r.y),
        reference_snr: r.snr,
        redshift: map.redshift,
        redshift_source: map.redshift_source,
        pa_deg: map.pa_deg,
        pa_source: map.pa_source,
        kinematic: map.kinematic,
        white_light: map.moments,
        anchors: &map.anchors,
        pass: pass_stats(map),
        timings: &map.timings,
        threads: rayon::current_num_threads(),
        warnings: &map.warnings,
    }
}

/// Serialise to pretty JSON, with non-finite numbers as `null` (JSON has no NaN).
pub fn to_json<T: serde::Serialize>(value: &T) -> crate::Result<String> {
    serde_json::to_string_pretty(value)
        .map_err(|e| crate::Error::data(format!("cannot serialise summary: {e}")))
}
