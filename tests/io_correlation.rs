//! The spatial correlation of a cube's noise (`src/cube/correlation.rs`): a mock with
//! `[noise_correlation]` writes its exact correlation as a DRP `RCORREL` table and reading it
//! back gives the mock's length; a table of another length moves the distances of the edges,
//! patches and anchors (`velmap map` shows them in summary.json, an explicit
//! `--min-pair-distance` wins); a malformed table is one sentence naming the file and the HDU
//! (exit 2); a cube without a table keeps the Westfall et al. 2019 length and today's distances.
mod common;
use std::path::{Path, PathBuf};
use std::process::Command;
use velmap::cube::correlation::{
    CorrelationPair, CorrelationSource, CorrelationTable, SpatialCorrelation,
};
use velmap::cube::write::{write_logcube_to, write_logcube_with_correlation};
use velmap::cube::Cube;
use velmap::fits::table::ColumnType;
use velmap::fits::{Card, ColumnFormat, ColumnSpec, ColumnValues, FitsWriter, Value};
use velmap::global::graph::EdgeSetConfig;
use velmap::mock::config::NoiseCorrelation;
use velmap::technique::AnchorConfig;

fn velmap(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_velmap"))
        .args(args)
        .output()
        .expect("run velmap")
}

fn ok(o: &std::process::Output) {
    assert!(
        o.status.success(),
        "exit {:?}: {}",
        o.status.code(),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A small noisy cube with real spectra (the shared 21 × 21 hexagon, independent noise).
fn small_cube() -> Cube {
    common::mocks::small_hexagon(30.0, 1).cube
}

/// The exact Gaussian correlation of length `l` on an `nx × ny` grid, pairs with ρ ≥ 1e-3.
fn gaussian_table(l: f64, nx: usize, ny: usize) -> CorrelationTable {
    let g = SpatialCorrelation {
        length_spaxels: l,
        ..SpatialCorrelation::westfall()
    };
    let mut pairs = Vec::new();
    for a in 0..nx * ny {
        for b in a..nx * ny {
            let (i, j) = ((a / ny, a % ny), (b / ny, b % ny));
            let d = (i.0 as f64 - j.0 as f64).hypot(i.1 as f64 - j.1 as f64);
            if g.rho(d) >= 1e-3 {
                pairs.push(CorrelationPair {
                    i,
                    j,
                    rho: g.rho(d),
                });
            }
        }
    }
    CorrelationTable {
        grid: (nx, ny),
        bbindex: 0,
        pairs,
    }
}

#[test]
fn a_mock_with_correlated_noise_writes_rcorrel_and_reads_back_its_length() {
    let d = tempfile::tempdir().unwrap();
    // Near the footprint's edge the renormalised kernel correlates more; on this ~1000-spaxel
    // hexagon (a MaNGA 91-fibre bundle's size) that raises L by 0.8% at 1.92 and 1.5% at 3.
    for length in [1.92, 3.0] {
        let mut cfg = common::mocks::small_hexagon_config(30.0);
        cfg.layout = velmap::mock::config::Layout::Hexagon {
            nx: 41,
            ny: 41,
            centre_x: 20,
            centre_y: 20,
            hex_radius_spaxels: 19.0,
            hex_orient_deg: 0.0,
        };
        cfg.noise_correlation = Some(NoiseCorrelation {
            length_spaxels: length,
        });
        let toml = d.path().join(format!("l{length}.toml"));
        std::fs::write(&toml, toml::to_string(&cfg).unwrap()).unwrap();
        let out = d.path().join(format!("l{length}"));
        ok(&velmap(&[
            "simulate",
            "--mock",
            toml.to_str().unwrap(),
            "--seed",
            "1",
            "--out",
            out.to_str().unwrap(),
        ]));
        let cube = velmap::cube::read(&out.join("cube.fits")).unwrap();
        let c = &cube.meta.noise_correlation;
        assert_eq!(c.source, CorrelationSource::Rcorrel);
        assert!(
            (c.length_spaxels / length - 1.0).abs() < 0.02,
            "L = {} read back for a mock of L = {length}",
            c.length_spaxels
        );
        // The table is the exact correlation: the nearest neighbours inside the footprint
        // are at the Gaussian's value.
        let at1 = c.by_distance[0];
        assert_eq!(at1.distance_spaxels, 1.0);
        assert!((at1.mean_rho - (-0.5 / (length * length)).exp()).abs() < 0.01);
    }
}

#[test]
fn a_mock_without_noise_correlation_writes_no_table() {
    // The paper mocks' set-up: `simulate` writes the plain LOGCUBE, byte for byte.
    let d = tempfile::tempdir().unwrap();
    let cfg = common::mocks::small_hexagon_config(30.0);
    assert!(cfg.noise_correlation.is_none());
    let toml = d.path().join("small.toml");
    std::fs::write(&toml, toml::to_string(&cfg).unwrap()).unwrap();
    let out = d.path().join("m");
    ok(&velmap(&[
        "simulate",
        "--mock",
        toml.to_str().unwrap(),
        "--seed",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]));
    let mock = velmap::mock::simulate(&cfg, 1, None).unwrap();
    assert!(mock.correlation.is_none());
    let bytes = std::fs::read(out.join("cube.fits")).unwrap();
    assert_eq!(
        bytes,
        write_logcube_to(&mock.cube, None, Vec::new()).unwrap()
    );
    let cube = velmap::cube::read(&out.join("cube.fits")).unwrap();
    assert_eq!(cube.meta.noise_correlation, SpatialCorrelation::westfall());
}

#[test]
fn a_cube_without_a_table_keeps_the_westfall_length_and_todays_distances() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("cube.fits");
    velmap::cube::write_logcube(&small_cube(), &p).unwrap();
    let c = velmap::cube::read(&p).unwrap().meta.noise_correlation;
    assert_eq!(c.length_spaxels, 1.92);
    assert_eq!(c.source, CorrelationSource::Westfall2019);
    let a = AnchorConfig::default().with_noise_correlation(&c);
    assert_eq!((a.min_radius, a.min_pair_distance), (5.0, 4.0));
    assert_eq!(a, AnchorConfig::default());
    let e = EdgeSetConfig::default().with_noise_correlation(&c);
    assert_eq!(e.neighbour_min_distance, 4.0);
    // Its spectra show no shared noise, so no bright-pair rule, as the defaults.
    assert!(!c.correlated());
    assert_eq!(e, EdgeSetConfig::default());
    let m = d.path().join("map");
    ok(&velmap(&[
        "map",
        p.to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]));
    let s = summary(&m);
    assert_eq!(
        s["input"]["noise_correlation"]["source"],
        "Westfall et al. 2019 default"
    );
    assert_eq!(s["input"]["noise_correlation"]["length_spaxels"], 1.92);
    assert_eq!(s["settings"]["anchors"]["min_pair_distance"], 4.0);
    assert_eq!(s["settings"]["anchors"]["min_radius"], 5.0);
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("summary.json")).unwrap()).unwrap()
}

