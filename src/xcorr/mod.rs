//! The paper's pairwise estimator: the velocity difference between two spectra from the
//! weighted cross-correlation of a smoothed, shifted spectrum with a raw one (paper §2, eq. 1),
//! in four wavelength bins and both directions, with the symmetry criterion (eq. 2).
//!
//! # Conventions
//!
//! A pair (A, B) estimates `dv = v_B − v_A` (km/s, positive when B is more redshifted), in the
//! sense `λ_B / λ_A = 1 + dv/c` for the same rest feature. For two spaxels of one galaxy with
//! rest-frame velocities v (v = c (z − z_sys)/(1 + z_sys), the DAP convention), this is
//! `(1 + v_B/c)/(1 + v_A/c) − 1`, equal to v_B − v_A to within v_A·dv/c (0.1 km/s at
//! 200 × 160 km/s). Against a rest-frame template it is exactly the DAP's cz.
//!
//! # One bin, one direction
//!
//! Direction AB: A is smoothed ([`crate::smooth`]), the model is evaluated *exactly* at the
//! shifted wavelengths λ_{B,i} / (1 + dv/c) (no interpolation between pixels), and correlated
//! with the raw flux of B at λ_{B,i}:
//!
//! ```text
//! r(dv) = Σ w_i ΔS_i ΔF_i / sqrt(Σ w_i ΔS_i² · Σ w_i ΔF_i²),   w_i = 1/σ_{B,i}²,
//! ```
//!
//! with ΔS, ΔF the values minus their w-weighted means, all sums over the pixels i of the bin
//! where B is usable *and* A's model is valid at that trial shift (both A pixels around the
//! shifted wavelength usable). `dv_ab` maximises r over `center ± range` (coarse grid, then
//! Brent's method in the bracket around the best grid point). A maximum at the first or last
//! grid point is flagged (`at_edge_ab`) and gives no value.
//!
//! Direction BA (the mirror): B smoothed and evaluated at λ_{A,i} (1 + dv/c), correlated with
//! raw A, weights 1/σ_A². Its maximiser `dv` is the mirror's estimate of v_B − v_A, and it is
//! reported as `dv_ba_kms = −dv`, the estimate of v_A − v_B, so that the symmetry
//! `dv_ab ≈ −dv_ba` holds exactly (not only to first order) even at redshift-size shifts.
//!
//! # Bins
//!
//! `n_bins` (4) bins of equal pixel count on B's grid (equal width in ln λ, i.e. in velocity),
//! spanning the pixels where B is usable and A's model is valid at the search centre. The
//! mirror uses the same wavelength limits carried into A's frame by the search centre, so each
//! bin holds the same spectral features in both directions. Or give `bin_edges_aa`.
//!
//! # Criterion, c_min and the combination
//!
//! Bin j passes at scale c when `|dv_ab + dv_ba| ≤ c · max(0.05 |dv_ab − dv_ba|, 10 km/s)`,
//! i.e. when `c ≥ c_min,j = |dv_ab + dv_ba| / max(0.05 |dv_ab − dv_ba|, 10 km/s)` (∞ when a
//! direction has no value). With a search centre `center_kms` ≠ 0 (absolute redshifts) the
//! criterion is applied to the estimates relative to it, `dv_ab − center` and
//! `dv_ba + center`, so that its 5 % term is 5 % of the velocity offset found, not of 2 cz.
//! A passing bin whose estimate (dv_ab − dv_ba)/2 lies more than `consistency_kms` (150 km/s)
//! from the median of the passing bins' estimates then fails too (cross-bin consistency, not
//! in the paper: it rejects wrong peaks that both directions find).
//! The pair is *fit* when at least `min_bins_pass` (2) bins pass at
//! `crit_scale`; then `dv_kms` is the mean of the 2k passing estimates {dv_ab,j, −dv_ba,j}
//! and `sigma_kms` their standard deviation (population form, divisor 2k, as numpy's `std`).
//! The pair's `c_min` is the smallest c at which `min_bins_pass` bins pass: the
//! `min_bins_pass`-th smallest c_min,j.

pub mod redshift;

use crate::consts::C_KMS;
use crate::smooth::{continuum, LogGrid, SmoothConfig, SmoothModel, Smoother};
use crate::spectrum::lines::LineMask;
use crate::{Error, Result, Spectrum};

/// Settings of the pairwise estimator.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PairConfig {
    /// Number of wavelength bins (equal pixel counts on the log grid). Default 4 (the paper).
    pub n_bins: usize,
    /// Bin edges in B's observed frame, Å, `n_bins + 1` increasing values; `None` (default)
    /// = automatic equal-pixel bins over the common usable range.
    pub bin_edges_aa: Option<Vec<f64>>,
    /// Centre of the search range for v_B − v_A, km/s. Default 0.
    pub center_kms: f64,
    /// Half-width of the search range, km/s: dv is searched in center ± range. Default 800.
    pub range_kms: f64,
    /// Step of the coarse grid over the search range, km/s. Default 20 (0.29 MaNGA pixel;
    /// the correlation peak is ≳ 150 km/s wide).
    pub coarse_step_kms: f64,
    /// Tolerance of the Brent refinement of the peak, km/s. Default 0.01.
    pub tol_kms: f64,
    /// Criterion scale c (`--crit-scale`). Default 1.
    pub crit_scale: f64,
    /// Fractional part of the criterion (the paper's 0.05). Default 0.05.
    pub crit_frac: f64,
    /// Floor of the criterion, km/s (the paper's 10 km/s). Default 10.
    pub crit_floor_kms: f64,
    /// Bins that must pass for the pair to count as fit. Default 2 (of 4, the paper).
    pub min_bins_pass: usize,
    /// Cross-bin consistency, km/s (a check the paper does not make): a bin that passes the
    /// criterion still fails if its estimate, the mean (dv_ab − dv_ba)/2, lies farther than this
    /// from the median of the passing bins' estimates. The symmetry criterion cannot reject a
    /// wrong correlation peak that both directions find (at low S/N both find the same noise
    /// feature of the noisier spectrum); wrong peaks land at unrelated velocities in different
    /// bins, right ones agree. `f64::INFINITY` = off (the paper). Default 150 (about the
    /// correlation peak's width, two MaNGA pixels); see docs/validation.md for the evidence.
    pub consistency_kms: f64,
    /// Fewest pixels a bin's correlation may use at a trial shift; fewer gives no value.
    /// Default 50.
    pub min_pixels: usize,
}

impl Default for PairConfig {
    fn default() -> Self {
        PairConfig {
            n_bins: 4,
            bin_edges_aa: None,
            center_kms: 0.0,
            range_kms: 800.0,
            coarse_step_kms: 20.0,
            tol_kms: 0.01,
            crit_scale: 1.0,
            crit_frac: 0.05,
            crit_floor_kms: 10.0,
            min_bins_pass: 2,
            consistency_kms: 150.0,
            min_pixels: 50,
        }
    }
}

