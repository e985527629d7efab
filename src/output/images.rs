//! A small, generic FITS writer: a primary header of cards, then named image HDUs
//! (2-D or 3-D, `f32`/`f64`/`i32`) and simple binary-table HDUs.
//!
//! Every FITS product of velmap (`maps.fits`, `posterior.fits`, `draws.fits`, mock cubes)
//! goes through [`write_fits`] (or [`write_images`] when there is no table), built on
//! `fitsio` with its bundled cfitsio.
//!
//! Conventions:
//! - **Shapes are in numpy order**: an image of `shape = [ny, nx]` (or `[nz, ny, nx]`)
//!   holds its values row-major with the *last* index fastest, so `data[y * nx + x]` is
//!   pixel `(x, y)` and astropy's `hdul[name].data[y, x]` returns it. FITS `NAXIS1 = nx`.
//! - **Deterministic bytes**: the same input gives byte-identical files. No `DATE`,
//!   `CHECKSUM` or other time-dependent card is written; callers who want a date pass it
//!   as an ordinary card.
//! - Floating-point card values are written with the fewest significant digits (at most
//!   17) that read back to the identical `f64`. Non-finite values (NaN, ±Inf) cannot be
//!   FITS card values and are written as *undefined* values (`KEY     =  / comment`,
//!   astropy's `Undefined`). NaN pixels are allowed in float images (the FITS convention
//!   for "no value").
//! - Strings longer than 68 characters use the HEASARC long-string (`CONTINUE`)
//!   convention; astropy returns the whole string for `header[KEY]`. Strings must be
//!   printable ASCII (a FITS requirement); anything else is an error, not altered.
//!   Trailing spaces are not significant in FITS strings and do not survive a round trip.
//! - Cards whose key is `COMMENT` or `HISTORY` (with a string value) are written as
//!   commentary cards; any other key is updated in place if it already exists (so a
//!   caller's `EXTNAME` does not duplicate the one the writer sets), else appended.
//! - Keys are 1-8 characters of `A-Z 0-9 _ -` (no HIERARCH).
//!
//! The path is written as given (an existing file there is replaced): callers handle the
//! temporary-name-and-rename step with [`crate::OutputSet`]. cfitsio interprets some
//! characters in file names (`[`, `(`, a leading `!`, a trailing `.gz`), so such paths
//! are refused.

use crate::cube::HeaderValue;
use crate::error::{Error, Result};
use fitsio::images::{ImageDescription, ImageType};
use fitsio::tables::{ColumnDataDescription, ColumnDataType, ConcreteColumnDescription};
use fitsio::FitsFile;
use std::ffi::CString;
use std::os::raw::c_int;
use std::path::Path;

/// One header card: `KEY = value / comment`.
#[derive(Debug, Clone, PartialEq)]
pub struct Card {
    /// Keyword, 1-8 characters of `A-Z 0-9 _ -`; `COMMENT`/`HISTORY` make commentary cards.
    pub key: String,
    /// The value (float, integer or string).
    pub value: HeaderValue,
    /// The comment after `/` (may be empty); truncated by cfitsio to fit the 80-column card.
    pub comment: String,
}

impl Card {
    /// A card with any value.
    pub fn new(key: impl Into<String>, value: HeaderValue, comment: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            value,
            comment: comment.into(),
        }
    }
    /// A floating-point card.
    pub fn float(key: impl Into<String>, value: f64, comment: impl Into<String>) -> Self {
        Self::new(key, HeaderValue::Float(value), comment)
    }
    /// An integer card.
    pub fn int(key: impl Into<String>, value: i64, comment: impl Into<String>) -> Self {
        Self::new(key, HeaderValue::Int(value), comment)
    }
    /// A string card (long strings use `CONTINUE` cards).
    pub fn str(
        key: impl Into<String>,
        value: impl Into<String>,
        comment: impl Into<String>,
    ) -> Self {
        Self::new(key, HeaderValue::Str(value.into()), comment)
    }
    /// A `COMMENT` card.
    pub fn comment(text: impl Into<String>) -> Self {
        Self::new("COMMENT", HeaderValue::Str(text.into()), "")
    }
    /// Cards from `(key, value)` pairs without comments, e.g. [`crate::cube::CubeMeta::spatial_wcs`].
    pub fn from_pairs(pairs: &[(String, HeaderValue)]) -> Vec<Card> {
        pairs
            .iter()
            .map(|(k, v)| Card::new(k.clone(), v.clone(), ""))
            .collect()
    }
}

