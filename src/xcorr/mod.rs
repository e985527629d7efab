//! The paper's pairwise estimator: the velocity difference between two spectra from the
//! weighted cross-correlation of a smoothed, shifted spectrum with a raw one (paper §2, eq. 1),
//! in four wavelength bins and both directions, with the symmetry criterion (eq. 2).
//!
//! # The estimator, stage by stage
//!
//! Each spectrum is made ready once ([`prepare`], `prepare.rs`: usable pixels, weights 1/σ²,
//! the smoothed model); then [`estimate_pair`] (`pair.rs`) for a pair (A, B) with the settings
//! [`PairConfig`] (`config.rs`):
//!
//! 1. **Bins** (`pair.rs`): `n_bins` (4) wavelength bins of equal pixel count on B's grid, the
//!    same limits carried into A's frame for the mirror.
//! 2. **Search** (`search.rs`, over the sums of `sums.rs` and Brent's method of `brent.rs`): in
//!    each bin and each direction, the shift maximising the weighted correlation r(dv) of the
//!    smoothed, shifted spectrum with the raw other one over `center ± range`: a coarse grid,
//!    then Brent's method around its best point. AB (A smoothed) gives `dv_ab`, an estimate of
//!    v_B − v_A; BA (B smoothed, the mirror) gives `dv_ba`, an estimate of v_A − v_B.
//! 3. **Criterion** (`criterion.rs`): each bin's `c_min,j` from the symmetry
//!    `dv_ab ≈ −dv_ba` ([`bin_c_min`]); it passes when `c_min,j ≤ crit_scale` and its estimate
//!    agrees with the other passing bins' ([`consistency`], not in the paper).
//! 4. **Combination** (`combine.rs`, [`combine`]): the pair is fit when at least
//!    `min_bins_pass` (2) bins pass; dv is the mean of the passing estimates (equal weights,
//!    the paper's, or each bin weighted by its shift information: [`BinWeights`]), σ their
//!    (weighted) standard deviation, and the pair's c_min the smallest scale at which
//!    `min_bins_pass` bins pass.
//!
//! Where the two spectra share noise (two spaxels of one resampled cube), its expected part of
//! the correlation is removed from the sums at every trial shift ([`estimate_pair_shared`],
//! `shared.rs`).
//!
//! 5. **Broadening** (`broadening.rs`, optional): where both spectra carry their held-out
//!    versions ([`attach_held_out`]), σ_B² − σ_A² from the widths of the correlation peaks at the found
//!    shifts and of each spectrum's self-correlation (Tonry & Davis 1979). The velocity is
//!    the same with or without it.
//!
//! Absolute redshifts (a spectrum against a rest-frame template) use the same estimator:
//! [`redshift`].
//!
//! # Conventions
//!
//! A pair (A, B) estimates `dv = v_B − v_A` (km/s, positive when B is more redshifted), in the
//! sense `λ_B / λ_A = 1 + dv/c` for the same rest feature. For two spaxels of one galaxy with
//! rest-frame velocities v (v = c (z − z_sys)/(1 + z_sys), the DAP convention), this is
//! `(1 + v_B/c)/(1 + v_A/c) − 1`, equal to v_B − v_A to within v_A·dv/c (0.1 km/s at
//! 200 × 160 km/s). Against a rest-frame template it is exactly the DAP's cz.

pub mod redshift;

mod brent;
mod broadening;
mod combine;
mod config;
mod criterion;
mod pair;
mod prepare;
mod search;
mod shared;
mod sums;

pub(crate) use brent::brent_min;
pub use broadening::{attach_held_out, HeldOut, HELD_OUT_WEIGHT, HOLD_OUT, WEIGHT_SMOOTH_PIX};
pub use combine::{bin_weight, combine, informed, BinEstimate, PairEstimate};
pub use config::{BinWeights, PairConfig};
pub use criterion::{bin_c_min, consistency};
pub use pair::{correlation, estimate_pair, estimate_pair_shared};
pub use prepare::{prepare, Prepared, Preparer, MIN_USABLE_PIXELS};
pub use shared::SharedNoise;
pub use sums::CoarseSource;