#[test]
fn a_table_of_length_3_scales_the_distances_and_an_explicit_option_wins() {
    let d = tempfile::tempdir().unwrap();
    let cube = small_cube();
    let p = d.path().join("cube.fits");
    let table = gaussian_table(3.0, cube.nx, cube.ny);
    write_logcube_with_correlation(&cube, Some(&table), &p).unwrap();
    let c = velmap::cube::read(&p).unwrap().meta.noise_correlation;
    assert_eq!(c.source, CorrelationSource::Rcorrel);
    assert!(
        (c.length_spaxels - 3.0).abs() < 1e-6,
        "{}",
        c.length_spaxels
    );
    // 3 √(−2 ln 0.11) = 6.30 → 6 and 3 √(−2 ln 0.03) = 7.94 → 8 spaxels.
    let a = AnchorConfig::default().with_noise_correlation(&c);
    assert_eq!((a.min_radius, a.min_pair_distance), (8.0, 6.0));
    let e = EdgeSetConfig::default().with_noise_correlation(&c);
    assert_eq!(e.neighbour_min_distance, 6.0);
    // 3 √(−2 ln 0.01) = 9.10 → 9 spaxels between bright spectra.
    assert_eq!(e.bright_min_distance, 9.0);

    let m = d.path().join("map");
    ok(&velmap(&[
        "map",
        p.to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]));
    let s = summary(&m);
    assert_eq!(s["input"]["noise_correlation"]["source"], "RCORREL");
    let l = s["input"]["noise_correlation"]["length_spaxels"]
        .as_f64()
        .unwrap();
    assert!((l - 3.0).abs() < 1e-6);
    assert_eq!(s["settings"]["anchors"]["min_pair_distance"], 6.0);
    assert_eq!(s["settings"]["anchors"]["min_radius"], 8.0);

    let m = d.path().join("map-given");
    ok(&velmap(&[
        "map",
        p.to_str().unwrap(),
        "--min-pair-distance",
        "3",
        "--out",
        m.to_str().unwrap(),
    ]));
    let s = summary(&m);
    assert_eq!(s["settings"]["anchors"]["min_pair_distance"], 3.0);
    assert_eq!(s["settings"]["anchors"]["min_radius"], 8.0);

    // `velmap fit` of the map directory builds its neighbour edges from the same length (at
    // least 6 spaxels apart), unless --neighbour-min-distance is given.
    let neighbour_distances = |extra: &[&str], name: &str| -> Vec<f64> {
        let f = d.path().join(name);
        let mut a = vec![
            "fit",
            m.to_str().unwrap(),
            "--method",
            "laplace",
            "--out",
            f.to_str().unwrap(),
        ];
        a.extend_from_slice(extra);
        ok(&velmap(&a));
        let g = velmap::global::graph::Graph::read_csv(&f.join("edges.csv")).unwrap();
        g.edges
            .iter()
            .filter(|e| e.kind == velmap::global::graph::EdgeKind::SpaxelNeighbour)
            .map(|e| {
                let (na, nb) = (&g.nodes[e.a], &g.nodes[e.b]);
                (na.x - nb.x).hypot(na.y - nb.y)
            })
            .collect()
    };
    let auto = neighbour_distances(&[], "fit");
    assert!(
        !auto.is_empty() && auto.iter().all(|&x| x >= 6.0),
        "{auto:?}"
    );
    let given = neighbour_distances(&["--neighbour-min-distance", "1"], "fit-given");
    assert!(given.iter().any(|&x| x < 6.0), "{given:?}");
}

