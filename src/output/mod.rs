//! Everything velmap writes: the atomic output set, maps FITS, JSON summaries, CSV, figures.
pub mod files;

pub use files::OutputSet;
