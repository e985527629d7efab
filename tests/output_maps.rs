//! maps.fits, posterior.fits and draws.fits: written, then read back with velmap's own FITS
//! reader (exact dtypes); astropy reads them in python/tests.

#[path = "common/fits_file.rs"]
mod fits_file;
use fits_file::FitsFile;
use velmap::cube::{CubeMeta, HeaderValue};
use velmap::output::maps::{
    mask_names, write_draws, write_local_maps, write_posterior, DiscGeometry, Draws, HyperSummary,
    LocalMapImages, PosteriorImages, DONOTUSE, FITFAILED, NOVALUE,
};

fn long_key(f: &mut FitsFile, key: &str) -> String {
    f.primary_hdu().unwrap().read_key::<String>(f, key).unwrap()
}

fn meta() -> CubeMeta {
    CubeMeta {
        path: "/data/manga-7991-12701-LOGCUBE.fits.gz".into(),
        object: Some("7991-12701".into()),
        ra_deg: Some(258.8275),
        dec_deg: Some(57.6589),
        spatial_wcs: vec![
            ("WCSAXES".into(), HeaderValue::Int(3)),
            ("CTYPE1".into(), HeaderValue::Str("RA---TAN".into())),
            ("CTYPE2".into(), HeaderValue::Str("DEC--TAN".into())),
            ("CRPIX1".into(), HeaderValue::Float(3.0)),
            ("CRPIX2".into(), HeaderValue::Float(2.0)),
            ("CRVAL1".into(), HeaderValue::Float(258.8275)),
            ("CRVAL2".into(), HeaderValue::Float(57.6589)),
            ("CD1_1".into(), HeaderValue::Float(-0.000138888888888889)),
            ("CD2_2".into(), HeaderValue::Float(0.000138888888888889)),
            ("CD3_3".into(), HeaderValue::Float(1.0)),
        ],
        ..Default::default()
    }
}

const NX: usize = 4;
const NY: usize = 3;

fn local(meta: &CubeMeta) -> LocalMapImages<'_> {
    let n = NX * NY;
    let mut vel: Vec<f64> = (0..n).map(|i| 10.0 * i as f64 - 50.0).collect();
    let mut mask = vec![0; n];
    vel[0] = f64::NAN;
    mask[0] = NOVALUE;
    vel[11] = f64::NAN;
    mask[11] = FITFAILED;
    vel[5] = 0.0; // the reference
    LocalMapImages {
        meta,
        nx: NX,
        ny: NY,
        vel_ivar: vel
            .iter()
            .map(|v| if v.is_finite() { 0.01 } else { 0.0 })
            .collect(),
        vel_kms: vel.clone(),
        vel_mask: mask.clone(),
        snr: (0..n).map(|i| i as f64 * 2.5).collect(),
        nbins_pass: (0..n).map(|i| (i % 5) as i32 - 1).collect(),
        cmin: (0..n).map(|i| 0.5 + i as f64 * 0.25).collect(),
        patch: (0..n).map(|i| (i % 9) as i32).collect(),
        crlb_kms: (0..n).map(|i| 3.0 + i as f64).collect(),
        sigma2_rel_ivar: vel
            .iter()
            .map(|v| if v.is_finite() { 1e-6 } else { 0.0 })
            .collect(),
        sigma2_rel_kms2: vel.iter().map(|v| 100.0 * v).collect(),
        sigma2_rel_mask: mask.clone(),
        binid: (0..n as i32)
            .map(|i| if i == 0 { -1 } else { i - 1 })
            .collect(),
        disc: Some(DiscGeometry {
            pa_deg: 90.0,
            inclination_deg: 60.0,
        }),
        ref_xy: (1, 1),
        ref_cz_kms: Some(8291.8),
        config_json: r#"{"technique": "anchors", "crit_scale": 1.0, "note": "Δv in km/s"}"#.into(),
        extra_primary: vec![],
    }
}

