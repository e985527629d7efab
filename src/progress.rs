//! Progress reporting from long library calls, without tying the library to a terminal.
//!
//! The library calls a [`Progress`]; the CLI passes one that draws an indicatif bar, tests
//! and library users pass [`NoProgress`].

/// Receives progress of a long computation. Implementations must be cheap and thread-safe:
/// `inc` is called from rayon worker threads.
pub trait Progress: Sync {
    /// A new stage begins with `total` units of work.
    fn stage(&self, name: &str, total: u64);
    /// `n` more units of the current stage are done.
    fn inc(&self, n: u64);
    /// The current stage is done.
    fn finish_stage(&self) {}
}

/// Reports nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn stage(&self, _name: &str, _total: u64) {}
    fn inc(&self, _n: u64) {}
}
