//! `velmap fit MAPDIR` fits the same graph as `velmap fit CUBE` (issue 11 item 1), edge by
//! edge with the population offset removed from both, and a map
//! directory whose cube is gone is refused in one sentence with exit status 2.

use std::path::Path;
use std::process::Command;

fn velmap(args: &[&str], dir: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_velmap"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("run velmap")
}

fn summary(dir: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(dir.join("fit_summary.json")).expect("fit_summary.json");
    serde_json::from_str(&t).expect("json")
}

/// The (a, b, kind) and dv_kms of every edge of a fit's edges.csv.
fn edges(dir: &Path) -> Vec<((String, String, String), f64)> {
    let t = std::fs::read_to_string(dir.join("edges.csv")).expect("edges.csv");
    let mut lines = t.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (a, b, dv, kind) = (col("a"), col("b"), col("dv_kms"), col("kind"));
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                (f[a].to_string(), f[b].to_string(), f[kind].to_string()),
                f[dv].parse::<f64>().unwrap_or(f64::NAN),
            )
        })
        .collect()
}

/// The fits in `f1` and `f2` have the same edges, dv to 1e-3 km/s (the map directory's bins
/// are read back from pairs.csv, rounded to 6 decimals there).
fn same_edges(f1: &Path, f2: &Path) {
    let (ea, eb) = (edges(f1), edges(f2));
    assert_eq!(ea.len(), eb.len());
    for (x, y) in ea.iter().zip(&eb) {
        assert_eq!(x.0, y.0);
        assert!(
            (x.1.is_nan() && y.1.is_nan()) || (x.1 - y.1).abs() < 1e-3,
            "edge {:?}: {} from the map directory, {} from the cube",
            x.0,
            x.1,
            y.1
        );
    }
}

/// With the bins weighted by their information, the map directory's weights come back from
/// pairs.csv's `bin{j}_sd_kms` (and its settings from summary.json): the same edges again.
#[test]
fn map_directory_with_information_weights_fits_the_cube_graph() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let ok = |o: std::process::Output| {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    let w = ["--bin-weights", "information"];
    ok(velmap(
        &[
            "simulate", "--mock", "paper-2d", "--seed", "3", "--out", "m",
        ],
        d,
    ));
    ok(velmap(
        &[&["map", "m/cube.fits", "--out", "mm"][..], &w].concat(),
        d,
    ));
    ok(velmap(
        &["fit", "mm", "--out", "f1", "--method", "laplace"],
        d,
    ));
    ok(velmap(
        &[
            &["fit", "m/cube.fits", "--out", "f2", "--method", "laplace"][..],
            &w,
        ]
        .concat(),
        d,
    ));
    same_edges(&d.join("f1"), &d.join("f2"));
    // And they are not the equal-weight edges.
    ok(velmap(
        &["fit", "m/cube.fits", "--out", "f3", "--method", "laplace"],
        d,
    ));
    let (ea, ec) = (edges(&d.join("f1")), edges(&d.join("f3")));
    let moved = ea
        .iter()
        .zip(&ec)
        .filter(|(x, y)| (x.1 - y.1).abs() > 0.1)
        .count();
    assert!(moved > ea.len() / 4, "{moved} of {} edges differ", ea.len());
}

#[test]
fn map_directory_fits_the_cube_graph_and_a_missing_cube_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let ok = |o: std::process::Output| {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    ok(velmap(
        &[
            "simulate", "--mock", "paper-2d", "--seed", "3", "--out", "m",
        ],
        d,
    ));
    ok(velmap(&["map", "m/cube.fits", "--out", "mm"], d));
    ok(velmap(
        &["fit", "mm", "--out", "f1", "--method", "laplace"],
        d,
    ));
    ok(velmap(
        &["fit", "m/cube.fits", "--out", "f2", "--method", "laplace"],
        d,
    ));
    let (a, b) = (summary(&d.join("f1")), summary(&d.join("f2")));
    assert_eq!(
        a["graph"], b["graph"],
        "same graph from the map directory and the cube"
    );
    // Edge by edge, the population offset included.
    same_edges(&d.join("f1"), &d.join("f2"));
    let n_edges = a["graph"]["n_usable_edges"].as_u64().unwrap();
    let n_nodes = a["graph"]["n_nodes"].as_u64().unwrap();
    assert!(
        n_edges > 3 * n_nodes,
        "all edge sets, not pairs.csv alone: {n_edges} edges, {n_nodes} nodes"
    );
    let s = a["hypers"][0]["mean"].as_f64().unwrap();
    assert!(s > 0.1 && s < 10.0, "learnt scale {s}");
    // With the bright-pair rule (off for this cube's independent noise unless asked for),
    // both routes again give one graph, and it is not the graph without the rule.
    let bright = ["--bright-min-distance", "6", "--method", "laplace"];
    ok(velmap(
        &[&["fit", "mm", "--out", "b1"][..], &bright].concat(),
        d,
    ));
    ok(velmap(
        &[&["fit", "m/cube.fits", "--out", "b2"][..], &bright].concat(),
        d,
    ));
    let (c, e) = (summary(&d.join("b1")), summary(&d.join("b2")));
    assert_eq!(c["graph"], e["graph"], "same bright-rule graph from both");
    same_edges(&d.join("b1"), &d.join("b2"));
    assert_ne!(c["graph"], a["graph"], "the rule changes the graph");
    std::fs::remove_file(d.join("m/cube.fits")).unwrap();
    let o = velmap(&["fit", "mm", "--out", "f3", "--method", "laplace"], d);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("summary.json") && err.contains("velmap fit CUBE"),
        "{err}"
    );
    assert_eq!(err.trim().lines().count(), 1, "one sentence: {err}");
}
