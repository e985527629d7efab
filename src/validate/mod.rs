//! Validation of the local method against mocks with known truth (paper §3; issue 3 item 7).
//!
//! [`paper_1d`]: the paper's 1-D test. For each S/N(0) level and smoother, many noise
//! realisations (seeds) of a major-axis mock (`paper-1d`) are measured with the centre
//! technique, every spaxel against the centre spaxel (pair (centre, i) estimates v_i − v_centre),
//! and compared with the truth. Per level:
//!
//! - `bias` A = mean over fit pairs of (ΔV − ΔV_true) / ΔV_true (the paper's eq. 5, a fraction);
//! - `scale_bias` κ = the least-squares slope (through the origin) of ΔV on ΔV_true, minus 1
//!   (κ weights by ΔV_true², so it measures the same systematic as A far more precisely);
//! - `rms_kms` of ΔV − ΔV_true over fit pairs, and `rms_kms_snr_gt4` over those whose target
//!   S/N exceeds 4;
//! - standard errors clustered by seed (the pairs of one seed share the centre spectrum's noise,
//!   so they are not independent): SE² = S/(S−1) Σ_s (Σ_{i∈s} u_i)² / D², with u_i the
//!   per-pair contribution to the estimating equation and D its normaliser.
//!
//! Seeds are added in batches until `scale_bias_se` ≤ the target at every level whose median S/N
//! is at least [`Paper1dConfig::adaptive_min_median_snr`] (at least `min_seeds`, at most
//! `max_seeds`). Seeds are processed in parallel and aggregated in seed order, so results do not
//! depend on the thread count; seed `k` is the same noise at every level and for both smoothers
//! (common random numbers: level-to-level differences are not blurred by independent noise).
//! A 1-D mock needs no cube: spectra are realised directly from the [`MockModel`].

pub mod accuracy;
pub mod figures;
pub mod global;
pub mod paper2d;
pub mod realistic;

use crate::error::{Error, Result};
use crate::mock::config::Layout;
use crate::mock::{MockConfig, MockModel};
use crate::smooth::{SmoothConfig, SmoothingKind};
use crate::spectrum::lines::{LineMask, LineMaskConfig};
use crate::spectrum::snr::der_snr;
use crate::xcorr::{estimate_pair, PairConfig, Preparer};
use rayon::prelude::*;
use serde::Serialize;

/// The paper's S/N(0) levels, 50 down to 4, including 12.3 and 7 (median S/N 7 and 4).
pub const PAPER_LEVELS: [f64; 10] = [50.0, 35.0, 25.0, 18.0, 12.3, 10.0, 7.0, 5.5, 4.5, 4.0];

/// Settings of the paper-1d validation.
#[derive(Debug, Clone, Serialize)]
pub struct Paper1dConfig {
    /// The mock (a `major-axis` layout, e.g. `paper-1d`).
    pub mock: MockConfig,
    /// S/N(0) levels. Default [`PAPER_LEVELS`].
    pub levels: Vec<f64>,
    /// Smoothers to run. Default both (iterative, spline).
    pub smoothings: Vec<SmoothingKind>,
    /// Smoother settings (the `kind` is set per run). Default [`SmoothConfig::default`].
    pub smooth: SmoothConfig,
    /// Estimator settings. Default [`PairConfig::default`].
    pub pair: PairConfig,
    /// Mask gas emission and sky lines at the mock's redshift (the mock has none). Default false.
    pub line_mask: bool,
    /// What the line mask covers, when `line_mask` is on. Default [`LineMaskConfig::default`].
    pub mask: LineMaskConfig,
    /// Fewest seeds per level. Default 100.
    pub min_seeds: usize,
    /// Most seeds per level (the cap of the adaptive count). Default 1000.
    pub max_seeds: usize,
    /// Seeds added per round. Default 50.
    pub batch: usize,
    /// Target standard error of κ (a fraction: 0.003 = 0.3 points). Default 0.003.
    pub target_scale_bias_se: f64,
    /// Levels with median S/N at least this get seeds until the target is met; the others
    /// stop at `min_seeds`. Default 3.99 (the paper's "median S/N 4" level is S/N(0) = 7,
    /// whose median over r = −28..28 is 7 e^{−14/25} = 3.998).
    pub adaptive_min_median_snr: f64,
    /// First seed; level seeds are `first_seed, first_seed + 1, ...`. Default 0.
    pub first_seed: u64,
}

