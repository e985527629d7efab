//! The relative broadening of a pair from the width of its correlation peaks (Tonry & Davis
//! 1979, AJ 84, 1511, §III): σ_B² − σ_A², km²/s², a by-product of the velocity estimate that
//! leaves it untouched.
//!
//! # What is measured
//!
//! The correlation of a spectrum whose lines have intrinsic width s and LOSVD width σ_A
//! (smoothed, which adds the smoother's own width w) with one of LOSVD width σ_B peaks with
//! width² W_AB² = 2 s² + w² + σ_A² + σ_B²; the correlation of A's smoothed model with A's own
//! raw spectrum peaks with W_AA² = 2 s² + w² + 2 σ_A². So W_AB² − W_AA² = σ_B² − σ_A², and in the
//! mirror W_BA² − W_BB² = σ_A² − σ_B² — for Gaussian peaks (Tonry & Davis's assumption).
//!
//! # Matching instead of the quadrature rule
//!
//! A real stellar spectrum's correlation peak is not Gaussian (narrow lines on broad blends):
//! the width a three-point stencil reads grows faster than the broadening, and on
//! realistic-disc seed 1 with S/N 1000 and one population everywhere the quadrature rule read
//! σ² − σ_ref² with slope 1.90 against the truth (docs/method.md, "Relative broadening").
//! What does hold for any peak shape is that both peaks are one function of the total
//! broadening: the pair's peak is the template's correlation convolved with a Gaussian of
//! variance σ_A² + σ_B², the self-correlation's with 2 σ_A². So, per direction (A smoothed:
//! δ = σ_B² − σ_A²; the mirror with B smoothed gives σ_A² − σ_B²), δ₀ = W²_pair − W²_self
//! says which peak is the narrower, and broadening the source's model by a known Gaussian of
//! variance t ([`broadened`]) measures the slope k = dW²/dt of that narrower one
//! (t = max(|δ₀|, [`MIN_CALIBRATION_KMS2`]), the narrower peak broadened by about the
//! difference: the secant of the matching equation W²_narrow(t) = W²_broad). δ = δ₀ / k.
//! The same spectrum, broadened by what it is measured with, is the calibration, so nothing
//! assumes a peak shape; what it cannot remove is a difference of the two spectra's own
//! lines (a population mismatch reads as a difference of σ²).
//!
//! # The self-correlation without its noise
//!
//! Correlated with its own raw spectrum, a smoothed model correlates its noise with itself: the
//! default iterative smoothing nearly interpolates (its response is about 2 pixels wide), so
//! that term is a spike at lag 0 narrower than the peak: about 0.1 in r on realistic-disc
//! seed 1's reference spectrum at S/N 35 (r(0) = 0.905 against 0.80 at ±100 km/s), and
//! σ_B² − σ_A² read 23 % high on the analytic test at S/N 30. So each spectrum gets,
//! once, a *held-out* version ([`attach_held_out`]): every [`HOLD_OUT`]-th pixel is held out
//! of a second smoothed model (its weight scaled by [`HELD_OUT_WEIGHT`], so that it stays on
//! the grid and the model is defined there, but its noise is absent from the model), and the
//! held-out pixels alone are the raw target. Its self-correlation has independent noise in
//! model and target. The same model is the source of the AB width too, so its smoothing width
//! w is the same in W_AB and W_AA and cancels exactly in each direction. Every width's target
//! is weighted by the local mean weight ([`WEIGHT_SMOOTH_PIX`]), not 1/σ² pixel by pixel.
//!
//! Known limit (docs/method.md, "Relative broadening"): on realistic spectra at S/N ≲ 35 the
//! widths are still noisy (a scatter of ~10 000 km²/s² per spaxel), and the reference's one
//! noise draw enters every reference pair alike.
//!
//! # The width of one peak
//!
//! r(dv) is evaluated at the bin's shift e = (dv_ab − dv_ba)/2 (0 for the self-correlation)
//! and at e ± h (h = [`PairConfig::width_step_kms`], 200 km/s), with the search's coverage
//! weights (a pixel entering or leaving the overlap does so smoothly); its baseline r̄, the mean of r at
//! e ± L and e ± 2L (L = [`PairConfig::width_baseline_kms`], 1500 km/s: beyond the peak, ≥ 5 W,
//! and well within the continuum division's scale, 200 pixels = 13800 km/s), is subtracted,
//! and ln(r − r̄) taken as the parabola of a Gaussian peak through the three points:
//! W² = h² / (2 ln(r(e) − r̄) − ln(r(e − h) − r̄) − ln(r(e + h) − r̄)). The baseline matters:
//! the continuum division removes the spectra's broad power, which leaves r a negative
//! pedestal under the peak and reads W² some 9 % narrow on the analytic test
//! (tests/xcorr_broadening.rs; 1–2 % with it). A parabola through three points has the same
//! curvature wherever its vertex is, so a small offset of the held-out model's peak from e
//! does not matter. No width when a value is missing or not positive, or when r(e) − r̄ is not
//! above both neighbours.
//!
//! # The pair's value
//!
//! The bins that pass the velocity criterion enter; a direction's widths are pooled over the
//! bins that have both of its widths at t = 0 as W² = h² / mean(h² / W²), i.e. the mean
//! curvature inverted once (W² is convex in the curvature, so a mean of per-bin W² reads
//! high when they are noisy), and its k from the pooled widths of the bins that also have the
//! broadened one. `dsigma2_kms2` is the mean of the two directions' pooled δ (the mirror's with
//! its sign turned). Its error `dsigma2_err_kms2` is from the per-bin values (each bin's δ₀ / k
//! in both directions, over the `n` bins where both directions have one): their standard
//! deviation (divisor 2n − 1) over √n (the bins are independent, a bin's two directions share
//! its lines). It is set only when at least `min_bins_pass` bins have values in both
//! directions, both directions' pooled δ exist and the error is positive.

