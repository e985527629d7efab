//! Writing FITS files sequentially: [`FitsWriter`] writes image HDUs ([`Bitpix`]) and
//! binary-table HDUs, header blocks padded with spaces and data blocks with zeros to 2880
//! bytes, all numbers big-endian (FITS 4.0 standard).
//!
//! The bytes are deterministic: no DATE or CHECKSUM card is written, and the same cards and
//! data always give the same file.

use super::card::{card_records, Card, Value};
use super::read::io_text;
use super::table::{encode_cell, ColumnFormat, ColumnValues};
use super::{BLOCK, CARD};
use crate::error::{Error, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

/// Writes FITS HDUs sequentially. Data are written big-endian and padded to full blocks.
pub struct FitsWriter<W: Write> {
    w: W,
    /// Bytes of the current HDU's data still expected.
    expect: u64,
    written: u64,
    hdus: usize,
}

/// Element type of an image to write (`BITPIX`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bitpix {
    U8,
    I16,
    I32,
    I64,
    F32,
    F64,
}

impl Bitpix {
    /// The `BITPIX` value.
    pub fn code(self) -> i64 {
        match self {
            Bitpix::U8 => 8,
            Bitpix::I16 => 16,
            Bitpix::I32 => 32,
            Bitpix::I64 => 64,
            Bitpix::F32 => -32,
            Bitpix::F64 => -64,
        }
    }
    /// Bytes of one value.
    pub fn bytes(self) -> u64 {
        self.code().unsigned_abs() / 8
    }
}

/// A value that can be written as image data: its big-endian bytes.
pub trait BigEndian: Copy {
    /// Bytes of one value.
    const SIZE: usize;
    /// Append the big-endian bytes of `self`.
    fn put(self, out: &mut Vec<u8>);
}

macro_rules! big_endian {
    ($($t:ty),*) => {$(
        impl BigEndian for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn put(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_be_bytes());
            }
        }
    )*};
}
big_endian!(u8, i16, i32, i64, f32, f64);

/// One column of a binary table to write: `TTYPEn`, `TFORMn`, optional `TUNITn`.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnSpec {
    pub name: String,
    pub format: ColumnFormat,
    pub unit: Option<String>,
}

impl FitsWriter<BufWriter<File>> {
    /// Create (truncate) `path` for writing.
    pub fn create(path: &Path) -> Result<Self> {
        let f = File::create(path).map_err(|e| Error::output(path, io_text(&e)))?;
        Ok(FitsWriter::new(BufWriter::with_capacity(1 << 20, f)))
    }
}

impl<W: Write> FitsWriter<W> {
    pub fn new(w: W) -> Self {
        FitsWriter {
            w,
            expect: 0,
            written: 0,
            hdus: 0,
        }
    }

    /// Write a header: `cards` (long strings as `CONTINUE` cards, non-finite floats
    /// skipped), END, and blank padding to a full block. Pads the previous HDU's data first.
    fn header(&mut self, cards: &[Card]) -> std::io::Result<()> {
        if self.expect != 0 {
            return Err(std::io::Error::other("previous HDU's data incomplete"));
        }
        self.pad_data()?;
        let mut text = String::new();
        for c in cards {
            if let Some(Value::Float(f)) = c.value {
                if !f.is_finite() {
                    continue;
                }
            }
            for r in card_records(c) {
                text.push_str(&r);
            }
        }
        text.push_str(&format!("{:<CARD$}", "END"));
        while text.len() % BLOCK != 0 {
            text.push(' ');
        }
        self.w.write_all(text.as_bytes())?;
        self.hdus += 1;
        self.written = 0;
        Ok(())
    }

    /// Start an image HDU: writes the mandatory cards (SIMPLE or XTENSION, BITPIX, NAXIS,
    /// NAXISn, EXTEND / PCOUNT, GCOUNT), then `extra`, then END. `naxes` in FITS order
    /// (NAXIS1 first); empty for a header-only HDU. The data must follow with
    /// [`Self::write_data`] (or `write_f32` etc.) totalling the product of `naxes` values.
    /// A float card that is not finite is left out (a FITS value cannot be NaN); pass
    /// [`Value::Undefined`] to keep the keyword without a value.
    pub fn begin_image(
        &mut self,
        bitpix: Bitpix,
        naxes: &[usize],
        extra: &[Card],
    ) -> std::io::Result<()> {
        let mut cards = Vec::new();
        if self.hdus == 0 {
            cards.push(Card::new(
                "SIMPLE",
                Value::Logical(true),
                "conforms to FITS standard",
            ));
        } else {
            cards.push(Card::new(
                "XTENSION",
                Value::Str("IMAGE".into()),
                "Image extension",
            ));
        }
        cards.push(Card::new(
            "BITPIX",
            Value::Int(bitpix.code()),
            "array data type",
        ));
        cards.push(Card::new(
            "NAXIS",
            Value::Int(naxes.len() as i64),
            "number of array dimensions",
        ));
        for (i, &n) in naxes.iter().enumerate() {
            cards.push(Card::new(
                &format!("NAXIS{}", i + 1),
                Value::Int(n as i64),
                "",
            ));
        }
        if self.hdus == 0 {
            cards.push(Card::new("EXTEND", Value::Logical(true), ""));
        } else {
            cards.push(Card::new("PCOUNT", Value::Int(0), "number of parameters"));
            cards.push(Card::new("GCOUNT", Value::Int(1), "number of groups"));
        }
        cards.extend(extra.iter().cloned());
        self.header(&cards)?;
        self.expect = if naxes.is_empty() {
            0
        } else {
            naxes.iter().map(|&n| n as u64).product::<u64>() * bitpix.bytes()
        };
        Ok(())
    }

