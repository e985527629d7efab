//! Reading FITS files sequentially: [`Input`] (detect FITS and gzip by content),
//! [`FitsReader`] (headers one HDU at a time as [`Hdu`], image data in chunks, binary
//! tables as columns) and [`read_file`] (a whole small file in memory, for products and tests).
//!
//! Why not cfitsio: reading sequentially from a (possibly gzip-compressed) stream lets
//! the cube readers scatter a cube plane by plane into spaxel-major storage without ever
//! holding a second copy of it, and lets every failure be reported as one sentence naming
//! the file, HDU and problem.
//!
//! Supported: headers of 2880-byte blocks of 80-character cards; image data of any BITPIX
//! (8, 16, 32, 64, -32, -64), big-endian, with BSCALE/BZERO and BLANK; binary tables of
//! scalar or fixed-repeat columns (`L B I J K E D A`, see [`super::table`]); other HDUs
//! (ASCII tables, random groups) are skipped by their declared size; whole-file gzip
//! (`.fits.gz`, detected by its magic bytes, not the name). Tile-compressed images
//! (`ZIMAGE = T`) are refused by the cube reader with a message saying so.

use super::card::{merge_continue, parse_card, Card, Value};
use super::table::{decode_cell, empty_values, Column, ColumnFormat};
use super::{BLOCK, CARD, MAX_HEADER_BLOCKS, MAX_TRAILING_BYTES};
use crate::error::{Error, Result};
use std::fs::File;
use std::io::{BufRead, BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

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
        let dec = Decoder::float(hdu);
        self.read_decoded(hdu, dec.width(), out, |b, o| dec.decode_f64(b, o))
    }

    /// Read the next `out.len()` values as f32 (via f64, so that BSCALE/BZERO apply).
    pub fn read_f32(&mut self, hdu: &Hdu, out: &mut [f32]) -> Result<()> {
        if hdu.bitpix == -32 && hdu.get("BSCALE").is_none() && hdu.get("BZERO").is_none() {
            return self.read_decoded(hdu, 4, out, |b, o| fill(b, o, f32::from_be_bytes));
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
        let dec = self.int_decoder(hdu)?;
        self.read_decoded(hdu, dec.width(), out, |b, o| dec.decode_i64(b, o))
    }

    /// The decoding of [`Self::read_i64`] for `hdu`: refuses a floating-point image and a
    /// non-integer BSCALE/BZERO.
    pub fn int_decoder(&self, hdu: &Hdu) -> Result<IntDecoder> {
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
        Ok(IntDecoder {
            bitpix: hdu.bitpix,
            zero: zero as i64,
        })
    }

    /// Refuse to read `n` more bytes than the current HDU's data have left.
    fn check_remaining(&self, hdu: &Hdu, n: u64) -> Result<()> {
        if n > self.cur_remaining {
            return Err(self.err(format!(
                "{}: attempt to read past the end of its data",
                hdu.label()
            )));
        }
        Ok(())
    }

    /// Read the next `buf.len()` bytes of the current HDU's data as stored (big-endian),
    /// to be decoded with a [`Decoder`] or an [`IntDecoder`].
    pub fn read_data(&mut self, hdu: &Hdu, buf: &mut [u8]) -> Result<()> {
        self.check_remaining(hdu, buf.len() as u64)?;
        let r: &mut dyn Read = match &mut self.src {
            Source::Plain { r, .. } => r,
            Source::Stream(r) => r.as_mut(),
        };
        if let Err(e) = r.read_exact(buf) {
            return Err(self.io_err(e, &format!("the data of {}", hdu.label())));
        }
        self.pos += buf.len() as u64;
        self.cur_remaining -= buf.len() as u64;
        Ok(())
    }

    /// Read the next `out.len()` values of `width` bytes each, in chunks of about 1 MiB,
    /// turning each chunk's bytes into values with `decode`.
    fn read_decoded<T>(
        &mut self,
        hdu: &Hdu,
        width: usize,
        out: &mut [T],
        decode: impl Fn(&[u8], &mut [T]),
    ) -> Result<()> {
        self.check_remaining(hdu, (out.len() * width) as u64)?;
        let chunk_vals = (1usize << 20) / width;
        let mut buf = vec![0u8; chunk_vals.min(out.len().max(1)) * width];
        for o in out.chunks_mut(chunk_vals) {
            let b = &mut buf[..o.len() * width];
            self.read_data(hdu, b)?;
            decode(b, o);
        }
        Ok(())
    }
}

