//! The map products, in the MaNGA DAP MAPS style: `maps.fits` (the local map),
//! `posterior.fits` (the global fit's posterior summaries) and `draws.fits` (the
//! posterior draws themselves).
//!
//! Layout, following the DAP conventions:
//! - HDU 0 is an empty primary whose header carries the provenance: `VELMAPV` (velmap
//!   version), `VMPROD` (`MAPS`, `POSTERIOR` or `DRAWS`), `OBJECT`, `OBJRA`, `OBJDEC`,
//!   `INFILE`, the reference spaxel `REFX`, `REFY` (zero-based, numpy `[REFY, REFX]`), and
//!   the run's whole configuration as one JSON string `VMCONFIG` (long-string `CONTINUE`
//!   convention; `json.loads(hdr['VMCONFIG'])` in Python).
//! - Every map is a 2-D image of shape `[ny, nx]` on the cube's spatial grid, carrying the
//!   cube's spatial WCS cards (with `WCSAXES = 2`), so DS9 or astropy's `WCS(hdr)` place it
//!   on the sky. Pixel `(x, y)` is `data[y, x]` in numpy.
//! - A measured quantity is a triplet `X`, `X_IVAR`, `X_MASK`: `X` has `HDUCLAS2 = 'DATA'`,
//!   `ERRDATA = 'X_IVAR'`, `QUALDATA = 'X_MASK'`; the inverse variance has
//!   `HDUCLAS2 = 'ERROR'`, `HDUCLAS3 = 'INVMSE'`, `SCIDATA`, `QUALDATA`; the mask has
//!   `HDUCLAS2 = 'QUALITY'`, `HDUCLAS3 = 'FLAG32BIT'`, `SCIDATA`, `ERRDATA`, and one card
//!   `BITn` per defined bit naming it. Every image has `HDUCLAS1 = 'IMAGE'` and `BUNIT`.
//! - Unlike the DAP, which stores 0 in masked pixels, a spaxel without a value holds NaN
//!   (and inverse variance 0) so that an unmasked use cannot mistake it for 0 km/s; its
//!   mask is non-zero as well.
//!
//! - Every extension has `HDUCLASS = 'SDSS'`; the velocity is `STELLAR_VEL` (with
//!   `STELLAR_VEL_IVAR`, `STELLAR_VEL_MASK`) and the S/N `SPX_SNR`, as in the DAP, so code
//!   written for DAP MAPS files (`hdu['STELLAR_VEL'].data`) reads velmap's.
//! - The primary header also carries the input cube's primary header (the DRP's, for a
//!   MaNGA cube), after velmap's own cards, and `REFCZ` (c z of the reference spaxel, km/s)
//!   in every velocity product when the redshift is known.
//!
//! The mask bits of `STELLAR_VEL_MASK` are [`VEL_MASK_BITS`], named in the `BITn` cards,
//! with `MASKNAME = 'MANGA_DAPPIXMASK'`: a bit that exists in the DAP's MANGA_DAPPIXMASK
//! (NOCOV 0, NOVALUE 4, FITFAILED 7, NEARBOUND 8, DONOTUSE 30) has the DAP's number and
//! meaning; velmap's own (DISCONNECTED 16, UNCONVERGED 17) use numbers the DAP leaves
//! undefined. 0 means good, and the writer sets [`DONOTUSE`] on every spaxel with any other
//! bit set.
//!
//! Velocities are relative to the reference spaxel, in the DAP's convention: a spaxel at
//! redshift z has `V = c ((1 + z) / (1 + z_ref) − 1)` with `c z_ref = REFCZ`. So its c z
//! is exactly `REFCZ + V + REFCZ · V / c` (not `REFCZ + V`), and its velocity relative to
//! another systemic redshift z_sys (the DAP's `SCINPVEL`-based frame) is
//! `c ((1 + z_ref)(1 + V / c) / (1 + z_sys) − 1)`; [`velocity_in_frame`] computes it.

use crate::cube::CubeMeta;
use crate::error::{Error, Result};
use crate::output::images::{
    write_fits, Card, ColumnData, Hdu, ImageData, ImageHdu, TableColumn, TableHdu,
};
use std::path::Path;

/// One bit of a mask image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaskBit {
    /// Bit number (value `1 << bit`).
    pub bit: u32,
    /// Short name, written as the `BITn` card of the mask HDU.
    pub name: &'static str,
    /// What it means.
    pub description: &'static str,
}

/// No spectrum: outside the IFU footprint, or every pixel flagged (DRP `DONOTUSE`).
pub const NOCOV: i32 = 1 << 0;
/// Has a spectrum but was not selected (S/N below the threshold, too few good pixels, ...):
/// the DAP's NOVALUE (bit 4, "did not meet selection criteria").
pub const NOVALUE: i32 = 1 << 4;
/// Selected, but its pair estimate did not fit (fewer than two of the four bins passed):
/// the DAP's FITFAILED (bit 7).
pub const FITFAILED: i32 = 1 << 7;
/// The cross-correlation peak was at the edge of the search range (no value reported):
/// the DAP's NEARBOUND (bit 8).
pub const NEARBOUND: i32 = 1 << 8;
/// Not linked to the reference spaxel: its anchor failed, or (global fit) its node is not
/// in the reference's connected component of the edge graph (velmap's own, bit 16).
pub const DISCONNECTED: i32 = 1 << 16;
/// (Posterior) the chains did not mix for this spaxel: R-hat > 1.01 or ESS < 400
/// (velmap's own, bit 17).
pub const UNCONVERGED: i32 = 1 << 17;
/// (Posterior) the posterior has separate modes (set with UNCONVERGED): the mean and sd
/// average several modes (`global::posterior_multimodal`; velmap's own, bit 18).
pub const MULTIMODAL: i32 = 1 << 18;
/// Do not use this value (set with any other bit, as the DAP's bit 30).
pub const DONOTUSE: i32 = 1 << 30;

