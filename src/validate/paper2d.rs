//! The paper's §4 statements on a 2-D mock (`paper-2d`, the stand-in for 7991-12701): pass
//! fractions per unit S/N bin, bins-passed histograms, and bias and rms of the velocity
//! against the truth, for both techniques (centre, anchors) × both smoothers, over seeds and
//! S/N(0) levels.
//!
//! Each (level, seed) is one noisy cube ([`MockModel::realise`]); every technique × smoother
//! maps it with [`run_map`] (the settings of `velmap map`, line mask included). A spaxel's error
//! is `v − (v_true − v_true,ref)`: the truth re-referenced to the map's own reference spaxel.
//! The reference is left out of every count (it is fit by definition).
//!
//! Statistics pool the spaxels of all runs (S/N bins are bins of each spaxel's measured DER_SNR,
//! whatever the level); standard errors are clustered by run (level, seed): for a ratio
//! estimator f = Σ_s a_s / Σ_s b_s over runs s, SE² = S/(S−1) Σ_s (a_s − f b_s)² / (Σ_s b_s)².
//! The rms's SE follows from the mean square's by the delta method.

use super::accuracy::Accuracy;
use crate::error::{Error, Result};
use crate::mock::config::Layout;
use crate::mock::{MockConfig, MockModel};
use crate::progress::NoProgress;
use crate::smooth::SmoothingKind;
use crate::technique::{run_map, LocalMap, MapConfig, Technique};
use serde::Serialize;

/// Settings of the paper-2d validation.
#[derive(Debug, Clone, Serialize)]
pub struct Paper2dConfig {
    /// The mock (a `hexagon` layout, e.g. `paper-2d`).
    pub mock: MockConfig,
    /// S/N(0) levels. Default: the mock's own S/N(0) (50 for paper-2d).
    pub levels: Vec<f64>,
    /// Seeds per level: `first_seed .. first_seed + seeds`. Default 5.
    pub seeds: usize,
    /// First seed. Default 1 (the seed of `velmap demo`).
    pub first_seed: u64,
    /// Techniques to run. Default both (center, anchors).
    pub techniques: Vec<Technique>,
    /// Smoothers to run. Default both (iterative, spline).
    pub smoothings: Vec<SmoothingKind>,
    /// Everything else of the map (smoother settings, estimator, line mask, selection); the
    /// technique and the smoother kind are set per run. Default [`MapConfig::default`].
    pub map: MapConfig,
}

impl Paper2dConfig {
    /// The defaults above for `mock`.
    pub fn new(mock: MockConfig) -> Self {
        Self {
            levels: vec![mock.snr.snr0],
            mock,
            seeds: 5,
            first_seed: 1,
            techniques: vec![Technique::Center, Technique::Anchors],
            smoothings: vec![SmoothingKind::Iterative, SmoothingKind::Spline],
            map: MapConfig::default(),
        }
    }

    fn validate(&self) -> Result<()> {
        if !matches!(self.mock.layout, Layout::Hexagon { .. }) {
            return Err(Error::config(format!(
                "mock '{}' is not a 2-D (hexagon) mock; the 2-D validation needs one such as paper-2d",
                self.mock.name
            )));
        }
        if self.levels.is_empty() || self.levels.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(Error::config("the S/N(0) levels must be positive numbers"));
        }
        if self.seeds == 0 || self.techniques.is_empty() || self.smoothings.is_empty() {
            return Err(Error::config(
                "the 2-D validation needs at least one seed, one technique and one smoother",
            ));
        }
        self.map.smooth.validate()?;
        self.map.pair.validate()
    }
}

/// One selected spaxel (not the reference) of one map.
#[derive(Debug, Clone, Copy)]
struct Rec {
    snr: f64,
    fit: bool,
    bins_pass: usize,
    /// v − v_true (re-referenced), km/s; NaN unless fit.
    err: f64,
}