#[test]
fn local_maps_layout() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("maps.fits");
    let meta = meta();
    let m = local(&meta);
    write_local_maps(&p, &m).unwrap();
    let mut f = FitsFile::open(&p).unwrap();
    // Block structure, HDU order, kinds, dtypes and shapes (FITS order).
    assert_eq!(
        f.layout().unwrap(),
        [
            "PRIMARY PRIMARY 8 ",
            "STELLAR_VEL IMAGE -64 4x3",
            "STELLAR_VEL_IVAR IMAGE -64 4x3",
            "STELLAR_VEL_MASK IMAGE 32 4x3",
            "SPX_SNR IMAGE -64 4x3",
            "BINID IMAGE 32 4x3",
            "SPX_SKYCOO IMAGE -64 4x3x2",
            "SPX_ELLCOO IMAGE -64 4x3x2",
            "NBINS_PASS IMAGE 32 4x3",
            "CMIN IMAGE -64 4x3",
            "PATCH IMAGE 32 4x3",
            "VEL_CRLB IMAGE -64 4x3",
            "STELLAR_SIGMA2_REL IMAGE -64 4x3",
            "STELLAR_SIGMA2_REL_IVAR IMAGE -64 4x3",
            "STELLAR_SIGMA2_REL_MASK IMAGE 32 4x3"
        ]
    );
    let ph = f.primary_hdu().unwrap();
    assert_eq!(
        ph.read_key::<String>(&mut f, "VELMAPV").unwrap(),
        env!("CARGO_PKG_VERSION")
    );
    assert_eq!(ph.read_key::<String>(&mut f, "VMPROD").unwrap(), "MAPS");
    assert_eq!(
        ph.read_key::<String>(&mut f, "OBJECT").unwrap(),
        "7991-12701"
    );
    assert_eq!(ph.read_key::<i64>(&mut f, "REFX").unwrap(), 1);
    assert_eq!(ph.read_key::<f64>(&mut f, "REFCZ").unwrap(), 8291.8);
    let cfg: serde_json::Value = serde_json::from_str(&long_key(&mut f, "VMCONFIG")).unwrap();
    assert_eq!(cfg["technique"], "anchors");
    assert_eq!(cfg["note"], "Δv in km/s"); // non-ASCII survives as a JSON escape

    let h = f.hdu("STELLAR_VEL").unwrap();
    let vel: Vec<f64> = h.read_image(&mut f).unwrap();
    assert!(vel[0].is_nan() && vel[11].is_nan());
    assert_eq!(vel[7], 20.0); // (x=3, y=1) -> data[1, 3]
    assert_eq!(h.read_key::<String>(&mut f, "BUNIT").unwrap(), "km/s");
    assert_eq!(
        h.read_key::<String>(&mut f, "ERRDATA").unwrap(),
        "STELLAR_VEL_IVAR"
    );
    assert_eq!(
        h.read_key::<String>(&mut f, "QUALDATA").unwrap(),
        "STELLAR_VEL_MASK"
    );
    assert_eq!(h.read_key::<String>(&mut f, "HDUCLASS").unwrap(), "SDSS");
    assert_eq!(h.read_key::<String>(&mut f, "HDUCLAS2").unwrap(), "DATA");
    assert_eq!(h.read_key::<String>(&mut f, "CTYPE1").unwrap(), "RA---TAN");
    assert_eq!(
        h.read_key::<f64>(&mut f, "CD1_1").unwrap(),
        -0.000138888888888889
    );
    assert_eq!(h.read_key::<i64>(&mut f, "WCSAXES").unwrap(), 2);
    assert!(h.read_key::<f64>(&mut f, "CD3_3").is_err());
    assert_eq!(h.read_key::<i64>(&mut f, "NAXIS1").unwrap(), NX as i64);
    assert_eq!(h.read_key::<i64>(&mut f, "NAXIS2").unwrap(), NY as i64);

    let h = f.hdu("STELLAR_VEL_IVAR").unwrap();
    assert_eq!(h.read_key::<String>(&mut f, "HDUCLAS3").unwrap(), "INVMSE");
    assert_eq!(
        h.read_key::<String>(&mut f, "SCIDATA").unwrap(),
        "STELLAR_VEL"
    );
    assert_eq!(
        h.read_key::<String>(&mut f, "BUNIT").unwrap(),
        "(km/s)^{-2}"
    );
    let h = f.hdu("STELLAR_VEL_MASK").unwrap();
    assert_eq!(h.read_key::<String>(&mut f, "HDUCLAS2").unwrap(), "QUALITY");
    assert_eq!(
        h.read_key::<String>(&mut f, "MASKNAME").unwrap(),
        "MANGA_DAPPIXMASK"
    );
    // The DAP's numbers for the DAP's meanings.
    assert_eq!(h.read_key::<String>(&mut f, "BIT0").unwrap(), "NOCOV");
    assert_eq!(h.read_key::<String>(&mut f, "BIT4").unwrap(), "NOVALUE");
    assert_eq!(h.read_key::<String>(&mut f, "BIT7").unwrap(), "FITFAILED");
    assert_eq!(h.read_key::<String>(&mut f, "BIT8").unwrap(), "NEARBOUND");
    assert_eq!(h.read_key::<String>(&mut f, "BIT30").unwrap(), "DONOTUSE");
    assert!(h.read_key::<String>(&mut f, "BIT1").is_err());
    let mask: Vec<i32> = h.read_image(&mut f).unwrap();
    assert_eq!(mask[0], NOVALUE | DONOTUSE);
    assert_eq!(mask[11], FITFAILED | DONOTUSE);
    assert_eq!(mask_names(mask[11]), vec!["FITFAILED", "DONOTUSE"]);
    assert_eq!(mask.iter().filter(|&&m| m == 0).count(), NX * NY - 2);

    let h = f.hdu("NBINS_PASS").unwrap();
    assert_eq!(h.read_image::<Vec<i32>>(&mut f).unwrap(), m.nbins_pass);
    let h = f.hdu("PATCH").unwrap();
    assert_eq!(h.read_image::<Vec<i32>>(&mut f).unwrap(), m.patch);
    let h = f.hdu("CMIN").unwrap();
    assert_eq!(h.read_image::<Vec<f64>>(&mut f).unwrap(), m.cmin);
    let h = f.hdu("SPX_SNR").unwrap();
    assert_eq!(h.read_image::<Vec<f64>>(&mut f).unwrap(), m.snr);
    let h = f.hdu("VEL_CRLB").unwrap();
    assert_eq!(h.read_image::<Vec<f64>>(&mut f).unwrap(), m.crlb_kms);
    assert_eq!(h.read_key::<String>(&mut f, "BUNIT").unwrap(), "km/s");
    let h = f.hdu("BINID").unwrap();
    assert_eq!(h.read_image::<Vec<i32>>(&mut f).unwrap(), m.binid);
    // Sky offsets from the reference (1, 1): 0.5" spaxels, +x toward east = -pixel x.
    let h = f.hdu("SPX_SKYCOO").unwrap();
    assert_eq!(h.read_key::<i64>(&mut f, "NAXIS3").unwrap(), 2);
    assert_eq!(h.read_key::<String>(&mut f, "C01").unwrap(), "On-sky X");
    let sky: Vec<f64> = h.read_image(&mut f).unwrap();
    let at = |c: usize, x: usize, y: usize| sky[c * NX * NY + y * NX + x];
    assert!((at(0, 3, 1) - -1.0).abs() < 1e-9, "{}", at(0, 3, 1));
    assert!((at(1, 1, 2) - 0.5).abs() < 1e-9 && at(0, 1, 1) == 0.0);
    // PA 90 (major axis east-west), i = 60: 0.5" north is 1" in the disc, on the minor
    // axis at PA - 90 = north (azimuth 90); 1" west is 1" on the major axis (azimuth 180).
    let h = f.hdu("SPX_ELLCOO").unwrap();
    let ell: Vec<f64> = h.read_image(&mut f).unwrap();
    let (r, th) = (ell[2 * NX + 1], ell[NX * NY + 2 * NX + 1]);
    assert!((r - 1.0).abs() < 1e-9, "R at (1, 2) = {r}");
    assert!((th - 90.0).abs() < 1e-9, "theta at (1, 2) = {th}");
    let (r, th) = (ell[NX + 3], ell[NX * NY + NX + 3]);
    assert!(
        (r - 1.0).abs() < 1e-9 && (th - 180.0).abs() < 1e-9,
        "{r} {th}"
    );
    // The relative broadening's triplet: values, units and the reference's 0.
    let h = f.hdu("STELLAR_SIGMA2_REL").unwrap();
    assert_eq!(h.read_key::<String>(&mut f, "BUNIT").unwrap(), "km2/s2");
    assert_eq!(
        h.read_key::<String>(&mut f, "ERRDATA").unwrap(),
        "STELLAR_SIGMA2_REL_IVAR"
    );
    let s2: Vec<f64> = h.read_image(&mut f).unwrap();
    assert_eq!(s2[5], 0.0);
    assert!(s2[0].is_nan() && s2[11].is_nan() && s2[1] == -4000.0);
    let h = f.hdu("STELLAR_SIGMA2_REL_MASK").unwrap();
    let m2: Vec<i32> = h.read_image(&mut f).unwrap();
    assert!(m2[0] != 0 && m2[11] != 0 && m2[1] == 0);
    assert_eq!(f.num_hdus(), 15);
    if let Some(d) = std::env::var_os("VELMAP_KEEP_FITS") {
        std::fs::copy(&p, std::path::Path::new(&d).join("maps_sample.fits")).unwrap();
    }
}