/// The bits of every `*_MASK` image velmap writes.
pub const VEL_MASK_BITS: &[MaskBit] = &[
    MaskBit {
        bit: 0,
        name: "NOCOV",
        description: "no spectrum: outside the footprint or all pixels flagged",
    },
    MaskBit {
        bit: 4,
        name: "NOVALUE",
        description: "not selected (low S/N or too few good pixels)",
    },
    MaskBit {
        bit: 7,
        name: "FITFAILED",
        description: "pair estimate not fit (fewer than two bins passed)",
    },
    MaskBit {
        bit: 8,
        name: "NEARBOUND",
        description: "correlation peak at the edge of the search range",
    },
    MaskBit {
        bit: 16,
        name: "DISCONNECTED",
        description: "not linked to the reference spaxel",
    },
    MaskBit {
        bit: 17,
        name: "UNCONVERGED",
        description: "posterior: R-hat > 1.01 or ESS < 400",
    },
    MaskBit {
        bit: 18,
        name: "MULTIMODAL",
        description: "posterior: multimodal (separate modes), mean and sd average the modes",
    },
    MaskBit {
        bit: 30,
        name: "DONOTUSE",
        description: "do not use (set with any other bit)",
    },
];

/// The `MASKNAME` of every mask image: the bit numbers follow the DAP's pixel mask.
pub const MASKNAME: &str = "MANGA_DAPPIXMASK";

/// The velocity of a spaxel relative to the systemic redshift `z_sys`, km/s, from its
/// velocity `v_kms` relative to the reference spaxel at redshift `z_ref` (`REFCZ / c`):
/// `c ((1 + z_ref)(1 + v / c) / (1 + z_sys) − 1)`, exact (relativistic addition of the
/// redshifts, the DAP's convention for velocities relative to a systemic redshift).
pub fn velocity_in_frame(v_kms: f64, z_ref: f64, z_sys: f64) -> f64 {
    use crate::consts::C_KMS;
    C_KMS * ((1.0 + z_ref) * (1.0 + v_kms / C_KMS) / (1.0 + z_sys) - 1.0)
}

/// The names of the bits set in `mask`, in bit order (e.g. for a summary or a legend).
pub fn mask_names(mask: i32) -> Vec<&'static str> {
    VEL_MASK_BITS
        .iter()
        .filter(|b| mask & (1 << b.bit) != 0)
        .map(|b| b.name)
        .collect()
}

/// The local map of one run, ready to write as `maps.fits` with [`write_local_maps`].
/// Every per-spaxel vector has `nx * ny` entries, index `y * nx + x`.
#[derive(Debug, Clone)]
pub struct LocalMapImages<'a> {
    /// Header facts and spatial WCS of the input cube.
    pub meta: &'a CubeMeta,
    /// Spaxels along FITS NAXIS1.
    pub nx: usize,
    /// Spaxels along FITS NAXIS2.
    pub ny: usize,
    /// Velocity relative to the reference spaxel, km/s (positive = receding); NaN = no value.
    pub vel_kms: Vec<f64>,
    /// Inverse variance of `vel_kms`, (km/s)^-2; 0 where there is no value.
    pub vel_ivar: Vec<f64>,
    /// `STELLAR_VEL_MASK` bits ([`VEL_MASK_BITS`]); 0 = good. Must be non-zero where `vel_kms` is NaN.
    pub vel_mask: Vec<i32>,
    /// DER_SNR of the spaxel's spectrum (per pixel); NaN where not measured.
    pub snr: Vec<f64>,
    /// Wavelength bins (of four) whose estimate passed in the spaxel's own pair; -1 = no pair.
    pub nbins_pass: Vec<i32>,
    /// c_min: the smallest criterion scale c at which at least two bins pass; NaN = no pair.
    pub cmin: Vec<f64>,
    /// Patch (index of the anchor the spaxel was measured against, 0-based); -1 = none
    /// (the reference spaxel, the anchors' own pairs with the centre, and unselected spaxels).
    pub patch: Vec<i32>,
    /// The Cramér-Rao bound of each spaxel's own velocity, km/s (`VEL_CRLB`,
    /// [`crate::spectrum::crlb`]); NaN where not selected or not measurable.
    pub crlb_kms: Vec<f64>,
    /// `STELLAR_SIGMA2_REL`: the LOSVD's σ² − σ_ref², km²/s², relative to the reference
    /// spaxel (0 there), from the widths of the correlation peaks (Tonry & Davis;
    /// [`crate::technique::SpaxelResult::dsigma2_kms2`]); NaN = not measured.
    pub sigma2_rel_kms2: Vec<f64>,
    /// Inverse variance of `sigma2_rel_kms2`, (km²/s²)^-2; 0 where there is no value (and
    /// at the reference, exact by definition).
    pub sigma2_rel_ivar: Vec<f64>,
    /// `STELLAR_SIGMA2_REL_MASK` bits ([`VEL_MASK_BITS`]): the velocity's mask where that
    /// is set, else `FITFAILED` where σ² − σ_ref² was not measured; 0 = good. Non-zero
    /// where `sigma2_rel_kms2` is NaN.
    pub sigma2_rel_mask: Vec<i32>,
    /// `BINID`: the DAP's bin index, here one bin per used spaxel (its index among the
    /// selected spaxels, 0-based); -1 = not used.
    pub binid: Vec<i32>,
    /// Projected disc geometry for `SPX_ELLCOO` (centre = the reference spaxel); `None`
    /// when not measured (then `SPX_ELLCOO` is not written).
    pub disc: Option<DiscGeometry>,
    /// The reference spaxel `(x, y)`, zero-based; its velocity is 0 by definition.
    pub ref_xy: (usize, usize),
    /// c·z of the reference spaxel, km/s, when measured or given (`REFCZ`); see the module
    /// docs for the exact conversion of `STELLAR_VEL` to c z.
    pub ref_cz_kms: Option<f64>,
    /// The run's full configuration as a JSON document (written as `VMCONFIG`).
    pub config_json: String,
    /// Further primary-header cards (e.g. `TECHNIQ`, `SMOOTH`, timings).
    pub extra_primary: Vec<Card>,
}