/// One map of one (level, seed): its spaxels.
#[derive(Debug, Clone)]
struct Run {
    recs: Vec<Rec>,
}

/// A ratio Σa/Σb over runs with its run-clustered standard error.
fn ratio(parts: &[(f64, f64)]) -> (f64, f64) {
    let a: f64 = parts.iter().map(|p| p.0).sum();
    let b: f64 = parts.iter().map(|p| p.1).sum();
    if b <= 0.0 {
        return (f64::NAN, f64::NAN);
    }
    let f = a / b;
    let s = parts.len() as f64;
    if s < 2.0 {
        return (f, f64::NAN);
    }
    let v = parts.iter().map(|p| (p.0 - f * p.1).powi(2)).sum::<f64>() * s / (s - 1.0) / (b * b);
    (f, v.sqrt())
}

/// Pass fraction, bias and rms of the spaxels `keep` selects, pooled over runs.
#[derive(Debug, Clone, Serialize)]
pub struct Cell {
    /// Spaxels (over all runs).
    pub n: usize,
    /// Of them, fit.
    pub n_fit: usize,
    /// `n_fit / n`, and its standard error (clustered by run).
    pub fit_fraction: f64,
    pub fit_fraction_se: f64,
    /// Spaxels by bins passing in their own pair: entry k = k bins.
    pub by_bins_passed: Vec<usize>,
    /// Mean of v − v_true over the fit spaxels, km/s, and its SE.
    pub bias_kms: f64,
    pub bias_kms_se: f64,
    /// Rms of v − v_true over the fit spaxels, km/s, and its SE.
    pub rms_kms: f64,
    pub rms_kms_se: f64,
    /// Median |v − v_true| over the fit spaxels, km/s (robust to the few wrong peaks that
    /// dominate the rms).
    pub median_abs_kms: f64,
}

fn cell(runs: &[Run], n_bins: usize, keep: &dyn Fn(&Rec) -> bool) -> Cell {
    let mut by = vec![0usize; n_bins + 1];
    let (mut pf, mut pb, mut pm) = (Vec::new(), Vec::new(), Vec::new());
    let mut abs = Vec::new();
    for r in runs {
        let sel: Vec<&Rec> = r.recs.iter().filter(|x| keep(x)).collect();
        let nf = sel.iter().filter(|x| x.fit).count() as f64;
        for x in &sel {
            by[x.bins_pass.min(n_bins)] += 1;
        }
        pf.push((nf, sel.len() as f64));
        let e: Vec<f64> = sel.iter().filter(|x| x.fit).map(|x| x.err).collect();
        pb.push((e.iter().sum(), nf));
        pm.push((e.iter().map(|v| v * v).sum(), nf));
        abs.extend(e.iter().map(|v| v.abs()));
    }
    abs.sort_by(f64::total_cmp);
    let (f, fse) = ratio(&pf);
    let (b, bse) = ratio(&pb);
    let (ms, mse) = ratio(&pm);
    let rms = ms.sqrt();
    Cell {
        n: pf.iter().map(|p| p.1).sum::<f64>() as usize,
        n_fit: pf.iter().map(|p| p.0).sum::<f64>() as usize,
        fit_fraction: f,
        fit_fraction_se: fse,
        by_bins_passed: by,
        bias_kms: b,
        bias_kms_se: bse,
        rms_kms: rms,
        rms_kms_se: mse / (2.0 * rms),
        median_abs_kms: if abs.is_empty() {
            f64::NAN
        } else {
            abs[abs.len() / 2]
        },
    }
}

/// A [`Cell`] of the spaxels with `snr_lo ≤ S/N < snr_hi`.
#[derive(Debug, Clone, Serialize)]
pub struct SnrCell {
    pub snr_lo: f64,
    /// Upper edge (∞ for the cumulative "S/N ≥ snr_lo" cells).
    pub snr_hi: f64,
    #[serde(flatten)]
    pub cell: Cell,
}

