//! Which velocity a pair estimate reads when the LOSVD is skewed (docs/method.md, "Which
//! velocity").
//!
//! Noiseless spectra of one bundled MaStar SSP (9 Gyr) with Gauss-Hermite LOSVDs: a
//! symmetric one at the centre (dispersion σ_a, h3 = 0) and a skewed one 15 spaxels out
//! (σ_b, h3 = −0.1) at a known velocity V. The LOSVD's mean is V + √3 h3 σ_b. A correlation
//! peak is the peak of the outer LOSVD convolved with a kernel of width K (the centre's own
//! LOSVD, the template's line widths, the smoothing): for a Gaussian kernel and small h3 the
//! peak sits at V + f (mean − V) with f = (K² − σ_b²)/(K² + σ_b²) (expand the Gauss-Hermite
//! series in probabilists' Hermite functions, which keep their shape under Gaussian
//! convolution): the mean for a wide kernel, V at K = σ_b, beyond V towards the mode for a
//! narrower one. So the estimate lies between V and the mean, nearer the mean the narrower
//! the outer LOSVD is against the kernel, nearer V the broader; and it moves towards the mean
//! as the centre's dispersion (in K) grows. Measured (printed with --nocapture): f = 0.86,
//! 0.72, 0.49, 0.27, 0.08 for σ_b = 60, 100, 150, 200, 250 at σ_a = 180; 0.56, 0.72, 0.77 for
//! σ_a = 100, 180, 250 at σ_b = 100.
mod common;

use common::spectra::{noiseless_spectrum, one_ssp_major_axis};
use velmap::mock::config::Losvd;
use velmap::mock::losvd::mean_shift_kms;
use velmap::mock::MockModel;
use velmap::smooth::SmoothConfig;
use velmap::spectrum::lines::{LineMask, LineMaskConfig};
use velmap::xcorr::{estimate_pair, prepare, PairConfig};

/// (measured − V, mean − V) of the outer spectrum, km/s, centre σ_a → outer σ_b with h3_b.
fn offsets(sigma_a: f64, sigma_b: f64, h3_b: f64) -> (f64, f64) {
    let mut cfg = one_ssp_major_axis();
    let probe = MockModel::new(&cfg, None).unwrap();
    let last = probe.geometry.len() - 1;
    let v_b = probe.geometry[last].v_kms;
    cfg.losvd = Some(Losvd {
        sigma0_kms: sigma_a,
        sigma_out_kms: sigma_b,
        r_sigma_spaxels: 0.5,
        h3: 0.0,
        h3_per_v_over_sigma: h3_b * sigma_b / v_b,
        h4: 0.0,
    });
    let model = MockModel::new(&cfg, None).unwrap();
    let ends = [0, last];
    let spectra: Vec<_> = ends
        .iter()
        .map(|&i| noiseless_spectrum(&model, i))
        .collect();
    let mask = LineMask::with_config(cfg.redshift, &LineMaskConfig::default());
    let smooth = SmoothConfig::default();
    let a = prepare(&spectra[0], &smooth, &mask).unwrap();
    let b = prepare(&spectra[1], &smooth, &mask).unwrap();
    let est = estimate_pair(&a, &b, &PairConfig::default());
    let truth = model.geometry[last].v_kms - model.geometry[0].v_kms;
    let g = &model.geometry[last];
    (est.dv_kms - truth, mean_shift_kms(g.sigma_kms, g.h3, 0.0))
}

/// f = (measured − V) / (mean − V), printed.
fn fraction(sigma_a: f64, sigma_b: f64) -> f64 {
    let (d, m) = offsets(sigma_a, sigma_b, -0.1);
    println!(
        "sigma_a {sigma_a} sigma_b {sigma_b}: measured - V {d:+.2}, mean - V {m:+.2} km/s, f {:.3}",
        d / m
    );
    d / m
}

#[test]
fn a_symmetric_losvd_reads_its_velocity() {
    for (sa, sb) in [(180.0, 60.0), (180.0, 250.0)] {
        let (d, m) = offsets(sa, sb, 0.0);
        assert_eq!(m, 0.0);
        assert!(
            d.abs() < 1.0,
            "sigma {sa} -> {sb}, h3 = 0: error {d:+.2} km/s"
        );
    }
}

#[test]
fn a_skewed_losvd_reads_between_its_gauss_hermite_v_and_its_mean() {
    // At σ_a = 180, σ_b from narrow to broad: f falls from near 1 (the mean) towards 0 (V).
    let by_sigma_b: Vec<f64> = [60.0, 100.0, 150.0, 200.0, 250.0]
        .iter()
        .map(|&sb| fraction(180.0, sb))
        .collect();
    for f in &by_sigma_b {
        assert!((0.0..1.0).contains(f), "{by_sigma_b:.3?}");
    }
    assert!(
        by_sigma_b.windows(2).all(|w| w[1] < w[0] - 0.05),
        "f should fall as the outer LOSVD broadens: {by_sigma_b:.3?}"
    );
    assert!(
        by_sigma_b[0] > 0.75 && by_sigma_b[4] < 0.25,
        "{by_sigma_b:.3?}"
    );
    // At σ_b = 100, a broader centre widens the kernel: f rises.
    let by_sigma_a: Vec<f64> = [100.0, 180.0, 250.0]
        .iter()
        .map(|&sa| fraction(sa, 100.0))
        .collect();
    assert!(
        by_sigma_a.windows(2).all(|w| w[1] > w[0] + 0.02),
        "f should rise with the centre's dispersion: {by_sigma_a:.3?}"
    );
}