/// The projected geometry of a thin disc, for elliptical coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscGeometry {
    /// Position angle of the major axis, degrees east of north.
    pub pa_deg: f64,
    /// Inclination, degrees (0 = face on), from the white-light axis ratio b/a:
    /// cos i = b/a (infinitely thin disc).
    pub inclination_deg: f64,
}

/// One hyperparameter's posterior summary (a row of the `HYPER` table of `posterior.fits`).
#[derive(Debug, Clone, PartialEq)]
pub struct HyperSummary {
    /// Parameter name as in the model file (e.g. `tau_kms`, `s`).
    pub name: String,
    /// Unit (e.g. `km/s`; empty when dimensionless).
    pub unit: String,
    pub mean: f64,
    pub sd: f64,
    /// Quantiles 2.5%, 16%, 50%, 84%, 97.5%.
    pub q025: f64,
    pub q160: f64,
    pub q500: f64,
    pub q840: f64,
    pub q975: f64,
    /// Rank-normalised split R-hat.
    pub rhat: f64,
    pub ess_bulk: f64,
    pub ess_tail: f64,
}

/// The global fit's posterior summaries, ready to write as `posterior.fits` with
/// [`write_posterior`]. Per-spaxel vectors have `nx * ny` entries, index `y * nx + x`;
/// NaN where the spaxel is not a node (or not connected). Velocities in km/s relative to
/// the reference spaxel.
#[derive(Debug, Clone)]
pub struct PosteriorImages<'a> {
    pub meta: &'a CubeMeta,
    pub nx: usize,
    pub ny: usize,
    /// Posterior mean velocity, km/s.
    pub vel_mean: Vec<f64>,
    /// Posterior standard deviation, km/s (`VEL_IVAR = 1 / VEL_SD^2` is written too).
    pub vel_sd: Vec<f64>,
    /// Posterior quantiles 2.5%, 16%, 50%, 84%, 97.5%, km/s.
    pub vel_q025: Vec<f64>,
    pub vel_q160: Vec<f64>,
    pub vel_q500: Vec<f64>,
    pub vel_q840: Vec<f64>,
    pub vel_q975: Vec<f64>,
    /// Rank-normalised split R-hat (NaN for the Laplace method, or the reference).
    pub rhat: Vec<f64>,
    /// Bulk and tail effective sample sizes (NaN for the Laplace method, or the reference).
    pub ess_bulk: Vec<f64>,
    pub ess_tail: Vec<f64>,
    /// `STELLAR_VEL_MASK` bits; 0 = good; non-zero where `vel_mean` is NaN.
    pub vel_mask: Vec<i32>,
    /// The reference spaxel `(x, y)` (gauge v_ref = 0).
    pub ref_xy: (usize, usize),
    /// c·z of the reference spaxel, km/s (`REFCZ`), when known.
    pub ref_cz_kms: Option<f64>,
    /// Model name (`MODEL` card), e.g. `robust`.
    pub model: String,
    /// `nuts` or `laplace` (`METHOD` card).
    pub method: String,
    /// Hyperparameter summaries (`HYPER` table; may be empty).
    pub hyper: Vec<HyperSummary>,
    /// The run's full configuration as JSON (`VMCONFIG`).
    pub config_json: String,
    pub extra_primary: Vec<Card>,
}

/// Posterior draws, ready to write as `draws.fits` with [`write_draws`].
#[derive(Debug, Clone)]
pub struct Draws<'a> {
    pub meta: &'a CubeMeta,
    pub n_chains: usize,
    /// Draws per chain (after tuning and thinning).
    pub n_draws: usize,
    /// `(x, y)` of each node (spaxel), zero-based; node `k` is column `k` of `DRAWS`.
    pub node_xy: Vec<(usize, usize)>,
    /// Velocity draws, km/s, `[chain][draw][node]` row-major (node fastest):
    /// `n_chains * n_draws * node_xy.len()` values. Written as float32.
    pub vel_kms: Vec<f64>,
    /// Hyperparameter names and units (may be empty).
    pub hyper_names: Vec<String>,
    pub hyper_units: Vec<String>,
    /// Hyperparameter draws `[chain][draw][parameter]` row-major (float64).
    pub hyper: Vec<f64>,
    /// Sampler statistics per draw, each `n_chains * n_draws` values `[chain][draw]`
    /// (e.g. `("diverging", ..)`, `("tree_depth", ..)`, `("energy", ..)`, `("lp", ..)`).
    pub sample_stats: Vec<(String, Vec<f64>)>,
    /// Thinning applied: every `thin`-th draw was kept.
    pub thin: usize,
    /// The reference spaxel `(x, y)`.
    pub ref_xy: (usize, usize),
    /// c·z of the reference spaxel, km/s (`REFCZ`), when known.
    pub ref_cz_kms: Option<f64>,
    pub model: String,
    pub config_json: String,
    pub extra_primary: Vec<Card>,
}

/// The spatial WCS cards of `meta`, for a 2-D image (`WCSAXES = 2`).
pub fn spatial_wcs_cards(meta: &CubeMeta) -> Vec<Card> {
    let mut out = Vec::new();
    for (k, v) in &meta.spatial_wcs {
        // Keep only axis-1/2 keys; a cube's WCSAXES = 3 becomes 2.
        if k == "WCSAXES" {
            out.push(Card::int("WCSAXES", 2, "number of WCS axes"));
        } else if !k.contains('3') {
            out.push(Card::new(k.clone(), v.clone(), ""));
        }
    }
    out
}