/// One technique × smoother over all levels and seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Combination {
    pub technique: String,
    pub smoothing: String,
    /// Maps made (levels × seeds).
    pub runs: usize,
    /// All selected spaxels but the reference, per level (S/N(0), cell).
    pub per_level: Vec<(f64, Cell)>,
    /// All levels pooled.
    pub all: Cell,
    /// Per unit S/N bin [T, T+1) (the paper's Fig. dfxb, right; Fig. gapsv2's histogram).
    pub per_snr_bin: Vec<SnrCell>,
    /// S/N ≥ T (Fig. dfxb, left).
    pub cumulative: Vec<SnrCell>,
    /// S/N < 5 (the paper's "low S/N", where anchors should be ahead of centre).
    pub below_snr5: Cell,
    /// Wall time of the maps, seconds.
    pub seconds: f64,
}

/// One of the paper's §4 statements, checked.
#[derive(Debug, Clone, Serialize)]
pub struct Statement {
    /// The statement, with the paper's number.
    pub requirement: String,
    /// What was measured (a fraction or a difference of fractions) and its SE.
    pub value: f64,
    pub se: f64,
    pub pass: bool,
    pub detail: String,
}

/// The whole 2-D validation.
#[derive(Debug, Clone, Serialize)]
pub struct Paper2dValidation {
    pub settings: Paper2dConfig,
    pub combinations: Vec<Combination>,
    pub requirements: Vec<Statement>,
}

impl Paper2dValidation {
    /// The combination of `technique` and `smoothing`, if it was run.
    pub fn get(&self, technique: Technique, smoothing: SmoothingKind) -> Option<&Combination> {
        let (t, s) = (technique.to_string(), smoothing.to_string());
        self.combinations
            .iter()
            .find(|c| c.technique == t && c.smoothing == s)
    }
}

fn records(map: &LocalMap, truth_kms: &[f64]) -> Vec<Rec> {
    let vref = truth_kms[map.spaxels[map.reference].index];
    map.spaxels
        .iter()
        .enumerate()
        .filter(|(i, s)| *i != map.reference && s.snr.is_finite())
        .map(|(_, s)| Rec {
            snr: s.snr,
            fit: s.fit,
            bins_pass: s.n_bins_pass,
            err: if s.fit {
                s.v_kms - (truth_kms[s.index] - vref)
            } else {
                f64::NAN
            },
        })
        .collect()
}

/// Accuracy of one map against its truth (for logs): the same numbers as [`Cell`] for one run.
pub fn map_accuracy(map: &LocalMap, truth_kms: &[f64]) -> Accuracy {
    let e: Vec<f64> = records(map, truth_kms)
        .iter()
        .filter(|r| r.fit)
        .map(|r| r.err)
        .collect();
    super::accuracy::summarise(&e, None)
}

fn combination(
    technique: Technique,
    smoothing: SmoothingKind,
    levels: &[f64],
    runs: &[(usize, Run)],
    n_bins: usize,
    seconds: f64,
) -> Combination {
    let all: Vec<Run> = runs.iter().map(|r| r.1.clone()).collect();
    let per_level = levels
        .iter()
        .enumerate()
        .map(|(k, &snr0)| {
            let rs: Vec<Run> = runs
                .iter()
                .filter(|r| r.0 == k)
                .map(|r| r.1.clone())
                .collect();
            (snr0, cell(&rs, n_bins, &|_| true))
        })
        .collect();
    let max_snr = all
        .iter()
        .flat_map(|r| r.recs.iter().map(|x| x.snr))
        .fold(0.0f64, f64::max);
    let top = (max_snr.floor() as usize).min(10_000);
    let per_snr_bin = (0..=top)
        .map(|k| {
            let lo = k as f64;
            SnrCell {
                snr_lo: lo,
                snr_hi: lo + 1.0,
                cell: cell(&all, n_bins, &|x| x.snr >= lo && x.snr < lo + 1.0),
            }
        })
        .filter(|c| c.cell.n > 0)
        .collect();
    let cumulative = (0..=top)
        .map(|k| {
            let lo = k as f64;
            SnrCell {
                snr_lo: lo,
                snr_hi: f64::INFINITY,
                cell: cell(&all, n_bins, &|x| x.snr >= lo),
            }
        })
        .filter(|c| c.cell.n > 0)
        .collect();
    Combination {
        technique: technique.to_string(),
        smoothing: smoothing.to_string(),
        runs: all.len(),
        per_level,
        all: cell(&all, n_bins, &|_| true),
        below_snr5: cell(&all, n_bins, &|x| x.snr < 5.0),
        per_snr_bin,
        cumulative,
        seconds,
    }
}

