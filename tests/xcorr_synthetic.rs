//! The pairwise estimator on noiseless and noisy synthetic spectra with a known shift.
//!
//! The spectra are analytic (a smooth continuum times Gaussian absorption lines, evaluated
//! exactly at the redshifted wavelengths), on the MaNGA log grid (4563 pixels, log10 step
//! 1e-4 from 3621.596 Å), so the injected shift is exact.

use velmap::consts::C_KMS;
use velmap::smooth::{SmoothConfig, SmoothingKind};
use velmap::spectrum::lines::LineMask;
use velmap::xcorr::{estimate_pair, prepare, PairConfig};
use velmap::Spectrum;

mod common;
use common::spectra::{manga_grid, Lcg};

/// Lines (rest λ Å, σ Å, depth).
fn lines() -> Vec<(f64, f64, f64)> {
    let mut g = Lcg(12345);
    (0..260)
        .map(|_| {
            let l = 3400.0 + g.next() * 6800.0;
            let s = 1.5 + 3.0 * g.next();
            let d = 0.03 + 0.4 * g.next() * g.next();
            (l, s, d)
        })
        .collect()
}

/// Flux of the analytic spectrum at observed λ for velocity v (km/s).
fn flux_at(lam_obs: f64, v_kms: f64, ls: &[(f64, f64, f64)]) -> f64 {
    let lam = lam_obs / (1.0 + v_kms / C_KMS);
    let x = (lam - 6500.0) / 3000.0;
    let mut f = 1.0 + 0.3 * x - 0.2 * x * x;
    for &(l0, s, d) in ls {
        let t = (lam - l0) / s;
        if t.abs() < 8.0 {
            f *= 1.0 - d * (-0.5 * t * t).exp();
        }
    }
    f
}

/// Spectrum at velocity v with per-pixel S/N `snr` (ivar) and optional Gaussian noise.
fn spectrum(v_kms: f64, snr: f64, noise_seed: Option<u64>) -> Spectrum {
    let ls = lines();
    let wave = manga_grid();
    let mut g = Lcg(noise_seed.unwrap_or(1));
    let mut flux = Vec::with_capacity(wave.len());
    let mut ivar = Vec::with_capacity(wave.len());
    for &w in &wave {
        let f = flux_at(w, v_kms, &ls);
        let sig = f.abs().max(0.1) / snr;
        let mut val = f;
        if noise_seed.is_some() {
            // Box-Muller
            let (u1, u2) = (g.next().max(1e-300), g.next());
            val += sig * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
        }
        flux.push(val);
        ivar.push(1.0 / (sig * sig));
    }
    let n = wave.len();
    let mut good = vec![true; n];
    // A few bad pixels and a masked gap, as real data have.
    for i in 2000..2012 {
        good[i] = false;
    }
    good[3000] = false;
    Spectrum {
        wave_aa: wave,
        flux,
        ivar,
        good,
    }
}

fn run(va: f64, vb: f64, kind: SmoothingKind) -> velmap::xcorr::PairEstimate {
    let sc = SmoothConfig {
        kind,
        ..Default::default()
    };
    let a = prepare(&spectrum(va, 100.0, None), &sc, &LineMask::none()).unwrap();
    let b = prepare(&spectrum(vb, 100.0, None), &sc, &LineMask::none()).unwrap();
    estimate_pair(&a, &b, &PairConfig::default())
}

fn expected(va: f64, vb: f64) -> f64 {
    // λ_B/λ_A = (1 + vb/c)/(1 + va/c) = 1 + dv/c
    C_KMS * ((1.0 + vb / C_KMS) / (1.0 + va / C_KMS) - 1.0)
}

#[test]
fn noiseless_injected_shift_both_signs_iterative() {
    for &(va, vb) in &[
        (0.0, 137.3),
        (0.0, -211.7),
        (50.0, -95.4),
        (0.0, 12.6),
        (0.0, 0.0),
    ] {
        let e = run(va, vb, SmoothingKind::Iterative);
        let want = expected(va, vb);
        eprintln!("iterative {va} -> {vb}: {:?}", e);
        assert!(e.fit);
        assert_eq!(e.n_bins_pass, 4);
        for b in &e.bins {
            let ab = b.dv_ab_kms.unwrap();
            let ba = b.dv_ba_kms.unwrap();
            assert!(
                (ab - want).abs() < 1.0,
                "bin {}-{}: dv_ab {ab} vs {want}",
                b.lo_aa,
                b.hi_aa
            );
            assert!(
                (ba + want).abs() < 1.0,
                "bin {}-{}: dv_ba {ba} vs {}",
                b.lo_aa,
                b.hi_aa,
                -want
            );
        }
        assert!((e.dv_kms - want).abs() < 0.5, "dv {} vs {want}", e.dv_kms);
    }
}

#[test]
fn noiseless_injected_shift_both_signs_spline() {
    for &(va, vb) in &[(0.0, 137.3), (0.0, -211.7)] {
        let e = run(va, vb, SmoothingKind::Spline);
        let want = expected(va, vb);
        eprintln!("spline {va} -> {vb}: {:?}", e);
        assert!(e.fit);
        assert_eq!(e.n_bins_pass, 4);
        assert!((e.dv_kms - want).abs() < 1.0, "dv {} vs {want}", e.dv_kms);
    }
}