use super::search::{Direction, Work};
use super::{PairConfig, PairEstimate, Prepared};
use crate::consts::C_KMS;
use crate::smooth::{continuum, SmoothConfig, SmoothModel, Smoother};
use crate::Result;

/// Every `HOLD_OUT`-th pixel (those with index ≡ 1 mod 3) is held out of the model of
/// [`attach_held_out`] and is its self-correlation's target: a third of the pixels, so that
/// the model, from the other two thirds, has a datum on each side of every held-out pixel.
pub const HOLD_OUT: usize = 3;

/// The factor on the weight of a held-out pixel in the held-out model: small enough that its
/// noise is absent (1e-12 of its neighbours' influence), non-zero so that the pixel stays
/// usable and the model's coverage rule (both neighbouring pixels usable) is unchanged.
pub const HELD_OUT_WEIGHT: f64 = 1e-12;

/// Half-width, pixels, of the boxcar (applied twice) that averages the weights of a width
/// measurement's target: the correlation weighted by 1/σ² with σ ∝ √flux or ∝ flux weights a
/// line's core more than its wings, which narrows the peak (by 20 % in W² for σ ∝ flux on the
/// analytic test); the local mean weight (over ≫ a line's width) does not.
pub const WEIGHT_SMOOTH_PIX: usize = 25;

/// A spectrum's held-out versions for the broadening ([`attach_held_out`]): both with the
/// model smoothed with every [`HOLD_OUT`]-th pixel held out (the source of every width) and
/// the local mean weights ([`WEIGHT_SMOOTH_PIX`]) as targets; `cross` has as targets all
/// usable pixels (for the pair's widths W_AB, W_BA), `own` only the held-out ones (for the
/// self-correlation W_AA). Their coarse-grid inputs are the spectrum's own: the width
/// measurement only evaluates the model exactly.
#[derive(Debug, Clone)]
pub struct HeldOut {
    pub cross: Prepared,
    pub own: Prepared,
    /// The held-out model's weights (the spectrum's, × [`HELD_OUT_WEIGHT`] at held-out
    /// pixels): a [`broadened`] model is smoothed with them.
    model_weight: Vec<f64>,
    /// The smoothing of the held-out model, for its [`broadened`] versions.
    smooth: SmoothConfig,
}

