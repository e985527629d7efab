//! The validation figures: paper-1d's bias and rms vs median S/N (the paper's Figs. rcbias and
//! rcstdev) and paper-2d's pass fractions, rms and bins passed vs S/N (Figs. dfxb, gapsv2),
//! drawn with [`crate::output::figures`].

use super::paper2d::{Cell, Combination, Paper2dValidation, SnrCell};
use super::{LevelResult, Paper1dValidation};
use crate::error::Result;
use crate::output::figures::{error_bar_plot, stacked_histogram, Series};
use std::path::Path;

fn by_smoother<'a>(v: &'a Paper1dValidation, kind: &str) -> Vec<&'a LevelResult> {
    let mut l: Vec<&LevelResult> = v.levels.iter().filter(|l| l.smoothing == kind).collect();
    l.sort_by(|a, b| a.median_snr.total_cmp(&b.median_snr));
    l
}

fn kinds(v: &Paper1dValidation) -> Vec<String> {
    let mut k: Vec<String> = Vec::new();
    for l in &v.levels {
        if !k.contains(&l.smoothing) {
            k.push(l.smoothing.clone());
        }
    }
    k
}

/// Bias vs median S/N: A and κ, in percent, with 1-SE error bars, per smoother.
pub fn bias_vs_snr(v: &Paper1dValidation, path: &Path) -> Result<()> {
    let mut series = Vec::new();
    for (ci, kind) in kinds(v).iter().enumerate() {
        let l = by_smoother(v, kind);
        let x: Vec<f64> = l.iter().map(|r| r.median_snr).collect();
        let pct =
            |f: &dyn Fn(&LevelResult) -> f64| l.iter().map(|r| 100.0 * f(r)).collect::<Vec<f64>>();
        series.push(
            Series::line(format!("{kind}: A"), x.clone(), pct(&|r| r.bias))
                .with_errors(pct(&|r| r.bias_se))
                .line_points()
                .colour(2 * ci),
        );
        series.push(
            Series::line(format!("{kind}: κ (slope − 1)"), x, pct(&|r| r.scale_bias))
                .with_errors(pct(&|r| r.scale_bias_se))
                .dashed()
                .colour(2 * ci + 1),
        );
    }
    error_bar_plot(
        path,
        &series,
        "paper-1d: velocity bias vs median S/N",
        "median S/N",
        "bias (%)",
        Some(0.0),
    )
}

/// Rms of ΔV − ΔV_true vs median S/N, all fit spaxels and those with S/N > 4, per smoother.
pub fn rms_vs_snr(v: &Paper1dValidation, path: &Path) -> Result<()> {
    let mut series = Vec::new();
    for (ci, kind) in kinds(v).iter().enumerate() {
        let l = by_smoother(v, kind);
        let x: Vec<f64> = l.iter().map(|r| r.median_snr).collect();
        series.push(
            Series::line(
                format!("{kind}: all fit"),
                x.clone(),
                l.iter().map(|r| r.rms_kms).collect(),
            )
            .with_errors(l.iter().map(|r| r.rms_kms_se).collect())
            .line_points()
            .colour(2 * ci),
        );
        series.push(
            Series::line(
                format!("{kind}: S/N > 4"),
                x,
                l.iter().map(|r| r.rms_kms_snr_gt4).collect(),
            )
            .with_errors(l.iter().map(|r| r.rms_kms_snr_gt4_se).collect())
            .dashed()
            .colour(2 * ci + 1),
        );
    }
    error_bar_plot(
        path,
        &series,
        "paper-1d: rms velocity error vs median S/N",
        "median S/N",
        "rms (km/s)",
        None,
    )
}

/// The 2-D figures' series style: colour by technique, solid for iterative and dashed for
/// spline (the paper's Fig. dfxb: solid iterative, dashed cubic).
fn style_2d(s: Series, c: &Combination, ci: usize) -> Series {
    let s = s.colour(ci);
    if c.smoothing == "spline" {
        s.dashed()
    } else {
        s.line_points()
    }
}

fn label_2d(c: &Combination) -> String {
    format!("{} + {}", c.technique, c.smoothing)
}

fn colour_2d(v: &Paper2dValidation, c: &Combination) -> usize {
    let mut t: Vec<&str> = Vec::new();
    for x in &v.combinations {
        if !t.contains(&x.technique.as_str()) {
            t.push(&x.technique);
        }
    }
    t.iter().position(|x| *x == c.technique).unwrap_or(0)
}

