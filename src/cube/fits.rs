//! A small, strict FITS reader and writer for image HDUs, written for velmap's needs.
//!
//! Why not cfitsio here: reading sequentially from a (possibly gzip-compressed) stream lets
//! the cube readers scatter a cube plane by plane into spaxel-major storage without ever
//! holding a second copy of it (cfitsio inflates a whole `.fits.gz` into memory first), lets
//! every failure be reported as one sentence naming the file, HDU and problem, and lets the
//! writer produce byte-identical files run after run (no DATE or CHECKSUM cards).
//!
//! What is supported (FITS 4.0 standard, <https://fits.gsfc.nasa.gov/fits_standard.html>):
//! - headers: 2880-byte blocks of 80-character cards, values logical / integer / real
//!   (`E` or `D` exponent) / string (with `''` escapes and `CONTINUE` long strings);
//! - data: any BITPIX (8, 16, 32, 64, -32, -64), big-endian, with BSCALE/BZERO and BLANK;
//!   HDUs that are not images (tables, random groups) are skipped by their declared size;
//! - compression: whole-file gzip (`.fits.gz`, detected by its magic bytes, not the name).
//!   Tile-compressed images (`ZIMAGE = T`) are refused with a message saying so.

use crate::error::{Error, Result};
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// FITS block size, bytes.
pub const BLOCK: usize = 2880;
/// Card length, bytes.
const CARD: usize = 80;
/// The largest header velmap accepts, in blocks (36 cards each): 1000 blocks = 36000 cards.
/// Real MaNGA and MUSE headers have a few hundred cards; a header without END within this
/// limit is treated as corrupt rather than read forever.
pub const MAX_HEADER_BLOCKS: usize = 1000;
/// The most bytes a gzip-compressed FITS file may inflate to after its last HDU (blank or
/// zero fill) before it is refused as corrupt: 16 MiB. Real files have at most a block.
pub const MAX_TRAILING_BYTES: u64 = 16 << 20;

/// A header value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    Logical(bool),
    Int(i64),
    Float(f64),
    Str(String),
    /// A card with a value indicator but no value (or a value velmap does not parse,
    /// such as a complex number).
    Undefined,
}

impl Value {
    /// The value as a float, when it is a number.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(i) => Some(*i as f64),
            Value::Float(f) => Some(*f),
            _ => None,
        }
    }
    /// The value as an integer, when it is an integer (or a float with integer value).
    pub fn as_i64(&self) -> Option<i64> {
        match self {
            Value::Int(i) => Some(*i),
            Value::Float(f) if f.fract() == 0.0 && f.abs() < 9.0e15 => Some(*f as i64),
            _ => None,
        }
    }
    /// The value as a string, when it is one (trailing blanks removed, as FITS specifies).
    pub fn as_str(&self) -> Option<&str> {
        match self {
            Value::Str(s) => Some(s.as_str()),
            _ => None,
        }
    }
    /// The value as a logical.
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            Value::Logical(b) => Some(*b),
            _ => None,
        }
    }
}

/// One header card.
#[derive(Debug, Clone, PartialEq)]
pub struct Card {
    /// Keyword, upper case, without padding (`""` for a blank card).
    pub key: String,
    /// The value (`None` for commentary cards: COMMENT, HISTORY, blank).
    pub value: Option<Value>,
    /// The comment after `/`, trimmed (or the text of a commentary card).
    pub comment: String,
}

impl Card {
    /// A card with a value and a comment.
    pub fn new(key: &str, value: Value, comment: &str) -> Self {
        Card {
            key: key.to_string(),
            value: Some(value),
            comment: comment.to_string(),
        }
    }
}

/// The header of one HDU, with the structural keywords decoded.
#[derive(Debug, Clone)]
pub struct Hdu {
    /// Zero-based position in the file (0 = primary).
    pub index: usize,
    /// `None` for the primary HDU, else the XTENSION value (`IMAGE`, `BINTABLE`, ...).
    pub xtension: Option<String>,
    /// EXTNAME, upper case and trimmed, when present.
    pub extname: Option<String>,
    pub bitpix: i64,
    /// NAXIS1, NAXIS2, ... (NAXIS1 varies fastest in the data).
    pub naxes: Vec<usize>,
    pub pcount: u64,
    pub gcount: u64,
    /// All cards in order (END excluded).
    pub cards: Vec<Card>,
    /// Byte offset of the data in the (decompressed) stream.
    pub data_offset: u64,
}

