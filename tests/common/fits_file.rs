//! Reading FITS files in tests through velmap's own reader (`velmap::fits::read_file`):
//! HDUs by name, keywords, images and table columns, each checked for its exact type
//! (an `f32` image does not read as `Vec<f64>`), so that a test also pins every dtype.
//!
//! Included with `#[path = "common/fits_file.rs"] mod fits_file;`.
#![allow(dead_code)]

use std::path::Path;
use velmap::fits::{read_file, ColumnValues, Hdu, HduData, Pixels, Value};

/// A whole FITS file in memory.
pub struct FitsFile {
    pub hdus: Vec<(Hdu, HduData)>,
    /// The file's bytes (for block-level checks).
    pub bytes: Vec<u8>,
}

/// One HDU of a [`FitsFile`], by position.
#[derive(Clone, Copy)]
pub struct H(pub usize);

impl FitsFile {
    pub fn open(p: impl AsRef<Path>) -> Result<FitsFile, String> {
        let p = p.as_ref();
        let hdus = read_file(p).map_err(|e| e.to_string())?;
        let bytes = std::fs::read(p).map_err(|e| e.to_string())?;
        Ok(FitsFile { hdus, bytes })
    }
    pub fn num_hdus(&self) -> usize {
        self.hdus.len()
    }
    pub fn primary_hdu(&self) -> Result<H, String> {
        Ok(H(0))
    }
    /// The extension named `name` (EXTNAME, case-insensitive).
    pub fn hdu(&self, name: &str) -> Result<H, String> {
        self.hdus
            .iter()
            .position(|(h, _)| h.extname.as_deref() == Some(&name.to_uppercase()))
            .map(H)
            .ok_or_else(|| format!("no HDU named {name}"))
    }
    /// EXTNAMEs in order (the primary is `PRIMARY`).
    pub fn names(&self) -> Vec<String> {
        self.hdus
            .iter()
            .map(|(h, _)| h.extname.clone().unwrap_or_else(|| "PRIMARY".into()))
            .collect()
    }
    /// The 80-column records of every header, in order (END excluded), read from the bytes.
    pub fn records(&self, h: H) -> Vec<String> {
        let mut out = Vec::new();
        let mut at = 0usize;
        let mut index = 0usize;
        while at < self.bytes.len() {
            let mut end = false;
            while !end {
                let block = &self.bytes[at..at + 2880];
                at += 2880;
                for c in block.chunks(80) {
                    let s = String::from_utf8_lossy(c).into_owned();
                    if s.starts_with("END     ") {
                        end = true;
                        break;
                    }
                    if index == h.0 {
                        out.push(s);
                    }
                }
            }
            if index == h.0 {
                return out;
            }
            let hdr = &self.hdus[index].0;
            let data = hdr.data_bytes().unwrap() as usize;
            at += data.div_ceil(2880) * 2880;
            index += 1;
        }
        out
    }
}

/// A keyword value of a given Rust type.
pub trait FromValue: Sized {
    fn from_value(v: &Value) -> Option<Self>;
}
impl FromValue for String {
    fn from_value(v: &Value) -> Option<Self> {
        v.as_str().map(str::to_string)
    }
}
impl FromValue for f64 {
    fn from_value(v: &Value) -> Option<Self> {
        v.as_f64()
    }
}
impl FromValue for i64 {
    fn from_value(v: &Value) -> Option<Self> {
        v.as_i64()
    }
}
impl FromValue for bool {
    fn from_value(v: &Value) -> Option<Self> {
        v.as_bool()
    }
}

/// Image values of a given Rust type (exactly the HDU's BITPIX).
pub trait FromPixels: Sized {
    fn from_pixels(p: &Pixels) -> Option<Self>;
}
impl FromPixels for Vec<f64> {
    fn from_pixels(p: &Pixels) -> Option<Self> {
        match p {
            Pixels::F64(v) => Some(v.clone()),
            _ => None,
        }
    }
}
impl FromPixels for Vec<f32> {
    fn from_pixels(p: &Pixels) -> Option<Self> {
        match p {
            Pixels::F32(v) => Some(v.clone()),
            _ => None,
        }
    }
}
impl FromPixels for Vec<i32> {
    fn from_pixels(p: &Pixels) -> Option<Self> {
        match p {
            Pixels::I32(v) => Some(v.clone()),
            _ => None,
        }
    }
}

/// Column values of a given Rust type (exactly the column's TFORM type).
pub trait FromColumn: Sized {
    fn from_column(c: &ColumnValues) -> Option<Vec<Self>>;
}
impl FromColumn for f64 {
    fn from_column(c: &ColumnValues) -> Option<Vec<Self>> {
        match c {
            ColumnValues::F64(v) => Some(v.clone()),
            _ => None,
        }
    }
}
impl FromColumn for i64 {
    fn from_column(c: &ColumnValues) -> Option<Vec<Self>> {
        match c {
            ColumnValues::I64(v) => Some(v.clone()),
            _ => None,
        }
    }
}
impl FromColumn for String {
    fn from_column(c: &ColumnValues) -> Option<Vec<Self>> {
        match c {
            ColumnValues::Str(v) => Some(v.clone()),
            _ => None,
        }
    }
}