impl PairConfig {
    /// Check the values; one sentence naming the bad option.
    pub fn validate(&self) -> Result<()> {
        if self.n_bins == 0 || self.n_bins > 64 {
            return Err(Error::config(format!(
                "n_bins must be 1..64, got {}",
                self.n_bins
            )));
        }
        if let Some(e) = &self.bin_edges_aa {
            if e.len() != self.n_bins + 1 || e.windows(2).any(|w| !(w[1] > w[0])) {
                return Err(Error::config(format!(
                    "bin edges must be {} increasing wavelengths, got {:?}",
                    self.n_bins + 1,
                    e
                )));
            }
        }
        if !(self.range_kms.is_finite() && self.range_kms > 0.0 && self.range_kms < 0.5 * C_KMS) {
            return Err(Error::config(format!(
                "search range must be in (0, {}) km/s, got {}",
                0.5 * C_KMS,
                self.range_kms
            )));
        }
        if !(self.center_kms.is_finite()
            && (self.center_kms - self.range_kms) > -0.9 * C_KMS
            && self.center_kms < C_KMS)
        {
            return Err(Error::config(format!(
                "search centre {} km/s is not usable with range {} km/s",
                self.center_kms, self.range_kms
            )));
        }
        if !(self.coarse_step_kms.is_finite()
            && self.coarse_step_kms > 0.0
            && self.coarse_step_kms * 2.0 < self.range_kms)
        {
            return Err(Error::config(format!(
                "coarse step must be positive and below half the range, got {} km/s",
                self.coarse_step_kms
            )));
        }
        if (2.0 * self.range_kms / self.coarse_step_kms) > 1e6 {
            return Err(Error::config(
                "search grid too fine: over a million trial shifts",
            ));
        }
        if !(self.tol_kms.is_finite() && self.tol_kms > 0.0) {
            return Err(Error::config(format!(
                "tolerance must be positive, got {}",
                self.tol_kms
            )));
        }
        if !(self.crit_scale.is_finite() && self.crit_scale >= 0.0) {
            return Err(Error::config(format!(
                "crit scale must be finite and >= 0, got {}",
                self.crit_scale
            )));
        }
        if !(self.crit_frac >= 0.0 && self.crit_floor_kms >= 0.0) {
            return Err(Error::config("criterion fraction and floor must be >= 0"));
        }
        if self.min_bins_pass == 0 || self.min_bins_pass > self.n_bins {
            return Err(Error::config(format!(
                "min bins passing must be 1..={}, got {}",
                self.n_bins, self.min_bins_pass
            )));
        }
        if !(self.consistency_kms > 0.0) {
            return Err(Error::config(format!(
                "cross-bin consistency must be positive km/s (inf = off), got {}",
                self.consistency_kms
            )));
        }
        if self.min_pixels < 3 {
            return Err(Error::config("min_pixels must be at least 3"));
        }
        Ok(())
    }
}

/// One spectrum made ready for the estimator: built once per spaxel and reused for all its pairs.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Wavelengths, Å (vacuum, observed frame).
    pub wave_aa: Vec<f64>,
    /// Raw flux (divided by its broad continuum when `SmoothConfig::continuum_pix` > 0).
    pub flux: Vec<f64>,
    /// Weights 1/σ² of `flux` (ivar, times the continuum² when divided) where usable, 0 elsewhere.
    pub weight: Vec<f64>,
    /// Usable pixels: good ∧ finite ∧ ivar > 0 ∧ not line-masked.
    pub usable: Vec<bool>,
    /// Number of usable pixels.
    pub n_usable: usize,
    /// Weighted mean flux over the usable pixels (subtracted before summing, for accuracy).
    pub flux_ref: f64,
    /// The smoothed model of the flux (evaluable at any wavelength).
    pub model: SmoothModel,
    /// The coarse search grid's interpolation as a source, with m_p the model at pixel p
    /// where usable (0 elsewhere and at p = n) and u_p = 1/0 the usable flag: between pixels
    /// p and p + 1 at fraction f the coarse value is (1 − f) `coarse_l[p]` + f `coarse_r[p]`,
    /// with `coarse_l[p]` = m_p + (1 − u_p) m_{p+1} and `coarse_r[p]` = m_{p+1} + (1 − u_{p+1}) m_p
    /// (linear interpolation between two usable pixels, the usable one's value at a gap edge).
    pub coarse_l: Vec<f64>,
    /// See [`Self::coarse_l`].
    pub coarse_r: Vec<f64>,
    /// u_p: 1 where usable, 0 elsewhere, and one trailing 0 (n + 1 values).
    pub usable_px: Vec<f64>,
    /// `weight · (flux − flux_ref)` per pixel (0 where not usable), for the sums as a target.
    pub wb: Vec<f64>,
    /// `weight · (flux − flux_ref)²` per pixel (0 where not usable).
    pub wbb: Vec<f64>,
}

impl Prepared {
    /// The log-λ grid (from the model).
    pub fn grid(&self) -> &LogGrid {
        self.model.grid()
    }
    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.wave_aa.len()
    }
    /// True if there are no pixels.
    pub fn is_empty(&self) -> bool {
        self.wave_aa.is_empty()
    }
}

/// Fewest usable pixels [`prepare`] accepts.
pub const MIN_USABLE_PIXELS: usize = 20;

/// Make `spec` ready: usable = good ∧ finite flux ∧ finite ivar > 0 ∧ not masked by `mask`;
/// weights 1/σ²; the smoothed model per `smooth`.
pub fn prepare(spec: &Spectrum, smooth: &SmoothConfig, mask: &LineMask) -> Result<Prepared> {
    let n = spec.len();
    if spec.flux.len() != n || spec.ivar.len() != n || spec.good.len() != n {
        return Err(Error::data("spectrum arrays differ in length"));
    }
    let mut usable = vec![false; n];
    let mut weight = vec![0.0; n];
    let (mut sw, mut swf) = (0.0, 0.0);
    let mut n_usable = 0;
    for i in 0..n {
        let ok = spec.good[i]
            && spec.flux[i].is_finite()
            && spec.ivar[i].is_finite()
            && spec.ivar[i] > 0.0
            && !mask.is_masked(spec.wave_aa[i]);
        if ok {
            usable[i] = true;
            weight[i] = spec.ivar[i];
            sw += spec.ivar[i];
            swf += spec.ivar[i] * spec.flux[i];
            n_usable += 1;
        }
    }
    if n_usable < MIN_USABLE_PIXELS {
        return Err(Error::data(format!(
            "spectrum has {n_usable} usable pixels (good, unmasked, ivar > 0); at least {MIN_USABLE_PIXELS} are needed"
        )));
    }
    let mut flux = spec.flux.clone();
    let mut flux_ref = swf / sw;
    if smooth.continuum_pix > 0.0 {
        let cont = continuum(
            &flux,
            &usable,
            smooth.continuum_pix.round().max(1.0) as usize,
        );
        let (mut sw, mut swf) = (0.0, 0.0);
        for i in 0..n {
            let c = cont[i];
            if usable[i] && c.is_finite() && c > 0.0 {
                flux[i] /= c;
                weight[i] *= c * c;
                sw += weight[i];
                swf += weight[i] * flux[i];
            } else if usable[i] {
                // A non-positive continuum (a noise-dominated stretch): unusable.
                usable[i] = false;
                weight[i] = 0.0;
                n_usable -= 1;
            }
        }
        if n_usable < MIN_USABLE_PIXELS || sw <= 0.0 {
            return Err(Error::data(format!(
                "spectrum has {n_usable} usable pixels with a positive continuum; at least {MIN_USABLE_PIXELS} are needed"
            )));
        }
        flux_ref = swf / sw;
    }
    let grid = LogGrid::new(&spec.wave_aa, &usable)?;
    let model = SmoothModel::build(grid, &flux, &weight, smooth)?;
    let mut m = vec![0.0; n + 1];
    let mut cov = vec![0.0; n];
    if model.grid().uniform {
        model.eval_u_uniform(0.0, 1.0, &mut m[..n], &mut cov);
    } else {
        model.eval_u_increasing(&model.grid().u, &mut m[..n], &mut cov);
    }
    let mut usable_px = vec![0.0; n + 1];
    let (mut wb, mut wbb) = (vec![0.0; n], vec![0.0; n]);
    for i in 0..n {
        if usable[i] {
            usable_px[i] = 1.0;
            let b = flux[i] - flux_ref;
            wb[i] = weight[i] * b;
            wbb[i] = weight[i] * b * b;
        } else {
            m[i] = 0.0;
        }
    }
    let coarse_l = (0..n)
        .map(|p| m[p] + (1.0 - usable_px[p]) * m[p + 1])
        .collect();
    let coarse_r = (0..n)
        .map(|p| m[p + 1] + (1.0 - usable_px[p + 1]) * m[p])
        .collect();
    Ok(Prepared {
        coarse_l,
        coarse_r,
        usable_px,
        wb,
        wbb,
        wave_aa: spec.wave_aa.clone(),
        flux,
        weight,
        usable,
        n_usable,
        flux_ref,
        model,
    })
}