impl Hdu {
    /// The value of keyword `key` (first occurrence).
    pub fn get(&self, key: &str) -> Option<&Value> {
        self.cards
            .iter()
            .find(|c| c.key == key)
            .and_then(|c| c.value.as_ref())
    }
    pub fn get_f64(&self, key: &str) -> Option<f64> {
        self.get(key).and_then(Value::as_f64)
    }
    pub fn get_i64(&self, key: &str) -> Option<i64> {
        self.get(key).and_then(Value::as_i64)
    }
    pub fn get_str(&self, key: &str) -> Option<&str> {
        self.get(key).and_then(Value::as_str)
    }
    /// True for an image HDU (primary or IMAGE extension) with data.
    pub fn is_image(&self) -> bool {
        matches!(self.xtension.as_deref(), None | Some("IMAGE")) && !self.naxes.is_empty()
    }
    /// Number of data elements of an image (product of the axes; 0 for no data).
    pub fn n_elements(&self) -> u64 {
        if self.naxes.is_empty() {
            0
        } else {
            self.naxes.iter().map(|&n| n as u64).product()
        }
    }
    /// Size in bytes of the data (without padding), per the standard's formula
    /// `|BITPIX| × GCOUNT × (PCOUNT + NAXIS1 × … × NAXISn) / 8`.
    pub fn data_bytes(&self) -> Option<u64> {
        if self.naxes.is_empty() {
            return Some(0);
        }
        let mut n: u64 = 1;
        // Random groups (primary with NAXIS1 = 0 and GROUPS = T) do not count NAXIS1.
        let groups = self.xtension.is_none()
            && self.naxes[0] == 0
            && self.get("GROUPS").and_then(Value::as_bool) == Some(true);
        for (i, &a) in self.naxes.iter().enumerate() {
            if groups && i == 0 {
                continue;
            }
            n = n.checked_mul(a as u64)?;
        }
        let n = n.checked_add(self.pcount)?;
        let n = n.checked_mul(self.gcount.max(1))?;
        n.checked_mul(self.bitpix.unsigned_abs())?.checked_div(8)
    }
    /// A short name for messages: `HDU 2 (FLUX)` or `primary HDU`.
    pub fn label(&self) -> String {
        match (&self.extname, self.index) {
            (Some(n), _) => format!("HDU {} ({n})", self.index),
            (None, 0) => "the primary HDU".to_string(),
            (None, i) => format!("HDU {i}"),
        }
    }
    /// Shape as text, FITS order: `74×74×4563`.
    pub fn shape_text(&self) -> String {
        self.naxes
            .iter()
            .map(|n| n.to_string())
            .collect::<Vec<_>>()
            .join("×")
    }
}

enum Source {
    /// A regular, uncompressed file: its length is known and it can seek.
    Plain { r: BufReader<File>, len: u64 },
    /// A gzip stream (inflated), a pipe, a FIFO or a device: read strictly in order.
    Stream(Box<dyn BufRead>),
}

/// A sequential FITS reader over a plain or gzip-compressed file.
pub struct FitsReader {
    path: PathBuf,
    /// Whether the stream is inflated from gzip (for the error messages).
    gzip: bool,
    src: Source,
    /// Bytes consumed from the (decompressed) stream.
    pos: u64,
    /// The HDU whose data are being read, and how many of its bytes remain unread.
    cur_remaining: u64,
    cur_padding: u64,
    cur_label: String,
    next_index: usize,
    ended: bool,
}

/// What the content of a file is, judged from its first bytes (after inflating gzip).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Magic {
    /// Starts with `SIMPLE  =`.
    Fits,
    /// Anything else (a text spectrum, or not a file velmap reads).
    Other,
}

/// Bytes of the content examined to tell its kind.
const MAGIC_LEN: usize = 9;

/// A file opened once for reading, its kind detected without losing a byte, so that a
/// pipe, a FIFO or `/dev/stdin` reads as well as a regular file.
pub struct Input {
    path: PathBuf,
    /// The kind of the (inflated) content.
    pub magic: Magic,
    /// Whether the file is gzip-compressed (magic bytes 1f 8b, whatever its name).
    pub gzip: bool,
    /// Whether the content was empty.
    pub empty: bool,
    src: Source,
}

