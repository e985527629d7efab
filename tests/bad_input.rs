//! The bad-input corpus (DESIGN §10): malformed files built at test time, each of which must
//! make `velmap info` exit with code 2, print exactly one line on stderr naming the file,
//! print nothing on stdout and write nothing.
mod common;
use common::*;
use std::path::{Path, PathBuf};
use std::process::Command;
use velmap::fits::{Card, Value};

fn velmap(args: &[&str], cwd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_velmap"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run velmap")
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// Run `velmap info` on `file` and check the failure contract; `expect` must appear in the
/// message (lower-case comparison).
fn refuses(dir: &Path, file: &Path, expect: &str) {
    let before = listing(dir);
    let out = velmap(&["info", file.to_str().unwrap()], dir);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}: exit {:?}, stderr {stderr}",
        file.display(),
        out.status.code()
    );
    assert!(
        out.stdout.is_empty(),
        "{}: stdout not empty",
        file.display()
    );
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(
        lines.len(),
        1,
        "{}: stderr should be one line: {stderr}",
        file.display()
    );
    assert!(
        lines[0].contains(&file.display().to_string()),
        "message does not name the file: {}",
        lines[0]
    );
    assert!(
        lines[0].to_lowercase().contains(&expect.to_lowercase()),
        "expected '{expect}' in: {}",
        lines[0]
    );
    assert_eq!(
        listing(dir),
        before,
        "{}: something was written",
        file.display()
    );
    println!("{}", lines[0]);
}

fn put(dir: &Path, name: &str, bytes: &[u8]) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

fn without(mut h: Vec<H>, name: &str) -> Vec<H> {
    h.retain(|x| {
        !x.cards
            .iter()
            .any(|c| c.key == "EXTNAME" && c.value == Some(Value::Str(name.into())))
    });
    h
}

fn replace(mut h: Vec<H>, name: &str, new: H) -> Vec<H> {
    let i = h
        .iter()
        .position(|x| {
            x.cards
                .iter()
                .any(|c| c.key == "EXTNAME" && c.value == Some(Value::Str(name.into())))
        })
        .unwrap();
    h[i] = new;
    h
}

const NX: usize = 3;
const NY: usize = 2;
const NW: usize = 40;
const N: usize = NX * NY * NW;

fn wave() -> Vec<f64> {
    (0..NW)
        .map(|k| 3621.596 * 10f64.powf(1e-4 * k as f64))
        .collect()
}

#[test]
fn the_valid_base_case_is_accepted() {
    // The corpus below is built by breaking this file; it must itself be fine.
    let d = tempfile::tempdir().unwrap();
    let p = put(d.path(), "ok.fits", &fits_bytes(&manga_hdus(NX, NY, NW)));
    let out = velmap(
        &["info", p.to_str().unwrap(), "--min-good-pixels", "10"],
        d.path(),
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("MaNGA DRP LOGCUBE") && s.contains("6 of 6 spaxels selected"),
        "{s}"
    );
}

#[test]
fn truncated_files() {
    let d = tempfile::tempdir().unwrap();
    let full = fits_bytes(&manga_hdus(NX, NY, NW));
    refuses(
        d.path(),
        &put(d.path(), "trunc-data.fits", &full[..full.len() / 2 + 100]),
        "truncated",
    );
    refuses(
        d.path(),
        &put(d.path(), "trunc-header.fits", &full[..1000]),
        "truncated",
    );
    let gz = gzip(&full);
    refuses(
        d.path(),
        &put(d.path(), "trunc.fits.gz", &gz[..gz.len() / 2]),
        "",
    );
    refuses(d.path(), &put(d.path(), "empty.fits", b""), "is empty");
}