/// Re-serialise `json` compactly with every non-ASCII character escaped (`\uXXXX`), so it
/// fits a FITS card; an invalid document is a configuration error.
pub fn ascii_json(json: &str) -> Result<String> {
    if json.trim().is_empty() {
        return Ok("{}".to_string());
    }
    let v: serde_json::Value = serde_json::from_str(json)
        .map_err(|e| Error::config(format!("the run configuration is not valid JSON: {e}")))?;
    let s = serde_json::to_string(&v).map_err(|e| Error::config(e.to_string()))?;
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        if ch.is_ascii() {
            out.push(ch);
        } else {
            let mut buf = [0u16; 2];
            for u in ch.encode_utf16(&mut buf) {
                out.push_str(&format!("\\u{:04x}", u));
            }
        }
    }
    Ok(out)
}

fn ascii_lossy(s: &str) -> String {
    s.chars()
        .map(|c| if (' '..='~').contains(&c) { c } else { '?' })
        .collect()
}

fn primary_cards(
    meta: &CubeMeta,
    product: &str,
    ref_xy: (usize, usize),
    ref_cz_kms: Option<f64>,
    config_json: &str,
) -> Result<Vec<Card>> {
    let mut c = vec![
        Card::str("VELMAPV", env!("CARGO_PKG_VERSION"), "velmap version"),
        Card::str("VMPROD", product, "velmap product"),
    ];
    if let Some(o) = &meta.object {
        c.push(Card::str(
            "OBJECT",
            ascii_lossy(o),
            "object (MaNGA PLATEIFU)",
        ));
    }
    if let Some(ra) = meta.ra_deg {
        c.push(Card::float("OBJRA", ra, "target right ascension [deg]"));
    }
    if let Some(dec) = meta.dec_deg {
        c.push(Card::float("OBJDEC", dec, "target declination [deg]"));
    }
    if !meta.path.is_empty() {
        c.push(Card::str("INFILE", ascii_lossy(&meta.path), "input cube"));
    }
    if let Some(z) = meta.redshift {
        c.push(Card::float("INZ", z, "redshift given by the input file"));
    }
    c.push(Card::int(
        "REFX",
        ref_xy.0 as i64,
        "reference spaxel x (0-based, NAXIS1)",
    ));
    c.push(Card::int(
        "REFY",
        ref_xy.1 as i64,
        "reference spaxel y (0-based, NAXIS2)",
    ));
    c.push(Card::str(
        "VELREF",
        "REFERENCE",
        "velocities relative to the reference spaxel",
    ));
    if let Some(cz) = ref_cz_kms {
        c.push(Card::float(
            "REFCZ",
            cz,
            "c z of the reference spaxel [km/s]",
        ));
        c.push(Card::comment(
            "c z of a spaxel = REFCZ + V + REFCZ * V / c (V = STELLAR_VEL)",
        ));
    }
    c.push(Card::str(
        "VMCONFIG",
        ascii_json(config_json)?,
        "run configuration (JSON)",
    ));
    // The input's primary header (the DRP's), less what velmap wrote above.
    if !meta.primary_header.is_empty() {
        c.push(Card::comment("primary header of the input cube follows"));
    }
    for (key, value, comment) in &meta.primary_header {
        if !c.iter().any(|k| &k.key == key) && key != "COMMENT" && key != "HISTORY" {
            let value = match value {
                crate::cube::HeaderValue::Str(v) => crate::cube::HeaderValue::Str(ascii_lossy(v)),
                v => v.clone(),
            };
            c.push(Card::new(key.clone(), value, ascii_lossy(comment)));
        }
    }
    Ok(c)
}

fn check_len(what: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return Err(Error::data(format!(
            "{what} has {got} values but the map has {want} spaxels"
        )));
    }
    Ok(())
}

/// `mask` with [`DONOTUSE`] added wherever another bit is set; error where a value is
/// missing (NaN) but the mask says good.
fn finalise_mask(name: &str, mask: &[i32], vel: &[f64], nx: usize) -> Result<Vec<i32>> {
    mask.iter()
        .zip(vel)
        .enumerate()
        .map(|(i, (&m, &v))| {
            if m == 0 && !v.is_finite() {
                return Err(Error::data(format!(
                    "spaxel ({}, {}) has no value but {name} says it is good",
                    i % nx,
                    i / nx
                )));
            }
            Ok(if m & !DONOTUSE != 0 { m | DONOTUSE } else { m })
        })
        .collect()
}

fn image_cards(unit: &str, class2: &str, wcs: &[Card]) -> Vec<Card> {
    let mut c = vec![
        Card::str("BUNIT", unit, "unit"),
        Card::str("HDUCLASS", "SDSS", "SDSS format class"),
        Card::str("HDUCLAS1", "IMAGE", ""),
        Card::str("HDUCLAS2", class2, ""),
    ];
    c.extend(wcs.iter().cloned());
    c
}

/// A single (non-triplet) map image.
fn single(
    name: &str,
    unit: &str,
    shape: &[usize],
    data: ImageData,
    wcs: &[Card],
    desc: &str,
) -> Hdu {
    let mut cards = image_cards(unit, "DATA", wcs);
    cards.insert(0, Card::comment(desc));
    Hdu::Image(ImageHdu {
        name: name.into(),
        shape: shape.to_vec(),
        data,
        cards,
    })
}

/// A multi-channel map `[channel, y, x]` with the DAP's channel cards `Cnn` (name) and
/// `Unn` (unit).
fn channels(
    name: &str,
    chans: &[(&str, &str)],
    nx: usize,
    ny: usize,
    data: &[&Vec<f64>],
    wcs: &[Card],
    desc: &str,
) -> Hdu {
    let mut cards = image_cards("", "DATA", wcs);
    cards.insert(0, Card::comment(desc));
    for (k, (c, u)) in chans.iter().enumerate() {
        cards.push(Card::str(format!("C{:02}", k + 1), *c, "channel name"));
        cards.push(Card::str(format!("U{:02}", k + 1), *u, "channel unit"));
    }
    Hdu::Image(ImageHdu {
        name: name.into(),
        shape: vec![chans.len(), ny, nx],
        data: ImageData::F64(data.iter().flat_map(|v| v.iter().copied()).collect()),
        cards,
    })
}