impl Input {
    /// Open `path` and look at its first bytes (inflating a gzip stream first).
    pub fn open(path: &Path) -> Result<Input> {
        let f = open_file(path)?;
        let regular = f.metadata().map(|m| m.is_file()).unwrap_or(false);
        let mut raw = BufReader::with_capacity(1 << 20, f);
        let rerr =
            |e: std::io::Error| Error::input(path, format!("cannot be read: {}", io_text(&e)));
        let mut head = [0u8; MAGIC_LEN];
        let n = read_up_to(&mut raw, &mut head).map_err(rerr)?;
        let gzip = n >= 2 && head[0] == 0x1f && head[1] == 0x8b;
        // The bytes already taken are put back: by seeking for a regular file (which then
        // stays seekable), by chaining them in front of the rest otherwise.
        let raw: Box<dyn BufRead> = if regular {
            raw.seek(SeekFrom::Start(0)).map_err(rerr)?;
            if !gzip {
                let len = raw.get_ref().metadata().map(|m| m.len()).unwrap_or(0);
                let magic = magic_of(&head[..n]);
                return Ok(Input {
                    path: path.to_path_buf(),
                    magic,
                    gzip,
                    empty: n == 0,
                    src: Source::Plain { r: raw, len },
                });
            }
            Box::new(raw)
        } else {
            Box::new(std::io::Cursor::new(head[..n].to_vec()).chain(raw))
        };
        let (stream, head, n): (Box<dyn BufRead>, _, _) = if gzip {
            let mut dec = BufReader::with_capacity(1 << 20, flate2::read::MultiGzDecoder::new(raw));
            let mut head = [0u8; MAGIC_LEN];
            let n = read_up_to(&mut dec, &mut head).map_err(|e| {
                Error::input(path, format!("is a corrupt gzip file ({})", io_text(&e)))
            })?;
            let s = std::io::Cursor::new(head[..n].to_vec()).chain(dec);
            (Box::new(s), head, n)
        } else {
            (raw, head, n)
        };
        Ok(Input {
            path: path.to_path_buf(),
            magic: magic_of(&head[..n]),
            gzip,
            empty: n == 0,
            src: Source::Stream(stream),
        })
    }

    /// The whole (inflated) content as a buffered stream.
    pub fn into_stream(self) -> Box<dyn BufRead> {
        match self.src {
            Source::Plain { r, .. } => Box::new(r),
            Source::Stream(s) => s,
        }
    }
}

fn magic_of(head: &[u8]) -> Magic {
    if head == b"SIMPLE  =" {
        Magic::Fits
    } else {
        Magic::Other
    }
}

fn open_file(path: &Path) -> Result<File> {
    let f = File::open(path)
        .map_err(|e| Error::input(path, format!("cannot be opened: {}", io_text(&e))))?;
    let md = f
        .metadata()
        .map_err(|e| Error::input(path, format!("cannot be read: {}", io_text(&e))))?;
    if md.is_dir() {
        return Err(Error::input(path, "is a directory, not a file"));
    }
    Ok(f)
}

/// An I/O error as lower-case text without the OS error number.
pub fn io_text(e: &std::io::Error) -> String {
    use std::io::ErrorKind::*;
    match e.kind() {
        NotFound => "no such file".to_string(),
        PermissionDenied => "permission denied".to_string(),
        UnexpectedEof => "it ends unexpectedly (truncated)".to_string(),
        _ => {
            let s = e.to_string();
            match s.find(" (os error") {
                Some(i) => s[..i].to_string(),
                None => s,
            }
        }
    }
}

fn read_up_to<R: Read + ?Sized>(r: &mut R, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..]) {
            Ok(0) => break,
            Ok(k) => n += k,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(n)
}

impl FitsReader {
    /// Open a FITS file (plain or gzip, a regular file or a stream). Fails with a clear
    /// message when the content is not FITS.
    pub fn open(path: &Path) -> Result<Self> {
        Ok(Self::from_input(Input::open(path)?))
    }

    /// Read an opened file as FITS.
    pub fn from_input(input: Input) -> Self {
        FitsReader {
            path: input.path,
            gzip: input.gzip,
            src: input.src,
            pos: 0,
            cur_remaining: 0,
            cur_padding: 0,
            cur_label: String::new(),
            next_index: 0,
            ended: false,
        }
    }

