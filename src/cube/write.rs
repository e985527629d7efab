//! Writing a [`Cube`] in the MaNGA DRP LOGCUBE layout (see `docs/data-model.md`).
//!
//! | HDU | content |
//! |---|---|
//! | 0 PRIMARY | no data; identity keys PLATEIFU, OBJRA, OBJDEC, Z (when known), AIRORVAC |
//! | 1 FLUX | float32 (NAXIS1 = x, NAXIS2 = y, NAXIS3 = λ), BUNIT, spatial WCS, spectral WCS |
//! | 2 IVAR | float32, same shape, inverse variance, BUNIT = (flux unit)^-2 |
//! | 3 MASK | int32, same shape, DONOTUSE (bit 10) set where the pixel is not good |
//! | 4 WAVE | float64 (NAXIS1 = λ), Angstrom |
//! | 5 SPECRES | float64 (NAXIS1 = λ), R = λ / FWHM — only when the cube has it |
//! | last RCORREL | binary table, the spatial correlation of the noise in the DRP layout ([`super::correlation`]) — only when given one ([`write_logcube_with_correlation`]) |
//!
//! The file is byte-for-byte deterministic: no date, checksum or host is written, and a
//! gzip container (when the file name ends in `.gz`) has a zero time stamp. Reading the file
//! back with [`super::read`] gives the same grid, wavelengths, flux, ivar, good flags,
//! resolution and identity (the kind becomes [`CubeKind::MangaLogcube`]). Per-spaxel
//! redshifts (`meta.spaxel_redshift`) are not part of the layout and are not written.
//!
//! The file is written under a temporary name next to `path` and renamed into place only when
//! complete, so a failure leaves nothing behind.

use super::correlation::{CorrelationSource, CorrelationTable};
use super::{Cube, HeaderValue, WaveMedium};
use crate::consts::MANGA_DONOTUSE_BIT;
use crate::error::{Error, Result};
use crate::fits::{Bitpix, Card, FitsWriter, Value};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Relative tolerance on the pixel-to-pixel step (in ln λ for a log grid, in λ for a linear
/// one) within which the grid is described by a spectral WCS in the FLUX header. The WAVE
/// HDU always holds the exact wavelengths.
pub const GRID_TOLERANCE: f64 = 1e-6;

/// gzip level of `.gz` outputs (1 = fastest; a MaNGA-size cube compresses in about 2 s).
pub const GZIP_LEVEL: u32 = 1;

/// How the wavelength grid is sampled.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Sampling {
    /// Uniform in ln λ: `dlnl` = ln(λ_{i+1}/λ_i); velocity step c·dlnl km/s.
    Log { dlnl: f64 },
    /// Uniform in λ: `step_aa` Angstrom.
    Linear { step_aa: f64 },
    /// Neither.
    Irregular,
}

/// Classify a wavelength grid (at least two pixels; else `Irregular`) with
/// [`GRID_TOLERANCE`].
pub fn sampling(wave: &[f64]) -> Sampling {
    sampling_with_tolerance(wave, GRID_TOLERANCE)
}

/// Classify a wavelength grid, allowing each step to differ from the mean step by `tol`
/// relative (e.g. 1e-3 for wavelengths printed to a few decimals in a text file).
pub fn sampling_with_tolerance(wave: &[f64], tol: f64) -> Sampling {
    if wave.len() < 2 {
        return Sampling::Irregular;
    }
    let n = wave.len();
    let dl = (wave[n - 1] / wave[0]).ln() / (n - 1) as f64;
    if wave
        .windows(2)
        .all(|w| ((w[1] / w[0]).ln() - dl).abs() <= tol * dl.abs())
    {
        return Sampling::Log { dlnl: dl };
    }
    let d = (wave[n - 1] - wave[0]) / (n - 1) as f64;
    if wave
        .windows(2)
        .all(|w| ((w[1] - w[0]) - d).abs() <= tol * d.abs())
    {
        return Sampling::Linear { step_aa: d };
    }
    Sampling::Irregular
}

