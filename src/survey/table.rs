//! `velmap survey collect`: one table of the sample, a row per galaxy, as a FITS binary
//! table (`OUT/table/survey.fits`, extension `GALAXIES`, written by
//! [`crate::output::images::write_fits`] on velmap's own FITS writer, as every velmap FITS
//! product) and as CSV
//! (`OUT/table/survey.csv`, the same columns; an empty cell is a missing value), with the
//! sample figure `OUT/table/survey.png` ([`super::figure`]).
//!
//! Missing values: NaN for floats, −1 for integers, an empty string for text (in the FITS
//! table); an empty cell in the CSV. [`COLUMNS`] lists every column with its unit and meaning.

use super::manifest::Galaxy;
use super::record::{galaxy_dir, state, GalaxyRecord, State};
use crate::output::images::{write_fits, Card, ColumnData, Hdu, TableColumn, TableHdu};
use crate::{OutputSet, Result};
use std::path::{Path, PathBuf};

/// The table directory, relative to the survey directory, and its files.
pub const TABLE_DIR: &str = "table";
pub const TABLE_FITS: &str = "survey.fits";
pub const TABLE_CSV: &str = "survey.csv";
pub const TABLE_PNG: &str = "survey.png";

/// Every column: name, unit (empty: none) and meaning.
pub const COLUMNS: &[(&str, &str, &str)] = &[
    (
        "ID",
        "",
        "galaxy id (the manifest's; its outputs are in OUT/ID/)",
    ),
    ("STATUS", "", "done, failed, running or pending"),
    ("REASON", "", "why it failed, one sentence"),
    ("STAGE", "", "stage reached: read, map, fit, write, done"),
    ("INPUT", "", "the cube file"),
    ("OBJECT", "", "PLATEIFU / OBJECT from the header"),
    ("RA", "deg", "target right ascension from the header"),
    ("DEC", "deg", "target declination from the header"),
    ("Z", "", "redshift of the line mask"),
    ("Z_SOURCE", "", "given, header, measured or not-needed"),
    ("NX", "spaxel", "grid size along x"),
    ("NY", "spaxel", "grid size along y"),
    (
        "REF_X",
        "spaxel",
        "centre: the reference spaxel (zero-based x), velocity zero",
    ),
    (
        "REF_Y",
        "spaxel",
        "centre: the reference spaxel (zero-based y)",
    ),
    (
        "PA",
        "deg",
        "position angle of the major axis, east of north",
    ),
    ("N_SELECTED", "", "spaxels selected"),
    ("N_FIT_LOCAL", "", "spaxels with a local velocity"),
    (
        "N_FIT_GLOBAL",
        "",
        "spaxels fit globally (connected to the reference)",
    ),
    ("N_EDGES", "", "usable edges of the global graph"),
    ("FIT_MODEL", "", "global model"),
    ("FIT_METHOD", "", "nuts or laplace"),
    ("MAX_RHAT", "", "largest R-hat over velocities"),
    ("MIN_ESS_BULK", "", "smallest bulk ESS over velocities"),
    ("MIN_ESS_TAIL", "", "smallest tail ESS over velocities"),
    ("DIVERGENCES", "", "divergent transitions, all chains"),
    (
        "OUTLIER_EDGES",
        "",
        "edges flagged by the posterior predictive check",
    ),
    (
        "SCALE_MEAN",
        "",
        "posterior mean of the edge-error scale s (coverage rests on it)",
    ),
    ("SCALE_SD", "", "posterior sd of s"),
    (
        "N_WARNINGS",
        "",
        "warnings of the fit (in OUT/ID/status.json)",
    ),
    (
        "RE",
        "spaxel",
        "effective radius used for the rotation summary",
    ),
    (
        "RE_SOURCE",
        "",
        "manifest or half-light (white light within the footprint)",
    ),
    ("V_1RE", "km/s", "projected rotation speed at 1 R_e"),
    ("V_1RE_ERR", "km/s", "its 1-sigma error"),
    ("V_2RE", "km/s", "projected rotation speed at 2 R_e"),
    ("V_2RE_ERR", "km/s", "its 1-sigma error"),
    ("RC_SOURCE", "", "fit (posterior draws) or map (local map)"),
    ("T_READ", "s", "wall time reading the cube"),
    ("T_MAP", "s", "wall time of the local map and its outputs"),
    ("T_FIT", "s", "wall time of the global fit and its outputs"),
    ("T_TOTAL", "s", "wall time of the galaxy"),
    ("THREADS", "", "threads of the task"),
    ("HOST", "", "host the galaxy ran on"),
    ("SLURM_TASK", "", "Slurm JOBID_TASKID"),
];

