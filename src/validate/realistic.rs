//! The realistic mock family (`models/mocks/realistic-*.toml`) against its truth: the local
//! maps (centre and anchors) and the global fit, per S/N bin, per anchor patch, against the
//! per-spaxel precision limit (CRLB) and, when given, against a peer's (pPXF's) rms.
//!
//! Each (configuration, seed) is one cube ([`crate::mock::simulate`]), mapped as `velmap map`
//! does with both techniques, then fitted as `velmap fit CUBE` does (the anchors map, the
//! default edge sets, the given model and sampler). A spaxel's error is
//! `v − (v_true − v_true,ref)`, the truth re-referenced to the map's own reference spaxel
//! (the mock's kinematic centre need not be on it). The reference is left out of every count.
//!
//! Per S/N bin ([`SNR_BINS`], DER_SNR measured on the cube): selected and fit spaxels, the fit
//! fraction, rms, median |error|, bias A (mean relative error (v − v_t)/v_t over the fit spaxels
//! with |v_t| ≥ [`A_MIN_TRUTH_KMS`], where the ratio is stable), the scale bias κ (least-squares
//! slope of v on v_t, minus 1), rms / CRLB (the rms over the rms of the spaxels' own bounds) and,
//! for the global fit, the coverage of the 68% and 95% central intervals.
//!
//! Per anchor patch: the mean error and its standard error. The spaxels of a patch share their
//! anchor's error, so SE² = SE_tiles² + σ_anchor², with SE_tiles the cluster-robust error of
//! the patch's mean error with the sky tiles of [`COVERAGE_TILE_SPAXELS`] as clusters (the
//! map's errors are correlated over several spaxels, as its noise is, so s/√n, which takes
//! them as independent, understates it 1-3 times on the tuning seed 1 of realistic-disc) and
//! σ_anchor the anchor's own (stated) error; a patch is offset when |mean| > 3 SE. Patches
//! with fewer than 5 fit spaxels or within one tile are not assessed.
//!
//! Requirements (issue "Realistic galaxies (1 of 2)"), each printed PASS/FAIL:
//! - global fit: |A| ≤ 3% over S/N ≥ 4 and fit fraction ≥ 90% of the selected spaxels;
//! - global fit (issue "Realistic galaxies (2 of 2)"): 68% and 95% coverage within 0.68 ± 0.05
//!   and 0.95 ± 0.03 in every S/N bin of [`COVERAGE_SNR_BINS`] holding ≥
//!   [`COVERAGE_MIN_SPAXELS`] spaxels (the coverage per radius band, [`COVERAGE_RADIUS_BANDS`],
//!   is reported, not checked);
//! - anchors map: |A| ≤ 5% over S/N ≥ 4 and no patch more than 3 SE from zero;
//! - with a peer table: global rms ≤ 1.5 × the peer's in every S/N bin ≥ 3 holding ≥ 30
//!   spaxels, anchors rms ≤ 3 × the peer's in every such bin at S/N ≥ 4.

use crate::error::{Error, Result};
use crate::global::graph::EdgeSetConfig;
use crate::global::model::choice::ModelChoice;
use crate::global::FitConfig;
use crate::mock::MockConfig;
use crate::progress::NoProgress;
use crate::technique::{run_map, LocalMap, MapConfig, Technique};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The S/N bins of the report, `[lo, hi)` (the last open-ended).
pub const SNR_BINS: [(f64, f64); 7] = [
    (2.0, 3.0),
    (3.0, 4.0),
    (4.0, 5.0),
    (5.0, 7.0),
    (7.0, 10.0),
    (10.0, 20.0),
    (20.0, f64::INFINITY),
];

/// Spaxels with |v_true| below this (km/s) are left out of the bias A (its ratio diverges
/// at v_true → 0); κ uses every spaxel.
pub const A_MIN_TRUTH_KMS: f64 = 20.0;

/// What to run.
#[derive(Debug, Clone, Serialize)]
pub struct RealisticConfig {
    /// The configurations.
    pub mocks: Vec<MockConfig>,
    /// Seeds per configuration.
    pub seeds: Vec<u64>,
    /// The local method (both techniques are run with it).
    pub map: MapConfig,
    /// Run the global fit too.
    pub global: bool,
    /// The global model (or `auto`, chosen per cube), fit settings and edge sets.
    pub model: ModelChoice,
    pub fit: FitConfig,
    pub edges: EdgeSetConfig,
    /// A peer's rms per configuration and S/N bin (`peer[config][bin index]`, km/s).
    pub peer: Option<PeerTable>,
}

/// A peer's rms per configuration name and S/N bin, as written by
/// `benches/peers/ppxf_compare.py` (`{"name": ..., "configs": {NAME: {"rms_kms": [7 values],
/// "n": [7 counts]}}}`; NaN or null where the bin is empty).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerTable {
    pub name: String,
    pub configs: BTreeMap<String, PeerRow>,
}

/// One configuration's peer figures per S/N bin.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerRow {
    pub rms_kms: Vec<Option<f64>>,
    #[serde(default)]
    pub n: Vec<usize>,
}

/// One spaxel of one run, for one method.
#[derive(Debug, Clone, Copy)]
struct Rec {
    snr: f64,
    fit: bool,
    err: f64,
    truth: f64,
    /// The LOSVD's mean velocity, relative to the reference's (km/s): `truth` plus the h3/h4
    /// shift (`TRUE_VEL_MEAN`).
    truth_mean: f64,
    crlb: f64,
    patch: usize,
    /// Distance from the reference spaxel, spaxels.
    radius: f64,
    /// The sky tile the spaxel falls in, for the coverage's standard error: (seed, tile x,
    /// tile y), tiles of [`COVERAGE_TILE_SPAXELS`].
    tile: (u64, i64, i64),
    cover: Option<(bool, bool)>,
}

