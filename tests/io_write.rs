//! The MaNGA LOGCUBE writer: exact round trip, deterministic bytes, and a cross-check that
//! the generic FITS reader (`velmap::fits::read_file`, not the cube reader) reads what we write.
#[path = "common/fits_file.rs"]
mod fits_file;
use std::path::Path;
use velmap::cube::{read, write_logcube, Cube, CubeKind, CubeMeta, HeaderValue, WaveMedium};

fn synthetic(nx: usize, ny: usize, nw: usize) -> Cube {
    let wave: Vec<f64> = (0..nw)
        .map(|k| 3621.596 * 10f64.powf(1e-4 * k as f64))
        .collect();
    let n = nx * ny * nw;
    let mut flux = Vec::with_capacity(n);
    let mut ivar = Vec::with_capacity(n);
    let mut good = Vec::with_capacity(n);
    for s in 0..nx * ny {
        for k in 0..nw {
            let f = 1.0 + 0.37 * s as f32 + (k as f32 * 0.1).sin() * 1e-3 + 1e-7 * (s * k) as f32;
            let bad = (s + k) % 17 == 0;
            flux.push(if (s * 7 + k) % 97 == 0 { f32::NAN } else { f });
            ivar.push(if bad { 0.0 } else { 100.0 + k as f32 });
            good.push(!bad && (s * 7 + k) % 97 != 0);
        }
    }
    Cube {
        kind: CubeKind::MangaLogcube,
        nx,
        ny,
        wave_aa: wave.clone(),
        medium: WaveMedium::Vacuum,
        flux,
        ivar,
        good,
        specres: Some(wave.iter().map(|w| 1500.0 + w / 10.0).collect()),
        meta: CubeMeta {
            path: String::new(),
            object: Some("7991-12701".into()),
            ra_deg: Some(258.15865),
            dec_deg: Some(57.65719),
            bunit: Some("1E-17 erg/s/cm^2/Ang/spaxel".into()),
            redshift: Some(0.0282),
            spatial_wcs: vec![
                ("CTYPE1".into(), HeaderValue::Str("RA---TAN".into())),
                ("CTYPE2".into(), HeaderValue::Str("DEC--TAN".into())),
                ("CRPIX1".into(), HeaderValue::Float(3.0)),
                ("CRPIX2".into(), HeaderValue::Float(2.5)),
                ("CRVAL1".into(), HeaderValue::Float(258.15865)),
                ("CRVAL2".into(), HeaderValue::Float(57.65719)),
                ("CD1_1".into(), HeaderValue::Float(-0.000138888888888889)),
                ("CD2_2".into(), HeaderValue::Float(0.000138888888888889)),
                ("CUNIT1".into(), HeaderValue::Str("deg".into())),
                ("CUNIT2".into(), HeaderValue::Str("deg".into())),
            ],
            spaxel_redshift: vec![],
            noise_correlation: Default::default(),
            primary_header: vec![],
        },
    }
}

fn assert_same(a: &Cube, b: &Cube) {
    assert_eq!((a.nx, a.ny, a.nwave()), (b.nx, b.ny, b.nwave()));
    assert_eq!(a.wave_aa, b.wave_aa);
    assert_eq!(a.medium, b.medium);
    assert_eq!(a.good, b.good);
    assert_eq!(a.ivar, b.ivar);
    for (x, y) in a.flux.iter().zip(&b.flux) {
        assert!(
            x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
            "{x} vs {y}"
        );
    }
    assert_eq!(a.specres, b.specres);
    assert_eq!(a.meta.object, b.meta.object);
    assert_eq!(a.meta.ra_deg, b.meta.ra_deg);
    assert_eq!(a.meta.dec_deg, b.meta.dec_deg);
    assert_eq!(a.meta.bunit, b.meta.bunit);
    assert_eq!(a.meta.redshift, b.meta.redshift);
    assert_eq!(a.meta.spatial_wcs, b.meta.spatial_wcs);
}

#[test]
fn round_trip_is_exact_plain_and_gzip() {
    let d = tempfile::tempdir().unwrap();
    let c = synthetic(5, 4, 301);
    for name in ["cube.fits", "cube.fits.gz"] {
        let p = d.path().join(name);
        write_logcube(&c, &p).unwrap();
        let r = read(&p).unwrap();
        assert_eq!(r.kind, CubeKind::MangaLogcube);
        assert_same(&c, &r);
        // and again: reading what we wrote and writing it gives the same cube
        let p2 = d.path().join(format!("again-{name}"));
        write_logcube(&r, &p2).unwrap();
        assert_same(&c, &read(&p2).unwrap());
    }
    // No temporary file left behind.
    let names: Vec<String> = std::fs::read_dir(d.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 4, "{names:?}");
}

