//! The spatial correlation of a cube's noise: read from the MaNGA DRP's correlation tables
//! (`GCORREL`, `RCORREL`, `ICORREL`, `ZCORREL`), summarised as a Gaussian correlation length,
//! and turned into the distances beyond which two spaxels' noise counts as independent.
//!
//! A MaNGA cube is rebuilt from dithered fibre exposures, so neighbouring spaxels share
//! photons and their noise is correlated. The DRP gives, for each of the g, r, i, z
//! broadband images, the correlation matrix of one wavelength channel (header `BBINDEX`)
//! as a sparse binary table of the upper triangle (Westfall et al. 2019, AJ 158, 231, §6.2;
//! the MaNGA DAP's `Covariance.from_fits` reads the same layout):
//!
//! | column | type | content |
//! |---|---|---|
//! | `INDXI_C1`, `INDXI_C2` | integer | grid coordinates of spaxel i: x (FITS NAXIS1) and y (NAXIS2), zero-based |
//! | `INDXJ_C1`, `INDXJ_C2` | integer | the same for spaxel j |
//! | `RHOIJ` | float | correlation coefficient of the noise of spaxels i and j |
//!
//! with the header keywords `COVTYPE = 'Correlation'`, `COVSHAPE = '(N, N)'` (N = nx·ny
//! spaxels) and `BBINDEX` (zero-based wavelength channel). Pairs absent from the table have a
//! correlation below the writer's cutoff.
//!
//! [`CorrelationTable::estimate`] summarises a table as the mean ρ of its pairs at each spaxel
//! distance D and the length L of the Gaussian `ρ(D) = exp(−(D/L)²/2)` fitted to those means
//! by least squares over 0 < D ≤ [`FIT_MAX_DISTANCE`]. A cube reads the r-band table when it
//! has one, else g, i, z in that order ([`CorrelationHdus`]); a cube without any has the
//! Westfall et al. (2019) Gaussian, L = [`WESTFALL_LENGTH`] ([`SpatialCorrelation::westfall`]).
//!
//! From L follow the distances of [`SpatialCorrelation::independent_distance`] (ρ = 0.11),
//! [`SpatialCorrelation::bright_distance`] (ρ = 0.01) and
//! [`SpatialCorrelation::anchor_distance`] (ρ = 0.03), which set
//! `EdgeSetConfig::neighbour_min_distance`, `EdgeSetConfig::bright_min_distance`,
//! `AnchorConfig::min_pair_distance` and `AnchorConfig::min_radius`; with L = 1.92 they are
//! 4, 6, 4 and 5 spaxels.

use crate::error::{Error, Result};
use crate::fits::{table::ColumnType, ColumnSpec};
use crate::fits::{Card, Column, ColumnFormat, ColumnValues, FitsReader, FitsWriter, Hdu, Value};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// MaNGA's correlation length, spaxels: ρ(D) = exp(−(D/1.92)²/2) (Westfall et al. 2019, §6.2:
/// ρ = 0.87 at D = 1, 0.58 at 2, 0.30 at 3, 0.11 at 4).
pub const WESTFALL_LENGTH: f64 = 1.92;
/// The correlation at and below which two spaxels' noise counts as independent for an edge or
/// a patch (dimensionless): 0.11, MaNGA's ρ at 4 spaxels.
pub const RHO_INDEPENDENT: f64 = 0.11;
/// The correlation at and below which an automatic anchor may sit from the reference
/// (dimensionless): 0.03, MaNGA's ρ at 5 spaxels; anchors carry every patch's velocities, so
/// they are kept farther out than an edge.
pub const RHO_ANCHOR: f64 = 0.03;
/// The correlation at and below which two *bright* spectra's noise counts as independent for
/// an edge (dimensionless): 0.01, MaNGA's ρ at 6 spaxels. At high S/N the pull of a shared
/// noise of even ρ = 0.11 towards zero shift is larger than the edge's error (docs/global.md
/// "Session 17"), so bright pairs are kept farther apart than [`RHO_INDEPENDENT`].
pub const RHO_BRIGHT: f64 = 0.01;
/// The adjacent spaxels' noise correlation (dimensionless) at and above which a cube's noise
/// counts as spatially correlated ([`SpatialCorrelation::correlated`]): 0.15, far above what
/// independent noise measures from the spectra (0.00-0.01 on the paper-2d and an independent-noise
/// realistic mock) and far below MaNGA's 0.87 (0.81-0.86 measured; [`super::noise_measure`]),
/// so that a cube resampled with a smaller kernel than MaNGA's still counts.
pub const RHO_CORRELATED: f64 = 0.15;
/// The largest spaxel distance whose mean correlation enters the fit of L, spaxels: 6, where
/// MaNGA's ρ is 0.008, still above the tables' cutoffs.
pub const FIT_MAX_DISTANCE: f64 = 6.0;
/// The range of correlation lengths the fit accepts, spaxels.
pub const LENGTH_RANGE: (f64, f64) = (0.1, 20.0);

