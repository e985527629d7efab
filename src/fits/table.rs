//! Binary-table columns (`XTENSION = 'BINTABLE'`): the format of a column (`TFORMn`,
//! a repeat count and a type letter) and the values of a whole column.
//!
//! Supported types (FITS 4.0 standard, table 18): `L` logical, `B` unsigned byte, `I` 16-bit,
//! `J` 32-bit and `K` 64-bit integers, `E` 32-bit and `D` 64-bit floats, `A` characters.
//! Variable-length arrays (`P`, `Q`), bits (`X`) and complex columns (`C`, `M`) are not.
//! A column of repeat `r` holds `r` values per row (for `A`, a string of up to `r` bytes).

/// The type letter of a column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColumnType {
    Logical,
    U8,
    I16,
    I32,
    I64,
    F32,
    F64,
    Char,
}

impl ColumnType {
    /// The `TFORMn` letter.
    pub fn letter(self) -> char {
        match self {
            ColumnType::Logical => 'L',
            ColumnType::U8 => 'B',
            ColumnType::I16 => 'I',
            ColumnType::I32 => 'J',
            ColumnType::I64 => 'K',
            ColumnType::F32 => 'E',
            ColumnType::F64 => 'D',
            ColumnType::Char => 'A',
        }
    }
    /// Bytes of one element.
    pub fn size(self) -> usize {
        match self {
            ColumnType::Logical | ColumnType::U8 | ColumnType::Char => 1,
            ColumnType::I16 => 2,
            ColumnType::I32 | ColumnType::F32 => 4,
            ColumnType::I64 | ColumnType::F64 => 8,
        }
    }
    fn from_letter(c: char) -> Option<Self> {
        Some(match c {
            'L' => ColumnType::Logical,
            'B' => ColumnType::U8,
            'I' => ColumnType::I16,
            'J' => ColumnType::I32,
            'K' => ColumnType::I64,
            'E' => ColumnType::F32,
            'D' => ColumnType::F64,
            'A' => ColumnType::Char,
            _ => return None,
        })
    }
    /// Words for the `TFORMn` comment.
    pub fn describe(self) -> &'static str {
        match self {
            ColumnType::Logical => "logical",
            ColumnType::U8 => "unsigned byte",
            ColumnType::I16 => "16-bit integer",
            ColumnType::I32 => "32-bit integer",
            ColumnType::I64 => "64-bit integer",
            ColumnType::F32 => "32-bit float",
            ColumnType::F64 => "64-bit float",
            ColumnType::Char => "ASCII characters",
        }
    }
}

/// `TFORMn`: `repeat` elements of `kind` per row.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColumnFormat {
    pub repeat: usize,
    pub kind: ColumnType,
}

impl ColumnFormat {
    /// Parse a `TFORMn` value such as `1D`, `K`, `44A` or `8A` (trailing text after the
    /// letter, e.g. `A`'s `w` sub-width, is ignored). `None` for an unsupported format.
    pub fn parse(s: &str) -> Option<Self> {
        let s = s.trim();
        let digits = s.chars().take_while(|c| c.is_ascii_digit()).count();
        let repeat = if digits == 0 {
            1
        } else {
            s[..digits].parse().ok()?
        };
        let kind = ColumnType::from_letter(s[digits..].chars().next()?.to_ascii_uppercase())?;
        Some(ColumnFormat { repeat, kind })
    }
    /// The `TFORMn` text, always with its repeat count (`1D`, `12A`).
    pub fn text(&self) -> String {
        format!("{}{}", self.repeat, self.kind.letter())
    }
    /// Bytes of this column in one row.
    pub fn width(&self) -> usize {
        self.repeat * self.kind.size()
    }
}

/// The values of a whole column, `nrows × repeat` of them (strings: one per row, trailing
/// blanks and NULs removed).
#[derive(Debug, Clone, PartialEq)]
pub enum ColumnValues {
    Logical(Vec<bool>),
    U8(Vec<u8>),
    I16(Vec<i16>),
    I32(Vec<i32>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
    Str(Vec<String>),
}

/// One column read from a table: its name (`TTYPEn`), unit (`TUNITn`), format and values.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    pub name: String,
    pub unit: Option<String>,
    pub format: ColumnFormat,
    pub values: ColumnValues,
}

/// Decode the bytes of one column cell (`format.width()` bytes) and append them to `out`.
pub(crate) fn decode_cell(format: &ColumnFormat, cell: &[u8], out: &mut ColumnValues) {
    let n = format.repeat;
    match out {
        ColumnValues::Logical(v) => v.extend(cell.iter().take(n).map(|&b| b == b'T')),
        ColumnValues::U8(v) => v.extend_from_slice(&cell[..n]),
        ColumnValues::I16(v) => v.extend(
            cell.chunks_exact(2)
                .map(|c| i16::from_be_bytes([c[0], c[1]])),
        ),
        ColumnValues::I32(v) => v.extend(
            cell.chunks_exact(4)
                .map(|c| i32::from_be_bytes(c.try_into().unwrap())),
        ),
        ColumnValues::I64(v) => v.extend(
            cell.chunks_exact(8)
                .map(|c| i64::from_be_bytes(c.try_into().unwrap())),
        ),
        ColumnValues::F32(v) => v.extend(
            cell.chunks_exact(4)
                .map(|c| f32::from_be_bytes(c.try_into().unwrap())),
        ),
        ColumnValues::F64(v) => v.extend(
            cell.chunks_exact(8)
                .map(|c| f64::from_be_bytes(c.try_into().unwrap())),
        ),
        ColumnValues::Str(v) => {
            // A NUL ends the string (FITS 4.0 §7.3.3.1); trailing blanks are not significant.
            let end = cell.iter().position(|&b| b == 0).unwrap_or(cell.len());
            let s: String = cell[..end].iter().map(|&b| b as char).collect();
            v.push(s.trim_end().to_string());
        }
    }
}