    /// The file being read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn err(&self, msg: impl Into<String>) -> Error {
        Error::input(&self.path, msg)
    }

    fn io_err(&self, e: std::io::Error, what: &str) -> Error {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            self.err(format!("is truncated: it ends in the middle of {what}"))
        } else if self.gzip
            && matches!(
                e.kind(),
                std::io::ErrorKind::InvalidInput
                    | std::io::ErrorKind::InvalidData
                    | std::io::ErrorKind::Other
            )
        {
            self.err(format!(
                "is a corrupt gzip file ({}) while reading {what}",
                io_text(&e)
            ))
        } else {
            self.err(format!(
                "cannot be read ({}) while reading {what}",
                io_text(&e)
            ))
        }
    }

    /// Read exactly `buf.len()` bytes; `Ok(false)` on a clean end of stream before the
    /// first byte.
    fn read_block(&mut self, buf: &mut [u8], what: &str) -> Result<bool> {
        let r: &mut dyn Read = match &mut self.src {
            Source::Plain { r, .. } => r,
            Source::Stream(r) => r.as_mut(),
        };
        let n = read_up_to(r, buf).map_err(|e| self.io_err(e, what))?;
        self.pos += n as u64;
        if n == 0 {
            return Ok(false);
        }
        if n < buf.len() {
            return Err(self.err(format!("is truncated: it ends in the middle of {what}")));
        }
        Ok(true)
    }

    fn skip_bytes(&mut self, n: u64, what: &str, lenient_eof: bool) -> Result<()> {
        if n == 0 {
            return Ok(());
        }
        match &mut self.src {
            Source::Plain { r, len } => {
                let avail = len.saturating_sub(self.pos);
                if avail < n {
                    if lenient_eof && avail == 0 {
                        self.pos = *len;
                        self.ended = true;
                        return Ok(());
                    }
                    return Err(Error::input(&self.path, format!("is truncated: it ends in the middle of {what} ({n} bytes needed, {avail} left)")));
                }
                let target = self.pos + n;
                r.seek(SeekFrom::Start(target)).map_err(|e| {
                    Error::input(&self.path, format!("cannot be read ({})", io_text(&e)))
                })?;
                self.pos = target;
                Ok(())
            }
            Source::Stream(r) => {
                let got = std::io::copy(&mut r.as_mut().take(n), &mut std::io::sink());
                let got = match got {
                    Ok(g) => g,
                    Err(e) => return Err(self.io_err(e, what)),
                };
                self.pos += got;
                if got < n {
                    if lenient_eof && got == 0 {
                        self.ended = true;
                        return Ok(());
                    }
                    return Err(self.err(format!("is truncated: it ends in the middle of {what}")));
                }
                Ok(())
            }
        }
    }

    /// Skip whatever is left of the current HDU's data and padding.
    fn finish_current(&mut self) -> Result<()> {
        let rem = self.cur_remaining;
        let pad = self.cur_padding;
        self.cur_remaining = 0;
        self.cur_padding = 0;
        let what = format!("the data of {}", self.cur_label);
        self.skip_bytes(rem, &what, false)?;
        // A file that ends exactly where the last HDU's data end (no padding at all) is
        // tolerated, as some writers omit the final padding; a partial padding is not.
        let what = format!("the padding after {}", self.cur_label);
        self.skip_bytes(pad, &what, true)
    }

    /// Read the next HDU's header, skipping any unread data of the previous one.
    /// `Ok(None)` at the end of the file (or at trailing bytes that are not an extension).
    pub fn next_hdu(&mut self) -> Result<Option<Hdu>> {
        if self.ended {
            return Ok(None);
        }
        self.finish_current()?;
        if self.ended {
            return Ok(None);
        }
        let index = self.next_index;
        let mut cards = Vec::new();
        let mut buf = vec![0u8; BLOCK];
        let mut nblocks = 0usize;
        let header_offset = self.pos;
        loop {
            let what = format!("the header of HDU {index}");
            if !self.read_block(&mut buf, &what)? {
                if nblocks == 0 && index > 0 {
                    self.ended = true;
                    return Ok(None);
                }
                return Err(self.err(format!(
                    "is truncated: the header of HDU {index} has no END card"
                )));
            }
            if nblocks == 0 {
                if index == 0 && &buf[..9] != b"SIMPLE  =" {
                    return Err(self.err("is not a FITS file (it does not start with SIMPLE =)"));
                }
                if index > 0 && &buf[..9] != b"XTENSION=" {
                    // Bytes after the last HDU. Blank or zero fill is tolerated; anything
                    // else means a damaged file. A gzip stream is drained first, so that a
                    // corrupt stream is reported as such (its checksum is at the end).
                    if let (true, Source::Stream(r)) = (self.gzip, &mut self.src) {
                        let limit = MAX_TRAILING_BYTES;
                        match std::io::copy(&mut r.as_mut().take(limit + 1), &mut std::io::sink()) {
                            Err(e) => return Err(self.io_err(e, "the end of the file")),
                            Ok(n) if n > limit => {
                                self.ended = true;
                                return Err(self.err(format!(
                                    "is corrupt: more than {} MB follow its last HDU (HDU {})",
                                    limit >> 20,
                                    index - 1
                                )));
                            }
                            Ok(_) => {}
                        }
                    }
                    self.ended = true;
                    if buf.iter().all(|&b| b == 0 || b == b' ') {
                        return Ok(None);
                    }
                    return Err(self.err(format!(
                        "is corrupt: the bytes after HDU {} are not a FITS extension header",
                        index - 1
                    )));
                }
            }
            nblocks += 1;
            if nblocks > MAX_HEADER_BLOCKS {
                return Err(self.err(format!(
                    "has a corrupt header in HDU {index}: no END card within {} cards",
                    MAX_HEADER_BLOCKS * BLOCK / CARD
                )));
            }
            let mut end = false;
            for c in buf.chunks(CARD) {
                // Header text must be printable ASCII; stray bytes (seen in the comments of
                // some files) are read as '?' rather than refusing the file.
                let s: String = c
                    .iter()
                    .map(|&b| {
                        if (0x20..=0x7e).contains(&b) {
                            b as char
                        } else {
                            '?'
                        }
                    })
                    .collect();
                let s = s.as_str();
                if s.starts_with("END     ") || s.trim_end() == "END" {
                    end = true;
                    break;
                }
                cards.push(parse_card(s));
            }
            if end {
                break;
            }
        }
        merge_continue(&mut cards);
        let hdu = self.decode_header(index, cards, header_offset + (nblocks * BLOCK) as u64)?;
        let bytes = hdu.data_bytes().ok_or_else(|| {
            self.err(format!(
                "{} declares a data size that overflows 64 bits",
                hdu.label()
            ))
        })?;
        if let Source::Plain { len, .. } = &self.src {
            let left = len.saturating_sub(self.pos);
            if bytes > left {
                return Err(self.err(format!(
                    "is truncated: {} declares {bytes} bytes of data but only {left} remain in the file",
                    hdu.label()
                )));
            }
        }
        self.cur_remaining = bytes;
        self.cur_label = hdu.label();
        self.cur_padding = (BLOCK as u64 - bytes % BLOCK as u64) % BLOCK as u64;
        self.next_index += 1;
        Ok(Some(hdu))
    }

    fn decode_header(&self, index: usize, cards: Vec<Card>, data_offset: u64) -> Result<Hdu> {
        let find = |k: &str| {
            cards
                .iter()
                .find(|c| c.key == k)
                .and_then(|c| c.value.clone())
        };
        let label = |ext: &Option<String>| match ext {
            Some(n) => format!("HDU {index} ({n})"),
            None if index == 0 => "the primary HDU".to_string(),
            None => format!("HDU {index}"),
        };
        let extname = find("EXTNAME").and_then(|v| v.as_str().map(|s| s.trim().to_uppercase()));
        let lab = label(&extname);
        let xtension = if index == 0 {
            None
        } else {
            Some(
                find("XTENSION")
                    .and_then(|v| v.as_str().map(|s| s.trim().to_uppercase()))
                    .unwrap_or_default(),
            )
        };
        let bitpix = find("BITPIX")
            .and_then(|v| v.as_i64())
            .ok_or_else(|| self.err(format!("{lab} has no valid BITPIX keyword")))?;
        if ![8, 16, 32, 64, -32, -64].contains(&bitpix) {
            return Err(self.err(format!("{lab} has an invalid BITPIX = {bitpix}")));
        }
        let naxis = find("NAXIS")
            .and_then(|v| v.as_i64())
            .ok_or_else(|| self.err(format!("{lab} has no valid NAXIS keyword")))?;
        if !(0..=999).contains(&naxis) {
            return Err(self.err(format!("{lab} has an invalid NAXIS = {naxis}")));
        }
        let mut naxes = Vec::with_capacity(naxis as usize);
        for i in 1..=naxis {
            let k = format!("NAXIS{i}");
            let v = find(&k).and_then(|v| v.as_i64()).ok_or_else(|| {
                self.err(format!(
                    "{lab} has NAXIS = {naxis} but no valid {k} keyword"
                ))
            })?;
            if v < 0 {
                return Err(self.err(format!("{lab} has a negative axis length {k} = {v}")));
            }
            naxes.push(v as usize);
        }
        let pcount = find("PCOUNT").and_then(|v| v.as_i64()).unwrap_or(0);
        let gcount = find("GCOUNT").and_then(|v| v.as_i64()).unwrap_or(1);
        if pcount < 0 || gcount < 0 {
            return Err(self.err(format!("{lab} has a negative PCOUNT or GCOUNT")));
        }
        Ok(Hdu {
            index,
            xtension,
            extname,
            bitpix,
            naxes,
            pcount: pcount as u64,
            gcount: gcount as u64,
            cards,
            data_offset,
        })
    }

    /// Read the next `out.len()` values of the current image HDU as f64 (BSCALE/BZERO
    /// applied; integer BLANK values become NaN). Call repeatedly to read an image in
    /// chunks (e.g. plane by plane).
    pub fn read_f64(&mut self, hdu: &Hdu, out: &mut [f64]) -> Result<()> {
        let scale = hdu.get_f64("BSCALE").unwrap_or(1.0);
        let zero = hdu.get_f64("BZERO").unwrap_or(0.0);
        let blank = if hdu.bitpix > 0 {
            hdu.get_i64("BLANK")
        } else {
            None
        };
        let ident = scale == 1.0 && zero == 0.0;
        self.read_raw(hdu, out.len(), |i, raw| {
            out[i] = match raw {
                Raw::I(v) => {
                    if blank == Some(v) {
                        f64::NAN
                    } else if ident {
                        v as f64
                    } else {
                        zero + scale * v as f64
                    }
                }
                Raw::F(v) => {
                    if ident {
                        v
                    } else {
                        zero + scale * v
                    }
                }
            }
        })
    }

    /// Read the next `out.len()` values as f32 (via f64, so that BSCALE/BZERO apply).
    pub fn read_f32(&mut self, hdu: &Hdu, out: &mut [f32]) -> Result<()> {
        if hdu.bitpix == -32 && hdu.get("BSCALE").is_none() && hdu.get("BZERO").is_none() {
            return self.read_raw(hdu, out.len(), |i, raw| {
                if let Raw::F(v) = raw {
                    out[i] = v as f32
                }
            });
        }
        let mut tmp = vec![0.0f64; out.len()];
        self.read_f64(hdu, &mut tmp)?;
        for (o, t) in out.iter_mut().zip(tmp) {
            *o = t as f32;
        }
        Ok(())
    }

    /// Read the next `out.len()` values of an integer image as i64 (BZERO applied, e.g.
    /// unsigned 32-bit masks stored with BZERO = 2147483648). Float images are refused.
    pub fn read_i64(&mut self, hdu: &Hdu, out: &mut [i64]) -> Result<()> {
        if hdu.bitpix < 0 {
            return Err(self.err(format!(
                "{} should hold integers but has floating-point BITPIX = {}",
                hdu.label(),
                hdu.bitpix
            )));
        }
        let zero = hdu.get_f64("BZERO").unwrap_or(0.0);
        let scale = hdu.get_f64("BSCALE").unwrap_or(1.0);
        if scale != 1.0 || zero.fract() != 0.0 {
            return Err(self.err(format!(
                "{} is an integer image with a non-integer BSCALE/BZERO",
                hdu.label()
            )));
        }
        let z = zero as i64;
        self.read_raw(hdu, out.len(), |i, raw| {
            if let Raw::I(v) = raw {
                out[i] = v.wrapping_add(z)
            }
        })
    }

    fn read_raw(&mut self, hdu: &Hdu, n: usize, mut put: impl FnMut(usize, Raw)) -> Result<()> {
        let bpv = hdu.bitpix.unsigned_abs() as usize / 8;
        let need = (n * bpv) as u64;
        if need > self.cur_remaining {
            return Err(self.err(format!(
                "{}: attempt to read past the end of its data",
                hdu.label()
            )));
        }
        let what = format!("the data of {}", hdu.label());
        let chunk_vals = (1usize << 20) / bpv;
        let mut buf = vec![0u8; chunk_vals.min(n.max(1)) * bpv];
        let mut done = 0usize;
        while done < n {
            let k = chunk_vals.min(n - done);
            let b = &mut buf[..k * bpv];
            let r: &mut dyn Read = match &mut self.src {
                Source::Plain { r, .. } => r,
                Source::Stream(r) => r.as_mut(),
            };
            if let Err(e) = r.read_exact(b) {
                return Err(self.io_err(e, &what));
            }
            self.pos += b.len() as u64;
            self.cur_remaining -= b.len() as u64;
            match hdu.bitpix {
                8 => b
                    .iter()
                    .enumerate()
                    .for_each(|(i, &v)| put(done + i, Raw::I(v as i64))),
                16 => b.chunks_exact(2).enumerate().for_each(|(i, c)| {
                    put(done + i, Raw::I(i16::from_be_bytes([c[0], c[1]]) as i64))
                }),
                32 => b.chunks_exact(4).enumerate().for_each(|(i, c)| {
                    put(
                        done + i,
                        Raw::I(i32::from_be_bytes(c.try_into().unwrap()) as i64),
                    )
                }),
                64 => b.chunks_exact(8).enumerate().for_each(|(i, c)| {
                    put(done + i, Raw::I(i64::from_be_bytes(c.try_into().unwrap())))
                }),
                -32 => b.chunks_exact(4).enumerate().for_each(|(i, c)| {
                    put(
                        done + i,
                        Raw::F(f32::from_be_bytes(c.try_into().unwrap()) as f64),
                    )
                }),
                -64 => b.chunks_exact(8).enumerate().for_each(|(i, c)| {
                    put(done + i, Raw::F(f64::from_be_bytes(c.try_into().unwrap())))
                }),
                _ => unreachable!("BITPIX validated in decode_header"),
            }
            done += k;
        }
        Ok(())
    }
}

