//! Small mocks shared by the pipeline tests.
use velmap::mock::config::Layout;
use velmap::mock::{load_mock, simulate, Mock, MockConfig};

/// A small hexagon (radius 9 spaxels, ~210 spaxels on a 21 × 21 grid) with the paper-2d disc,
/// a compact S/N and light profile (scale 8 spaxels, so the footprint spans S/N(0) down to
/// about S/N(0)/6) and one population (this checks the machinery, not template mismatch).
pub fn small_hexagon(snr0: f64, seed: u64) -> Mock {
    simulate(&small_hexagon_config(snr0), seed, None).unwrap()
}

/// The configuration of [`small_hexagon`].
pub fn small_hexagon_config(snr0: f64) -> MockConfig {
    let mut cfg = load_mock("paper-2d").unwrap();
    cfg.layout = Layout::Hexagon {
        nx: 21,
        ny: 21,
        centre_x: 10,
        centre_y: 10,
        hex_radius_spaxels: 9.0,
        hex_orient_deg: 0.0,
    };
    cfg.defects.dead_fibres.clear();
    cfg.snr.snr0 = snr0;
    cfg.snr.rc_spaxels = 8.0;
    cfg.flux.scale_length_spaxels = 8.0;
    cfg.population.outer_template = String::new();
    cfg
}

/// realistic-disc (every feature on, MaNGA's noise correlation with its RCORREL summary) on an
/// `n × n` grid with a hexagon of radius `hex_radius` spaxels and the S/N falling with scale
/// `rc_spaxels` from 35 at the centre; `correlated = false` makes the noise independent.
pub fn small_realistic_disc(
    n: usize,
    hex_radius: f64,
    rc_spaxels: f64,
    correlated: bool,
    seed: u64,
) -> Mock {
    let mut cfg = load_mock("realistic-disc").unwrap();
    cfg.layout = Layout::Hexagon {
        nx: n,
        ny: n,
        centre_x: n / 2,
        centre_y: n / 2,
        hex_radius_spaxels: hex_radius,
        hex_orient_deg: 0.0,
    };
    cfg.defects.dead_fibres.clear();
    cfg.snr.rc_spaxels = rc_spaxels;
    if !correlated {
        cfg.noise_correlation = None;
    }
    velmap::mock::MockModel::new(&cfg, None)
        .unwrap()
        .realise(seed)
        .unwrap()
}