/// One wavelength bin's two estimates and its criterion.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BinEstimate {
    /// Bin limits in B's observed frame, Å.
    pub lo_aa: f64,
    pub hi_aa: f64,
    /// Estimate of v_B − v_A from smoothing A (km/s); `None` at the range edge or no overlap.
    pub dv_ab_kms: Option<f64>,
    /// Estimate of v_A − v_B from smoothing B (km/s); `None` at the range edge or no overlap.
    pub dv_ba_kms: Option<f64>,
    /// The AB correlation peaked at the edge of the search range.
    pub at_edge_ab: bool,
    /// The BA correlation peaked at the edge of the search range.
    pub at_edge_ba: bool,
    /// Passes the criterion at `crit_scale` (and agrees with the other passing bins within
    /// [`PairConfig::consistency_kms`]).
    pub pass: bool,
    /// Smallest criterion scale at which this bin passes (∞ without both values).
    pub c_min: f64,
}

/// The estimate for one pair (A, B).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairEstimate {
    /// v_B − v_A, km/s: mean of the passing estimates; NaN unless `fit`.
    pub dv_kms: f64,
    /// Standard deviation of the passing estimates, km/s; NaN unless `fit`.
    pub sigma_kms: f64,
    /// Bins passing the criterion at `crit_scale`.
    pub n_bins_pass: usize,
    /// At least `min_bins_pass` bins pass.
    pub fit: bool,
    /// Smallest criterion scale at which `min_bins_pass` bins pass (∞ if never).
    pub c_min: f64,
    /// Per-bin details.
    pub bins: Vec<BinEstimate>,
}

/// `c_min` of one bin: |a + b| / max(frac |a − b|, floor). ∞ if a value is missing.
pub fn bin_c_min(dv_ab: Option<f64>, dv_ba: Option<f64>, frac: f64, floor_kms: f64) -> f64 {
    match (dv_ab, dv_ba) {
        (Some(a), Some(b)) => {
            let den = (frac * (a - b).abs()).max(floor_kms);
            let s = (a + b).abs();
            if den > 0.0 {
                s / den
            } else if s == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        }
        _ => f64::INFINITY,
    }
}

/// The cross-bin consistency check ([`PairConfig::consistency_kms`]): every passing bin whose
/// estimate (dv_ab − dv_ba)/2 is farther than `tol_kms` from the median of the passing bins'
/// estimates (the mean of the middle two for an even count) is set to fail.
pub fn consistency(bins: &mut [BinEstimate], tol_kms: f64) {
    let est =
        |b: &BinEstimate| 0.5 * (b.dv_ab_kms.unwrap_or(f64::NAN) - b.dv_ba_kms.unwrap_or(f64::NAN));
    let mut m: Vec<f64> = bins.iter().filter(|b| b.pass).map(est).collect();
    if m.is_empty() {
        return;
    }
    m.sort_by(f64::total_cmp);
    let k = m.len();
    let med = if k % 2 == 1 {
        m[k / 2]
    } else {
        0.5 * (m[k / 2 - 1] + m[k / 2])
    };
    for b in bins.iter_mut().filter(|b| b.pass) {
        if !((est(b) - med).abs() <= tol_kms) {
            b.pass = false;
        }
    }
}

/// Combine per-bin estimates into the pair estimate (criterion, cross-bin consistency, mean,
/// σ, c_min).
pub fn combine(mut bins: Vec<BinEstimate>, cfg: &PairConfig) -> PairEstimate {
    let mut vals = Vec::with_capacity(2 * bins.len());
    let mut cmins = Vec::with_capacity(bins.len());
    // The criterion compares the estimates relative to the search centre (for a centre of 0,
    // the paper's; for an absolute redshift it keeps the 5 % term relative, not 5 % of 2 cz).
    let c0 = cfg.center_kms;
    for b in bins.iter_mut() {
        b.c_min = bin_c_min(
            b.dv_ab_kms.map(|v| v - c0),
            b.dv_ba_kms.map(|v| v + c0),
            cfg.crit_frac,
            cfg.crit_floor_kms,
        );
        b.pass = b.c_min.is_finite() && b.c_min <= cfg.crit_scale;
        cmins.push(b.c_min);
    }
    if cfg.consistency_kms.is_finite() {
        consistency(&mut bins, cfg.consistency_kms);
    }
    for b in bins.iter().filter(|b| b.pass) {
        vals.push(b.dv_ab_kms.unwrap());
        vals.push(-b.dv_ba_kms.unwrap());
    }
    let n_pass = bins.iter().filter(|b| b.pass).count();
    cmins.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let c_min = if cfg.min_bins_pass >= 1 && cmins.len() >= cfg.min_bins_pass {
        cmins[cfg.min_bins_pass - 1]
    } else {
        f64::INFINITY
    };
    let fit = n_pass >= cfg.min_bins_pass;
    let (dv, sd) = if fit {
        let m = vals.iter().sum::<f64>() / vals.len() as f64;
        let v = vals.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / vals.len() as f64;
        (m, v.sqrt())
    } else {
        (f64::NAN, f64::NAN)
    };
    PairEstimate {
        dv_kms: dv,
        sigma_kms: sd,
        n_bins_pass: n_pass,
        fit,
        c_min,
        bins,
    }
}

/// Weighted sums of one bin at one trial shift (values offset by the spectra's means).
#[derive(Debug, Clone, Copy, Default)]
struct Sums {
    n: usize,
    w: f64,
    wa: f64,
    wb: f64,
    waa: f64,
    wbb: f64,
    wab: f64,
}

impl Sums {
    #[inline]
    fn r(&self, min_pixels: usize) -> f64 {
        if self.n < min_pixels || self.w <= 0.0 {
            return f64::NAN;
        }
        let caa = self.waa - self.wa * self.wa / self.w;
        let cbb = self.wbb - self.wb * self.wb / self.w;
        let cab = self.wab - self.wa * self.wb / self.w;
        if caa <= 0.0 || cbb <= 0.0 {
            return f64::NAN;
        }
        cab / (caa * cbb).sqrt()
    }
}