    /// Start a binary-table extension of `nrows` rows and `columns`: writes XTENSION =
    /// 'BINTABLE', BITPIX = 8, NAXIS = 2, NAXIS1 (bytes a row), NAXIS2 (rows), PCOUNT = 0,
    /// GCOUNT = 1, TFIELDS, then TTYPEn and TFORMn of each column, then `extra` (EXTNAME,
    /// TUNITn, ...), then END. The rows must follow with [`Self::write_rows`]. A table
    /// cannot be the primary HDU; an empty primary is written first if there is none.
    pub fn begin_table(
        &mut self,
        columns: &[ColumnSpec],
        nrows: usize,
        extra: &[Card],
    ) -> std::io::Result<()> {
        if self.hdus == 0 {
            self.begin_image(Bitpix::U8, &[], &[])?;
        }
        let row_bytes: usize = columns.iter().map(|c| c.format.width()).sum();
        let mut cards = vec![
            Card::new(
                "XTENSION",
                Value::Str("BINTABLE".into()),
                "binary table extension",
            ),
            Card::new("BITPIX", Value::Int(8), "8-bit bytes"),
            Card::new("NAXIS", Value::Int(2), "2-dimensional binary table"),
            Card::new(
                "NAXIS1",
                Value::Int(row_bytes as i64),
                "width of table in bytes",
            ),
            Card::new(
                "NAXIS2",
                Value::Int(nrows as i64),
                "number of rows in table",
            ),
            Card::new("PCOUNT", Value::Int(0), "size of special data area"),
            Card::new("GCOUNT", Value::Int(1), "one data group"),
            Card::new(
                "TFIELDS",
                Value::Int(columns.len() as i64),
                "number of fields in each row",
            ),
        ];
        for (i, c) in columns.iter().enumerate() {
            let k = i + 1;
            cards.push(Card::new(
                &format!("TTYPE{k}"),
                Value::Str(c.name.clone()),
                &format!("label for field {k}"),
            ));
            cards.push(Card::new(
                &format!("TFORM{k}"),
                Value::Str(c.format.text()),
                &format!("data format of field: {}", c.format.kind.describe()),
            ));
        }
        cards.extend(extra.iter().cloned());
        self.header(&cards)?;
        self.expect = (row_bytes * nrows) as u64;
        Ok(())
    }

    /// Write the rows of the current table: `values[k]` is column `k` (formats as given
    /// to [`Self::begin_table`]), every column `nrows` rows long.
    pub fn write_rows(
        &mut self,
        columns: &[ColumnSpec],
        values: &[&ColumnValues],
        nrows: usize,
    ) -> std::io::Result<()> {
        if values.len() != columns.len() {
            return Err(std::io::Error::other(
                "one value vector per column is needed",
            ));
        }
        for (c, v) in columns.iter().zip(values) {
            if v.kind() != c.format.kind || v.rows(c.format.repeat) != nrows {
                return Err(std::io::Error::other(format!(
                    "column '{}' does not hold {nrows} rows of {}",
                    c.name,
                    c.format.text()
                )));
            }
        }
        let row_bytes: usize = columns.iter().map(|c| c.format.width()).sum();
        let mut buf = Vec::with_capacity(row_bytes * nrows.min(1 << 14));
        for row in 0..nrows {
            for (c, v) in columns.iter().zip(values) {
                encode_cell(&c.format, v, row, &mut buf);
            }
            if buf.len() >= 1 << 20 || row + 1 == nrows {
                self.take(buf.len() as u64)?;
                self.w.write_all(&buf)?;
                buf.clear();
            }
        }
        Ok(())
    }

    fn take(&mut self, bytes: u64) -> std::io::Result<()> {
        if bytes > self.expect {
            return Err(std::io::Error::other("more data than the HDU declares"));
        }
        self.expect -= bytes;
        self.written += bytes;
        Ok(())
    }

    /// Write the next values of the current image (any [`BigEndian`] type; it should
    /// match the HDU's [`Bitpix`], which only the byte count is checked against).
    pub fn write_data<T: BigEndian>(&mut self, data: &[T]) -> std::io::Result<()> {
        self.take((data.len() * T::SIZE) as u64)?;
        for chunk in data.chunks((1 << 20) / T::SIZE) {
            let mut buf = Vec::with_capacity(chunk.len() * T::SIZE);
            for &v in chunk {
                v.put(&mut buf);
            }
            self.w.write_all(&buf)?;
        }
        Ok(())
    }

    pub fn write_f32(&mut self, data: &[f32]) -> std::io::Result<()> {
        self.write_data(data)
    }

    pub fn write_f64(&mut self, data: &[f64]) -> std::io::Result<()> {
        self.write_data(data)
    }

    pub fn write_i32(&mut self, data: &[i32]) -> std::io::Result<()> {
        self.write_data(data)
    }

    fn pad_data(&mut self) -> std::io::Result<()> {
        let pad = (BLOCK as u64 - self.written % BLOCK as u64) % BLOCK as u64;
        if pad > 0 {
            self.w.write_all(&vec![0u8; pad as usize])?;
        }
        self.written = 0;
        Ok(())
    }

    /// Pad the last HDU, flush, and return the inner writer.
    pub fn finish(mut self) -> std::io::Result<W> {
        if self.expect != 0 {
            return Err(std::io::Error::other("last HDU's data incomplete"));
        }
        self.pad_data()?;
        self.w.flush()?;
        Ok(self.w)
    }
}