/// A binary-table extension HDU (header and data) named RCORREL, to append to a cube's bytes.
fn table_hdu(
    columns: &[(&str, ColumnType, ColumnValues)],
    nrows: usize,
    extra: &[Card],
) -> Vec<u8> {
    let specs: Vec<ColumnSpec> = columns
        .iter()
        .map(|(name, kind, _)| ColumnSpec {
            name: name.to_string(),
            format: ColumnFormat {
                repeat: 1,
                kind: *kind,
            },
            unit: None,
        })
        .collect();
    let mut cards = vec![Card::new("EXTNAME", Value::Str("RCORREL".into()), "")];
    cards.extend(extra.iter().cloned());
    let mut fw = FitsWriter::new(Vec::new());
    fw.begin_table(&specs, nrows, &cards).unwrap();
    let values: Vec<&ColumnValues> = columns.iter().map(|c| &c.2).collect();
    fw.write_rows(&specs, &values, nrows).unwrap();
    let bytes = fw.finish().unwrap();
    // Without the empty primary HDU the writer puts first (one header block).
    bytes[2880..].to_vec()
}

fn covshape(n: usize) -> Card {
    Card::new("COVSHAPE", Value::Str(format!("({n}, {n})")), "")
}

/// The columns of a two-row table: (0,0)–(1,0) and (0,0)–(0,1), with `rho`.
fn columns(rho: ColumnValues) -> Vec<(&'static str, ColumnType, ColumnValues)> {
    vec![
        ("INDXI_C1", ColumnType::I32, ColumnValues::I32(vec![0, 0])),
        ("INDXI_C2", ColumnType::I32, ColumnValues::I32(vec![0, 0])),
        ("INDXJ_C1", ColumnType::I32, ColumnValues::I32(vec![1, 0])),
        ("INDXJ_C2", ColumnType::I32, ColumnValues::I32(vec![0, 1])),
        ("RHOIJ", rho.kind(), rho),
    ]
}