fn hv(v: &HeaderValue) -> Value {
    match v {
        HeaderValue::Float(f) => Value::Float(*f),
        HeaderValue::Int(i) => Value::Int(*i),
        HeaderValue::Str(s) => Value::Str(s.clone()),
    }
}

/// True when the file name ends in `.gz`.
fn wants_gzip(path: &Path) -> bool {
    path.file_name()
        .is_some_and(|n| n.to_string_lossy().ends_with(".gz"))
}

/// Write `cube` to `path` in the MaNGA LOGCUBE layout (gzip-compressed when the name ends
/// in `.gz`). See the module docs for the HDUs.
pub fn write_logcube(cube: &Cube, path: &Path) -> Result<()> {
    write_logcube_with_correlation(cube, None, path)
}

/// Write `cube` as [`write_logcube`] does, followed by `correl` as an `RCORREL` table when
/// given (a mock's noise correlation).
pub fn write_logcube_with_correlation(
    cube: &Cube,
    correl: Option<&CorrelationTable>,
    path: &Path,
) -> Result<()> {
    validate(cube).map_err(|m| Error::output(path, m))?;
    let fname = path
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "cube".into());
    let tmp: PathBuf = path.with_file_name(format!(".{fname}.partial-{}", std::process::id()));
    let res = (|| -> std::io::Result<()> {
        let f = std::fs::File::create(&tmp)?;
        let bw = std::io::BufWriter::with_capacity(1 << 20, f);
        if wants_gzip(path) {
            let gz = flate2::GzBuilder::new()
                .mtime(0)
                .write(bw, flate2::Compression::new(GZIP_LEVEL));
            let gz = write_logcube_to(cube, correl, gz)?;
            let mut bw = gz.finish()?;
            bw.flush()?;
        } else {
            let mut bw = write_logcube_to(cube, correl, bw)?;
            bw.flush()?;
        }
        Ok(())
    })();
    match res {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::output(path, e.to_string())
        }),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(Error::output(path, crate::fits::io_text(&e)))
        }
    }
}

fn validate(c: &Cube) -> std::result::Result<(), String> {
    let n = c.nspaxels() * c.nwave();
    if c.nx == 0 || c.ny == 0 || c.nwave() == 0 {
        return Err(format!(
            "the cube to write has a zero-length axis ({}×{}×{})",
            c.nx,
            c.ny,
            c.nwave()
        ));
    }
    if c.flux.len() != n || c.ivar.len() != n || c.good.len() != n {
        return Err(format!(
            "the cube to write is inconsistent: {}×{} spaxels × {} wavelengths but {} flux, {} ivar and {} flag values",
            c.nx,
            c.ny,
            c.nwave(),
            c.flux.len(),
            c.ivar.len(),
            c.good.len()
        ));
    }
    if let Some(s) = &c.specres {
        if s.len() != c.nwave() {
            return Err(format!(
                "the cube to write has {} resolution values for {} wavelengths",
                s.len(),
                c.nwave()
            ));
        }
    }
    Ok(())
}

