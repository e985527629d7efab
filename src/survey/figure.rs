//! The sample figure of `velmap survey collect`: every done galaxy's folded major-axis
//! rotation curve against R / R_e, with the speeds at 1 and 2 R_e and their errors.

use super::manifest::Galaxy;
use super::record::State;
use crate::output::figures::{curves_with_bands, Panel, Series};
use crate::Result;
use std::path::Path;

/// Draw the figure of `galaxies` (with their `states`) into `path`.
pub fn sample_figure(path: &Path, galaxies: &[Galaxy], states: &[State]) -> Result<()> {
    let count = |n: &str| states.iter().filter(|s| s.name() == n).count();
    let mut series = Vec::new();
    let (mut px, mut py, mut pe) = (Vec::new(), Vec::new(), Vec::new());
    for (k, st) in states.iter().enumerate() {
        let State::Done(rec) = st else { continue };
        let Some(rot) = &rec.rotation else { continue };
        let re = rot.re_spaxels;
        series.push(
            Series::line(
                "",
                rot.curve_r.iter().map(|r| r / re).collect(),
                rot.curve_v.clone(),
            )
            .colour(k),
        );
        for (x, v, e) in [
            (1.0, rot.v_1re_kms, rot.v_1re_err_kms),
            (2.0, rot.v_2re_kms, rot.v_2re_err_kms),
        ] {
            if v.is_finite() {
                px.push(x);
                py.push(v);
                pe.push(if e.is_finite() { e } else { 0.0 });
            }
        }
    }
    let n_curves = series.len();
    series.push(
        Series::line("V at 1 and 2 R_e (1-sigma)", px, py)
            .with_errors(pe)
            .points()
            .colour(0),
    );
    let panel = Panel {
        title: format!("{n_curves} folded major-axis rotation curves"),
        series,
    };
    curves_with_bands(
        path,
        &[panel],
        &format!(
            "{} galaxies: {} done, {} failed, {} left",
            galaxies.len(),
            count("done"),
            count("failed"),
            count("pending") + count("running")
        ),
        "R / R_e",
        "projected rotation speed (km/s)",
        None,
    )
}