/// One cell.
enum Cell {
    F(f64),
    I(i64),
    S(String),
}

fn f(v: Option<f64>) -> Cell {
    Cell::F(v.unwrap_or(f64::NAN))
}
fn i(v: Option<i64>) -> Cell {
    Cell::I(v.unwrap_or(-1))
}
fn s(v: Option<&str>) -> Cell {
    Cell::S(v.unwrap_or("").to_string())
}

/// The cells of one galaxy, in [`COLUMNS`] order.
fn row(g: &Galaxy, st: &State) -> Vec<Cell> {
    let rec: Option<&GalaxyRecord> = match st {
        State::Done(r) | State::Failed(r) => Some(r),
        _ => None,
    };
    let fit = rec.and_then(|r| r.fit.as_ref());
    let rot = rec.and_then(|r| r.rotation.as_ref());
    let u = |v: Option<usize>| i(v.map(|x| x as i64));
    let t = |get: fn(&GalaxyRecord) -> f64| f(rec.map(get).filter(|x| *x > 0.0));
    vec![
        s(Some(&g.id)),
        s(Some(st.name())),
        s(rec.and_then(|r| r.reason.as_deref())),
        s(rec.map(|r| r.stage.as_str())),
        Cell::S(g.path.display().to_string()),
        s(rec.and_then(|r| r.object.as_deref())),
        f(rec.and_then(|r| r.ra_deg)),
        f(rec.and_then(|r| r.dec_deg)),
        f(rec.and_then(|r| r.z)),
        s(rec.and_then(|r| r.z_source.as_deref())),
        u(rec.and_then(|r| r.nx)),
        u(rec.and_then(|r| r.ny)),
        u(rec.and_then(|r| r.ref_x)),
        u(rec.and_then(|r| r.ref_y)),
        f(rec.and_then(|r| r.pa_deg)),
        u(rec.and_then(|r| r.n_selected)),
        u(rec.and_then(|r| r.n_fit_local)),
        u(fit.map(|x| x.n_fit)),
        u(fit.map(|x| x.n_edges)),
        s(fit.map(|x| x.model.as_str())),
        s(fit.map(|x| x.method.as_str())),
        f(fit.map(|x| x.max_rhat)),
        f(fit.map(|x| x.min_ess_bulk)),
        f(fit.map(|x| x.min_ess_tail)),
        i(fit.map(|x| x.divergences as i64)),
        u(fit.map(|x| x.outlier_edges)),
        f(fit.map(|x| x.scale_mean)),
        f(fit.map(|x| x.scale_sd)),
        u(fit.map(|x| x.warnings.len())),
        f(rot.map(|x| x.re_spaxels)),
        s(rot.map(|x| x.re_source.as_str())),
        f(rot.map(|x| x.v_1re_kms)),
        f(rot.map(|x| x.v_1re_err_kms)),
        f(rot.map(|x| x.v_2re_kms)),
        f(rot.map(|x| x.v_2re_err_kms)),
        s(rot.map(|x| x.source.as_str())),
        t(|r| r.times.read_s),
        t(|r| r.times.map_s),
        t(|r| r.times.fit_s),
        t(|r| r.times.total_s),
        u(rec.map(|r| r.threads)),
        s(rec.map(|r| r.host.as_str())),
        s(rec.and_then(|r| r.slurm_task.as_deref())),
    ]
}

/// The table of a sample: one row per galaxy, with its state.
#[derive(Debug, Clone)]
pub struct SurveyTable {
    pub columns: Vec<TableColumn>,
}

