//! Everything velmap writes: the atomic output set, maps FITS, JSON summaries, CSV, figures.
pub mod files;
pub mod images;
pub mod maps;

pub use files::OutputSet;