fn cell_series(
    v: &Paper2dValidation,
    cells: &dyn Fn(&Combination) -> &[SnrCell],
    y: &dyn Fn(&Cell) -> (f64, f64),
) -> Vec<Series> {
    v.combinations
        .iter()
        .map(|c| {
            let cs = cells(c);
            let x = cs.iter().map(|b| b.snr_lo).collect();
            let (yv, ye): (Vec<f64>, Vec<f64>) = cs.iter().map(|b| y(&b.cell)).unzip();
            style_2d(
                Series::line(label_2d(c), x, yv).with_errors(ye),
                c,
                colour_2d(v, c),
            )
        })
        .collect()
}

/// Fraction fit per unit S/N bin [T, T+1) vs T, per technique × smoother, with 1-SE bars
/// (the paper's Fig. dfxb, right).
pub fn pass_fraction_2d(v: &Paper2dValidation, path: &Path) -> Result<()> {
    let s = cell_series(v, &|c| &c.per_snr_bin, &|b| {
        (b.fit_fraction, b.fit_fraction_se)
    });
    error_bar_plot(
        path,
        &s,
        &format!(
            "{}: fraction fit (≥ 2 bins pass) at T ≤ S/N < T+1",
            v.settings.mock.name
        ),
        "S/N threshold T",
        "fraction fit",
        Some(1.0),
    )
}

/// Fraction fit at S/N ≥ T vs T, per technique × smoother, with 1-SE bars (Fig. dfxb, left).
pub fn cumulative_pass_2d(v: &Paper2dValidation, path: &Path) -> Result<()> {
    let s = cell_series(v, &|c| &c.cumulative, &|b| {
        (b.fit_fraction, b.fit_fraction_se)
    });
    error_bar_plot(
        path,
        &s,
        &format!(
            "{}: fraction fit (≥ 2 bins pass) at S/N ≥ T",
            v.settings.mock.name
        ),
        "S/N threshold T",
        "fraction fit",
        Some(1.0),
    )
}

/// Rms of v − v_true over the fit spaxels per unit S/N bin, per technique × smoother.
pub fn rms_2d(v: &Paper2dValidation, path: &Path) -> Result<()> {
    let s = cell_series(v, &|c| &c.per_snr_bin, &|b| (b.rms_kms, b.rms_kms_se));
    error_bar_plot(
        path,
        &s,
        &format!(
            "{}: rms velocity error vs S/N (T ≤ S/N < T+1)",
            v.settings.mock.name
        ),
        "S/N threshold T",
        "rms (km/s)",
        None,
    )
}

/// Spaxels by number of bins passing vs S/N, pooled over runs, for one combination (the
/// paper's Fig. gapsv2).
pub fn bins_passed_2d(v: &Paper2dValidation, c: &Combination, path: &Path) -> Result<()> {
    let mut values = Vec::new();
    let mut group = Vec::new();
    for b in &c.per_snr_bin {
        for (k, &n) in b.cell.by_bins_passed.iter().enumerate() {
            values.extend(std::iter::repeat_n(b.snr_lo + 0.5, n));
            group.extend(std::iter::repeat_n(k, n));
        }
    }
    let nb = v.settings.map.pair.n_bins;
    let labels: Vec<String> = (0..=nb).map(|k| format!("{k} bins pass")).collect();
    stacked_histogram(
        path,
        &values,
        &group,
        &labels,
        1.0,
        None,
        &format!(
            "{}: bins passing vs S/N ({}, {} maps)",
            v.settings.mock.name,
            label_2d(c),
            c.runs
        ),
        "S/N (DER_SNR)",
        "spaxels (all maps)",
    )
}

/// The realistic family: rms per S/N bin (bin lower edge on x) of every method, and the
/// peer's, for one configuration.
pub fn rms_realistic(
    c: &super::realistic::ConfigResult,
    peer: Option<(&str, &super::realistic::PeerRow)>,
    path: &Path,
) -> Result<()> {
    let x = |k: usize| super::realistic::SNR_BINS[k].0;
    let mut series = Vec::new();
    for (i, m) in c.methods.iter().enumerate() {
        let (xs, ys): (Vec<f64>, Vec<f64>) = m
            .bins
            .iter()
            .enumerate()
            .filter(|(_, b)| b.n_fit > 0)
            .map(|(k, b)| (x(k), b.rms_kms))
            .unzip();
        series.push(
            Series::line(m.method.clone(), xs, ys)
                .line_points()
                .colour(i),
        );
    }
    if let Some((name, row)) = peer {
        let (xs, ys): (Vec<f64>, Vec<f64>) = row
            .rms_kms
            .iter()
            .enumerate()
            .filter_map(|(k, r)| r.filter(|v| v.is_finite()).map(|v| (x(k), v)))
            .unzip();
        series.push(Series::line(name.to_string(), xs, ys).dashed().colour(5));
    }
    error_bar_plot(
        path,
        &series,
        &format!("{}: rms velocity error per S/N bin", c.name),
        "S/N bin (lower edge)",
        "rms (km/s)",
        Some(0.0),
    )
}