/// The figures of one S/N bin.
#[derive(Debug, Clone, Serialize)]
pub struct BinStats {
    pub snr_lo: f64,
    pub snr_hi: f64,
    pub n: usize,
    pub n_fit: usize,
    pub fit_fraction: f64,
    pub rms_kms: f64,
    pub median_abs_kms: f64,
    /// Mean relative error (fraction) over fit spaxels with |v_t| ≥ [`A_MIN_TRUTH_KMS`].
    pub bias_a: f64,
    /// Least-squares slope of v on v_t, minus 1.
    pub scale_bias: f64,
    /// The same slope against the LOSVD's mean velocity (`TRUE_VEL_MEAN`) instead of the
    /// Gauss-Hermite V: what a template-free cross-correlation approaches when the LOSVD is
    /// skewed and narrower than the reference's (it reads between the two; docs/method.md,
    /// "Which velocity").
    pub scale_bias_mean: f64,
    /// rms / sqrt(mean CRLB²) over the fit spaxels with a finite bound.
    pub rms_over_crlb: f64,
    pub cover68: Option<f64>,
    pub cover95: Option<f64>,
}

/// Interval coverage of the global fit in one band (S/N or radius), pooled over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct CoverageBand {
    /// The band: `snr` or `radius` (spaxels from the reference).
    pub by: String,
    pub lo: f64,
    pub hi: f64,
    /// Fit spaxels in the band with an interval.
    pub n: usize,
    pub cover68: f64,
    pub cover95: f64,
    /// Standard errors of `cover68` and `cover95` with the sky tiles of
    /// [`COVERAGE_TILE_SPAXELS`] as independent clusters ([`cluster_se`]): the errors of
    /// neighbouring spaxels are correlated, so the binomial error of n spaxels is too small.
    pub cover68_se: f64,
    pub cover95_se: f64,
    /// Tiles (clusters) holding the band's spaxels.
    pub n_tiles: usize,
}

/// The S/N bins of the coverage requirements (issue 11: [2,4), [4,7), [7,15), ≥ 15).
pub const COVERAGE_SNR_BINS: [(f64, f64); 4] =
    [(2.0, 4.0), (4.0, 7.0), (7.0, 15.0), (15.0, f64::INFINITY)];
/// The radius bands of the coverage report, spaxels from the reference.
pub const COVERAGE_RADIUS_BANDS: [(f64, f64); 5] = [
    (0.0, 5.0),
    (5.0, 10.0),
    (10.0, 15.0),
    (15.0, 25.0),
    (25.0, f64::INFINITY),
];
/// Bands with fewer spaxels than this are reported but not checked.
pub const COVERAGE_MIN_SPAXELS: usize = 100;
/// Side of the square sky tiles, spaxels, that count as independent clusters in the
/// coverage's standard error. The global fit's errors against the truth stay correlated
/// well beyond the noise-correlation length: on the tuning seeds 1-3 of realistic-disc,
/// -young, -round and -slow (S/N >= 7, errors against the LOSVD mean) the correlation of two
/// spaxels' errors is 0.56-0.61 at 1 spaxel, 0.37-0.44 at 2, 0.24-0.33 at 3, 0.14-0.23 at
/// 4-7 and 0.01-0.09 at 7-12 (docs/global.md, "Session 10"). Tiles of 8 spaxels are beyond
/// that; smaller tiles understate the error (on those seeds at S/N >= 15 the standard error
/// with 4-spaxel tiles is 0.72-1.08 of that with 8, 0.85 on average; with 1-spaxel tiles,
/// the binomial error, 0.37-0.67).
pub const COVERAGE_TILE_SPAXELS: f64 = 8.0;

/// The sky tile of a spaxel at (x, y) spaxels in a run of `seed`.
fn tile_of(seed: u64, x: f64, y: f64) -> (u64, i64, i64) {
    (
        seed,
        (x / COVERAGE_TILE_SPAXELS).floor() as i64,
        (y / COVERAGE_TILE_SPAXELS).floor() as i64,
    )
}

/// The standard error of the fraction of `hits` that are true, with each tile a cluster
/// ([`cluster_se_of_mean`] of the hits as 0 and 1); returned with the number of tiles G. With
/// every spaxel its own tile it is the binomial sqrt(p (1 - p) / (N - 1)); with G tiles of m
/// spaxels that are all hits or all misses, sqrt(p (1 - p) / (G - 1)), √m times larger.
pub fn cluster_se(hits: &[((u64, i64, i64), bool)]) -> (f64, usize) {
    let x: Vec<((u64, i64, i64), f64)> = hits.iter().map(|&(t, h)| (t, h as u8 as f64)).collect();
    cluster_se_of_mean(&x)
}

/// The standard error of the mean m of `values`, with each tile a cluster: the cluster-robust
/// (sandwich) variance sqrt(G / (G - 1) Σ_g (s_g - m n_g)² / N²) over the G tiles holding n_g
/// of the N values with sum s_g; returned with G. NaN with fewer than two tiles. With every
/// value its own tile it is s / √N, s the sample sd.
pub fn cluster_se_of_mean(values: &[((u64, i64, i64), f64)]) -> (f64, usize) {
    let n = values.len();
    let mut by_tile: BTreeMap<(u64, i64, i64), (f64, f64)> = BTreeMap::new();
    for &(t, v) in values {
        let e = by_tile.entry(t).or_default();
        e.0 += 1.0;
        e.1 += v;
    }
    let g = by_tile.len();
    if g < 2 {
        return (f64::NAN, g);
    }
    let m = values.iter().map(|v| v.1).sum::<f64>() / n as f64;
    let ss: f64 = by_tile
        .values()
        .map(|&(ng, sg)| (sg - m * ng).powi(2))
        .sum();
    let gf = g as f64;
    ((gf / (gf - 1.0) * ss).sqrt() / n as f64, g)
}