/// Where a cube's correlation length comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum CorrelationSource {
    /// No correlation table in the file: MaNGA's Gaussian of Westfall et al. (2019).
    #[serde(rename = "Westfall et al. 2019 default")]
    Westfall2019,
    /// The DRP's g-band table.
    #[serde(rename = "GCORREL")]
    Gcorrel,
    /// The DRP's r-band table.
    #[serde(rename = "RCORREL")]
    Rcorrel,
    /// The DRP's i-band table.
    #[serde(rename = "ICORREL")]
    Icorrel,
    /// The DRP's z-band table.
    #[serde(rename = "ZCORREL")]
    Zcorrel,
}

impl CorrelationSource {
    /// The correlation tables, in the order of preference: r, then g, i, z.
    pub const TABLES: [CorrelationSource; 4] = [
        CorrelationSource::Rcorrel,
        CorrelationSource::Gcorrel,
        CorrelationSource::Icorrel,
        CorrelationSource::Zcorrel,
    ];

    /// The EXTNAME of a table, or the words of the default.
    pub fn name(self) -> &'static str {
        match self {
            CorrelationSource::Westfall2019 => "Westfall et al. 2019 default",
            CorrelationSource::Gcorrel => "GCORREL",
            CorrelationSource::Rcorrel => "RCORREL",
            CorrelationSource::Icorrel => "ICORREL",
            CorrelationSource::Zcorrel => "ZCORREL",
        }
    }

    /// The table an EXTNAME names, if any.
    pub fn from_extname(name: &str) -> Option<Self> {
        Self::TABLES.into_iter().find(|s| s.name() == name)
    }
}

/// The mean correlation of a table's pairs at one spaxel distance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DistanceMean {
    /// Spaxel distance D = √(Δx² + Δy²), spaxels.
    pub distance_spaxels: f64,
    /// Mean ρ of the pairs at that distance.
    pub mean_rho: f64,
    /// Number of pairs.
    pub n_pairs: usize,
}

/// The spatial correlation of a cube's noise, as the Gaussian length the distances follow from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatialCorrelation {
    /// Correlation length L of ρ(D) = exp(−(D/L)²/2), spaxels.
    pub length_spaxels: f64,
    /// Where L comes from (`RCORREL`, ..., or `Westfall et al. 2019 default`).
    pub source: CorrelationSource,
    /// The mean ρ of the table's pairs per distance up to [`FIT_MAX_DISTANCE`] (empty for the
    /// default).
    #[serde(default)]
    pub by_distance: Vec<DistanceMean>,
    /// For a cube without a table: the correlation of adjacent spaxels' noise measured from
    /// its spectra ([`super::noise_measure`]), `None` when not measured or not measurable.
    /// It decides [`Self::correlated`] only; the distances still follow the Westfall length.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured_adjacent_rho: Option<f64>,
}

impl Default for SpatialCorrelation {
    fn default() -> Self {
        Self::westfall()
    }
}

impl SpatialCorrelation {
    /// MaNGA's Gaussian, L = [`WESTFALL_LENGTH`]: the correlation of a cube without tables.
    pub fn westfall() -> Self {
        SpatialCorrelation {
            length_spaxels: WESTFALL_LENGTH,
            source: CorrelationSource::Westfall2019,
            by_distance: Vec::new(),
            measured_adjacent_rho: None,
        }
    }

    /// Whether adjacent spaxels' noise is correlated: ρ(1) ≥ [`RHO_CORRELATED`] from the
    /// cube's table or, without one, from its spectra ([`Self::measured_adjacent_rho`]);
    /// `false` when neither is known (an edge file, a single spectrum).
    pub fn correlated(&self) -> bool {
        match self.source {
            CorrelationSource::Westfall2019 => self
                .measured_adjacent_rho
                .is_some_and(|r| r >= RHO_CORRELATED),
            _ => self.rho(1.0) >= RHO_CORRELATED,
        }
    }

