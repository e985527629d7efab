//! The estimator on two real MaNGA 7991-12701 spaxels (copies in tests/data, SDSS-IV MaNGA
//! public data): v(38-26) − v(38-38) is about +160 km/s (independent analyses, see
//! tests/data and docs/method.md).

use std::path::Path;
use velmap::smooth::{SmoothConfig, SmoothingKind};
use velmap::spectrum::lines::LineMask;
use velmap::xcorr::{estimate_pair, prepare, PairConfig, PairEstimate};

const Z: f64 = 0.0282;

fn pair(smooth: &SmoothConfig, mask: &LineMask) -> PairEstimate {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let a = velmap::cube::read(&dir.join("spaxel-38-38.txt"))
        .unwrap()
        .spectrum(0);
    let b = velmap::cube::read(&dir.join("spaxel-38-26.txt"))
        .unwrap()
        .spectrum(0);
    let pa = prepare(&a, smooth, mask).unwrap();
    let pb = prepare(&b, smooth, mask).unwrap();
    estimate_pair(&pa, &pb, &PairConfig::default())
}

fn show(label: &str, e: &PairEstimate) {
    eprintln!(
        "{label}: dv {:.1} ± {:.1} km/s, {} bins pass, c_min {:.2}",
        e.dv_kms, e.sigma_kms, e.n_bins_pass, e.c_min
    );
    for b in &e.bins {
        eprintln!(
            "  {:7.1}-{:7.1} A: ab {:?} ba {:?} edge {}/{} pass {} c_min {:.2}",
            b.lo_aa, b.hi_aa, b.dv_ab_kms, b.dv_ba_kms, b.at_edge_ab, b.at_edge_ba, b.pass, b.c_min
        );
    }
}

#[test]
fn real_pair_default_settings_gives_plus_160() {
    let e = pair(&SmoothConfig::default(), &LineMask::new(Z, 450.0));
    show("iterative, masked", &e);
    // The red bin (6376-7699 A: sky, telluric and the masked H-alpha region) disagrees
    // between the two directions and must fail the criterion, as the data's README expects.
    assert!(!e.bins[3].pass, "red bin passed: {:?}", e.bins[3]);
    assert!(e.fit && e.n_bins_pass >= 2);
    assert!((e.dv_kms - 160.0).abs() <= 15.0, "dv {}", e.dv_kms);
}

#[test]
fn real_pair_spline_and_no_mask() {
    let sp = SmoothConfig {
        kind: SmoothingKind::Spline,
        ..Default::default()
    };
    let e = pair(&sp, &LineMask::new(Z, 450.0));
    show("spline, masked", &e);
    assert!(e.fit && (e.dv_kms - 160.0).abs() <= 20.0, "dv {}", e.dv_kms);
    // Without the mask the red end and the gas lines come back: every bin "passes" (the sky and
    // gas pull both directions alike), and the scatter between bins grows.
    let e = pair(&SmoothConfig::default(), &LineMask::none());
    show("iterative, no mask", &e);
    assert!(e.fit);
    assert!(e.sigma_kms > 5.0);
}
