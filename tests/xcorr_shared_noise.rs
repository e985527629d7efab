//! Noise shared by the two spectra of a pair pulls the estimate towards zero shift, and the
//! shared-noise term removes the pull (docs/method.md, "Noise shared by the two spectra").
//!
//! Two spectra of one bundled MaStar SSP with σ = 200 km/s LOSVDs, the second shifted by the
//! mock's rotation; per realisation, noise at S/N 4 per pixel of which a fraction ρ = 0.3 is
//! common to both (n_A = √ρ z₀ + √(1−ρ) z₁, n_B = √ρ z₀ + √(1−ρ) z₂, as two MaNGA spaxels
//! about 3 spaxels apart share). Over the realisations, the estimate without the term is
//! pulled well towards 0 (the shared noise peaks at zero shift in every bin); with it, the
//! mean error is within 3 standard errors of zero.
mod common;

use common::spectra::{gaussian_pair, Lcg};
use velmap::mock::{load_mock, MockModel};
use velmap::smooth::{EquivalentKernel, SmoothConfig};
use velmap::spectrum::lines::{LineMask, LineMaskConfig};
use velmap::xcorr::{estimate_pair, estimate_pair_shared, prepare, PairConfig, SharedNoise};

const RHO: f64 = 0.3;
const SNR: f64 = 4.0;
const REALISATIONS: usize = 80;

#[test]
fn shared_noise_pulls_towards_zero_and_the_term_removes_the_pull() {
    let (clean, truth, redshift) = gaussian_pair(200.0);
    assert!(
        truth.abs() > 100.0,
        "the pair's true difference is {truth} km/s"
    );
    let sigma: Vec<f64> = clean
        .iter()
        .map(|s| {
            let mut f = s.flux.clone();
            f.sort_by(f64::total_cmp);
            f[f.len() / 2] / SNR
        })
        .collect();
    let mask = LineMask::with_config(redshift, &LineMaskConfig::default());
    let smooth = SmoothConfig::default();
    let kernel = EquivalentKernel::of(&smooth).unwrap().unwrap();
    let pair = PairConfig::default();
    let shared = SharedNoise {
        rho: RHO,
        kernel: &kernel,
    };
    let mut rng = Lcg(20261224);
    let (mut plain, mut corrected) = (Vec::new(), Vec::new());
    for _ in 0..REALISATIONS {
        let n = clean[0].flux.len();
        let common: Vec<f64> = (0..n).map(|_| rng.gauss()).collect();
        let noisy: Vec<_> = clean
            .iter()
            .zip(&sigma)
            .map(|(s, &sg)| {
                let mut s = s.clone();
                for (f, z0) in s.flux.iter_mut().zip(&common) {
                    *f += sg * (RHO.sqrt() * z0 + (1.0 - RHO).sqrt() * rng.gauss());
                }
                s.ivar = vec![1.0 / (sg * sg); n];
                s
            })
            .collect();
        let a = prepare(&noisy[0], &smooth, &mask).unwrap();
        let b = prepare(&noisy[1], &smooth, &mask).unwrap();
        let e = estimate_pair(&a, &b, &pair);
        if e.fit {
            plain.push(e.dv_kms - truth);
        }
        let e = estimate_pair_shared(&a, &b, Some(shared), &pair);
        if e.fit {
            corrected.push(e.dv_kms - truth);
        }
    }
    // A robust location (the estimates have heavy tails): the median, with the SE of a
    // median, 1.2533 σ/√n, σ from the interquartile range.
    let summary = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        let sd = (q(0.75) - q(0.25)) / 1.349;
        (q(0.5), 1.2533 * sd / (v.len() as f64).sqrt(), v.len())
    };
    let (m0, se0, n0) = summary(&mut plain);
    let (m1, se1, n1) = summary(&mut corrected);
    println!(
        "truth {truth:.1} km/s; without the term: median error {m0:+.1} ± {se0:.1} ({n0} fit); with it: {m1:+.1} ± {se1:.1} ({n1} fit)"
    );
    assert!(n0 >= REALISATIONS / 2 && n1 >= REALISATIONS / 2);
    // The pull: towards zero, i.e. against the sign of the truth, by many SE.
    assert!(
        -m0 * truth.signum() > 4.0 * se0,
        "no pull towards zero without the term: {m0:+.1} ± {se0:.1}"
    );
    assert!(
        m1.abs() < 3.0 * se1,
        "the term leaves a bias: {m1:+.1} ± {se1:.1}"
    );
    assert!(m1.abs() < 0.5 * m0.abs());
}

/// The stress mocks this was found on (benches/stress/) stay valid mock configurations.
#[test]
fn the_stress_mocks_load_and_build() {
    for name in ["stress-faceon", "stress-counter"] {
        let path = format!("{}/benches/stress/{name}.toml", env!("CARGO_MANIFEST_DIR"));
        let cfg = load_mock(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        assert_eq!(cfg.name, name);
        let model = MockModel::new(&cfg, None).unwrap();
        assert!(
            model.geometry.len() > 500,
            "{name}: {} spaxels",
            model.geometry.len()
        );
    }
}

/// `PairConfig::shared_noise_min_snr`: the term only for pairs whose spectra both reach the
/// gate's S/N, on a realistic-disc whose S/N falls from 35 at the centre (its RCORREL table
/// makes the shared noise known).
#[test]
fn the_snr_gate_keeps_the_term_to_pairs_above_it() {
    use velmap::technique::noise::CubeNoise;
    let n = 21;
    let mock = common::mocks::small_realistic_disc(n, 9.0, 4.0, true, 1);
    let cube = &mock.cube;
    let snr = |x: usize, y: usize| {
        let i = cube.index(x, y);
        velmap::spectrum::snr::der_snr_f32(cube.flux_of(i), cube.good_of(i)).unwrap()
    };
    let c = n / 2;
    let (centre, near, far) = ((c, c), (c + 2, c), (c + 8, c));
    assert!(snr(centre.0, centre.1) > 20.0 && snr(near.0, near.1) > 10.0);
    assert!(snr(far.0, far.1) < 5.0, "{}", snr(far.0, far.1));
    let smooth = SmoothConfig::default();
    let on = PairConfig {
        shared_noise: true,
        ..PairConfig::default()
    };
    let gated = PairConfig {
        shared_noise_min_snr: 10.0,
        ..on.clone()
    };
    let all = CubeNoise::new(cube, &smooth, &on).unwrap();
    let some = CubeNoise::new(cube, &smooth, &gated).unwrap();
    let rho = |s: Option<SharedNoise>| s.map(|s| s.rho);
    // Without the gate every pair within reach shares noise; with it only the bright one.
    assert!(rho(all.between(centre, near)).unwrap() > 0.5);
    assert!(rho(all.between(near, (c + 3, c))).is_some());
    assert_eq!(
        rho(some.between(centre, near)),
        rho(all.between(centre, near))
    );
    assert!(rho(some.between(far, (c + 7, c))).is_none());
    assert!(rho(all.between(far, (c + 7, c))).is_some());
    // The rule itself: both spectra at or above the gate; an unknown S/N is below it.
    assert!(gated.shares_noise_at(10.0, 30.0));
    assert!(!gated.shares_noise_at(9.9, 30.0));
    assert!(!gated.shares_noise_at(f64::NAN, 30.0));
    assert!(on.shares_noise_at(f64::NAN, 0.5));
    assert!(!PairConfig::default().shares_noise_at(30.0, 30.0));
}
