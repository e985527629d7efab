//! A small paper-1d validation (the full one is `velmap validate`, docs/validation.md): at
//! S/N(0) = 50 every pair fits and the rotation curve comes back unbiased; the result does not
//! depend on the thread count.

use velmap::mock::load_mock;
use velmap::smooth::SmoothingKind;
use velmap::validate::{paper_1d, requirements, Paper1dConfig};

fn quick() -> Paper1dConfig {
    let mut cfg = Paper1dConfig::new(load_mock("paper-1d").unwrap());
    cfg.levels = vec![50.0];
    cfg.smoothings = vec![SmoothingKind::Iterative];
    cfg.min_seeds = 3;
    cfg.max_seeds = 3;
    cfg
}

#[test]
fn paper_1d_high_snr_bias_is_small() {
    let v = paper_1d(&quick(), &|_, _| {}).unwrap();
    assert_eq!(v.levels.len(), 1);
    let l = &v.levels[0];
    assert_eq!((l.seeds, l.n_total), (3, 3 * 56));
    assert_eq!(l.n_fit, l.n_total, "every pair fits at S/N(0) = 50");
    assert!((l.median_snr - 50.0 * (-14.0f64 / 25.0).exp()).abs() < 1e-9);
    assert!(
        (l.median_snr_measured / l.median_snr - 1.0).abs() < 0.05,
        "measured median S/N {}",
        l.median_snr_measured
    );
    // κ and A within 0.5% (measured: about -0.1 ± 0.1%), rms a few km/s.
    assert!(l.scale_bias.abs() < 0.005, "κ = {}", l.scale_bias);
    assert!(l.bias.abs() < 0.01, "A = {}", l.bias);
    assert!(l.scale_bias_se > 0.0 && l.scale_bias_se < 0.003);
    assert!(l.rms_kms > 0.3 && l.rms_kms < 6.0, "rms {}", l.rms_kms);
    let checks = requirements(&v);
    assert!(checks[0].pass && checks[1].pass, "{checks:?}");
    assert!(
        !checks[2].pass,
        "no spline level was run, so the spline check cannot pass"
    );
}

#[test]
fn validation_does_not_depend_on_the_thread_count() {
    let mut cfg = quick();
    cfg.levels = vec![10.0];
    cfg.min_seeds = 2;
    cfg.max_seeds = 2;
    let run = |t: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .unwrap();
        pool.install(|| paper_1d(&cfg, &|_, _| {}).unwrap())
    };
    let (a, b) = (run(1), run(2));
    let key = |v: &velmap::validate::Paper1dValidation| {
        v.levels
            .iter()
            .map(|l| (l.bias, l.scale_bias, l.rms_kms, l.n_fit))
            .map(|t| format!("{t:?}"))
            .collect::<Vec<_>>()
    };
    assert_eq!(key(&a), key(&b));
}