#[test]
fn bytes_are_deterministic() {
    let d = tempfile::tempdir().unwrap();
    let c = synthetic(3, 3, 200);
    for name in ["a.fits", "a.fits.gz"] {
        let p1 = d.path().join(format!("1{name}"));
        let p2 = d.path().join(format!("2{name}"));
        write_logcube(&c, &p1).unwrap();
        write_logcube(&c, &p2).unwrap();
        let (b1, b2) = (std::fs::read(&p1).unwrap(), std::fs::read(&p2).unwrap());
        assert_eq!(b1, b2);
        if name.ends_with("fits") {
            assert_eq!(b1.len() % 2880, 0);
        } else {
            assert_eq!(&b1[..2], &[0x1f, 0x8b]);
        }
    }
}

#[test]
fn the_fits_reader_reads_what_we_write() {
    use fits_file::FitsFile;
    let d = tempfile::tempdir().unwrap();
    let c = synthetic(5, 4, 120);
    for name in ["x.fits", "x.fits.gz"] {
        let p = d.path().join(name);
        write_logcube(&c, &p).unwrap();
        let mut f = FitsFile::open(&p).unwrap();
        let prim = f.primary_hdu().unwrap();
        let id: String = prim.read_key(&mut f, "PLATEIFU").unwrap();
        assert_eq!(id, "7991-12701");
        let ra: f64 = prim.read_key(&mut f, "OBJRA").unwrap();
        assert_eq!(ra, 258.15865);
        for ext in ["FLUX", "IVAR", "MASK"] {
            let h = f.hdu(ext).unwrap();
            assert_eq!(h.shape(&f), vec![120, 4, 5], "{ext}");
        }
        let h = f.hdu("FLUX").unwrap();
        let bunit: String = h.read_key(&mut f, "BUNIT").unwrap();
        assert_eq!(bunit, "1E-17 erg/s/cm^2/Ang/spaxel");
        let ctype: String = h.read_key(&mut f, "CTYPE3").unwrap();
        assert_eq!(ctype, "WAVE-LOG");
        let cd: f64 = h.read_key(&mut f, "CD1_1").unwrap();
        assert_eq!(cd, -0.000138888888888889);
        let flux: Vec<f32> = h.read_image(&mut f).unwrap();
        // FITS order: x fastest, then y, then wavelength.
        let (x, y, k) = (3, 2, 50);
        let s = y * 5 + x;
        assert_eq!(
            flux[k * 20 + y * 5 + x].to_bits(),
            c.flux_of(s)[k].to_bits()
        );
        let m = f.hdu("MASK").unwrap();
        let mask: Vec<i32> = m.read_image(&mut f).unwrap();
        for (i, &g) in c.good_of(s).iter().enumerate() {
            assert_eq!(mask[i * 20 + s] == 0, g);
        }
        let w = f.hdu("WAVE").unwrap();
        let wave: Vec<f64> = w.read_image(&mut f).unwrap();
        assert_eq!(wave, c.wave_aa);
        let sr: Vec<f64> = f.hdu("SPECRES").unwrap().read_image(&mut f).unwrap();
        assert_eq!(Some(sr), c.specres);
    }
}

#[test]
fn real_spectrum_rows_survive_a_round_trip() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/MaNGA_test_spectra.fits.gz");
    let a = read(&src).unwrap();
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("rows.fits");
    write_logcube(&a, &p).unwrap();
    let b = read(&p).unwrap();
    assert_eq!(b.kind, CubeKind::MangaLogcube);
    assert_eq!((b.nx, b.ny), (8, 1));
    assert_eq!(a.wave_aa, b.wave_aa);
    assert_eq!(a.good, b.good);
    assert_eq!(a.ivar, b.ivar);
    assert_eq!(a.specres, b.specres);
    assert!(a
        .flux
        .iter()
        .zip(&b.flux)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
}

/// MaNGA-size cube (74 × 74 × 4563): write and read back, timed. Heavy; run with
/// `cargo test --release --test io_write -- --ignored --nocapture`.
#[test]
#[ignore]
fn manga_size_round_trip_timing() {
    let c = synthetic(74, 74, 4563);
    let d = tempfile::tempdir().unwrap();
    for name in ["big.fits", "big.fits.gz"] {
        let p = d.path().join(name);
        let t = std::time::Instant::now();
        write_logcube(&c, &p).unwrap();
        let tw = t.elapsed();
        let t = std::time::Instant::now();
        let r = read(&p).unwrap();
        let tr = t.elapsed();
        println!(
            "{name}: {} bytes, write {:.2?}, read {:.2?}",
            std::fs::metadata(&p).unwrap().len(),
            tw,
            tr
        );
        assert_same(&c, &r);
        if let Ok(dir) = std::env::var("VELMAP_KEEP_BIG") {
            std::fs::copy(&p, Path::new(&dir).join(name)).unwrap();
        }
    }
}