#[derive(Clone, Copy)]
enum Raw {
    I(i64),
    F(f64),
}

/// Parse one 80-character card.
fn parse_card(s: &str) -> Card {
    let key = s[..8].trim_end().to_uppercase();
    let rest = &s[8..];
    if key == "COMMENT" || key == "HISTORY" || key.is_empty() || !rest.starts_with("= ") {
        if key == "CONTINUE" {
            // Long-string continuation: value without the indicator.
            let (v, c) = parse_value(rest.trim_start());
            return Card {
                key,
                value: Some(v),
                comment: c,
            };
        }
        return Card {
            key,
            value: None,
            comment: rest.trim().to_string(),
        };
    }
    let (value, comment) = parse_value(&rest[2..]);
    Card {
        key,
        value: Some(value),
        comment,
    }
}

/// Parse a value field (after `= `): returns the value and the comment.
fn parse_value(field: &str) -> (Value, String) {
    let t = field.trim_start();
    if let Some(body) = t.strip_prefix('\'') {
        let mut out = String::new();
        let mut chars = body.chars().peekable();
        let mut closed = false;
        while let Some(c) = chars.next() {
            if c == '\'' {
                if chars.peek() == Some(&'\'') {
                    out.push('\'');
                    chars.next();
                } else {
                    closed = true;
                    break;
                }
            } else {
                out.push(c);
            }
        }
        let after: String = chars.collect();
        let comment = after
            .find('/')
            .map(|i| after[i + 1..].trim().to_string())
            .unwrap_or_default();
        if !closed {
            return (Value::Undefined, comment);
        }
        return (Value::Str(out.trim_end().to_string()), comment);
    }
    let (v, comment) = match t.find('/') {
        Some(i) => (t[..i].trim(), t[i + 1..].trim().to_string()),
        None => (t.trim(), String::new()),
    };
    let value = if v.is_empty() {
        Value::Undefined
    } else if v == "T" {
        Value::Logical(true)
    } else if v == "F" {
        Value::Logical(false)
    } else if let Ok(i) = v.parse::<i64>() {
        Value::Int(i)
    } else if let Ok(f) = v.replace(['D', 'd'], "E").parse::<f64>() {
        Value::Float(f)
    } else {
        Value::Undefined
    };
    (value, comment)
}