impl Paper1dConfig {
    /// The defaults above for `mock`.
    pub fn new(mock: MockConfig) -> Self {
        Self {
            mock,
            levels: PAPER_LEVELS.to_vec(),
            smoothings: vec![SmoothingKind::Iterative, SmoothingKind::Spline],
            smooth: SmoothConfig::default(),
            pair: PairConfig::default(),
            line_mask: false,
            mask: LineMaskConfig::default(),
            min_seeds: 100,
            max_seeds: 1000,
            batch: 50,
            target_scale_bias_se: 0.003,
            adaptive_min_median_snr: 3.99,
            first_seed: 0,
        }
    }

    fn validate(&self) -> Result<()> {
        if !matches!(self.mock.layout, Layout::MajorAxis { .. }) {
            return Err(Error::config(format!(
                "mock '{}' is not a 1-D (major-axis) mock; the 1-D validation needs one such as paper-1d",
                self.mock.name
            )));
        }
        if self.levels.is_empty() || self.levels.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::config("the S/N(0) levels must be positive numbers"));
        }
        if self.smoothings.is_empty() {
            return Err(Error::config("at least one smoother is needed"));
        }
        if self.min_seeds < 2 || self.max_seeds < self.min_seeds || self.batch == 0 {
            return Err(Error::config(format!(
                "seed counts must satisfy 2 <= min ({}) <= max ({}) and batch > 0",
                self.min_seeds, self.max_seeds
            )));
        }
        self.smooth.validate()?;
        self.pair.validate()
    }
}

/// One pair's outcome in one seed.
#[derive(Debug, Clone, Copy)]
struct PairRecord {
    dv_true: f64,
    /// NaN unless fit.
    dv: f64,
    snr_target: f64,
}

/// The outcome of one seed: its pairs and the median measured DER_SNR of its spectra.
#[derive(Debug, Clone)]
struct SeedResult {
    pairs: Vec<PairRecord>,
    median_der_snr: f64,
}

/// The result of one (smoother, S/N(0)) level.
#[derive(Debug, Clone, Serialize)]
pub struct LevelResult {
    /// "iterative" or "spline".
    pub smoothing: String,
    /// S/N(0).
    pub snr0: f64,
    /// Median target S/N over the mock's spaxels.
    pub median_snr: f64,
    /// Mean over seeds of the median measured DER_SNR of the spectra.
    pub median_snr_measured: f64,
    /// Seeds run.
    pub seeds: usize,
    /// The paper's A (fraction).
    pub bias: f64,
    pub bias_se: f64,
    /// κ (fraction).
    pub scale_bias: f64,
    pub scale_bias_se: f64,
    /// Rms of ΔV − ΔV_true over fit pairs, km/s.
    pub rms_kms: f64,
    pub rms_kms_se: f64,
    /// The same over fit pairs with target S/N > 4, km/s.
    pub rms_kms_snr_gt4: f64,
    pub rms_kms_snr_gt4_se: f64,
    /// Fit pairs, over all seeds.
    pub n_fit: usize,
    /// Pairs, over all seeds.
    pub n_total: usize,
    /// `scale_bias_se` reached the target (or the level was not adaptive).
    pub converged: bool,
    /// Wall time of the level, seconds.
    pub seconds: f64,
}

/// The whole validation.
#[derive(Debug, Clone, Serialize)]
pub struct Paper1dValidation {
    pub settings: Paper1dConfig,
    pub levels: Vec<LevelResult>,
}

