//! Writing a mock: `cube.fits` (MaNGA LOGCUBE layout), `truth.fits` and `mock.json`.
//!
//! `truth.fits`: an empty primary HDU whose header holds the mock's identity and geometry
//! (`MOCK`, `SEED`, `Z`, `REFX`, `REFY`, rotation-curve and S/N parameters), then 2-D image
//! HDUs on the cube's spatial grid and WCS (numpy shape `[ny, nx]`, astropy
//! `hdul['TRUE_VEL'].data[y, x]`):
//!
//! | HDU | BUNIT | content |
//! |---|---|---|
//! | `TRUE_VEL` | km/s | line-of-sight velocity relative to the reference spaxel (`REFX`, `REFY`, zero-based), NaN outside the footprint |
//! | `TRUE_SNR` | | the target S/N (DER_SNR) the noise was set to, NaN outside |
//! | `TRUE_R` | spaxel | deprojected radius, NaN outside |
//! | `OUTER_FRAC` | | fraction of the outer (young) template, NaN outside |
//! | `NOISE_SIGMA` | 1E-17 erg/s/cm^2/Angstrom/spaxel | the Gaussian noise sigma per pixel, 0 without data |
//! | `FOOTPRINT` | | 0 outside the footprint, 1 with data, 2 lost to a dead fibre |
//! | `TRUE_SIGMA` | km/s | LOSVD dispersion (0 without `[losvd]`), NaN outside |
//! | `TRUE_H3` | | Gauss-Hermite h3, NaN outside |
//! | `TRUE_H4` | | Gauss-Hermite h4, NaN outside |
//! | `TRUE_VEL_MEAN` | km/s | mean velocity of the LOSVD relative to the reference spaxel's (TRUE_VEL plus the h3 shift), NaN outside |
//! | `LIGHT_R` | spaxel | radius of the light profile (S/N, populations, LOSVD, gas), NaN outside |
//! | `POP_WEIGHTS` | | 3-D `[ntemplates, ny, nx]`: weight of template k (header `TEMPLk`) per spaxel, NaN outside |
//! | `GAS_HA_EW` | Angstrom | gas Halpha equivalent width, rest frame (0 without gas), NaN outside |
//! | `GAS_VEL` | km/s | gas line-of-sight velocity relative to the reference spaxel's stellar velocity, NaN outside or without gas |

use super::simulate::{Mock, Truth};
use crate::cube::HeaderValue;
use crate::error::{Error, Result};
use crate::mock::config::Layout;
use crate::output::images::{write_images, Card, ImageData, ImageHdu};
use crate::output::OutputSet;
use std::path::Path;

/// The files a mock writes, in its output directory.
pub const MOCK_FILES: [&str; 3] = ["cube.fits", "truth.fits", "mock.json"];

/// Where the template of a mock came from, for `mock.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TemplateSource {
    /// The `--template` file, or None for the bundled templates the configuration names.
    pub file: Option<String>,
    /// Redshift of the template file's spectrum (0 for a rest-frame model).
    pub z: f64,
}

fn truth_cards(mock: &Mock) -> Vec<Card> {
    let c = &mock.config;
    let t = &mock.truth;
    let mut v = vec![
        Card::str("MOCK", c.name.clone(), "velmap mock galaxy"),
        Card::new(
            "SEED",
            if mock.seed <= i64::MAX as u64 {
                HeaderValue::Int(mock.seed as i64)
            } else {
                HeaderValue::Str(mock.seed.to_string())
            },
            "random seed of the noise",
        ),
        Card::float("Z", c.redshift, "redshift of the galaxy centre"),
        Card::int(
            "REFX",
            t.ref_x as i64,
            "reference spaxel x (zero-based, NAXIS1)",
        ),
        Card::int(
            "REFY",
            t.ref_y as i64,
            "reference spaxel y (zero-based, NAXIS2)",
        ),
        Card::float(
            "VC",
            c.rotation.vc_kms,
            "[km/s] rotation curve amplitude V_c",
        ),
        Card::float("RT", c.rotation.rt_spaxels, "[spaxel] turnover radius R_t"),
        Card::float(
            "SOUT",
            c.rotation.s_out_kms_per_spaxel,
            "[km/s/spaxel] outer slope s_out",
        ),
        Card::float("SNR0", c.snr.snr0, "central S/N (DER_SNR)"),
        Card::float("RC", c.snr.rc_spaxels, "[spaxel] S/N scale length r_c"),
    ];
    if let Some(d) = &c.disc {
        v.push(Card::float(
            "PA",
            d.pa_deg,
            "[deg] PA of +major axis, N through E",
        ));
        v.push(Card::float(
            "INCL",
            d.inclination_deg,
            "[deg] disc inclination",
        ));
    }
    if let Layout::Hexagon {
        hex_radius_spaxels, ..
    } = c.layout
    {
        v.push(Card::float(
            "HEXRAD",
            hex_radius_spaxels,
            "[spaxel] hexagon centre-to-vertex",
        ));
    }
    for (k, name) in mock.templates.iter().enumerate() {
        v.push(Card::str(
            format!("TEMPL{k}"),
            name.clone(),
            if !c.population.stops.is_empty() {
                "template of POP_WEIGHTS plane k"
            } else if k == 0 {
                "centre template"
            } else {
                "outer template"
            },
        ));
    }
    v
}