/// An empty value vector of the right type for `format`.
pub(crate) fn empty_values(format: &ColumnFormat) -> ColumnValues {
    match format.kind {
        ColumnType::Logical => ColumnValues::Logical(Vec::new()),
        ColumnType::U8 => ColumnValues::U8(Vec::new()),
        ColumnType::I16 => ColumnValues::I16(Vec::new()),
        ColumnType::I32 => ColumnValues::I32(Vec::new()),
        ColumnType::I64 => ColumnValues::I64(Vec::new()),
        ColumnType::F32 => ColumnValues::F32(Vec::new()),
        ColumnType::F64 => ColumnValues::F64(Vec::new()),
        ColumnType::Char => ColumnValues::Str(Vec::new()),
    }
}

/// Encode row `row` of `values` (a column of format `format`) into `out` (big-endian;
/// strings padded with blanks to the width). Panics if `values` is shorter than the table;
/// the writer checks lengths first.
pub(crate) fn encode_cell(
    format: &ColumnFormat,
    values: &ColumnValues,
    row: usize,
    out: &mut Vec<u8>,
) {
    let n = format.repeat;
    let r = row * n..(row + 1) * n;
    match values {
        ColumnValues::Logical(v) => out.extend(v[r].iter().map(|&b| if b { b'T' } else { b'F' })),
        ColumnValues::U8(v) => out.extend_from_slice(&v[r]),
        ColumnValues::I16(v) => v[r]
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        ColumnValues::I32(v) => v[r]
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        ColumnValues::I64(v) => v[r]
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        ColumnValues::F32(v) => v[r]
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        ColumnValues::F64(v) => v[r]
            .iter()
            .for_each(|x| out.extend_from_slice(&x.to_be_bytes())),
        ColumnValues::Str(v) => {
            let b = v[row].as_bytes();
            let k = b.len().min(n);
            out.extend_from_slice(&b[..k]);
            out.extend(std::iter::repeat_n(b' ', n - k));
        }
    }
}

impl ColumnValues {
    /// Number of rows when each row holds `repeat` values (strings: one per row).
    pub fn rows(&self, repeat: usize) -> usize {
        let r = repeat.max(1);
        match self {
            ColumnValues::Logical(v) => v.len() / r,
            ColumnValues::U8(v) => v.len() / r,
            ColumnValues::I16(v) => v.len() / r,
            ColumnValues::I32(v) => v.len() / r,
            ColumnValues::I64(v) => v.len() / r,
            ColumnValues::F32(v) => v.len() / r,
            ColumnValues::F64(v) => v.len() / r,
            ColumnValues::Str(v) => v.len(),
        }
    }
    /// The column type these values need.
    pub fn kind(&self) -> ColumnType {
        match self {
            ColumnValues::Logical(_) => ColumnType::Logical,
            ColumnValues::U8(_) => ColumnType::U8,
            ColumnValues::I16(_) => ColumnType::I16,
            ColumnValues::I32(_) => ColumnType::I32,
            ColumnValues::I64(_) => ColumnType::I64,
            ColumnValues::F32(_) => ColumnType::F32,
            ColumnValues::F64(_) => ColumnType::F64,
            ColumnValues::Str(_) => ColumnType::Char,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_parse_and_print() {
        let f = ColumnFormat::parse("44A").unwrap();
        assert_eq!((f.repeat, f.kind, f.width()), (44, ColumnType::Char, 44));
        let f = ColumnFormat::parse("D").unwrap();
        assert_eq!((f.repeat, f.text()), (1, "1D".to_string()));
        assert_eq!(ColumnFormat::parse("3K").unwrap().width(), 24);
        assert!(ColumnFormat::parse("1PE(5)").is_none());
    }

    #[test]
    fn cells_round_trip() {
        let cols = [
            (
                ColumnFormat {
                    repeat: 1,
                    kind: ColumnType::F64,
                },
                ColumnValues::F64(vec![1.5, f64::NAN]),
            ),
            (
                ColumnFormat {
                    repeat: 2,
                    kind: ColumnType::I32,
                },
                ColumnValues::I32(vec![1, -2, 3, i32::MIN]),
            ),
            (
                ColumnFormat {
                    repeat: 5,
                    kind: ColumnType::Char,
                },
                ColumnValues::Str(vec!["ab".into(), "abcde".into()]),
            ),
            (
                ColumnFormat {
                    repeat: 1,
                    kind: ColumnType::Logical,
                },
                ColumnValues::Logical(vec![true, false]),
            ),
        ];
        for (f, v) in &cols {
            let mut bytes = Vec::new();
            let mut back = empty_values(f);
            for row in 0..2 {
                let start = bytes.len();
                encode_cell(f, v, row, &mut bytes);
                assert_eq!(bytes.len() - start, f.width());
                decode_cell(f, &bytes[start..], &mut back);
            }
            assert_eq!(format!("{back:?}"), format!("{v:?}"));
        }
    }
}