#[test]
fn peak_beyond_range_is_flagged_not_reported() {
    let e = run(0.0, 950.0, SmoothingKind::Iterative);
    assert!(!e.fit);
    assert!(e.dv_kms.is_nan());
    assert!(e.bins.iter().all(|b| b.dv_ab_kms.is_none() && b.at_edge_ab));
    // A wider range finds it.
    let sc = SmoothConfig::default();
    let a = prepare(&spectrum(0.0, 100.0, None), &sc, &LineMask::none()).unwrap();
    let b = prepare(&spectrum(1500.0, 100.0, None), &sc, &LineMask::none()).unwrap();
    let e = estimate_pair(
        &a,
        &b,
        &PairConfig {
            center_kms: 1200.0,
            ..Default::default()
        },
    );
    assert!(e.fit && (e.dv_kms - 1500.0).abs() < 1.0, "{:?}", e);
}

#[test]
fn noisy_pair_is_unbiased() {
    // S/N 20 per pixel on both: the estimate is within a few sigma of the truth.
    let sc = SmoothConfig::default();
    let mut errs = Vec::new();
    for seed in 0..6u64 {
        let a = prepare(
            &spectrum(0.0, 20.0, Some(100 + seed)),
            &sc,
            &LineMask::none(),
        )
        .unwrap();
        let b = prepare(
            &spectrum(160.0, 20.0, Some(200 + seed)),
            &sc,
            &LineMask::none(),
        )
        .unwrap();
        let e = estimate_pair(&a, &b, &PairConfig::default());
        assert!(e.fit, "{e:?}");
        errs.push(e.dv_kms - 160.0);
    }
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    eprintln!("noisy errors {errs:?}");
    assert!(mean.abs() < 3.0, "mean error {mean}");
}

#[test]
fn no_pixel_locking_over_fractional_shifts() {
    // Shifts in tenths of a pixel (69.03 km/s) over two pixels, with the default line mask
    // cutting gaps into both spectra: the error of the pair estimate stays below 0.5 km/s and
    // shows no pull towards whole pixels (the errors vary smoothly with the shift).
    let px = C_KMS * ((1e-4 * std::f64::consts::LN_10).exp() - 1.0);
    let mask = LineMask::new(0.0, 450.0);
    for kind in [SmoothingKind::Iterative, SmoothingKind::Spline] {
        let sc = SmoothConfig {
            kind,
            ..Default::default()
        };
        let a = prepare(&spectrum(0.0, 100.0, None), &sc, &mask).unwrap();
        let mut worst_bin: f64 = 0.0;
        let mut worst: f64 = 0.0;
        for k in 1..=20 {
            let v = px * k as f64 / 10.0;
            let b = prepare(&spectrum(v, 100.0, None), &sc, &mask).unwrap();
            let e = estimate_pair(&a, &b, &PairConfig::default());
            assert!(e.fit);
            worst = worst.max((e.dv_kms - v).abs());
            let errs: Vec<String> = e
                .bins
                .iter()
                .map(|b| {
                    format!(
                        "{:+.2}/{:+.2}",
                        b.dv_ab_kms.unwrap() - v,
                        b.dv_ba_kms.unwrap() + v
                    )
                })
                .collect();
            eprintln!("{kind} k={k}: {}", errs.join(" "));
            for bin in &e.bins {
                worst_bin = worst_bin.max((bin.dv_ab_kms.unwrap() - v).abs());
                worst_bin = worst_bin.max((bin.dv_ba_kms.unwrap() + v).abs());
            }
        }
        eprintln!("{kind}: worst pair error {worst:.3} km/s, worst bin error {worst_bin:.3} km/s");
        assert!(worst < 0.5, "{kind}: {worst}");
        // Single directions carry an offset that the mirror cancels (the smoothed spectrum's
        // line shapes near a masked gap): the mean above is the estimate.
        let bin_tol = if kind == SmoothingKind::Iterative {
            1.0
        } else {
            2.5
        };
        assert!(worst_bin < bin_tol, "{kind}: {worst_bin}");
    }
}

#[test]
fn prepare_and_pair_are_fast() {
    // Not a benchmark, a guard: one prepare and one pair stay in the millisecond range.
    let s = spectrum(0.0, 30.0, Some(5));
    let t = spectrum(100.0, 30.0, Some(6));
    for kind in [SmoothingKind::Iterative, SmoothingKind::Spline] {
        let sc = SmoothConfig {
            kind,
            ..Default::default()
        };
        let t0 = std::time::Instant::now();
        let a = prepare(&s, &sc, &LineMask::none()).unwrap();
        let b = prepare(&t, &sc, &LineMask::none()).unwrap();
        let t1 = std::time::Instant::now();
        let n = 10;
        for _ in 0..n {
            let e = estimate_pair(&a, &b, &PairConfig::default());
            assert!(e.fit);
        }
        let t2 = std::time::Instant::now();
        let prep_ms = (t1 - t0).as_secs_f64() * 1e3 / 2.0;
        let pair_ms = (t2 - t1).as_secs_f64() * 1e3 / n as f64;
        eprintln!("{kind}: prepare {prep_ms:.2} ms, pair {pair_ms:.2} ms");
        assert!(pair_ms < 100.0 && prep_ms < 100.0);
    }
}
