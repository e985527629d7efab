//! Survey scale: many cubes, one after another or as a Slurm job array, resumable, with
//! one table of results.
//!
//! ```text
//! manifest.csv ──manifest::read──▶ [Galaxy] ──sample::register──▶ OUT/survey.json
//!   ──run::run (one shard)──▶ OUT/ID/{map/, fit/, status.json}   (record: done | failed)
//!   ──table::collect──▶ OUT/table/{survey.fits, survey.csv, survey.png}
//! slurm::script ──▶ OUT/slurm/survey.sbatch (one array task per shard) ──sbatch──▶ run::run
//! ```
//!
//! A galaxy is done when its `status.json` says so and every file it lists exists; the
//! record is written last, by one rename, so a task killed at any point leaves the galaxy
//! pending, and the next run clears its directory and starts it again. Galaxies are
//! locked while they run, so overlapping submissions never work on one galaxy twice.
pub mod figure;
pub mod manifest;
pub mod record;
pub mod rotation;
pub mod run;
pub mod sample;
pub mod shard;
pub mod slurm;
pub mod table;

pub use manifest::Galaxy;
pub use record::{GalaxyRecord, State};
pub use run::{run, FitSettings, Ran, RunConfig, RunCounts};
pub use shard::Shard;
