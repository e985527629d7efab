//! Reading every supported input into a [`Cube`]: [`read`] detects the kind of file from
//! its content (the FITS HDU names and shapes, or text), not from its name.
//!
//! | kind | recognised by | wavelengths | inverse variance | bad pixels |
//! |---|---|---|---|---|
//! | MaNGA LOGCUBE | a 3-D `FLUX` HDU | `WAVE` HDU (else the `FLUX` spectral WCS) | `IVAR` | `MASK` bits DONOTUSE (10), FORESTAR (3) |
//! | MUSE-style cube | a 3-D `DATA` HDU (or a 3-D primary) | linear WCS of axis 3 | `1 / STAT` | `DQ` ≠ 0 |
//! | spectrum rows | a 2-D (or 1-D) `FLUX` HDU: NAXIS1 = wavelength, NAXIS2 = spectrum | `WAVE` HDU | `IVAR` | `MASK` bits as MaNGA |
//! | template | a 1-D primary image with a spectral WCS (MaStar SSP) | WCS of axis 1 | 1 (uniform) | non-finite flux |
//! | text spectrum | not FITS: 2–4 numeric columns | column 1 | column 3 (else 1) | column 4 ≠ 1 |
//!
//! In every case a pixel is good only if, in addition, its flux is finite and its inverse
//! variance finite and > 0. Bad pixels are masked, not fatal; but a file whose every pixel
//! is bad, or with a negative inverse variance (or variance), wavelengths that are not
//! finite and strictly increasing, HDUs whose shapes disagree, a missing inverse variance,
//! a zero-length axis, or a cube larger than the available memory is refused with
//! [`Error::input`] naming the file and the problem.
//!
//! Memory: a cube is read plane by plane from the (possibly gzip) stream and scattered
//! straight into the spaxel-major arrays, so besides the [`Cube`] itself only a block of a
//! few planes is held.

use super::{Cube, CubeKind, CubeMeta, HeaderValue, WaveMedium};
use crate::consts::{MANGA_DONOTUSE_BIT, MANGA_FORESTAR_BIT};
use crate::error::{Error, Result};
use crate::fits::read::{Decoder, IntDecoder};
use crate::fits::{self, FitsReader, Hdu, Magic, Value};
use rayon::prelude::*;
use std::io::{BufRead, Read};
use std::path::Path;

/// Mask bits that make a MaNGA pixel unusable: DONOTUSE (10) and FORESTAR (3).
pub const MANGA_BAD_BITS: i64 = (1 << MANGA_DONOTUSE_BIT) | (1 << MANGA_FORESTAR_BIT);

/// Fraction of the available memory (MemAvailable in /proc/meminfo) a cube may take.
pub const MAX_MEMORY_FRACTION: f64 = 0.8;
/// Memory limit used when /proc/meminfo cannot be read, bytes (16 GiB).
pub const FALLBACK_MEMORY_LIMIT: u64 = 16 << 30;
/// Bytes the reader keeps per cube pixel: f32 flux + f32 ivar + bool flag.
const BYTES_PER_PIXEL: u64 = 9;

/// Read a cube or spectrum file of any supported kind (see the module docs). The file is
/// opened once, so a pipe or FIFO (`/dev/stdin`) reads as well as a regular file.
pub fn read(path: &Path) -> Result<Cube> {
    let path_s = path.display().to_string();
    let input = fits::Input::open(path)?;
    if input.empty {
        return Err(Error::input(path, "is empty"));
    }
    let mut cube = match input.magic {
        Magic::Fits => read_fits(FitsReader::from_input(input))?,
        Magic::Other => read_text(path, input.into_stream())?,
    };
    cube.meta.path = path_s;
    Ok(cube)
}

