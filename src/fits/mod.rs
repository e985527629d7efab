//! velmap's own FITS reader and writer, the one path for every FITS file velmap reads or
//! writes (cubes, spectra, templates, `maps.fits`, `posterior.fits`, `draws.fits`, mock
//! truth, the survey table).
//!
//! The bottom of the crate: it imports nothing of velmap but [`crate::error`], so that
//! `cube`, `output` and `survey` can all use it without depending on one another.
//!
//! - [`card`]: header values, cards and their 80-column text (`CONTINUE` long strings);
//! - [`table`]: binary-table column formats (`TFORMn`) and column values;
//! - [`read`]: the sequential reader (plain or gzip files, pipes), images and tables;
//! - [`write`]: the sequential writer of image and binary-table HDUs.
//!
//! Standard: FITS 4.0 (<https://fits.gsfc.nasa.gov/fits_standard.html>): 2880-byte blocks,
//! headers padded with spaces, data padded with zeros, big-endian numbers.

pub mod card;
pub mod read;
pub mod table;
pub mod write;

pub use card::{format_card, format_float, Card, Value};
pub use read::{io_text, read_file, FitsReader, Hdu, HduData, Input, Magic, Pixels};
pub use table::{Column, ColumnFormat, ColumnValues};
pub use write::{BigEndian, Bitpix, ColumnSpec, FitsWriter};

/// FITS block size, bytes.
pub const BLOCK: usize = 2880;
/// Card length, bytes.
pub const CARD: usize = 80;
/// The largest header velmap accepts, in blocks (36 cards each): 1000 blocks = 36000 cards.
/// Real MaNGA and MUSE headers have a few hundred cards; a header without END within this
/// limit is treated as corrupt rather than read forever.
pub const MAX_HEADER_BLOCKS: usize = 1000;
/// The most bytes a gzip-compressed FITS file may inflate to after its last HDU (blank or
/// zero fill) before it is refused as corrupt: 16 MiB. Real files have at most a block.
pub const MAX_TRAILING_BYTES: u64 = 16 << 20;
