//! Reading the two maps files. Every FITS access of [`crate::compare`] is in this file and
//! goes through the project's own reader (`FitsReader`, `Hdu`), so that moving the reader
//! is a change of the one `use` line below.

use super::{DapMaps, Grid, VelmapMaps, Wcs};
use crate::error::{Error, Result};
use crate::fits::{FitsReader, Hdu};
use std::collections::BTreeMap;
use std::path::Path;

/// One image HDU read whole: its header and its values as f64 (BSCALE/BZERO applied,
/// integer BLANK as NaN), in FITS order (NAXIS1 fastest).
pub struct Image {
    pub hdu: Hdu,
    pub data: Vec<f64>,
}

/// Read the primary header and the image HDUs named `wanted` (EXTNAME, upper case) of
/// `path`; the others are skipped. A name that appears twice keeps its first HDU.
pub fn read_images(path: &Path, wanted: &[&str]) -> Result<(Hdu, BTreeMap<String, Image>)> {
    let mut r = FitsReader::open(path)?;
    let primary = r
        .next_hdu()?
        .ok_or_else(|| Error::input(path, "is empty: it has no FITS HDU"))?;
    let mut out = BTreeMap::new();
    while let Some(hdu) = r.next_hdu()? {
        let Some(name) = hdu.extname.clone() else {
            continue;
        };
        if !wanted.contains(&name.as_str()) || out.contains_key(&name) || !hdu.is_image() {
            continue;
        }
        let n = usize::try_from(hdu.n_elements())
            .map_err(|_| Error::input(path, format!("{} is too large", hdu.label())))?;
        let mut data = vec![0.0; n];
        r.read_f64(&hdu, &mut data)?;
        out.insert(name, Image { hdu, data });
    }
    Ok((primary, out))
}

/// The spatial WCS of a map header (CRPIX, CRVAL, and CD or PC×CDELT), when it has one.
fn wcs_of(h: &Hdu) -> Option<Wcs> {
    let crpix = [h.get_f64("CRPIX1")?, h.get_f64("CRPIX2")?];
    let crval = [h.get_f64("CRVAL1")?, h.get_f64("CRVAL2")?];
    let cd = if h.get("CD1_1").is_some() || h.get("CD2_2").is_some() {
        let g = |k: &str| h.get_f64(k).unwrap_or(0.0);
        [[g("CD1_1"), g("CD1_2")], [g("CD2_1"), g("CD2_2")]]
    } else {
        let d = [h.get_f64("CDELT1")?, h.get_f64("CDELT2")?];
        let pc = |i: usize, j: usize| {
            h.get_f64(&format!("PC{i}_{j}"))
                .unwrap_or(if i == j { 1.0 } else { 0.0 })
        };
        [
            [d[0] * pc(1, 1), d[0] * pc(1, 2)],
            [d[1] * pc(2, 1), d[1] * pc(2, 2)],
        ]
    };
    let ctype = [
        h.get_str("CTYPE1").unwrap_or("").trim().to_string(),
        h.get_str("CTYPE2").unwrap_or("").trim().to_string(),
    ];
    Some(Wcs {
        crpix,
        crval,
        cd,
        ctype,
    })
}

fn take(path: &Path, imgs: &mut BTreeMap<String, Image>, name: &str) -> Result<Image> {
    imgs.remove(name)
        .ok_or_else(|| Error::input(path, format!("has no {name} image extension")))
}

/// A 2-D map `nx × ny`, checked against the grid of the first one.
fn plane(path: &Path, img: &Image, grid: (usize, usize)) -> Result<Vec<f64>> {
    if img.hdu.naxes.len() != 2 || (img.hdu.naxes[0], img.hdu.naxes[1]) != grid {
        return Err(Error::input(
            path,
            format!(
                "{} has shape {} but STELLAR_VEL has {}×{}; the maps must share one grid",
                img.hdu.label(),
                img.hdu.shape_text(),
                grid.0,
                grid.1
            ),
        ));
    }
    Ok(img.data.clone())
}