#[test]
fn not_fits_and_not_text() {
    let d = tempfile::tempdir().unwrap();
    let png = [
        0x89u8, b'P', b'N', b'G', 13, 10, 26, 10, 0, 0, 0, 13, b'I', b'H', b'D', b'R', 0, 0, 1, 0,
    ];
    refuses(
        d.path(),
        &put(d.path(), "image.fits", &png),
        "neither a FITS file nor a text spectrum",
    );
    refuses(
        d.path(),
        &put(d.path(), "words.txt", b"this is not\na spectrum at all\n"),
        "neither a FITS file nor a text spectrum",
    );
    refuses(
        d.path(),
        &put(
            d.path(),
            "late-words.txt",
            b"4000 1 1 1\n4001 1 1 1\nhello there\n",
        ),
        "not numeric columns",
    );
    refuses(
        d.path(),
        &put(d.path(), "cols.txt", b"4000 1 2 1 5\n4001 1 2 1 5\n"),
        "5 columns",
    );
    refuses(d.path(), &d.path().join("missing.fits"), "no such file");
    let sub = d.path().join("adir");
    std::fs::create_dir(&sub).unwrap();
    refuses(d.path(), &sub, "is a directory");
}

#[test]
fn missing_ivar_and_disagreeing_shapes() {
    let d = tempfile::tempdir().unwrap();
    refuses(
        d.path(),
        &put(
            d.path(),
            "noivar.fits",
            &fits_bytes(&without(manga_hdus(NX, NY, NW), "IVAR")),
        ),
        "no IVAR",
    );
    let short = image(
        "IVAR",
        &[NX, NY, NW - 1],
        Data::F32(vec![1.0; NX * NY * (NW - 1)]),
        vec![],
    );
    refuses(
        d.path(),
        &put(
            d.path(),
            "shapes.fits",
            &fits_bytes(&replace(manga_hdus(NX, NY, NW), "IVAR", short)),
        ),
        "must agree",
    );
    let w = image(
        "WAVE",
        &[NW + 2],
        Data::F64((0..NW + 2).map(|k| 4000.0 + k as f64).collect()),
        vec![],
    );
    refuses(
        d.path(),
        &put(
            d.path(),
            "wavelen.fits",
            &fits_bytes(&replace(manga_hdus(NX, NY, NW), "WAVE", w)),
        ),
        "42 wavelengths",
    );
    let mut m = manga_hdus(NX, NY, NW);
    m.truncate(1); // primary only
    refuses(
        d.path(),
        &put(d.path(), "primary-only.fits", &fits_bytes(&m)),
        "no FLUX or DATA",
    );
}

#[test]
fn bad_wavelengths() {
    let d = tempfile::tempdir().unwrap();
    let mut w = wave();
    w.swap(10, 11);
    let h = replace(
        manga_hdus(NX, NY, NW),
        "WAVE",
        image("WAVE", &[NW], Data::F64(w), vec![]),
    );
    refuses(
        d.path(),
        &put(d.path(), "decreasing.fits", &fits_bytes(&h)),
        "not strictly increasing",
    );
    let mut w = wave();
    w[5] = f64::NAN;
    let h = replace(
        manga_hdus(NX, NY, NW),
        "WAVE",
        image("WAVE", &[NW], Data::F64(w), vec![]),
    );
    refuses(
        d.path(),
        &put(d.path(), "nanwave.fits", &fits_bytes(&h)),
        "not a finite positive number",
    );
    refuses(
        d.path(),
        &put(
            d.path(),
            "decreasing.txt",
            b"4000 1 1 1\n3999 1 1 1\n4001 1 1 1\n",
        ),
        "not strictly increasing",
    );
}