#[test]
fn local_maps_refuse_inconsistent_input() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("maps.fits");
    let meta = meta();
    let mut m = local(&meta);
    m.vel_mask[11] = 0;
    let e = write_local_maps(&p, &m).unwrap_err().to_string();
    assert!(
        e.contains("(3, 2)") && e.contains("STELLAR_VEL_MASK"),
        "{e}"
    );
    let mut m = local(&meta);
    m.snr.pop();
    let e = write_local_maps(&p, &m).unwrap_err().to_string();
    assert!(e.contains("SPX_SNR") && e.contains("11"), "{e}");
    let mut m = local(&meta);
    m.config_json = "{not json".into();
    assert!(write_local_maps(&p, &m)
        .unwrap_err()
        .to_string()
        .contains("JSON"));
    let mut m = local(&meta);
    m.ref_xy = (4, 0);
    assert!(write_local_maps(&p, &m)
        .unwrap_err()
        .to_string()
        .contains("outside"));
    assert!(!p.exists());
}

#[test]
fn posterior_and_draws() {
    let dir = tempfile::tempdir().unwrap();
    let meta = meta();
    let n = NX * NY;
    let mean: Vec<f64> = (0..n)
        .map(|i| if i == 0 { f64::NAN } else { i as f64 })
        .collect();
    let shifted = |d: f64| mean.iter().map(|m| m + d).collect::<Vec<_>>();
    let mut mask = vec![0; n];
    mask[0] = NOVALUE;
    let post = PosteriorImages {
        meta: &meta,
        nx: NX,
        ny: NY,
        vel_sd: mean
            .iter()
            .map(|m| if m.is_finite() { 2.0 } else { f64::NAN })
            .collect(),
        vel_q025: shifted(-3.92),
        vel_q160: shifted(-2.0),
        vel_q500: shifted(0.0),
        vel_q840: shifted(2.0),
        vel_q975: shifted(3.92),
        rhat: vec![1.001; n],
        ess_bulk: vec![812.0; n],
        ess_tail: vec![640.5; n],
        vel_mean: mean.clone(),
        vel_mask: mask,
        ref_xy: (1, 1),
        ref_cz_kms: Some(8291.8),
        model: "robust".into(),
        method: "nuts".into(),
        hyper: vec![HyperSummary {
            name: "tau_kms".into(),
            unit: "km/s".into(),
            mean: 4.5,
            sd: 0.5,
            q025: 3.6,
            q160: 4.0,
            q500: 4.5,
            q840: 5.0,
            q975: 5.5,
            rhat: 1.002,
            ess_bulk: 900.0,
            ess_tail: 700.0,
        }],
        config_json: "{}".into(),
        extra_primary: vec![],
    };
    let p = dir.path().join("posterior.fits");
    write_posterior(&p, &post).unwrap();
    let mut f = FitsFile::open(&p).unwrap();
    let mut want = vec!["PRIMARY PRIMARY 8 "];
    want.extend([
        "STELLAR_VEL IMAGE -64 4x3",
        "STELLAR_VEL_IVAR IMAGE -64 4x3",
        "STELLAR_VEL_MASK IMAGE 32 4x3",
        "STELLAR_VEL_SD IMAGE -64 4x3",
        "STELLAR_VEL_Q025 IMAGE -64 4x3",
        "STELLAR_VEL_Q160 IMAGE -64 4x3",
        "STELLAR_VEL_Q500 IMAGE -64 4x3",
        "STELLAR_VEL_Q840 IMAGE -64 4x3",
        "STELLAR_VEL_Q975 IMAGE -64 4x3",
        "RHAT IMAGE -64 4x3",
        "ESS_BULK IMAGE -64 4x3",
        "ESS_TAIL IMAGE -64 4x3",
        "HYPER BINTABLE 8 91x1",
    ]);
    assert_eq!(f.layout().unwrap(), want);
    let cols = f.hdu("HYPER").unwrap().columns(&f);
    assert_eq!(&cols[..3], ["NAME 7A", "UNIT 4A", "MEAN 1D"], "{cols:?}");
    assert_eq!(cols.len(), 12, "{cols:?}");
    assert!(cols[2..].iter().all(|c| c.contains(" 1D")), "{cols:?}");
    for name in [
        "STELLAR_VEL",
        "STELLAR_VEL_IVAR",
        "STELLAR_VEL_MASK",
        "STELLAR_VEL_SD",
        "STELLAR_VEL_Q025",
        "STELLAR_VEL_Q160",
        "STELLAR_VEL_Q500",
        "STELLAR_VEL_Q840",
        "STELLAR_VEL_Q975",
        "RHAT",
        "ESS_BULK",
        "ESS_TAIL",
        "HYPER",
    ] {
        assert!(f.hdu(name).is_ok(), "{name} missing");
    }
    let h = f.hdu("STELLAR_VEL").unwrap();
    assert_eq!(
        h.read_key::<String>(&mut f, "ERRDATA").unwrap(),
        "STELLAR_VEL_IVAR"
    );
    let h = f.hdu("STELLAR_VEL_IVAR").unwrap();
    assert_eq!(
        h.read_key::<String>(&mut f, "SCIDATA").unwrap(),
        "STELLAR_VEL"
    );
    let iv: Vec<f64> = h.read_image(&mut f).unwrap();
    assert_eq!((iv[0], iv[1]), (0.0, 0.25));
    let h = f.hdu("STELLAR_VEL_Q975").unwrap();
    assert_eq!(h.read_image::<Vec<f64>>(&mut f).unwrap()[3], 3.0 + 3.92);
    let h = f.hdu("HYPER").unwrap();
    assert_eq!(
        h.read_col::<String>(&mut f, "NAME").unwrap(),
        vec!["tau_kms"]
    );
    assert_eq!(h.read_col::<f64>(&mut f, "Q975").unwrap(), vec![5.5]);
    let ph = f.primary_hdu().unwrap();
    assert_eq!(ph.read_key::<String>(&mut f, "MODEL").unwrap(), "robust");
    assert_eq!(ph.read_key::<f64>(&mut f, "REFCZ").unwrap(), 8291.8);

    // Draws: value (c, d, k) = 1000 c + 10 d + k.
    let (nc, ndr) = (2usize, 3usize);
    let node_xy = vec![(1, 1), (2, 1), (0, 2), (3, 2)];
    let nn = node_xy.len();
    let mut vel = Vec::new();
    let mut hyper = Vec::new();
    for c in 0..nc {
        for d in 0..ndr {
            for k in 0..nn {
                vel.push((1000 * c + 10 * d + k) as f64);
            }
            hyper.push(c as f64 + 0.5 * d as f64);
            hyper.push(-(d as f64));
        }
    }
    let draws = Draws {
        meta: &meta,
        n_chains: nc,
        n_draws: ndr,
        node_xy: node_xy.clone(),
        vel_kms: vel,
        hyper_names: vec!["tau_kms".into(), "log_s".into()],
        hyper_units: vec!["km/s".into(), "".into()],
        hyper,
        sample_stats: vec![
            ("diverging".into(), vec![0.0; nc * ndr]),
            ("tree_depth".into(), vec![3.0; nc * ndr]),
        ],
        thin: 1,
        ref_xy: (1, 1),
        ref_cz_kms: None,
        model: "robust".into(),
        config_json: "{}".into(),
        extra_primary: vec![],
    };
    let q = dir.path().join("draws.fits");
    write_draws(&q, &draws).unwrap();
    let mut f = FitsFile::open(&q).unwrap();
    assert_eq!(
        f.layout().unwrap(),
        [
            "PRIMARY PRIMARY 8 ",
            "DRAWS IMAGE -32 4x3x2",
            "NODES BINTABLE 8 24x4",
            "HYPER_DRAWS IMAGE -64 2x3x2",
            "HYPER_NAMES BINTABLE 8 19x2",
            "SAMPLE_STATS BINTABLE 8 32x6"
        ]
    );
    let cols = |name: &str| f.hdu(name).unwrap().columns(&f);
    assert_eq!(cols("NODES"), ["NODE 1K", "X 1K spaxel", "Y 1K spaxel"]);
    assert_eq!(cols("HYPER_NAMES"), ["INDEX 1K", "NAME 7A", "UNIT 4A"]);
    assert_eq!(
        cols("SAMPLE_STATS"),
        ["CHAIN 1K", "DRAW 1K", "diverging 1D", "tree_depth 1D"]
    );
    let h = f.hdu("DRAWS").unwrap();
    assert_eq!(h.read_key::<i64>(&mut f, "NAXIS1").unwrap(), nn as i64);
    assert_eq!(h.read_key::<i64>(&mut f, "NAXIS3").unwrap(), nc as i64);
    let v: Vec<f32> = h.read_image(&mut f).unwrap();
    assert_eq!(v[(ndr + 2) * nn + 3], 1023.0); // chain 1, draw 2, node 3
    let h = f.hdu("NODES").unwrap();
    assert_eq!(h.read_col::<i64>(&mut f, "X").unwrap(), vec![1, 2, 0, 3]);
    assert_eq!(h.read_col::<i64>(&mut f, "Y").unwrap(), vec![1, 1, 2, 2]);
    let h = f.hdu("HYPER_DRAWS").unwrap();
    let hv: Vec<f64> = h.read_image(&mut f).unwrap();
    assert_eq!(hv[2 * (ndr + 1)], 1.5); // chain 1, draw 1, parameter 0
    let h = f.hdu("SAMPLE_STATS").unwrap();
    assert_eq!(
        h.read_col::<i64>(&mut f, "CHAIN").unwrap(),
        vec![0, 0, 0, 1, 1, 1]
    );
    if let Some(d) = std::env::var_os("VELMAP_KEEP_FITS") {
        std::fs::copy(&q, std::path::Path::new(&d).join("draws_sample.fits")).unwrap();
        std::fs::copy(&p, std::path::Path::new(&d).join("posterior_sample.fits")).unwrap();
    }

    // No hyperparameters and no sampler statistics: those HDUs are simply absent, and
    // the posterior's HYPER table has no row.
    let bare = Draws {
        hyper_names: vec![],
        hyper_units: vec![],
        hyper: vec![],
        sample_stats: vec![],
        ..draws.clone()
    };
    let r = dir.path().join("bare.fits");
    write_draws(&r, &bare).unwrap();
    let f = FitsFile::open(&r).unwrap();
    assert_eq!(f.num_hdus(), 3);
    assert!(f.hdu("HYPER_DRAWS").is_err());
    let r = dir.path().join("bare_post.fits");
    write_posterior(
        &r,
        &PosteriorImages {
            hyper: vec![],
            ..post.clone()
        },
    )
    .unwrap();
    let mut f = FitsFile::open(&r).unwrap();
    let h = f.hdu("HYPER").unwrap();
    assert!(h.read_col::<f64>(&mut f, "MEAN").unwrap().is_empty());

    let mut bad = draws.clone();
    bad.vel_kms.pop();
    assert!(write_draws(&dir.path().join("x.fits"), &bad)
        .unwrap_err()
        .to_string()
        .contains("chains x draws x nodes"));
}

