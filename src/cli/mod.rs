//! One file per subcommand: its clap arguments and a `run` that calls the library.
pub mod bench;
pub mod common;
pub mod demo;
pub mod fit;
pub mod info;
pub mod map;
pub mod pair;
pub mod redshift;
pub mod simulate;
pub mod survey;
pub mod validate;
pub mod validate_global;