/// Sky-right offsets (east, north) of every spaxel from `centre`, arcsec, `[y * nx + x]`
/// (the tangent-plane offsets of the WCS's linear part: exact to ~1e-8 over an IFU's 30″).
pub fn sky_offsets(
    meta: &CubeMeta,
    nx: usize,
    ny: usize,
    centre: (usize, usize),
) -> Option<(Vec<f64>, Vec<f64>)> {
    let m = crate::output::sky::wcs_matrix_deg(&meta.spatial_wcs)?;
    let (mut e, mut n) = (Vec::with_capacity(nx * ny), Vec::with_capacity(nx * ny));
    for y in 0..ny {
        for x in 0..nx {
            let (dx, dy) = (x as f64 - centre.0 as f64, y as f64 - centre.1 as f64);
            e.push(3600.0 * (m[0][0] * dx + m[0][1] * dy));
            n.push(3600.0 * (m[1][0] * dx + m[1][1] * dy));
        }
    }
    Some((e, n))
}

/// In-disc radius (the offsets' unit) and azimuth (degrees in [0, 360), 0 along the major
/// axis at PA, 90 on the minor axis at PA − 90°: counter-clockwise on the sky with east to
/// the left) of sky offsets
/// `(east, north)` in the disc `g`: with the major-axis unit vector (sin PA, cos PA),
/// u = e sin PA + n cos PA along it, w = −e cos PA + n sin PA across it, and
/// R = √(u² + (w / cos i)²), θ = atan2(w / cos i, u).
pub fn elliptical(east: &[f64], north: &[f64], g: DiscGeometry) -> (Vec<f64>, Vec<f64>) {
    let (s, c) = g.pa_deg.to_radians().sin_cos();
    let cosi = g.inclination_deg.to_radians().cos().max(1e-6);
    east.iter()
        .zip(north)
        .map(|(&e, &n)| {
            let u = e * s + n * c;
            let w = (-e * c + n * s) / cosi;
            (u.hypot(w), w.atan2(u).to_degrees().rem_euclid(360.0))
        })
        .unzip()
}

/// The values of a DAP triplet: data, inverse variance, finalised mask.
struct Triplet<'a> {
    /// HDU names of the data, inverse variance and mask (`X`, `X_IVAR`, `X_MASK`).
    names: [&'a str; 3],
    unit: &'a str,
    desc: &'a str,
    vals: &'a [f64],
    ivar: &'a [f64],
    mask: Vec<i32>,
}

/// The DAP triplet HDUs.
fn triplet(t: Triplet, shape: &[usize], wcs: &[Card]) -> Vec<Hdu> {
    let Triplet {
        names: [name, ivn, mkn],
        unit,
        desc,
        vals,
        ivar,
        mask,
    } = t;
    let (ivn, mkn) = (ivn.to_string(), mkn.to_string());
    let mut vc = image_cards(unit, "DATA", wcs);
    vc.insert(0, Card::comment(desc));
    vc.push(Card::str("ERRDATA", ivn.clone(), "inverse variance HDU"));
    vc.push(Card::str("QUALDATA", mkn.clone(), "mask HDU"));
    let mut ic = image_cards(&format!("({unit})^{{-2}}"), "ERROR", wcs);
    ic.push(Card::str("HDUCLAS3", "INVMSE", "inverse variance"));
    ic.push(Card::str("SCIDATA", name, "data HDU"));
    ic.push(Card::str("QUALDATA", mkn.clone(), "mask HDU"));
    let mut mc = image_cards("", "QUALITY", wcs);
    mc.push(Card::str("HDUCLAS3", "FLAG32BIT", "bit mask, 0 = good"));
    mc.push(Card::str("MASKNAME", MASKNAME, "bit numbers as the DAP's"));
    mc.push(Card::str("SCIDATA", name, "data HDU"));
    mc.push(Card::str("ERRDATA", ivn.clone(), "inverse variance HDU"));
    for b in VEL_MASK_BITS {
        mc.push(Card::str(format!("BIT{}", b.bit), b.name, b.description));
    }
    vec![
        Hdu::Image(ImageHdu {
            name: name.into(),
            shape: shape.to_vec(),
            data: ImageData::F64(vals.to_vec()),
            cards: vc,
        }),
        Hdu::Image(ImageHdu {
            name: ivn,
            shape: shape.to_vec(),
            data: ImageData::F64(ivar.to_vec()),
            cards: ic,
        }),
        Hdu::Image(ImageHdu {
            name: mkn,
            shape: shape.to_vec(),
            data: ImageData::I32(mask),
            cards: mc,
        }),
    ]
}