fn coverage_band(recs: &[&Rec], by: &str, lo: f64, hi: f64) -> CoverageBand {
    let c: Vec<((u64, i64, i64), (bool, bool))> = recs
        .iter()
        .filter(|r| r.snr >= 2.0 && r.fit)
        .filter(|r| {
            let x = if by == "snr" { r.snr } else { r.radius };
            x >= lo && x < hi
        })
        .filter_map(|r| r.cover.map(|c| (r.tile, c)))
        .collect();
    let n = c.len();
    let hits = |k: usize| -> Vec<((u64, i64, i64), bool)> {
        c.iter()
            .map(|&(t, v)| (t, if k == 0 { v.0 } else { v.1 }))
            .collect()
    };
    let frac = |k: usize| {
        if n == 0 {
            f64::NAN
        } else {
            hits(k).iter().filter(|h| h.1).count() as f64 / n as f64
        }
    };
    let (se68, n_tiles) = cluster_se(&hits(0));
    let (se95, _) = cluster_se(&hits(1));
    CoverageBand {
        by: by.into(),
        lo,
        hi,
        n,
        cover68: frac(0),
        cover95: frac(1),
        cover68_se: se68,
        cover95_se: se95,
        n_tiles,
    }
}

/// One anchor patch's offset (pooled over seeds: one entry per run and patch).
#[derive(Debug, Clone, Serialize)]
pub struct PatchOffset {
    pub seed: u64,
    pub patch: usize,
    /// Fit spaxels of the patch, and the sky tiles they fall in.
    pub n: usize,
    pub n_tiles: usize,
    pub mean_err_kms: f64,
    /// √(SE_tiles² + σ_anchor²) (module docs).
    pub se_kms: f64,
}

/// One method on one configuration, pooled over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct MethodStats {
    /// `centre`, `anchors` or `global`.
    pub method: String,
    /// Every spaxel at S/N ≥ 2 (pooled), then the bins.
    pub all: BinStats,
    pub s4: BinStats,
    pub bins: Vec<BinStats>,
    /// Anchors only: every patch of every run.
    pub patches: Vec<PatchOffset>,
    /// Global only: coverage per [`COVERAGE_SNR_BINS`] and per [`COVERAGE_RADIUS_BANDS`].
    pub coverage: Vec<CoverageBand>,
    pub seconds: f64,
}

/// One requirement, checked.
#[derive(Debug, Clone, Serialize)]
pub struct Requirement {
    pub config: String,
    pub requirement: String,
    pub pass: bool,
    pub detail: String,
}

/// How well the global fit's chains mixed, pooled over the seeds of one configuration
/// (NUTS only: the Laplace method has no chains).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Mixing {
    /// Largest R̂ over the fitted velocities not reported multimodal.
    pub max_rhat: f64,
    /// Smallest bulk ESS over the same velocities.
    pub min_ess_bulk: f64,
    /// Velocities reported multimodal (separate modes in different chains), and fitted.
    pub n_multimodal: usize,
    pub n_fitted: usize,
}

impl Mixing {
    /// The mixing of one fit (`None` without chains, i.e. NaN R̂ everywhere).
    pub fn of(nodes: &crate::global::NodeSummaries, reference: usize) -> Option<Mixing> {
        let mut m = Mixing {
            max_rhat: f64::NEG_INFINITY,
            min_ess_bulk: f64::INFINITY,
            n_multimodal: 0,
            n_fitted: 0,
        };
        for k in (0..nodes.fitted.len()).filter(|&k| nodes.fitted[k] && k != reference) {
            m.n_fitted += 1;
            if nodes.multimodal[k] {
                m.n_multimodal += 1;
            } else if nodes.rhat[k].is_finite() {
                m.max_rhat = m.max_rhat.max(nodes.rhat[k]);
                m.min_ess_bulk = m.min_ess_bulk.min(nodes.ess_bulk[k]);
            }
        }
        m.max_rhat.is_finite().then_some(m)
    }

    /// Two fits pooled.
    pub fn pool(a: Option<Mixing>, b: Option<Mixing>) -> Option<Mixing> {
        match (a, b) {
            (Some(a), Some(b)) => Some(Mixing {
                max_rhat: a.max_rhat.max(b.max_rhat),
                min_ess_bulk: a.min_ess_bulk.min(b.min_ess_bulk),
                n_multimodal: a.n_multimodal + b.n_multimodal,
                n_fitted: a.n_fitted + b.n_fitted,
            }),
            (a, b) => a.or(b),
        }
    }

    /// The requirement: max R̂ ≤ 1.01 and min bulk ESS ≥ 400 outside the velocities
    /// reported multimodal, which are ≤ 1% of the map.
    pub fn pass(&self) -> bool {
        self.max_rhat <= 1.01
            && self.min_ess_bulk >= 400.0
            && self.n_multimodal as f64 <= 0.01 * self.n_fitted as f64
    }
}

/// One configuration's results.
#[derive(Debug, Clone, Serialize)]
pub struct ConfigResult {
    pub name: String,
    pub methods: Vec<MethodStats>,
    /// The global fit's mixing (NUTS fits only).
    pub mixing: Option<Mixing>,
}

/// The whole validation.
#[derive(Debug, Clone, Serialize)]
pub struct RealisticValidation {
    pub seeds: Vec<u64>,
    pub configs: Vec<ConfigResult>,
    pub requirements: Vec<Requirement>,
}