/// Lanes of the sums' accumulators (independent partial sums, so that the loop vectorises).
const LANES: usize = 4;

/// The sums over pixels from the per-pixel coverage weight `c` (in [0, 1]) and
/// `a = model − src.flux_ref` (any finite value where c = 0), with the target's `tw` =
/// weight, `twb` = weight · b and `twbb` = weight · b² (b = flux − tgt.flux_ref): per pixel
/// w = tw·c, Σw a, Σw a², Σw b = Σ c twb, Σw b² = Σ c twbb, Σw a b = Σ a c twb.
/// Branch-free, in [`LANES`] partial sums (pixel i in lane i mod 4, the tail in lane 0, the
/// lanes added in order); with AVX2 intrinsics where the CPU has them, the same arithmetic
/// (no fused multiply-add), so the same bits.
fn sums_kernel(tw: &[f64], twb: &[f64], twbb: &[f64], c: &[f64], a: &[f64]) -> Sums {
    let len = c.len();
    let (tw, twb, twbb, a) = (&tw[..len], &twb[..len], &twbb[..len], &a[..len]);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above); all slices have `len` values.
            return unsafe { sums_avx2(tw, twb, twbb, c, a) };
        }
    }
    sums_lanes(tw, twb, twbb, c, a)
}

/// [`sums_kernel`] with AVX2 intrinsics: one lane per pixel i mod 4, as [`sums_lanes`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sums_avx2(tw: &[f64], twb: &[f64], twbb: &[f64], c: &[f64], a: &[f64]) -> Sums {
    use std::arch::x86_64::*;
    let len = c.len();
    let nch = len / LANES;
    let mut st = AccAvx2::new();
    for k in 0..nch {
        let i = k * LANES;
        // SAFETY: i + 4 <= len for every slice.
        let (cv, av, tv, tbv, tbbv) = unsafe {
            (
                _mm256_loadu_pd(c.as_ptr().add(i)),
                _mm256_loadu_pd(a.as_ptr().add(i)),
                _mm256_loadu_pd(tw.as_ptr().add(i)),
                _mm256_loadu_pd(twb.as_ptr().add(i)),
                _mm256_loadu_pd(twbb.as_ptr().add(i)),
            )
        };
        st.add(cv, av, tv, tbv, tbbv);
    }
    let mut acc = st.lanes();
    for i in nch * LANES..len {
        sums_add(&mut acc, 0, c[i], a[i], tw[i], twb[i], twbb[i]);
    }
    sums_total(&acc)
}

/// Add one pixel to lane `l` of the accumulators (n, w, wa, waa, wb, wbb, wab).
#[inline(always)]
fn sums_add(acc: &mut [[f64; LANES]; 7], l: usize, c: f64, a: f64, tw: f64, twb: f64, twbb: f64) {
    let w = tw * c;
    let wa = w * a;
    let cb = c * twb;
    acc[0][l] += if w > 0.0 { 1.0 } else { 0.0 };
    acc[1][l] += w;
    acc[2][l] += wa;
    acc[3][l] += wa * a;
    acc[4][l] += cb;
    acc[5][l] += c * twbb;
    acc[6][l] += cb * a;
}

/// The lanes added in order.
#[inline(always)]
fn sums_total(acc: &[[f64; LANES]; 7]) -> Sums {
    let t = |k: usize| {
        let mut s = 0.0;
        for v in acc[k] {
            s += v;
        }
        s
    };
    Sums {
        n: t(0) as usize,
        w: t(1),
        wa: t(2),
        waa: t(3),
        wb: t(4),
        wbb: t(5),
        wab: t(6),
    }
}

/// [`sums_kernel`] in portable code: one lane per pixel i mod 4, as [`sums_avx2`].
fn sums_lanes(tw: &[f64], twb: &[f64], twbb: &[f64], c: &[f64], a: &[f64]) -> Sums {
    let len = c.len();
    let nch = len / LANES;
    let mut acc = [[0.0f64; LANES]; 7];
    for k in 0..nch {
        for l in 0..LANES {
            let i = k * LANES + l;
            sums_add(&mut acc, l, c[i], a[i], tw[i], twb[i], twbb[i]);
        }
    }
    for i in nch * LANES..len {
        sums_add(&mut acc, 0, c[i], a[i], tw[i], twb[i], twbb[i]);
    }
    sums_total(&acc)
}

/// The coarse grid's sums at interpolation fraction `f`: [`sums_kernel`] with the coverage
/// c = (1 − f) u0 + f u1 and a = (1 − f) l + f r − `ra` computed on the fly from the
/// source's `coarse_l`, `coarse_r` and usable flags on either side (see [`Prepared::coarse_l`]).
#[allow(clippy::too_many_arguments)]
fn coarse_sums(f: f64, ra: f64, src: [&[f64]; 4], tw: &[f64], twb: &[f64], twbb: &[f64]) -> Sums {
    let len = tw.len();
    let [l, r, u0, u1] = src.map(|x| &x[..len]);
    let (twb, twbb) = (&twb[..len], &twbb[..len]);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above); all slices have `len` values.
            return unsafe { coarse_sums_avx2(f, ra, [l, r, u0, u1], tw, twb, twbb) };
        }
    }
    let g = 1.0 - f;
    let nch = len / LANES;
    let mut acc = [[0.0f64; LANES]; 7];
    for k in 0..nch {
        for ln in 0..LANES {
            let i = k * LANES + ln;
            let c = g * u0[i] + f * u1[i];
            let a = (g * l[i] + f * r[i]) - ra;
            sums_add(&mut acc, ln, c, a, tw[i], twb[i], twbb[i]);
        }
    }
    coarse_tail(&mut acc, nch * LANES, f, ra, src, tw, twb, twbb);
    sums_total(&acc)
}

/// The pixels `from..` past the last whole lane chunk of a coarse sum, added to lane 0 (shared
/// by the portable and AVX2 kernels, so both give the same bits).
#[inline]
#[allow(clippy::too_many_arguments)]
fn coarse_tail(
    acc: &mut [[f64; LANES]; 7],
    from: usize,
    f: f64,
    ra: f64,
    src: [&[f64]; 4],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) {
    let [l, r, u0, u1] = src;
    let g = 1.0 - f;
    for i in from..tw.len() {
        let c = g * u0[i] + f * u1[i];
        let a = (g * l[i] + f * r[i]) - ra;
        sums_add(acc, 0, c, a, tw[i], twb[i], twbb[i]);
    }
}