/// Fill `out` with the values of the consecutive `K`-byte groups of `bytes`, by `f`.
fn fill<const K: usize, T>(bytes: &[u8], out: &mut [T], f: impl Fn([u8; K]) -> T) {
    for (o, c) in out.iter_mut().zip(bytes.chunks_exact(K)) {
        *o = f(c.try_into().unwrap());
    }
}

/// The decoding of [`FitsReader::read_f64`] for one image HDU: its BITPIX, BSCALE/BZERO
/// applied, integer BLANK values made NaN. Apart from the reader, so that data bytes read
/// with [`FitsReader::read_data`] can be decoded on several threads.
#[derive(Debug, Clone, Copy)]
pub struct Decoder {
    bitpix: i64,
    scale: f64,
    zero: f64,
    /// The integer value of an undefined pixel (integer images only).
    blank: Option<i64>,
}

impl Decoder {
    /// The decoding of `hdu`'s data.
    pub fn float(hdu: &Hdu) -> Decoder {
        Decoder {
            bitpix: hdu.bitpix,
            scale: hdu.get_f64("BSCALE").unwrap_or(1.0),
            zero: hdu.get_f64("BZERO").unwrap_or(0.0),
            blank: if hdu.bitpix > 0 {
                hdu.get_i64("BLANK")
            } else {
                None
            },
        }
    }

    /// Bytes one stored value takes.
    pub fn width(&self) -> usize {
        self.bitpix.unsigned_abs() as usize / 8
    }

    /// Decode the values stored in `bytes` ([`Self::width`] bytes each) into `out`.
    pub fn decode_f64(&self, bytes: &[u8], out: &mut [f64]) {
        let (scale, zero, blank) = (self.scale, self.zero, self.blank);
        let ident = scale == 1.0 && zero == 0.0;
        let int = |v: i64| {
            if blank == Some(v) {
                f64::NAN
            } else if ident {
                v as f64
            } else {
                zero + scale * v as f64
            }
        };
        let float = |v: f64| if ident { v } else { zero + scale * v };
        match self.bitpix {
            8 => fill(bytes, out, |b: [u8; 1]| int(b[0] as i64)),
            16 => fill(bytes, out, |b| int(i16::from_be_bytes(b) as i64)),
            32 => fill(bytes, out, |b| int(i32::from_be_bytes(b) as i64)),
            64 => fill(bytes, out, |b| int(i64::from_be_bytes(b))),
            -32 => fill(bytes, out, |b| float(f32::from_be_bytes(b) as f64)),
            -64 => fill(bytes, out, |b| float(f64::from_be_bytes(b))),
            _ => unreachable!("BITPIX validated in decode_header"),
        }
    }
}

/// The decoding of [`FitsReader::read_i64`] for one integer image HDU (BZERO added), made
/// by [`FitsReader::int_decoder`].
#[derive(Debug, Clone, Copy)]
pub struct IntDecoder {
    bitpix: i64,
    zero: i64,
}

impl IntDecoder {
    /// Bytes one stored value takes.
    pub fn width(&self) -> usize {
        self.bitpix.unsigned_abs() as usize / 8
    }

    /// Decode the values stored in `bytes` ([`Self::width`] bytes each) into `out`.
    pub fn decode_i64(&self, bytes: &[u8], out: &mut [i64]) {
        let z = self.zero;
        match self.bitpix {
            8 => fill(bytes, out, |b: [u8; 1]| (b[0] as i64).wrapping_add(z)),
            16 => fill(bytes, out, |b| {
                (i16::from_be_bytes(b) as i64).wrapping_add(z)
            }),
            32 => fill(bytes, out, |b| {
                (i32::from_be_bytes(b) as i64).wrapping_add(z)
            }),
            64 => fill(bytes, out, |b| i64::from_be_bytes(b).wrapping_add(z)),
            _ => unreachable!("int_decoder refuses floating-point BITPIX"),
        }
    }
}