fn kind_name(k: SmoothingKind) -> &'static str {
    match k {
        SmoothingKind::Iterative => "iterative",
        SmoothingKind::Spline => "spline",
    }
}

/// Cluster (by seed) robust statistics of the fit pairs.
struct Stats {
    bias: f64,
    bias_se: f64,
    kappa: f64,
    kappa_se: f64,
    rms: f64,
    rms_se: f64,
    rms4: f64,
    rms4_se: f64,
    n_fit: usize,
    n_total: usize,
}

fn stats(seeds: &[SeedResult]) -> Stats {
    let s = seeds.len() as f64;
    let corr = if s > 1.0 { s / (s - 1.0) } else { f64::NAN };
    let fit = |p: &&PairRecord| p.dv.is_finite();
    let all: Vec<&PairRecord> = seeds
        .iter()
        .flat_map(|r| r.pairs.iter())
        .filter(fit)
        .collect();
    let n_total = seeds.iter().map(|r| r.pairs.len()).sum();
    let n_fit = all.len();
    if n_fit == 0 {
        let nan = f64::NAN;
        return Stats {
            bias: nan,
            bias_se: nan,
            kappa: nan,
            kappa_se: nan,
            rms: nan,
            rms_se: nan,
            rms4: nan,
            rms4_se: nan,
            n_fit,
            n_total,
        };
    }
    // A: mean of relative errors.
    let rel = |p: &PairRecord| (p.dv - p.dv_true) / p.dv_true;
    let bias = all.iter().map(|p| rel(p)).sum::<f64>() / n_fit as f64;
    let bias_var: f64 = seeds
        .iter()
        .map(|r| {
            r.pairs
                .iter()
                .filter(fit)
                .map(|p| rel(p) - bias)
                .sum::<f64>()
                .powi(2)
        })
        .sum::<f64>()
        * corr
        / (n_fit as f64).powi(2);
    // κ: slope through the origin.
    let stt: f64 = all.iter().map(|p| p.dv_true * p.dv_true).sum();
    let slope = all.iter().map(|p| p.dv * p.dv_true).sum::<f64>() / stt;
    let k_var: f64 = seeds
        .iter()
        .map(|r| {
            r.pairs
                .iter()
                .filter(fit)
                .map(|p| p.dv_true * (p.dv - slope * p.dv_true))
                .sum::<f64>()
                .powi(2)
        })
        .sum::<f64>()
        * corr
        / (stt * stt);
    // Rms and its SE (delta method on the clustered mean square).
    let rms_of = |keep: &dyn Fn(&PairRecord) -> bool| {
        let sel: Vec<&PairRecord> = all.iter().copied().filter(|p| keep(p)).collect();
        if sel.is_empty() {
            return (f64::NAN, f64::NAN);
        }
        let n = sel.len() as f64;
        let ms = sel.iter().map(|p| (p.dv - p.dv_true).powi(2)).sum::<f64>() / n;
        let v: f64 = seeds
            .iter()
            .map(|r| {
                r.pairs
                    .iter()
                    .filter(fit)
                    .filter(|p| keep(p))
                    .map(|p| (p.dv - p.dv_true).powi(2) - ms)
                    .sum::<f64>()
                    .powi(2)
            })
            .sum::<f64>()
            * corr
            / (n * n);
        let rms = ms.sqrt();
        (rms, v.sqrt() / (2.0 * rms))
    };
    let (rms, rms_se) = rms_of(&|_| true);
    let (rms4, rms4_se) = rms_of(&|p| p.snr_target > 4.0);
    Stats {
        bias,
        bias_se: bias_var.sqrt(),
        kappa: slope - 1.0,
        kappa_se: k_var.sqrt(),
        rms,
        rms_se,
        rms4,
        rms4_se,
        n_fit,
        n_total,
    }
}

/// One level's model state: the noise sigma of every spaxel at this S/N(0).
struct Level<'a> {
    model: &'a MockModel,
    noiseless: &'a [(Vec<f64>, Vec<bool>)],
    sigmas: Vec<f64>,
}

