//! The command line, top layer of the library: one file per subcommand, its clap arguments
//! and a `run` that calls the library. The `velmap` binary dispatches to these; the Python
//! package parses its keyword options with the same clap arguments (same names, defaults
//! and documentation).
pub mod bench;
pub mod common;
pub mod demo;
pub mod fit;
pub mod info;
pub mod map;
pub mod pair;
pub mod redshift;
pub mod simulate;
pub mod validate;
pub mod validate_global;