/// The raw values of an image HDU in its own type (no BSCALE/BZERO applied), FITS order
/// (NAXIS1 fastest).
#[derive(Debug, Clone, PartialEq)]
pub enum Pixels {
    U8(Vec<u8>),
    I16(Vec<i16>),
    I32(Vec<i32>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl Pixels {
    /// Number of values.
    pub fn len(&self) -> usize {
        match self {
            Pixels::U8(v) => v.len(),
            Pixels::I16(v) => v.len(),
            Pixels::I32(v) => v.len(),
            Pixels::I64(v) => v.len(),
            Pixels::F32(v) => v.len(),
            Pixels::F64(v) => v.len(),
        }
    }
    /// True when there is no value.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The data of one HDU read by [`read_file`].
#[derive(Debug, Clone, PartialEq)]
pub enum HduData {
    /// A header-only HDU (NAXIS = 0).
    None,
    /// An image (primary or IMAGE extension).
    Image(Pixels),
    /// A binary table, column by column.
    Table(Vec<Column>),
    /// Another kind of HDU (ASCII table, random groups), skipped.
    Skipped,
}

/// Read a whole (small) FITS file into memory: every HDU's header and data. For velmap's
/// own products and for tests; the cube readers stream instead.
pub fn read_file(path: &Path) -> Result<Vec<(Hdu, HduData)>> {
    let mut r = FitsReader::open(path)?;
    let mut out = Vec::new();
    while let Some(h) = r.next_hdu()? {
        let data = match h.xtension.as_deref() {
            Some("BINTABLE") => HduData::Table(r.read_table(&h)?),
            None | Some("IMAGE") if h.n_elements() == 0 => HduData::None,
            None | Some("IMAGE") => HduData::Image(r.read_pixels(&h)?),
            _ => HduData::Skipped,
        };
        out.push((h, data));
    }
    Ok(out)
}

impl FitsReader {
    /// Read the next `n` bytes of the current HDU's data.
    fn read_bytes(&mut self, hdu: &Hdu, n: u64) -> Result<Vec<u8>> {
        self.check_remaining(hdu, n)?;
        let mut buf = vec![0u8; n as usize];
        self.read_data(hdu, &mut buf)?;
        Ok(buf)
    }

    /// Read the whole data of the current image HDU in its own type (no scaling).
    pub fn read_pixels(&mut self, hdu: &Hdu) -> Result<Pixels> {
        if !hdu.is_image() {
            return Err(self.err(format!("{} is not an image", hdu.label())));
        }
        let n = hdu.n_elements();
        let b = self.read_bytes(hdu, n * (hdu.bitpix.unsigned_abs() / 8))?;
        fn be<const K: usize, T>(b: &[u8], f: fn([u8; K]) -> T) -> Vec<T> {
            b.chunks_exact(K)
                .map(|c| f(c.try_into().unwrap()))
                .collect()
        }
        Ok(match hdu.bitpix {
            8 => Pixels::U8(b),
            16 => Pixels::I16(be(&b, i16::from_be_bytes)),
            32 => Pixels::I32(be(&b, i32::from_be_bytes)),
            64 => Pixels::I64(be(&b, i64::from_be_bytes)),
            -32 => Pixels::F32(be(&b, f32::from_be_bytes)),
            -64 => Pixels::F64(be(&b, f64::from_be_bytes)),
            _ => unreachable!("BITPIX validated in decode_header"),
        })
    }

    /// Read the current HDU as a binary table: every column (`TTYPEn`, `TUNITn`,
    /// `TFORMn`) with its values. Refuses formats it does not support and a row width
    /// (`NAXIS1`) that disagrees with the columns.
    pub fn read_table(&mut self, hdu: &Hdu) -> Result<Vec<Column>> {
        let lab = hdu.label();
        if hdu.xtension.as_deref() != Some("BINTABLE") || hdu.naxes.len() != 2 || hdu.bitpix != 8 {
            return Err(self.err(format!("{lab} is not a binary table")));
        }
        let (row_bytes, nrows) = (hdu.naxes[0], hdu.naxes[1]);
        let nfields = hdu
            .get_i64("TFIELDS")
            .filter(|&n| (0..=999).contains(&n))
            .ok_or_else(|| self.err(format!("{lab} has no valid TFIELDS keyword")))?;
        let mut cols = Vec::with_capacity(nfields as usize);
        let mut width = 0usize;
        for k in 1..=nfields {
            let tform = hdu.get_str(&format!("TFORM{k}")).unwrap_or("");
            let format = ColumnFormat::parse(tform).ok_or_else(|| {
                self.err(format!(
                    "{lab}: column {k} has an unsupported TFORM{k} = '{tform}'"
                ))
            })?;
            width += format.width();
            cols.push(Column {
                name: hdu.get_str(&format!("TTYPE{k}")).unwrap_or("").to_string(),
                unit: hdu.get_str(&format!("TUNIT{k}")).map(str::to_string),
                format,
                values: empty_values(&format),
            });
        }
        if width != row_bytes {
            return Err(self.err(format!(
                "{lab}: its columns take {width} bytes a row but NAXIS1 = {row_bytes}"
            )));
        }
        let bytes = self.read_bytes(hdu, (row_bytes * nrows) as u64)?;
        for row in bytes.chunks_exact(row_bytes.max(1)).take(nrows) {
            let mut at = 0;
            for c in cols.iter_mut() {
                let w = c.format.width();
                decode_cell(&c.format, &row[at..at + w], &mut c.values);
                at += w;
            }
        }
        Ok(cols)
    }
}
