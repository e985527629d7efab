//! Comparison of a velmap map with a MaNGA DAP MAPS file's stellar velocities
//! (`velmap compare MAPDIR DAP_MAPS.fits`): the check on template fitting that velmap
//! exists to give.
//!
//! **Frames.** velmap's `STELLAR_VEL` V is relative to its reference spaxel, whose c z is
//! `REFCZ`; the DAP's `STELLAR_VEL` v is relative to its input redshift, c z = `SCINPVEL`
//! (or `Z`/`NSA_Z` × c, or `--dap-cz`). Both use the same convention: a spaxel at redshift z
//! has velocity c ((1 + z) / (1 + z_0) − 1) relative to z_0, so frames compose exactly as
//! (1 + w/c) = (1 + u/c)(1 + V/c) ([`compose`]). velmap's reference spaxel sits at
//! u_ref = c ((1 + REFCZ/c) / (1 + SCINPVEL/c) − 1) in the DAP's frame ([`relative`]),
//! and a spaxel at u_ref ⊕ V.
//!
//! **The free constant.** velmap knows its reference's absolute velocity only to REFCZ's
//! accuracy, so one constant is free. Each compared unit i implies a DAP-frame velocity of
//! velmap's reference, u_i = (v_i − V_i) / (1 + V_i/c) (exactly the u with u ⊕ V_i = v_i);
//! their inverse-variance-weighted median û is the robust estimate. Reported: the offset at
//! the reference spaxel (velmap − DAP there, with REFCZ), the robust offset u_ref − û
//! (velmap − DAP), and every difference after removing it: d_i = (û ⊕ V_i) − v_i.
//! Without REFCZ, u_ref = 0 (REFCZ taken equal to the DAP's c z) and a warning says so.
//!
//! **Which spaxels.** velmap's: mask 0, finite, inverse variance > 0 (the reference spaxel,
//! V = 0 by definition with inverse variance 0 in maps.fits, counts with an error of 1e-6
//! km/s). The DAP's: finite,
//! inverse variance > 0, DONOTUSE (MANGA_DAPPIXMASK bit 30, or the bit a `BITn` card names
//! DONOTUSE) not set, and stellar `BINID` ≥ 0. **Bins.** The DAP repeats one bin's value in
//! all its spaxels; a bin is compared once: its DAP value against the inverse-variance-weighted
//! mean of velmap's good spaxels in it (error 1/√Σ ivar), so a bin of n spaxels counts once,
//! not n times. Without a `BINID` each spaxel is its own unit. The CSV keeps one row per
//! spaxel (with its bin and its own difference).
//!
//! **S/N.** A unit's S/N is the DAP's `SPX_SNR` (or, with `SnrSource::Velmap`, velmap's),
//! combined over the unit's spaxels as √Σ S/N² (covariance between spaxels ignored), in bins
//! [`SNR_EDGES`]. Per bin: N, median, rms and robust σ (1.4826 MAD) of d, and the rms and
//! robust σ of χ = d / √(σ_velmap² + σ_DAP²) (≈ 1 when both quoted errors are right).
//!
//! **Slope.** At S/N ≥ 4: the slope b of velmap (û ⊕ V) on the DAP's v, corrected for the
//! DAP's errors in x (method of moments: b = S_xy / (S_xx − Σ σ_DAP²), centred sums), with a
//! jackknife standard error, and the plain least-squares slope S_xy / S_xx beside it.

pub mod figures;
pub mod output;
pub mod read;