fn grid_of(path: &Path, vel: &Image) -> Result<Grid> {
    if vel.hdu.naxes.len() != 2 {
        return Err(Error::input(
            path,
            format!(
                "{} should be a 2-D map but has shape {}",
                vel.hdu.label(),
                vel.hdu.shape_text()
            ),
        ));
    }
    Ok(Grid {
        nx: vel.hdu.naxes[0],
        ny: vel.hdu.naxes[1],
        wcs: wcs_of(&vel.hdu),
    })
}

/// Read velmap's `maps.fits` (or any velmap velocity product with the same HDUs).
pub fn read_velmap_maps(path: &Path) -> Result<VelmapMaps> {
    let (primary, mut imgs) = read_images(
        path,
        &[
            "STELLAR_VEL",
            "STELLAR_VEL_IVAR",
            "STELLAR_VEL_MASK",
            "SPX_SNR",
        ],
    )?;
    if primary.get_str("VELMAPV").is_none() {
        return Err(Error::input(
            path,
            "is not a velmap maps file (no VELMAPV card in its primary header); give the directory `velmap map` wrote",
        ));
    }
    let vel = take(path, &mut imgs, "STELLAR_VEL")?;
    let grid = grid_of(path, &vel)?;
    let g = (grid.nx, grid.ny);
    let ivar = plane(path, &take(path, &mut imgs, "STELLAR_VEL_IVAR")?, g)?;
    let mask = plane(path, &take(path, &mut imgs, "STELLAR_VEL_MASK")?, g)?;
    let snr = match imgs.remove("SPX_SNR") {
        Some(i) => plane(path, &i, g)?,
        None => vec![f64::NAN; g.0 * g.1],
    };
    let (Some(rx), Some(ry)) = (primary.get_i64("REFX"), primary.get_i64("REFY")) else {
        return Err(Error::input(
            path,
            "has no REFX/REFY cards in its primary header (the reference spaxel)",
        ));
    };
    if rx < 0 || ry < 0 || rx as usize >= g.0 || ry as usize >= g.1 {
        return Err(Error::input(
            path,
            format!(
                "its reference spaxel REFX, REFY = {rx}, {ry} is outside the {}×{} grid",
                g.0, g.1
            ),
        ));
    }
    Ok(VelmapMaps {
        path: path.to_path_buf(),
        grid,
        vel: vel.data,
        ivar,
        mask: mask.iter().map(|&m| mask_value(m)).collect(),
        snr,
        reference: (rx as usize, ry as usize),
        refcz_kms: primary.get_f64("REFCZ").filter(|v| v.is_finite()),
    })
}

/// A mask pixel as an integer; NaN (an integer BLANK) counts as every bit set.
fn mask_value(m: f64) -> i64 {
    if m.is_finite() {
        m as i64
    } else {
        -1
    }
}

/// The DAP's MANGA_DAPPIXMASK number of DONOTUSE.
pub const DAP_DONOTUSE_BIT: u32 = 30;