    /// The Gaussian's correlation at `d_spaxels`.
    pub fn rho(&self, d_spaxels: f64) -> f64 {
        (-0.5 * (d_spaxels / self.length_spaxels).powi(2)).exp()
    }

    /// The distance at which the Gaussian falls to `rho` (0 < rho < 1), L √(−2 ln ρ), rounded
    /// to whole spaxels: spaxels sit on a unit grid, and whole numbers keep the defaults
    /// exact (4.03 → 4 for ρ = 0.11 and L = 1.92).
    pub fn distance_at(&self, rho: f64) -> f64 {
        (self.length_spaxels * (-2.0 * rho.ln()).sqrt()).round()
    }

    /// The smallest distance at which two spaxels' noise counts as independent
    /// ([`RHO_INDEPENDENT`]), spaxels: the default `EdgeSetConfig::neighbour_min_distance` and
    /// `AnchorConfig::min_pair_distance` (4 for L = 1.92, 2.1 L in general).
    pub fn independent_distance(&self) -> f64 {
        self.distance_at(RHO_INDEPENDENT)
    }

    /// The smallest distance of an edge between two bright spectra ([`RHO_BRIGHT`]), spaxels:
    /// the default `EdgeSetConfig::bright_min_distance` (6 for L = 1.92, 3.03 L in general).
    pub fn bright_distance(&self) -> f64 {
        self.distance_at(RHO_BRIGHT)
    }

    /// The smallest distance of an automatic anchor from the reference ([`RHO_ANCHOR`]),
    /// spaxels: the default `AnchorConfig::min_radius` (5 for L = 1.92, 2.65 L in general).
    pub fn anchor_distance(&self) -> f64 {
        self.distance_at(RHO_ANCHOR)
    }
}

/// One pair of a correlation table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorrelationPair {
    /// Spaxel i, `(x, y)` zero-based.
    pub i: (usize, usize),
    /// Spaxel j.
    pub j: (usize, usize),
    /// Correlation of their noise.
    pub rho: f64,
}

/// A correlation table in the DRP layout (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct CorrelationTable {
    /// Grid size `(nx, ny)`; `COVSHAPE` is `(nx·ny, nx·ny)`.
    pub grid: (usize, usize),
    /// The wavelength channel the correlation is of (`BBINDEX`, zero-based).
    pub bbindex: usize,
    /// The pairs, upper triangle (i before j in x-major order, as the DRP writes them).
    pub pairs: Vec<CorrelationPair>,
}

const COLUMNS: [&str; 5] = ["INDXI_C1", "INDXI_C2", "INDXJ_C1", "INDXJ_C2", "RHOIJ"];

/// `(N, N)` of a `COVSHAPE` value.
fn parse_covshape(s: &str) -> Option<usize> {
    let inner = s.trim().strip_prefix('(')?.strip_suffix(')')?;
    let v: Vec<usize> = inner
        .split(',')
        .map(|t| t.trim().parse().ok())
        .collect::<Option<_>>()?;
    match v.as_slice() {
        [a, b] if a == b => Some(*a),
        _ => None,
    }
}

fn integers(c: &Column) -> Option<Vec<i64>> {
    if c.format.repeat != 1 {
        return None;
    }
    Some(match &c.values {
        ColumnValues::U8(v) => v.iter().map(|&x| x as i64).collect(),
        ColumnValues::I16(v) => v.iter().map(|&x| x as i64).collect(),
        ColumnValues::I32(v) => v.iter().map(|&x| x as i64).collect(),
        ColumnValues::I64(v) => v.clone(),
        _ => return None,
    })
}

fn floats(c: &Column) -> Option<Vec<f64>> {
    if c.format.repeat != 1 {
        return None;
    }
    Some(match &c.values {
        ColumnValues::F32(v) => v.iter().map(|&x| x as f64).collect(),
        ColumnValues::F64(v) => v.clone(),
        _ => return None,
    })
}