#[test]
fn all_masked_and_negative_ivar() {
    let d = tempfile::tempdir().unwrap();
    let h = replace(
        manga_hdus(NX, NY, NW),
        "MASK",
        image("MASK", &[NX, NY, NW], Data::I32(vec![1 << 10; N]), vec![]),
    );
    refuses(
        d.path(),
        &put(d.path(), "allmasked.fits", &fits_bytes(&h)),
        "no usable pixel",
    );
    let h = replace(
        manga_hdus(NX, NY, NW),
        "IVAR",
        image("IVAR", &[NX, NY, NW], Data::F32(vec![0.0; N]), vec![]),
    );
    refuses(
        d.path(),
        &put(d.path(), "zeroivar.fits", &fits_bytes(&h)),
        "no usable pixel",
    );
    let mut iv = vec![1.0f32; N];
    iv[17] = -3.0;
    let h = replace(
        manga_hdus(NX, NY, NW),
        "IVAR",
        image("IVAR", &[NX, NY, NW], Data::F32(iv), vec![]),
    );
    refuses(
        d.path(),
        &put(d.path(), "negivar.fits", &fits_bytes(&h)),
        "negative",
    );
    refuses(
        d.path(),
        &put(
            d.path(),
            "negivar.txt",
            b"4000 1 1 1\n4001 1 -1 1\n4002 1 1 1\n",
        ),
        "negative",
    );
    refuses(
        d.path(),
        &put(
            d.path(),
            "allflagged.txt",
            b"4000 1 1 0\n4001 1 1 0\n4002 1 1 0\n",
        ),
        "no usable pixel",
    );
}

#[test]
fn zero_size_axes_and_huge_claims() {
    let d = tempfile::tempdir().unwrap();
    let h = replace(
        manga_hdus(NX, NY, NW),
        "FLUX",
        image("FLUX", &[NX, 0, NW], Data::F32(vec![]), vec![]),
    );
    refuses(
        d.path(),
        &put(d.path(), "zeroaxis.fits", &fits_bytes(&h)),
        "zero-length axis",
    );
    // A header claiming a 200000 × 200000 × 4563 cube (1.6 PB of data), with no data behind it.
    let mut bytes = fits_bytes(&manga_hdus(NX, NY, NW)[..1]);
    let mut w = velmap::fits::FitsWriter::new(Vec::new());
    // Write only the header of a huge FLUX HDU by building its cards by hand.
    let cards: Vec<Card> = vec![s("EXTNAME", "FLUX")];
    let _ = &mut w;
    let mut hdr = String::new();
    for c in [
        Card::new("XTENSION", Value::Str("IMAGE".into()), ""),
        Card::new("BITPIX", Value::Int(-32), ""),
        Card::new("NAXIS", Value::Int(3), ""),
        Card::new("NAXIS1", Value::Int(200_000), ""),
        Card::new("NAXIS2", Value::Int(200_000), ""),
        Card::new("NAXIS3", Value::Int(4563), ""),
        Card::new("PCOUNT", Value::Int(0), ""),
        Card::new("GCOUNT", Value::Int(1), ""),
    ]
    .iter()
    .chain(cards.iter())
    {
        hdr.push_str(&velmap::fits::format_card(c));
    }
    hdr.push_str(&format!("{:<80}", "END"));
    while hdr.len() % 2880 != 0 {
        hdr.push(' ');
    }
    bytes.extend_from_slice(hdr.as_bytes());
    bytes.extend_from_slice(&[0u8; 2880]);
    // A plain file is refused by its length (the data cannot be there); a gzip stream,
    // whose length is unknown until inflated, by the memory the cube would need.
    refuses(
        d.path(),
        &put(d.path(), "huge.fits", &bytes),
        "declares 730080000000000 bytes of data but only 2880 remain",
    );
    refuses(
        d.path(),
        &put(d.path(), "huge.fits.gz", &gzip(&bytes)),
        "memory",
    );
    // A header that never ends: 1100 blocks of cards without END.
    let mut endless = String::new();
    endless.push_str(&format!("{:<80}", "SIMPLE  =                    T"));
    for i in 0..(1100 * 36 - 1) {
        endless.push_str(&format!(
            "{:<80}",
            format!("KEY{:05}=                    {}", i % 100000, i)
        ));
    }
    refuses(
        d.path(),
        &put(d.path(), "endless.fits", endless.as_bytes()),
        "no END card",
    );
}

