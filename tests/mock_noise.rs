//! The mocks' noise: the measured DER_SNR of every spectrum matches its target S/N, the cube
//! carries consistent inverse variances and masks, and the defects are where the config says.

use velmap::mock::{load_mock, simulate, MockModel};
use velmap::spectrum::snr::der_snr_f32;

#[test]
fn paper_1d_der_snr_matches_the_target_at_every_spaxel() {
    for snr0 in [50.0, 12.3, 4.0] {
        let mut cfg = load_mock("paper-1d").unwrap();
        cfg.snr.snr0 = snr0;
        let mut ratios = Vec::new();
        for seed in 0..4 {
            let m = simulate(&cfg, seed, None).unwrap();
            for i in 0..m.cube.nspaxels() {
                let s = der_snr_f32(m.cube.flux_of(i), m.cube.good_of(i)).unwrap();
                let r = s / m.truth.snr[i];
                // DER_SNR of ~4400 pixels scatters by ~2% (median of |second differences|): allow 5 sd.
                assert!(
                    (r - 1.0).abs() < 0.12,
                    "snr0 {snr0}, seed {seed}, spaxel {i}: DER_SNR {s} vs {}",
                    m.truth.snr[i]
                );
                ratios.push(r);
            }
        }
        let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
        assert!(
            (mean - 1.0).abs() < 0.01,
            "snr0 {snr0}: mean DER_SNR / target = {mean}"
        );
    }
}

#[test]
fn median_calibration_ignores_the_template_structure() {
    // sigma = median / target: the template's own structure then lowers DER_SNR at high S/N,
    // which is why "der-snr" is the default.
    let mut cfg = load_mock("paper-1d").unwrap();
    cfg.snr.noise = velmap::mock::config::NoiseCalibration::Median;
    let m = simulate(&cfg, 3, None).unwrap();
    let c = m.truth.ref_x;
    let s = der_snr_f32(m.cube.flux_of(c), m.cube.good_of(c)).unwrap();
    assert!(s < 45.0, "DER_SNR {s} at target 50");
    // Noise sigma is exactly median / target; ivar = 1 / sigma^2 on every good pixel.
    let sigma = m.truth.noise_sigma[c];
    assert!((sigma - 3.0 / 50.0).abs() < 0.003, "{sigma}");
    let iv = m.cube.ivar_of(c);
    let g = m.cube.good_of(c);
    assert!((0..iv.len()).all(|k| !g[k] || (iv[k] as f64 * sigma * sigma - 1.0).abs() < 1e-5));
    // An unreachable target with "der-snr" is an error that says why.
    let mut cfg = load_mock("paper-1d").unwrap();
    cfg.snr.snr0 = 500.0;
    let e = simulate(&cfg, 1, None).unwrap_err().to_string();
    assert!(
        e.contains("above the noiseless spectrum's own DER_SNR"),
        "{e}"
    );
}

#[test]
fn paper_2d_snr_masks_and_defects() {
    let cfg = load_mock("paper-2d").unwrap();
    let m = simulate(&cfg, 1, None).unwrap();
    let (cube, t) = (&m.cube, &m.truth);
    assert_eq!((cube.nx, cube.ny, cube.nwave()), (74, 74, 4563));
    let mut ratios = Vec::new();
    let mut n_bad_random = 0usize;
    let mut n_live_pix = 0usize;
    for i in 0..cube.nspaxels() {
        let good = cube.good_of(i);
        let ng = good.iter().filter(|&&g| g).count();
        if !t.inside[i] || t.dead[i] {
            assert_eq!(ng, 0, "spaxel {i} without data has good pixels");
            assert!(cube.ivar_of(i).iter().all(|&v| v == 0.0));
            continue;
        }
        // The template covers all but the blue end (rest 3626.5 A = observed 3729 A at z = 0.0282).
        assert!(ng > 4380 && ng < 4440, "spaxel {i}: {ng} good pixels");
        assert!((0..120).all(|k| !good[k]));
        n_live_pix += 4563 - 140;
        n_bad_random += (140..4563).filter(|&k| !good[k]).count();
        if i % 7 == 0 {
            let s = der_snr_f32(cube.flux_of(i), good).unwrap();
            ratios.push(s / t.snr[i]);
        }
    }
    let mean = ratios.iter().sum::<f64>() / ratios.len() as f64;
    assert!((mean - 1.0).abs() < 0.01, "mean DER_SNR / target = {mean}");
    let frac = n_bad_random as f64 / n_live_pix as f64;
    assert!(
        (frac - 0.001).abs() < 0.0003,
        "random bad-pixel fraction {frac}"
    );
    // Population gradient: the outer spectra are the young template (stronger blue continuum).
    let model = MockModel::new(&cfg, None).unwrap();
    let blue_red = |i: usize| {
        let (f, _) = model.noiseless(i);
        f[700..900].iter().sum::<f64>() / f[3000..3200].iter().sum::<f64>()
    };
    let centre = model.ref_index();
    let outer = (0..cube.nspaxels())
        .find(|&i| model.has_data(i) && t.outer_fraction[i] == 1.0)
        .unwrap();
    assert!(
        blue_red(outer) > 1.15 * blue_red(centre),
        "{} vs {}",
        blue_red(outer),
        blue_red(centre)
    );
}

#[test]
fn a_real_spectrum_as_template() {
    // The paper-faithful template: the real central spaxel of 7991-12701 (DER_SNR ≈ 44, at
    // z = 0.0282). Its bad pixels stay bad in the mock, and S/N targets above its own are refused.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/spaxel-38-38.txt");
    let tpl = velmap::templates::Template::from_file(&path, 0.0282).unwrap();
    let bad_in_template = tpl.good.iter().filter(|&&g| !g).count();
    assert!(bad_in_template > 0);
    let mut cfg = load_mock("paper-1d").unwrap();
    assert!(
        simulate(&cfg, 1, Some(&tpl)).is_err(),
        "S/N(0) = 50 exceeds the real spectrum's own S/N"
    );
    cfg.snr.snr0 = 25.0;
    let m = simulate(&cfg, 1, Some(&tpl)).unwrap();
    assert_eq!(m.templates, vec![path.display().to_string()]);
    let c = m.truth.ref_x;
    let good = m.cube.good_of(c);
    let ng = good.iter().filter(|&&g| g).count();
    assert!(
        ng < 4563 - bad_in_template + 10 && ng > 4000,
        "{ng} good pixels"
    );
    let s = der_snr_f32(m.cube.flux_of(c), good).unwrap();
    assert!((s / 25.0 - 1.0).abs() < 0.08, "DER_SNR {s}");
}