/// The pixel values of an image HDU, row-major in numpy order (last axis fastest).
#[derive(Debug, Clone, PartialEq)]
pub enum ImageData {
    /// 32-bit float (`BITPIX = -32`).
    F32(Vec<f32>),
    /// 64-bit float (`BITPIX = -64`).
    F64(Vec<f64>),
    /// 32-bit signed integer (`BITPIX = 32`), e.g. masks and indices.
    I32(Vec<i32>),
}

impl ImageData {
    /// Number of pixels.
    pub fn len(&self) -> usize {
        match self {
            ImageData::F32(v) => v.len(),
            ImageData::F64(v) => v.len(),
            ImageData::I32(v) => v.len(),
        }
    }
    /// True when there is no pixel.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A named image extension.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageHdu {
    /// `EXTNAME`.
    pub name: String,
    /// Shape in numpy order: `[ny, nx]` or `[nz, ny, nx]` (1 to 3 axes; `NAXIS1` = last).
    pub shape: Vec<usize>,
    /// Pixels, `shape.iter().product()` of them.
    pub data: ImageData,
    /// Extra cards after `EXTNAME`: `BUNIT`, `ERRDATA`, `QUALDATA`, `HDUCLAS1`, spatial WCS, ...
    pub cards: Vec<Card>,
}

impl ImageHdu {
    /// An image HDU with no extra cards.
    pub fn new(name: impl Into<String>, shape: Vec<usize>, data: ImageData) -> Self {
        Self {
            name: name.into(),
            shape,
            data,
            cards: Vec::new(),
        }
    }
    /// Append cards (builder style).
    pub fn with_cards(mut self, cards: impl IntoIterator<Item = Card>) -> Self {
        self.cards.extend(cards);
        self
    }
}

/// The values of one table column.
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnData {
    /// 64-bit float (`TFORM = D`).
    F64(Vec<f64>),
    /// 64-bit integer (`TFORM = K`).
    I64(Vec<i64>),
    /// Fixed-width ASCII strings (`TFORM = wA`, `w` = the longest, at least 1).
    Str(Vec<String>),
}

