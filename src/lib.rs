//! velmap: template-free stellar velocity maps from integral-field spectroscopy cubes.
//!
//! The flow, each arrow a plain function over typed values:
//!
//! ```text
//! cube file ──cube::read──▶ Cube ──cube::select──▶ spaxels (spectrum, ivar, mask, S/N)
//!   ──xcorr::prepare──▶ one smoothing per spaxel (smooth: iterative | spline)
//!   ──technique::run_map──▶ pair estimates (xcorr::estimate_pair: 4 bins × 2 directions,
//!                            criterion, c_min) ──▶ LocalMap (centre | anchors, vector addition)
//!   ──technique::graph::build_graph──▶ global::Graph (edges of all kinds)
//!   ──global::fit──▶ warm start (argmin) ▶ Laplace (faer) ▶ NUTS (nuts-rs) ▶ diagnostics, PPC
//!   ──output::*──▶ maps.fits, posterior.fits, draws.fits, pairs.csv, JSON summaries, PNG figures
//! ```
//!
//! Mock galaxies with known truth come from [`mock`]; the paper's accuracy tests from
//! [`validate`]. A library example (see `examples/map_a_cube.rs`):
//!
//! ```no_run
//! use velmap::progress::NoProgress;
//! use velmap::technique::{run_map, MapConfig};
//! # fn main() -> velmap::Result<()> {
//! let cube = velmap::cube::read(std::path::Path::new("cube.fits"))?;
//! let map = run_map(&cube, &MapConfig::default(), &NoProgress)?;
//! for s in map.spaxels.iter().filter(|s| s.fit) {
//!     println!("({}, {}): {:+.1} ± {:.1} km/s", s.x, s.y, s.v_kms, s.sigma_kms);
//! }
//! # Ok(()) }
//! ```
// The command-line layer refers to the library as `velmap::`, as the binary and the Python
// package that use it do.
extern crate self as velmap;

pub mod bench;
pub mod cli;
pub mod compare;
pub mod consts;
pub mod cube;
pub mod error;
pub mod fits;
pub mod global;
pub mod mock;
pub mod output;
pub mod progress;
pub mod smooth;
pub mod spectrum;
pub mod survey;
pub mod technique;
pub mod templates;
pub mod validate;
pub mod xcorr;

pub use cube::{Cube, CubeKind, Spectrum};
pub use error::{Error, Result};
pub use output::OutputSet;