/// Join `CONTINUE` cards onto the preceding long string (OGIP long-string convention).
fn merge_continue(cards: &mut Vec<Card>) {
    let mut out: Vec<Card> = Vec::with_capacity(cards.len());
    for c in cards.drain(..) {
        if c.key == "CONTINUE" {
            if let Some(Card {
                value: Some(Value::Str(prev)),
                ..
            }) = out.last_mut()
            {
                if prev.ends_with('&') {
                    prev.pop();
                    if let Some(Value::Str(s)) = &c.value {
                        prev.push_str(s);
                    }
                    continue;
                }
            }
        }
        out.push(c);
    }
    *cards = out;
}

// ---------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------

/// Format a card as exactly 80 characters (fixed format: values right-justified to
/// column 30, strings left-justified from column 11 and padded to 8 characters).
pub fn format_card(c: &Card) -> String {
    let mut s = String::with_capacity(CARD);
    let key: String = c.key.chars().take(8).collect();
    match &c.value {
        None => {
            s.push_str(&format!("{key:<8}"));
            s.push_str(&c.comment);
        }
        Some(v) => {
            s.push_str(&format!("{key:<8}= "));
            let text = match v {
                Value::Logical(b) => format!("{:>20}", if *b { "T" } else { "F" }),
                Value::Int(i) => format!("{i:>20}"),
                Value::Float(f) => format!("{:>20}", format_float(*f)),
                Value::Str(st) => {
                    let esc = st.replace('\'', "''");
                    format!("'{esc:<8}'")
                }
                Value::Undefined => " ".repeat(20),
            };
            s.push_str(&text);
            if !c.comment.is_empty() {
                s.push_str(" / ");
                s.push_str(&c.comment);
            }
        }
    }
    let mut s: String = s
        .chars()
        .filter(|ch| (' '..='~').contains(ch))
        .take(CARD)
        .collect();
    while s.len() < CARD {
        s.push(' ');
    }
    s
}