impl Level<'_> {
    fn run_seed(
        &self,
        seed: u64,
        smooth: &SmoothConfig,
        pair: &PairConfig,
        mask: &LineMask,
    ) -> Result<SeedResult> {
        let m = self.model;
        let n = m.geometry.len();
        let c = m.ref_index();
        let specs: Vec<_> = (0..n)
            .map(|i| m.realise_spaxel(i, seed, &self.noiseless[i], self.sigmas[i]))
            .collect();
        let mut snrs: Vec<f64> = specs
            .iter()
            .filter_map(|s| der_snr(&s.flux, &s.good))
            .collect();
        snrs.sort_by(f64::total_cmp);
        let median_der_snr = if snrs.is_empty() {
            f64::NAN
        } else {
            snrs[snrs.len() / 2]
        };
        // The spaxels of one mock share their wavelengths.
        let wave = specs.first().map_or(&[][..], |s| &s.wave_aa[..]);
        let preparer = Preparer::new(wave, smooth, mask);
        let prepared: Vec<_> = specs
            .iter()
            .map(|s| preparer.prepare(s))
            .collect::<Result<_>>()?;
        let vc = m.geometry[c].v_kms;
        let pairs = (0..n)
            .filter(|&i| i != c)
            .map(|i| {
                let e = estimate_pair(&prepared[c], &prepared[i], pair);
                PairRecord {
                    dv_true: m.geometry[i].v_kms - vc,
                    dv: if e.fit { e.dv_kms } else { f64::NAN },
                    snr_target: m.geometry[i].snr_target,
                }
            })
            .collect();
        Ok(SeedResult {
            pairs,
            median_der_snr,
        })
    }
}

