//! The population mismatch of a pair and the rest-frame blue cut that removes it
//! (`LineMaskConfig::min_rest_aa`, docs/method.md "The population offset").
//!
//! Two noiseless spectra of the bundled MaStar SSPs with the same Gaussian LOSVD (120 km/s):
//! an old one (9 Gyr) at the centre of a paper-1d-style mock and a younger one 15 spaxels out,
//! where the rotation curve gives it a known velocity. Their difference has no noise, so any
//! error of the pair's estimate is the estimator's systematic. The Balmer break, the
//! high-order Balmer lines and Ca H + Hε (rest < 4000 Å) change shape with age, so with them
//! the younger spectrum's velocity reads high; without them the estimate is the truth to
//! about a km/s. The bounds are from the measured values (printed with --nocapture), with
//! room for the interpolation's and the smoother's own small errors.

mod common;

use common::spectra::noiseless_spectrum;
use velmap::mock::config::{Layout, Losvd};
use velmap::mock::{load_mock, MockModel};
use velmap::smooth::SmoothConfig;
use velmap::spectrum::lines::{LineMask, LineMaskConfig};
use velmap::xcorr::{estimate_pair, prepare, PairConfig};

/// The errors (km/s) of the pair's estimate and of each bin's mirrored mean (passing or not),
/// centre (old) → 15 spaxels out (`outer`), with everything bluer than `min_rest_aa` masked.
fn pair_errors(outer: &str, min_rest_aa: f64) -> (f64, Vec<f64>) {
    let mut cfg = load_mock("paper-1d").unwrap();
    cfg.layout = Layout::MajorAxis {
        r_min: 0,
        r_max: 15,
    };
    cfg.population.centre_template = "MaStar-SSP-A09.000-Z+0.00".into();
    cfg.population.outer_template = outer.into();
    cfg.population.mix_r_in_spaxels = 0.0;
    cfg.population.mix_r_out_spaxels = 1.0;
    cfg.losvd = Some(Losvd {
        sigma0_kms: 120.0,
        sigma_out_kms: 120.0,
        r_sigma_spaxels: 1.0,
        h3: 0.0,
        h3_per_v_over_sigma: 0.0,
        h4: 0.0,
    });
    let model = MockModel::new(&cfg, None).unwrap();
    let ends = [0, model.geometry.len() - 1];
    let spectra: Vec<_> = ends
        .iter()
        .map(|&i| noiseless_spectrum(&model, i))
        .collect();
    let mask = LineMask::with_config(
        cfg.redshift,
        &LineMaskConfig {
            min_rest_aa,
            ..Default::default()
        },
    );
    let smooth = SmoothConfig::default();
    let a = prepare(&spectra[0], &smooth, &mask).unwrap();
    let b = prepare(&spectra[1], &smooth, &mask).unwrap();
    let est = estimate_pair(&a, &b, &PairConfig::default());
    let truth = model.geometry[ends[1]].v_kms - model.geometry[ends[0]].v_kms;
    // NaN when fewer than two bins pass.
    let err = if est.fit {
        est.dv_kms - truth
    } else {
        f64::NAN
    };
    let bins: Vec<f64> = est
        .bins
        .iter()
        .map(|b| match (b.dv_ab_kms, b.dv_ba_kms) {
            (Some(ab), Some(ba)) => (ab - ba) / 2.0 - truth,
            _ => f64::NAN,
        })
        .collect();
    println!(
        "A09 -> {outer}, min_rest_aa {min_rest_aa}: dv {:.2} truth {truth:.2} error {err:+.2} km/s, {} bins pass; bin errors {bins:+.1?}",
        est.dv_kms, est.n_bins_pass
    );
    (err, bins)
}

#[test]
fn the_blue_cut_removes_the_population_offset_of_a_noiseless_pair() {
    for outer in ["MaStar-SSP-A01.000-Z+0.00", "MaStar-SSP-A00.100-Z+0.00"] {
        let (_, with_blue) = pair_errors(outer, 0.0);
        let (cut, cut_bins) = pair_errors(outer, 4000.0);
        // The bluest bin (rest 3640-4360 Å) reads the younger spectrum high; without a noise
        // to help it, the criterion may or may not reject it.
        assert!(
            with_blue[0] > 15.0,
            "{outer}: the bluest bin should read the younger spectrum high, {with_blue:+.1?}"
        );
        // What is left is the Balmer lines' wings (Hβ, Hγ, Hδ), strong in a 0.1 Gyr
        // population: measured +3.9 at most for 1 Gyr, -14.6 for 0.1 Gyr.
        assert!(
            cut_bins.iter().all(|e| e.abs() < 0.3 * with_blue[0]),
            "{outer}: without rest < 4000 Å no bin should be offset as much, {cut_bins:+.1?} against {with_blue:+.1?}"
        );
        assert!(
            cut.abs() < 2.5, // false for NaN (not fit)
            "{outer}: without rest < 4000 Å the pair's error should be ~0, got {cut:+.2}"
        );
    }
}

#[test]
fn the_blue_cut_is_in_the_rest_frame() {
    let z = 0.05;
    let mask = LineMask::with_config(
        z,
        &LineMaskConfig {
            min_rest_aa: 4000.0,
            ..Default::default()
        },
    );
    assert!(mask.is_masked(4000.0 * (1.0 + z) - 0.5));
    assert!(!mask.is_masked(4000.0 * (1.0 + z) + 0.5));
    assert!(mask.is_masked(3700.0));
    // 0 keeps the blue end.
    let none = LineMask::with_config(z, &LineMaskConfig::default());
    assert!(!none.is_masked(3700.0));
}
