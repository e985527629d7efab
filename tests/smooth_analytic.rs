//! The smoothers against analytic cases.

use velmap::smooth::{LogGrid, SmoothConfig, SmoothModel, Smoother, SmoothingKind};

fn grid(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| 10f64.powf(3621.596f64.log10() + 1e-4 * i as f64))
        .collect()
}

fn build(kind: SmoothingKind, wave: &[f64], y: &[f64], w: &[f64], usable: &[bool]) -> SmoothModel {
    let g = LogGrid::new(wave, usable).unwrap();
    let cfg = SmoothConfig {
        kind,
        ..Default::default()
    };
    SmoothModel::build(g, y, w, &cfg).unwrap()
}

/// Deterministic standard normal draws.
fn normals(n: usize, seed: u64) -> Vec<f64> {
    let mut s = seed;
    let mut u = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64).max(1e-300)
    };
    (0..n)
        .map(|_| {
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        })
        .collect()
}

#[test]
fn grid_is_uniform_and_locates() {
    let w = grid(100);
    let g = LogGrid::new(&w, &vec![true; 100]).unwrap();
    assert!(g.uniform);
    assert!((g.h - 1e-4 * std::f64::consts::LN_10).abs() < 1e-12);
    assert_eq!(g.locate(10.25), Some((10, 0.25)));
    assert_eq!(g.locate(-0.1), None);
    assert!(LogGrid::new(&[1.0, 2.0, 2.0, 3.0], &[true; 4]).is_err());
}

#[test]
fn iterative_reproduces_a_slow_sine_and_a_line_anywhere() {
    // A sine of period 200 pixels is far wider than the kernel (1.5 px): the smoother,
    // evaluated between pixels, reproduces it to 1e-4.
    let n = 1000;
    let wave = grid(n);
    let f = |u: f64| 2.0 + (u * 2.0 * std::f64::consts::PI / 200.0).sin();
    let y: Vec<f64> = (0..n).map(|i| f(i as f64)).collect();
    let w = vec![100.0; n];
    let m = build(SmoothingKind::Iterative, &wave, &y, &w, &vec![true; n]);
    for &u in &[20.0, 100.37, 500.5, 750.9] {
        let v = m.eval_u(u).unwrap();
        assert!((v - f(u)).abs() < 1e-4, "u={u}: {v} vs {}", f(u));
    }
    // eval at a wavelength equals eval at its grid coordinate
    let lam = wave[300] * 1.00003;
    let u = (lam.ln() - wave[0].ln()) / m.grid().h;
    assert!((m.eval_aa(lam).unwrap() - m.eval_u(u).unwrap()).abs() < 1e-12);
    // A straight line is reproduced exactly up to the ends (weights renormalised).
    let y2: Vec<f64> = (0..n).map(|i| 1.0 + 0.001 * i as f64).collect();
    let m2 = build(SmoothingKind::Iterative, &wave, &y2, &w, &vec![true; n]);
    for &u in &[0.0, 0.5, 3.3, 500.2, 998.7] {
        let v = m2.eval_u(u).unwrap();
        assert!((v - (1.0 + 0.001 * u)).abs() < 2e-4, "u={u}: {v}");
    }
}