/// Run the paper-1d validation. `progress` is called after each batch of seeds with the level's
/// current result (for a log), and once more when the level is done.
pub fn paper_1d(
    cfg: &Paper1dConfig,
    progress: &(dyn Fn(&LevelResult, bool) + Sync),
) -> Result<Paper1dValidation> {
    cfg.validate()?;
    let mut levels = Vec::new();
    for &snr0 in &cfg.levels {
        let mut mock = cfg.mock.clone();
        mock.snr.snr0 = snr0;
        let model = MockModel::new(&mock, None)?;
        let n = model.geometry.len();
        let noiseless: Vec<_> = (0..n).map(|i| model.noiseless(i)).collect();
        let sigmas = (0..n)
            .map(|i| {
                model.noise_sigma(
                    &noiseless[i].0,
                    &noiseless[i].1,
                    model.geometry[i].snr_target,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let level = Level {
            model: &model,
            noiseless: &noiseless,
            sigmas,
        };
        let mut targets: Vec<f64> = model.geometry.iter().map(|g| g.snr_target).collect();
        targets.sort_by(f64::total_cmp);
        let median_snr = targets[targets.len() / 2];
        let mask = if cfg.line_mask {
            LineMask::with_config(mock.redshift, &cfg.mask)
        } else {
            LineMask::none()
        };
        for &kind in &cfg.smoothings {
            let t0 = std::time::Instant::now();
            let smooth = SmoothConfig {
                kind,
                ..cfg.smooth.clone()
            };
            let adaptive = median_snr >= cfg.adaptive_min_median_snr;
            let mut results: Vec<SeedResult> = Vec::new();
            let mut next = cfg.min_seeds;
            let result = loop {
                let start = results.len();
                let batch: Vec<SeedResult> = (start..next)
                    .into_par_iter()
                    .map(|k| level.run_seed(cfg.first_seed + k as u64, &smooth, &cfg.pair, &mask))
                    .collect::<Result<_>>()?;
                results.extend(batch);
                let st = stats(&results);
                let converged = !adaptive || st.kappa_se <= cfg.target_scale_bias_se;
                let measured =
                    results.iter().map(|r| r.median_der_snr).sum::<f64>() / results.len() as f64;
                let r = LevelResult {
                    smoothing: kind_name(kind).to_string(),
                    snr0,
                    median_snr,
                    median_snr_measured: measured,
                    seeds: results.len(),
                    bias: st.bias,
                    bias_se: st.bias_se,
                    scale_bias: st.kappa,
                    scale_bias_se: st.kappa_se,
                    rms_kms: st.rms,
                    rms_kms_se: st.rms_se,
                    rms_kms_snr_gt4: st.rms4,
                    rms_kms_snr_gt4_se: st.rms4_se,
                    n_fit: st.n_fit,
                    n_total: st.n_total,
                    converged,
                    seconds: t0.elapsed().as_secs_f64(),
                };
                let done = converged || results.len() >= cfg.max_seeds;
                progress(&r, done);
                if done {
                    break r;
                }
                next = (results.len() + cfg.batch).min(cfg.max_seeds);
            };
            levels.push(result);
        }
    }
    Ok(Paper1dValidation {
        settings: cfg.clone(),
        levels,
    })
}

/// One requirement of issue 3 checked on a validation.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    /// What is required.
    pub requirement: String,
    /// Levels it applies to, and whether each passes.
    pub levels: Vec<CheckedLevel>,
    /// All applicable levels pass (false when none applies).
    pub pass: bool,
}

/// One level's verdict within a [`Check`].
#[derive(Debug, Clone, Serialize)]
pub struct CheckedLevel {
    pub snr0: f64,
    pub median_snr: f64,
    pub pass: bool,
    pub detail: String,
}

/// The paper's headline figures as requirements (issue 3): iterative |κ| ≤ 1% with SE ≤ 0.3
/// points and |A| ≤ 1% within 2 SE at every level of median S/N ≥ 4 (3.99, S/N(0) = 7);
/// spline |κ| ≤ 2% at median S/N ≥ 7 (S/N(0) = 12.3).
pub fn requirements(v: &Paper1dValidation) -> Vec<Check> {
    let mut out = Vec::new();
    let mut check =
        |req: &str, kind: &str, min_median: f64, f: &dyn Fn(&LevelResult) -> (bool, String)| {
            let levels: Vec<CheckedLevel> = v
                .levels
                .iter()
                .filter(|l| l.smoothing == kind && l.median_snr >= min_median)
                .map(|l| {
                    let (pass, detail) = f(l);
                    CheckedLevel {
                        snr0: l.snr0,
                        median_snr: l.median_snr,
                        pass,
                        detail,
                    }
                })
                .collect();
            let pass = !levels.is_empty() && levels.iter().all(|l| l.pass);
            out.push(Check {
                requirement: req.to_string(),
                levels,
                pass,
            });
        };
    check(
        "iterative: |κ| ≤ 1% with scale_bias_se ≤ 0.3 points at every median S/N ≥ 4",
        "iterative",
        3.99,
        &|l| {
            let ok = l.scale_bias.abs() <= 0.01 && l.scale_bias_se <= 0.003;
            (
                ok,
                format!(
                    "κ = {:+.2} ± {:.2}%",
                    100.0 * l.scale_bias,
                    100.0 * l.scale_bias_se
                ),
            )
        },
    );
    check(
        "iterative: A consistent with |A| ≤ 1% within 2 SE at every median S/N ≥ 4",
        "iterative",
        3.99,
        &|l| {
            let ok = l.bias.abs() <= 0.01 + 2.0 * l.bias_se;
            (
                ok,
                format!("A = {:+.2} ± {:.2}%", 100.0 * l.bias, 100.0 * l.bias_se),
            )
        },
    );
    check(
        "spline: |κ| ≤ 2% at every median S/N ≥ 7",
        "spline",
        6.99,
        &|l| {
            let ok = l.scale_bias.abs() <= 0.02;
            (
                ok,
                format!(
                    "κ = {:+.2} ± {:.2}%",
                    100.0 * l.scale_bias,
                    100.0 * l.scale_bias_se
                ),
            )
        },
    );
    out
}