/// [`coarse_sums`] with AVX2 intrinsics, the same arithmetic lane by lane.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn coarse_sums_avx2(
    f: f64,
    ra: f64,
    src: [&[f64]; 4],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) -> Sums {
    use std::arch::x86_64::*;
    let [l, r, u0, u1] = src;
    let len = tw.len();
    let nch = len / LANES;
    let g = 1.0 - f;
    let (gv, fv, rav) = (_mm256_set1_pd(g), _mm256_set1_pd(f), _mm256_set1_pd(ra));
    let mut st = AccAvx2::new();
    for k in 0..nch {
        let i = k * LANES;
        // SAFETY: i + 4 <= len for every slice.
        let (lv, rv, u0v, u1v, tv, tbv, tbbv) = unsafe {
            (
                _mm256_loadu_pd(l.as_ptr().add(i)),
                _mm256_loadu_pd(r.as_ptr().add(i)),
                _mm256_loadu_pd(u0.as_ptr().add(i)),
                _mm256_loadu_pd(u1.as_ptr().add(i)),
                _mm256_loadu_pd(tw.as_ptr().add(i)),
                _mm256_loadu_pd(twb.as_ptr().add(i)),
                _mm256_loadu_pd(twbb.as_ptr().add(i)),
            )
        };
        let cv = _mm256_add_pd(_mm256_mul_pd(gv, u0v), _mm256_mul_pd(fv, u1v));
        let av = _mm256_sub_pd(
            _mm256_add_pd(_mm256_mul_pd(gv, lv), _mm256_mul_pd(fv, rv)),
            rav,
        );
        st.add(cv, av, tv, tbv, tbbv);
    }
    let mut acc = st.lanes();
    coarse_tail(&mut acc, nch * LANES, f, ra, src, tw, twb, twbb);
    sums_total(&acc)
}

/// The seven accumulators of [`sums_add`] in AVX2 registers, one lane per pixel mod 4.
#[cfg(target_arch = "x86_64")]
struct AccAvx2([std::arch::x86_64::__m256d; 7]);

#[cfg(target_arch = "x86_64")]
impl AccAvx2 {
    #[target_feature(enable = "avx2")]
    fn new() -> Self {
        AccAvx2([std::arch::x86_64::_mm256_setzero_pd(); 7])
    }

    /// [`sums_add`] for four pixels.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn add(
        &mut self,
        c: std::arch::x86_64::__m256d,
        a: std::arch::x86_64::__m256d,
        tw: std::arch::x86_64::__m256d,
        twb: std::arch::x86_64::__m256d,
        twbb: std::arch::x86_64::__m256d,
    ) {
        use std::arch::x86_64::*;
        let s = &mut self.0;
        let zero = _mm256_setzero_pd();
        let w = _mm256_mul_pd(tw, c);
        let wa = _mm256_mul_pd(w, a);
        let cb = _mm256_mul_pd(c, twb);
        let one = _mm256_set1_pd(1.0);
        s[0] = _mm256_add_pd(
            s[0],
            _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(w, zero), one),
        );
        s[1] = _mm256_add_pd(s[1], w);
        s[2] = _mm256_add_pd(s[2], wa);
        s[3] = _mm256_add_pd(s[3], _mm256_mul_pd(wa, a));
        s[4] = _mm256_add_pd(s[4], cb);
        s[5] = _mm256_add_pd(s[5], _mm256_mul_pd(c, twbb));
        s[6] = _mm256_add_pd(s[6], _mm256_mul_pd(cb, a));
    }

    #[target_feature(enable = "avx2")]
    fn lanes(&self) -> [[f64; LANES]; 7] {
        let mut o = [[0.0f64; LANES]; 7];
        for (k, v) in self.0.iter().enumerate() {
            // SAFETY: `o[k]` holds 4 f64.
            unsafe { std::arch::x86_64::_mm256_storeu_pd(o[k].as_mut_ptr(), *v) };
        }
        o
    }
}

/// One direction: `src` smoothed and shifted, `tgt` raw; `sign` = +1 (AB) or −1 (BA).
struct Direction<'a> {
    src: &'a Prepared,
    tgt: &'a Prepared,
    sign: f64,
    /// Pixel ranges of the bins on the target grid.
    bins: Vec<(usize, usize)>,
    /// Off a single log step ([`Self::one_log_step`]): the source grid coordinate of each
    /// target pixel at zero shift, (ln λ_i − x0) / h of the source grid, so that a trial
    /// shift q in ln λ puts pixel i at `tgt_u[i] − q / h`. Empty otherwise.
    tgt_u: Vec<f64>,
}

impl<'a> Direction<'a> {
    fn new(src: &'a Prepared, tgt: &'a Prepared, sign: f64, bins: Vec<(usize, usize)>) -> Self {
        let mut d = Direction {
            src,
            tgt,
            sign,
            bins,
            tgt_u: Vec::new(),
        };
        if !d.one_log_step() {
            let (gs, gt) = (src.grid(), tgt.grid());
            d.tgt_u = (0..gt.len()).map(|i| gs.u_of_ln(gt.ln_of(i))).collect();
        }
        d
    }

    /// The trial shift of v_B − v_A = `dv` km/s in units of the source grid's step.
    #[inline]
    fn shift_u(&self, dv: f64) -> f64 {
        self.sign * (dv / C_KMS).ln_1p() / self.src.grid().h
    }

    /// Fill `buf.val`, `buf.cov` over `lo..hi` with the source model and its coverage at the
    /// target pixels shifted for a trial v_B − v_A of `dv` km/s (exact evaluation).
    fn fill(&self, dv: f64, lo: usize, hi: usize, buf: &mut Work) {
        let gs = self.src.grid();
        let gt = self.tgt.grid();
        if gt.uniform {
            let q = self.sign * (dv / C_KMS).ln_1p();
            let u_start = (gt.ln_of(lo) - q - gs.x0) / gs.h;
            self.src.model.eval_u_uniform(
                u_start,
                gt.h / gs.h,
                &mut buf.val[lo..hi],
                &mut buf.cov[lo..hi],
            );
        } else {
            let qu = self.shift_u(dv);
            for (u, &t) in buf.u[lo..hi].iter_mut().zip(&self.tgt_u[lo..hi]) {
                *u = t - qu;
            }
            self.src.model.eval_u_increasing(
                &buf.u[lo..hi],
                &mut buf.val[lo..hi],
                &mut buf.cov[lo..hi],
            );
        }
    }

    /// `buf.cov` over `lo..hi` as [`Self::fill`] leaves it wherever it is ≥ 1 (all the
    /// refinement's fixed pixel set needs). Off a single log step only the coverage is
    /// computed, without the model: where the coverage is ≥ 1 the pixel's own kernel weight
    /// makes Σ K w > 0, so the model exists and [`Self::fill`] gives the same coverage.
    fn fill_for_cover(&self, dv: f64, lo: usize, hi: usize, buf: &mut Work) {
        if self.one_log_step() {
            return self.fill(dv, lo, hi, buf);
        }
        let qu = self.shift_u(dv);
        let gs = self.src.grid();
        let mut hint = 0;
        for i in lo..hi {
            let u = self.tgt_u[i] - qu;
            buf.cov[i] = match gs.locate_from(u, hint) {
                Some((k, f)) => {
                    hint = k;
                    gs.coverage(k, f)
                }
                None => 0.0,
            };
        }
    }

    /// Set the sums' inputs `buf.c`, `buf.a` over `lo..hi` from a filled buffer, with the
    /// coverage `buf.cov` or, with `fixed`, the refinement's fixed 0/1 weights `buf.fix`.
    fn weights_from_fill(&self, lo: usize, hi: usize, fixed: bool, buf: &mut Work) {
        let ra = self.src.flux_ref;
        for i in lo..hi {
            let c = if fixed { buf.fix[i] } else { buf.cov[i] };
            buf.c[i] = c;
            buf.a[i] = if c > 0.0 { buf.val[i] - ra } else { 0.0 };
        }
    }