/// Run the 2-D validation. `progress` gets one line per map made (for a log).
pub fn paper_2d(cfg: &Paper2dConfig, progress: &dyn Fn(&str)) -> Result<Paper2dValidation> {
    cfg.validate()?;
    let nt = cfg.techniques.len() * cfg.smoothings.len();
    let mut runs: Vec<Vec<(usize, Run)>> = vec![Vec::new(); nt];
    let mut seconds = vec![0.0; nt];
    for (li, &snr0) in cfg.levels.iter().enumerate() {
        let mut mock = cfg.mock.clone();
        mock.snr.snr0 = snr0;
        let model = MockModel::new(&mock, None)?;
        for k in 0..cfg.seeds {
            let seed = cfg.first_seed + k as u64;
            let m = model.realise(seed)?;
            for (ti, &technique) in cfg.techniques.iter().enumerate() {
                for (si, &kind) in cfg.smoothings.iter().enumerate() {
                    let mut map_cfg = cfg.map.clone();
                    map_cfg.technique = technique;
                    map_cfg.smooth.kind = kind;
                    let t0 = std::time::Instant::now();
                    let map = run_map(&m.cube, &map_cfg, &NoProgress)?;
                    let dt = t0.elapsed().as_secs_f64();
                    let recs = records(&map, &m.truth.vel_kms);
                    let nf = recs.iter().filter(|r| r.fit).count();
                    let acc = map_accuracy(&map, &m.truth.vel_kms);
                    progress(&format!(
                        "S/N(0) {snr0} seed {seed} {technique:>7} {kind:>9}: fit {nf}/{} ({:.1}%), bias {:+.2} km/s, rms {:.2} km/s, {:.1} s",
                        recs.len(),
                        100.0 * nf as f64 / recs.len().max(1) as f64,
                        acc.bias_kms,
                        acc.rms_kms,
                        dt
                    ));
                    let i = ti * cfg.smoothings.len() + si;
                    runs[i].push((li, Run { recs }));
                    seconds[i] += dt;
                }
            }
        }
    }
    let nb = cfg.map.pair.n_bins;
    let mut combinations = Vec::new();
    for (ti, &technique) in cfg.techniques.iter().enumerate() {
        for (si, &kind) in cfg.smoothings.iter().enumerate() {
            let i = ti * cfg.smoothings.len() + si;
            combinations.push(combination(
                technique,
                kind,
                &cfg.levels,
                &runs[i],
                nb,
                seconds[i],
            ));
        }
    }
    let mut v = Paper2dValidation {
        settings: cfg.clone(),
        combinations,
        requirements: Vec::new(),
    };
    v.requirements = statements(&v);
    Ok(v)
}

/// The fit fraction, its SE and the count of the cell `[lo, hi)` (a unit bin, or S/N ≥ lo
/// when `hi` is infinite).
fn fraction_in(c: &Combination, lo: f64, hi: f64) -> Option<(f64, f64, usize)> {
    let cells = if hi.is_infinite() {
        &c.cumulative
    } else {
        &c.per_snr_bin
    };
    cells
        .iter()
        .find(|x| x.snr_lo == lo && x.snr_hi == hi)
        .map(|x| (x.cell.fit_fraction, x.cell.fit_fraction_se, x.cell.n))
}