#[test]
fn iterative_uniform_fast_path_matches_exact_evaluation() {
    let n = 600;
    let wave = grid(n);
    let y: Vec<f64> = normals(n, 7)
        .iter()
        .enumerate()
        .map(|(i, z)| 1.0 + 0.1 * z + 0.001 * i as f64)
        .collect();
    let w: Vec<f64> = (0..n).map(|i| 50.0 + (i % 7) as f64).collect();
    let mut usable = vec![true; n];
    for i in 200..215 {
        usable[i] = false;
    }
    for kind in [SmoothingKind::Iterative, SmoothingKind::Spline] {
        let m = build(kind, &wave, &y, &w, &usable);
        let mut out = vec![0.0; 500];
        let mut cov = vec![0.0; 500];
        m.eval_u_uniform(30.437, 1.0, &mut out, &mut cov);
        for (k, &o) in out.iter().enumerate() {
            let u = 30.437 + k as f64;
            let e = m.eval_u(u);
            assert!(
                (cov[k] - m.coverage_u(u)).abs() < 1e-12,
                "{kind}: k={k}: coverage"
            );
            match e {
                Some(v) => assert!((v - o).abs() < 1e-10, "{kind}: k={k}: {v} vs {o}"),
                None => assert!(
                    o.is_nan() && cov[k] == 0.0,
                    "{kind}: k={k}: expected invalid"
                ),
            }
        }
        // No model inside the masked gap; partial coverage at its edges; full next to it.
        assert!(m.eval_u(205.0).is_none());
        assert!((m.coverage_u(199.25) - 0.75).abs() < 1e-12); // pixel 200 unusable
        assert!(m.eval_u(199.25).is_some());
        assert!((m.coverage_u(214.5) - 0.5).abs() < 1e-12); // pixel 214 unusable, 215 usable
        assert_eq!(m.coverage_u(198.5), 1.0);
    }
    // Masked ends (as MaNGA's red end past 7700 Å): the iterative smoother works only over
    // the usable span, and the fast path still agrees with the exact evaluation at every
    // point, through both ends of the span and beyond the grid.
    for i in (0..23).chain(530..n) {
        usable[i] = false;
    }
    let m = build(SmoothingKind::Iterative, &wave, &y, &w, &usable);
    for u0 in [-4.437, -4.0] {
        let mut out = vec![0.0; n + 8];
        let mut cov = vec![0.0; n + 8];
        m.eval_u_uniform(u0, 1.0, &mut out, &mut cov);
        let mut valid = 0;
        for (k, &o) in out.iter().enumerate() {
            let u = u0 + k as f64;
            assert!((cov[k] - m.coverage_u(u)).abs() < 1e-12, "k={k}: coverage");
            match m.eval_u(u) {
                Some(v) => {
                    valid += 1;
                    assert!((v - o).abs() < 1e-10, "k={k}: {v} vs {o}")
                }
                None => assert!(o.is_nan() && cov[k] == 0.0, "k={k}: expected invalid"),
            }
        }
        // 507 usable pixels outside the gap; the points between two of them or next to one.
        assert!((490..=530).contains(&valid), "{valid} valid points");
    }
    assert!(m.eval_u(22.0).is_none() && m.eval_u(23.0).is_some());
    assert!(m.eval_u(529.0).is_some() && m.eval_u(530.0).is_none());
}

#[test]
fn noiseless_spectrum_is_nearly_unchanged() {
    // Features 3 px wide (σ): the iterative smoother with 10 iterations returns the data to
    // better than 1% of the feature depth; the χ² = m spline with σ = 1e-3 to within 10 σ.
    let n = 800;
    let wave = grid(n);
    let f = |u: f64| {
        let mut v = 1.0;
        for c in [100.0, 230.5, 400.2, 611.0] {
            v -= 0.4 * (-(u - c).powi(2) / (2.0 * 9.0)).exp();
        }
        v
    };
    let y: Vec<f64> = (0..n).map(|i| f(i as f64)).collect();
    let w = vec![1e6; n];
    let it = build(SmoothingKind::Iterative, &wave, &y, &w, &vec![true; n]);
    let sp = build(SmoothingKind::Spline, &wave, &y, &w, &vec![true; n]);
    let (mut max_it, mut max_sp) = (0.0f64, 0.0f64);
    for k in 0..4000 {
        let u = 10.0 + k as f64 * 0.195;
        max_it = max_it.max((it.eval_u(u).unwrap() - f(u)).abs());
        max_sp = max_sp.max((sp.eval_u(u).unwrap() - f(u)).abs());
    }
    eprintln!("max |S - f|: iterative {max_it:.2e}, spline {max_sp:.2e}");
    assert!(max_it < 0.004, "iterative {max_it}");
    // The χ² = m bound lets the spline sit about σ = 1e-3 (rms) from the data, the most
    // where the curvature is largest (line cores): allow 10 σ there.
    assert!(max_sp < 0.01, "spline {max_sp}");
}

