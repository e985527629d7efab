//! Fuzzing the readers (issue 12): proptest mutates the small files of `tests/data/fuzz/`
//! (cubes, a text spectrum, an `edges.csv` and a `pairs.csv`; see its README) and feeds
//! them to the cube reader and the two edge-file parsers. Whatever the bytes, a reader must
//! return within 10 s without panicking, and either refuse with one line naming the file,
//! or return data that keep the readers' promises (shapes that agree; edges with finite,
//! bounded values between spaxels on the grid).
//!
//! Bounded for CI: 400 cases per target by default (about 10 s in all on 2 cores);
//! `FUZZ_CASES=N` runs more.
use proptest::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Duration;
use velmap::global::graph::{Graph, MAX_ABS_DV_KMS, MAX_GRID_SIDE, MIN_SIGMA_KMS};

fn corpus(ext: &[&str]) -> Vec<(String, Vec<u8>)> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/fuzz");
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().into_owned();
            ext.iter().any(|x| n.ends_with(x))
        })
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    v.sort();
    assert!(!v.is_empty(), "no corpus files {ext:?} in {}", d.display());
    v
}

fn cases() -> u32 {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(400)
}

/// One change to a file's bytes; positions are fractions of the length.
#[derive(Debug, Clone)]
enum Mutation {
    /// Replace one byte.
    Byte(f64, u8),
    /// Replace a digit by another (keeps FITS cards and CSV numbers plausible).
    Digit(f64, u8),
    /// Cut the file here.
    Truncate(f64),
    /// Insert bytes here.
    Insert(f64, Vec<u8>),
    /// Repeat a span (a duplicated block, card or row).
    Repeat(f64, f64),
    /// Replace the CSV field or FITS value around here by a hostile token.
    Token(f64, usize),
}

const TOKENS: &[&str] = &[
    "nan",
    "inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e-300",
    "-1",
    "0",
    "99999",
    "",
    "abc",
    "18446744073709551616",
    "-0",
    "2147483648",
    "1E10",
    "  ",
    "\u{1b}[31m",
    "\0",
];

fn mutation() -> impl Strategy<Value = Mutation> {
    let f = 0.0f64..1.0;
    prop_oneof![
        (f.clone(), any::<u8>()).prop_map(|(p, b)| Mutation::Byte(p, b)),
        (f.clone(), 0u8..10).prop_map(|(p, d)| Mutation::Digit(p, d)),
        f.clone().prop_map(Mutation::Truncate),
        (f.clone(), proptest::collection::vec(any::<u8>(), 1..16))
            .prop_map(|(p, b)| Mutation::Insert(p, b)),
        (f.clone(), f.clone()).prop_map(|(p, q)| Mutation::Repeat(p, q)),
        (f, 0..TOKENS.len()).prop_map(|(p, t)| Mutation::Token(p, t)),
    ]
}

fn at(p: f64, len: usize) -> usize {
    ((p * len as f64) as usize).min(len.saturating_sub(1))
}

fn apply(mut b: Vec<u8>, muts: &[Mutation]) -> Vec<u8> {
    for m in muts {
        if b.is_empty() {
            break;
        }
        let n = b.len();
        match m {
            Mutation::Byte(p, v) => b[at(*p, n)] = *v,
            Mutation::Digit(p, d) => {
                let i = at(*p, n);
                if let Some(j) = (i..n).chain(0..i).find(|&j| b[j].is_ascii_digit()) {
                    b[j] = b'0' + d;
                }
            }
            Mutation::Truncate(p) => b.truncate(at(*p, n)),
            Mutation::Insert(p, v) => {
                let i = at(*p, n);
                b.splice(i..i, v.iter().copied());
            }
            Mutation::Repeat(p, q) => {
                let i = at(*p, n);
                let j = (i + 1 + at(*q, 4000)).min(n);
                let span = b[i..j].to_vec();
                b.splice(j..j, span);
            }
            Mutation::Token(p, t) => {
                // The field around position p: between separators of CSV (',' '\n') or a
                // FITS value (after "= ", up to '/' or the card's end).
                let i = at(*p, n);
                let sep = |c: u8| c == b',' || c == b'\n' || c == b'/' || c == b'=';
                let lo = (0..i).rev().find(|&k| sep(b[k])).map_or(0, |k| k + 1);
                let hi = (i..n).find(|&k| sep(b[k])).unwrap_or(n);
                b.splice(lo..hi, TOKENS[*t].bytes());
            }
        }
    }
    b
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// Run `f` on another thread; fail if it panics or takes more than 10 s.
fn bounded<T: Send + 'static>(what: &str, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f));
        let _ = tx.send(r);
    });
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(Ok(v)) => v,
        Ok(Err(_)) => panic!("{what}: the reader panicked"),
        Err(_) => panic!("{what}: the reader did not return within 10 s"),
    }
}

