//! The readers on the real files bundled in tests/data and models/templates.
mod common;
use std::path::{Path, PathBuf};
use velmap::cube::{read, CubeKind, WaveMedium};
use velmap::spectrum::snr::der_snr_f32;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

#[test]
fn dap_test_spectra_are_eight_rows_on_the_manga_grid() {
    let c = read(&data("MaNGA_test_spectra.fits.gz")).unwrap();
    assert_eq!(c.kind, CubeKind::SpectrumRows);
    assert_eq!((c.nx, c.ny, c.nwave()), (8, 1, 4563));
    assert_eq!(c.medium, WaveMedium::Vacuum);
    assert!((c.wave_aa[0] - 3621.596).abs() < 0.01, "{}", c.wave_aa[0]);
    assert!((c.wave_aa[4562] - 10353.805).abs() < 0.01);
    // Index 5 is entirely DONOTUSE; the others are mostly good.
    assert_eq!(c.good_of(5).iter().filter(|&&g| g).count(), 0);
    for i in [0, 1, 2, 3, 4, 6, 7] {
        assert!(
            c.good_of(i).iter().filter(|&&g| g).count() > 4000,
            "spectrum {i}"
        );
    }
    assert_eq!(c.meta.spaxel_redshift.len(), 8);
    assert!(c
        .meta
        .spaxel_redshift
        .iter()
        .all(|z| (0.0..0.2).contains(z)));
    let sres = c.specres.as_ref().expect("SRES read");
    assert!(sres.iter().all(|r| (1000.0..3000.0).contains(r)), "R range");
    // Median flux*sqrt(ivar), as the data README lists: 116, 67, 78, 67, 153, -, 1.5, 15.
    for (i, want) in [(0, 116.0), (1, 67.0), (4, 153.0), (7, 15.0)] {
        let mut v: Vec<f64> = (0..4563)
            .filter(|&k| c.good_of(i)[k])
            .map(|k| c.flux_of(i)[k] as f64 * (c.ivar_of(i)[k] as f64).sqrt())
            .collect();
        v.sort_by(f64::total_cmp);
        let m = v[v.len() / 2];
        assert!(
            (m - want).abs() < 0.02 * want + 1.0,
            "spectrum {i}: {m} vs {want}"
        );
    }
}

#[test]
fn text_spaxels_have_the_documented_der_snr() {
    for (name, want) in [("spaxel-38-38.txt", 44.0), ("spaxel-38-26.txt", 26.0)] {
        let c = read(&data(name)).unwrap();
        assert_eq!(c.kind, CubeKind::TextSpectrum);
        assert_eq!(c.nwave(), 4563);
        let snr = der_snr_f32(c.flux_of(0), c.good_of(0)).unwrap();
        assert!((snr - want).abs() < 2.0, "{name}: {snr}");
    }
}

#[test]
fn mastar_template_reads_its_log_wcs() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models/templates/MaStar-SSP-A09.000-Z+0.00.fits.gz");
    let c = read(&p).unwrap();
    assert_eq!(c.kind, CubeKind::Template);
    assert_eq!((c.nx, c.ny, c.nwave()), (1, 1, 4541));
    // CRVAL1 = log10 lambda0 = 3.5595000044968375, CDELT1 = 1e-4.
    assert!((c.wave_aa[0] - 10f64.powf(3.5595000044968375)).abs() < 1e-9);
    let r = c.wave_aa[1] / c.wave_aa[0];
    assert!((r.log10() - 1e-4).abs() < 1e-12);
    assert!(c.good.iter().all(|&g| g));
    assert_eq!(c.specres.as_ref().map(|s| s.len()), Some(4541));
}

#[test]
fn manga_cube_without_wave_hdu_uses_the_log_wcs() {
    use common::*;
    // MaNGA FLUX header convention: CTYPE3 = 'WAVE-LOG', CRVAL3 = first wavelength (Å),
    // CD3_3 = CRVAL3 × ln(10) × 1e-4 (FITS WCS paper III logarithmic axis).
    let mut h = manga_hdus(3, 2, 200);
    h.pop(); // WAVE
    let l0 = 3621.596;
    h[1].cards.extend([
        s("CTYPE3", "WAVE-LOG"),
        s("CUNIT3", "Angstrom"),
        f("CRPIX3", 1.0),
        f("CRVAL3", l0),
        f("CD3_3", l0 * std::f64::consts::LN_10 * 1e-4),
    ]);
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("nowave.fits");
    write_fits(&p, &h);
    let c = read(&p).unwrap();
    assert_eq!(c.medium, WaveMedium::Vacuum);
    for k in [0, 1, 100, 199] {
        let want = l0 * 10f64.powf(1e-4 * k as f64);
        assert!(
            (c.wave_aa[k] / want - 1.0).abs() < 1e-12,
            "{k}: {} vs {want}",
            c.wave_aa[k]
        );
    }
}