    /// Sums of bin pixel range `lo..hi` from `buf.c`, `buf.a`.
    #[inline]
    fn sums(&self, lo: usize, hi: usize, buf: &Work) -> Sums {
        let t = self.tgt;
        sums_kernel(
            &t.weight[lo..hi],
            &t.wb[lo..hi],
            &t.wbb[lo..hi],
            &buf.c[lo..hi],
            &buf.a[lo..hi],
        )
    }

    /// r of bin `j` at trial dv (exact model; coverage weights, or the fixed ones with `fixed`).
    /// The fill of bin `j` at `dv` comes from `buf`'s memo of the last fills when it is there
    /// (the refinement starts at the climb's last grid point) and goes into it otherwise.
    fn r_bin(&self, j: usize, dv: f64, fixed: bool, buf: &mut Work, min_pixels: usize) -> f64 {
        let (lo, hi) = self.bins[j];
        let key = (j, dv.to_bits());
        if let Some(m) = buf.memo.iter().find(|m| m.key == Some(key)) {
            buf.val[lo..hi].copy_from_slice(&m.val);
            buf.cov[lo..hi].copy_from_slice(&m.cov);
        } else {
            self.fill(dv, lo, hi, buf);
            let m = &mut buf.memo[buf.memo_next];
            buf.memo_next = (buf.memo_next + 1) % MEMO_FILLS;
            m.key = Some(key);
            m.val.clear();
            m.val.extend_from_slice(&buf.val[lo..hi]);
            m.cov.clear();
            m.cov.extend_from_slice(&buf.cov[lo..hi]);
        }
        self.weights_from_fill(lo, hi, fixed, buf);
        self.sums(lo, hi, buf).r(min_pixels)
    }

    /// The coarse grid's r of every bin at trial `dv`, into `out`: the source model's values
    /// at its own pixels (precomputed) interpolated linearly to the shifted positions, with
    /// the same coverage as [`Self::fill`]; at the edge of a gap (one bracketing pixel
    /// usable) the value of the usable one. Only used to pick the bracket; the refinement
    /// evaluates the model exactly. Where the grids are not log-uniform with one step (MUSE's
    /// linear λ), the same interpolation with each target pixel's own source interval and
    /// fraction (located by a walk), a gather instead of contiguous slices.
    fn coarse_r(
        &self,
        dv: f64,
        lo: usize,
        hi: usize,
        min_pixels: usize,
        buf: &mut Work,
        out: &mut [f64],
    ) {
        let gs = self.src.grid();
        let gt = self.tgt.grid();
        let (s, t) = (self.src, self.tgt);
        if !self.one_log_step() {
            // The same interpolation with a per-pixel interval and phase (a gather), the
            // interval found by a walk from the previous pixel's (as `LogGrid::locate_from`).
            let qu = self.shift_u(dv);
            let us = &gs.u[..];
            let n = us.len();
            let (first, last) = (us[0], us[n - 1]);
            let (up, cl, cr) = (&s.usable_px[..], &s.coarse_l[..], &s.coarse_r[..]);
            let mut k = 0;
            let px = self.tgt_u[lo..hi]
                .iter()
                .zip(&mut buf.c[lo..hi])
                .zip(&mut buf.a[lo..hi]);
            for ((&tu, c), a) in px {
                let u = tu - qu;
                if !(u >= first && u <= last) {
                    (*c, *a) = (0.0, 0.0);
                    continue;
                }
                while us[k] > u {
                    k -= 1;
                }
                while k + 1 < n && us[k + 1] <= u {
                    k += 1;
                }
                let f = if k + 1 < n {
                    (u - us[k]) / (us[k + 1] - us[k])
                } else {
                    0.0
                };
                let g = 1.0 - f;
                *c = g * up[k] + f * up[k + 1];
                *a = (g * cl[k] + f * cr[k]) - s.flux_ref;
            }
            for (o, &(blo, bhi)) in out.iter_mut().zip(&self.bins) {
                *o = self.sums(blo, bhi, buf).r(min_pixels);
            }
            return;
        }
        let q = self.sign * (dv / C_KMS).ln_1p();
        let u_start = (gt.ln_of(lo) - q - gs.x0) / gs.h;
        let n = gs.len() as i64;
        let k0f = u_start.floor();
        let f = u_start - k0f;
        // Source pixel p = i + off for target pixel i; only 0 <= p < n has coverage.
        let off = k0f as i64 - lo as i64;
        for (o, &(blo, bhi)) in out.iter_mut().zip(&self.bins) {
            let i0 = (blo as i64).max(-off).min(bhi as i64) as usize;
            let i1 = (bhi as i64).min(n - off).max(i0 as i64) as usize;
            let p0 = (i0 as i64 + off) as usize;
            let sums = if i1 > i0 {
                let len = i1 - i0;
                coarse_sums(
                    f,
                    s.flux_ref,
                    [
                        &s.coarse_l[p0..p0 + len],
                        &s.coarse_r[p0..p0 + len],
                        &s.usable_px[p0..p0 + len],
                        &s.usable_px[p0 + 1..p0 + 1 + len],
                    ],
                    &t.weight[i0..i1],
                    &t.wb[i0..i1],
                    &t.wbb[i0..i1],
                )
            } else {
                Sums::default()
            };
            *o = sums.r(min_pixels);
        }
    }

    /// Both grids log-uniform with the same step: the coarse grid's interpolation runs over
    /// contiguous slices and picks the bracket alone (see [`Self::search`]).
    fn one_log_step(&self) -> bool {
        let (gs, gt) = (self.src.grid(), self.tgt.grid());
        gs.uniform && gt.uniform && (gt.h / gs.h - 1.0).abs() < 1e-9
    }

    /// From coarse grid point `g` of bin `j`, climb the exact r (coverage weights, the
    /// model evaluated exactly at the trial shifts `v0 + g·step`) to a grid point whose
    /// neighbours are not higher: the grid point the exact coarse grid's maximum would give
    /// when it is the local maximum nearest the interpolated one.
    #[allow(clippy::too_many_arguments)]
    fn climb(
        &self,
        j: usize,
        g: usize,
        v0: f64,
        step: f64,
        ng: usize,
        min_pixels: usize,
        buf: &mut Work,
    ) -> usize {
        let r_at = |g: usize, buf: &mut Work| {
            let r = self.r_bin(j, v0 + g as f64 * step, false, buf, min_pixels);
            if r.is_finite() {
                r
            } else {
                f64::NEG_INFINITY
            }
        };
        let mut g = g;
        let mut rg = r_at(g, buf);
        let mut left = if g > 0 {
            r_at(g - 1, buf)
        } else {
            f64::NEG_INFINITY
        };
        let mut right = if g + 1 < ng {
            r_at(g + 1, buf)
        } else {
            f64::NEG_INFINITY
        };
        loop {
            if left > rg && left >= right {
                right = rg;
                rg = left;
                g -= 1;
                left = if g > 0 {
                    r_at(g - 1, buf)
                } else {
                    f64::NEG_INFINITY
                };
            } else if right > rg {
                left = rg;
                rg = right;
                g += 1;
                right = if g + 1 < ng {
                    r_at(g + 1, buf)
                } else {
                    f64::NEG_INFINITY
                };
            } else {
                return g;
            }
        }
    }