impl CorrelationTable {
    /// Read the current HDU `hdu` of `r` as a correlation table. A table that is not in the DRP
    /// layout is one error naming the file, the HDU and what is wrong.
    pub fn read(r: &mut FitsReader, hdu: &Hdu) -> Result<Self> {
        let path = r.path().to_path_buf();
        let lab = hdu.label();
        let bad = |what: String| {
            Error::input(
                &path,
                format!("{lab} is not a DRP correlation table: {what}"),
            )
        };
        if let Some(t) = hdu.get_str("COVTYPE") {
            if !t.trim().eq_ignore_ascii_case("correlation") {
                return Err(bad(format!(
                    "its COVTYPE is '{}', not 'Correlation'",
                    t.trim()
                )));
            }
        }
        let n = hdu
            .get_str("COVSHAPE")
            .and_then(parse_covshape)
            .ok_or_else(|| bad("it has no COVSHAPE keyword of the form '(N, N)'".to_string()))?;
        let bbindex = match hdu.get("BBINDEX") {
            None => 0,
            Some(v) => v
                .as_i64()
                .filter(|&b| b >= 0)
                .ok_or_else(|| bad("its BBINDEX is not a channel index ≥ 0".to_string()))?
                as usize,
        };
        let cols = r.read_table(hdu)?;
        let find = |name: &str| {
            cols.iter()
                .find(|c| c.name.trim().eq_ignore_ascii_case(name))
                .ok_or_else(|| {
                    bad(format!(
                        "it has no {name} column (it needs {})",
                        COLUMNS.join(", ")
                    ))
                })
        };
        let mut idx = Vec::with_capacity(4);
        for name in &COLUMNS[..4] {
            let c = find(name)?;
            idx.push(integers(c).ok_or_else(|| {
                bad(format!(
                    "its {name} column is {} values of {}, not one integer per row",
                    c.format.repeat,
                    c.format.kind.describe()
                ))
            })?);
        }
        let c = find(COLUMNS[4])?;
        let rho = floats(c).ok_or_else(|| {
            bad(format!(
                "its RHOIJ column is {} values of {}, not one float per row",
                c.format.repeat,
                c.format.kind.describe()
            ))
        })?;
        let (mut nx, mut ny) = (0usize, 0usize);
        let mut pairs = Vec::with_capacity(rho.len());
        for (row, &p) in rho.iter().enumerate() {
            let v = [idx[0][row], idx[1][row], idx[2][row], idx[3][row]];
            if v.iter().any(|&k| !(0..n as i64).contains(&k)) {
                return Err(bad(format!(
                    "row {} names spaxel ({}, {}) and ({}, {}), outside its {n} spaxels",
                    row + 1,
                    v[0],
                    v[1],
                    v[2],
                    v[3]
                )));
            }
            if !(p.is_finite() && p.abs() <= 1.0 + 1e-6) {
                return Err(bad(format!(
                    "row {} has RHOIJ = {p}, not a correlation between -1 and 1",
                    row + 1
                )));
            }
            nx = nx.max(v[0].max(v[2]) as usize + 1);
            ny = ny.max(v[1].max(v[3]) as usize + 1);
            pairs.push(CorrelationPair {
                i: (v[0] as usize, v[1] as usize),
                j: (v[2] as usize, v[3] as usize),
                rho: p,
            });
        }
        if nx.saturating_mul(ny) > n {
            return Err(bad(format!(
                "its pairs span a {nx}×{ny} grid, more than the {n} spaxels of its COVSHAPE"
            )));
        }
        Ok(CorrelationTable {
            grid: (nx, ny),
            bbindex,
            pairs,
        })
    }

    /// Write the table as a binary-table HDU named `source` (`RCORREL`, ...) in the DRP layout.
    pub fn write<W: std::io::Write>(
        &self,
        fw: &mut FitsWriter<W>,
        source: CorrelationSource,
    ) -> std::io::Result<()> {
        let int = ColumnFormat {
            repeat: 1,
            kind: ColumnType::I32,
        };
        let dbl = ColumnFormat {
            repeat: 1,
            kind: ColumnType::F64,
        };
        let specs: Vec<ColumnSpec> = COLUMNS
            .iter()
            .enumerate()
            .map(|(k, name)| ColumnSpec {
                name: name.to_string(),
                format: if k < 4 { int } else { dbl },
                unit: None,
            })
            .collect();
        let n = self.grid.0 * self.grid.1;
        let cards = vec![
            Card::new(
                "EXTNAME",
                Value::Str(source.name().into()),
                "extension name",
            ),
            Card::new(
                "COVTYPE",
                Value::Str("Correlation".into()),
                "Type of covariance data",
            ),
            Card::new(
                "COVSHAPE",
                Value::Str(format!("({n}, {n})")),
                "Shape of the correlation matrix",
            ),
            Card::new(
                "BBINDEX",
                Value::Int(self.bbindex as i64),
                "Wavelength channel of the correlation (zero-based)",
            ),
        ];
        fw.begin_table(&specs, self.pairs.len(), &cards)?;
        let col = |f: fn(&CorrelationPair) -> usize| {
            ColumnValues::I32(self.pairs.iter().map(|p| f(p) as i32).collect())
        };
        let values = [
            col(|p| p.i.0),
            col(|p| p.i.1),
            col(|p| p.j.0),
            col(|p| p.j.1),
            ColumnValues::F64(self.pairs.iter().map(|p| p.rho).collect()),
        ];
        let refs: Vec<&ColumnValues> = values.iter().collect();
        fw.write_rows(&specs, &refs, self.pairs.len())
    }

