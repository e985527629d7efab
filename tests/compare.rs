//! `velmap compare` against a DAP-format MAPS file built here from a mock's truth: a DAP
//! frame 137 km/s from the mock's redshift (SCINPVEL), a known systematic offset of the DAP
//! (+23 km/s), known Gaussian noise (8 km/s), two DONOTUSE spaxels holding absurd values,
//! and one 3×3 bin in the stellar channel of a 5-channel BINID. The recovered offsets, the
//! rms, the slope and the counts must match what was put in; grids that differ are refused.
mod common;
use common::*;
use std::path::Path;
use std::process::Command;
use velmap::compare::{compose, relative};
use velmap::consts::C_KMS;

fn velmap(args: &[&str], cwd: &Path) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_velmap"))
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run velmap")
}

fn ok(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status.code(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Deterministic standard normal deviates (splitmix64 + Box-Muller).
struct Gauss(u64);
impl Gauss {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn next(&mut self) -> f64 {
        let (a, b) = (self.uniform(), self.uniform());
        (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
    }
}

const DAP_FRAME_SHIFT: f64 = 137.0;
const DAP_OFFSET: f64 = 23.0;
const DAP_SIGMA: f64 = 8.0;
const DONOTUSE: i32 = 1 << 30;
const MASKED: [(usize, usize); 2] = [(12, 10), (8, 9)];

struct Setup {
    dir: tempfile::TempDir,
    nx: usize,
    ny: usize,
    /// velmap's map.
    vel: Vec<f64>,
    good: Vec<bool>,
    refcz: f64,
    reference: (usize, usize),
    /// Truth in the DAP frame (before offset and noise), NaN outside.
    truth_dap: Vec<f64>,
    /// The DAP velocities written.
    dap_vel: Vec<f64>,
    cz_dap: f64,
    wcs: velmap::compare::Wcs,
    snr: Vec<f64>,
}

fn in_bin(x: usize, y: usize) -> bool {
    (12..=14).contains(&x) && (12..=14).contains(&y)
}

fn setup() -> Setup {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let toml = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/tests/data/small-2d.toml");
    ok(&velmap(
        &[
            "simulate",
            "--mock",
            toml.to_str().unwrap(),
            "--seed",
            "3",
            "--out",
            "mock",
        ],
        d,
    ));
    ok(&velmap(&["map", "mock/cube.fits", "--out", "map"], d));
    let maps = velmap::compare::read::read_velmap_maps(&d.join("map/maps.fits")).unwrap();
    let (prim, imgs) =
        velmap::compare::read::read_images(&d.join("mock/truth.fits"), &["TRUE_VEL", "TRUE_SNR"])
            .unwrap();
    let z = prim.get_f64("Z").unwrap();
    let (nx, ny) = (maps.grid.nx, maps.grid.ny);
    let n = nx * ny;
    let tv = &imgs["TRUE_VEL"].data;
    let cz_mock = C_KMS * z;
    let cz_dap = cz_mock + DAP_FRAME_SHIFT;
    // TRUE_VEL is relative to the mock's reference spaxel, at the mock's redshift Z.
    let truth_dap: Vec<f64> = tv
        .iter()
        .map(|&t| relative(compose(cz_mock, t), cz_dap))
        .collect();
    // The reference spaxel (V = 0, inverse variance 0 by definition) counts as good.
    let ri = maps.reference.1 * nx + maps.reference.0;
    let good: Vec<bool> = (0..n)
        .map(|i| maps.mask[i] == 0 && maps.vel[i].is_finite() && (maps.ivar[i] > 0.0 || i == ri))
        .collect();
    let mut g = Gauss(11);
    let mut dap_vel = vec![0.0; n];
    for i in 0..n {
        if truth_dap[i].is_finite() {
            dap_vel[i] = truth_dap[i] + DAP_OFFSET + DAP_SIGMA * g.next();
        }
    }
    // One bin: the mean truth of its spaxels, noise σ/3.
    let members: Vec<usize> = (0..n).filter(|&i| in_bin(i % nx, i / nx)).collect();
    let mean = members.iter().map(|&i| truth_dap[i]).sum::<f64>() / members.len() as f64;
    let bin_value = mean + DAP_OFFSET + DAP_SIGMA / 3.0 * g.next();
    for &i in &members {
        dap_vel[i] = bin_value;
    }
    for (x, y) in MASKED {
        dap_vel[y * nx + x] = 3000.0;
    }
    Setup {
        nx,
        ny,
        vel: maps.vel,
        good,
        refcz: maps.refcz_kms.unwrap(),
        reference: maps.reference,
        truth_dap,
        dap_vel,
        cz_dap,
        wcs: maps.grid.wcs.unwrap(),
        snr: imgs["TRUE_SNR"].data.clone(),
        dir,
    }
}

/// Write a DAP MAPS file: `shape` (nx, ny), `dcrval1` arcsec added to CRVAL1, with or
/// without SCINPVEL.
fn write_dap(
    st: &Setup,
    name: &str,
    shape: (usize, usize),
    dcrval1: f64,
    scinpvel: bool,
) -> std::path::PathBuf {
    let (nx, ny) = shape;
    let n = nx * ny;
    let at = |i: usize| -> Option<usize> {
        let (x, y) = (i % nx, i / nx);
        (x < st.nx && y < st.ny).then_some(y * st.nx + x)
    };
    let mut vel = vec![0f64; n];
    let mut ivar = vec![0f64; n];
    let mut mask = vec![1 | DONOTUSE; n]; // NOCOV | DONOTUSE outside
    let mut snr = vec![0f64; n];
    let mut bin_spx = vec![-1i32; n];
    let mut bin_st = vec![-1i32; n];
    let mut next = 0;
    let mut block_id = -1;
    for i in 0..n {
        let Some(j) = at(i) else { continue };
        if !st.truth_dap[j].is_finite() {
            continue;
        }
        vel[i] = st.dap_vel[j];
        let (x, y) = (j % st.nx, j / st.nx);
        ivar[i] = if in_bin(x, y) { 9.0 } else { 1.0 } / (DAP_SIGMA * DAP_SIGMA);
        mask[i] = if MASKED.contains(&(x, y)) {
            DONOTUSE | 1 << 7
        } else {
            0
        };
        // The mock is at S/N 35-50 everywhere; a tenth of it spreads the units over the
        // S/N bins [3,4), [4,5), [5,7) (the DAP's noise stays 8 km/s in all).
        snr[i] = st.snr[j] / 10.0;
        bin_spx[i] = next;
        if in_bin(x, y) {
            if block_id < 0 {
                block_id = next;
                next += 1;
            }
            bin_st[i] = block_id;
        } else {
            bin_st[i] = next;
            next += 1;
        }
        bin_spx[i] = i as i32; // channel 1 (binned spectra): every spaxel its own
    }
    let w = &st.wcs;
    let wcs = vec![
        s("CTYPE1", &w.ctype[0]),
        s("CTYPE2", &w.ctype[1]),
        f("CRPIX1", w.crpix[0]),
        f("CRPIX2", w.crpix[1]),
        f("CRVAL1", w.crval[0] + dcrval1 / 3600.0),
        f("CRVAL2", w.crval[1]),
        f("CD1_1", w.cd[0][0]),
        f("CD1_2", w.cd[0][1]),
        f("CD2_1", w.cd[1][0]),
        f("CD2_2", w.cd[1][1]),
    ];
    let with = |extra: Vec<velmap::fits::Card>| {
        let mut c = wcs.clone();
        c.extend(extra);
        c
    };
    let mut prim = vec![
        s("DAPTYPE", "HYB10-MILESHC-MASTARHC2"),
        s("DAPFRMT", "MAPS"),
    ];
    if scinpvel {
        prim.push(f("SCINPVEL", st.cz_dap));
    }
    let mut binid = bin_spx.clone();
    for ch in 1..5 {
        binid.extend(if ch == 1 { &bin_st } else { &bin_spx });
    }
    let names = [
        "Binned spectra",
        "Stellar continua",
        "Em. line moments",
        "Em. line models",
        "Spectral indices",
    ];
    let bin_cards: Vec<_> = names
        .iter()
        .enumerate()
        .map(|(k, v)| s(&format!("C{}", k + 1), v))
        .collect();
    let hdus = vec![
        primary(prim),
        image("SPX_SNR", &[nx, ny], Data::F64(snr), with(vec![])),
        image("BINID", &[nx, ny, 5], Data::I32(binid), with(bin_cards)),
        image(
            "STELLAR_VEL",
            &[nx, ny],
            Data::F64(vel),
            with(vec![s("BUNIT", "km/s")]),
        ),
        image("STELLAR_VEL_IVAR", &[nx, ny], Data::F64(ivar), with(vec![])),
        image(
            "STELLAR_VEL_MASK",
            &[nx, ny],
            Data::I32(mask),
            with(vec![s("MASKNAME", "MANGA_DAPPIXMASK")]),
        ),
    ];
    let p = st.dir.path().join(name);
    write_fits(&p, &hdus);
    p
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let m = v.len();
    if m % 2 == 1 {
        v[m / 2]
    } else {
        0.5 * (v[m / 2 - 1] + v[m / 2])
    }
}

#[test]
fn compare_recovers_offset_and_scatter_and_refuses_other_grids() {
    let st = setup();
    let d = st.dir.path();
    let (nx, ny) = (st.nx, st.ny);
    let dap = write_dap(&st, "dap-MAPS.fits", (nx, ny), 0.0, true);
    let stdout = ok(&velmap(&["compare", "map", dap.to_str().unwrap()], d));
    println!("{stdout}");
    assert!(stdout.contains(">=20") && stdout.contains("slope velmap/DAP"));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("map/compare/compare.json")).unwrap())
            .unwrap();
    for f in [
        "compare.csv",
        "compare_diff_map.png",
        "compare_scatter.png",
        "compare_rms_snr.png",
    ] {
        assert!(d.join("map/compare").join(f).is_file(), "{f} missing");
    }
    let num = |k: &str| j[k].as_f64().unwrap_or_else(|| panic!("{k}: {}", j[k]));
    assert_eq!(j["dap_cz_source"], "SCINPVEL");
    assert_eq!(j["dap_binid_channel"], 1);
    assert_eq!(j["wcs_checked"], true);

    // The offsets. velmap's reference in the DAP frame, from REFCZ, against the truth there
    // (which the DAP carries with its +23 km/s).
    let u_refcz = relative(st.refcz, st.cz_dap);
    let ri = st.reference.1 * nx + st.reference.0;
    let truth_ref = st.truth_dap[ri] + DAP_OFFSET;
    let expect = u_refcz - truth_ref;
    let got = num("offset_robust_kms");
    println!(
        "robust offset {got:.2} km/s, expected {expect:.2} (REFCZ {:.2}, DAP frame {:.2})",
        st.refcz, st.cz_dap
    );
    assert!(
        (got - expect).abs() < 4.0,
        "robust offset {got} vs {expect}"
    );
    assert!((num("reference_dap_frame_kms") - u_refcz).abs() < 1e-6);
    // At the reference spaxel: exactly u_ref − the DAP value written there.
    let at_ref = num("offset_at_reference_kms");
    assert!(
        (at_ref - (u_refcz - st.dap_vel[ri])).abs() < 1e-6,
        "{at_ref}"
    );

    // Counts: the 3×3 bin counts once, the two DONOTUSE spaxels not at all.
    let n = nx * ny;
    let compared: Vec<usize> = (0..n)
        .filter(|&i| {
            st.good[i] && st.truth_dap[i].is_finite() && !MASKED.contains(&(i % nx, i / nx))
        })
        .collect();
    let in_block = compared.iter().filter(|&&i| in_bin(i % nx, i / nx)).count();
    assert!(
        in_block >= 5,
        "the bin should hold velmap spaxels ({in_block})"
    );
    assert_eq!(
        j["n_units"].as_u64().unwrap() as usize,
        compared.len() - in_block + 1
    );
    assert_eq!(j["n_units_binned"], 1);
    assert_eq!(
        j["n_spaxels_compared"].as_u64().unwrap() as usize,
        compared.len()
    );
    let csv = std::fs::read_to_string(d.join("map/compare/compare.csv")).unwrap();
    let head: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).unwrap();
    for (x, y) in MASKED {
        let row: Vec<&str> = csv
            .lines()
            .map(|l| l.split(',').collect::<Vec<_>>())
            .find(|r| r[0] == x.to_string() && r[1] == y.to_string())
            .unwrap();
        assert_eq!(row[col("dap_donotuse")], "1");
        assert_eq!(row[col("unit")], "-1");
        assert_eq!(row[col("diff_kms")], "");
    }

    // The scatter: velmap's own errors against the truth (common reference noise removed
    // as a median) combined with the DAP's 8 km/s.
    let e: Vec<f64> = compared
        .iter()
        .filter(|&&i| !in_bin(i % nx, i / nx))
        .map(|&i| {
            let t = relative(st.truth_dap[i], st.truth_dap[ri]);
            st.vel[i] - t
        })
        .collect();
    let m = median(e.clone());
    let rms_vm = (e.iter().map(|x| (x - m).powi(2)).sum::<f64>() / e.len() as f64).sqrt();
    let expect_rms = rms_vm.hypot(DAP_SIGMA);
    let all = &j["all"];
    let rms = all["rms_diff_kms"].as_f64().unwrap();
    println!("rms {rms:.2} km/s, expected {expect_rms:.2} (velmap {rms_vm:.2} ⊕ DAP {DAP_SIGMA})");
    assert!(
        (rms / expect_rms - 1.0).abs() < 0.15,
        "rms {rms} vs {expect_rms}"
    );
    assert!(all["median_diff_kms"].as_f64().unwrap().abs() < 1.0);
    assert!(all["chi_rms"].as_f64().unwrap().is_finite());
    let bins = j["snr_bins"].as_array().unwrap();
    assert_eq!(bins.len(), 7);
    let nsum: u64 = bins.iter().map(|b| b["n"].as_u64().unwrap()).sum();
    assert_eq!(
        nsum + j["n_below_snr2"].as_u64().unwrap(),
        all["n"].as_u64().unwrap()
    );
    let filled: Vec<&serde_json::Value> = bins
        .iter()
        .filter(|b| b["n"].as_u64().unwrap() >= 20)
        .collect();
    assert!(
        filled.len() >= 2,
        "units should spread over the S/N bins: {bins:?}"
    );
    for b in &filled {
        let rs = b["robust_sigma_kms"].as_f64().unwrap();
        assert!(
            (4.0..14.0).contains(&rs),
            "robust sigma {rs} in {}",
            b["label"]
        );
    }
    assert!(j["slope"]["n"].as_u64().unwrap() < all["n"].as_u64().unwrap());
    let slope = j["slope"]["slope"].as_f64().unwrap();
    assert!((slope - 1.0).abs() < 0.1, "slope {slope}"); // 42 units, SE 0.033

    // A second run without --force refuses to overwrite; with it, replaces the set.
    let again = velmap(&["compare", "map", dap.to_str().unwrap()], d);
    assert_eq!(again.status.code(), Some(2));
    ok(&velmap(
        &[
            "compare",
            "map",
            dap.to_str().unwrap(),
            "--force",
            "--snr",
            "velmap",
        ],
        d,
    ));

    // Refusals: exit 2, one line naming the DAP file, nothing written.
    let refuse = |p: &Path, expect: &str| {
        let out = velmap(
            &["compare", "map", p.to_str().unwrap(), "--out", "refused"],
            d,
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.contains(&p.display().to_string()) && err.contains(expect),
            "{err}"
        );
        assert!(!d.join("refused").exists());
        println!("{}", err.trim());
    };
    refuse(
        &write_dap(&st, "small-MAPS.fits", (nx - 1, ny), 0.0, true),
        "compare maps of the same cube",
    );
    refuse(
        &write_dap(&st, "shifted-MAPS.fits", (nx, ny), 2.0, true),
        "WCS",
    );
    refuse(
        &write_dap(&st, "noz-MAPS.fits", (nx, ny), 0.0, false),
        "--dap-cz",
    );
    // ...and --dap-cz supplies the frame.
    let noz = d.join("noz-MAPS.fits");
    let cz = format!("{}", st.cz_dap);
    ok(&velmap(
        &[
            "compare",
            "map",
            noz.to_str().unwrap(),
            "--dap-cz",
            &cz,
            "--out",
            "withcz",
        ],
        d,
    ));
    let j2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("withcz/compare.json")).unwrap())
            .unwrap();
    assert!((j2["offset_robust_kms"].as_f64().unwrap() - got).abs() < 1e-9);
}

