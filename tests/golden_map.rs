//! Golden outputs that guard every optimisation of the hot loops (smoothing, pair
//! estimates, the map pipeline): velocities of a small deterministic mock map with both
//! smoothers, of a small MUSE-like cube (linear-λ grid, the non-log-uniform paths), and one
//! pair estimate on the real spectra in tests/data, compared with stored values to
//! [`TOL_KMS`].
//!
//! The stored values are in `tests/data/golden/`. After a change that is *meant* to change
//! results, regenerate them with
//!
//! ```text
//! VELMAP_BLESS=1 cargo test --release --test golden_map
//! ```
//!
//! and say why in the commit message.

mod common;

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use velmap::progress::NoProgress;
use velmap::smooth::{SmoothConfig, SmoothingKind};
use velmap::spectrum::lines::LineMask;
use velmap::technique::{run_map, MapConfig, Technique};
use velmap::xcorr::{estimate_pair, prepare, PairConfig};

/// Largest allowed change of a velocity or σ, km/s.
const TOL_KMS: f64 = 1e-6;

fn golden_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/golden")
        .join(name)
}

/// One line per value: `key value`, values printed with 12 decimals (km/s).
fn check_or_bless(name: &str, rows: &[(String, f64)]) {
    let path = golden_path(name);
    if std::env::var_os("VELMAP_BLESS").is_some() {
        let mut s = String::from("# golden values (km/s); regenerate: VELMAP_BLESS=1 cargo test --release --test golden_map\n");
        for (k, v) in rows {
            writeln!(s, "{k} {v:.12}").unwrap();
        }
        std::fs::write(&path, s).unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let stored: Vec<(String, f64)> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let (k, v) = l.split_once(' ').unwrap();
            (k.to_string(), v.trim().parse::<f64>().unwrap())
        })
        .collect();
    assert_eq!(stored.len(), rows.len(), "{name}: number of values");
    let mut bad = Vec::new();
    for ((k0, v0), (k, v)) in stored.iter().zip(rows) {
        assert_eq!(k0, k, "{name}: keys differ");
        let same = (v0.is_nan() && v.is_nan()) || (v0 == v) || (v - v0).abs() <= TOL_KMS;
        if !same {
            bad.push(format!("{k}: stored {v0} now {v}"));
        }
    }
    assert!(
        bad.is_empty(),
        "{name}: {} of {} values changed by more than {TOL_KMS} km/s:\n{}",
        bad.len(),
        rows.len(),
        bad.join("\n")
    );
}

/// The small hexagon of the pipeline tests, seed 7, S/N(0) 25.
fn small_hexagon() -> velmap::mock::Mock {
    common::mocks::small_hexagon(25.0, 7)
}

fn map_rows(kind: SmoothingKind) -> Vec<(String, f64)> {
    let mock = small_hexagon();
    let cfg = MapConfig {
        technique: Technique::Anchors,
        smooth: SmoothConfig {
            kind,
            ..SmoothConfig::default()
        },
        ..MapConfig::default()
    };
    rows_of(&run_map(&mock.cube, &cfg, &NoProgress).unwrap())
}

/// Rows of a map as stored in the golden files.
fn rows_of(map: &velmap::technique::LocalMap) -> Vec<(String, f64)> {
    let mut rows = Vec::new();
    for s in &map.spaxels {
        let id = format!("{},{}", s.x, s.y);
        rows.push((format!("v[{id}]"), s.v_kms));
        rows.push((format!("sigma[{id}]"), s.sigma_kms));
        rows.push((format!("nbins[{id}]"), s.n_bins_pass as f64));
    }
    rows
}

/// A 12 × 12-spaxel MUSE-like cube (3681 linear air wavelengths 4750-9350 Å, seed 1), written
/// by `velmap::bench::write_muse_like` and read back: its grid is not log-uniform, so the map
/// runs the gathered coarse search, its exact climb and the walking evaluation. The stored
/// values were blessed with code whose `pairs.csv` on this cube (and on the 30 × 30 one) is
/// identical to that of the estimator before those fast paths (exact coarse grid).
#[test]
fn golden_map_muse_like_linear_grid() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("muse12.fits");
    let cfg = velmap::bench::MuseLikeConfig {
        nx: 12,
        ny: 12,
        ..Default::default()
    };
    velmap::bench::write_muse_like(&cfg, 1, &path).unwrap();
    let cube = velmap::cube::read(&path).unwrap();
    let map = run_map(&cube, &MapConfig::default(), &NoProgress).unwrap();
    check_or_bless("map_muse_like.txt", &rows_of(&map));
}

#[test]
fn golden_map_iterative() {
    check_or_bless("map_iterative.txt", &map_rows(SmoothingKind::Iterative));
}

#[test]
fn golden_map_spline() {
    check_or_bless("map_spline.txt", &map_rows(SmoothingKind::Spline));
}

#[test]
fn golden_real_pair() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let a = velmap::cube::read(&dir.join("spaxel-38-38.txt"))
        .unwrap()
        .spectrum(0);
    let b = velmap::cube::read(&dir.join("spaxel-38-26.txt"))
        .unwrap()
        .spectrum(0);
    let mask = LineMask::new(0.0282, 450.0);
    let mut rows = Vec::new();
    for kind in [SmoothingKind::Iterative, SmoothingKind::Spline] {
        let sc = SmoothConfig {
            kind,
            ..SmoothConfig::default()
        };
        let e = estimate_pair(
            &prepare(&a, &sc, &mask).unwrap(),
            &prepare(&b, &sc, &mask).unwrap(),
            &PairConfig::default(),
        );
        let k = format!("{kind:?}").to_lowercase();
        rows.push((format!("{k}.dv"), e.dv_kms));
        rows.push((format!("{k}.sigma"), e.sigma_kms));
        rows.push((format!("{k}.nbins"), e.n_bins_pass as f64));
        for (i, bin) in e.bins.iter().enumerate() {
            rows.push((format!("{k}.bin{i}.ab"), bin.dv_ab_kms.unwrap_or(f64::NAN)));
            rows.push((format!("{k}.bin{i}.ba"), bin.dv_ba_kms.unwrap_or(f64::NAN)));
        }
    }
    check_or_bless("real_pair.txt", &rows);
}