fn with_table(dir: &Path, name: &str, cube: &[u8], table: Vec<u8>) -> PathBuf {
    let p = dir.join(name);
    let mut b = cube.to_vec();
    b.extend(table);
    std::fs::write(&p, b).unwrap();
    p
}

#[test]
fn a_malformed_table_is_one_sentence_naming_the_file_and_the_hdu() {
    let d = tempfile::tempdir().unwrap();
    let cube = small_cube();
    let n = cube.nspaxels();
    let base = write_logcube_to(&cube, None, Vec::new()).unwrap();
    let rho = || ColumnValues::F64(vec![0.8, 0.8]);
    let good = with_table(
        d.path(),
        "good.fits",
        &base,
        table_hdu(&columns(rho()), 2, &[covshape(n)]),
    );
    let c = velmap::cube::read(&good).unwrap().meta.noise_correlation;
    assert_eq!(c.source, CorrelationSource::Rcorrel);
    // ρ(1) = 0.8: L = 1 / √(−2 ln 0.8).
    assert!((c.length_spaxels - 1.0 / (-2.0 * 0.8f64.ln()).sqrt()).abs() < 1e-6);

    let mut no_rho = columns(rho());
    no_rho.pop();
    let mut far = columns(rho());
    far[2].2 = ColumnValues::I32(vec![-1, 0]);
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "no-rhoij",
            table_hdu(&no_rho, 2, &[covshape(n)]),
            "has no RHOIJ column",
        ),
        (
            "covariance",
            table_hdu(
                &columns(rho()),
                2,
                &[
                    covshape(n),
                    Card::new("COVTYPE", Value::Str("Covariance".into()), ""),
                ],
            ),
            "COVTYPE is 'Covariance'",
        ),
        (
            "rho-too-big",
            table_hdu(
                &columns(ColumnValues::F64(vec![0.8, 1.5])),
                2,
                &[covshape(n)],
            ),
            "RHOIJ = 1.5",
        ),
        (
            "integer-rho",
            table_hdu(&columns(ColumnValues::I32(vec![1, 1])), 2, &[covshape(n)]),
            "not one float per row",
        ),
        (
            "no-covshape",
            table_hdu(&columns(rho()), 2, &[]),
            "no COVSHAPE",
        ),
        ("outside", table_hdu(&far, 2, &[covshape(n)]), "outside its"),
        (
            "small-covshape",
            table_hdu(&columns(rho()), 2, &[covshape(1)]),
            "outside its 1 spaxels",
        ),
        (
            "flat",
            table_hdu(
                &columns(ColumnValues::F64(vec![1.0, 1.0])),
                2,
                &[covshape(n)],
            ),
            "like a Gaussian",
        ),
    ];
    for (name, table, expect) in cases {
        let p = with_table(d.path(), &format!("{name}.fits"), &base, table);
        let e = velmap::cube::read(&p).unwrap_err().to_string();
        assert!(e.contains("HDU 6 (RCORREL)"), "{name}: {e}");
        assert!(e.contains(expect), "{name}: expected '{expect}' in: {e}");
        let o = velmap(&["info", p.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{name}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(err.lines().count(), 1, "{name}: {err}");
        assert!(err.contains(&p.display().to_string()), "{name}: {err}");
        assert!(o.stdout.is_empty(), "{name}");
    }
}

/// `fit_summary.json` of `velmap fit INPUT --method laplace --out DIR` with `extra` options.
fn fit_summary(input: &Path, dir: &Path, extra: &[&str]) -> serde_json::Value {
    let mut a = vec![
        "fit",
        input.to_str().unwrap(),
        "--method",
        "laplace",
        "--out",
        dir.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    ok(&velmap(&a));
    serde_json::from_slice(&std::fs::read(dir.join("fit_summary.json")).unwrap()).unwrap()
}

fn eta_length(s: &serde_json::Value) -> f64 {
    s["eta_correlation_length_spaxels"].as_f64().unwrap()
}

#[test]
fn the_realistic_models_eta_field_takes_the_cubes_correlation_length() {
    // `correlation_length_spaxels = "cube"` (the `realistic` model): the η field of a cube
    // with an L = 3 table has ℓ = 3, from the cube and from its map directory alike; without
    // a table ℓ is the Westfall et al. length; a number in a model file stays that number.
    let d = tempfile::tempdir().unwrap();
    let cube = small_cube();
    let with = d.path().join("l3.fits");
    write_logcube_with_correlation(&cube, Some(&gaussian_table(3.0, cube.nx, cube.ny)), &with)
        .unwrap();
    let without = d.path().join("plain.fits");
    velmap::cube::write_logcube(&cube, &without).unwrap();
    let realistic = ["--model", "realistic"];

    let s = fit_summary(&with, &d.path().join("fit-l3"), &realistic);
    assert!((eta_length(&s) - 3.0).abs() < 1e-6, "{}", eta_length(&s));
    // The model record is the resolved one: the ℓ used, not the word.
    let recorded = &s["model"]["shared_noise"]["correlation_length_spaxels"];
    assert!(
        (recorded.as_f64().unwrap() - 3.0).abs() < 1e-6,
        "{recorded}"
    );

    let m = d.path().join("map-l3");
    ok(&velmap(&[
        "map",
        with.to_str().unwrap(),
        "--out",
        m.to_str().unwrap(),
    ]));
    let s = fit_summary(&m, &d.path().join("fit-map-l3"), &realistic);
    assert!((eta_length(&s) - 3.0).abs() < 1e-6, "{}", eta_length(&s));

    let s = fit_summary(&without, &d.path().join("fit-plain"), &realistic);
    assert_eq!(eta_length(&s), 1.92);

    // The default `auto` takes `realistic` for the cube whose table says its noise is
    // correlated; `robust` has independent η whatever the cube.
    let s = fit_summary(&with, &d.path().join("fit-auto"), &[]);
    assert_eq!(s["model"]["name"], "realistic");
    assert!((eta_length(&s) - 3.0).abs() < 1e-6, "{}", eta_length(&s));
    let s = fit_summary(&with, &d.path().join("fit-robust"), &["--model", "robust"]);
    assert_eq!(eta_length(&s), 0.0);

    // The realistic model file with its η length set to `value` (TOML text), at `name`.
    let model_with_length = |name: &str, value: &str| {
        let p = d.path().join(name);
        std::fs::write(
            &p,
            include_str!("../models/global/realistic.toml").replace(
                "correlation_length_spaxels = \"cube\"",
                &format!("correlation_length_spaxels = {value}"),
            ),
        )
        .unwrap();
        p
    };
    let fixed = model_with_length("fixed.toml", "2.5");
    let s = fit_summary(
        &with,
        &d.path().join("fit-fixed"),
        &["--model", fixed.to_str().unwrap()],
    );
    assert_eq!(eta_length(&s), 2.5);

    // A word other than "cube" is one sentence naming the file, exit 2.
    let bad = model_with_length("bad.toml", "\"cubes\"");
    let o = velmap(&[
        "fit",
        with.to_str().unwrap(),
        "--model",
        bad.to_str().unwrap(),
        "--out",
        d.path().join("fit-bad").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.contains("bad.toml") && err.contains("\"cube\""),
        "{err}"
    );
}