/// A DAP file whose BINID is 2-D (one channel) and that has no WCS is still compared (shape only, with a warning).
#[test]
fn two_d_binid_and_sign_of_frame() {
    // Library level, on synthetic maps: velmap at REFCZ = DAP c z + 300 km/s; a spaxel with
    // V = 0 is then at +300/(1 + cz/c) in the DAP frame, so an offset at the reference of
    // exactly 0 needs the DAP to say so.
    use velmap::compare::{compare, CompareConfig, DapMaps, Grid, VelmapMaps};
    let (nx, ny) = (5usize, 4usize);
    let n = nx * ny;
    let cz_dap = 9000.0;
    let refcz = 9300.0;
    let u = relative(refcz, cz_dap);
    let v: Vec<f64> = (0..n).map(|i| 10.0 * i as f64 - 50.0).collect();
    let vm = VelmapMaps {
        path: "maps.fits".into(),
        grid: Grid { nx, ny, wcs: None },
        vel: v
            .iter()
            .enumerate()
            .map(|(i, x)| if i == 7 { 0.0 } else { *x })
            .collect(),
        ivar: vec![1.0; n],
        mask: vec![0; n],
        snr: vec![10.0; n],
        reference: (2, 1),
        refcz_kms: Some(refcz),
    };
    let dapv: Vec<f64> = vm.vel.iter().map(|&x| compose(u, x)).collect();
    let mut binid: Vec<f64> = (0..n).map(|i| i as f64).collect();
    binid[0] = -1.0;
    let dm = DapMaps {
        path: "dap.fits".into(),
        grid: Grid { nx, ny, wcs: None },
        vel: dapv,
        ivar: vec![1.0; n],
        mask: vec![0; n],
        snr: vec![10.0; n],
        binid: Some(binid),
        binid_channel: None,
        donotuse_bit: 30,
        cz_kms: cz_dap,
        cz_source: "SCINPVEL".into(),
    };
    let c = compare(&vm, &dm, &CompareConfig::default()).unwrap();
    assert!(c.offset_at_reference_kms.unwrap().abs() < 1e-9);
    assert!(c.offset_robust_kms.abs() < 1e-9);
    assert!(c.all.rms_diff_kms < 1e-9);
    assert_eq!(c.n_units, n - 1, "BINID -1 is excluded");
    assert!(!c.wcs_checked && !c.warnings.is_empty());
    assert!((c.slope.slope_ols - 1.0).abs() < 1e-6);
    // The naive frame (REFCZ − c z, no division by 1 + z) would leave 300 − u = 8.7 km/s.
    assert!((300.0 - u - 8.7).abs() < 0.05, "{}", 300.0 - u);
}

/// The frame conversion against an analytic value: a spaxel at V = +300 km/s relative to a
/// reference at c z = 9000 km/s, seen from a DAP frame at c z = 8700 km/s, is at
/// c ((1 + 9000/c)(1 + 300/c) / (1 + 8700/c) − 1) = 591.83124 km/s (not 600).
#[test]
fn frame_conversion_matches_the_analytic_value() {
    let u = relative(9000.0, 8700.0);
    assert!((u - 291.539_501).abs() < 1e-5, "{u}");
    let v = compose(u, 300.0);
    assert!((v - 591.831_243).abs() < 1e-5, "{v}");
    let exact =
        C_KMS * ((1.0 + 9000.0 / C_KMS) * (1.0 + 300.0 / C_KMS) / (1.0 + 8700.0 / C_KMS) - 1.0);
    assert!((v - exact).abs() < 1e-9);
    // The other sign of the frame difference is 600 km/s away from this.
    assert!((compose(relative(8700.0, 9000.0), 300.0) - v).abs() > 580.0);
}