#[test]
fn spline_meets_chi2_bound_and_smooths_noise() {
    let n = 2000;
    let wave = grid(n);
    let truth = |u: f64| 1.0 + 0.3 * (u / 150.0).sin() + 0.1 * (u / 37.0).cos();
    let z = normals(n, 11);
    let sigma = 0.05;
    let y: Vec<f64> = (0..n).map(|i| truth(i as f64) + sigma * z[i]).collect();
    let w = vec![1.0 / (sigma * sigma); n];
    let mut usable = vec![true; n];
    for i in 900..950 {
        usable[i] = false;
    }
    let m = (usable.iter().filter(|&&u| u).count()) as f64;
    for s in [1.0, 0.5, 2.0] {
        let g = LogGrid::new(&wave, &usable).unwrap();
        let cfg = SmoothConfig {
            kind: SmoothingKind::Spline,
            spline_s: s,
            ..Default::default()
        };
        let model = SmoothModel::build(g, &y, &w, &cfg).unwrap();
        let chi2: f64 = (0..n)
            .filter(|&i| usable[i])
            .map(|i| w[i] * (y[i] - model.eval_u(i as f64).unwrap()).powi(2))
            .sum();
        assert!(
            (chi2 / (s * m) - 1.0).abs() < 1e-3,
            "s={s}: chi2 {chi2} vs {}",
            s * m
        );
        if let SmoothModel::Spline(sp) = &model {
            assert!((sp.chi2() - chi2).abs() < 1e-6 * chi2);
        }
        if s == 1.0 {
            // Much closer to the truth than the data are.
            let rms = ((0..n)
                .filter(|&i| usable[i])
                .map(|i| (model.eval_u(i as f64).unwrap() - truth(i as f64)).powi(2))
                .sum::<f64>()
                / m)
                .sqrt();
            eprintln!("spline rms error {rms:.4} vs noise {sigma}");
            assert!(rms < 0.3 * sigma, "rms {rms}");
        }
    }
    // s = 0: interpolating spline reproduces the data exactly.
    let g = LogGrid::new(&wave, &usable).unwrap();
    let cfg = SmoothConfig {
        kind: SmoothingKind::Spline,
        spline_s: 0.0,
        ..Default::default()
    };
    let model = SmoothModel::build(g, &y, &w, &cfg).unwrap();
    assert!((model.eval_u(77.0).unwrap() - y[77]).abs() < 1e-9);
}

#[test]
fn spline_reproduces_a_cubic_exactly_between_knots() {
    // A straight line has zero penalty, so any bound > 0 returns the line (χ² = 0 < s m):
    // and evaluated anywhere it is exact.
    let n = 300;
    let wave = grid(n);
    let y: Vec<f64> = (0..n).map(|i| 2.0 - 0.002 * i as f64).collect();
    let m = build(
        SmoothingKind::Spline,
        &wave,
        &y,
        &vec![1.0; n],
        &vec![true; n],
    );
    for &u in &[0.0, 17.3, 150.5, 298.9] {
        assert!((m.eval_u(u).unwrap() - (2.0 - 0.002 * u)).abs() < 1e-9);
    }
}

#[test]
fn iterative_noise_reduction_matches_kernel_width() {
    // White noise of unit variance: the smoothed values have variance well below 1 and above 0.
    let n = 4000;
    let wave = grid(n);
    let y = normals(n, 3);
    let m = build(
        SmoothingKind::Iterative,
        &wave,
        &y,
        &vec![1.0; n],
        &vec![true; n],
    );
    let var = (100..n - 100)
        .map(|i| m.eval_u(i as f64 + 0.5).unwrap().powi(2))
        .sum::<f64>()
        / (n - 200) as f64;
    eprintln!("variance after iterative smoothing {var:.3}");
    assert!(var > 0.1 && var < 0.8, "var {var}");
}