use crate::consts::C_KMS;
use crate::error::{Error, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Lower edges of the S/N bins; the last bin is open (≥ 20).
pub const SNR_EDGES: [f64; 8] = [2.0, 3.0, 4.0, 5.0, 7.0, 10.0, 20.0, f64::INFINITY];

/// The spatial WCS of a map: FITS pixel p (1-based) maps to intermediate coordinates
/// `cd · (p − crpix)` (deg), projected about `crval` (TAN when `ctype` says so, else linear).
#[derive(Debug, Clone, PartialEq)]
pub struct Wcs {
    pub crpix: [f64; 2],
    pub crval: [f64; 2],
    pub cd: [[f64; 2]; 2],
    pub ctype: [String; 2],
}

impl Wcs {
    /// Sky position (deg) of the zero-based pixel (x, y).
    pub fn world(&self, x: f64, y: f64) -> (f64, f64) {
        let (p1, p2) = (x + 1.0 - self.crpix[0], y + 1.0 - self.crpix[1]);
        let xi = self.cd[0][0] * p1 + self.cd[0][1] * p2;
        let eta = self.cd[1][0] * p1 + self.cd[1][1] * p2;
        if !(self.ctype[0].ends_with("TAN") && self.ctype[1].ends_with("TAN")) {
            return (self.crval[0] + xi, self.crval[1] + eta);
        }
        let (xi, eta) = (xi.to_radians(), eta.to_radians());
        let (a0, d0) = (self.crval[0].to_radians(), self.crval[1].to_radians());
        let den = d0.cos() - eta * d0.sin();
        let a = a0 + xi.atan2(den);
        let d = (eta * d0.cos() + d0.sin()).atan2((xi * xi + den * den).sqrt());
        (a.to_degrees(), d.to_degrees())
    }
    /// Pixel size, arcsec (√|det CD|).
    pub fn pixel_arcsec(&self) -> f64 {
        let det = self.cd[0][0] * self.cd[1][1] - self.cd[0][1] * self.cd[1][0];
        det.abs().sqrt() * 3600.0
    }
}

/// Angular separation of two sky positions (deg), arcsec.
fn separation_arcsec(a: (f64, f64), b: (f64, f64)) -> f64 {
    let (ra1, de1, ra2, de2) = (
        a.0.to_radians(),
        a.1.to_radians(),
        b.0.to_radians(),
        b.1.to_radians(),
    );
    let h = ((de2 - de1) / 2.0).sin().powi(2)
        + de1.cos() * de2.cos() * ((ra2 - ra1) / 2.0).sin().powi(2);
    2.0 * h.sqrt().min(1.0).asin().to_degrees() * 3600.0
}

/// The spaxel grid of a maps file.
#[derive(Debug, Clone)]
pub struct Grid {
    pub nx: usize,
    pub ny: usize,
    pub wcs: Option<Wcs>,
}

/// velmap's map as read from `maps.fits` (images `[y * nx + x]`).
#[derive(Debug, Clone)]
pub struct VelmapMaps {
    pub path: PathBuf,
    pub grid: Grid,
    /// km/s relative to the reference spaxel.
    pub vel: Vec<f64>,
    pub ivar: Vec<f64>,
    pub mask: Vec<i64>,
    pub snr: Vec<f64>,
    /// (REFX, REFY), zero-based.
    pub reference: (usize, usize),
    /// c z of the reference spaxel, km/s.
    pub refcz_kms: Option<f64>,
}

/// A DAP MAPS file's stellar velocities as read (images `[y * nx + x]`).
#[derive(Debug, Clone)]
pub struct DapMaps {
    pub path: PathBuf,
    pub grid: Grid,
    /// km/s relative to `cz_kms`.
    pub vel: Vec<f64>,
    pub ivar: Vec<f64>,
    pub mask: Vec<i64>,
    pub snr: Vec<f64>,
    /// The stellar channel of BINID (-1 = not analysed), when the file has a BINID.
    pub binid: Option<Vec<f64>>,
    /// Zero-based channel of a 3-D BINID used; `None` for a 2-D one.
    pub binid_channel: Option<usize>,
    pub donotuse_bit: u32,
    /// c z of the DAP's frame, km/s.
    pub cz_kms: f64,
    /// Where it came from: `SCINPVEL`, `Z`, `NSA_Z` or `--dap-cz`.
    pub cz_source: String,
}

/// Whose S/N places a unit in the S/N bins.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum SnrSource {
    /// The DAP's SPX_SNR (g-band S/N per pixel).
    Dap,
    /// velmap's SPX_SNR (DER_SNR per pixel).
    Velmap,
}

/// Settings of a comparison.
#[derive(Debug, Clone, Serialize)]
pub struct CompareConfig {
    /// c z of the DAP's frame, km/s, replacing the file's SCINPVEL. Default none.
    pub dap_cz_kms: Option<f64>,
    /// Whose S/N bins the units. Default the DAP's.
    pub snr: SnrSource,
    /// Smallest unit S/N of the slope fit. Default 4.
    pub slope_min_snr: f64,
}

impl Default for CompareConfig {
    fn default() -> Self {
        Self {
            dap_cz_kms: None,
            snr: SnrSource::Dap,
            slope_min_snr: 4.0,
        }
    }
}

/// w = u ⊕ v: the velocity relative to frame 0 of something moving at v relative to a
/// frame that itself is at u relative to frame 0, in the redshift convention
/// (1 + w/c) = (1 + u/c)(1 + v/c): w = u + v + u v / c.
pub fn compose(u_kms: f64, v_kms: f64) -> f64 {
    u_kms + v_kms + u_kms * v_kms / C_KMS
}

