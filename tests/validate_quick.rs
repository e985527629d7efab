//! A small paper-1d validation (the full one is `velmap validate`, docs/validation.md): at
//! S/N(0) = 50 every pair fits and the rotation curve comes back unbiased; the result does not
//! depend on the thread count.

mod common;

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

/// A small 2-D mock ([`common::mocks::small_hexagon_config`]), two seeds, iterative smoothing.
fn small_2d(snr0: f64) -> velmap::validate::paper2d::Paper2dConfig {
    let m = common::mocks::small_hexagon_config(snr0);
    let mut cfg = velmap::validate::paper2d::Paper2dConfig::new(m);
    cfg.seeds = 2;
    cfg.smoothings = vec![SmoothingKind::Iterative];
    cfg
}

#[test]
fn paper_2d_small_mock_fits_and_is_accurate() {
    use velmap::technique::Technique;
    let cfg = small_2d(40.0);
    assert_eq!(
        cfg.levels,
        vec![40.0],
        "default level is the mock's own S/N(0)"
    );
    let v = velmap::validate::paper2d::paper_2d(&cfg, &|_| {}).unwrap();
    assert_eq!(v.combinations.len(), 2);
    for c in &v.combinations {
        assert_eq!(c.runs, 2);
        let n = c.all.n;
        assert!(
            n % 2 == 0 && n / 2 > 150 && n / 2 < 300,
            "{n} spaxels in 2 maps"
        );
        // Every spaxel is in exactly one unit S/N bin and one bins-passed class.
        assert_eq!(c.per_snr_bin.iter().map(|b| b.cell.n).sum::<usize>(), n);
        assert_eq!(c.all.by_bins_passed.iter().sum::<usize>(), n);
        assert_eq!(c.cumulative[0].cell.n, n);
        // S/N 40 down to ~10 on one population: nearly everything fits, velocities are
        // accurate to a few km/s and unbiased against the (re-referenced) truth.
        assert!(c.all.fit_fraction > 0.97, "{}: {:?}", c.technique, c.all);
        assert!(
            c.all.rms_kms < 15.0,
            "{}: rms {}",
            c.technique,
            c.all.rms_kms
        );
        assert!(
            c.all.bias_kms.abs() < 3.0,
            "{}: bias {}",
            c.technique,
            c.all.bias_kms
        );
        assert!(c.all.rms_kms_se > 0.0 && c.all.fit_fraction_se.is_finite());
        // The S/N range of the footprint: the lowest bin is well below S/N(0).
        assert!(c.per_snr_bin[0].snr_lo < 15.0);
    }
    let s = &v.requirements;
    assert_eq!(s.len(), 7);
    // The 78% statements are measured and pass here; the spline one cannot (not run).
    assert!(s[0].pass && s[1].pass, "{s:?}");
    assert!(!s[4].pass && s[4].value.is_nan(), "{:?}", s[4]);
    assert!(v.get(Technique::Anchors, SmoothingKind::Spline).is_none());
}

#[test]
fn paper_2d_rejects_a_1d_mock() {
    let cfg = velmap::validate::paper2d::Paper2dConfig::new(load_mock("paper-1d").unwrap());
    let e = velmap::validate::paper2d::paper_2d(&cfg, &|_| {}).unwrap_err();
    assert!(e.to_string().contains("not a 2-D"), "{e}");
}
