//! The relative broadening σ_B² − σ_A² of a pair (`velmap::xcorr` stage 5, Tonry & Davis 1979)
//! on analytic spectra of known LOSVD widths.
//!
//! The spectra are a smooth continuum times Gaussian absorption lines on the MaNGA log grid
//! (4563 pixels, log10 step 1e-4 from 3621.596 Å). Every line has the same intrinsic width
//! s = 70 km/s (about MaNGA's instrumental σ) and is broadened by the LOSVD σ to
//! √(s² + σ²), so the peak widths are exactly those of the theory: W_AB² − W_AA² = σ_B² − σ_A².
//!
//! # Tolerances (derived, not fitted)
//!
//! Noiseless, what remains is what the estimator's model of a peak leaves out:
//! - the three-point parabola in ln r reads a non-Gaussian peak's width with a relative error
//!   of about κ₄ h² / (12 W⁶) (κ₄ the peak's fourth cumulant, h = 200 km/s): the smoother's
//!   response is close to a δ for lines of ≥ 1.5 pixels (its transfer function is 1 to
//!   O(f²²)), so κ₄ comes from the line blends and the baseline's residual, ≲ 0.02 W⁴, i.e.
//!   ≲ 1 % of W² per width, 400–700 km²/s² on one width of the widest pairs and partly
//!   cancelling between W_AB and W_AA;
//! - the baseline's residual from the continuum division (without it W² reads 9 % narrow,
//!   see the module docs of `velmap::xcorr` stage 5) is a further ~1–2 % of the difference.
//!
//! - the matching's calibration (`velmap::xcorr` stage 5: δ₀ / k, k = dW²/dt read by broadening
//!   the held-out model by a known Gaussian): on these spectra it reads |σ_B² − σ_A²| 3–5 % low
//!   noiseless (2–4 % with uniform weights). This term is measured, not derived: its likeliest
//!   source is the held-out model's representation of lines of 1.3–1.5 pixels (σ_A = 60–80
//!   km/s on 70 km/s lines), which a broadened model represents better; on realistic-disc at
//!   S/N 1000 with one population (MaStar lines, a true LOSVD convolution) the slope is 1.00.
//!
//! So the noiseless tolerance is 500 km²/s² plus 6 % of |σ_B² − σ_A²| (1466 km²/s² for
//! 150² − 80² = 16100, 2228 for 180² − 60² = 28800, 500 for equal widths).
//!
//! With noise the estimate must agree with the truth within its own error: over 12 noise
//! realisations at S/N 30 per pixel, the mean within 3 standard errors of the mean plus the
//! noiseless tolerance, and the reported errors within a factor 2 of the realisations'
//! scatter (their rms against the scatter's standard deviation).

use velmap::consts::C_KMS;
use velmap::smooth::SmoothConfig;
use velmap::spectrum::lines::LineMask;
use velmap::xcorr::{attach_held_out, estimate_pair, prepare, PairConfig, PairEstimate, Prepared};
use velmap::Spectrum;

mod common;
use common::spectra::{manga_grid, Lcg};

/// Instrumental (intrinsic) σ of every line, km/s.
const S_KMS: f64 = 70.0;

/// Lines (rest λ Å, depth).
fn lines() -> Vec<(f64, f64)> {
    let mut g = Lcg(12345);
    (0..260)
        .map(|_| (3400.0 + g.next() * 6800.0, 0.03 + 0.4 * g.next() * g.next()))
        .collect()
}

/// A spectrum at velocity `v_kms` with LOSVD σ `sigma_kms`, S/N `snr` per pixel, and noise
/// from `seed` (none when `None`).
fn spectrum(v_kms: f64, sigma_kms: f64, snr: f64, seed: Option<u64>) -> Spectrum {
    let ls = lines();
    let wave = manga_grid();
    let width = (S_KMS * S_KMS + sigma_kms * sigma_kms).sqrt() / C_KMS;
    let mut g = Lcg(seed.unwrap_or(1));
    let (mut flux, mut ivar) = (Vec::new(), Vec::new());
    for &w in &wave {
        let lam = w / (1.0 + v_kms / C_KMS);
        let x = (lam - 6500.0) / 3000.0;
        let mut f = 1.0 + 0.3 * x - 0.2 * x * x;
        for &(l0, d) in &ls {
            let t = (lam - l0) / (l0 * width);
            if t.abs() < 8.0 {
                f *= 1.0 - d * (-0.5 * t * t).exp();
            }
        }
        // σ ∝ flux: the weights 1/σ² are larger in line cores (see WEIGHT_SMOOTH_PIX).
        let sig = f / snr;
        flux.push(f + if seed.is_some() { sig * g.gauss() } else { 0.0 });
        ivar.push(1.0 / (sig * sig));
    }
    let good = vec![true; wave.len()];
    Spectrum {
        wave_aa: wave,
        flux,
        ivar,
        good,
    }
}