impl RealisticValidation {
    /// True when every requirement passes.
    pub fn all_pass(&self) -> bool {
        self.requirements.iter().all(|r| r.pass)
    }
}

fn bin_stats(recs: &[&Rec], lo: f64, hi: f64) -> BinStats {
    let sel: Vec<&&Rec> = recs.iter().filter(|r| r.snr >= lo && r.snr < hi).collect();
    let fit: Vec<&&&Rec> = sel.iter().filter(|r| r.fit && r.err.is_finite()).collect();
    let nf = fit.len();
    let mean = |f: &dyn Fn(&Rec) -> f64, keep: &dyn Fn(&Rec) -> bool| {
        let v: Vec<f64> = fit.iter().filter(|r| keep(r)).map(|r| f(r)).collect();
        if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    let ms = mean(&|r| r.err * r.err, &|_| true);
    let mut abs: Vec<f64> = fit.iter().map(|r| r.err.abs()).collect();
    abs.sort_by(f64::total_cmp);
    let (svt, stt) = fit.iter().fold((0.0, 0.0), |(a, b), r| {
        (a + (r.err + r.truth) * r.truth, b + r.truth * r.truth)
    });
    let (svm, smm) = fit.iter().fold((0.0, 0.0), |(a, b), r| {
        (
            a + (r.err + r.truth) * r.truth_mean,
            b + r.truth_mean * r.truth_mean,
        )
    });
    let crlb2 = mean(&|r| r.crlb * r.crlb, &|r| r.crlb.is_finite());
    let cov = |k: usize| -> Option<f64> {
        let c: Vec<bool> = fit
            .iter()
            .filter_map(|r| r.cover.map(|c| if k == 0 { c.0 } else { c.1 }))
            .collect();
        (!c.is_empty()).then(|| c.iter().filter(|&&b| b).count() as f64 / c.len() as f64)
    };
    BinStats {
        snr_lo: lo,
        snr_hi: hi,
        n: sel.len(),
        n_fit: nf,
        fit_fraction: if sel.is_empty() {
            f64::NAN
        } else {
            nf as f64 / sel.len() as f64
        },
        rms_kms: ms.sqrt(),
        median_abs_kms: if abs.is_empty() {
            f64::NAN
        } else {
            abs[abs.len() / 2]
        },
        bias_a: mean(&|r| r.err / r.truth, &|r| r.truth.abs() >= A_MIN_TRUTH_KMS),
        scale_bias: if stt > 0.0 { svt / stt - 1.0 } else { f64::NAN },
        scale_bias_mean: if smm > 0.0 { svm / smm - 1.0 } else { f64::NAN },
        rms_over_crlb: (ms / crlb2).sqrt(),
        cover68: cov(0),
        cover95: cov(1),
    }
}

fn local_recs(map: &LocalMap, truth: &[f64], truth_mean: &[f64], seed: u64) -> Vec<Rec> {
    let vref = truth[map.spaxels[map.reference].index];
    let mref = truth_mean[map.spaxels[map.reference].index];
    let (rx, ry) = (
        map.spaxels[map.reference].x as f64,
        map.spaxels[map.reference].y as f64,
    );
    map.spaxels
        .iter()
        .enumerate()
        .filter(|(i, s)| *i != map.reference && s.snr.is_finite() && truth[s.index].is_finite())
        .map(|(_, s)| {
            let t = truth[s.index] - vref;
            Rec {
                snr: s.snr,
                fit: s.fit,
                err: if s.fit { s.v_kms - t } else { f64::NAN },
                truth: t,
                truth_mean: truth_mean[s.index] - mref,
                crlb: s.crlb_kms,
                patch: s.patch,
                radius: (s.x as f64 - rx).hypot(s.y as f64 - ry),
                tile: tile_of(seed, s.x as f64, s.y as f64),
                cover: None,
            }
        })
        .collect()
}

/// One log line for one run of one method: fit count, rms and median |error|, seconds.
fn run_line(mock: &str, seed: u64, method: &str, recs: &[Rec], seconds: f64) -> String {
    let e: Vec<f64> = recs.iter().filter(|x| x.fit).map(|x| x.err).collect();
    let acc = crate::validate::accuracy::summarise(&e, None);
    format!(
        "{mock} seed {seed} {method}: {} fit, rms {:.1} km/s, median |err| {:.1} km/s ({seconds:.1} s)",
        acc.n, acc.rms_kms, acc.median_abs_kms
    )
}

fn patch_offsets(map: &LocalMap, recs: &[Rec], seed: u64) -> Vec<PatchOffset> {
    let mut out = Vec::new();
    for (k, a) in map.anchors.iter().enumerate().skip(1) {
        let e: Vec<((u64, i64, i64), f64)> = recs
            .iter()
            .filter(|r| r.patch == k && r.fit && r.err.is_finite())
            .map(|r| (r.tile, r.err))
            .collect();
        let (se_mean, n_tiles) = cluster_se_of_mean(&e);
        if e.len() < 5 || n_tiles < 2 {
            continue;
        }
        let m = e.iter().map(|v| v.1).sum::<f64>() / e.len() as f64;
        let sa = map.spaxels[a.node].sigma_kms;
        let sa2 = if sa.is_finite() { sa * sa } else { 0.0 };
        out.push(PatchOffset {
            seed,
            patch: k,
            n: e.len(),
            n_tiles,
            mean_err_kms: m,
            se_kms: (se_mean * se_mean + sa2).sqrt(),
        });
    }
    out
}

fn method_stats(
    method: &str,
    recs: &[Rec],
    patches: Vec<PatchOffset>,
    seconds: f64,
) -> MethodStats {
    let r: Vec<&Rec> = recs.iter().collect();
    MethodStats {
        method: method.into(),
        all: bin_stats(&r, 2.0, f64::INFINITY),
        s4: bin_stats(&r, 4.0, f64::INFINITY),
        bins: SNR_BINS
            .iter()
            .map(|&(lo, hi)| bin_stats(&r, lo, hi))
            .collect(),
        patches,
        coverage: if recs.iter().any(|x| x.cover.is_some()) {
            COVERAGE_SNR_BINS
                .iter()
                .map(|&(lo, hi)| coverage_band(&r, "snr", lo, hi))
                .chain(
                    COVERAGE_RADIUS_BANDS
                        .iter()
                        .map(|&(lo, hi)| coverage_band(&r, "radius", lo, hi)),
                )
                .collect()
        } else {
            Vec::new()
        },
        seconds,
    }
}

/// One line per fitted velocity whose chains did not mix (R̂ > `rhat_warn` or bulk ESS <
/// `ess_warn`, [`crate::global::unmixed`]; either opens the multimodality test), for reading
/// its shape: S/N, R̂, bulk ESS, whether the fit called it multimodal (by its own draws,
/// [`crate::global::posterior_multimodal`], or through a neighbour's modes,
/// [`crate::global::coupled_to_modes`]), the pooled draws' best two-group split
/// (Ashman's D, the smaller group's share, each group's mean ± sd), each chain's mean ± sd
/// and a 20-bin histogram of the pooled draws.
pub fn unmixed_velocities(
    g: &crate::global::graph::Graph,
    fit: &crate::global::FitResult,
    rhat_warn: f64,
    ess_warn: f64,
) -> Vec<String> {
    let d = &fit.draws;
    let (nc, nd, m) = (d.n_chains, d.n_draws, d.nodes.len());
    let ns = &fit.nodes;
    let mut out = Vec::new();
    for (j, &k) in d.nodes.iter().enumerate() {
        let unmixed = crate::global::unmixed(ns.rhat[k], ns.ess_bulk[k], rhat_warn, ess_warn);
        if !unmixed || d.velocities.len() < nc * nd * m {
            continue;
        }
        let chains = crate::global::chain_columns(&d.velocities, nc, nd, m, j);
        let refs: Vec<&[f64]> = chains.iter().map(|c| c.as_slice()).collect();
        let all = chains.concat();
        let split = match crate::global::best_two_group_split(&all) {
            Some(s) => format!(
                "split at {:.0}: D {:.2}, minor {:.3}, {:.0} ± {:.0} | {:.0} ± {:.0}",
                s.cut, s.ashman_d, s.minor_fraction, s.means[0], s.sds[0], s.means[1], s.sds[1]
            ),
            None => "no split (too few draws)".into(),
        };
        let per_chain: Vec<String> = chains
            .iter()
            .map(|c| {
                let n = c.len().max(1) as f64;
                let mu = c.iter().sum::<f64>() / n;
                let sd = (c.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / n).sqrt();
                format!("{mu:.0} ± {sd:.0}")
            })
            .collect();
        let (lo, hi) = all
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let mut hist = [0usize; 20];
        for &x in &all {
            let b = ((x - lo) / (hi - lo) * 20.0).floor();
            hist[(b.max(0.0) as usize).min(19)] += 1;
        }
        let n = &g.nodes[k];
        out.push(format!(
            "unmixed velocity ({}, {}) S/N {:.1}: R-hat {:.4}, bulk ESS {:.0}, multimodal {}; {split}; chains {}; histogram {lo:.0}..{hi:.0} km/s [{}]",
            n.x,
            n.y,
            n.snr,
            ns.rhat[k],
            ns.ess_bulk[k],
            match (
                ns.multimodal[k],
                crate::global::posterior_multimodal(&refs, unmixed),
            ) {
                (true, true) => "yes",
                (true, false) => "yes (a neighbour's modes)",
                _ => "no",
            },
            per_chain.join(", "),
            hist.map(|h| h.to_string()).join(" ")
        ));
    }
    out
}

/// Run the validation; `log` gets one line per run.
pub fn realistic(cfg: &RealisticConfig, log: &dyn Fn(&str)) -> Result<RealisticValidation> {
    if cfg.mocks.is_empty() || cfg.seeds.is_empty() {
        return Err(Error::config(
            "the realistic validation needs at least one configuration and one seed",
        ));
    }
    cfg.map.smooth.validate()?;
    cfg.map.pair.validate()?;
    let mut configs = Vec::new();
    for mock in &cfg.mocks {
        let mut recs: BTreeMap<&str, Vec<Rec>> = BTreeMap::new();
        let mut secs: BTreeMap<&str, f64> = BTreeMap::new();
        let mut patches = Vec::new();
        let mut mixing = None;
        for &seed in &cfg.seeds {
            let m = crate::mock::simulate(mock, seed, None)?;
            let truth = &m.truth.vel_kms;
            let truth_mean = &m.truth.vel_mean_kms;
            let mut anchors_map = None;
            for tech in [Technique::Center, Technique::Anchors] {
                let mc = MapConfig {
                    technique: tech,
                    ..cfg.map.clone()
                };
                let t0 = std::time::Instant::now();
                let map = run_map(&m.cube, &mc, &NoProgress)?;
                let name = if tech == Technique::Center {
                    "centre"
                } else {
                    "anchors"
                };
                *secs.entry(name).or_default() += t0.elapsed().as_secs_f64();
                let r = local_recs(&map, truth, truth_mean, seed);
                if tech == Technique::Anchors {
                    patches.extend(patch_offsets(&map, &r, seed));
                }
                log(&run_line(
                    &mock.name,
                    seed,
                    name,
                    &r,
                    t0.elapsed().as_secs_f64(),
                ));
                recs.entry(name).or_default().extend(r);
                if tech == Technique::Anchors {
                    anchors_map = Some(map);
                }
            }
            if cfg.global {
                let map = anchors_map.expect("the anchors map was made");
                let t0 = std::time::Instant::now();
                // As `velmap fit CUBE`: edge distances and the η field's length from the cube's
                // noise correlation.
                let corr = &m.cube.meta.noise_correlation;
                let edges = cfg.edges.clone().with_noise_correlation(corr);
                let model = cfg.model.for_cube(corr)?;
                let g = crate::technique::graph::build_graph(&m.cube, &map, &edges, &NoProgress)?;
                let fit = crate::global::fit(&g, &model, None, &cfg.fit, None)?;
                *secs.entry("global").or_default() += t0.elapsed().as_secs_f64();
                mixing = Mixing::pool(mixing, Mixing::of(&fit.nodes, g.reference));
                let nx = m.cube.nx;
                let iref = g.nodes[g.reference].y as usize * nx + g.nodes[g.reference].x as usize;
                let (tref, mref) = (truth[iref], truth_mean[iref]);
                let ns = &fit.nodes;
                let crlb_of: std::collections::HashMap<(usize, usize), f64> = map
                    .spaxels
                    .iter()
                    .map(|s| ((s.x, s.y), s.crlb_kms))
                    .collect();
                let r: Vec<Rec> = g
                    .nodes
                    .iter()
                    .enumerate()
                    .filter(|(k, _)| *k != g.reference)
                    .filter_map(|(k, n)| {
                        let i = n.y as usize * nx + n.x as usize;
                        let t = truth[i] - tref;
                        if !t.is_finite() || !n.snr.is_finite() {
                            return None;
                        }
                        let fit_k = ns.fitted[k] && ns.mean[k].is_finite();
                        Some(Rec {
                            snr: n.snr,
                            fit: fit_k,
                            err: if fit_k { ns.mean[k] - t } else { f64::NAN },
                            truth: t,
                            truth_mean: truth_mean[i] - mref,
                            crlb: crlb_of
                                .get(&(n.x as usize, n.y as usize))
                                .copied()
                                .unwrap_or(f64::NAN),
                            patch: n.patch.unwrap_or(0),
                            radius: (n.x - g.nodes[g.reference].x)
                                .hypot(n.y - g.nodes[g.reference].y),
                            tile: tile_of(seed, n.x, n.y),
                            cover: fit_k.then(|| {
                                (
                                    ns.q160[k] <= t && t <= ns.q840[k],
                                    ns.q025[k] <= t && t <= ns.q975[k],
                                )
                            }),
                        })
                    })
                    .collect();
                log(&run_line(
                    &mock.name,
                    seed,
                    "global",
                    &r,
                    t0.elapsed().as_secs_f64(),
                ));
                recs.entry("global").or_default().extend(r);
                for line in unmixed_velocities(&g, &fit, cfg.fit.rhat_warn, cfg.fit.ess_warn) {
                    log(&format!("{} seed {seed}: {line}", mock.name));
                }
            }
        }
        let mut methods = Vec::new();
        for name in ["centre", "anchors", "global"] {
            if let Some(r) = recs.get(name) {
                let p = if name == "anchors" {
                    patches.clone()
                } else {
                    Vec::new()
                };
                methods.push(method_stats(name, r, p, secs[name]));
            }
        }
        configs.push(ConfigResult {
            name: mock.name.clone(),
            methods,
            mixing,
        });
    }
    let requirements = requirements(&configs, cfg.peer.as_ref());
    Ok(RealisticValidation {
        seeds: cfg.seeds.clone(),
        configs,
        requirements,
    })
}

/// The requirements of the module docs, per configuration.
pub fn requirements(configs: &[ConfigResult], peer: Option<&PeerTable>) -> Vec<Requirement> {
    let mut out = Vec::new();
    for c in configs {
        let get = |m: &str| c.methods.iter().find(|x| x.method == m);
        let mut push = |req: String, pass: bool, detail: String| {
            out.push(Requirement {
                config: c.name.clone(),
                requirement: req,
                pass,
                detail,
            })
        };
        if let Some(g) = get("global") {
            push(
                "global: |A| <= 3% at S/N >= 4".into(),
                g.s4.bias_a.abs() <= 0.03,
                format!(
                    "A = {:+.2}% (kappa {:+.2}% against the Gauss-Hermite V, {:+.2}% against the LOSVD mean)",
                    100.0 * g.s4.bias_a,
                    100.0 * g.s4.scale_bias,
                    100.0 * g.s4.scale_bias_mean
                ),
            );
            for b in g
                .coverage
                .iter()
                .filter(|b| b.by == "snr" && b.n >= COVERAGE_MIN_SPAXELS)
            {
                let bin = if b.hi.is_finite() {
                    format!("[{}, {})", b.lo, b.hi)
                } else {
                    format!(">= {}", b.lo)
                };
                push(
                    format!("global: coverage 0.68 ± 0.05 / 0.95 ± 0.03 at S/N {bin}"),
                    (b.cover68 - 0.68).abs() <= 0.05 && (b.cover95 - 0.95).abs() <= 0.03,
                    format!(
                        "{:.3} ± {:.3} / {:.3} ± {:.3} over {} spaxels in {} tiles",
                        b.cover68, b.cover68_se, b.cover95, b.cover95_se, b.n, b.n_tiles
                    ),
                );
            }
            if let Some(mx) = c.mixing {
                push(
                    "global: max R-hat <= 1.01 and min bulk ESS >= 400 outside the multimodal velocities, <= 1% multimodal".into(),
                    mx.pass(),
                    format!(
                        "max R-hat {:.4}, min bulk ESS {:.0}, {} of {} multimodal",
                        mx.max_rhat, mx.min_ess_bulk, mx.n_multimodal, mx.n_fitted
                    ),
                );
            }
            push(
                "global: fit fraction >= 90% of selected spaxels".into(),
                g.all.fit_fraction >= 0.9,
                format!(
                    "{:.1}% ({} of {})",
                    100.0 * g.all.fit_fraction,
                    g.all.n_fit,
                    g.all.n
                ),
            );
        }
        if let Some(a) = get("anchors") {
            push(
                "anchors: |A| <= 5% at S/N >= 4".into(),
                a.s4.bias_a.abs() <= 0.05,
                format!(
                    "A = {:+.2}% (kappa {:+.2}% against the Gauss-Hermite V, {:+.2}% against the LOSVD mean)",
                    100.0 * a.s4.bias_a,
                    100.0 * a.s4.scale_bias,
                    100.0 * a.s4.scale_bias_mean
                ),
            );
            let bad: Vec<String> = a
                .patches
                .iter()
                .filter(|p| p.mean_err_kms.abs() > 3.0 * p.se_kms)
                .map(|p| {
                    format!(
                        "seed {} patch {}: {:+.1} ± {:.1}",
                        p.seed, p.patch, p.mean_err_kms, p.se_kms
                    )
                })
                .collect();
            push(
                "anchors: no patch mean error beyond 3 SE".into(),
                bad.is_empty(),
                if bad.is_empty() {
                    format!("{} patches within 3 SE", a.patches.len())
                } else {
                    format!(
                        "{} of {} offset: {}",
                        bad.len(),
                        a.patches.len(),
                        bad.join("; ")
                    )
                },
            );
        }
        if let Some(row) = peer.and_then(|p| p.configs.get(&c.name)) {
            for (method, factor, snr_min) in [("global", 1.5, 3.0), ("anchors", 3.0, 4.0)] {
                let Some(m) = get(method) else { continue };
                let mut worst: Option<(f64, f64)> = None;
                let mut ok = true;
                let mut n_bins = 0;
                for (k, b) in m.bins.iter().enumerate() {
                    let Some(Some(p)) = row.rms_kms.get(k) else {
                        continue;
                    };
                    if b.snr_lo < snr_min || b.n_fit < 30 || !p.is_finite() {
                        continue;
                    }
                    n_bins += 1;
                    let r = b.rms_kms / p;
                    if worst.is_none_or(|w| r > w.1) {
                        worst = Some((b.snr_lo, r));
                    }
                    ok &= r <= factor;
                }
                push(
                    format!("{method}: rms <= {factor} x {} in every S/N >= {snr_min} bin with >= 30 spaxels", peer.map(|p| p.name.as_str()).unwrap_or("peer")),
                    ok && n_bins > 0,
                    match worst {
                        Some((lo, r)) => format!("{n_bins} bins; worst {r:.2}x at S/N {lo}"),
                        None => "no bin to compare".into(),
                    },
                );
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` global records at S/N `snr`, radius `radius`, of which the first `in68` fall in
    /// their 68% interval and the first `in95` in their 95% interval.
    fn recs(n: usize, snr: f64, radius: f64, in68: usize, in95: usize) -> Vec<Rec> {
        (0..n)
            .map(|i| Rec {
                snr,
                fit: true,
                err: 1.0,
                truth: 50.0,
                truth_mean: 50.0,
                crlb: 1.0,
                patch: 0,
                radius,
                tile: (0, i as i64, 0),
                cover: Some((i < in68, i < in95)),
            })
            .collect()
    }

    #[test]
    fn coverage_bands_count_and_the_requirement_uses_only_full_bins() {
        // [2,4): 200 spaxels at 0.68 / 0.95 (pass); [4,7): 120 at 0.50 / 0.95 (fail);
        // [7,15): 50 at 0.10 / 0.10 (too few: reported, not checked).
        let mut r = recs(200, 3.0, 2.0, 136, 190);
        r.extend(recs(120, 5.0, 12.0, 60, 114));
        r.extend(recs(50, 9.0, 30.0, 5, 5));
        let m = method_stats("global", &r, Vec::new(), 0.0);
        let snr: Vec<&CoverageBand> = m.coverage.iter().filter(|b| b.by == "snr").collect();
        assert_eq!(
            snr.iter().map(|b| b.n).collect::<Vec<_>>(),
            vec![200, 120, 50, 0]
        );
        assert!((snr[0].cover68 - 0.68).abs() < 1e-12 && (snr[0].cover95 - 0.95).abs() < 1e-12);
        let rad: Vec<usize> = m
            .coverage
            .iter()
            .filter(|b| b.by == "radius")
            .map(|b| b.n)
            .collect();
        assert_eq!(rad, vec![200, 0, 120, 0, 50]);
        let cfg = ConfigResult {
            name: "x".into(),
            methods: vec![m],
            mixing: None,
        };
        let req = requirements(&[cfg], None);
        let cov: Vec<&Requirement> = req
            .iter()
            .filter(|q| q.requirement.contains("coverage"))
            .collect();
        assert_eq!(cov.len(), 2, "{cov:?}");
        assert!(cov[0].pass && cov[0].requirement.contains("[2, 4)"));
        assert!(!cov[1].pass && cov[1].requirement.contains("[4, 7)"));
    }

    #[test]
    fn cluster_se_of_mean_is_s_over_root_n_for_single_tiles_and_counts_tiles_when_they_share() {
        let v: Vec<f64> = (0..50).map(|i| ((i * 37) % 11) as f64 - 5.0).collect();
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let s = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let single: Vec<((u64, i64, i64), f64)> = v
            .iter()
            .enumerate()
            .map(|(i, &x)| ((0, i as i64, 0), x))
            .collect();
        let (se, g) = cluster_se_of_mean(&single);
        assert_eq!(g, 50);
        assert!((se - s / n.sqrt()).abs() < 1e-12, "{se}");
        // Five tiles of ten equal values (a shared error per tile): the mean is known only
        // as well as five values, sd(tile values) / √5.
        let tv = [3.0, -1.0, 4.0, 0.0, 9.0];
        let tiled: Vec<((u64, i64, i64), f64)> = (0..50)
            .map(|i| ((0, i / 10, 0), tv[i as usize / 10]))
            .collect();
        let tm = tv.iter().sum::<f64>() / 5.0;
        let ts = (tv.iter().map(|x| (x - tm).powi(2)).sum::<f64>() / 4.0).sqrt();
        let (se_t, g_t) = cluster_se_of_mean(&tiled);
        assert_eq!(g_t, 5);
        assert!(
            (se_t - ts / 5f64.sqrt()).abs() < 1e-12,
            "{se_t} vs {}",
            ts / 5f64.sqrt()
        );
    }

    #[test]
    fn cluster_se_is_binomial_for_single_spaxel_tiles_and_grows_with_correlated_tiles() {
        // 40 of 100 spaxels hit, each its own tile: sqrt(p (1 - p) / (N - 1)).
        let single: Vec<((u64, i64, i64), bool)> = (0..100).map(|i| ((0, i, 0), i < 40)).collect();
        let (se, g) = cluster_se(&single);
        assert_eq!(g, 100);
        assert!((se - (0.4f64 * 0.6 / 99.0).sqrt()).abs() < 1e-12, "{se}");
        // The same 100 spaxels in 10 tiles of 10 that are all hits or all misses (4 of 10):
        // sqrt(p (1 - p) / (G - 1)), sqrt(10) times the single-spaxel value.
        let tiled: Vec<((u64, i64, i64), bool)> =
            (0..100).map(|i| ((1, i / 10, 0), i < 40)).collect();
        let (se_t, g_t) = cluster_se(&tiled);
        assert_eq!(g_t, 10);
        assert!((se_t - (0.4f64 * 0.6 / 9.0).sqrt()).abs() < 1e-12, "{se_t}");
        // Hits spread evenly over the tiles (4 in each): no between-tile variance.
        let even: Vec<((u64, i64, i64), bool)> =
            (0..100).map(|i| ((2, i / 10, 0), i % 10 < 4)).collect();
        assert!(cluster_se(&even).0 < 1e-12);
        // Tiles are told apart by seed too; one tile gives no error.
        let one: Vec<((u64, i64, i64), bool)> = (0..10).map(|i| ((3, 0, 0), i < 5)).collect();
        assert!(cluster_se(&one).0.is_nan());
        assert_eq!(tile_of(1, 7.9, 8.0), (1, 0, 1));
        assert_eq!(tile_of(2, -0.1, 15.9), (2, -1, 1));
    }

    /// Mixing pools the worst R̂ and ESS over seeds, leaves the multimodal velocities out of
    /// both, and passes only within all three limits.
    #[test]
    fn mixing_excludes_multimodal_velocities_and_pools_seeds() {
        let nodes = |rhat: &[f64], ess: &[f64], multi: &[bool]| {
            let n = rhat.len();
            crate::global::NodeSummaries {
                mean: vec![0.0; n],
                sd: vec![1.0; n],
                q025: vec![0.0; n],
                q160: vec![0.0; n],
                q500: vec![0.0; n],
                q840: vec![0.0; n],
                q975: vec![0.0; n],
                rhat: rhat.to_vec(),
                ess_bulk: ess.to_vec(),
                ess_tail: ess.to_vec(),
                mcse_mean: vec![0.0; n],
                fitted: vec![true; n],
                multimodal: multi.to_vec(),
            }
        };
        let mut multi = vec![false; 200];
        multi[3] = true;
        let mut rhat = vec![1.002; 200];
        rhat[3] = 1.4;
        let mut ess = vec![2000.0; 200];
        ess[3] = 9.0;
        ess[7] = 650.0;
        let a = Mixing::of(&nodes(&rhat, &ess, &multi), 0).unwrap();
        assert_eq!((a.n_multimodal, a.n_fitted), (1, 199));
        assert_eq!((a.max_rhat, a.min_ess_bulk), (1.002, 650.0));
        assert!(a.pass());
        let b = Mixing::of(
            &nodes(&[1.0, 1.02, 1.0], &[3000.0, 500.0, 380.0], &[false; 3]),
            0,
        );
        let p = Mixing::pool(Some(a), b).unwrap();
        assert_eq!((p.max_rhat, p.min_ess_bulk, p.n_fitted), (1.02, 380.0, 201));
        assert!(!p.pass());
        // Laplace fits have no R̂: no mixing, and pooling keeps the other.
        assert!(Mixing::of(&nodes(&[f64::NAN; 3], &[f64::NAN; 3], &[false; 3]), 0).is_none());
        assert_eq!(Mixing::pool(None, Some(a)), Some(a));
        // More than 1% multimodal fails even with perfect chains elsewhere.
        let mut m2 = vec![false; 100];
        m2[1] = true;
        m2[2] = true;
        assert!(!Mixing::of(&nodes(&[1.0; 100], &[4000.0; 100], &m2), 0)
            .unwrap()
            .pass());
    }

    #[test]
    fn local_methods_have_no_coverage() {
        let mut r = recs(10, 3.0, 1.0, 0, 0);
        for x in &mut r {
            x.cover = None;
        }
        assert!(method_stats("anchors", &r, Vec::new(), 0.0)
            .coverage
            .is_empty());
    }
}
