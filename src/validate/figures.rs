//! The validation figures (the paper's Figs. rcbias and rcstdev), drawn with
//! [`crate::output::figures::error_bar_plot`].

use super::{LevelResult, Paper1dValidation};
use crate::error::Result;
use crate::output::figures::{error_bar_plot, Series};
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