/// The memory velmap lets one cube take, bytes.
pub fn memory_limit() -> u64 {
    let avail = std::fs::read_to_string("/proc/meminfo").ok().and_then(|s| {
        s.lines()
            .find(|l| l.starts_with("MemAvailable:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
    });
    match avail {
        Some(kib) => ((kib * 1024) as f64 * MAX_MEMORY_FRACTION) as u64,
        None => FALLBACK_MEMORY_LIMIT,
    }
}

fn gib(b: u64) -> String {
    format!("{:.1} GB", b as f64 / 1e9)
}

/// Refuse, before allocating, a cube of `n` pixels that would not fit in memory.
fn check_memory(path: &Path, hdu: &Hdu, n: u64) -> Result<()> {
    let need = n.saturating_mul(BYTES_PER_PIXEL);
    let limit = memory_limit();
    if need > limit {
        return Err(Error::input(
            path,
            format!(
                "{} claims a {} cube, which needs {} of memory but only {} is available",
                hdu.label(),
                hdu.shape_text(),
                gib(need),
                gib(limit)
            ),
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// FITS
// ---------------------------------------------------------------------------------------

/// Everything gathered from one pass over the HDUs.
#[derive(Default)]
struct Parts {
    primary: Option<Hdu>,
    /// Header of the flux HDU and its data (spaxel-major), with (nx, ny, nw).
    flux: Option<(Hdu, Vec<f32>, Dims)>,
    ivar: Option<(Hdu, Vec<f32>, Dims)>,
    /// Pixel usable according to MASK / DQ.
    flag_ok: Option<(Hdu, Vec<bool>, Dims)>,
    wave: Option<(Hdu, Vec<f64>)>,
    specres: Option<Vec<f64>>,
    /// Per-plane median LSF sigma (Angstrom) from a 3-D LSF cube, when no SPECRES.
    lsf_sigma: Option<Vec<f64>>,
    z: Option<Vec<f64>>,
    /// A 1-D primary image (template).
    primary_1d: Option<Vec<f64>>,
    /// Count of negative inverse variances (or variances) seen, with the first position.
    negative: Option<(String, u64, usize)>,
    /// The `*CORREL` tables seen.
    correlation: super::correlation::CorrelationHdus,
}

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
struct Dims {
    nx: usize,
    ny: usize,
    nw: usize,
}

impl Dims {
    fn text(&self) -> String {
        format!(
            "{} spaxels × {} wavelengths ({}×{})",
            self.nx * self.ny,
            self.nw,
            self.nx,
            self.ny
        )
    }
}

/// Dimensions of an image HDU as a set of spectra: 3-D (x, y, λ), 2-D (λ, spectrum) or 1-D (λ).
fn dims_of(path: &Path, hdu: &Hdu) -> Result<Dims> {
    if let Some(i) = hdu.naxes.iter().position(|&n| n == 0) {
        return Err(Error::input(
            path,
            format!(
                "{} has a zero-length axis (NAXIS{} = 0)",
                hdu.label(),
                i + 1
            ),
        ));
    }
    match hdu.naxes.as_slice() {
        [nw] => Ok(Dims {
            nx: 1,
            ny: 1,
            nw: *nw,
        }),
        [nw, ns] => Ok(Dims {
            nx: *ns,
            ny: 1,
            nw: *nw,
        }),
        [nx, ny, nw] => Ok(Dims {
            nx: *nx,
            ny: *ny,
            nw: *nw,
        }),
        [nx, ny, nw, 1] => Ok(Dims {
            nx: *nx,
            ny: *ny,
            nw: *nw,
        }),
        _ => Err(Error::input(
            path,
            format!(
                "{} has {} axes ({}); velmap expects 1 to 3",
                hdu.label(),
                hdu.naxes.len(),
                hdu.shape_text()
            ),
        )),
    }
}

/// Spaxels one task of the plane-to-spaxel scatter handles: the task decodes a run of this
/// many values of each plane of a block, then writes them spaxel by spaxel.
const TILE_SPAXELS: usize = 32;

/// Negative values met while reading an image (an inverse variance or variance cannot be
/// negative): how many, and the spaxel-major position of the first met, taking blocks of
/// planes in file order and, within a block, spaxel by spaxel.
#[derive(Clone, Copy, Default)]
struct Negatives {
    count: u64,
    first: Option<usize>,
}

impl Negatives {
    /// Count one more negative value, at spaxel-major position `i`.
    fn note(&mut self, i: usize) {
        self.count += 1;
        self.first.get_or_insert(i);
    }

    /// These and then those met after them.
    fn then(self, later: Negatives) -> Negatives {
        Negatives {
            count: self.count + later.count,
            first: self.first.or(later.first),
        }
    }
}

/// How the stored values of an image are turned into f64 before `conv`.
enum Stored {
    /// As [`FitsReader::read_f64`].
    Float(Decoder),
    /// As [`FitsReader::read_i64`], then converted to f64.
    Int(IntDecoder),
}

impl Stored {
    /// Bytes one stored value takes.
    fn width(&self) -> usize {
        match self {
            Stored::Float(d) => d.width(),
            Stored::Int(d) => d.width(),
        }
    }

    /// Decode `bytes` into `vals`, using `ints` (as long as `vals`) for integers.
    fn decode(&self, bytes: &[u8], vals: &mut [f64], ints: &mut [i64]) {
        match self {
            Stored::Float(d) => d.decode_f64(bytes, vals),
            Stored::Int(d) => {
                d.decode_i64(bytes, ints);
                for (v, &i) in vals.iter_mut().zip(ints.iter()) {
                    *v = i as f64;
                }
            }
        }
    }
}

/// Read an image HDU into spaxel-major order, converting each value with `conv(value)`,
/// and count its negative values when `count_negative`. 3-D images are read in blocks of
/// planes, each decoded and scattered by tiles of spaxels on all threads; 1-D and 2-D
/// images are already spaxel-major. Integer images are read as integers when `as_int`.
fn read_spaxel_major<T: Copy + Default + Send>(
    r: &mut FitsReader,
    hdu: &Hdu,
    d: Dims,
    conv: impl Fn(f64) -> T + Sync,
    as_int: bool,
    count_negative: bool,
) -> Result<(Vec<T>, Negatives)> {
    let nsp = d.nx.saturating_mul(d.ny);
    let n = nsp.saturating_mul(d.nw);
    check_memory(r.path(), hdu, n as u64)?;
    let mut out = vec![T::default(); n];
    let stored = if as_int {
        Stored::Int(r.int_decoder(hdu)?)
    } else {
        Stored::Float(Decoder::float(hdu))
    };
    let w = stored.width();
    let mut neg = Negatives::default();
    if hdu.naxes.len() >= 3 {
        // Block of planes: about 2^19 values (2 MB of float32 as stored).
        let planes_per_block = ((1usize << 19) / nsp.max(1)).clamp(1, d.nw);
        let mut raw = vec![0u8; nsp * planes_per_block * w];
        let mut k0 = 0;
        while k0 < d.nw {
            let np = planes_per_block.min(d.nw - k0);
            let block = &mut raw[..np * nsp * w];
            r.read_data(hdu, block)?;
            let block = &*block;
            let found = out
                .par_chunks_mut(TILE_SPAXELS * d.nw)
                .enumerate()
                .map_init(Vec::new, |vals, (t, rows)| {
                    // The tile's values, plane by plane, then written spaxel by spaxel.
                    let s0 = t * TILE_SPAXELS;
                    let m = rows.len() / d.nw;
                    vals.resize(np * m, 0.0);
                    let mut ints = [0i64; TILE_SPAXELS];
                    for (p, v) in vals.chunks_exact_mut(m).enumerate() {
                        let at = (p * nsp + s0) * w;
                        stored.decode(&block[at..at + m * w], v, &mut ints[..m]);
                    }
                    let mut neg = Negatives::default();
                    for (j, row) in rows.chunks_exact_mut(d.nw).enumerate() {
                        for (p, o) in row[k0..k0 + np].iter_mut().enumerate() {
                            let v = vals[p * m + j];
                            *o = conv(v);
                            if count_negative && v < 0.0 {
                                neg.note((s0 + j) * d.nw + k0 + p);
                            }
                        }
                    }
                    neg
                })
                .reduce(Negatives::default, Negatives::then);
            neg = neg.then(found);
            k0 += np;
        }
    } else {
        let mut raw = vec![0u8; d.nw * w];
        let mut vals = vec![0f64; d.nw];
        let mut ints = vec![0i64; if as_int { d.nw } else { 0 }];
        for (s, spec) in out.chunks_mut(d.nw).enumerate() {
            r.read_data(hdu, &mut raw)?;
            stored.decode(&raw, &mut vals, &mut ints);
            for (k, (o, &v)) in spec.iter_mut().zip(&vals).enumerate() {
                *o = conv(v);
                if count_negative && v < 0.0 {
                    neg.note(s * d.nw + k);
                }
            }
        }
    }
    Ok((out, neg))
}

/// Mask values are integers; reading them through f64 is exact below 2^53, and only the
/// low bits matter.
fn read_mask(r: &mut FitsReader, hdu: &Hdu, d: Dims, bad_bits: Option<i64>) -> Result<Vec<bool>> {
    let as_int = hdu.bitpix > 0;
    let conv = |v: f64| {
        if !v.is_finite() {
            return false;
        }
        match bad_bits {
            Some(bits) => (v as i64) & bits == 0,
            None => v == 0.0,
        }
    };
    Ok(read_spaxel_major(r, hdu, d, conv, as_int, false)?.0)
}

fn read_1d(r: &mut FitsReader, hdu: &Hdu) -> Result<Vec<f64>> {
    let n = hdu.n_elements() as usize;
    let mut v = vec![0f64; n];
    r.read_f64(hdu, &mut v)?;
    Ok(v)
}

fn read_fits(mut r: FitsReader) -> Result<Cube> {
    let path = &r.path().to_path_buf();
    let mut p = Parts::default();
    while let Some(hdu) = r.next_hdu()? {
        if hdu.xtension.as_deref().is_some_and(|x| x != "IMAGE") {
            // Tables: the spatial correlation matrices are summarised, others (OBSINFO, ...)
            // not needed.
            p.correlation.offer(&mut r, &hdu)?;
            continue;
        }
        if hdu.get("ZIMAGE").and_then(Value::as_bool) == Some(true) {
            return Err(Error::input(path, format!("{} is a tile-compressed image, which velmap cannot read (decompress it with funpack first)", hdu.label())));
        }
        let name = hdu.extname.clone().unwrap_or_default();
        let ndim = hdu.naxes.len();
        if hdu.index == 0 {
            match ndim {
                0 => {}
                1 => {
                    dims_of(path, &hdu)?;
                    p.primary_1d = Some(read_1d(&mut r, &hdu)?);
                }
                3 | 4 => {
                    // A cube in the primary HDU: MUSE-style DATA without an extension name.
                    read_flux(&mut r, &mut p, &hdu, path)?;
                }
                _ => {}
            }
            p.primary = Some(hdu);
            continue;
        }
        match name.as_str() {
            "FLUX" | "DATA" | "SCI" => {
                if p.flux.is_some() && p.flux.as_ref().is_some_and(|f| f.0.index != 0) {
                    return Err(Error::input(
                        path,
                        format!("has two flux HDUs ({} and an earlier one)", hdu.label()),
                    ));
                }
                read_flux(&mut r, &mut p, &hdu, path)?;
            }
            "IVAR" => {
                let d = dims_of(path, &hdu)?;
                let (v, neg) = read_spaxel_major(&mut r, &hdu, d, |x| x as f32, false, true)?;
                if let Some(i) = neg.first {
                    p.negative = Some(("IVAR".into(), neg.count, i));
                }
                p.ivar = Some((hdu, v, d));
            }
            "STAT" | "VAR" | "VARIANCE" => {
                let d = dims_of(path, &hdu)?;
                let inverse = |x: f64| {
                    if x > 0.0 && x.is_finite() {
                        (1.0 / x) as f32
                    } else {
                        0.0
                    }
                };
                let (v, neg) = read_spaxel_major(&mut r, &hdu, d, inverse, false, true)?;
                if let Some(i) = neg.first {
                    p.negative = Some((name.clone(), neg.count, i));
                }
                p.ivar = Some((hdu, v, d));
            }
            "MASK" => {
                let d = dims_of(path, &hdu)?;
                let v = read_mask(&mut r, &hdu, d, Some(MANGA_BAD_BITS))?;
                p.flag_ok = Some((hdu, v, d));
            }
            "DQ" => {
                let d = dims_of(path, &hdu)?;
                let v = read_mask(&mut r, &hdu, d, None)?;
                p.flag_ok = Some((hdu, v, d));
            }
            "WAVE" | "WAVELENGTH" => {
                if ndim != 1 {
                    return Err(Error::input(
                        path,
                        format!(
                            "{} should be a 1-D list of wavelengths but has shape {}",
                            hdu.label(),
                            hdu.shape_text()
                        ),
                    ));
                }
                dims_of(path, &hdu)?;
                let w = read_1d(&mut r, &hdu)?;
                p.wave = Some((hdu, w));
            }
            "SPECRES" | "SRES" => {
                if ndim == 0 {
                    continue;
                }
                let d = dims_of(path, &hdu)?;
                let (v, _) = read_spaxel_major(&mut r, &hdu, d, |x| x, false, false)?;
                p.specres = Some(median_over_spectra(&v, d));
            }
            "LSFPOST" | "LSF" | "DISP" if ndim == 3 => {
                let d = dims_of(path, &hdu)?;
                p.lsf_sigma = Some(plane_medians(&mut r, &hdu, d)?);
            }
            "Z" | "REDSHIFT" if ndim == 1 => {
                p.z = Some(read_1d(&mut r, &hdu)?);
            }
            _ => {}
        }
    }
    if let Some(neg) = p.negative.take() {
        let (what, n, i) = neg;
        let nw = p
            .flux
            .as_ref()
            .map(|f| f.2.nw)
            .or(p.ivar.as_ref().map(|f| f.2.nw))
            .unwrap_or(1)
            .max(1);
        let (s, k) = (i / nw, i % nw);
        return Err(Error::input(
            path,
            format!("{what} has {n} negative value(s), the first at spaxel {s} pixel {k}; an inverse variance or variance cannot be negative"),
        ));
    }
    assemble(path, p)
}

fn read_flux(r: &mut FitsReader, p: &mut Parts, hdu: &Hdu, path: &Path) -> Result<()> {
    let d = dims_of(path, hdu)?;
    let (v, _) = read_spaxel_major(r, hdu, d, |x| x as f32, false, false)?;
    p.flux = Some((hdu.clone(), v, d));
    Ok(())
}

/// Per-pixel median over spectra of a (spaxel-major) resolution array, ignoring values
/// that are not finite and > 0. One spectrum: itself.
fn median_over_spectra(v: &[f64], d: Dims) -> Vec<f64> {
    let nsp = d.nx * d.ny;
    if nsp == 1 {
        return v.to_vec();
    }
    let mut out = Vec::with_capacity(d.nw);
    let mut col = Vec::with_capacity(nsp);
    for k in 0..d.nw {
        col.clear();
        col.extend(
            (0..nsp)
                .map(|s| v[s * d.nw + k])
                .filter(|x| x.is_finite() && *x > 0.0),
        );
        out.push(median_in_place(&mut col).unwrap_or(f64::NAN));
    }
    out
}

/// Median of each wavelength plane of a 3-D image (finite values > 0), read plane by plane.
fn plane_medians(r: &mut FitsReader, hdu: &Hdu, d: Dims) -> Result<Vec<f64>> {
    let nsp = d.nx * d.ny;
    check_memory(r.path(), hdu, nsp as u64)?;
    let mut buf = vec![0f64; nsp];
    let mut out = Vec::with_capacity(d.nw);
    for _ in 0..d.nw {
        r.read_f64(hdu, &mut buf)?;
        let mut col: Vec<f64> = buf
            .iter()
            .copied()
            .filter(|x| x.is_finite() && *x > 0.0)
            .collect();
        out.push(median_in_place(&mut col).unwrap_or(f64::NAN));
    }
    Ok(out)
}

/// Median of a slice (reorders it); `None` when empty.
pub(crate) fn median_in_place(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let n = v.len();
    let mid = n / 2;
    v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let hi = v[mid];
    if n % 2 == 1 {
        Some(hi)
    } else {
        let lo = v[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Some(0.5 * (lo + hi))
    }
}

/// Wavelengths from the spectral WCS of axis `a` (1-based) of `hdu`, `n` pixels, Angstrom.
/// Linear: λ = CRVAL + Δ (p − CRPIX) with p = 1..n and Δ = CDi_i, else CDELTi (× PCi_i).
/// `-LOG` types: λ = CRVAL exp(Δ (p − CRPIX) / CRVAL) (FITS WCS paper III), except when
/// CRVAL < 5, which cannot be a wavelength in any unit velmap reads and is taken as log10 λ
/// (the MaStar and IRAF `DC-FLAG = 1` convention): λ = 10^(CRVAL + Δ (p − CRPIX)).
/// CUNIT m, nm, um convert to Angstrom; missing CUNIT means Angstrom.
/// Also returns the medium implied by CTYPE (`AWAV` air, `WAVE` vacuum), if any.
fn wave_from_wcs(
    path: &Path,
    hdu: &Hdu,
    a: usize,
    n: usize,
) -> Result<(Vec<f64>, Option<WaveMedium>)> {
    let ctype = hdu
        .get_str(&format!("CTYPE{a}"))
        .unwrap_or("")
        .trim()
        .to_uppercase();
    let crval = hdu.get_f64(&format!("CRVAL{a}")).ok_or_else(|| {
        Error::input(
            path,
            format!(
                "{} has no WAVE HDU and no CRVAL{a} keyword to compute wavelengths from",
                hdu.label()
            ),
        )
    })?;
    let crpix = hdu.get_f64(&format!("CRPIX{a}")).unwrap_or(0.0);
    let step = hdu.get_f64(&format!("CD{a}_{a}")).or_else(|| {
        hdu.get_f64(&format!("CDELT{a}"))
            .map(|c| c * hdu.get_f64(&format!("PC{a}_{a}")).unwrap_or(1.0))
    });
    let step = step.ok_or_else(|| {
        Error::input(
            path,
            format!(
                "{} has no CD{a}_{a} or CDELT{a} keyword giving the wavelength step",
                hdu.label()
            ),
        )
    })?;
    let cunit = hdu
        .get_str(&format!("CUNIT{a}"))
        .unwrap_or("")
        .trim()
        .to_lowercase();
    let unit = match cunit.as_str() {
        "" | "angstrom" | "angstroms" | "aa" | "a" | "0.1 nm" => 1.0,
        "nm" | "nanometer" | "nanometers" => 10.0,
        "um" | "micron" | "microns" => 1e4,
        "m" | "meter" | "metre" => 1e10,
        other => {
            return Err(Error::input(
                path,
                format!(
                    "{} gives the wavelength unit CUNIT{a} = '{other}', which velmap does not know",
                    hdu.label()
                ),
            ))
        }
    };
    let dcflag = hdu.get_i64("DC-FLAG") == Some(1);
    let is_log = ctype.ends_with("-LOG") || dcflag;
    let medium = if ctype.starts_with("AWAV") {
        Some(WaveMedium::Air)
    } else if ctype.starts_with("WAVE") {
        Some(WaveMedium::Vacuum)
    } else {
        None
    };
    if !crval.is_finite() || !crpix.is_finite() || !step.is_finite() {
        return Err(Error::input(
            path,
            format!(
                "{} has a non-finite spectral WCS keyword (CRVAL{a}, CRPIX{a} or its step)",
                hdu.label()
            ),
        ));
    }
    let w: Vec<f64> = (1..=n)
        .map(|p| {
            let q = p as f64 - crpix;
            let lam = if is_log && crval < 5.0 {
                10f64.powf(crval + step * q)
            } else if is_log {
                crval * (step * q / crval).exp()
            } else {
                crval + step * q
            };
            lam * unit
        })
        .collect();
    Ok((w, medium))
}

/// Medium stated by an AIRORVAC / VACUUM keyword, if any.
fn medium_keyword(hdus: &[&Hdu]) -> Option<WaveMedium> {
    for h in hdus {
        if let Some(s) = h.get_str("AIRORVAC") {
            let s = s.trim().to_lowercase();
            if s.starts_with("air") {
                return Some(WaveMedium::Air);
            }
            if s.starts_with("vac") {
                return Some(WaveMedium::Vacuum);
            }
        }
        if let Some(b) = h.get("VACUUM").and_then(Value::as_bool) {
            return Some(if b {
                WaveMedium::Vacuum
            } else {
                WaveMedium::Air
            });
        }
    }
    None
}

fn header_value(v: &Value) -> Option<HeaderValue> {
    match v {
        Value::Int(i) => Some(HeaderValue::Int(*i)),
        Value::Float(f) => Some(HeaderValue::Float(*f)),
        Value::Str(s) => Some(HeaderValue::Str(s.clone())),
        Value::Logical(b) => Some(HeaderValue::Str(if *b { "T".into() } else { "F".into() })),
        Value::Undefined => None,
    }
}

/// The keyword cards of a primary header, without the structural ones.
fn primary_keywords(h: &Hdu) -> Vec<(String, HeaderValue, String)> {
    const STRUCTURAL: &[&str] = &[
        "SIMPLE", "BITPIX", "EXTEND", "BSCALE", "BZERO", "CHECKSUM", "DATASUM", "END",
    ];
    h.cards
        .iter()
        .filter(|c| !c.key.is_empty() && !STRUCTURAL.contains(&c.key.as_str()))
        .filter(|c| !c.key.starts_with("NAXIS"))
        // Standard keywords only (HIERARCH and malformed ones are not copied).
        .filter(|c| {
            c.key.len() <= 8
                && c.key.chars().all(|ch| {
                    ch.is_ascii_uppercase() || ch.is_ascii_digit() || ch == '_' || ch == '-'
                })
        })
        .filter_map(|c| {
            let v = c.value.as_ref().and_then(header_value)?;
            Some((c.key.clone(), v, c.comment.clone()))
        })
        .collect()
}

/// Spatial WCS keywords copied from the flux HDU.
const SPATIAL_WCS_KEYS: &[&str] = &[
    "WCSAXES", "CTYPE1", "CTYPE2", "CUNIT1", "CUNIT2", "CRPIX1", "CRPIX2", "CRVAL1", "CRVAL2",
    "CD1_1", "CD1_2", "CD2_1", "CD2_2", "CDELT1", "CDELT2", "PC1_1", "PC1_2", "PC2_1", "PC2_2",
    "CROTA2", "RADESYS", "EQUINOX", "LONPOLE", "LATPOLE",
];

fn identity(path: &Path, meta: &mut CubeMeta, hdus: &[&Hdu]) -> Result<()> {
    let s = |keys: &[&str]| -> Option<String> {
        for h in hdus {
            for k in keys {
                if let Some(v) = h.get_str(k) {
                    if !v.trim().is_empty() {
                        return Some(v.trim().to_string());
                    }
                }
            }
        }
        None
    };
    let f = |keys: &[&str]| -> Option<f64> {
        for h in hdus {
            for k in keys {
                if let Some(v) = h.get_f64(k) {
                    if v.is_finite() {
                        return Some(v);
                    }
                }
            }
        }
        None
    };
    meta.object = s(&["PLATEIFU", "OBJECT"]);
    meta.ra_deg = f(&["OBJRA", "RA"]);
    meta.dec_deg = f(&["OBJDEC", "DEC"]);
    meta.redshift = header_redshift(path, hdus)?;
    Ok(())
}

/// The galaxy redshift of header keyword `Z` (the first HDU that has it), checked against
/// the range `--z` accepts ([`crate::consts::Z_RANGE`]); a `Z` that is not a number in that
/// range is refused (a redshift from the header feeds the emission-line mask).
fn header_redshift(path: &Path, hdus: &[&Hdu]) -> Result<Option<f64>> {
    let (lo, hi) = crate::consts::Z_RANGE;
    for h in hdus {
        let Some(v) = h.get("Z") else { continue };
        let (z, text) = match v {
            Value::Float(z) => (*z, z.to_string()),
            Value::Int(z) => (*z as f64, z.to_string()),
            Value::Str(t) => (f64::NAN, format!("'{}'", truncate(t, 20))),
            Value::Logical(b) => (f64::NAN, if *b { "T".into() } else { "F".into() }),
            Value::Undefined => (f64::NAN, "(no value)".into()),
        };
        if !(z > lo && z < hi) {
            return Err(Error::input(
                path,
                format!(
                    "{} has Z = {text}, not a galaxy redshift in ({lo}, {hi}); correct the header keyword",
                    h.label()
                ),
            ));
        }
        return Ok(Some(z));
    }
    Ok(None)
}

fn assemble(path: &Path, p: Parts) -> Result<Cube> {
    let primary = p
        .primary
        .clone()
        .ok_or_else(|| Error::input(path, "has no primary HDU"))?;
    let Some((fhdu, flux, d)) = p.flux else {
        if let Some(f) = p.primary_1d {
            return assemble_template(path, &primary, f, p.specres);
        }
        return Err(Error::input(
            path,
            "contains no FLUX or DATA image and no 1-D spectrum in its primary HDU",
        ));
    };
    let is3d = fhdu.naxes.len() >= 3;
    let muse = is3d && (fhdu.extname.as_deref() != Some("FLUX"));
    let kind = if !is3d {
        CubeKind::SpectrumRows
    } else if muse {
        CubeKind::MuseCube
    } else {
        CubeKind::MangaLogcube
    };
    let fl = fhdu.label();
    let (ihdu, ivar, di) = p.ivar.ok_or_else(|| {
        Error::input(
            path,
            if muse {
                format!(
                    "has a {} HDU but no STAT (variance) HDU",
                    fhdu.extname.as_deref().unwrap_or("DATA")
                )
            } else {
                format!(
                    "has a {} HDU but no IVAR (inverse variance) HDU",
                    fhdu.extname.as_deref().unwrap_or("FLUX")
                )
            },
        )
    })?;
    if di != d {
        return Err(Error::input(
            path,
            format!(
                "{} has shape {} but {} has shape {}; they must agree",
                fl,
                fhdu.shape_text(),
                ihdu.label(),
                ihdu.shape_text()
            ),
        ));
    }
    let mut good = match p.flag_ok {
        Some((mhdu, m, dm)) => {
            if dm != d {
                return Err(Error::input(
                    path,
                    format!(
                        "{} has shape {} but {} has shape {}; they must agree",
                        fl,
                        fhdu.shape_text(),
                        mhdu.label(),
                        mhdu.shape_text()
                    ),
                ));
            }
            m
        }
        None => vec![true; flux.len()],
    };
    // Wavelengths.
    let mut medium_ctype = None;
    let wave = match p.wave {
        Some((whdu, w)) => {
            if w.len() != d.nw {
                return Err(Error::input(
                    path,
                    format!(
                        "{} has {} wavelengths but {} has {} pixels per spectrum",
                        whdu.label(),
                        w.len(),
                        fl,
                        d.nw
                    ),
                ));
            }
            w
        }
        None => {
            let axis = if is3d { 3 } else { 1 };
            let (w, m) = wave_from_wcs(path, &fhdu, axis, d.nw)?;
            medium_ctype = m;
            w
        }
    };
    if medium_ctype.is_none() && is3d {
        medium_ctype = wave_from_wcs(path, &fhdu, 3, 0).ok().and_then(|x| x.1);
    }
    check_wave(path, &wave)?;
    let medium = medium_keyword(&[&fhdu, &primary])
        .or(medium_ctype)
        .unwrap_or(if muse {
            WaveMedium::Air
        } else {
            WaveMedium::Vacuum
        });
    // Good pixels.
    good.par_iter_mut()
        .zip(flux.par_iter().zip(ivar.par_iter()))
        .for_each(|(g, (f, v))| *g = *g && f.is_finite() && v.is_finite() && *v > 0.0);
    if !good.iter().any(|&g| g) {
        return Err(Error::input(path, format!("has no usable pixel: every one of its {} is masked or lacks a finite flux and a positive inverse variance", d.text())));
    }
    let mut specres = p.specres;
    if let Some(s) = &specres {
        if s.len() != d.nw {
            specres = None;
        }
    }
    if specres.is_none() {
        if let Some(sig) = p.lsf_sigma {
            if sig.len() == d.nw {
                specres = Some(
                    wave.iter()
                        .zip(&sig)
                        .map(|(w, s)| w / (s * 2.0 * (2.0 * 2f64.ln()).sqrt()))
                        .collect(),
                );
            }
        }
    }
    let mut meta = CubeMeta::default();
    identity(path, &mut meta, &[&primary, &fhdu])?;
    meta.primary_header = primary_keywords(&primary);
    meta.bunit = fhdu
        .get_str("BUNIT")
        .or_else(|| primary.get_str("BUNIT"))
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty());
    if is3d {
        // In the header's own order, first occurrence of each key.
        for c in &fhdu.cards {
            if SPATIAL_WCS_KEYS.contains(&c.key.as_str())
                && !meta.spatial_wcs.iter().any(|(k, _)| k == &c.key)
            {
                if let Some(v) = c.value.as_ref().and_then(header_value) {
                    meta.spatial_wcs.push((c.key.clone(), v));
                }
            }
        }
    }
    if let Some(z) = p.z {
        if z.len() == d.nx * d.ny {
            meta.spaxel_redshift = z;
        }
    }
    meta.noise_correlation = p.correlation.finish();
    let mut cube = Cube {
        kind,
        nx: d.nx,
        ny: d.ny,
        wave_aa: wave,
        medium,
        flux,
        ivar,
        good,
        specres,
        meta,
    };
    // Without a correlation table, whether the noise is correlated is measured from the
    // spectra (it chooses the global fit's `auto` model).
    if cube.meta.noise_correlation.source == super::correlation::CorrelationSource::Westfall2019 {
        cube.meta.noise_correlation.measured_adjacent_rho =
            super::noise_measure::measure(&cube).map(|m| m.adjacent_rho);
    }
    Ok(cube)
}

fn assemble_template(
    path: &Path,
    primary: &Hdu,
    f: Vec<f64>,
    specres: Option<Vec<f64>>,
) -> Result<Cube> {
    let n = f.len();
    let (wave, m) = wave_from_wcs(path, primary, 1, n)?;
    check_wave(path, &wave)?;
    let medium = medium_keyword(&[primary])
        .or(m)
        .unwrap_or(WaveMedium::Vacuum);
    let good: Vec<bool> = f.iter().map(|v| v.is_finite()).collect();
    if !good.iter().any(|&g| g) {
        return Err(Error::input(
            path,
            "has no usable pixel: every flux value of its spectrum is NaN or infinite",
        ));
    }
    let ivar: Vec<f32> = good
        .iter()
        .map(|&g| if g { TEMPLATE_IVAR } else { 0.0 })
        .collect();
    let mut meta = CubeMeta::default();
    identity(path, &mut meta, &[primary])?;
    meta.bunit = primary
        .get_str("BUNIT")
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty());
    let specres = specres.filter(|s| s.len() == n);
    Ok(Cube {
        kind: CubeKind::Template,
        nx: 1,
        ny: 1,
        wave_aa: wave,
        medium,
        flux: f.iter().map(|&v| v as f32).collect(),
        ivar,
        good,
        specres,
        meta,
    })
}

/// Inverse variance given to every finite pixel of a template (a noiseless model has no
/// variance; a uniform weight of 1 lets it be used wherever an ivar is expected).
pub const TEMPLATE_IVAR: f32 = 1.0;

/// Wavelengths must be finite and strictly increasing.
fn check_wave(path: &Path, w: &[f64]) -> Result<()> {
    if w.is_empty() {
        return Err(Error::input(path, "has no wavelength pixel"));
    }
    if let Some(i) = w.iter().position(|v| !v.is_finite() || *v <= 0.0) {
        return Err(Error::input(
            path,
            format!(
                "has a wavelength that is not a finite positive number ({} at pixel {i})",
                w[i]
            ),
        ));
    }
    if let Some(i) = (1..w.len()).find(|&i| w[i] <= w[i - 1]) {
        return Err(Error::input(
            path,
            format!(
                "has wavelengths that are not strictly increasing ({} at pixel {} follows {})",
                w[i],
                i,
                w[i - 1]
            ),
        ));
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------
// Text
// ---------------------------------------------------------------------------------------

/// A text spectrum: whitespace- or comma-separated columns, one pixel per line; lines
/// starting with `#` and blank lines are ignored. Columns: wavelength (vacuum Angstrom),
/// flux, [inverse variance], [flag: 1 = good, anything else = do not use]. Without an ivar
/// column every pixel gets ivar 1 (uniform weights), as for a template; without a flag
/// column every pixel with finite flux and ivar > 0 is good. Gzip-compressed text is read too.
/// The longest line a text spectrum may have, bytes. Real lines hold four numbers; a
/// longer "line" means binary data or a stream without newlines, which is refused once
/// this much of it has been read rather than held in memory.
pub const MAX_TEXT_LINE_BYTES: usize = 4096;

fn read_text(path: &Path, mut reader: Box<dyn BufRead>) -> Result<Cube> {
    let mut wave = Vec::new();
    let mut flux = Vec::new();
    let mut ivar = Vec::new();
    let mut flag = Vec::new();
    let mut ncol: Option<usize> = None;
    let binary = || {
        Error::input(
            path,
            "is neither a FITS file nor a text spectrum (it contains binary data)",
        )
    };
    let mut buf = Vec::new();
    let mut limit = memory_limit();
    for ln in 0usize.. {
        buf.clear();
        let n = (&mut reader)
            .take(MAX_TEXT_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut buf)
            .map_err(|e| Error::input(path, format!("cannot be read ({})", fits::io_text(&e))))?;
        if n == 0 {
            break;
        }
        if buf.contains(&0) {
            return Err(binary());
        }
        if buf.len() > MAX_TEXT_LINE_BYTES {
            return Err(Error::input(
                path,
                format!(
                    "is not a text spectrum: line {} is longer than {MAX_TEXT_LINE_BYTES} bytes",
                    ln + 1
                ),
            ));
        }
        if ln % 65536 == 65535 {
            // Each row keeps four f64 values here and two f32 and a flag in the cube.
            if (wave.len() as u64).saturating_mul(41) > limit {
                return Err(Error::input(path, format!("is a text spectrum of more than {} lines, more than the available memory holds", wave.len())));
            }
            limit = memory_limit();
        }
        let Ok(line) = std::str::from_utf8(&buf) else {
            return Err(binary());
        };
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            continue;
        }
        let cols: Vec<&str> = t
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|c| !c.is_empty())
            .collect();
        let nums: Option<Vec<f64>> = cols.iter().map(|c| c.parse::<f64>().ok()).collect();
        let Some(nums) = nums else {
            if wave.is_empty() && ncol.is_none() && ln < 5 {
                // A header line of column names.
                continue;
            }
            return Err(Error::input(
                path,
                format!(
                    "is not a text spectrum: line {} is not numeric columns ('{}')",
                    ln + 1,
                    truncate(t, 40)
                ),
            ));
        };
        if !(2..=4).contains(&nums.len()) {
            return Err(Error::input(path, format!("is not a text spectrum: line {} has {} columns, expected 2 to 4 (wavelength, flux, ivar, flag)", ln + 1, nums.len())));
        }
        match ncol {
            None => ncol = Some(nums.len()),
            Some(c) if c != nums.len() => {
                return Err(Error::input(
                    path,
                    format!(
                        "is not a text spectrum: line {} has {} columns but earlier lines have {c}",
                        ln + 1,
                        nums.len()
                    ),
                ));
            }
            _ => {}
        }
        wave.push(nums[0]);
        flux.push(nums[1]);
        ivar.push(if nums.len() >= 3 { nums[2] } else { 1.0 });
        flag.push(if nums.len() >= 4 {
            nums[3] == 1.0
        } else {
            true
        });
    }
    if wave.is_empty() {
        return Err(Error::input(
            path,
            "is neither a FITS file nor a text spectrum (it has no numeric lines)",
        ));
    }
    check_wave(path, &wave)?;
    if let Some(i) = ivar.iter().position(|&v| v < 0.0) {
        return Err(Error::input(path, format!("has a negative inverse variance ({} at pixel {i}); an inverse variance cannot be negative", ivar[i])));
    }
    let good: Vec<bool> = (0..wave.len())
        .map(|i| flag[i] && flux[i].is_finite() && ivar[i].is_finite() && ivar[i] > 0.0)
        .collect();
    if !good.iter().any(|&g| g) {
        return Err(Error::input(path, format!("has no usable pixel: all {} are flagged or lack a finite flux and a positive inverse variance", wave.len())));
    }
    Ok(Cube {
        kind: CubeKind::TextSpectrum,
        nx: 1,
        ny: 1,
        wave_aa: wave,
        medium: WaveMedium::Vacuum,
        flux: flux.iter().map(|&v| v as f32).collect(),
        ivar: ivar.iter().map(|&v| v as f32).collect(),
        good,
        specres: None,
        meta: CubeMeta::default(),
    })
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n {
        s.to_string()
    } else {
        format!("{}…", s.chars().take(n).collect::<String>())
    }
}
