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
//! mirror W_BA² − W_BB² = σ_A² − σ_B².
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
//! Known limit (docs/method.md, "Relative broadening"): the self-width from a third of the
//! pixels is noisy at realistic line contrasts, and W² = h²/curvature is convex in the
//! curvature, so it reads high on average; the reference's one draw offsets a whole map.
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
//! In every bin that passes the velocity criterion and has all four widths, two estimates:
//! W_AB² − W_AA² and W_BB² − W_BA². `dsigma2_kms2` is their mean over the bins; with `n` such
//! bins, its error `dsigma2_err_kms2` is the standard deviation of the 2n values (divisor
//! 2n − 1) over √n (the bins are independent, a bin's two directions share its lines). It is
//! set only when at least `min_bins_pass` bins have widths and the error is positive.

use super::pair::range_for;
use super::search::{Direction, Work};
use super::{PairConfig, PairEstimate, Prepared};
use crate::consts::C_KMS;
use crate::smooth::{continuum, SmoothConfig, SmoothModel};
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
            coarse_l: p.coarse_l.clone(),
            coarse_r: p.coarse_r.clone(),
            usable_px: p.usable_px.clone(),
            wb,
            wbb,
            held_out: None,
        }
    };
    let h = HeldOut {
        own: version(model.clone(), &held),
        cross: version(model, &|_| true),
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

/// Fill `est`'s broadening fields (σ_B² − σ_A², see the module docs) from the widths of its
/// passing bins; `ha`, `hb` are the held-out versions of `a`, `b`. Leaves them NaN when not measured.
pub(super) fn measure(ha: &HeldOut, hb: &HeldOut, cfg: &PairConfig, est: &mut PairEstimate) {
    let mut buf = Work::new(ha.cross.len().max(hb.cross.len()));
    let scale_a = 1.0 / (1.0 + cfg.center_kms / C_KMS);
    let nb = est.bins.len();
    let mut vals = Vec::with_capacity(2 * nb);
    let mut n_bins = 0;
    for (j, bin) in est.bins.iter().enumerate() {
        let (Some(ab), Some(ba), true) = (bin.dv_ab_kms, bin.dv_ba_kms, bin.pass) else {
            continue;
        };
        let e = 0.5 * (ab - ba);
        let last = j + 1 == nb;
        let on =
            |tgt: &Prepared, scale: f64| vec![range_for(tgt, bin.lo_aa, bin.hi_aa, scale, last)];
        let mut w = |src: &Prepared, tgt: &Prepared, sign: f64, scale: f64, at: f64| {
            let dir = Direction::new(src, tgt, sign, on(tgt, scale));
            width2(&dir, at, cfg, &mut buf)
        };
        let w = [
            w(&ha.cross, &hb.cross, 1.0, 1.0, e),
            w(&ha.cross, &ha.own, 1.0, scale_a, 0.0),
            w(&hb.cross, &ha.cross, -1.0, scale_a, e),
            w(&hb.cross, &hb.own, 1.0, 1.0, 0.0),
        ];
        if let [Some(w_ab), Some(w_aa), Some(w_ba), Some(w_bb)] = w {
            vals.push(w_ab - w_aa);
            vals.push(w_bb - w_ba);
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
    if err > 0.0 && err.is_finite() && m.is_finite() {
        est.dsigma2_kms2 = m;
        est.dsigma2_err_kms2 = err;
    }
}
