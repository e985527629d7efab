//! Same seed ⇒ same cube, whatever the thread count; and the `simulate` command writes
//! byte-identical files for the same seed, all three or none.

use std::process::Command;
use velmap::mock::config::Layout;
use velmap::mock::{load_mock, simulate};

fn small_2d() -> velmap::mock::MockConfig {
    let mut cfg = load_mock("paper-2d").unwrap();
    cfg.layout = Layout::Hexagon {
        nx: 21,
        ny: 21,
        centre_x: 10,
        centre_y: 10,
        hex_radius_spaxels: 9.0,
        hex_orient_deg: 0.0,
    };
    cfg.defects.dead_fibres = vec![[4.0, -3.0]];
    cfg.defects.bad_pixel_fraction = 0.01;
    cfg
}

#[test]
fn same_seed_same_cube_for_any_thread_count() {
    let cfg = small_2d();
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| simulate(&cfg, seed, None).unwrap())
    };
    let a = run(1, 7);
    let b = run(2, 7);
    let c = run(2, 8);
    assert_eq!(a.cube.flux, b.cube.flux);
    assert_eq!(a.cube.ivar, b.cube.ivar);
    assert_eq!(a.cube.good, b.cube.good);
    assert_eq!(
        format!("{:?}", a.truth),
        format!("{:?}", b.truth),
        "truth (with NaN outside) identical"
    );
    assert_ne!(a.cube.flux, c.cube.flux);
    assert_ne!(a.cube.good, c.cube.good, "bad pixels follow the seed");
    assert_eq!(
        format!("{:?}", a.truth.vel_kms),
        format!("{:?}", c.truth.vel_kms),
        "truth does not depend on the seed"
    );
}

fn velmap() -> Command {
    Command::new(env!("CARGO_BIN_EXE_velmap"))
}

#[test]
fn simulate_command_is_deterministic_and_all_or_nothing() {
    let d = tempfile::tempdir().unwrap();
    let toml = d.path().join("small.toml");
    std::fs::write(&toml, toml::to_string(&small_2d()).unwrap()).unwrap();
    let out = |name: &str, seed: &str| {
        velmap()
            .args([
                "simulate",
                "--mock",
                toml.to_str().unwrap(),
                "--seed",
                seed,
                "--snr0",
                "30",
                "--out",
            ])
            .arg(d.path().join(name))
            .output()
            .unwrap()
    };
    for (name, seed) in [("a", "5"), ("b", "5"), ("c", "6")] {
        let o = out(name, seed);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    for f in ["cube.fits", "truth.fits", "mock.json"] {
        let a = std::fs::read(d.path().join("a").join(f)).unwrap();
        let b = std::fs::read(d.path().join("b").join(f)).unwrap();
        let c = std::fs::read(d.path().join("c").join(f)).unwrap();
        assert_eq!(a, b, "{f} differs between two runs with the same seed");
        if f != "truth.fits" {
            assert_ne!(a, c, "{f} does not depend on the seed");
        }
    }
    // mock.json echoes the configuration (with the --snr0 override) and the seed.
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.path().join("a/mock.json")).unwrap()).unwrap();
    assert_eq!(j["seed"], 5);
    assert_eq!(j["config"]["snr"]["snr0"], 30.0);
    let back: velmap::mock::MockConfig = serde_json::from_value(j["config"].clone()).unwrap();
    let mut expect = small_2d();
    expect.snr.snr0 = 30.0;
    assert_eq!(back, expect);
    // The cube reads back with its truth grid.
    let cube = velmap::cube::read(&d.path().join("a/cube.fits")).unwrap();
    assert_eq!((cube.nx, cube.ny, cube.nwave()), (21, 21, 4563));
    // An existing output without --force: exit 2, one sentence, nothing changed.
    let before = std::fs::read(d.path().join("a/cube.fits")).unwrap();
    let o = out("a", "9");
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("already exists") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read(d.path().join("a/cube.fits")).unwrap(), before);
    // A bad option: exit 2, no output directory content.
    let o = velmap()
        .args(["simulate", "--mock", "paper-1d", "--snr0=0", "--out"])
        .arg(d.path().join("e"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--snr0"));
    assert!(!d.path().join("e/cube.fits").exists());
    // A template file that does not exist.
    let o = velmap()
        .args([
            "simulate",
            "--mock",
            "paper-1d",
            "--template",
            "/nonexistent/t.fits",
            "--out",
        ])
        .arg(d.path().join("f"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/t.fits"));
}