/// The velocity relative to frame u of something at w (both relative to one frame):
/// c ((1 + w/c) / (1 + u/c) − 1), the inverse of [`compose`]. With w and u the c z of two
/// redshifts it is the velocity of one relative to the other.
pub fn relative(w_kms: f64, u_kms: f64) -> f64 {
    (w_kms - u_kms) / (1.0 + u_kms / C_KMS)
}

/// Statistics of the differences in one S/N bin (or all units).
#[derive(Debug, Clone, Serialize)]
pub struct BinStats {
    /// `[2,3)`, ..., `>=20`, or `all`.
    pub label: String,
    pub snr_lo: f64,
    /// `null` for the open last bin.
    pub snr_hi: Option<f64>,
    /// Compared units (a DAP bin counts once).
    pub n: usize,
    /// Median of d (velmap − DAP after removing the robust offset), km/s.
    pub median_diff_kms: f64,
    pub rms_diff_kms: f64,
    /// 1.4826 × the median absolute deviation of d from its median, km/s.
    pub robust_sigma_kms: f64,
    /// Median of the combined quoted error √(σ_velmap² + σ_DAP²), km/s.
    pub median_error_kms: f64,
    /// Rms of χ = d / √(σ_velmap² + σ_DAP²).
    pub chi_rms: f64,
    /// 1.4826 MAD of χ.
    pub chi_robust_sigma: f64,
}

/// The amplitude ratio velmap / DAP at S/N ≥ `min_snr`.
#[derive(Debug, Clone, Serialize)]
pub struct SlopeStats {
    pub min_snr: f64,
    pub n: usize,
    /// Slope of velmap on the DAP corrected for the DAP's errors (see the module docs).
    pub slope: f64,
    /// Jackknife standard error of `slope`.
    pub slope_se: f64,
    /// Plain least-squares slope (biased low by the DAP's errors).
    pub slope_ols: f64,
    /// velmap − slope × DAP at the means, km/s.
    pub intercept_kms: f64,
}

/// One spaxel of the comparison (a row of compare.csv).
#[derive(Debug, Clone, Serialize)]
pub struct SpaxelRow {
    pub x: usize,
    pub y: usize,
    /// The DAP's stellar bin (-1 none), or -1 without a BINID.
    pub dap_binid: i64,
    /// Spaxels of the DAP in this spaxel's unit (1 for an unbinned spaxel).
    pub unit_spaxels: usize,
    /// Index of the compared unit, -1 when not compared.
    pub unit: i64,
    pub velmap_good: bool,
    pub dap_good: bool,
    pub dap_donotuse: bool,
    /// velmap's velocity, own frame (relative to the reference), km/s.
    pub velmap_vel_kms: f64,
    pub velmap_err_kms: f64,
    pub velmap_snr: f64,
    /// velmap's velocity in the DAP's frame with REFCZ (u_ref ⊕ V), km/s.
    pub velmap_dap_frame_kms: f64,
    pub dap_vel_kms: f64,
    pub dap_err_kms: f64,
    pub dap_snr: f64,
    /// This spaxel's (û ⊕ V) − DAP value of its bin, km/s.
    pub diff_kms: f64,
    pub chi: f64,
}

/// One compared unit (a DAP bin or spaxel with values on both sides).
#[derive(Debug, Clone, Serialize)]
pub struct Unit {
    pub dap_binid: i64,
    pub n_spaxels: usize,
    pub snr: f64,
    /// velmap (weighted mean over the unit), own frame, and its error, km/s.
    pub velmap_kms: f64,
    pub velmap_err_kms: f64,
    pub dap_kms: f64,
    pub dap_err_kms: f64,
    /// (û ⊕ V) − v, km/s.
    pub diff_kms: f64,
    pub chi: f64,
}

