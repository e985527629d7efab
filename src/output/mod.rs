//! Everything velmap writes: the atomic output set, maps FITS, JSON summaries, CSV, figures.
pub mod figures;
pub mod files;
pub mod images;
pub mod local;
pub mod maps;
pub mod pairs;
pub mod pdf;
pub mod plot;
pub mod posterior;
pub mod sky;
pub mod summary;

pub use files::OutputSet;