impl ColumnData {
    /// Number of rows.
    pub fn len(&self) -> usize {
        match self {
            ColumnData::F64(v) => v.len(),
            ColumnData::I64(v) => v.len(),
            ColumnData::Str(v) => v.len(),
        }
    }
    /// True when the column has no row.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One named column of a binary table.
#[derive(Debug, Clone, PartialEq)]
pub struct TableColumn {
    /// `TTYPEn` (case kept; 1-68 printable ASCII characters).
    pub name: String,
    /// `TUNITn`, when the column has a unit (e.g. `"km/s"`).
    pub unit: Option<String>,
    /// The values.
    pub data: ColumnData,
}

impl TableColumn {
    /// A column with an optional unit.
    pub fn new(name: impl Into<String>, unit: Option<&str>, data: ColumnData) -> Self {
        Self {
            name: name.into(),
            unit: unit.map(str::to_string),
            data,
        }
    }
}

/// A named binary-table extension (all columns the same length).
#[derive(Debug, Clone, PartialEq)]
pub struct TableHdu {
    /// `EXTNAME`.
    pub name: String,
    /// The columns, in order.
    pub columns: Vec<TableColumn>,
    /// Extra header cards.
    pub cards: Vec<Card>,
}

impl TableHdu {
    /// A table with no extra cards.
    pub fn new(name: impl Into<String>, columns: Vec<TableColumn>) -> Self {
        Self {
            name: name.into(),
            columns,
            cards: Vec::new(),
        }
    }
    /// Number of rows (0 for a table without columns).
    pub fn nrows(&self) -> usize {
        self.columns.first().map_or(0, |c| c.data.len())
    }
}

/// One extension of a FITS file.
#[derive(Debug, Clone, PartialEq)]
pub enum Hdu {
    Image(ImageHdu),
    Table(TableHdu),
}

impl Hdu {
    /// The extension's `EXTNAME`.
    pub fn name(&self) -> &str {
        match self {
            Hdu::Image(h) => &h.name,
            Hdu::Table(t) => &t.name,
        }
    }
}

impl From<ImageHdu> for Hdu {
    fn from(h: ImageHdu) -> Self {
        Hdu::Image(h)
    }
}

impl From<TableHdu> for Hdu {
    fn from(t: TableHdu) -> Self {
        Hdu::Table(t)
    }
}

/// Write a FITS file of an empty primary HDU carrying `primary` cards, followed by the
/// image extensions `hdus` in order. See the module docs for the conventions.
pub fn write_images(path: &Path, primary: &[Card], hdus: &[ImageHdu]) -> Result<()> {
    let all: Vec<Hdu> = hdus.iter().cloned().map(Hdu::Image).collect();
    write_fits(path, primary, &all)
}

/// Write a FITS file of an empty primary HDU carrying `primary` cards, followed by the
/// image and table extensions `hdus` in order. Everything is checked before the file is
/// created; on error a partly written file may remain at `path` (write to a temporary
/// name, as [`crate::OutputSet`] does).
pub fn write_fits(path: &Path, primary: &[Card], hdus: &[Hdu]) -> Result<()> {
    let err = |msg: String| Error::output(path, msg);
    validate(primary, hdus).map_err(err)?;
    let s = path
        .to_str()
        .ok_or_else(|| err("the file name is not valid UTF-8".into()))?;
    if s.contains('[')
        || s.contains('(')
        || s.starts_with('!')
        || s.ends_with(".gz")
        || s.ends_with(".Z")
    {
        return Err(err(
            "cfitsio would interpret this file name ('[', '(', leading '!', or a .gz/.Z suffix); choose another".into(),
        ));
    }
    if path.exists() {
        std::fs::remove_file(path).map_err(|e| err(e.to_string()))?;
    }
    let mut f = FitsFile::create(path)
        .open()
        .map_err(|e| err(e.to_string()))?;
    write_cards(&mut f, primary).map_err(err)?;
    for h in hdus {
        match h {
            Hdu::Image(im) => write_image_hdu(&mut f, im).map_err(err)?,
            Hdu::Table(t) => write_table_hdu(&mut f, t).map_err(err)?,
        }
    }
    // Closing flushes; surface any error by closing explicitly through cfitsio.
    close(f).map_err(err)
}

fn close(f: FitsFile) -> std::result::Result<(), String> {
    // `FitsFile`'s Drop closes without reporting errors; close here and forget it.
    let mut f = std::mem::ManuallyDrop::new(f);
    let mut status: c_int = 0;
    unsafe {
        fitsio::sys::ffclos(f.as_raw(), &mut status);
    }
    status_result(status)
}

fn status_result(status: c_int) -> std::result::Result<(), String> {
    if status == 0 {
        return Ok(());
    }
    let mut buf = [0 as std::os::raw::c_char; 32];
    unsafe {
        fitsio::sys::ffgerr(status, buf.as_mut_ptr());
    }
    let msg = unsafe { std::ffi::CStr::from_ptr(buf.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    Err(format!("cfitsio error {status}: {msg}"))
}

fn valid_key(k: &str) -> bool {
    !k.is_empty()
        && k.len() <= 8
        && k.bytes()
            .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

fn printable(s: &str) -> bool {
    s.bytes().all(|b| (0x20..=0x7e).contains(&b))
}

const RESERVED: &[&str] = &[
    "SIMPLE", "BITPIX", "NAXIS", "NAXIS1", "NAXIS2", "NAXIS3", "EXTEND", "XTENSION", "PCOUNT",
    "GCOUNT", "TFIELDS", "END", "CONTINUE",
];

fn validate_cards(cards: &[Card], what: &str) -> std::result::Result<(), String> {
    for c in cards {
        if !valid_key(&c.key) {
            return Err(format!(
                "{what}: header key '{}' is not 1-8 characters of A-Z, 0-9, _ or -",
                c.key
            ));
        }
        if RESERVED.contains(&c.key.as_str())
            || c.key.starts_with("TTYPE")
            || c.key.starts_with("TFORM")
        {
            return Err(format!(
                "{what}: header key '{}' is set by the writer itself",
                c.key
            ));
        }
        if !printable(&c.comment) {
            return Err(format!(
                "{what}: the comment of '{}' is not printable ASCII",
                c.key
            ));
        }
        match &c.value {
            HeaderValue::Str(s) if !printable(s) => {
                return Err(format!(
                    "{what}: the value of '{}' is not printable ASCII",
                    c.key
                ))
            }
            HeaderValue::Float(_) | HeaderValue::Int(_)
                if c.key == "COMMENT" || c.key == "HISTORY" =>
            {
                return Err(format!("{what}: a {} card needs a string value", c.key))
            }
            _ => {}
        }
    }
    Ok(())
}

fn validate(primary: &[Card], hdus: &[Hdu]) -> std::result::Result<(), String> {
    validate_cards(primary, "primary header")?;
    let mut names: Vec<&str> = Vec::new();
    for h in hdus {
        let name = h.name();
        if name.is_empty() || name.len() > 68 || !printable(name) {
            return Err(format!(
                "extension name '{name}' must be 1-68 printable ASCII characters"
            ));
        }
        if names.contains(&name) {
            return Err(format!("two extensions are named '{name}'"));
        }
        names.push(name);
        match h {
            Hdu::Image(im) => {
                validate_cards(&im.cards, name)?;
                if im.shape.is_empty() || im.shape.len() > 3 {
                    return Err(format!(
                        "{name}: an image needs 1 to 3 axes, not {}",
                        im.shape.len()
                    ));
                }
                let n: usize = im.shape.iter().product();
                if n != im.data.len() {
                    return Err(format!(
                        "{name}: shape {:?} needs {n} pixels but {} were given",
                        im.shape,
                        im.data.len()
                    ));
                }
            }
            Hdu::Table(t) => {
                validate_cards(&t.cards, name)?;
                let nrows = t.nrows();
                for c in &t.columns {
                    if c.name.is_empty() || c.name.len() > 68 || !printable(&c.name) {
                        return Err(format!(
                            "{name}: column name '{}' must be 1-68 printable ASCII characters",
                            c.name
                        ));
                    }
                    if t.columns
                        .iter()
                        .filter(|d| d.name.eq_ignore_ascii_case(&c.name))
                        .count()
                        > 1
                    {
                        return Err(format!("{name}: two columns are named '{}'", c.name));
                    }
                    if c.data.len() != nrows {
                        return Err(format!(
                            "{name}: column '{}' has {} rows but the first column has {nrows}",
                            c.name,
                            c.data.len()
                        ));
                    }
                    if let Some(u) = &c.unit {
                        if !printable(u) {
                            return Err(format!(
                                "{name}: the unit of column '{}' is not printable ASCII",
                                c.name
                            ));
                        }
                    }
                    if let ColumnData::Str(v) = &c.data {
                        if let Some(s) = v.iter().find(|s| !printable(s)) {
                            return Err(format!(
                                "{name}: column '{}' holds a non-printable string {s:?}",
                                c.name
                            ));
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

/// The fewest significant digits (1..=17) that print `v` so that it parses back exactly.
fn float_digits(v: f64) -> c_int {
    for p in 1..=17usize {
        let s = format!("{:.*e}", p - 1, v);
        if s.parse::<f64>().ok() == Some(v) {
            return p as c_int;
        }
    }
    17
}

fn cstr(s: &str) -> std::result::Result<CString, String> {
    CString::new(s).map_err(|_| format!("text {s:?} contains a NUL byte"))
}

fn write_cards(f: &mut FitsFile, cards: &[Card]) -> std::result::Result<(), String> {
    let fp = unsafe { f.as_raw() };
    let mut warned_long = false;
    for c in cards {
        let key = cstr(&c.key)?;
        let comm = cstr(&c.comment)?;
        let mut status: c_int = 0;
        unsafe {
            match &c.value {
                HeaderValue::Str(s) if c.key == "COMMENT" => {
                    fitsio::sys::ffpcom(fp, cstr(s)?.as_ptr(), &mut status);
                }
                HeaderValue::Str(s) if c.key == "HISTORY" => {
                    fitsio::sys::ffphis(fp, cstr(s)?.as_ptr(), &mut status);
                }
                HeaderValue::Str(s) if s.len() > 68 => {
                    if !warned_long {
                        fitsio::sys::ffplsw(fp, &mut status);
                        warned_long = true;
                    }
                    fitsio::sys::ffukls(
                        fp,
                        key.as_ptr(),
                        cstr(s)?.as_ptr(),
                        comm.as_ptr(),
                        &mut status,
                    );
                }
                HeaderValue::Str(s) => {
                    fitsio::sys::ffukys(
                        fp,
                        key.as_ptr(),
                        cstr(s)?.as_ptr(),
                        comm.as_ptr(),
                        &mut status,
                    );
                }
                HeaderValue::Int(i) => {
                    fitsio::sys::ffukyj(fp, key.as_ptr(), *i, comm.as_ptr(), &mut status);
                }
                HeaderValue::Float(v) if v.is_finite() => {
                    fitsio::sys::ffukyd(
                        fp,
                        key.as_ptr(),
                        *v,
                        -float_digits(*v),
                        comm.as_ptr(),
                        &mut status,
                    );
                }
                HeaderValue::Float(_) => {
                    fitsio::sys::ffukyu(fp, key.as_ptr(), comm.as_ptr(), &mut status);
                }
            }
        }
        status_result(status).map_err(|e| format!("card {}: {e}", c.key))?;
    }
    Ok(())
}

fn write_image_hdu(f: &mut FitsFile, im: &ImageHdu) -> std::result::Result<(), String> {
    let ctx = |e: fitsio::errors::Error| format!("{}: {e}", im.name);
    let data_type = match im.data {
        ImageData::F32(_) => ImageType::Float,
        ImageData::F64(_) => ImageType::Double,
        ImageData::I32(_) => ImageType::Long,
    };
    let desc = ImageDescription {
        data_type,
        dimensions: &im.shape,
    };
    let hdu = f.create_image(im.name.clone(), &desc).map_err(ctx)?;
    write_cards(f, &im.cards).map_err(|e| format!("{}: {e}", im.name))?;
    if !im.data.is_empty() {
        match &im.data {
            ImageData::F32(v) => hdu.write_image(f, v),
            ImageData::F64(v) => hdu.write_image(f, v),
            ImageData::I32(v) => hdu.write_image(f, v),
        }
        .map_err(ctx)?;
    }
    Ok(())
}

fn write_table_hdu(f: &mut FitsFile, t: &TableHdu) -> std::result::Result<(), String> {
    let ctx = |e: fitsio::errors::Error| format!("{}: {e}", t.name);
    let descs: Vec<ConcreteColumnDescription> = t
        .columns
        .iter()
        .map(|c| {
            let data_type = match &c.data {
                ColumnData::F64(_) => ColumnDataDescription::scalar(ColumnDataType::Double),
                ColumnData::I64(_) => ColumnDataDescription::scalar(ColumnDataType::LongLong),
                ColumnData::Str(v) => {
                    let w = v.iter().map(String::len).max().unwrap_or(0).max(1);
                    ColumnDataDescription::new(ColumnDataType::String, w, 1)
                }
            };
            ConcreteColumnDescription {
                name: c.name.clone(),
                data_type,
            }
        })
        .collect();
    let hdu = f.create_table(t.name.clone(), &descs).map_err(ctx)?;
    let mut units = Vec::new();
    for (i, c) in t.columns.iter().enumerate() {
        if let Some(u) = &c.unit {
            units.push(Card::str(format!("TUNIT{}", i + 1), u.clone(), ""));
        }
    }
    write_cards(f, &units).map_err(|e| format!("{}: {e}", t.name))?;
    write_cards(f, &t.cards).map_err(|e| format!("{}: {e}", t.name))?;
    if t.nrows() > 0 {
        for c in &t.columns {
            match &c.data {
                ColumnData::F64(v) => hdu.write_col(f, c.name.clone(), v),
                ColumnData::I64(v) => hdu.write_col(f, c.name.clone(), v),
                ColumnData::Str(v) => hdu.write_col(f, c.name.clone(), v),
            }
            .map_err(ctx)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn float_digits_shortest_exact() {
        assert_eq!(float_digits(0.1), 1);
        assert_eq!(float_digits(-0.000138888888888889), 15);
        assert_eq!(float_digits(1.0 / 3.0), 16);
        for v in [std::f64::consts::PI, 1e-300, 123456.789, -2.5e20, 0.0] {
            let s = format!("{:.*e}", float_digits(v) as usize - 1, v);
            assert_eq!(s.parse::<f64>().unwrap(), v);
        }
    }

    #[test]
    fn keys_are_checked() {
        assert!(valid_key("CRVAL1"));
        assert!(valid_key("DATE-OBS"));
        assert!(!valid_key("crval1"));
        assert!(!valid_key("TOOLONGKEY"));
        assert!(!valid_key(""));
    }
}