#[test]
fn survey_table_layout_and_values() {
    use velmap::survey::table::{collect, COLUMNS};
    use velmap::survey::Galaxy;
    let dir = tempfile::tempdir().unwrap();
    let galaxy = |id: &str| Galaxy {
        id: id.into(),
        path: format!("/data/{id}.fits").into(),
        z: None,
        pa_deg: None,
        reference: None,
        re_spaxels: None,
    };
    let (files, _) = collect(
        &[galaxy("g0"), galaxy("a-longer-id")],
        dir.path(),
        velmap::output::plot::FigureFormat::Png,
    )
    .unwrap();
    assert!(
        files.iter().any(|p| p.ends_with("table/survey.fits")),
        "{files:?}"
    );
    let f = FitsFile::open(dir.path().join("table/survey.fits")).unwrap();
    let lay = f.layout().unwrap();
    assert_eq!(lay.len(), 2);
    assert_eq!(lay[0], "PRIMARY PRIMARY 8 ");
    assert!(
        lay[1].starts_with("GALAXIES BINTABLE 8 ") && lay[1].ends_with("x2"),
        "{lay:?}"
    );
    let ph = f.primary_hdu().unwrap();
    assert_eq!(ph.read_key::<i64>(&f, "NGAL").unwrap(), 2);
    assert_eq!(
        ph.read_key::<String>(&f, "ORIGIN").unwrap(),
        "velmap survey collect"
    );
    let h = f.hdu("GALAXIES").unwrap();
    let cols = h.columns(&f);
    assert_eq!(cols.len(), COLUMNS.len());
    for (k, ((name, unit, meaning), col)) in COLUMNS.iter().zip(&cols).enumerate() {
        assert!(col.starts_with(&format!("{name} ")), "{col}");
        assert_eq!(
            col.ends_with(&format!(" {unit}")),
            !unit.is_empty(),
            "{col}"
        );
        assert_eq!(
            h.read_key::<String>(&f, &format!("TCOMM{}", k + 1))
                .unwrap(),
            *meaning
        );
    }
    assert!(cols.contains(&"ID 11A".to_string()), "{cols:?}");
    assert!(cols.contains(&"RA 1D deg".to_string()), "{cols:?}");
    assert!(cols.contains(&"NX 1K spaxel".to_string()), "{cols:?}");
    assert_eq!(
        h.read_col::<String>(&f, "ID").unwrap(),
        ["g0", "a-longer-id"]
    );
    assert_eq!(
        h.read_col::<String>(&f, "STATUS").unwrap(),
        ["pending", "pending"]
    );
    assert_eq!(
        h.read_col::<String>(&f, "INPUT").unwrap(),
        ["/data/g0.fits", "/data/a-longer-id.fits"]
    );
    assert!(h
        .read_col::<f64>(&f, "RA")
        .unwrap()
        .iter()
        .all(|v| v.is_nan()));
    assert_eq!(h.read_col::<i64>(&f, "NX").unwrap(), [-1, -1]);
    assert_eq!(h.read_col::<String>(&f, "REASON").unwrap(), ["", ""]);
}
