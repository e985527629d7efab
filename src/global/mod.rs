//! The global fit: all spaxel velocities together from many pairwise estimates.
pub mod graph;
pub mod laplace;
pub mod model;
pub mod synth;
pub mod warmstart;
