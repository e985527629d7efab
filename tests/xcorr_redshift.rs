//! Absolute cz of the eight MaNGA DAP test spectra (tests/data/MaNGA_test_spectra.fits.gz,
//! BSD 3-Clause, SDSS; see tests/data/LICENSE-BSD3.txt) against the bundled MaStar SSP
//! template, compared with the DAP's own pPXF values (cz = c z, 1 + z = λ_obs/λ_rest).

use std::path::Path;
use velmap::xcorr::redshift::{
    measure_cz_prepared, prepare_template, read_template, RedshiftConfig, DEFAULT_TEMPLATE,
};

const DAP_CZ: [Option<f64>; 8] = [
    Some(14880.7),
    Some(15053.4),
    Some(14787.5),
    Some(8291.8),
    Some(9261.4),
    None,
    Some(5123.5),
    Some(5455.6),
];
const DAP_ERR: [f64; 8] = [2.0, 1.5, 2.4, 2.2, 1.1, 0.0, 26.1, 4.7];

#[test]
fn dap_test_spectra_cz_within_25_kms() {
    check_against_dap(&RedshiftConfig::default());
}

/// The same with the strong OH sky lines masked too (`LineMaskConfig::oh`, docs/method.md "OH
/// sky lines"): every cz stays within 25 km/s of the DAP's.
#[test]
fn dap_test_spectra_cz_within_25_kms_with_the_oh_mask() {
    let mut cfg = RedshiftConfig::default();
    cfg.mask.oh = true;
    check_against_dap(&cfg);
}

/// Measure the eight spectra with `cfg` and check each against the DAP's cz.
fn check_against_dap(cfg: &RedshiftConfig) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/MaNGA_test_spectra.fits.gz");
    let cube = velmap::cube::read(&path).unwrap();
    assert_eq!(cube.nspaxels(), 8);
    let tpl = prepare_template(&read_template(DEFAULT_TEMPLATE).unwrap(), cfg).unwrap();
    for i in 0..8 {
        let r = measure_cz_prepared(&cube.spectrum(i), &tpl, cfg);
        eprintln!(
            "{i}: cz {:.1} ± {:.1} ({} bins) {} {} | DAP {:?}",
            r.cz_kms, r.sigma_kms, r.n_bins_pass, r.status, r.reason, DAP_CZ[i]
        );
        match i {
            5 => {
                assert_eq!(r.status, "rejected");
                assert!(r.reason.contains("no good pixel"), "{}", r.reason);
            }
            6 => {
                // S/N about 1.5: within 3 σ (σ from both errors) or flagged.
                if r.status == "ok" {
                    let s = (r.sigma_kms.powi(2) + DAP_ERR[6].powi(2)).sqrt();
                    assert!((r.cz_kms - DAP_CZ[6].unwrap()).abs() <= 3.0 * s, "{r:?}");
                } else {
                    assert!(!r.reason.is_empty());
                }
            }
            _ => {
                assert_eq!(r.status, "ok", "{i}: {}", r.reason);
                let d = r.cz_kms - DAP_CZ[i].unwrap();
                assert!(
                    d.abs() <= 25.0,
                    "{i}: cz {} vs DAP {:?}",
                    r.cz_kms,
                    DAP_CZ[i]
                );
            }
        }
    }
}