    /// The mean ρ per spaxel distance and the fitted Gaussian length (see the module docs),
    /// with `source` as its origin; a sentence saying why when the table cannot give one.
    pub fn estimate(
        &self,
        source: CorrelationSource,
    ) -> std::result::Result<SpatialCorrelation, String> {
        // Keyed by D² (a whole number of spaxels²).
        let mut sums: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
        let max2 = (FIT_MAX_DISTANCE * FIT_MAX_DISTANCE) as u64;
        for p in &self.pairs {
            let dx = p.i.0.abs_diff(p.j.0) as u64;
            let dy = p.i.1.abs_diff(p.j.1) as u64;
            let d2 = dx * dx + dy * dy;
            if d2 == 0 || d2 > max2 {
                continue;
            }
            let e = sums.entry(d2).or_insert((0.0, 0));
            e.0 += p.rho;
            e.1 += 1;
        }
        if sums.is_empty() {
            return Err(format!(
                "it holds no pair of different spaxels within {FIT_MAX_DISTANCE} spaxels, so no correlation length can be measured from it"
            ));
        }
        let by_distance: Vec<DistanceMean> = sums
            .iter()
            .map(|(&d2, &(s, n))| DistanceMean {
                distance_spaxels: (d2 as f64).sqrt(),
                mean_rho: s / n as f64,
                n_pairs: n,
            })
            .collect();
        let length = fit_length(&by_distance).ok_or_else(|| {
            format!(
                "its correlation does not fall with distance like a Gaussian of length {} to {} spaxels",
                LENGTH_RANGE.0, LENGTH_RANGE.1
            )
        })?;
        Ok(SpatialCorrelation {
            length_spaxels: length,
            source,
            by_distance,
            measured_adjacent_rho: None,
        })
    }
}

/// The sum of squared residuals of the means from the Gaussian of length `l`.
fn residual(means: &[DistanceMean], l: f64) -> f64 {
    means
        .iter()
        .map(|m| (m.mean_rho - (-0.5 * (m.distance_spaxels / l).powi(2)).exp()).powi(2))
        .sum()
}

/// The least-squares length: a scan over [`LENGTH_RANGE`] in steps of 1% in ln L brackets the
/// minimum, a golden-section search refines it to 1e-9 in ln L. `None` when the minimum lies
/// at an end of the range.
fn fit_length(means: &[DistanceMean]) -> Option<f64> {
    let (lo, hi) = (LENGTH_RANGE.0.ln(), LENGTH_RANGE.1.ln());
    let steps = ((hi - lo) / 0.01).ceil() as usize;
    let at = |k: usize| lo + (hi - lo) * k as f64 / steps as f64;
    let f = |u: f64| residual(means, u.exp());
    let best = (0..=steps)
        .map(|k| (k, f(at(k))))
        .min_by(|a, b| a.1.total_cmp(&b.1))?
        .0;
    if best == 0 || best == steps {
        return None;
    }
    let (mut a, mut b) = (at(best - 1), at(best + 1));
    let g = (5f64.sqrt() - 1.0) / 2.0;
    while b - a > 1e-9 {
        let c = b - g * (b - a);
        let d = a + g * (b - a);
        if f(c) < f(d) {
            b = d;
        } else {
            a = c;
        }
    }
    Some((0.5 * (a + b)).exp())
}

/// The correlation tables met while reading a file: each is checked and summarised as it
/// comes, and [`Self::finish`] keeps the preferred band's.
#[derive(Debug, Default)]
pub struct CorrelationHdus {
    found: Vec<SpatialCorrelation>,
}

impl CorrelationHdus {
    /// When `hdu` (the current HDU of `r`) is a `*CORREL` table, read and summarise it; other
    /// HDUs are left unread. A malformed table is an error naming the file and the HDU.
    pub fn offer(&mut self, r: &mut FitsReader, hdu: &Hdu) -> Result<()> {
        let Some(source) = hdu
            .extname
            .as_deref()
            .and_then(CorrelationSource::from_extname)
        else {
            return Ok(());
        };
        let table = CorrelationTable::read(r, hdu)?;
        let c = table.estimate(source).map_err(|m| {
            Error::input(
                r.path(),
                format!("{} is not a usable correlation table: {m}", hdu.label()),
            )
        })?;
        self.found.push(c);
        Ok(())
    }

