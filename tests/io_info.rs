//! `velmap info` on the real bundled files: the results issue 2 requires.
use std::path::{Path, PathBuf};
use std::process::Command;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn info_json(p: &Path) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_velmap"))
        .args(["info", "--json"])
        .arg(p)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn dap_test_spectra_list_eight_and_reject_index_5() {
    let j = info_json(&data("MaNGA_test_spectra.fits.gz"));
    assert_eq!(j["kind"], "spectrum-rows");
    assert_eq!(j["nspaxels"], 8);
    assert_eq!(j["nwave"], 4563);
    assert_eq!(j["selection"]["min_good"], 3780);
    assert_eq!(j["selection"]["n_selected"], 7);
    assert_eq!(j["selection"]["rejected"]["no_good_pixels"], 1);
    let sp = j["spaxels"].as_array().unwrap();
    assert_eq!(sp.len(), 8);
    for s in sp {
        let i = s["index"].as_u64().unwrap();
        assert_eq!(s["selected"].as_bool().unwrap(), i != 5, "spectrum {i}");
    }
    assert_eq!(sp[5]["reason"], "no-good-pixels");
    assert_eq!(sp[5]["n_good"], 0);
    let v = j["wavelength"]["kms_per_pixel"].as_f64().unwrap();
    assert!((v - 69.03).abs() < 0.01, "{v}");
    assert_eq!(j["wavelength"]["medium"], "vacuum");
    // Index 6 is the S/N ~ 1.5 spectrum of the data README.
    let s6 = sp[6]["snr"].as_f64().unwrap();
    assert!(s6 > 0.5 && s6 < 3.0, "{s6}");

    // The text report says the same in words.
    let out = Command::new(env!("CARGO_BIN_EXE_velmap"))
        .arg("info")
        .arg(data("MaNGA_test_spectra.fits.gz"))
        .output()
        .unwrap();
    let t = String::from_utf8_lossy(&out.stdout);
    assert!(t.contains("7 of 8 spectra selected"), "{t}");
    assert!(
        t.lines()
            .any(|l| l.trim_start().starts_with("5 ") && l.contains("rejected: no good pixel")),
        "{t}"
    );
}

#[test]
fn text_spaxels_of_7991_12701_have_der_snr_44_and_26() {
    for (name, want) in [("spaxel-38-38.txt", 44.0), ("spaxel-38-26.txt", 26.0)] {
        let j = info_json(&data(name));
        assert_eq!(j["kind"], "text-spectrum");
        let snr = j["snr"]["median"].as_f64().unwrap();
        assert!(
            (snr - want).abs() < 1.5,
            "{name}: DER_SNR {snr}, expected about {want}"
        );
    }
}
