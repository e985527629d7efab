//! velmap: template-free stellar velocity maps from integral-field spectroscopy cubes.
pub mod consts;
pub mod cube;
pub mod error;
pub mod output;

pub use cube::{Cube, CubeKind, Spectrum};
pub use error::{Error, Result};
pub use output::OutputSet;
