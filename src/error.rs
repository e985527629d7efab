//! The one error type of the library.
//!
//! Every failure a user can cause (a bad file, a bad argument) is an [`Error`] whose
//! `Display` is one sentence that names the file or option and the problem. The CLI prints
//! it and exits with code 2; nothing panics on bad input.

use std::path::{Path, PathBuf};

/// Errors that velmap reports to its user.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file that could not be read or is not what it claims to be.
    #[error("{path}: {msg}")]
    Input { path: PathBuf, msg: String },
    /// A bad option, configuration value or combination of them.
    #[error("{0}")]
    Config(String),
    /// An output that could not be written.
    #[error("{path}: cannot write: {msg}")]
    Output { path: PathBuf, msg: String },
    /// The data were read but the method cannot proceed (e.g. no usable spaxel).
    #[error("{0}")]
    Data(String),
    /// The caller stopped the computation (Ctrl-C in Python, through
    /// [`crate::progress::Progress::cancelled`]); nothing was written.
    #[error("interrupted")]
    Interrupted,
}

impl Error {
    /// An input-file error for `path`.
    pub fn input(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        Error::Input {
            path: path.as_ref().to_path_buf(),
            msg: msg.into(),
        }
    }
    /// An output-file error for `path`.
    pub fn output(path: impl AsRef<Path>, msg: impl Into<String>) -> Self {
        Error::Output {
            path: path.as_ref().to_path_buf(),
            msg: msg.into(),
        }
    }
    /// A configuration error.
    pub fn config(msg: impl Into<String>) -> Self {
        Error::Config(msg.into())
    }
    /// A data error.
    pub fn data(msg: impl Into<String>) -> Self {
        Error::Data(msg.into())
    }
}

/// The library's result type.
pub type Result<T, E = Error> = std::result::Result<T, E>;