fn check_error(e: &velmap::Error, path: &Path) -> Result<(), TestCaseError> {
    let m = e.to_string();
    prop_assert!(
        m.contains(&path.display().to_string()),
        "message does not name the file: {m}"
    );
    prop_assert!(!m.contains('\n'), "message is not one line: {m:?}");
    Ok(())
}

fn write_case(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn check_graph(g: &Graph) -> Result<(), TestCaseError> {
    prop_assert!(g.reference < g.nodes.len());
    for n in &g.nodes {
        for v in [n.x, n.y] {
            prop_assert!(
                v.is_nan() || (v >= 0.0 && v < MAX_GRID_SIDE as f64),
                "coordinate {v}"
            );
        }
    }
    for e in &g.edges {
        prop_assert!(e.a < g.nodes.len() && e.b < g.nodes.len());
        if !e.dv_kms.is_nan() {
            prop_assert!(e.dv_kms.abs() <= MAX_ABS_DV_KMS, "dv {}", e.dv_kms);
            prop_assert!(
                e.sigma_kms >= MIN_SIGMA_KMS && e.sigma_kms <= MAX_ABS_DV_KMS,
                "sigma {}",
                e.sigma_kms
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: cases(),
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn the_cube_reader_refuses_or_reads_consistently(
        seed in any::<prop::sample::Index>(),
        muts in proptest::collection::vec(mutation(), 1..6),
        regzip in any::<bool>(),
    ) {
        let seeds = corpus(&[".fits", ".fits.gz", ".txt"]);
        let (name, bytes) = seed.get(&seeds).clone();
        let mut b = apply(bytes, &muts);
        // Mutate inside a gzip stream too, not only its compressed bytes.
        if regzip && !name.ends_with(".gz") {
            b = gzip(&b);
        }
        let d = tempfile::tempdir().unwrap();
        let p = write_case(d.path(), &format!("case-{name}"), &b);
        let p2 = p.clone();
        let r = bounded(&name, move || velmap::cube::read(&p2));
        match r {
            Ok(c) => {
                let n = c.nx * c.ny * c.wave_aa.len();
                prop_assert!(n > 0);
                prop_assert_eq!(c.flux.len(), n);
                prop_assert_eq!(c.ivar.len(), n);
                prop_assert_eq!(c.good.len(), n);
                prop_assert!(c.wave_aa.windows(2).all(|w| w[1] > w[0]));
                if let Some(z) = c.meta.redshift {
                    let (lo, hi) = velmap::consts::Z_RANGE;
                    prop_assert!(z > lo && z < hi);
                }
            }
            Err(e) => check_error(&e, &p)?,
        }
    }

    #[test]
    fn the_edge_file_parsers_refuse_or_return_valid_edges(
        which in any::<bool>(),
        muts in proptest::collection::vec(mutation(), 1..6),
    ) {
        let (name, bytes) = corpus(&[if which { "edges.csv" } else { "pairs.csv" }]).remove(0);
        let b = apply(bytes, &muts);
        let d = tempfile::tempdir().unwrap();
        let p = write_case(d.path(), &name, &b);
        let p2 = p.clone();
        let r = bounded(&name, move || {
            if which { Graph::read_csv(&p2) } else { Graph::read_pairs_csv(&p2) }
        });
        match r {
            Ok(g) => check_graph(&g)?,
            Err(e) => check_error(&e, &p)?,
        }
    }
}

#[test]
fn the_unmutated_corpus_is_read() {
    let d = tempfile::tempdir().unwrap();
    for (name, bytes) in corpus(&[".fits", ".fits.gz", ".txt"]) {
        let p = write_case(d.path(), &name, &bytes);
        velmap::cube::read(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    let (_, e) = corpus(&["edges.csv"]).remove(0);
    let g = Graph::read_csv(&write_case(d.path(), "edges.csv", &e)).unwrap();
    assert_eq!(g.edges.len(), 30);
    let (_, p) = corpus(&["pairs.csv"]).remove(0);
    let g = Graph::read_pairs_csv(&write_case(d.path(), "pairs.csv", &p)).unwrap();
    assert_eq!(g.edges.len(), 30);
}