/// The image HDUs of `truth.fits` (see the module docs).
pub fn truth_hdus(truth: &Truth, wcs: &[(String, HeaderValue)]) -> Vec<ImageHdu> {
    let shape = vec![truth.ny, truth.nx];
    let wcs_cards = Card::from_pairs(wcs);
    let refs = [
        Card::int(
            "REFX",
            truth.ref_x as i64,
            "reference spaxel x (zero-based)",
        ),
        Card::int(
            "REFY",
            truth.ref_y as i64,
            "reference spaxel y (zero-based)",
        ),
    ];
    let img = |name: &str, unit: Option<&str>, data: ImageData| {
        let mut cards = Vec::new();
        if let Some(u) = unit {
            cards.push(Card::str("BUNIT", u, "unit of the values"));
        }
        cards.extend(wcs_cards.iter().cloned());
        cards.extend(refs.iter().cloned());
        ImageHdu::new(name, shape.clone(), data).with_cards(cards)
    };
    let footprint: Vec<i32> = truth
        .inside
        .iter()
        .zip(&truth.dead)
        .map(|(&i, &d)| {
            if !i {
                0
            } else if d {
                2
            } else {
                1
            }
        })
        .collect();
    vec![
        img(
            "TRUE_VEL",
            Some("km/s"),
            ImageData::F64(truth.vel_kms.clone()),
        ),
        img("TRUE_SNR", None, ImageData::F64(truth.snr.clone())),
        img(
            "TRUE_R",
            Some("spaxel"),
            ImageData::F64(truth.radius_spaxels.clone()),
        ),
        img(
            "OUTER_FRAC",
            None,
            ImageData::F64(truth.outer_fraction.clone()),
        ),
        img(
            "NOISE_SIGMA",
            Some("1E-17 erg/s/cm^2/Angstrom/spaxel"),
            ImageData::F64(truth.noise_sigma.clone()),
        ),
        img("FOOTPRINT", None, ImageData::I32(footprint)),
        img(
            "TRUE_SIGMA",
            Some("km/s"),
            ImageData::F64(truth.sigma_kms.clone()),
        ),
        img("TRUE_H3", None, ImageData::F64(truth.h3.clone())),
        img("TRUE_H4", None, ImageData::F64(truth.h4.clone())),
        img(
            "TRUE_VEL_MEAN",
            Some("km/s"),
            ImageData::F64(truth.vel_mean_kms.clone()),
        ),
        img(
            "LIGHT_R",
            Some("spaxel"),
            ImageData::F64(truth.light_radius_spaxels.clone()),
        ),
        {
            let mut cards = wcs_cards.clone();
            cards.extend(refs.iter().cloned());
            ImageHdu::new(
                "POP_WEIGHTS",
                vec![truth.weights.len(), truth.ny, truth.nx],
                ImageData::F64(truth.weights.concat()),
            )
            .with_cards(cards)
        },
        img(
            "GAS_HA_EW",
            Some("Angstrom"),
            ImageData::F64(truth.gas_ew_aa.clone()),
        ),
        img(
            "GAS_VEL",
            Some("km/s"),
            ImageData::F64(truth.gas_vel_kms.clone()),
        ),
    ]
}

/// Write `truth.fits` for `mock` to `path`.
pub fn write_truth(mock: &Mock, path: &Path) -> Result<()> {
    write_images(
        path,
        &truth_cards(mock),
        &truth_hdus(&mock.truth, &mock.cube.meta.spatial_wcs),
    )
}

/// The content of `mock.json`: the full configuration, the seed and where the template came from.
pub fn mock_json(mock: &Mock, template: &TemplateSource) -> serde_json::Value {
    let t = &mock.truth;
    let n_data = t
        .inside
        .iter()
        .zip(&t.dead)
        .filter(|(&i, &d)| i && !d)
        .count();
    serde_json::json!({
        "velmap_version": env!("CARGO_PKG_VERSION"),
        "mock": mock.config.name,
        "seed": mock.seed,
        "config": mock.config,
        "templates": mock.templates,
        "template_file": template.file,
        "template_z": template.z,
        "grid": { "nx": t.nx, "ny": t.ny, "nwave": mock.cube.nwave() },
        "reference_spaxel": { "x": t.ref_x, "y": t.ref_y },
        "n_spaxels_inside": t.inside.iter().filter(|&&b| b).count(),
        "n_spaxels_with_data": n_data,
        "files": MOCK_FILES,
    })
}

/// Write the three files of `mock` into `out` (all-or-nothing: nothing appears unless all
/// three were written; `out.commit()` is the caller's).
pub fn write_mock(mock: &Mock, template: &TemplateSource, out: &mut OutputSet) -> Result<()> {
    out.check_free(&MOCK_FILES)?;
    let p = out.reserve("cube.fits")?;
    crate::cube::write::write_logcube_with_correlation(&mock.cube, mock.correlation.as_ref(), &p)?;
    let p = out.reserve("truth.fits")?;
    write_truth(mock, &p)?;
    let p = out.reserve("mock.json")?;
    let text = serde_json::to_string_pretty(&mock_json(mock, template))
        .map_err(|e| Error::output(&p, format!("cannot format JSON: {e}")))?;
    std::fs::write(&p, text + "\n").map_err(|e| Error::output(&p, e.to_string()))?;
    Ok(())
}