/// Everything a comparison found.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub velmap_maps: String,
    pub dap_maps: String,
    pub settings: CompareConfig,
    pub nx: usize,
    pub ny: usize,
    /// Both files had a WCS and it was checked.
    pub wcs_checked: bool,
    /// Largest sky distance between the two WCSs' positions of the grid's corners and centre, arcsec.
    pub wcs_max_offset_arcsec: Option<f64>,
    pub reference_x: usize,
    pub reference_y: usize,
    /// velmap's REFCZ, km/s.
    pub refcz_kms: Option<f64>,
    /// The DAP's frame, c z km/s, and its source.
    pub dap_cz_kms: f64,
    pub dap_cz_source: String,
    pub dap_binid_channel: Option<usize>,
    pub dap_donotuse_bit: u32,
    /// velmap's reference in the DAP's frame with REFCZ, u_ref, km/s.
    pub reference_dap_frame_kms: f64,
    /// velmap − DAP at the reference spaxel's unit, with REFCZ, km/s (null when the DAP has
    /// no good value there).
    pub offset_at_reference_kms: Option<f64>,
    /// velmap − DAP, robust: u_ref − û, km/s.
    pub offset_robust_kms: f64,
    /// û: the weighted-median DAP-frame velocity of velmap's reference, km/s.
    pub reference_dap_frame_robust_kms: f64,
    pub snr_source: SnrSource,
    pub n_velmap_good: usize,
    pub n_dap_good: usize,
    pub n_dap_donotuse: usize,
    /// Compared units, of which binned (more than one spaxel), and the spaxels they hold.
    pub n_units: usize,
    pub n_units_binned: usize,
    pub n_spaxels_compared: usize,
    /// One per S/N bin of [`SNR_EDGES`], then nothing below 2 (counted in `n_below_snr2`).
    pub snr_bins: Vec<BinStats>,
    pub n_below_snr2: usize,
    /// All compared units together, any S/N.
    pub all: BinStats,
    pub slope: SlopeStats,
    pub warnings: Vec<String>,
    /// Per spaxel, for compare.csv and the figures.
    #[serde(skip)]
    pub spaxels: Vec<SpaxelRow>,
    #[serde(skip)]
    pub units: Vec<Unit>,
}

/// The maps file of `map`: `map/maps.fits` for a directory, else `map` itself.
pub fn maps_path(map: &Path) -> PathBuf {
    if map.is_dir() {
        map.join("maps.fits")
    } else {
        map.to_path_buf()
    }
}

/// Read both files and compare them.
pub fn compare_files(map: &Path, dap: &Path, cfg: &CompareConfig) -> Result<Comparison> {
    if let Some(cz) = cfg.dap_cz_kms {
        if !(cz.is_finite() && cz > -C_KMS) {
            return Err(Error::config(format!(
                "--dap-cz must be a c z in km/s above -c, got {cz}"
            )));
        }
    }
    if !(cfg.slope_min_snr.is_finite() && cfg.slope_min_snr >= 0.0) {
        return Err(Error::config(format!(
            "the slope's minimum S/N must be a number >= 0, got {}",
            cfg.slope_min_snr
        )));
    }
    if map.is_dir() && !map.join("maps.fits").exists() {
        return Err(Error::input(
            map,
            "has no maps.fits: give the directory `velmap map --out` wrote, or its maps.fits",
        ));
    }
    let vm = read::read_velmap_maps(&maps_path(map))?;
    let dm = read::read_dap_maps(dap, cfg.dap_cz_kms)?;
    compare(&vm, &dm, cfg)
}

/// Weighted median of `(value, weight)`: the smallest value whose cumulative weight reaches
/// half the total (the mean of two values when it lands exactly on half). NaN if empty.
pub fn weighted_median(items: &[(f64, f64)]) -> f64 {
    let mut v: Vec<(f64, f64)> = items
        .iter()
        .copied()
        .filter(|(x, w)| x.is_finite() && w.is_finite() && *w > 0.0)
        .collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = v.iter().map(|p| p.1).sum();
    let mut cum = 0.0;
    for (k, &(x, w)) in v.iter().enumerate() {
        cum += w;
        if (cum - total / 2.0).abs() <= 1e-12 * total && k + 1 < v.len() {
            return 0.5 * (x + v[k + 1].0);
        }
        if cum >= total / 2.0 {
            return x;
        }
    }
    v[v.len() - 1].0
}

fn median(v: &[f64]) -> f64 {
    let w: Vec<(f64, f64)> = v.iter().map(|&x| (x, 1.0)).collect();
    weighted_median(&w)
}

fn robust_sigma(v: &[f64]) -> f64 {
    let m = median(v);
    let dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    1.4826 * median(&dev)
}