/// The shortest text that reads back as exactly `f` (FITS real: mantissa with a decimal
/// point, upper-case `E` exponent). Non-finite values cannot be written to headers; callers
/// skip them.
pub fn format_float(f: f64) -> String {
    let plain = format!("{f:?}");
    if plain.len() <= 20 && !plain.contains('e') && plain.contains('.') {
        return plain;
    }
    let e = format!("{f:E}");
    let (m, x) = e.split_once('E').unwrap_or((&e, "0"));
    let m = if m.contains('.') {
        m.to_string()
    } else {
        format!("{m}.0")
    };
    format!("{m}E{x}")
}

/// Writes FITS HDUs sequentially. Data are written big-endian and padded to full blocks.
pub struct FitsWriter<W: Write> {
    w: W,
    /// Bytes of the current HDU's data still expected.
    expect: u64,
    written: u64,
    hdus: usize,
}

/// Element type of an image to write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bitpix {
    I32,
    F32,
    F64,
}

impl Bitpix {
    fn code(self) -> i64 {
        match self {
            Bitpix::I32 => 32,
            Bitpix::F32 => -32,
            Bitpix::F64 => -64,
        }
    }
    fn bytes(self) -> u64 {
        match self {
            Bitpix::I32 | Bitpix::F32 => 4,
            Bitpix::F64 => 8,
        }
    }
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