/// Read a MaNGA DAP MAPS file: `STELLAR_VEL` (relative to the redshift `cz_dap_kms`),
/// `STELLAR_VEL_IVAR`, `STELLAR_VEL_MASK`, `SPX_SNR` and the stellar channel of `BINID`.
/// `cz_override` (km/s) replaces the file's own redshift.
pub fn read_dap_maps(path: &Path, cz_override: Option<f64>) -> Result<DapMaps> {
    let (primary, mut imgs) = read_images(
        path,
        &[
            "STELLAR_VEL",
            "STELLAR_VEL_IVAR",
            "STELLAR_VEL_MASK",
            "SPX_SNR",
            "BINID",
        ],
    )?;
    let vel = take(path, &mut imgs, "STELLAR_VEL")?;
    let grid = grid_of(path, &vel)?;
    let g = (grid.nx, grid.ny);
    let n = g.0 * g.1;
    let ivar = plane(path, &take(path, &mut imgs, "STELLAR_VEL_IVAR")?, g)?;
    let mask_img = take(path, &mut imgs, "STELLAR_VEL_MASK")?;
    let mask = plane(path, &mask_img, g)?;
    // The DONOTUSE bit: by name from BITn cards when the header has them, else the DAP's
    // MANGA_DAPPIXMASK number; another MASKNAME is refused (its bits mean something else).
    let named = mask_img.hdu.cards.iter().find_map(|c| {
        let k = c.key.strip_prefix("BIT")?;
        let bit: u32 = k.parse().ok()?;
        (c.value
            .as_ref()?
            .as_str()?
            .trim()
            .eq_ignore_ascii_case("DONOTUSE")
            && bit < 63)
            .then_some(bit)
    });
    let maskname = mask_img
        .hdu
        .get_str("MASKNAME")
        .or_else(|| primary.get_str("MASKNAME"))
        .map(|s| s.trim().to_uppercase());
    let donotuse_bit = match (named, maskname.as_deref()) {
        (Some(b), _) => b,
        (None, None) | (None, Some("MANGA_DAPPIXMASK")) => DAP_DONOTUSE_BIT,
        (None, Some(other)) => {
            return Err(Error::input(
                path,
                format!("STELLAR_VEL_MASK has MASKNAME = '{other}', not the DAP's MANGA_DAPPIXMASK, and no BITn card naming DONOTUSE"),
            ))
        }
    };
    let snr = match imgs.remove("SPX_SNR") {
        Some(i) => plane(path, &i, g)?,
        None => vec![f64::NAN; n],
    };
    let (binid, binid_channel) = match imgs.remove("BINID") {
        None => (None, None),
        Some(img) => {
            let (data, ch) = stellar_binid(path, &img, g)?;
            (Some(data), ch)
        }
    };
    let (cz_kms, cz_source) = match cz_override {
        Some(cz) => (cz, "--dap-cz".to_string()),
        None => dap_redshift(path, &primary)?,
    };
    Ok(DapMaps {
        path: path.to_path_buf(),
        grid,
        vel: vel.data,
        ivar,
        mask: mask.iter().map(|&m| mask_value(m)).collect(),
        snr,
        binid,
        binid_channel,
        donotuse_bit,
        cz_kms,
        cz_source,
    })
}

/// The DAP's redshift as c z, km/s: `SCINPVEL` (the input guess velocity, c z, to which
/// `STELLAR_VEL` is relative), else a redshift `Z` or `NSA_Z` (times c).
fn dap_redshift(path: &Path, primary: &Hdu) -> Result<(f64, String)> {
    if let Some(v) = primary.get_f64("SCINPVEL").filter(|v| v.is_finite()) {
        return Ok((v, "SCINPVEL".into()));
    }
    for key in ["Z", "NSA_Z"] {
        if let Some(z) = primary.get_f64(key).filter(|z| z.is_finite() && *z > -1.0) {
            return Ok((z * crate::consts::C_KMS, key.into()));
        }
    }
    Err(Error::input(
        path,
        "has no SCINPVEL (nor Z or NSA_Z) card in its primary header, so the redshift its STELLAR_VEL is relative to is unknown; give it with --dap-cz",
    ))
}

/// The stellar channel of a DAP `BINID`: a 2-D image as it is, or of a 3-D one the channel
/// whose `Cn` card names the stellar continua (the DAP's second channel, 'Stellar
/// continua'), else the second channel.
fn stellar_binid(path: &Path, img: &Image, g: (usize, usize)) -> Result<(Vec<f64>, Option<usize>)> {
    let ax = &img.hdu.naxes;
    if ax.len() == 2 {
        return Ok((plane(path, img, g)?, None));
    }
    if ax.len() != 3 || (ax[0], ax[1]) != g || ax[2] == 0 {
        return Err(Error::input(
            path,
            format!(
                "{} has shape {}; expected {}×{} or {}×{}×channels",
                img.hdu.label(),
                img.hdu.shape_text(),
                g.0,
                g.1,
                g.0,
                g.1
            ),
        ));
    }
    let nch = ax[2];
    let named = (0..nch).find(|&k| {
        [format!("C{}", k + 1), format!("C{:02}", k + 1)]
            .iter()
            .filter_map(|key| img.hdu.get_str(key))
            .any(|v| v.to_lowercase().contains("stellar"))
    });
    let ch = named.unwrap_or(if nch > 1 { 1 } else { 0 });
    let n = g.0 * g.1;
    Ok((img.data[ch * n..(ch + 1) * n].to_vec(), Some(ch)))
}
