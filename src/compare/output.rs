//! What `velmap compare` writes, as one output set (staged, then swapped in whole):
//! `compare.json` (the [`Comparison`]), `compare.csv` (one row per spaxel) and the figures
//! [`COMPARE_FIGURES`].
//!
//! `compare.csv` columns: `x, y` (zero-based), `dap_binid` (the DAP's stellar bin, -1 none),
//! `unit_spaxels` (spaxels in its DAP bin), `unit` (index of the compared unit, -1 when not
//! compared), `velmap_good, dap_good, dap_donotuse` (0/1), `velmap_vel_kms, velmap_err_kms`
//! (own frame), `velmap_snr`, `velmap_dap_frame_kms` (u_ref ⊕ V, with REFCZ),
//! `dap_vel_kms, dap_err_kms, dap_snr`, `diff_kms` ((û ⊕ V) − the DAP value of its bin, the
//! robust offset removed) and `chi`. Empty fields: no value.

use super::Comparison;
use crate::error::Result;
use crate::output::plot::FigureFormat;
use crate::OutputSet;
use std::fmt::Write;

/// The data files of a comparison.
pub const COMPARE_OUTPUTS: &[&str] = &["compare.json", "compare.csv"];
/// Its figures (stems; the file is STEM.png, .svg or .pdf by `--figure-format`).
pub const COMPARE_FIGURES: &[&str] = &["compare_diff_map", "compare_scatter", "compare_rms_snr"];

/// The figure file names in `format`.
pub fn compare_figure_files(format: FigureFormat) -> Vec<String> {
    COMPARE_FIGURES.iter().map(|s| format.file(s)).collect()
}

fn num(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.6}")
    } else {
        String::new()
    }
}

/// The text of compare.csv.
pub fn compare_csv(c: &Comparison) -> String {
    let mut s = String::from(
        "x,y,dap_binid,unit_spaxels,unit,velmap_good,dap_good,dap_donotuse,velmap_vel_kms,velmap_err_kms,velmap_snr,velmap_dap_frame_kms,dap_vel_kms,dap_err_kms,dap_snr,diff_kms,chi\n",
    );
    for r in &c.spaxels {
        writeln!(
            s,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.x,
            r.y,
            r.dap_binid,
            r.unit_spaxels,
            r.unit,
            r.velmap_good as u8,
            r.dap_good as u8,
            r.dap_donotuse as u8,
            num(r.velmap_vel_kms),
            num(r.velmap_err_kms),
            num(r.velmap_snr),
            num(r.velmap_dap_frame_kms),
            num(r.dap_vel_kms),
            num(r.dap_err_kms),
            num(r.dap_snr),
            num(r.diff_kms),
            num(r.chi)
        )
        .unwrap();
    }
    s
}

fn write(path: &std::path::Path, text: &str) -> Result<()> {
    std::fs::write(path, text).map_err(|e| crate::Error::output(path, e.to_string()))
}

/// Write compare.json, compare.csv and the figures into `out` (commit is the caller's).
pub fn write_compare_outputs(
    c: &Comparison,
    format: FigureFormat,
    out: &mut OutputSet,
) -> Result<()> {
    write(
        &out.reserve("compare.json")?,
        &(crate::output::summary::to_json(c)? + "\n"),
    )?;
    write(&out.reserve("compare.csv")?, &compare_csv(c))?;
    super::figures::difference_map(&out.reserve(&format.file(COMPARE_FIGURES[0]))?, c)?;
    super::figures::scatter(&out.reserve(&format.file(COMPARE_FIGURES[1]))?, c)?;
    super::figures::rms_vs_snr(&out.reserve(&format.file(COMPARE_FIGURES[2]))?, c)?;
    Ok(())
}
