//! Mock galaxies with known truth (paper §3, DESIGN §7).
//!
//! A mock is described by a [`MockConfig`] (`models/mocks/*.toml`, bundled ones selectable by
//! name with [`load_mock`]): a footprint (a line of spaxels along the major axis, or a
//! MaNGA-size hexagon), a thin inclined disc rotating on the paper's curve
//! `V(R) = V_c tanh(R/R_t) + s_out R` (line of sight, `v = V(R) cos phi`), an exponential S/N
//! profile, a population gradient between two templates, and defects (bad pixels, dead fibres).
//!
//! Each spaxel's spectrum is the template at `lambda / ((1 + z)(1 + v/c))`, evaluated by a cubic
//! spline (never linear interpolation: see [`crate::templates`]), scaled to the surface brightness,
//! plus white Gaussian noise whose sigma gives the spectrum its target DER_SNR ([`noise`]).
//! Noise comes from a per-spaxel random stream of the seed, so the same seed gives the same
//! cube whatever the thread count.
//!
//! The realistic mocks (`models/mocks/realistic-*.toml`, docs/mocks.md) switch on, each with
//! its own optional section, the features of real cubes: a Gauss-Hermite LOSVD per spaxel with a
//! dispersion gradient ([`losvd`], exact convolution in [`stellar`]), population sequences over
//! 0.1-14 Gyr and two metallicities ([`config::Population`]), spatially correlated noise
//! ([`correlated`]), gas emission lines ([`gas`]), unflagged sky residuals ([`sky_residuals`]),
//! light independent of the kinematics and an off-grid kinematic centre ([`galaxy`]).
//!
//! ```no_run
//! # fn main() -> velmap::Result<()> {
//! let cfg = velmap::mock::load_mock("paper-2d")?;
//! let mock = velmap::mock::simulate(&cfg, 1, None)?;
//! let (x, y) = (mock.truth.ref_x, mock.truth.ref_y);
//! assert_eq!(mock.truth.vel_kms[mock.cube.index(x, y)], 0.0);
//! # Ok(()) }
//! ```
pub mod config;
pub mod correlated;
pub mod galaxy;
pub mod gas;
pub mod losvd;
pub mod noise;
pub mod output;
pub mod simulate;
pub mod sky_residuals;
pub mod stellar;

pub use config::{load_mock, MockConfig, BUNDLED_MOCKS};
pub use simulate::{simulate, Mock, MockModel, Truth};