/// Attach to `p` (prepared by [`prepare`](super::prepare)) its [`HeldOut`] versions for the
/// broadening (see the module docs). An error (a smoothing failure) leaves `p` unchanged; its
/// pairs then have no broadening.
pub fn attach_held_out(p: &mut Prepared, smooth: &SmoothConfig) -> Result<()> {
    let held = |i: usize| i % HOLD_OUT == 1;
    let model_w: Vec<f64> = (0..p.len())
        .map(|i| p.weight[i] * if held(i) { HELD_OUT_WEIGHT } else { 1.0 })
        .collect();
    let model = SmoothModel::build(p.grid().clone(), &p.flux, &model_w, smooth)?;
    let wbar = continuum(&p.weight, &p.usable, WEIGHT_SMOOTH_PIX);
    let b: Vec<f64> = p.flux.iter().map(|f| f - p.flux_ref).collect();
    let version = |model: SmoothModel, on: &dyn Fn(usize) -> bool| {
        let weight: Vec<f64> = (0..p.len())
            .map(|i| if on(i) && p.usable[i] { wbar[i] } else { 0.0 })
            .collect();
        let wb: Vec<f64> = weight.iter().zip(&b).map(|(w, b)| w * b).collect();
        let wbb: Vec<f64> = wb.iter().zip(&b).map(|(wb, b)| wb * b).collect();
        Prepared {
            wave_aa: p.wave_aa.clone(),
            flux: p.flux.clone(),
            weight,
            usable: p.usable.clone(),
            n_usable: p.n_usable,
            flux_ref: p.flux_ref,
            model,
            coarse: p.coarse.clone(),
            wb,
            wbb,
            held_out: None,
            info_cum: p.info_cum.clone(),
        }
    };
    let h = HeldOut {
        own: version(model.clone(), &held),
        cross: version(model, &|_| true),
        model_weight: model_w,
        smooth: smooth.clone(),
    };
    p.held_out = Some(Box::new(h));
    Ok(())
}

/// W² (km²/s²) of the peak of `dir`'s only bin at shift `e` (v_B − v_A, km/s), from r at
/// e and e ± h less the baseline at e ± L, e ± 2L (see the module docs); `None` when it cannot be
/// measured (a NaN r or a non-positive r − r̄ gives a NaN logarithm, which fails the test).
fn width2(dir: &Direction, e: f64, cfg: &PairConfig, buf: &mut Work) -> Option<f64> {
    let (h, l) = (cfg.width_step_kms, cfg.width_baseline_kms);
    buf.forget();
    let mut r = |dv: f64| dir.r_bin(0, dv, false, buf, cfg.min_pixels);
    let base = 0.25 * (r(e - 2.0 * l) + r(e - l) + r(e + l) + r(e + 2.0 * l));
    let ln_r = [e - h, e, e + h].map(|dv| (r(dv) - base).ln());
    let curv = 2.0 * ln_r[1] - ln_r[0] - ln_r[2];
    (ln_r[1] > ln_r[0] && ln_r[1] > ln_r[2] && curv > 0.0).then(|| h * h / curv)
}

/// The smallest broadening t (km²/s²) of [`broadened`] by which a direction's slope
/// dW²/dt is measured: about (100 km/s)², 1.45 MaNGA pixels, so that the change of W² is
/// well above its noise even when the pair's first estimate is near 0.
pub const MIN_CALIBRATION_KMS2: f64 = 10_000.0;

/// Half-width of the Gaussian of [`broadened`] in its standard deviations (the kernel is
/// 3.7e-6 of its peak there).
const BROADEN_TRUNC: f64 = 5.0;

/// `h`'s held-out cross version with its model broadened by a Gaussian of variance `t_kms2`
/// (km²/s²) in ln λ: the held-out model, evaluated at every pixel (at a held-out one it is
/// the interpolation of its neighbours, free of that pixel's noise), is convolved with the
/// Gaussian sampled at the pixels (each weighted by its coverage and its width in ln λ,
/// renormalised at every pixel) and smoothed again as the held-out model, with its weights.
/// On every pixel of a log-uniform grid the kernel is the same sampled Gaussian, whose
/// variance is t to 1e-6 for t ≥ [`MIN_CALIBRATION_KMS2`] (1.45 pixels; a convolution of the
/// raw flux over the two thirds of the pixels the model uses would have a variance of 0.95 t
/// to 1.09 t by the pixel's phase). The held-out pixels' noise stays out of it, so its
/// self-correlation with `h.own` still has independent noise in model and target. `None`
/// when the model cannot be smoothed.
fn broadened(h: &HeldOut, t_kms2: f64) -> Option<Prepared> {
    let p = &h.cross;
    let n = p.len();
    let grid = p.grid();
    let (mut m, mut cov) = (vec![0.0; n], vec![0.0; n]);
    if grid.uniform {
        p.model.eval_u_uniform(0.0, 1.0, &mut m, &mut cov);
    } else {
        p.model.eval_u_increasing(&grid.u, &mut m, &mut cov);
    }
    let s = t_kms2.sqrt() / C_KMS;
    let ln: Vec<f64> = (0..n).map(|i| grid.ln_of(i)).collect();
    let used: Vec<f64> = (0..n)
        .map(|i| {
            let c = if m[i].is_finite() {
                cov[i].max(0.0)
            } else {
                0.0
            };
            c * 0.5 * (ln[(i + 1).min(n - 1)] - ln[i.saturating_sub(1)])
        })
        .collect();
    let mut flux = p.flux.clone();
    let (mut lo, mut hi) = (0, 0);
    for i in 0..n {
        while ln[lo] < ln[i] - BROADEN_TRUNC * s {
            lo += 1;
        }
        while hi < n && ln[hi] <= ln[i] + BROADEN_TRUNC * s {
            hi += 1;
        }
        let (mut sw, mut swm) = (0.0, 0.0);
        for j in lo..hi {
            if used[j] > 0.0 {
                let d = (ln[j] - ln[i]) / s;
                let w = used[j] * (-0.5 * d * d).exp();
                sw += w;
                swm += w * m[j];
            }
        }
        if sw > 0.0 {
            flux[i] = swm / sw;
        }
    }
    let model = SmoothModel::build(grid.clone(), &flux, &h.model_weight, &h.smooth).ok()?;
    Some(Prepared { model, ..p.clone() })
}