    /// The correlation of the preferred table (r, then g, i, z), else the Westfall default.
    pub fn finish(self) -> SpatialCorrelation {
        let rank = |c: &SpatialCorrelation| {
            CorrelationSource::TABLES
                .iter()
                .position(|&s| s == c.source)
                .unwrap_or(usize::MAX)
        };
        self.found
            .into_iter()
            .min_by_key(rank)
            .unwrap_or_else(SpatialCorrelation::westfall)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gaussian_table(l: f64, n: usize) -> CorrelationTable {
        let g = SpatialCorrelation {
            length_spaxels: l,
            ..SpatialCorrelation::westfall()
        };
        let mut pairs = Vec::new();
        for a in 0..n * n {
            for b in a..n * n {
                let (i, j) = ((a / n, a % n), (b / n, b % n));
                let d =
                    ((i.0 as f64 - j.0 as f64).powi(2) + (i.1 as f64 - j.1 as f64).powi(2)).sqrt();
                let rho = g.rho(d);
                if rho >= 1e-3 {
                    pairs.push(CorrelationPair { i, j, rho });
                }
            }
        }
        CorrelationTable {
            grid: (n, n),
            bbindex: 0,
            pairs,
        }
    }

    #[test]
    fn the_westfall_default_gives_todays_distances_exactly() {
        let w = SpatialCorrelation::westfall();
        assert_eq!(w.independent_distance(), 4.0);
        assert_eq!(w.anchor_distance(), 5.0);
        assert_eq!(w.source.name(), "Westfall et al. 2019 default");
        assert!((w.rho(4.0) - 0.11).abs() < 0.005);
    }

    #[test]
    fn a_gaussian_table_gives_its_length_and_the_scaled_distances() {
        let c = gaussian_table(3.0, 15)
            .estimate(CorrelationSource::Rcorrel)
            .unwrap();
        assert!(
            (c.length_spaxels - 3.0).abs() < 1e-6,
            "{}",
            c.length_spaxels
        );
        // 3 √(−2 ln 0.11) = 6.30 → 6; 3 √(−2 ln 0.03) = 7.94 → 8.
        assert_eq!(c.independent_distance(), 6.0);
        assert_eq!(c.anchor_distance(), 8.0);
        let first = c.by_distance[0];
        assert_eq!((first.distance_spaxels, first.n_pairs), (1.0, 2 * 15 * 14));
    }

    #[test]
    fn a_table_without_close_pairs_or_with_flat_correlation_is_refused() {
        let diag = CorrelationTable {
            grid: (3, 3),
            bbindex: 0,
            pairs: vec![CorrelationPair {
                i: (1, 1),
                j: (1, 1),
                rho: 1.0,
            }],
        };
        let e = diag.estimate(CorrelationSource::Rcorrel).unwrap_err();
        assert!(e.contains("no pair of different spaxels"), "{e}");
        let mut flat = gaussian_table(1.0, 8);
        flat.pairs.iter_mut().for_each(|p| p.rho = 1.0);
        let e = flat.estimate(CorrelationSource::Rcorrel).unwrap_err();
        assert!(e.contains("like a Gaussian"), "{e}");
    }

    #[test]
    fn covshape_is_a_square_tuple() {
        assert_eq!(parse_covshape("(5184, 5184)"), Some(5184));
        assert_eq!(parse_covshape(" (4,4) "), Some(4));
        assert_eq!(parse_covshape("(4, 5)"), None);
        assert_eq!(parse_covshape("5184 x 5184"), None);
    }

    #[test]
    fn the_r_band_is_preferred() {
        let mut h = CorrelationHdus::default();
        for (s, l) in [
            (CorrelationSource::Gcorrel, 2.5),
            (CorrelationSource::Rcorrel, 2.0),
        ] {
            h.found.push(SpatialCorrelation {
                length_spaxels: l,
                source: s,
                by_distance: Vec::new(),
                measured_adjacent_rho: None,
            });
        }
        let c = h.finish();
        assert_eq!(
            (c.source, c.length_spaxels),
            (CorrelationSource::Rcorrel, 2.0)
        );
        assert_eq!(
            CorrelationHdus::default().finish(),
            SpatialCorrelation::westfall()
        );
    }
}