fn rms(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn bin_stats(label: String, lo: f64, hi: f64, units: &[&Unit]) -> BinStats {
    let d: Vec<f64> = units.iter().map(|u| u.diff_kms).collect();
    let chi: Vec<f64> = units.iter().map(|u| u.chi).collect();
    let err: Vec<f64> = units
        .iter()
        .map(|u| u.velmap_err_kms.hypot(u.dap_err_kms))
        .collect();
    BinStats {
        label,
        snr_lo: lo,
        snr_hi: hi.is_finite().then_some(hi),
        n: units.len(),
        median_diff_kms: median(&d),
        rms_diff_kms: rms(&d),
        robust_sigma_kms: robust_sigma(&d),
        median_error_kms: median(&err),
        chi_rms: rms(&chi),
        chi_robust_sigma: robust_sigma(&chi),
    }
}

/// The slope of `y` on `x` corrected for the errors `sx` of x, with a jackknife SE.
fn slope_fit(min_snr: f64, pts: &[(f64, f64, f64)]) -> SlopeStats {
    let n = pts.len();
    // Raw sums, so that leave-one-out sums are a subtraction.
    let (mut sx, mut sy, mut sxx, mut sxy, mut see) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for &(x, y, e) in pts {
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
        see += e * e;
    }
    let fit = |m: f64, sx: f64, sy: f64, sxx: f64, sxy: f64, see: f64| {
        let cxx = sxx - sx * sx / m;
        let cxy = sxy - sx * sy / m;
        let den = cxx - see;
        let b = if den > 0.0 { cxy / den } else { f64::NAN };
        (b, cxy / cxx, sy / m - b * sx / m)
    };
    if n < 3 {
        return SlopeStats {
            min_snr,
            n,
            slope: f64::NAN,
            slope_se: f64::NAN,
            slope_ols: f64::NAN,
            intercept_kms: f64::NAN,
        };
    }
    let m = n as f64;
    let (b, b_ols, a) = fit(m, sx, sy, sxx, sxy, see);
    let loo: Vec<f64> = pts
        .iter()
        .map(|&(x, y, e)| {
            fit(
                m - 1.0,
                sx - x,
                sy - y,
                sxx - x * x,
                sxy - x * y,
                see - e * e,
            )
            .0
        })
        .collect();
    let mean = loo.iter().sum::<f64>() / m;
    let se = ((m - 1.0) / m * loo.iter().map(|v| (v - mean).powi(2)).sum::<f64>()).sqrt();
    SlopeStats {
        min_snr,
        n,
        slope: b,
        slope_se: se,
        slope_ols: b_ols,
        intercept_kms: a,
    }
}

/// Check that the two maps share one grid: same shape, and WCSs that agree within a tenth
/// of a spaxel at the corners and centre (when both have one).
fn check_grid(vm: &VelmapMaps, dm: &DapMaps) -> Result<(bool, Option<f64>)> {
    let (a, b) = (&vm.grid, &dm.grid);
    if (a.nx, a.ny) != (b.nx, b.ny) {
        return Err(Error::input(
            &dm.path,
            format!(
                "its maps are {}×{} spaxels but {} has {}×{}; compare maps of the same cube",
                b.nx,
                b.ny,
                vm.path.display(),
                a.nx,
                a.ny
            ),
        ));
    }
    let (Some(wa), Some(wb)) = (&a.wcs, &b.wcs) else {
        return Ok((false, None));
    };
    let (mx, my) = ((a.nx - 1) as f64, (a.ny - 1) as f64);
    let mut worst: f64 = 0.0;
    let mut at = (0.0, 0.0);
    for (x, y) in [
        (0.0, 0.0),
        (mx, 0.0),
        (0.0, my),
        (mx, my),
        (mx / 2.0, my / 2.0),
    ] {
        let s = separation_arcsec(wa.world(x, y), wb.world(x, y));
        if !(s <= worst) {
            worst = s;
            at = (x, y);
        }
    }
    let tol = 0.1 * wa.pixel_arcsec().max(1e-6);
    if !(worst <= tol) {
        return Err(Error::input(
            &dm.path,
            format!(
                "its WCS places spaxel ({}, {}) {:.3} arcsec from where {} places it (more than a tenth of a spaxel); compare maps of the same cube",
                at.0,
                at.1,
                worst,
                vm.path.display()
            ),
        ));
    }
    Ok((true, Some(worst)))
}

/// Compare velmap's map with the DAP's (see the module docs for every convention).
pub fn compare(vm: &VelmapMaps, dm: &DapMaps, cfg: &CompareConfig) -> Result<Comparison> {
    let (wcs_checked, wcs_max) = check_grid(vm, dm)?;
    let (nx, ny) = (vm.grid.nx, vm.grid.ny);
    let n = nx * ny;
    let mut warnings = Vec::new();
    if !wcs_checked {
        warnings.push(format!(
            "the WCS was not checked ({} has none): only the grid shapes were compared",
            if vm.grid.wcs.is_none() {
                vm.path.display().to_string()
            } else {
                dm.path.display().to_string()
            }
        ));
    }
    let u_ref = match vm.refcz_kms {
        Some(cz) => relative(cz, dm.cz_kms),
        None => {
            warnings.push(format!(
                "{} has no REFCZ: its reference is taken at the DAP's c z, so the offset at the reference spaxel is not a test of velmap's redshift",
                vm.path.display()
            ));
            0.0
        }
    };
    let dnu = 1i64 << dm.donotuse_bit;
    // The reference spaxel has V = 0 by definition and no error of its own (maps.fits gives
    // it inverse variance 0): it counts as good with a negligible error (1e-6 km/s).
    let ref_i = vm.reference.1 * nx + vm.reference.0;
    let mut vm_ivar = vm.ivar.clone();
    if vm.mask[ref_i] == 0
        && vm.vel[ref_i].is_finite()
        && !(vm_ivar[ref_i] > 0.0 && vm_ivar[ref_i].is_finite())
    {
        vm_ivar[ref_i] = 1e12;
    }
    let velmap_good: Vec<bool> = (0..n)
        .map(|i| {
            vm.mask[i] == 0 && vm.vel[i].is_finite() && vm_ivar[i] > 0.0 && vm_ivar[i].is_finite()
        })
        .collect();
    let donotuse: Vec<bool> = (0..n).map(|i| dm.mask[i] & dnu != 0).collect();
    let binid: Vec<i64> = (0..n)
        .map(|i| match &dm.binid {
            Some(b) if b[i].is_finite() => b[i] as i64,
            Some(_) => -1,
            None => -1,
        })
        .collect();
    let dap_good: Vec<bool> = (0..n)
        .map(|i| {
            dm.vel[i].is_finite()
                && dm.ivar[i] > 0.0
                && dm.ivar[i].is_finite()
                && !donotuse[i]
                && (dm.binid.is_none() || binid[i] >= 0)
        })
        .collect();
    // Units: DAP bins (or spaxels), in order of first spaxel.
    let mut groups: BTreeMap<i64, Vec<usize>> = BTreeMap::new();
    let mut order: Vec<i64> = Vec::new();
    for i in (0..n).filter(|&i| dap_good[i]) {
        let key = if dm.binid.is_some() {
            binid[i]
        } else {
            -1 - i as i64
        };
        let g = groups.entry(key).or_default();
        if g.is_empty() {
            order.push(key);
        }
        g.push(i);
    }
    let mut unit_of = vec![-1i64; n];
    let mut unit_size = vec![1usize; n];
    let mut units: Vec<Unit> = Vec::new();
    let mut unit_members: Vec<Vec<usize>> = Vec::new();
    let mut inconsistent = 0usize;
    for key in &order {
        let members = &groups[key];
        for &i in members {
            unit_size[i] = members.len();
        }
        let dvals: Vec<f64> = members.iter().map(|&i| dm.vel[i]).collect();
        let dap_kms = median(&dvals);
        if dvals.iter().any(|v| (v - dap_kms).abs() > 1e-3) {
            inconsistent += 1;
        }
        let dap_err = median(
            &members
                .iter()
                .map(|&i| dm.ivar[i].powf(-0.5))
                .collect::<Vec<_>>(),
        );
        let good: Vec<usize> = members
            .iter()
            .copied()
            .filter(|&i| velmap_good[i])
            .collect();
        if good.is_empty() {
            continue;
        }
        let sw: f64 = good.iter().map(|&i| vm_ivar[i]).sum();
        let v = good.iter().map(|&i| vm_ivar[i] * vm.vel[i]).sum::<f64>() / sw;
        let snr_map = match cfg.snr {
            SnrSource::Dap => &dm.snr,
            SnrSource::Velmap => &vm.snr,
        };
        let snr_of: &[usize] = match cfg.snr {
            SnrSource::Dap => members,
            SnrSource::Velmap => &good,
        };
        let s2: Vec<f64> = snr_of
            .iter()
            .map(|&i| snr_map[i])
            .filter(|s| s.is_finite())
            .collect();
        let snr = if s2.is_empty() {
            f64::NAN
        } else {
            s2.iter().map(|s| s * s).sum::<f64>().sqrt()
        };
        for &i in members {
            unit_of[i] = units.len() as i64;
        }
        units.push(Unit {
            dap_binid: if dm.binid.is_some() { *key } else { -1 },
            n_spaxels: members.len(),
            snr,
            velmap_kms: v,
            velmap_err_kms: sw.powf(-0.5),
            dap_kms,
            dap_err_kms: dap_err,
            diff_kms: f64::NAN,
            chi: f64::NAN,
        });
        unit_members.push(good);
    }
    if inconsistent > 0 {
        warnings.push(format!(
            "{inconsistent} DAP bins do not repeat one STELLAR_VEL in all their spaxels; the median of each was used"
        ));
    }
    if units.is_empty() {
        return Err(Error::data(format!(
            "{} and {} have no spaxel with a good velocity in both",
            vm.path.display(),
            dm.path.display()
        )));
    }
    // The free constant: each unit's implied DAP-frame velocity of velmap's reference.
    let implied: Vec<(f64, f64)> = units
        .iter()
        .map(|u| {
            let w = 1.0 / (u.velmap_err_kms.powi(2) + u.dap_err_kms.powi(2));
            (relative(u.dap_kms, u.velmap_kms), w)
        })
        .collect();
    let u_hat = weighted_median(&implied);
    let scale = 1.0 + u_hat / C_KMS;
    for u in &mut units {
        u.diff_kms = compose(u_hat, u.velmap_kms) - u.dap_kms;
        u.chi = u.diff_kms / (u.velmap_err_kms * scale).hypot(u.dap_err_kms);
    }
    let offset_at_reference = (unit_of[ref_i] >= 0).then(|| {
        let u = &units[unit_of[ref_i] as usize];
        compose(u_ref, u.velmap_kms) - u.dap_kms
    });
    // Per spaxel rows.
    let mut spaxels = Vec::new();
    for i in 0..n {
        if !(velmap_good[i] || dap_good[i] || donotuse[i] && vm.vel[i].is_finite()) {
            continue;
        }
        let (vv, ve) = if velmap_good[i] {
            (vm.vel[i], vm_ivar[i].powf(-0.5))
        } else {
            (f64::NAN, f64::NAN)
        };
        let (dv, de) = if dap_good[i] {
            (dm.vel[i], dm.ivar[i].powf(-0.5))
        } else {
            (f64::NAN, f64::NAN)
        };
        let unit = unit_of[i];
        let (diff, chi) = if unit >= 0 && velmap_good[i] {
            let u = &units[unit as usize];
            let d = compose(u_hat, vv) - u.dap_kms;
            (d, d / (ve * scale).hypot(u.dap_err_kms))
        } else {
            (f64::NAN, f64::NAN)
        };
        spaxels.push(SpaxelRow {
            x: i % nx,
            y: i / nx,
            dap_binid: binid[i],
            unit_spaxels: unit_size[i],
            unit: if velmap_good[i] { unit } else { -1 },
            velmap_good: velmap_good[i],
            dap_good: dap_good[i],
            dap_donotuse: donotuse[i],
            velmap_vel_kms: vv,
            velmap_err_kms: ve,
            velmap_snr: vm.snr[i],
            velmap_dap_frame_kms: if velmap_good[i] {
                compose(u_ref, vv)
            } else {
                f64::NAN
            },
            dap_vel_kms: dv,
            dap_err_kms: de,
            dap_snr: dm.snr[i],
            diff_kms: diff,
            chi,
        });
    }
    // S/N bins.
    let mut snr_bins = Vec::new();
    for k in 0..SNR_EDGES.len() - 1 {
        let (lo, hi) = (SNR_EDGES[k], SNR_EDGES[k + 1]);
        let label = if hi.is_finite() {
            format!("[{lo},{hi})")
        } else {
            format!(">={lo}")
        };
        let sel: Vec<&Unit> = units.iter().filter(|u| u.snr >= lo && u.snr < hi).collect();
        snr_bins.push(bin_stats(label, lo, hi, &sel));
    }
    let n_below = units.iter().filter(|u| !(u.snr >= SNR_EDGES[0])).count();
    let all = bin_stats(
        "all".into(),
        0.0,
        f64::INFINITY,
        &units.iter().collect::<Vec<_>>(),
    );
    let pts: Vec<(f64, f64, f64)> = units
        .iter()
        .filter(|u| u.snr >= cfg.slope_min_snr)
        .map(|u| (u.dap_kms, compose(u_hat, u.velmap_kms), u.dap_err_kms))
        .collect();
    let slope = slope_fit(cfg.slope_min_snr, &pts);
    Ok(Comparison {
        velmap_maps: vm.path.display().to_string(),
        dap_maps: dm.path.display().to_string(),
        settings: cfg.clone(),
        nx,
        ny,
        wcs_checked,
        wcs_max_offset_arcsec: wcs_max,
        reference_x: vm.reference.0,
        reference_y: vm.reference.1,
        refcz_kms: vm.refcz_kms,
        dap_cz_kms: dm.cz_kms,
        dap_cz_source: dm.cz_source.clone(),
        dap_binid_channel: dm.binid_channel,
        dap_donotuse_bit: dm.donotuse_bit,
        reference_dap_frame_kms: u_ref,
        offset_at_reference_kms: offset_at_reference,
        offset_robust_kms: u_ref - u_hat,
        reference_dap_frame_robust_kms: u_hat,
        snr_source: cfg.snr,
        n_velmap_good: velmap_good.iter().filter(|g| **g).count(),
        n_dap_good: dap_good.iter().filter(|g| **g).count(),
        n_dap_donotuse: donotuse.iter().filter(|g| **g).count(),
        n_units: units.len(),
        n_units_binned: units.iter().filter(|u| u.n_spaxels > 1).count(),
        n_spaxels_compared: unit_members.iter().map(|m| m.len()).sum(),
        snr_bins,
        n_below_snr2: n_below,
        all,
        slope,
        warnings,
        spaxels,
        units,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_conversion_is_exact() {
        // A spaxel at V = +300 km/s relative to a reference at c z = 9000 km/s, seen from a
        // DAP frame at c z = 8700 km/s. Exactly: 1 + z = (1 + 9000/c)(1 + 300/c), so
        // v = c ((1 + 9000/c)(1 + 300/c) / (1 + 8700/c) − 1).
        let c = C_KMS;
        let exact = c * ((1.0 + 9000.0 / c) * (1.0 + 300.0 / c) / (1.0 + 8700.0 / c) - 1.0);
        let u_ref = relative(9000.0, 8700.0);
        let v = compose(u_ref, 300.0);
        assert!((v - exact).abs() < 1e-9, "{v} vs {exact}");
        // Analytic value: u_ref = 300 / (1 + 8700/c) = 291.53950...; v = u_ref + 300 + u_ref·300/c = 591.83124...
        assert!((u_ref - 300.0 / (1.0 + 8700.0 / c)).abs() < 1e-12);
        assert!((v - 591.831_243).abs() < 1e-5, "{v}");
        // Not the naive sum (a sign or a dropped cross term fails this).
        assert!((v - 600.0).abs() > 7.0);
        // The same as the maps module's documented conversion.
        let w = crate::output::maps::velocity_in_frame(300.0, 9000.0 / c, 8700.0 / c);
        assert!((v - w).abs() < 1e-9);
        // relative inverts compose.
        assert!((relative(compose(123.0, -456.0), 123.0) + 456.0).abs() < 1e-9);
    }

    #[test]
    fn weighted_median_and_slope() {
        assert_eq!(weighted_median(&[(1.0, 1.0), (2.0, 1.0), (10.0, 1.0)]), 2.0);
        assert_eq!(weighted_median(&[(1.0, 1.0), (2.0, 1.0)]), 1.5);
        assert_eq!(weighted_median(&[(1.0, 1.0), (2.0, 5.0), (10.0, 1.0)]), 2.0);
        assert_eq!(weighted_median(&[(1.0, 3.0), (2.0, 1.0), (10.0, 1.0)]), 1.0);
        assert!(weighted_median(&[]).is_nan());
        // y = 2x exactly, no x errors: slope 2, SE 0.
        let pts: Vec<(f64, f64, f64)> = (0..10).map(|i| (i as f64, 2.0 * i as f64, 0.0)).collect();
        let s = slope_fit(4.0, &pts);
        assert!((s.slope - 2.0).abs() < 1e-12 && s.slope_se < 1e-9 && s.intercept_kms.abs() < 1e-9);
    }

    #[test]
    fn tan_wcs_round_numbers() {
        let w = Wcs {
            crpix: [11.0, 11.0],
            crval: [258.27, 57.65],
            cd: [[-0.5 / 3600.0, 0.0], [0.0, 0.5 / 3600.0]],
            ctype: ["RA---TAN".into(), "DEC--TAN".into()],
        };
        assert_eq!(w.world(10.0, 10.0), (258.27, 57.65));
        // One spaxel north is 0.5 arcsec away; one east (x − 1) too.
        assert!((separation_arcsec(w.world(10.0, 10.0), w.world(10.0, 11.0)) - 0.5).abs() < 1e-6);
        assert!((separation_arcsec(w.world(10.0, 10.0), w.world(9.0, 10.0)) - 0.5).abs() < 1e-6);
        assert!(w.world(9.0, 10.0).0 > 258.27);
        assert!((w.pixel_arcsec() - 0.5).abs() < 1e-12);
    }
}