/// Write the LOGCUBE HDUs (and `correl` as `RCORREL` when given) to any writer (uncompressed
/// FITS bytes); returns the writer.
pub fn write_logcube_to<W: Write>(
    cube: &Cube,
    correl: Option<&CorrelationTable>,
    w: W,
) -> std::io::Result<W> {
    let (nx, ny, nw) = (cube.nx, cube.ny, cube.nwave());
    let mut fw = FitsWriter::new(w);
    let air = cube.medium == WaveMedium::Air;

    // PRIMARY
    let mut prim = Vec::new();
    if let Some(o) = &cube.meta.object {
        prim.push(Card::new(
            "PLATEIFU",
            Value::Str(o.clone()),
            "Object identifier (MaNGA plate-IFU or OBJECT)",
        ));
    }
    if let Some(v) = cube.meta.ra_deg {
        prim.push(Card::new(
            "OBJRA",
            Value::Float(v),
            "[deg] Right ascension of the target",
        ));
    }
    if let Some(v) = cube.meta.dec_deg {
        prim.push(Card::new(
            "OBJDEC",
            Value::Float(v),
            "[deg] Declination of the target",
        ));
    }
    if let Some(v) = cube.meta.redshift {
        prim.push(Card::new(
            "Z",
            Value::Float(v),
            "Redshift given by the source of this cube",
        ));
    }
    prim.push(Card::new(
        "AIRORVAC",
        Value::Str(if air { "air" } else { "vac" }.into()),
        "Wavelengths in air or vacuum",
    ));
    prim.push(Card::new(
        "CREATOR",
        Value::Str(format!("velmap {}", env!("CARGO_PKG_VERSION"))),
        "Software that wrote this file",
    ));
    prim.push(Card {
        key: "COMMENT".into(),
        value: None,
        comment: "MaNGA DRP LOGCUBE layout: FLUX, IVAR, MASK, WAVE (, SPECRES)".into(),
    });
    fw.begin_image(Bitpix::F32, &[], &prim)?;

    // Spatial and spectral WCS shared by the three cubes.
    let mut wcs: Vec<Card> = cube
        .meta
        .spatial_wcs
        .iter()
        .map(|(k, v)| Card::new(k, hv(v), ""))
        .collect();
    let uses_cd = cube
        .meta
        .spatial_wcs
        .iter()
        .any(|(k, _)| k.starts_with("CD"));
    let step_key = if uses_cd { "CD3_3" } else { "CDELT3" };
    let (ct_lin, ct_log) = if air {
        ("AWAV", "AWAV-LOG")
    } else {
        ("WAVE", "WAVE-LOG")
    };
    match sampling(&cube.wave_aa) {
        Sampling::Log { dlnl } => {
            wcs.push(Card::new(
                "CTYPE3",
                Value::Str(ct_log.into()),
                "Logarithmic wavelength axis (FITS WCS paper III)",
            ));
            wcs.push(Card::new("CUNIT3", Value::Str("Angstrom".into()), ""));
            wcs.push(Card::new("CRPIX3", Value::Float(1.0), ""));
            wcs.push(Card::new(
                "CRVAL3",
                Value::Float(cube.wave_aa[0]),
                "[Angstrom] First wavelength",
            ));
            wcs.push(Card::new(
                step_key,
                Value::Float(cube.wave_aa[0] * dlnl),
                "CRVAL3 * dln(lambda)",
            ));
        }
        Sampling::Linear { step_aa } => {
            wcs.push(Card::new(
                "CTYPE3",
                Value::Str(ct_lin.into()),
                "Linear wavelength axis",
            ));
            wcs.push(Card::new("CUNIT3", Value::Str("Angstrom".into()), ""));
            wcs.push(Card::new("CRPIX3", Value::Float(1.0), ""));
            wcs.push(Card::new(
                "CRVAL3",
                Value::Float(cube.wave_aa[0]),
                "[Angstrom] First wavelength",
            ));
            wcs.push(Card::new(
                step_key,
                Value::Float(step_aa),
                "[Angstrom] Wavelength step",
            ));
        }
        Sampling::Irregular => {}
    }
    let bunit = cube.meta.bunit.clone();
    let mut fl = vec![
        Card::new("EXTNAME", Value::Str("FLUX".into()), "extension name"),
        Card::new("HDUCLASS", Value::Str("SDSS".into()), ""),
        Card::new("HDUCLAS1", Value::Str("CUBE".into()), "Data format"),
        Card::new("HDUCLAS2", Value::Str("DATA".into()), ""),
        Card::new(
            "ERRDATA",
            Value::Str("IVAR".into()),
            "Associated inverse variance",
        ),
        Card::new(
            "QUALDATA",
            Value::Str("MASK".into()),
            "Associated quality mask",
        ),
    ];
    if let Some(b) = &bunit {
        fl.push(Card::new(
            "BUNIT",
            Value::Str(b.clone()),
            "Unit of the flux",
        ));
    }
    fl.extend(wcs.iter().cloned());
    fw.begin_image(Bitpix::F32, &[nx, ny, nw], &fl)?;
    write_planes(
        &mut fw,
        nx * ny,
        nw,
        |i| cube.flux[i],
        |fw, b| fw.write_f32(b),
    )?;

    let mut iv = vec![
        Card::new("EXTNAME", Value::Str("IVAR".into()), "extension name"),
        Card::new("HDUCLASS", Value::Str("SDSS".into()), ""),
        Card::new("HDUCLAS1", Value::Str("CUBE".into()), ""),
        Card::new("HDUCLAS2", Value::Str("ERROR".into()), ""),
        Card::new("HDUCLAS3", Value::Str("INVMSE".into()), "Inverse variance"),
        Card::new("SCIDATA", Value::Str("FLUX".into()), ""),
        Card::new("QUALDATA", Value::Str("MASK".into()), ""),
    ];
    if let Some(b) = &bunit {
        iv.push(Card::new(
            "BUNIT",
            Value::Str(format!("({b})^-2")),
            "Unit of the inverse variance",
        ));
    }
    iv.extend(wcs.iter().cloned());
    fw.begin_image(Bitpix::F32, &[nx, ny, nw], &iv)?;
    write_planes(
        &mut fw,
        nx * ny,
        nw,
        |i| cube.ivar[i],
        |fw, b| fw.write_f32(b),
    )?;

    let mut mk = vec![
        Card::new("EXTNAME", Value::Str("MASK".into()), "extension name"),
        Card::new("HDUCLASS", Value::Str("SDSS".into()), ""),
        Card::new("HDUCLAS1", Value::Str("CUBE".into()), ""),
        Card::new("HDUCLAS2", Value::Str("QUALITY".into()), ""),
        Card::new("HDUCLAS3", Value::Str("FLAG32BIT".into()), ""),
        Card::new(
            "HDUCLAS4",
            Value::Str("MANGA_DRP3PIXMASK".into()),
            "Mask bit definitions",
        ),
        Card::new("SCIDATA", Value::Str("FLUX".into()), ""),
        Card::new("ERRDATA", Value::Str("IVAR".into()), ""),
    ];
    mk.extend(wcs.iter().cloned());
    fw.begin_image(Bitpix::I32, &[nx, ny, nw], &mk)?;
    let bad = 1i32 << MANGA_DONOTUSE_BIT;
    write_planes(
        &mut fw,
        nx * ny,
        nw,
        |i| if cube.good[i] { 0 } else { bad },
        |fw, b| fw.write_i32(b),
    )?;

    let wv = vec![
        Card::new("EXTNAME", Value::Str("WAVE".into()), "extension name"),
        Card::new("BUNIT", Value::Str("Angstrom".into()), ""),
        Card::new(
            "AIRORVAC",
            Value::Str(if air { "air" } else { "vac" }.into()),
            "Wavelengths in air or vacuum",
        ),
    ];
    fw.begin_image(Bitpix::F64, &[nw], &wv)?;
    fw.write_f64(&cube.wave_aa)?;

    if let Some(s) = &cube.specres {
        let sr = vec![
            Card::new("EXTNAME", Value::Str("SPECRES".into()), "extension name"),
            Card::new("BUNIT", Value::Str("".into()), "R = lambda / FWHM"),
        ];
        fw.begin_image(Bitpix::F64, &[nw], &sr)?;
        fw.write_f64(s)?;
    }
    if let Some(t) = correl {
        t.write(&mut fw, CorrelationSource::Rcorrel)?;
    }
    fw.finish()
}

/// Transpose spaxel-major values to FITS plane order in blocks of planes and write them.
fn write_planes<W: Write, T: Copy + Default>(
    fw: &mut FitsWriter<W>,
    nsp: usize,
    nw: usize,
    get: impl Fn(usize) -> T,
    mut put: impl FnMut(&mut FitsWriter<W>, &[T]) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let per = ((1usize << 19) / nsp.max(1)).clamp(1, nw);
    let mut buf = vec![T::default(); per * nsp];
    let mut k0 = 0;
    while k0 < nw {
        let np = per.min(nw - k0);
        for s in 0..nsp {
            let base = s * nw + k0;
            for p in 0..np {
                buf[p * nsp + s] = get(base + p);
            }
        }
        put(fw, &buf[..np * nsp])?;
        k0 += np;
    }
    Ok(())
}