    /// Maximise r of bin `j` by Brent's method in the bracket around grid point `g`, on the
    /// pixel set fully covered at both ends of the bracket (so that r is smooth there and no
    /// pixel enters or leaves at a whole-pixel shift). Returns (dv, r) or None.
    fn refine(
        &self,
        j: usize,
        a: f64,
        x0: f64,
        b: f64,
        cfg: &PairConfig,
        buf: &mut Work,
    ) -> Option<(f64, f64)> {
        let (blo, bhi) = self.bins[j];
        self.fill_for_cover(a, blo, bhi, buf);
        for i in blo..bhi {
            buf.fix[i] = if buf.cov[i] >= 1.0 { 1.0 } else { 0.0 };
        }
        self.fill_for_cover(b, blo, bhi, buf);
        for i in blo..bhi {
            if buf.cov[i] < 1.0 {
                buf.fix[i] = 0.0;
            }
        }
        let r0 = self.r_bin(j, x0, true, buf, cfg.min_pixels);
        let mut f = |dv: f64| {
            let r = self.r_bin(j, dv, true, buf, cfg.min_pixels);
            if r.is_finite() {
                -r
            } else {
                f64::INFINITY
            }
        };
        let f0 = if r0.is_finite() { -r0 } else { f64::INFINITY };
        let (x, fx) = brent_min(&mut f, a, x0, b, f0, cfg.tol_kms);
        fx.is_finite().then_some((x, -fx))
    }

    /// Search every bin: returns per bin (value, at_edge).
    fn search(&self, cfg: &PairConfig, buf: &mut Work) -> Vec<(Option<f64>, bool)> {
        // The memo's keys are this direction's (bin, trial shift).
        for m in &mut buf.memo {
            m.key = None;
        }
        let nb = self.bins.len();
        let lo = self.bins.iter().map(|b| b.0).min().unwrap_or(0);
        let hi = self.bins.iter().map(|b| b.1).max().unwrap_or(0);
        let ng = (2.0 * cfg.range_kms / cfg.coarse_step_kms).round() as usize + 1;
        let step = 2.0 * cfg.range_kms / (ng - 1) as f64;
        let v0 = cfg.center_kms - cfg.range_kms;
        let mut best = vec![(f64::NEG_INFINITY, usize::MAX); nb];
        let mut rs = vec![f64::NAN; nb];
        if lo < hi {
            for g in 0..ng {
                let dv = v0 + g as f64 * step;
                self.coarse_r(dv, lo, hi, cfg.min_pixels, buf, &mut rs);
                for (j, &r) in rs.iter().enumerate() {
                    if r.is_finite() && r > best[j].0 {
                        best[j] = (r, g);
                    }
                }
            }
        }
        let mut out = Vec::with_capacity(nb);
        let climb = !self.one_log_step();
        for (j, &(_, g0)) in best.iter().enumerate() {
            if g0 == usize::MAX {
                out.push((None, false));
                continue;
            }
            // Off a single log step the interpolation is coarser (up to ~1.5 pixel-units per
            // interval on a linear-λ grid): the exact r decides the bracket's centre.
            let mut g = if climb {
                self.climb(j, g0, v0, step, ng, cfg.min_pixels, buf)
            } else {
                g0
            };
            let mut res = (None, false);
            // If the refined maximum sits on a bracket end, move the bracket one step that
            // way (the coarse grid is approximate) — at most a few times.
            for _ in 0..4 {
                if g == 0 || g == ng - 1 {
                    res = (None, true);
                    break;
                }
                let (a, x0, b) = (
                    v0 + (g - 1) as f64 * step,
                    v0 + g as f64 * step,
                    v0 + (g + 1) as f64 * step,
                );
                match self.refine(j, a, x0, b, cfg, buf) {
                    None => {
                        res = (None, false);
                        break;
                    }
                    Some((x, _)) => {
                        res = (Some(x), false);
                        let near = 3.0 * cfg.tol_kms;
                        if x - a < near {
                            g -= 1;
                        } else if b - x < near {
                            g += 1;
                        } else {
                            break;
                        }
                    }
                }
            }
            out.push(res);
        }
        out
    }
}

/// Scratch buffers of one estimate: the shifted model and its coverage per target pixel,
/// and the inputs of the sums.
struct Work {
    val: Vec<f64>,
    cov: Vec<f64>,
    /// Fixed pixel weights (0 or 1) used instead of `cov` during a refinement.
    fix: Vec<f64>,
    /// Source grid coordinate of each shifted target pixel (non-uniform grids).
    u: Vec<f64>,
    /// Coverage weight per pixel for the sums (`cov` or `fix`).
    c: Vec<f64>,
    /// `model − src.flux_ref` per pixel (0 where c = 0).
    a: Vec<f64>,
    /// The last [`MEMO_FILLS`] exact fills of one direction ([`Direction::r_bin`]).
    memo: [FillMemo; MEMO_FILLS],
    /// The memo entry the next fill replaces.
    memo_next: usize,
}

/// Fills kept by [`Work::memo`]: the climb's last grid point is one of its last three
/// evaluations (it and its two neighbours), and the refinement starts there.
const MEMO_FILLS: usize = 3;

/// One memoised fill: bin and trial shift (f64 bits), and `val`, `cov` over the bin's pixels.
#[derive(Default)]
struct FillMemo {
    key: Option<(usize, u64)>,
    val: Vec<f64>,
    cov: Vec<f64>,
}

impl Work {
    fn new(n: usize) -> Self {
        Work {
            val: vec![f64::NAN; n],
            cov: vec![0.0; n],
            fix: vec![0.0; n],
            u: vec![0.0; n],
            c: vec![0.0; n],
            a: vec![0.0; n],
            memo: Default::default(),
            memo_next: 0,
        }
    }
}

/// Brent's minimisation of `f` in `[a, b]`, starting at `x0` (with value `f0`) inside.
/// Returns (x, f(x)). `tol` is the absolute tolerance in x.
pub(crate) fn brent_min(
    f: &mut dyn FnMut(f64) -> f64,
    a: f64,
    x0: f64,
    b: f64,
    f0: f64,
    tol: f64,
) -> (f64, f64) {
    const CGOLD: f64 = 0.381_966_011_250_105;
    let (mut a, mut b) = (a.min(b), a.max(b));
    let (mut x, mut w, mut v) = (x0, x0, x0);
    let (mut fx, mut fw, mut fv) = (f0, f0, f0);
    let mut d: f64 = 0.0;
    let mut e: f64 = 0.0;
    for _ in 0..200 {
        let xm = 0.5 * (a + b);
        let tol1 = tol * 0.5 + 1e-12 * x.abs();
        let tol2 = 2.0 * tol1;
        if (x - xm).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let mut golden = true;
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            }
            q = q.abs();
            let etemp = e;
            e = d;
            if !(p.abs() >= (0.5 * q * etemp).abs() || p <= q * (a - x) || p >= q * (b - x)) {
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = if xm - x >= 0.0 { tol1 } else { -tol1 };
                }
                golden = false;
            }
        }
        if golden {
            e = if x >= xm { a - x } else { b - x };
            d = CGOLD * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + if d >= 0.0 { tol1 } else { -tol1 }
        };
        let fu = f(u);
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            v = w;
            fv = fw;
            w = x;
            fw = fx;
            x = u;
            fx = fu;
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                v = w;
                fv = fw;
                w = u;
                fw = fu;
            } else if fu <= fv || v == x || v == w {
                v = u;
                fv = fu;
            }
        }
    }
    (x, fx)
}

