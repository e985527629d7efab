//! The noise correlation of adjacent spaxels measured from a cube's own spectra
//! (`velmap::cube::noise_measure`), and the global fit's `auto` model that follows from it
//! (`velmap::global::model::choice`): on a small realistic-disc (gas, sky residuals, a
//! population and LOSVD gradient) with MaNGA's correlated noise the measurement comes close to
//! the mock's exact ρ(1) = 0.87; with independent noise it is near 0; a cube written without
//! its correlation table is measured on reading and fitted with `realistic`, one with
//! independent noise with `robust`.

mod common;

use velmap::cube::correlation::{CorrelationSource, SpatialCorrelation};
use velmap::cube::noise_measure::measure;
use velmap::global::model::choice::ModelChoice;
use velmap::mock::Mock;

/// realistic-disc on a 31 × 31 hexagon whose S/N falls below 10 beyond 7 spaxels, with or
/// without its noise correlation.
fn disc(correlated: bool, seed: u64) -> Mock {
    common::mocks::small_realistic_disc(31, 14.0, 6.0, correlated, seed)
}

fn read_back(mock: &Mock, name: &str) -> SpatialCorrelation {
    let dir = std::env::temp_dir().join(format!("velmap-noise-measure-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(name);
    // Written without its RCORREL table, as a cube from elsewhere may be.
    velmap::cube::write_logcube(&mock.cube, &path).unwrap();
    let c = velmap::cube::read(&path).unwrap().meta.noise_correlation;
    std::fs::remove_file(&path).unwrap();
    c
}

#[test]
fn correlated_noise_is_measured_and_chooses_realistic() {
    let mock = disc(true, 2);
    let m = measure(&mock.cube).expect("enough faint pairs");
    let exact = mock.cube.meta.noise_correlation.rho(1.0);
    eprintln!(
        "correlated: measured rho(1) {:.3} over {} pairs, exact {exact:.3}",
        m.adjacent_rho, m.n_pairs
    );
    assert!((exact - 0.87).abs() < 0.02, "the mock's table: {exact}");
    assert!(
        (m.adjacent_rho - exact).abs() < 0.12,
        "measured {} against the mock's {exact}",
        m.adjacent_rho
    );
    // With its table the cube needs no measurement; without, reading measures it.
    assert!(mock.cube.meta.noise_correlation.correlated());
    let c = read_back(&mock, "correlated.fits");
    assert_eq!(c.source, CorrelationSource::Westfall2019);
    let r = c.measured_adjacent_rho.expect("measured on reading");
    assert!(
        (r - m.adjacent_rho).abs() < 0.02,
        "{r} vs {}",
        m.adjacent_rho
    );
    assert!(c.correlated());
    assert_eq!(ModelChoice::Auto.for_cube(&c).unwrap().name, "realistic");
}

#[test]
fn independent_noise_is_measured_and_chooses_robust() {
    let mock = disc(false, 2);
    let m = measure(&mock.cube).expect("enough faint pairs");
    eprintln!(
        "independent: measured rho(1) {:.3} over {} pairs",
        m.adjacent_rho, m.n_pairs
    );
    assert!(m.adjacent_rho.abs() < 0.05, "measured {}", m.adjacent_rho);
    let c = read_back(&mock, "independent.fits");
    assert!(!c.correlated());
    assert_eq!(ModelChoice::Auto.for_cube(&c).unwrap().name, "robust");
    // A named model is kept whatever the cube.
    let given = ModelChoice::load("gaussian").unwrap();
    assert_eq!(given.for_cube(&c).unwrap().name, "gaussian");
}

#[test]
fn nothing_is_measured_without_faint_neighbours() {
    // A single spectrum, and an edge file's default metadata: not correlated, `robust`.
    let mock = disc(true, 3);
    let mut one = mock.cube.clone();
    one.nx = 1;
    one.ny = 1;
    let nw = one.nwave();
    one.flux.truncate(nw);
    one.ivar.truncate(nw);
    one.good.truncate(nw);
    assert!(measure(&one).is_none());
    let none = SpatialCorrelation::westfall();
    assert!(!none.correlated());
    assert_eq!(ModelChoice::Auto.for_cube(&none).unwrap().name, "robust");
}