/// One direction of a pair for the widths: `src`'s model against the `other` spectrum's raw
/// pixels (W², the pair's peak) and against its own held-out pixels (the self-correlation).
struct Side<'a> {
    src: &'a HeldOut,
    other: &'a HeldOut,
    /// +1 for AB (A smoothed), −1 for BA.
    sign: f64,
    /// λ scale of the bin limits (B frame) into the other spectrum's and the source's own frame.
    scale_other: f64,
    scale_own: f64,
}

impl Side<'_> {
    /// W² (km²/s²) of bin `lo_aa..hi_aa` with `model` (the source's held-out model or a
    /// broadened one) as the smoothed spectrum: against the other spectrum at shift `e`
    /// (`own` false) or of the self-correlation (`own` true, at shift 0).
    fn width(
        &self,
        model: &Prepared,
        (lo_aa, hi_aa, last): (f64, f64, bool),
        e: f64,
        own: bool,
        cfg: &PairConfig,
        buf: &mut Work,
    ) -> Option<f64> {
        let (tgt, sign, scale, at) = if own {
            (&self.src.own, 1.0, self.scale_own, 0.0)
        } else {
            (&self.other.cross, self.sign, self.scale_other, e)
        };
        let dir = Direction::new(
            model,
            tgt,
            sign,
            vec![tgt.pixel_range(lo_aa, hi_aa, scale, last)],
            None,
        );
        width2(&dir, at, cfg, buf)
    }

    /// σ_other² − σ_src² (km²/s²) by matching (see the module docs), from the bins
    /// (limits, shift e): the pooled value and the per-bin values. A width W² pooled over
    /// bins is h² over the mean of their curvatures h²/W². δ₀ = W²_other − W²_own, then δ₀ / k
    /// with k = dW²/dt of the width that the sign of δ₀ says is the narrower, measured by
    /// broadening the source's model by t = max(|pooled δ₀|, [`MIN_CALIBRATION_KMS2`]). Per
    /// bin `None` without all widths or with k ≤ 0; pooled `None` when no bin has them.
    fn deltas(
        &self,
        bins: &[((f64, f64, bool), f64)],
        cfg: &PairConfig,
        buf: &mut Work,
    ) -> (Option<f64>, Vec<Option<f64>>) {
        let none = (None, vec![None; bins.len()]);
        let w0: Vec<(Option<f64>, Option<f64>)> = bins
            .iter()
            .map(|&(lim, e)| {
                let m = &self.src.cross;
                (
                    self.width(m, lim, e, false, cfg, buf),
                    self.width(m, lim, e, true, cfg, buf),
                )
            })
            .collect();
        let h2 = cfg.width_step_kms * cfg.width_step_kms;
        // h² / mean of h²/W² over the bins where `pick` has a value.
        let pooled = |pick: &dyn Fn(usize) -> Option<f64>| {
            let c: Vec<f64> = (0..bins.len())
                .filter_map(|j| pick(j).map(|w| h2 / w))
                .collect();
            (!c.is_empty()).then(|| h2 * c.len() as f64 / c.iter().sum::<f64>())
        };
        let both = |j: usize| w0[j].0.is_some() && w0[j].1.is_some();
        let (Some(p0), Some(q0)) = (
            pooled(&|j| w0[j].0.filter(|_| both(j))),
            pooled(&|j| w0[j].1.filter(|_| both(j))),
        ) else {
            return none;
        };
        let d0 = p0 - q0;
        let t = d0.abs().max(MIN_CALIBRATION_KMS2);
        let Some(model) = broadened(self.src, t) else {
            return none;
        };
        // δ₀ > 0: the source is the narrower; its self-width, broadened, matches the pair's at
        // t = δ. δ₀ < 0: the other is; the pair's, broadened, matches the self's.
        let own = d0 > 0.0;
        let wt: Vec<Option<f64>> = bins
            .iter()
            .enumerate()
            .map(|(j, &(lim, e))| {
                if !both(j) {
                    return None;
                }
                self.width(&model, lim, e, own, cfg, buf)
            })
            .collect();
        let f0 = |j: usize| if own { w0[j].1 } else { w0[j].0 };
        let per_bin = (0..bins.len())
            .map(|j| {
                let k = (wt[j]? - f0(j)?) / t;
                let d0 = w0[j].0? - w0[j].1?;
                (k > 0.0).then_some(d0 / k)
            })
            .collect();
        let ok = |j: usize| wt[j].is_some();
        let k = match (pooled(&|j| wt[j]), pooled(&|j| f0(j).filter(|_| ok(j)))) {
            (Some(ft), Some(f0)) => (ft - f0) / t,
            _ => return none,
        };
        // The pooled δ₀ over the same bins as k.
        let (Some(p0), Some(q0)) = (
            pooled(&|j| w0[j].0.filter(|_| ok(j))),
            pooled(&|j| w0[j].1.filter(|_| ok(j))),
        ) else {
            return none;
        };
        ((k > 0.0).then(|| (p0 - q0) / k), per_bin)
    }
}