/// Pixel ranges on `tgt` for wavelength limits `[lo, hi]` scaled by `scale` (λ_tgt = λ · scale).
fn range_for(tgt: &Prepared, lo_aa: f64, hi_aa: f64, scale: f64, last: bool) -> (usize, usize) {
    let (l, h) = (lo_aa * scale, hi_aa * scale);
    let a = tgt.wave_aa.partition_point(|&w| w < l);
    let b = if last {
        tgt.wave_aa.partition_point(|&w| w <= h)
    } else {
        tgt.wave_aa.partition_point(|&w| w < h)
    };
    (a, b.max(a))
}

/// The bins' wavelength limits (B frame, Å): explicit, or equal pixel counts over the pixels
/// where B is usable and A's model is valid at the search centre.
fn bin_limits(a: &Prepared, b: &Prepared, cfg: &PairConfig, buf: &mut Work) -> Vec<(f64, f64)> {
    if let Some(e) = &cfg.bin_edges_aa {
        return e.windows(2).map(|w| (w[0], w[1])).collect();
    }
    let dir = Direction::new(a, b, 1.0, Vec::new());
    let n = b.len();
    dir.fill(cfg.center_kms, 0, n, buf);
    let first = (0..n).find(|&i| b.usable[i] && buf.cov[i] > 0.0);
    let last = (0..n).rev().find(|&i| b.usable[i] && buf.cov[i] > 0.0);
    let (first, last) = match (first, last) {
        (Some(f), Some(l)) if l > f => (f, l),
        _ => return Vec::new(),
    };
    let npx = last - first + 1;
    let nb = cfg.n_bins;
    (0..nb)
        .map(|j| {
            let s = first + j * npx / nb;
            let e = first + (j + 1) * npx / nb; // exclusive
                                                // Limits halfway between pixels so that no pixel is on a boundary.
            let lo = if s == 0 {
                b.wave_aa[0] * (1.0 - 1e-9)
            } else {
                (b.wave_aa[s - 1] * b.wave_aa[s]).sqrt()
            };
            let hi = if e >= n {
                b.wave_aa[n - 1] * (1.0 + 1e-9)
            } else {
                (b.wave_aa[e - 1] * b.wave_aa[e]).sqrt()
            };
            (lo, hi)
        })
        .collect()
}

/// The pairwise estimate between `a` and `b` (see the module docs): dv = v_B − v_A.
///
/// `cfg` must be valid ([`PairConfig::validate`]); an invalid one gives a no-fit estimate.
pub fn estimate_pair(a: &Prepared, b: &Prepared, cfg: &PairConfig) -> PairEstimate {
    if cfg.validate().is_err() {
        return combine(
            Vec::new(),
            &PairConfig {
                min_bins_pass: 1,
                ..PairConfig::default()
            },
        );
    }
    let mut buf = Work::new(a.len().max(b.len()));
    let limits = bin_limits(a, b, cfg, &mut buf);
    if limits.is_empty() {
        let bins = (0..cfg.n_bins)
            .map(|_| BinEstimate {
                lo_aa: f64::NAN,
                hi_aa: f64::NAN,
                dv_ab_kms: None,
                dv_ba_kms: None,
                at_edge_ab: false,
                at_edge_ba: false,
                pass: false,
                c_min: f64::INFINITY,
            })
            .collect();
        return combine(bins, cfg);
    }
    let nl = limits.len();
    let scale_a = 1.0 / (1.0 + cfg.center_kms / C_KMS);
    let ab = Direction::new(
        a,
        b,
        1.0,
        limits
            .iter()
            .enumerate()
            .map(|(j, &(l, h))| range_for(b, l, h, 1.0, j + 1 == nl))
            .collect(),
    );
    let ba = Direction::new(
        b,
        a,
        -1.0,
        limits
            .iter()
            .enumerate()
            .map(|(j, &(l, h))| range_for(a, l, h, scale_a, j + 1 == nl))
            .collect(),
    );
    let rab = ab.search(cfg, &mut buf);
    let rba = ba.search(cfg, &mut buf);
    let bins = (0..nl)
        .map(|j| BinEstimate {
            lo_aa: limits[j].0,
            hi_aa: limits[j].1,
            dv_ab_kms: rab[j].0,
            dv_ba_kms: rba[j].0.map(|v| -v),
            at_edge_ab: rab[j].1,
            at_edge_ba: rba[j].1,
            pass: false,
            c_min: f64::INFINITY,
        })
        .collect();
    combine(bins, cfg)
}

/// The correlation r(dv) of one direction over one wavelength interval (B frame, Å), for
/// diagnostics and tests: `smoothed` is smoothed and shifted by the trial v_raw − v_smoothed
/// = `dv_kms`, `raw` is raw. NaN where fewer than `min_pixels` pixels overlap.
pub fn correlation(
    smoothed: &Prepared,
    raw: &Prepared,
    lo_aa: f64,
    hi_aa: f64,
    dv_kms: f64,
    min_pixels: usize,
) -> f64 {
    let dir = Direction::new(
        smoothed,
        raw,
        1.0,
        vec![range_for(raw, lo_aa, hi_aa, 1.0, true)],
    );
    let mut buf = Work::new(raw.len());
    dir.r_bin(0, dv_kms, false, &mut buf, min_pixels)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_min_and_criterion_by_hand() {
        // sum 4, diff 100 -> max(5, 10) = 10 -> c_min 0.4
        assert!((bin_c_min(Some(52.0), Some(-48.0), 0.05, 10.0) - 0.4).abs() < 1e-12);
        // sum 30, diff 400 -> max(20, 10) = 20 -> 1.5
        assert!((bin_c_min(Some(215.0), Some(-185.0), 0.05, 10.0) - 1.5).abs() < 1e-12);
        assert!(bin_c_min(None, Some(1.0), 0.05, 10.0).is_infinite());
        let mk = |ab: f64, ba: f64| BinEstimate {
            lo_aa: 0.0,
            hi_aa: 1.0,
            dv_ab_kms: Some(ab),
            dv_ba_kms: Some(ba),
            at_edge_ab: false,
            at_edge_ba: false,
            pass: false,
            c_min: 0.0,
        };
        let cfg = PairConfig::default();
        let bins = vec![
            mk(100.0, -98.0),
            mk(104.0, -100.0),
            mk(215.0, -185.0),
            mk(0.0, 50.0),
        ];
        let e = combine(bins, &cfg);
        assert_eq!(e.n_bins_pass, 2);
        assert!(e.fit);
        // passing values 100, 98, 104, 100: mean 100.5, population sd sqrt(4.75)
        assert!((e.dv_kms - 100.5).abs() < 1e-12);
        assert!((e.sigma_kms - 4.75f64.sqrt()).abs() < 1e-12);
        // c_mins: 2/10 = 0.2, 4/10.2 = 0.392, 30/20 = 1.5, 50/10 = 5 -> pair c_min = 4/10.2
        assert!((e.c_min - 4.0 / 10.2).abs() < 1e-12);
        let e2 = combine(
            e.bins.clone(),
            &PairConfig {
                crit_scale: 0.3,
                ..cfg.clone()
            },
        );
        assert!(!e2.fit && e2.n_bins_pass == 1 && e2.dv_kms.is_nan());
        let e3 = combine(
            e.bins,
            &PairConfig {
                crit_scale: 1.5,
                ..cfg
            },
        );
        assert_eq!(e3.n_bins_pass, 3);
    }
}