    /// Start an image HDU: writes the mandatory cards (SIMPLE or XTENSION, BITPIX, NAXIS,
    /// NAXISn, EXTEND / PCOUNT, GCOUNT), then `extra`, then END. `naxes` in FITS order
    /// (NAXIS1 first); empty for a header-only HDU. The data must follow with
    /// [`Self::write_f32`] etc. totalling the product of `naxes` values.
    pub fn begin_image(
        &mut self,
        bitpix: Bitpix,
        naxes: &[usize],
        extra: &[Card],
    ) -> std::io::Result<()> {
        if self.expect != 0 {
            return Err(std::io::Error::other("previous HDU's data incomplete"));
        }
        self.pad_data()?;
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
        let mut text = String::new();
        for c in &cards {
            if let Some(Value::Float(f)) = c.value {
                if !f.is_finite() {
                    continue;
                }
            }
            text.push_str(&format_card(c));
        }
        text.push_str(&format!("{:<80}", "END"));
        while text.len() % BLOCK != 0 {
            text.push(' ');
        }
        self.w.write_all(text.as_bytes())?;
        self.hdus += 1;
        self.expect = if naxes.is_empty() {
            0
        } else {
            naxes.iter().map(|&n| n as u64).product::<u64>() * bitpix.bytes()
        };
        self.written = 0;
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

    pub fn write_f32(&mut self, data: &[f32]) -> std::io::Result<()> {
        self.take(data.len() as u64 * 4)?;
        let mut buf = Vec::with_capacity(data.len() * 4);
        for v in data {
            buf.extend_from_slice(&v.to_be_bytes());
        }
        self.w.write_all(&buf)
    }

    pub fn write_f64(&mut self, data: &[f64]) -> std::io::Result<()> {
        self.take(data.len() as u64 * 8)?;
        let mut buf = Vec::with_capacity(data.len() * 8);
        for v in data {
            buf.extend_from_slice(&v.to_be_bytes());
        }
        self.w.write_all(&buf)
    }

    pub fn write_i32(&mut self, data: &[i32]) -> std::io::Result<()> {
        self.take(data.len() as u64 * 4)?;
        let mut buf = Vec::with_capacity(data.len() * 4);
        for v in data {
            buf.extend_from_slice(&v.to_be_bytes());
        }
        self.w.write_all(&buf)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cards_parse_and_format_round_trip() {
        let c = parse_card(&format!(
            "{:<80}",
            "EXTNAME = 'FLUX    '           / extension name"
        ));
        assert_eq!(c.key, "EXTNAME");
        assert_eq!(c.value, Some(Value::Str("FLUX".into())));
        assert_eq!(c.comment, "extension name");
        let c = parse_card(&format!("{:<80}", "CRVAL1  =   3.5595000044968375D0"));
        assert_eq!(c.value, Some(Value::Float(3.5595000044968375)));
        let c = parse_card(&format!("{:<80}", "OBJECT  = 'it''s / here'  / c"));
        assert_eq!(c.value, Some(Value::Str("it's / here".into())));
        for f in [1e-17, 3621.59598486, 0.0001, -2.5, 1.0, 6.02e23, 5e-324] {
            let s = format_card(&Card::new("X", Value::Float(f), ""));
            assert_eq!(s.len(), 80);
            assert_eq!(parse_card(&s).value, Some(Value::Float(f)), "{s}");
        }
        let s = format_card(&Card::new("N", Value::Int(-42), "x"));
        assert_eq!(&s[..30], "N       =                  -42");
        assert_eq!(parse_card(&s).value, Some(Value::Int(-42)));
    }
}