#[test]
fn corrupt_gzip() {
    let d = tempfile::tempdir().unwrap();
    let mut gz = gzip(&fits_bytes(&manga_hdus(NX, NY, NW)));
    let mid = gz.len() / 2;
    for b in &mut gz[mid..mid + 64] {
        *b ^= 0x5a;
    }
    refuses(d.path(), &put(d.path(), "corrupt.fits.gz", &gz), "gzip");
    refuses(
        d.path(),
        &put(
            d.path(),
            "fake.fits.gz",
            &[0x1f, 0x8b, 8, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12],
        ),
        "",
    );
}

#[test]
fn muse_without_stat_and_tile_compressed() {
    let d = tempfile::tempdir().unwrap();
    let mut h = manga_hdus(NX, NY, NW);
    h = without(h, "IVAR");
    h = without(h, "MASK");
    let h = replace(
        h,
        "FLUX",
        image(
            "DATA",
            &[NX, NY, NW],
            Data::F32(vec![1.0; N]),
            vec![
                s("CTYPE3", "AWAV"),
                f("CRVAL3", 4800.0),
                f("CD3_3", 1.25),
                f("CRPIX3", 1.0),
            ],
        ),
    );
    refuses(
        d.path(),
        &put(d.path(), "nostat.fits", &fits_bytes(&h)),
        "no STAT",
    );
    let mut h = manga_hdus(NX, NY, NW);
    h[1].cards.push(card("ZIMAGE", Value::Logical(true)));
    refuses(
        d.path(),
        &put(d.path(), "tiles.fits", &fits_bytes(&h)),
        "tile-compressed",
    );
}

#[test]
fn bad_options_are_refused_in_one_line() {
    let d = tempfile::tempdir().unwrap();
    let p = put(d.path(), "ok.fits", &fits_bytes(&manga_hdus(NX, NY, NW)));
    let out = velmap(
        &["info", p.to_str().unwrap(), "--min-good-fraction", "1.5"],
        d.path(),
    );
    assert_eq!(out.status.code(), Some(2));
    let e = String::from_utf8_lossy(&out.stderr);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains("--min-good-fraction"), "{e}");
}

#[test]
fn existing_output_is_not_overwritten_without_force() {
    // Library path: the all-or-nothing output set refuses before anything is written.
    let d = tempfile::tempdir().unwrap();
    let target = d.path().join("cube.fits");
    std::fs::write(&target, b"precious").unwrap();
    let mut out = velmap::OutputSet::new(d.path(), false).unwrap();
    let e = out.reserve("cube.fits").unwrap_err().to_string();
    assert!(e.contains("cube.fits") && e.contains("--force"), "{e}");
    assert_eq!(std::fs::read(&target).unwrap(), b"precious");
}

#[test]
fn existing_output_without_force_through_the_cli() {
    // `velmap simulate` into a directory that already holds its outputs: refused before any
    // work, one line naming the file, nothing changed; with --force it is replaced.
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("sim");
    let run = |force: bool| {
        let mut a = vec![
            "simulate",
            "--mock",
            "paper-1d",
            "--seed",
            "3",
            "--out",
            out.to_str().unwrap(),
        ];
        if force {
            a.push("--force");
        }
        velmap(&a, d.path())
    };
    assert_eq!(run(false).status.code(), Some(0));
    let before = listing(&out);
    let bytes = std::fs::read(out.join("cube.fits")).unwrap();
    let o = run(false);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.contains("cube.fits") && e.contains("--force"), "{e}");
    assert_eq!(listing(&out), before);
    assert_eq!(std::fs::read(out.join("cube.fits")).unwrap(), bytes);
    // Same seed, same bytes (the writer is deterministic).
    assert_eq!(run(true).status.code(), Some(0));
    assert_eq!(std::fs::read(out.join("cube.fits")).unwrap(), bytes);
}