/// Write `maps.fits`: `STELLAR_VEL`, `STELLAR_VEL_IVAR`, `STELLAR_VEL_MASK`, `SPX_SNR`,
/// `BINID`, `SPX_SKYCOO` and `SPX_ELLCOO` (with a celestial WCS), `NBINS_PASS`, `CMIN`, `PATCH`,
/// `VEL_CRLB`, `STELLAR_SIGMA2_REL`, `STELLAR_SIGMA2_REL_IVAR`, `STELLAR_SIGMA2_REL_MASK`
/// (see the module docs for the layout and [`LocalMapImages`] for each quantity).
pub fn write_local_maps(path: &Path, m: &LocalMapImages) -> Result<()> {
    let n = m.nx * m.ny;
    if n == 0 {
        return Err(Error::data("the map has no spaxel"));
    }
    check_len("STELLAR_VEL", m.vel_kms.len(), n)?;
    check_len("STELLAR_VEL_IVAR", m.vel_ivar.len(), n)?;
    check_len("STELLAR_VEL_MASK", m.vel_mask.len(), n)?;
    check_len("SPX_SNR", m.snr.len(), n)?;
    check_len("BINID", m.binid.len(), n)?;
    check_len("NBINS_PASS", m.nbins_pass.len(), n)?;
    check_len("CMIN", m.cmin.len(), n)?;
    check_len("PATCH", m.patch.len(), n)?;
    check_len("VEL_CRLB", m.crlb_kms.len(), n)?;
    check_len("STELLAR_SIGMA2_REL", m.sigma2_rel_kms2.len(), n)?;
    check_len("STELLAR_SIGMA2_REL_IVAR", m.sigma2_rel_ivar.len(), n)?;
    check_len("STELLAR_SIGMA2_REL_MASK", m.sigma2_rel_mask.len(), n)?;
    if m.ref_xy.0 >= m.nx || m.ref_xy.1 >= m.ny {
        return Err(Error::data(format!(
            "reference spaxel {:?} is outside the {}x{} map",
            m.ref_xy, m.nx, m.ny
        )));
    }
    let shape = [m.ny, m.nx];
    let wcs = spatial_wcs_cards(m.meta);
    let mask = finalise_mask("STELLAR_VEL_MASK", &m.vel_mask, &m.vel_kms, m.nx)?;
    let s2_mask = finalise_mask(
        "STELLAR_SIGMA2_REL_MASK",
        &m.sigma2_rel_mask,
        &m.sigma2_rel_kms2,
        m.nx,
    )?;
    let mut primary = primary_cards(m.meta, "MAPS", m.ref_xy, m.ref_cz_kms, &m.config_json)?;
    primary.extend(m.extra_primary.iter().cloned());
    let mut hdus = triplet(
        Triplet {
            names: ["STELLAR_VEL", "STELLAR_VEL_IVAR", "STELLAR_VEL_MASK"],
            unit: "km/s",
            desc: "line-of-sight velocity relative to the reference spaxel",
            vals: &m.vel_kms,
            ivar: &m.vel_ivar,
            mask,
        },
        &shape,
        &wcs,
    );
    hdus.push(single(
        "SPX_SNR",
        "",
        &shape,
        ImageData::F64(m.snr.clone()),
        &wcs,
        "DER_SNR of the spectrum, per pixel",
    ));
    hdus.push(single(
        "BINID",
        "",
        &shape,
        ImageData::I32(m.binid.clone()),
        &wcs,
        "bin index (one bin per used spaxel); -1 = not used",
    ));
    if let Some(sky) = sky_offsets(m.meta, m.nx, m.ny, m.ref_xy) {
        hdus.push(channels(
            "SPX_SKYCOO",
            &[("On-sky X", "arcsec"), ("On-sky Y", "arcsec")],
            m.nx,
            m.ny,
            &[&sky.0, &sky.1],
            &wcs,
            "sky-right offsets from the reference spaxel: +x toward +RA (east), +y toward +DEC",
        ));
        if let Some(g) = m.disc {
            let (r, theta) = elliptical(&sky.0, &sky.1, g);
            hdus.push(channels(
                "SPX_ELLCOO",
                &[
                    ("Elliptical radius", "arcsec"),
                    ("Elliptical azimuth", "deg"),
                ],
                m.nx,
                m.ny,
                &[&r, &theta],
                &wcs,
                "in-disc radius and azimuth about the reference spaxel (PA, inclination in header)",
            ));
            if let Some(Hdu::Image(h)) = hdus.last_mut() {
                h.cards
                    .push(Card::float("ELLPA", g.pa_deg, "major-axis PA, deg E of N"));
                h.cards.push(Card::float(
                    "ELLINC",
                    g.inclination_deg,
                    "inclination, deg (cos i = b/a)",
                ));
            }
        }
    }
    hdus.push(single(
        "NBINS_PASS",
        "",
        &shape,
        ImageData::I32(m.nbins_pass.clone()),
        &wcs,
        "bins (of 4) passing the criterion; -1 = no pair",
    ));
    hdus.push(single(
        "CMIN",
        "",
        &shape,
        ImageData::F64(m.cmin.clone()),
        &wcs,
        "smallest criterion scale c with >= 2 bins passing",
    ));
    hdus.push(single(
        "PATCH",
        "",
        &shape,
        ImageData::I32(m.patch.clone()),
        &wcs,
        "anchor index (0-based) of the spaxel's patch; -1 = none",
    ));
    hdus.push(single(
        "VEL_CRLB",
        "km/s",
        &shape,
        ImageData::F64(m.crlb_kms.clone()),
        &wcs,
        "Cramer-Rao bound of the spaxel's own velocity",
    ));
    hdus.extend(triplet(
        Triplet {
            names: [
                "STELLAR_SIGMA2_REL",
                "STELLAR_SIGMA2_REL_IVAR",
                "STELLAR_SIGMA2_REL_MASK",
            ],
            unit: "km2/s2",
            desc: "LOSVD sigma^2 minus the reference spaxel's, from correlation peak widths",
            vals: &m.sigma2_rel_kms2,
            ivar: &m.sigma2_rel_ivar,
            mask: s2_mask,
        },
        &shape,
        &wcs,
    ));
    write_fits(path, &primary, &hdus)
}

