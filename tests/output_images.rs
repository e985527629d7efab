//! The generic FITS writer: write, read back with velmap's own reader, compare exactly
//! (values, dtypes, keywords, block alignment); astropy reads the products in python/tests.

#[path = "common/fits_file.rs"]
mod fits_file;
use fits_file::FitsFile;
use velmap::cube::HeaderValue;
use velmap::output::images::{
    write_fits, write_images, Card, ColumnData, Hdu, ImageData, ImageHdu, TableColumn, TableHdu,
};

/// A (possibly long, CONTINUE-convention) string keyword of the primary header.
fn read_long_string(f: &mut FitsFile, key: &str) -> String {
    f.primary_hdu().unwrap().read_key::<String>(f, key).unwrap()
}

/// The raw 80-column header cards of the HDU last asked for.
fn raw_cards(f: &mut FitsFile, h: fits_file::H) -> Vec<String> {
    f.records(h)
}

fn sample(long: &str) -> (Vec<Card>, Vec<Hdu>) {
    let (nx, ny, nz) = (5usize, 3usize, 2usize);
    let vel: Vec<f64> = (0..nx * ny)
        .map(|i| {
            if i == 7 {
                f64::NAN
            } else {
                i as f64 * 1.5 - 3.1
            }
        })
        .collect();
    let f32img: Vec<f32> = (0..nz * ny * nx).map(|i| (i as f32).sqrt() * 0.1).collect();
    let mask: Vec<i32> = (0..nx * ny).map(|i| (i % 4) as i32 * 3 - 1).collect();
    let primary = vec![
        Card::str("VELMAPV", "0.1.0", "velmap version"),
        Card::float("CRVAL1", 205.4384, "RA of reference pixel [deg]"),
        Card::float("CD1_1", -0.000138888888888889, ""),
        Card::float("THIRD", 1.0 / 3.0, "exact round trip"),
        Card::float("UNDEF", f64::NAN, "no value"),
        Card::int("NSPAX", -42, "integer"),
        Card::str("CONFIG", long, "long string"),
        Card::comment("a comment card"),
    ];
    let hdus = vec![
        Hdu::Image(
            ImageHdu::new("VEL", vec![ny, nx], ImageData::F64(vel)).with_cards([
                Card::str("BUNIT", "km/s", "unit"),
                Card::str("ERRDATA", "VEL_IVAR", ""),
                Card::str("EXTNAME", "VEL", "updated, not duplicated"),
            ]),
        ),
        Hdu::Image(ImageHdu::new(
            "CUBE",
            vec![nz, ny, nx],
            ImageData::F32(f32img),
        )),
        Hdu::Image(ImageHdu::new(
            "VEL_MASK",
            vec![ny, nx],
            ImageData::I32(mask),
        )),
        Hdu::Table(TableHdu {
            name: "HYPER".into(),
            columns: vec![
                TableColumn::new(
                    "name",
                    None,
                    ColumnData::Str(vec!["tau".into(), "s".into(), "nu_dof".into()]),
                ),
                TableColumn::new(
                    "mean",
                    Some("km/s"),
                    ColumnData::F64(vec![3.25, 1.0 / 7.0, f64::NAN]),
                ),
                TableColumn::new("n", None, ColumnData::I64(vec![1, -2, i64::MAX])),
            ],
            cards: vec![Card::str("HDUCLAS1", "SUMMARY", "")],
        }),
    ];
    (primary, hdus)
}