fn prepared(spec: &Spectrum) -> Prepared {
    let sc = SmoothConfig::default();
    let mut p = prepare(spec, &sc, &LineMask::none()).unwrap();
    attach_held_out(&mut p, &sc).unwrap();
    p
}

fn pair(sa: f64, sb: f64, snr: f64, seed: Option<u64>) -> PairEstimate {
    let a = prepared(&spectrum(0.0, sa, snr, seed.map(|s| 2 * s)));
    let b = prepared(&spectrum(123.4, sb, snr, seed.map(|s| 2 * s + 1)));
    estimate_pair(&a, &b, &on())
}

/// The estimator's defaults with the broadening on.
fn on() -> PairConfig {
    PairConfig {
        broadening: true,
        ..PairConfig::default()
    }
}

/// Noiseless tolerance for a true difference `d`, km²/s² (see the module docs).
fn tol_noiseless(d: f64) -> f64 {
    500.0 + 0.06 * d.abs()
}

#[test]
fn noiseless_widths_give_the_difference_of_sigma2() {
    for &(sa, sb) in &[(80.0, 150.0), (150.0, 80.0), (120.0, 120.0), (60.0, 180.0)] {
        let e = pair(sa, sb, 30.0, None);
        let want = sb * sb - sa * sa;
        eprintln!(
            "σ_A {sa} σ_B {sb}: dσ² {:.1} ± {:.1} (want {want}), {} bins",
            e.dsigma2_kms2, e.dsigma2_err_kms2, e.n_bins_width
        );
        assert!(e.fit && e.n_bins_width == 4);
        assert!(
            (e.dsigma2_kms2 - want).abs() < tol_noiseless(want),
            "σ_A {sa} σ_B {sb}: {} vs {want}",
            e.dsigma2_kms2
        );
    }
}

#[test]
fn noisy_widths_agree_within_their_errors() {
    for &(sa, sb) in &[(80.0, 150.0), (150.0, 80.0), (120.0, 120.0)] {
        let want = sb * sb - sa * sa;
        let es: Vec<PairEstimate> = (0..12).map(|s| pair(sa, sb, 30.0, Some(s + 7))).collect();
        assert!(es.iter().all(|e| e.dsigma2_kms2.is_finite()));
        let d: Vec<f64> = es.iter().map(|e| e.dsigma2_kms2).collect();
        let n = d.len() as f64;
        let mean = d.iter().sum::<f64>() / n;
        let sd = (d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        let rms_err = (es.iter().map(|e| e.dsigma2_err_kms2.powi(2)).sum::<f64>() / n).sqrt();
        eprintln!(
            "σ_A {sa} σ_B {sb}: mean {mean:.1} (want {want}), scatter {sd:.1}, reported error rms {rms_err:.1}"
        );
        assert!(
            (mean - want).abs() < 3.0 * sd / n.sqrt() + tol_noiseless(want),
            "mean {mean} vs {want} (scatter {sd})"
        );
        assert!(
            rms_err > 0.5 * sd && rms_err < 2.0 * sd,
            "reported errors {rms_err} vs scatter {sd}"
        );
    }
}

#[test]
fn no_held_out_no_broadening_and_the_same_velocity() {
    let sa = spectrum(0.0, 80.0, 30.0, Some(3));
    let sb = spectrum(123.4, 150.0, 30.0, Some(4));
    let sc = SmoothConfig::default();
    let (a, b) = (
        prepare(&sa, &sc, &LineMask::none()).unwrap(),
        prepare(&sb, &sc, &LineMask::none()).unwrap(),
    );
    let plain = estimate_pair(&a, &b, &on());
    assert!(plain.dsigma2_kms2.is_nan() && plain.n_bins_width == 0);
    let with = estimate_pair(&prepared(&sa), &prepared(&sb), &on());
    assert!(with.dsigma2_kms2.is_finite());
    // Off by default: held-out versions alone do not turn it on.
    let off = estimate_pair(&prepared(&sa), &prepared(&sb), &PairConfig::default());
    assert!(off.dsigma2_kms2.is_nan() && off.n_bins_width == 0);
    // The velocity is bit-identical with and without the broadening.
    assert_eq!(plain.dv_kms.to_bits(), with.dv_kms.to_bits());
    assert_eq!(plain.bins, with.bins);
}

/// The widths' settings are checked only when the broadening is measured: a narrow search
/// range (the paper's estimator, broadening off) stays valid; with the broadening on, a
/// width step beyond the range is refused in one sentence.
#[test]
fn width_settings_are_checked_only_with_the_broadening() {
    let narrow = PairConfig {
        range_kms: 50.0,
        ..PairConfig::default()
    };
    assert!(!narrow.broadening);
    narrow.validate().unwrap();
    let e = PairConfig {
        broadening: true,
        ..narrow
    }
    .validate()
    .unwrap_err()
    .to_string();
    assert!(e.contains("width step"), "{e}");
}