/// Write `posterior.fits`: `STELLAR_VEL` (the mean, with `STELLAR_VEL_IVAR`, `STELLAR_VEL_MASK`
/// as its DAP triplet), `STELLAR_VEL_SD`, `STELLAR_VEL_Q025` .. `_Q975`, `RHAT`,
/// `ESS_BULK`, `ESS_TAIL`, and the `HYPER` table of hyperparameter summaries.
pub fn write_posterior(path: &Path, p: &PosteriorImages) -> Result<()> {
    let n = p.nx * p.ny;
    if n == 0 {
        return Err(Error::data("the map has no spaxel"));
    }
    let fields: [(&str, &Vec<f64>); 10] = [
        ("STELLAR_VEL", &p.vel_mean),
        ("STELLAR_VEL_SD", &p.vel_sd),
        ("STELLAR_VEL_Q025", &p.vel_q025),
        ("STELLAR_VEL_Q160", &p.vel_q160),
        ("STELLAR_VEL_Q500", &p.vel_q500),
        ("STELLAR_VEL_Q840", &p.vel_q840),
        ("STELLAR_VEL_Q975", &p.vel_q975),
        ("RHAT", &p.rhat),
        ("ESS_BULK", &p.ess_bulk),
        ("ESS_TAIL", &p.ess_tail),
    ];
    for (name, v) in &fields {
        check_len(name, v.len(), n)?;
    }
    check_len("STELLAR_VEL_MASK", p.vel_mask.len(), n)?;
    if p.ref_xy.0 >= p.nx || p.ref_xy.1 >= p.ny {
        return Err(Error::data(format!(
            "reference spaxel {:?} is outside the {}x{} map",
            p.ref_xy, p.nx, p.ny
        )));
    }
    let shape = [p.ny, p.nx];
    let wcs = spatial_wcs_cards(p.meta);
    let mask = finalise_mask("STELLAR_VEL_MASK", &p.vel_mask, &p.vel_mean, p.nx)?;
    let mut primary = primary_cards(p.meta, "POSTERIOR", p.ref_xy, p.ref_cz_kms, &p.config_json)?;
    primary.push(Card::str("MODEL", ascii_lossy(&p.model), "global model"));
    primary.push(Card::str(
        "METHOD",
        ascii_lossy(&p.method),
        "nuts or laplace",
    ));
    primary.extend(p.extra_primary.iter().cloned());
    let ivar: Vec<f64> = p
        .vel_sd
        .iter()
        .map(|&s| {
            if s.is_finite() && s > 0.0 {
                1.0 / (s * s)
            } else {
                0.0
            }
        })
        .collect();
    let mut hdus = triplet(
        Triplet {
            names: ["STELLAR_VEL", "STELLAR_VEL_IVAR", "STELLAR_VEL_MASK"],
            unit: "km/s",
            desc: "posterior mean velocity rel. to the reference spaxel",
            vals: &p.vel_mean,
            ivar: &ivar,
            mask,
        },
        &shape,
        &wcs,
    );
    let descs = [
        ("STELLAR_VEL_SD", "km/s", "posterior standard deviation"),
        ("STELLAR_VEL_Q025", "km/s", "posterior 2.5% quantile"),
        ("STELLAR_VEL_Q160", "km/s", "posterior 16% quantile"),
        ("STELLAR_VEL_Q500", "km/s", "posterior median"),
        ("STELLAR_VEL_Q840", "km/s", "posterior 84% quantile"),
        ("STELLAR_VEL_Q975", "km/s", "posterior 97.5% quantile"),
        ("RHAT", "", "rank-normalised split R-hat"),
        ("ESS_BULK", "", "bulk effective sample size"),
        (
            "ESS_TAIL",
            "",
            "tail ESS: min over the 5% and 95% quantiles",
        ),
    ];
    for ((name, v), (_, unit, desc)) in fields.iter().skip(1).zip(descs) {
        hdus.push(single(
            name,
            unit,
            &shape,
            ImageData::F64((*v).clone()),
            &wcs,
            desc,
        ));
    }
    let col = |f: fn(&HyperSummary) -> f64| ColumnData::F64(p.hyper.iter().map(f).collect());
    let table = TableHdu {
        name: "HYPER".into(),
        columns: vec![
            TableColumn::new(
                "NAME",
                None,
                ColumnData::Str(p.hyper.iter().map(|h| ascii_lossy(&h.name)).collect()),
            ),
            TableColumn::new(
                "UNIT",
                None,
                ColumnData::Str(p.hyper.iter().map(|h| ascii_lossy(&h.unit)).collect()),
            ),
            TableColumn::new("MEAN", None, col(|h| h.mean)),
            TableColumn::new("SD", None, col(|h| h.sd)),
            TableColumn::new("Q025", None, col(|h| h.q025)),
            TableColumn::new("Q160", None, col(|h| h.q160)),
            TableColumn::new("Q500", None, col(|h| h.q500)),
            TableColumn::new("Q840", None, col(|h| h.q840)),
            TableColumn::new("Q975", None, col(|h| h.q975)),
            TableColumn::new("RHAT", None, col(|h| h.rhat)),
            TableColumn::new("ESS_BULK", None, col(|h| h.ess_bulk)),
            TableColumn::new("ESS_TAIL", None, col(|h| h.ess_tail)),
        ],
        cards: vec![Card::comment(
            "posterior summaries of the model's hyperparameters; units in UNIT",
        )],
    };
    hdus.push(Hdu::Table(table));
    write_fits(path, &primary, &hdus)
}

