//! The mocks' truth against the formulas of DESIGN §7 and the bundled configurations.

use velmap::mock::config::Layout;
use velmap::mock::galaxy::{deproject, in_hexagon};
use velmap::mock::{load_mock, MockModel};

fn v_formula(r: f64) -> f64 {
    // The paper's curve with the paper's numbers, written out independently of the config.
    -170.0 * (r / 7.5).tanh() + 0.133 * r
}

#[test]
fn paper_1d_truth_follows_the_rotation_curve_and_snr_profile() {
    let cfg = load_mock("paper-1d").unwrap();
    assert_eq!(cfg.redshift, 0.0282);
    let model = MockModel::new(&cfg, None).unwrap();
    let truth = model.truth();
    assert_eq!((truth.nx, truth.ny), (57, 1));
    assert_eq!((truth.ref_x, truth.ref_y), (28, 0));
    assert_eq!(model.wave_aa.len(), 4563);
    assert!((model.wave_aa[0] - 3621.596).abs() < 1e-9);
    assert!(
        (model.wave_aa[4562] - 10353.8).abs() < 0.1,
        "{}",
        model.wave_aa[4562]
    );
    for x in 0..57 {
        let r = x as f64 - 28.0;
        assert!((truth.vel_kms[x] - v_formula(r)).abs() < 1e-9, "r = {r}");
        assert!((truth.snr[x] - 50.0 * (-r.abs() / 25.0).exp()).abs() < 1e-9);
        // Antisymmetric about the centre.
        assert!((truth.vel_kms[x] + truth.vel_kms[56 - x]).abs() < 1e-9);
    }
    assert_eq!(truth.vel_kms[28], 0.0);
    // The outermost spaxels: V(28) = -170 tanh(28/7.5) + 0.133 * 28 = -169.806 + 3.724 = -166.08 km/s.
    assert!(
        (truth.vel_kms[56] - (-166.082)).abs() < 0.001,
        "{}",
        truth.vel_kms[56]
    );
    // The paper: median S/N ≈ 0.57 S/N(0).
    let mut s = truth.snr.clone();
    s.sort_by(f64::total_cmp);
    assert!((s[28] / 50.0 - 0.57).abs() < 0.005, "{}", s[28] / 50.0);
}

#[test]
fn paper_2d_footprint_has_a_manga_127_fibre_size() {
    let cfg = load_mock("paper-2d").unwrap();
    let model = MockModel::new(&cfg, None).unwrap();
    let t = model.truth();
    assert_eq!((t.nx, t.ny), (74, 74));
    let inside = t.inside.iter().filter(|&&b| b).count();
    let dead = t.dead.iter().filter(|&&b| b).count();
    let live = inside - dead;
    assert!((2600..=2900).contains(&live), "{live} spaxels with data");
    assert!(
        dead >= 2 * 9 && dead <= 2 * 16,
        "two dead fibres of radius 2 cover {dead} spaxels"
    );
    // The hexagon: the centre and the vertices' directions are in, the grid corners out.
    assert!(t.inside[t.ref_y * 74 + t.ref_x]);
    assert!(in_hexagon(32.0, 0.0, 32.5, 0.0) && !in_hexagon(0.0, 29.0, 32.5, 0.0));
    assert!(!t.inside[0] && !t.inside[73] && !t.inside[74 * 74 - 1]);
    // Outside the footprint: NaN truth.
    assert!(t.vel_kms[0].is_nan() && t.snr[0].is_nan());
}

#[test]
fn paper_2d_truth_is_a_thin_inclined_disc_on_the_1d_curve() {
    let cfg = load_mock("paper-2d").unwrap();
    let disc = cfg.disc.clone().unwrap();
    let (pa, inc) = (disc.pa_deg.to_radians(), disc.inclination_deg.to_radians());
    let model = MockModel::new(&cfg, None).unwrap();
    let t = model.truth();
    let (cx, cy) = (t.ref_x as f64, t.ref_y as f64);
    assert_eq!(t.vel_kms[t.ref_y * 74 + t.ref_x], 0.0);
    let (ux, uy) = (-pa.sin(), pa.cos());
    // Along the major axis the deprojected velocity is the 1-D curve itself.
    for k in -28..=28 {
        let r = k as f64;
        let (a, big_r, c) = deproject(r * ux, r * uy, &disc);
        assert!((a - r).abs() < 1e-9 && (big_r - r.abs()).abs() < 1e-9);
        let v = cfg.rotation.v_kms(big_r) * c;
        assert!((v - v_formula(r)).abs() < 1e-9, "r = {r}");
        // On the minor axis: no line-of-sight velocity, R stretched by 1 / cos i.
        let (_, rm, cm) = deproject(r * pa.cos(), r * pa.sin(), &disc);
        assert!(cm.abs() < 1e-9 && (rm - r.abs() / inc.cos()).abs() < 1e-9);
    }
    let mut n = 0;
    for y in 0..74 {
        for x in 0..74 {
            let i = y * 74 + x;
            if !t.inside[i] {
                continue;
            }
            n += 1;
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            // Independent disc formula: in-plane coordinates (X along +major, Y along minor / cos i).
            let xx = dx * ux + dy * uy;
            let yy = (dx * pa.cos() + dy * pa.sin()) / inc.cos();
            let r = xx.hypot(yy);
            let expect = if r > 0.0 { v_formula(r) * xx / r } else { 0.0 };
            assert!((t.vel_kms[i] - expect).abs() < 1e-9, "({x}, {y})");
            assert!((t.snr[i] - 50.0 * (-r / 25.0).exp()).abs() < 1e-9);
            // Point symmetry of a disc about its centre.
            let (x2, y2) = (2 * t.ref_x - x, 2 * t.ref_y - y);
            if x2 < 74 && y2 < 74 && t.inside[y2 * 74 + x2] {
                assert!((t.vel_kms[i] + t.vel_kms[y2 * 74 + x2]).abs() < 1e-9);
            }
            // Population gradient: old inside 3 spaxels, young beyond 25.
            let w = t.outer_fraction[i];
            assert!((w - ((r - 3.0) / 22.0).clamp(0.0, 1.0)).abs() < 1e-12);
        }
    }
    assert!(n > 2600);
    // Extremes: |v| reaches the curve's amplitude and the map has both signs.
    let vmax = t
        .vel_kms
        .iter()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |a, v| a.max(v.abs()));
    assert!(vmax > 150.0 && vmax < 175.0, "{vmax}");
    assert!(matches!(cfg.layout, Layout::Hexagon { .. }));
}

#[test]
fn bad_configurations_are_refused_with_a_sentence() {
    let e = load_mock("no-such-mock").unwrap_err().to_string();
    assert!(e.contains("neither a bundled mock"), "{e}");
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("m.toml");
    let text = velmap::mock::BUNDLED_MOCKS[1]
        .1
        .replace("inclination_deg = 60.0", "inclination_deg = 95.0");
    std::fs::write(&p, text).unwrap();
    let e = load_mock(p.to_str().unwrap()).unwrap_err().to_string();
    assert!(e.contains("inclination_deg") && e.contains("m.toml"), "{e}");
    let text = velmap::mock::BUNDLED_MOCKS[0]
        .1
        .replace("npix = 4563", "npix = 4563\nnpixx = 3");
    std::fs::write(&p, text).unwrap();
    let e = load_mock(p.to_str().unwrap()).unwrap_err().to_string();
    assert!(e.contains("npixx"), "{e}");
}
