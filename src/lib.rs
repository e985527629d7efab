//! velmap: template-free stellar velocity maps from integral-field spectroscopy cubes.
pub mod bench;
pub mod consts;
pub mod cube;
pub mod error;
pub mod global;
pub mod mock;
pub mod output;
pub mod progress;
pub mod smooth;
pub mod spectrum;
pub mod technique;
pub mod validate;
pub mod xcorr;

pub use cube::{Cube, CubeKind, Spectrum};
pub use error::{Error, Result};
pub use output::OutputSet;