/// The paper's §4 statements (made on 7991-12701) as requirements on the mock. A statement
/// whose combination (or S/N range) was not run fails with a detail saying so.
pub fn statements(v: &Paper2dValidation) -> Vec<Statement> {
    use SmoothingKind::{Iterative, Spline};
    use Technique::{Anchors, Center};
    let mut out = Vec::new();
    let pct = |f: f64| 100.0 * f;
    let mut min_frac = |req: &str, t: Technique, k: SmoothingKind, lo: f64, hi: f64, min: f64| {
        let got = v.get(t, k).and_then(|c| {
            if lo == 0.0 && hi.is_infinite() {
                Some((c.all.fit_fraction, c.all.fit_fraction_se, c.all.n))
            } else {
                fraction_in(c, lo, hi)
            }
        });
        out.push(match got {
            Some((f, se, n)) if n > 0 => Statement {
                requirement: req.to_string(),
                value: f,
                se,
                pass: f >= min,
                detail: format!("{:.1} ± {:.1}% of {n} spaxels fit", pct(f), pct(se)),
            },
            _ => Statement {
                requirement: req.to_string(),
                value: f64::NAN,
                se: f64::NAN,
                pass: false,
                detail: "not measured (combination not run or no spaxel in the S/N range)"
                    .to_string(),
            },
        });
    };
    min_frac(
        "center + iterative: ≥ 78% of the spaxels of any S/N fit (paper §4, Fig. gapsv2)",
        Center,
        Iterative,
        0.0,
        f64::INFINITY,
        0.78,
    );
    min_frac(
        "anchors + iterative: ≥ 78% of the spaxels of any S/N fit (issue 3)",
        Anchors,
        Iterative,
        0.0,
        f64::INFINITY,
        0.78,
    );
    min_frac(
        "center + iterative: ≳ 96% fit at S/N ≥ 4 (paper §4; checked as ≥ 96%)",
        Center,
        Iterative,
        4.0,
        f64::INFINITY,
        0.96,
    );
    min_frac(
        "anchors + iterative: ≥ 90% fit at S/N in [4, 5) (paper §4, Fig. dfxb)",
        Anchors,
        Iterative,
        4.0,
        5.0,
        0.90,
    );
    min_frac(
        "anchors + spline: ≥ 95% fit at S/N ≥ 4 (paper §4, Fig. dfxb)",
        Anchors,
        Spline,
        4.0,
        f64::INFINITY,
        0.95,
    );
    // Anchors ahead of centre at low S/N (S/N < 5), per smoother: paired by run.
    for k in [Iterative, Spline] {
        let req = format!(
            "{k}: anchors ahead of centre at low S/N (fit fraction at S/N < 5, anchors − centre > 0; paper §4)"
        );
        let low = |t: Technique| {
            v.get(t, k).map(|c| {
                (
                    c.below_snr5.fit_fraction,
                    c.below_snr5.fit_fraction_se,
                    c.below_snr5.n,
                )
            })
        };
        out.push(match (low(Anchors), low(Center)) {
            (Some((fa, sa, na)), Some((fc, sc, nc))) if na > 0 && nc > 0 => {
                let d = fa - fc;
                let se = sa.hypot(sc);
                Statement {
                    requirement: req,
                    value: d,
                    se,
                    pass: d > 0.0,
                    detail: format!(
                        "anchors {:.1} ± {:.1}% vs centre {:.1} ± {:.1}% ({na} spaxels); difference {:+.1} ± {:.1} points",
                        pct(fa),
                        pct(sa),
                        pct(fc),
                        pct(sc),
                        pct(d),
                        pct(se)
                    ),
                }
            }
            _ => Statement {
                requirement: req,
                value: f64::NAN,
                se: f64::NAN,
                pass: false,
                detail: "not measured (a technique not run, or no spaxel with S/N < 5)"
                    .to_string(),
            },
        });
    }
    out
}
