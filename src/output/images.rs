//! A small, generic FITS writer: a primary header of cards, then named image HDUs
//! (2-D or 3-D, `f32`/`f64`/`i32`) and simple binary-table HDUs.
//!
//! Every FITS product of velmap (`maps.fits`, `posterior.fits`, `draws.fits`, mock cubes)
//! goes through [`write_fits`] (or [`write_images`] when there is no table), built on
//! velmap's own FITS writer [`crate::fits::FitsWriter`] (the one FITS path of the crate).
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
//! The path is written as given (an existing file there is replaced; the file is never
//! compressed, whatever its name): callers handle the temporary-name-and-rename step with
//! [`crate::OutputSet`].

use crate::cube::HeaderValue;
use crate::error::{Error, Result};
use crate::fits::table::ColumnType;
use crate::fits::{self, Bitpix, ColumnFormat, ColumnSpec, ColumnValues, FitsWriter, Value};
use std::io::Write;
use std::path::Path;

/// One header card: `KEY = value / comment`.
#[derive(Debug, Clone, PartialEq)]
pub struct Card {
    /// Keyword, 1-8 characters of `A-Z 0-9 _ -`; `COMMENT`/`HISTORY` make commentary cards.
    pub key: String,
    /// The value (float, integer or string).
    pub value: HeaderValue,
    /// The comment after `/` (may be empty); truncated to fit the 80-column card.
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
    let mut w = FitsWriter::create(path)?;
    let io = |e: std::io::Error| Error::output(path, fits::io_text(&e));
    w.begin_image(Bitpix::U8, &[], &header(Vec::new(), primary))
        .map_err(io)?;
    for h in hdus {
        match h {
            Hdu::Image(im) => write_image_hdu(&mut w, im).map_err(io)?,
            Hdu::Table(t) => write_table_hdu(&mut w, t).map_err(io)?,
        }
    }
    w.finish().map_err(io)?;
    Ok(())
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

/// Text of a commentary card: at most 72 characters (columns 9-80) per card.
const COMMENTARY: usize = 72;

/// The codec's cards for `cards`, appended to `head` (the cards the writer sets, such as
/// EXTNAME): a key already present is updated in place (value and comment), commentary
/// cards are appended (split over several cards when long), a non-finite float becomes an
/// undefined value, and the first long string of the header is preceded by the `LONGSTRN`
/// card of the HEASARC long-string convention.
fn header(mut head: Vec<fits::Card>, cards: &[Card]) -> Vec<fits::Card> {
    for c in cards {
        let value = match &c.value {
            HeaderValue::Str(s) if c.key == "COMMENT" || c.key == "HISTORY" => {
                let chars: Vec<char> = s.chars().collect();
                for part in chars.chunks(COMMENTARY) {
                    head.push(commentary(&c.key, &part.iter().collect::<String>()));
                }
                if chars.is_empty() {
                    head.push(commentary(&c.key, ""));
                }
                continue;
            }
            HeaderValue::Str(s) => {
                if s.replace('\'', "''").len() > 68 && !head.iter().any(|h| h.key == "LONGSTRN") {
                    head.push(fits::Card::new(
                        "LONGSTRN",
                        Value::Str("OGIP 1.0".into()),
                        "The HEASARC Long String Convention may be used.",
                    ));
                    for line in [
                        "  This FITS file may contain long string keyword values that are",
                        "  continued over multiple keywords.  The HEASARC convention uses the &",
                        "  character at the end of each substring which is then continued",
                        "  on the next keyword which has the name CONTINUE.",
                    ] {
                        head.push(commentary("COMMENT", line));
                    }
                }
                Value::Str(s.clone())
            }
            HeaderValue::Int(i) => Value::Int(*i),
            HeaderValue::Float(f) if f.is_finite() => Value::Float(*f),
            HeaderValue::Float(_) => Value::Undefined,
        };
        let card = fits::Card::new(&c.key, value, &c.comment);
        match head
            .iter_mut()
            .find(|h| h.key == c.key && h.value.is_some())
        {
            Some(old) => *old = card,
            None => head.push(card),
        }
    }
    head
}

fn commentary(key: &str, text: &str) -> fits::Card {
    fits::Card {
        key: key.to_string(),
        value: None,
        comment: text.to_string(),
    }
}

fn extname(name: &str, comment: &str) -> fits::Card {
    fits::Card::new("EXTNAME", Value::Str(name.to_string()), comment)
}

fn write_image_hdu<W: Write>(w: &mut FitsWriter<W>, im: &ImageHdu) -> std::io::Result<()> {
    let bitpix = match im.data {
        ImageData::F32(_) => Bitpix::F32,
        ImageData::F64(_) => Bitpix::F64,
        ImageData::I32(_) => Bitpix::I32,
    };
    // FITS lists the fastest axis first: NAXIS1 is numpy's last.
    let naxes: Vec<usize> = im.shape.iter().rev().copied().collect();
    w.begin_image(
        bitpix,
        &naxes,
        &header(vec![extname(&im.name, "")], &im.cards),
    )?;
    match &im.data {
        ImageData::F32(v) => w.write_data(v),
        ImageData::F64(v) => w.write_data(v),
        ImageData::I32(v) => w.write_data(v),
    }
}

fn write_table_hdu<W: Write>(w: &mut FitsWriter<W>, t: &TableHdu) -> std::io::Result<()> {
    let values: Vec<ColumnValues> = t
        .columns
        .iter()
        .map(|c| match &c.data {
            ColumnData::F64(v) => ColumnValues::F64(v.clone()),
            ColumnData::I64(v) => ColumnValues::I64(v.clone()),
            ColumnData::Str(v) => ColumnValues::Str(v.clone()),
        })
        .collect();
    let specs: Vec<ColumnSpec> = t
        .columns
        .iter()
        .map(|c| {
            let (repeat, kind) = match &c.data {
                ColumnData::F64(_) => (1, ColumnType::F64),
                ColumnData::I64(_) => (1, ColumnType::I64),
                ColumnData::Str(v) => (
                    v.iter().map(String::len).max().unwrap_or(0).max(1),
                    ColumnType::Char,
                ),
            };
            ColumnSpec {
                name: c.name.clone(),
                format: ColumnFormat { repeat, kind },
                unit: c.unit.clone(),
            }
        })
        .collect();
    let units: Vec<Card> = t
        .columns
        .iter()
        .enumerate()
        .filter_map(|(i, c)| {
            c.unit
                .as_ref()
                .map(|u| Card::str(format!("TUNIT{}", i + 1), u.clone(), ""))
        })
        .collect();
    let head = header(
        vec![extname(&t.name, "name of this binary table extension")],
        &units,
    );
    let nrows = t.nrows();
    w.begin_table(&specs, nrows, &header(head, &t.cards))?;
    let refs: Vec<&ColumnValues> = values.iter().collect();
    w.write_rows(&specs, &refs, nrows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_checked() {
        assert!(valid_key("CRVAL1"));
        assert!(valid_key("DATE-OBS"));
        assert!(!valid_key("crval1"));
        assert!(!valid_key("TOOLONGKEY"));
        assert!(!valid_key(""));
    }
}