impl SurveyTable {
    /// Rows of `galaxies` with their current state in `out`.
    pub fn build(galaxies: &[Galaxy], out: &Path) -> (SurveyTable, Vec<State>) {
        let states: Vec<State> = galaxies
            .iter()
            .map(|g| state(&galaxy_dir(out, &g.id)))
            .collect();
        let rows: Vec<Vec<Cell>> = galaxies
            .iter()
            .zip(&states)
            .map(|(g, st)| row(g, st))
            .collect();
        let columns = COLUMNS
            .iter()
            .enumerate()
            .map(|(k, (name, unit, _))| {
                let data = match rows.first().map(|r| &r[k]) {
                    Some(Cell::F(_)) | None => ColumnData::F64(
                        rows.iter()
                            .map(|r| match &r[k] {
                                Cell::F(v) => *v,
                                _ => f64::NAN,
                            })
                            .collect(),
                    ),
                    Some(Cell::I(_)) => ColumnData::I64(
                        rows.iter()
                            .map(|r| match &r[k] {
                                Cell::I(v) => *v,
                                _ => -1,
                            })
                            .collect(),
                    ),
                    Some(Cell::S(_)) => ColumnData::Str(
                        rows.iter()
                            .map(|r| match &r[k] {
                                Cell::S(v) => v.clone(),
                                _ => String::new(),
                            })
                            .collect(),
                    ),
                };
                TableColumn::new(*name, (!unit.is_empty()).then_some(*unit), data)
            })
            .collect();
        (SurveyTable { columns }, states)
    }

    /// Number of rows.
    pub fn nrows(&self) -> usize {
        self.columns.first().map_or(0, |c| c.data.len())
    }

    /// The table as CSV text: a header line of column names, then one line per galaxy.
    pub fn csv(&self) -> String {
        let quote = |v: &str| {
            if v.contains([',', '"', '\n', '\r']) {
                format!("\"{}\"", v.replace('"', "\"\""))
            } else {
                v.to_string()
            }
        };
        let mut out = self
            .columns
            .iter()
            .map(|c| c.name.clone())
            .collect::<Vec<_>>()
            .join(",");
        out.push('\n');
        for r in 0..self.nrows() {
            let cells: Vec<String> = self
                .columns
                .iter()
                .map(|c| match &c.data {
                    ColumnData::F64(v) if v[r].is_finite() => format!("{}", v[r]),
                    ColumnData::F64(_) => String::new(),
                    ColumnData::I64(v) if v[r] >= 0 => v[r].to_string(),
                    ColumnData::I64(_) => String::new(),
                    ColumnData::Str(v) => quote(&v[r]),
                })
                .collect();
            out.push_str(&cells.join(","));
            out.push('\n');
        }
        out
    }

    /// The columns with text made printable ASCII (a FITS requirement; other characters become `?`).
    fn fits_columns(&self) -> Vec<TableColumn> {
        self.columns
            .iter()
            .map(|c| match &c.data {
                ColumnData::Str(v) => TableColumn {
                    data: ColumnData::Str(
                        v.iter()
                            .map(|s| {
                                s.chars()
                                    .map(|ch| if (' '..='~').contains(&ch) { ch } else { '?' })
                                    .collect()
                            })
                            .collect(),
                    ),
                    ..c.clone()
                },
                _ => c.clone(),
            })
            .collect()
    }
}

/// Write the table (FITS and CSV) and the sample figure of `galaxies` into `out/table/`
/// (the figure as `survey.<format>`), replacing an earlier collection. Returns the files
/// written and the states.
pub fn collect(
    galaxies: &[Galaxy],
    out: &Path,
    format: crate::output::plot::FigureFormat,
) -> Result<(Vec<PathBuf>, Vec<State>)> {
    let (table, states) = SurveyTable::build(galaxies, out);
    let mut set = OutputSet::new(out.join(TABLE_DIR), true)?;
    let primary = vec![
        Card::str("ORIGIN", "velmap survey collect", ""),
        Card::str("VELMAPV", env!("CARGO_PKG_VERSION"), "velmap version"),
        Card::int("NGAL", table.nrows() as i64, "galaxies in the sample"),
    ];
    let mut hdu = TableHdu::new("GALAXIES", table.fits_columns());
    for (k, (_, _, meaning)) in COLUMNS.iter().enumerate() {
        hdu.cards
            .push(Card::str(format!("TCOMM{}", k + 1), *meaning, ""));
    }
    write_fits(&set.reserve(TABLE_FITS)?, &primary, &[Hdu::Table(hdu)])?;
    let p = set.reserve(TABLE_CSV)?;
    std::fs::write(&p, table.csv()).map_err(|e| crate::Error::output(&p, e.to_string()))?;
    let fig_name = format.file(TABLE_PNG.trim_end_matches(".png"));
    super::figure::sample_figure(&set.reserve(&fig_name)?, galaxies, &states)?;
    Ok((set.commit()?, states))
}