#[test]
fn round_trip_exact_and_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.fits");
    let long: String = (0..40)
        .map(|i| format!("{{\"k{i}\": 'v{i}'}} "))
        .collect::<String>()
        .trim_end()
        .to_string();
    let (primary, hdus) = sample(&long);
    write_fits(&p, &primary, &hdus).unwrap();

    let mut f = FitsFile::open(&p).unwrap();
    assert_eq!(f.num_hdus(), 5);
    let ph = f.primary_hdu().unwrap();
    assert_eq!(ph.read_key::<String>(&mut f, "VELMAPV").unwrap(), "0.1.0");
    assert_eq!(ph.read_key::<f64>(&mut f, "CRVAL1").unwrap(), 205.4384);
    assert_eq!(
        ph.read_key::<f64>(&mut f, "CD1_1").unwrap(),
        -0.000138888888888889
    );
    assert_eq!(ph.read_key::<f64>(&mut f, "THIRD").unwrap(), 1.0 / 3.0);
    assert_eq!(ph.read_key::<i64>(&mut f, "NSPAX").unwrap(), -42);
    assert_eq!(read_long_string(&mut f, "CONFIG"), long);
    let cards = raw_cards(&mut f, ph);
    assert!(cards
        .iter()
        .any(|c| c.starts_with("UNDEF   =")
            && !c[10..30].trim().chars().any(|ch| ch.is_ascii_digit())));
    assert!(cards
        .iter()
        .any(|c| c.starts_with("COMMENT a comment card")));
    assert!(cards.iter().any(|c| c.starts_with("CONTINUE")));
    assert!(!cards
        .iter()
        .any(|c| c.starts_with("DATE") || c.starts_with("CHECKSUM")));

    let Hdu::Image(vel) = &hdus[0] else {
        unreachable!()
    };
    let h = f.hdu("VEL").unwrap();
    assert_eq!(h.shape(&f), vec![3, 5]);
    let got: Vec<f64> = h.read_image(&mut f).unwrap();
    let ImageData::F64(want) = &vel.data else {
        unreachable!()
    };
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!(g.to_bits() == w.to_bits(), "{g} vs {w}");
    }
    assert_eq!(h.read_key::<String>(&mut f, "BUNIT").unwrap(), "km/s");
    assert_eq!(h.read_key::<String>(&mut f, "ERRDATA").unwrap(), "VEL_IVAR");
    assert_eq!(
        raw_cards(&mut f, h)
            .iter()
            .filter(|c| c.starts_with("EXTNAME"))
            .count(),
        1
    );

    let Hdu::Image(cube) = &hdus[1] else {
        unreachable!()
    };
    let h = f.hdu("CUBE").unwrap();
    assert_eq!(h.shape(&f), vec![2, 3, 5]);
    assert_eq!(h.read_key::<i64>(&mut f, "NAXIS1").unwrap(), 5);
    assert_eq!(h.read_key::<i64>(&mut f, "NAXIS3").unwrap(), 2);
    assert_eq!(h.read_key::<i64>(&mut f, "BITPIX").unwrap(), -32);
    let got: Vec<f32> = h.read_image(&mut f).unwrap();
    assert_eq!(ImageData::F32(got), cube.data);

    let Hdu::Image(mask) = &hdus[2] else {
        unreachable!()
    };
    let h = f.hdu("VEL_MASK").unwrap();
    assert_eq!(h.read_key::<i64>(&mut f, "BITPIX").unwrap(), 32);
    let got: Vec<i32> = h.read_image(&mut f).unwrap();
    assert_eq!(ImageData::I32(got), mask.data);

    let h = f.hdu("HYPER").unwrap();
    assert_eq!(
        h.read_col::<String>(&mut f, "name").unwrap(),
        vec!["tau", "s", "nu_dof"]
    );
    let mean: Vec<f64> = h.read_col(&mut f, "mean").unwrap();
    assert_eq!(&mean[..2], &[3.25, 1.0 / 7.0]);
    assert!(mean[2].is_nan());
    assert_eq!(
        h.read_col::<i64>(&mut f, "n").unwrap(),
        vec![1, -2, i64::MAX]
    );
    assert_eq!(h.read_key::<String>(&mut f, "TUNIT2").unwrap(), "km/s");
    assert_eq!(h.read_key::<String>(&mut f, "HDUCLAS1").unwrap(), "SUMMARY");
    drop(f);

    // Byte-identical on a second write (and overwriting an existing file works).
    let q = dir.path().join("b.fits");
    write_fits(&q, &primary, &hdus).unwrap();
    write_fits(&q, &primary, &hdus).unwrap();
    assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(&q).unwrap());
    assert_eq!(std::fs::metadata(&p).unwrap().len() % 2880, 0);
    // For a manual check with astropy: VELMAP_KEEP_FITS=/some/dir keeps a copy.
    if let Some(d) = std::env::var_os("VELMAP_KEEP_FITS") {
        std::fs::copy(
            &p,
            std::path::Path::new(&d).join("output_images_sample.fits"),
        )
        .unwrap();
    }
}

#[test]
fn write_images_only_images() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join(".maps.fits.tmp-123");
    let im = ImageHdu::new(
        "SNR",
        vec![2, 2],
        ImageData::F32(vec![1.0, 2.0, f32::NAN, 4.0]),
    );
    write_images(
        &p,
        &[Card::new(
            "OBJECT",
            HeaderValue::Str("7991-12701".into()),
            "",
        )],
        &[im],
    )
    .unwrap();
    let mut f = FitsFile::open(&p).unwrap();
    let h = f.hdu("SNR").unwrap();
    let got: Vec<f32> = h.read_image(&mut f).unwrap();
    assert_eq!(&got[..2], &[1.0, 2.0]);
    assert!(got[2].is_nan());
}

#[test]
fn bad_input_is_refused_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.fits");
    let wrong = ImageHdu::new("VEL", vec![3, 3], ImageData::F64(vec![0.0; 8]));
    let e = write_images(&p, &[], &[wrong]).unwrap_err().to_string();
    assert!(e.contains("VEL") && e.contains("9 pixels"), "{e}");
    assert!(!p.exists());

    let ok = ImageHdu::new("VEL", vec![1], ImageData::F64(vec![0.0]));
    let e = write_images(&p, &[], &[ok.clone(), ok.clone()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("two extensions"), "{e}");
    let e = write_images(&p, &[Card::str("lower", "x", "")], &[ok.clone()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("lower"), "{e}");
    let e = write_images(&p, &[Card::str("OBJECT", "Δv", "")], &[ok.clone()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("ASCII"), "{e}");
    let e = write_images(&p, &[Card::int("NAXIS", 2, "")], &[ok.clone()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("NAXIS"), "{e}");
    let t = TableHdu::new(
        "T",
        vec![
            TableColumn::new("a", None, ColumnData::F64(vec![1.0])),
            TableColumn::new("b", None, ColumnData::I64(vec![1, 2])),
        ],
    );
    let e = write_fits(&p, &[], &[Hdu::Table(t)])
        .unwrap_err()
        .to_string();
    assert!(e.contains("column 'b'"), "{e}");
    assert!(!p.exists());
    // Any file name is written as it is (no cfitsio-style filters or compression by suffix).
    let odd = dir.path().join("x[1](2).fits");
    write_images(&odd, &[], &[ok]).unwrap();
    assert_eq!(FitsFile::open(&odd).unwrap().names(), ["PRIMARY", "VEL"]);
}