impl H {
    pub fn header<'a>(&self, f: &'a FitsFile) -> &'a Hdu {
        &f.hdus[self.0].0
    }
    /// The value of `key`, of type `T` (an error when absent or of another type).
    pub fn read_key<T: FromValue>(&self, f: &FitsFile, key: &str) -> Result<T, String> {
        let v = self
            .header(f)
            .get(key)
            .ok_or_else(|| format!("no keyword {key}"))?;
        T::from_value(v).ok_or_else(|| format!("{key} = {v:?} is not of the type asked"))
    }
    /// The image, of type `T`.
    pub fn read_image<T: FromPixels>(&self, f: &FitsFile) -> Result<T, String> {
        match &f.hdus[self.0].1 {
            HduData::Image(p) => T::from_pixels(p).ok_or_else(|| {
                format!(
                    "image of BITPIX {} is not of the type asked",
                    self.header(f).bitpix
                )
            }),
            other => Err(format!("not an image: {other:?}")),
        }
    }
    /// Image shape in numpy order (NAXISn first), as cfitsio and astropy report it.
    pub fn shape(&self, f: &FitsFile) -> Vec<usize> {
        self.header(f).naxes.iter().rev().copied().collect()
    }
    /// The column named `name` (TTYPEn), of element type `T`.
    pub fn read_col<T: FromColumn>(&self, f: &FitsFile, name: &str) -> Result<Vec<T>, String> {
        match &f.hdus[self.0].1 {
            HduData::Table(cols) => {
                let c = cols
                    .iter()
                    .find(|c| c.name.eq_ignore_ascii_case(name))
                    .ok_or_else(|| format!("no column {name}"))?;
                T::from_column(&c.values).ok_or_else(|| {
                    format!(
                        "column {name} ({}) is not of the type asked",
                        c.format.text()
                    )
                })
            }
            other => Err(format!("not a table: {other:?}")),
        }
    }
}

impl FitsFile {
    /// Check the block structure of a plain (uncompressed) file against the FITS 4.0
    /// standard, and return one line per HDU: `NAME KIND BITPIX SHAPE` (shape in FITS
    /// order, e.g. `STELLAR_VEL IMAGE -64 4x3`, `HYPER BINTABLE 8 97x1`).
    ///
    /// Checked: the length is whole 2880-byte blocks; every header is printable ASCII,
    /// starts a block, has its mandatory keywords first and in order (SIMPLE or XTENSION,
    /// BITPIX, NAXIS, NAXISn, then EXTEND or PCOUNT, GCOUNT, and TFIELDS for tables), and
    /// is padded with spaces after END; data are padded with zeros; no DATE or CHECKSUM.
    pub fn layout(&self) -> Result<Vec<String>, String> {
        let b = &self.bytes;
        if b.len() % 2880 != 0 {
            return Err(format!("{} bytes is not whole 2880-byte blocks", b.len()));
        }
        let mut at = 0usize;
        let mut out = Vec::new();
        for (i, (h, _)) in self.hdus.iter().enumerate() {
            let mut recs = Vec::new();
            let end_at = loop {
                let rec = &b[at..at + 80];
                if !rec.iter().all(|c| (0x20..=0x7e).contains(c)) {
                    return Err(format!("HDU {i}: header bytes are not printable ASCII"));
                }
                at += 80;
                if rec.starts_with(b"END     ") {
                    break at;
                }
                recs.push(String::from_utf8_lossy(rec).into_owned());
            };
            let data_start = end_at.div_ceil(2880) * 2880;
            if b[end_at..data_start].iter().any(|&c| c != b' ') {
                return Err(format!("HDU {i}: header padding is not spaces"));
            }
            if data_start as u64 != h.data_offset {
                return Err(format!(
                    "HDU {i}: data offset {} vs {data_start}",
                    h.data_offset
                ));
            }
            let key = |r: &String| r[..8].trim_end().to_string();
            let keys: Vec<String> = recs.iter().map(key).collect();
            let mut want: Vec<String> = vec![if i == 0 { "SIMPLE" } else { "XTENSION" }.into()];
            want.push("BITPIX".into());
            want.push("NAXIS".into());
            want.extend((1..=h.naxes.len()).map(|k| format!("NAXIS{k}")));
            if i == 0 {
                want.push("EXTEND".into());
            } else {
                want.push("PCOUNT".into());
                want.push("GCOUNT".into());
            }
            if h.xtension.as_deref() == Some("BINTABLE") {
                want.push("TFIELDS".into());
            }
            if keys.len() < want.len() || keys[..want.len()] != want[..] {
                return Err(format!(
                    "HDU {i}: mandatory keywords {:?}",
                    &keys[..want.len().min(keys.len())]
                ));
            }
            if keys
                .iter()
                .any(|k| k == "DATE" || k.starts_with("CHECKSUM") || k == "DATASUM")
            {
                return Err(format!("HDU {i}: a DATE or CHECKSUM card"));
            }
            let data = h.data_bytes().unwrap() as usize;
            let data_end = data_start + data;
            let next = data_end.div_ceil(2880) * 2880;
            if b[data_end..next].iter().any(|&c| c != 0) {
                return Err(format!("HDU {i}: data padding is not zeros"));
            }
            at = next;
            let shape = h
                .naxes
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join("x");
            out.push(format!(
                "{} {} {} {shape}",
                h.extname.clone().unwrap_or_else(|| "PRIMARY".into()),
                h.xtension.clone().unwrap_or_else(|| "PRIMARY".into()),
                h.bitpix
            ));
        }
        if at != b.len() {
            return Err(format!("{} bytes after the last HDU", b.len() - at));
        }
        Ok(out)
    }
}

impl H {
    /// The columns of a table as `NAME TFORM [UNIT]` lines.
    pub fn columns(&self, f: &FitsFile) -> Vec<String> {
        match &f.hdus[self.0].1 {
            HduData::Table(cols) => cols
                .iter()
                .map(|c| match &c.unit {
                    Some(u) => format!("{} {} {u}", c.name, c.format.text()),
                    None => format!("{} {}", c.name, c.format.text()),
                })
                .collect(),
            _ => Vec::new(),
        }
    }
}