/// Write `draws.fits`: image `DRAWS` (float32, shape `[chains, draws, nodes]` in numpy
/// order, km/s), table `NODES` (`NODE`, `X`, `Y`), and when present image `HYPER_DRAWS`
/// (float64, `[chains, draws, n_hyper]`) with table `HYPER_NAMES` (`INDEX`, `NAME`,
/// `UNIT`), and table `SAMPLE_STATS` (`CHAIN`, `DRAW`, one column per statistic).
pub fn write_draws(path: &Path, d: &Draws) -> Result<()> {
    let nn = d.node_xy.len();
    let nd = d.n_chains * d.n_draws;
    if nd == 0 || nn == 0 {
        return Err(Error::data("there are no draws to write"));
    }
    if d.vel_kms.len() != nd * nn {
        return Err(Error::data(format!(
            "velocity draws have {} values, not chains x draws x nodes = {} x {} x {nn}",
            d.vel_kms.len(),
            d.n_chains,
            d.n_draws
        )));
    }
    let nh = d.hyper_names.len();
    if d.hyper_units.len() != nh || d.hyper.len() != nd * nh {
        return Err(Error::data(format!(
            "hyperparameter draws have {} values for {nh} names and {} units; expected {}",
            d.hyper.len(),
            d.hyper_units.len(),
            nd * nh
        )));
    }
    for (name, v) in &d.sample_stats {
        if v.len() != nd {
            return Err(Error::data(format!(
                "sample statistic '{name}' has {} values, not {nd}",
                v.len()
            )));
        }
    }
    let mut primary = primary_cards(d.meta, "DRAWS", d.ref_xy, d.ref_cz_kms, &d.config_json)?;
    primary.push(Card::str("MODEL", ascii_lossy(&d.model), "global model"));
    primary.push(Card::int("NCHAINS", d.n_chains as i64, "chains"));
    primary.push(Card::int(
        "NDRAWS",
        d.n_draws as i64,
        "draws per chain (after thinning)",
    ));
    primary.push(Card::int("NNODES", nn as i64, "nodes (spaxels) in DRAWS"));
    primary.push(Card::int("THIN", d.thin as i64, "every THIN-th draw kept"));
    primary.extend(d.extra_primary.iter().cloned());
    let mut hdus = vec![Hdu::Image(ImageHdu {
        name: "DRAWS".into(),
        shape: vec![d.n_chains, d.n_draws, nn],
        data: ImageData::F32(d.vel_kms.iter().map(|&v| v as f32).collect()),
        cards: vec![
            Card::comment("velocity draws rel. to the reference spaxel; numpy [chain, draw, node]"),
            Card::str("BUNIT", "km/s", "unit"),
            Card::str("HDUCLAS1", "IMAGE", ""),
            Card::str("NODEDATA", "NODES", "node index -> spaxel (x, y)"),
        ],
    })];
    hdus.push(Hdu::Table(TableHdu {
        name: "NODES".into(),
        columns: vec![
            TableColumn::new("NODE", None, ColumnData::I64((0..nn as i64).collect())),
            TableColumn::new(
                "X",
                Some("spaxel"),
                ColumnData::I64(d.node_xy.iter().map(|p| p.0 as i64).collect()),
            ),
            TableColumn::new(
                "Y",
                Some("spaxel"),
                ColumnData::I64(d.node_xy.iter().map(|p| p.1 as i64).collect()),
            ),
        ],
        cards: vec![Card::comment(
            "node k is DRAWS[:, :, k]; (X, Y) zero-based, numpy map[Y, X]",
        )],
    }));
    if nh > 0 {
        hdus.push(Hdu::Image(ImageHdu {
            name: "HYPER_DRAWS".into(),
            shape: vec![d.n_chains, d.n_draws, nh],
            data: ImageData::F64(d.hyper.clone()),
            cards: vec![
                Card::comment("hyperparameter draws; numpy [chain, draw, parameter]"),
                Card::str("HDUCLAS1", "IMAGE", ""),
                Card::str("NAMEDATA", "HYPER_NAMES", "parameter index -> name, unit"),
            ],
        }));
        hdus.push(Hdu::Table(TableHdu {
            name: "HYPER_NAMES".into(),
            columns: vec![
                TableColumn::new("INDEX", None, ColumnData::I64((0..nh as i64).collect())),
                TableColumn::new(
                    "NAME",
                    None,
                    ColumnData::Str(d.hyper_names.iter().map(|s| ascii_lossy(s)).collect()),
                ),
                TableColumn::new(
                    "UNIT",
                    None,
                    ColumnData::Str(d.hyper_units.iter().map(|s| ascii_lossy(s)).collect()),
                ),
            ],
            cards: vec![],
        }));
    }
    if !d.sample_stats.is_empty() {
        let mut cols = vec![
            TableColumn::new(
                "CHAIN",
                None,
                ColumnData::I64((0..nd).map(|i| (i / d.n_draws) as i64).collect()),
            ),
            TableColumn::new(
                "DRAW",
                None,
                ColumnData::I64((0..nd).map(|i| (i % d.n_draws) as i64).collect()),
            ),
        ];
        for (name, v) in &d.sample_stats {
            cols.push(TableColumn::new(
                ascii_lossy(name),
                None,
                ColumnData::F64(v.clone()),
            ));
        }
        hdus.push(Hdu::Table(TableHdu {
            name: "SAMPLE_STATS".into(),
            columns: cols,
            cards: vec![Card::comment(
                "one row per draw, chain-major: row = chain * NDRAWS + draw",
            )],
        }));
    }
    write_fits(path, &primary, &hdus)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table that names the bits in the `BITn` cards and the docs says what the
    /// constants that set them say (bit 18 was once listed as 6).
    #[test]
    fn the_bit_table_matches_the_constants() {
        let constants = [
            ("NOCOV", NOCOV),
            ("NOVALUE", NOVALUE),
            ("FITFAILED", FITFAILED),
            ("NEARBOUND", NEARBOUND),
            ("DISCONNECTED", DISCONNECTED),
            ("UNCONVERGED", UNCONVERGED),
            ("MULTIMODAL", MULTIMODAL),
            ("DONOTUSE", DONOTUSE),
        ];
        assert_eq!(VEL_MASK_BITS.len(), constants.len());
        for (name, value) in constants {
            let b = VEL_MASK_BITS
                .iter()
                .find(|b| b.name == name)
                .unwrap_or_else(|| panic!("{name} is not in VEL_MASK_BITS"));
            assert_eq!(1i32 << b.bit, value, "{name}");
        }
    }
}