/// Fill `est`'s broadening fields (σ_B² − σ_A², see the module docs) from the widths of its
/// passing bins; `ha`, `hb` are the held-out versions of `a`, `b`. Leaves them NaN when not measured.
pub(super) fn measure(ha: &HeldOut, hb: &HeldOut, cfg: &PairConfig, est: &mut PairEstimate) {
    let mut buf = Work::new(ha.cross.len().max(hb.cross.len()));
    let scale_a = 1.0 / (1.0 + cfg.center_kms / C_KMS);
    let nb = est.bins.len();
    let bins: Vec<((f64, f64, bool), f64)> = est
        .bins
        .iter()
        .enumerate()
        .filter_map(|(j, bin)| match (bin.dv_ab_kms, bin.dv_ba_kms, bin.pass) {
            (Some(ab), Some(ba), true) => {
                Some(((bin.lo_aa, bin.hi_aa, j + 1 == nb), 0.5 * (ab - ba)))
            }
            _ => None,
        })
        .collect();
    let ab = Side {
        src: ha,
        other: hb,
        sign: 1.0,
        scale_other: 1.0,
        scale_own: scale_a,
    }
    .deltas(&bins, cfg, &mut buf);
    let ba = Side {
        src: hb,
        other: ha,
        sign: -1.0,
        scale_other: scale_a,
        scale_own: 1.0,
    }
    .deltas(&bins, cfg, &mut buf);
    let mut vals = Vec::with_capacity(2 * bins.len());
    let mut n_bins = 0;
    for (ab, ba) in ab.1.iter().zip(&ba.1) {
        if let (Some(ab), Some(ba)) = (ab, ba) {
            vals.push(*ab);
            vals.push(-ba);
            n_bins += 1;
        }
    }
    est.n_bins_width = n_bins;
    if n_bins < cfg.min_bins_pass.max(1) {
        return;
    }
    let k = vals.len() as f64;
    let m = vals.iter().sum::<f64>() / k;
    let var = vals.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (k - 1.0);
    let err = (var / n_bins as f64).sqrt();
    let (Some(d_ab), Some(d_ba)) = (ab.0, ba.0) else {
        return;
    };
    let value = 0.5 * (d_ab - d_ba);
    if err > 0.0 && err.is_finite() && value.is_finite() {
        est.dsigma2_kms2 = value;
        est.dsigma2_err_kms2 = err;
    }
}
