//! The blue bins' population offset removed from the global fit's edges
//! (`EdgeSetConfig::population_offset`, `velmap::technique::population`): on a mock whose
//! population changes from 9 to 1 Gyr outwards and whose spectra are otherwise clean (high
//! S/N 65-80, independent noise, no gas or sky residuals), the long edges from the centre carry a
//! coherent offset that grows with the population difference; the correction, measured
//! from the edges' own bins, removes most of it and leaves the short neighbour edges as they
//! were.

use std::collections::BTreeMap;
use velmap::global::graph::{EdgeKind, EdgeSetConfig, Graph};
use velmap::mock::config::{Layout, PopulationStop};
use velmap::mock::{load_mock, MockModel};
use velmap::progress::NoProgress;
use velmap::technique::graph::build_graph;
use velmap::technique::{run_map, MapConfig};

fn stop(r: f64, w: &[(&str, f64)]) -> PopulationStop {
    PopulationStop {
        radius_spaxels: r,
        weights: w
            .iter()
            .map(|&(n, x)| (n.to_string(), x))
            .collect::<BTreeMap<_, _>>(),
    }
}

/// Mean error of the edges of `kind` whose far end lies beyond `r_min` (light radius), and
/// their number.
fn mean_error(g: &Graph, truth: &velmap::mock::Truth, kind: EdgeKind, r_min: f64) -> (f64, usize) {
    let at = |n: usize| (g.nodes[n].y as usize) * truth.nx + g.nodes[n].x as usize;
    let errs: Vec<f64> = g
        .edges
        .iter()
        .filter(|e| e.kind == kind && e.dv_kms.is_finite())
        .filter(|e| truth.light_radius_spaxels[at(e.b)] >= r_min)
        .map(|e| e.dv_kms - (truth.vel_mean_kms[at(e.b)] - truth.vel_mean_kms[at(e.a)]))
        .collect();
    (errs.iter().sum::<f64>() / errs.len() as f64, errs.len())
}

#[test]
fn the_population_offset_leaves_the_long_edges() {
    let mut cfg = load_mock("realistic-disc").unwrap();
    let (r, n) = (12.0, 27);
    cfg.layout = Layout::Hexagon {
        nx: n,
        ny: n,
        centre_x: n / 2,
        centre_y: n / 2,
        hex_radius_spaxels: r,
        hex_orient_deg: 0.0,
    };
    cfg.defects.dead_fibres.clear();
    cfg.defects.bad_pixel_fraction = 0.0;
    cfg.gas = None;
    cfg.sky_residuals = None;
    cfg.noise_correlation = None;
    cfg.snr.snr0 = 80.0;
    cfg.snr.rc_spaxels = 60.0;
    cfg.population.stops = vec![
        stop(0.0, &[("MaStar-SSP-A09.000-Z+0.00", 1.0)]),
        stop(
            4.0,
            &[
                ("MaStar-SSP-A09.000-Z+0.00", 0.6),
                ("MaStar-SSP-A01.000-Z+0.00", 0.4),
            ],
        ),
        stop(9.0, &[("MaStar-SSP-A01.000-Z+0.00", 1.0)]),
    ];
    let model = MockModel::new(&cfg, None).unwrap();
    let mock = model.realise(3).unwrap();
    let map = run_map(&mock.cube, &MapConfig::default(), &NoProgress).unwrap();
    let sets = EdgeSetConfig {
        neighbour_min_distance: 1.0,
        population_offset: false,
        ..EdgeSetConfig::default()
    };
    let raw = build_graph(&mock.cube, &map, &sets, &NoProgress).unwrap();
    let fixed = build_graph(
        &mock.cube,
        &map,
        &EdgeSetConfig {
            population_offset: true,
            ..sets
        },
        &NoProgress,
    )
    .unwrap();
    assert_eq!(raw.edges.len(), fixed.edges.len());

    let (before, n) = mean_error(&raw, &mock.truth, EdgeKind::SpaxelCentre, 8.0);
    let (after, _) = mean_error(&fixed, &mock.truth, EdgeKind::SpaxelCentre, 8.0);
    println!("centre edges beyond R = 8: mean error {before:+.2} -> {after:+.2} km/s over {n}");
    assert!(n > 100, "{n} long edges");
    assert!(
        before > 5.0,
        "the population offset is there: {before:+.2} km/s"
    );
    assert!(
        after.abs() < 0.35 * before,
        "and mostly gone: {before:+.2} -> {after:+.2} km/s"
    );
    // The short edges join spectra of nearly the same population: little to remove.
    let (nb, _) = mean_error(&raw, &mock.truth, EdgeKind::SpaxelNeighbour, 0.0);
    let (na, _) = mean_error(&fixed, &mock.truth, EdgeKind::SpaxelNeighbour, 0.0);
    println!("neighbour edges: mean error {nb:+.2} -> {na:+.2} km/s");
    assert!((na - nb).abs() < 2.0, "{nb:+.2} -> {na:+.2}");
}
