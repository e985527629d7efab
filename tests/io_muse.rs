//! MUSE-style cubes (DATA, STAT, DQ, linear WCS) and the plane-by-plane scatter into
//! spaxel-major storage, on files built at test time.
mod common;
use common::*;
use velmap::cube::{read, CubeKind, WaveMedium};

fn muse(ctype: &str, unit: &str, crval: f64, step_key: &str, step: f64) -> Vec<H> {
    let (nx, ny, nw) = (4, 3, 50);
    let n = nx * ny * nw;
    let mut data = vec![0f32; n];
    let mut stat = vec![0f32; n];
    let mut dq = vec![0i32; n];
    for k in 0..nw {
        for y in 0..ny {
            for x in 0..nx {
                let i = (k * ny + y) * nx + x;
                data[i] = (1000 * k + 10 * y + x) as f32;
                stat[i] = 0.25 + x as f32;
                dq[i] = if x == 1 && y == 2 && k == 7 { 4 } else { 0 };
            }
        }
    }
    data[(10 * ny + 1) * nx + 2] = f32::NAN; // (x 2, y 1, k 10): NaN flux is masked
    vec![
        primary(vec![
            s("OBJECT", "NGC 4030"),
            f("RA", 180.098),
            f("DEC", -1.1),
        ]),
        image(
            "DATA",
            &[nx, ny, nw],
            Data::F32(data),
            vec![
                s("BUNIT", "10**(-20)*erg/s/cm**2/Angstrom"),
                s("CTYPE1", "RA---TAN"),
                s("CTYPE2", "DEC--TAN"),
                f("CD1_1", -5.55555555555556e-05),
                f("CD2_2", 5.55555555555556e-05),
                s("CTYPE3", ctype),
                s("CUNIT3", unit),
                f("CRVAL3", crval),
                f("CRPIX3", 1.0),
                f(step_key, step),
            ],
        ),
        image("STAT", &[nx, ny, nw], Data::F32(stat), vec![]),
        image("DQ", &[nx, ny, nw], Data::I32(dq), vec![]),
    ]
}

#[test]
fn muse_cube_is_read_with_air_wavelengths_in_angstrom() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("muse.fits");
    write_fits(&p, &muse("AWAV", "nm", 480.0, "CD3_3", 0.125));
    let c = read(&p).unwrap();
    assert_eq!(c.kind, CubeKind::MuseCube);
    assert_eq!((c.nx, c.ny, c.nwave()), (4, 3, 50));
    assert_eq!(c.medium, WaveMedium::Air);
    assert!(
        (c.wave_aa[0] - 4800.0).abs() < 1e-9
            && (c.wave_aa[49] - (4800.0 + 49.0 * 1.25)).abs() < 1e-9
    );
    assert_eq!(c.meta.object.as_deref(), Some("NGC 4030"));
    assert_eq!(c.meta.ra_deg, Some(180.098));
    assert_eq!(c.meta.spatial_wcs.len(), 4);
    for y in 0..3 {
        for x in 0..4 {
            let i = c.index(x, y);
            for k in 0..50 {
                let want_bad = (x == 1 && y == 2 && k == 7) || (x == 2 && y == 1 && k == 10);
                assert_eq!(c.good_of(i)[k], !want_bad, "({x},{y},{k})");
                if !(x == 2 && y == 1 && k == 10) {
                    assert_eq!(c.flux_of(i)[k], (1000 * k + 10 * y + x) as f32);
                }
                assert_eq!(c.ivar_of(i)[k], 1.0 / (0.25 + x as f32));
            }
        }
    }
}

#[test]
fn muse_vacuum_cdelt_and_metres() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("muse-vac.fits.gz");
    std::fs::write(
        &p,
        gzip(&fits_bytes(&muse("WAVE", "m", 4.8e-7, "CDELT3", 1.25e-10))),
    )
    .unwrap();
    let c = read(&p).unwrap();
    assert_eq!(c.medium, WaveMedium::Vacuum);
    assert!((c.wave_aa[0] - 4800.0).abs() < 1e-6 && (c.wave_aa[1] - 4801.25).abs() < 1e-6);
    // Without CTYPE3 saying otherwise, a MUSE cube is in air.
    let p = d.path().join("muse-plain.fits");
    write_fits(&p, &muse("", "Angstrom", 4800.0, "CD3_3", 1.25));
    assert_eq!(read(&p).unwrap().medium, WaveMedium::Air);
}

#[test]
fn a_large_cube_is_scattered_correctly_in_blocks_of_planes() {
    // 40 × 30 spaxels × 600 pixels: several planes per block and a partial last block.
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("big.fits");
    let (nx, ny, nw) = (40, 30, 600);
    write_fits(&p, &manga_hdus(nx, ny, nw));
    let c = read(&p).unwrap();
    assert_eq!(c.kind, CubeKind::MangaLogcube);
    for &(x, y) in &[(0, 0), (39, 0), (0, 29), (17, 11), (39, 29)] {
        let i = c.index(x, y);
        for &k in &[0, 1, 299, 599] {
            let want = 10.0
                + x as f32
                + 100.0 * y as f32
                + 0.001 * k as f32
                + if k % 3 == 0 { 0.05 } else { 0.0 };
            assert_eq!(c.flux_of(i)[k], want);
        }
    }
    assert_eq!(c.meta.object.as_deref(), Some("1-2"));
}

#[test]
fn a_muse_like_cube_written_by_astropy() {
    // tests/data/astropy-muse-like.fits.gz (made by tests/data/make_astropy_muse.py): HIERARCH
    // and CONTINUE cards, a binary table between the images, uint16 DQ with BZERO = 32768,
    // a NaN spaxel at (0, 0).
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/astropy-muse-like.fits.gz");
    let c = read(&p).unwrap();
    assert_eq!(c.kind, CubeKind::MuseCube);
    assert_eq!((c.nx, c.ny, c.nwave()), (5, 4, 30));
    assert_eq!(c.medium, WaveMedium::Air);
    assert!(
        (c.wave_aa[0] - 4749.8759765625).abs() < 1e-9
            && (c.wave_aa[29] - (4749.8759765625 + 29.0 * 1.25)).abs() < 1e-9
    );
    assert_eq!(c.meta.object.as_deref(), Some("NGC 0000 astropy test"));
    assert_eq!((c.meta.ra_deg, c.meta.dec_deg), (Some(12.5), Some(-30.25)));
    assert!(c.good_of(0).iter().all(|&g| !g), "NaN spaxel");
    for y in 0..4 {
        for x in 0..5 {
            if (x, y) == (0, 0) {
                continue;
            }
            let i = c.index(x, y);
            for k in 0..30 {
                assert_eq!(
                    c.good_of(i)[k],
                    !(x == 1 && y == 2 && k == 3),
                    "({x},{y},{k})"
                );
                let want = 100.0
                    + 1000.0 * k as f32
                    + 10.0 * y as f32
                    + x as f32
                    + if k % 3 == 0 { 3.0 } else { 0.0 };
                assert_eq!(c.flux_of(i)[k], want);
                assert_eq!(c.ivar_of(i)[k], 1.0 / (0.5 + x as f32));
            }
        }
    }
}
