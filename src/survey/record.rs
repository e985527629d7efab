//! The state of one galaxy of a survey on disk, in `OUT/ID/`:
//!
//! - `map/` and `fit/`: the `velmap map` and `velmap fit` output sets;
//! - `status.json`: the galaxy's [`GalaxyRecord`], written last, by one rename: `done` (its
//!   list of files all exist) or `failed` (with the one-sentence reason);
//! - `.lock`: held (an exclusive `flock`) by the task working on the galaxy; the kernel drops
//!   it when the task ends, however it ends.
//!
//! A directory without a valid `status.json` holds nothing a reader may use; the next run
//! removes what is in it and starts the galaxy again.

use crate::{Error, Result};
use std::fs::File;
use std::path::{Path, PathBuf};

/// The record file of a galaxy, relative to its directory.
pub const STATUS_FILE: &str = "status.json";
/// The lock file of a galaxy, relative to its directory.
pub const LOCK_FILE: &str = ".lock";

/// JSON has no NaN: serde_json writes a non-finite float as `null`; read `null` back as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    use serde::Deserialize;
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// How a galaxy ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    Done,
    Failed,
}

/// Where a galaxy stands, as `velmap survey status` reports it.
#[derive(Debug, Clone, PartialEq)]
pub enum State {
    /// Complete: every file of its record exists.
    Done(Box<GalaxyRecord>),
    /// Failed, with the reason in the record.
    Failed(Box<GalaxyRecord>),
    /// A task holds its lock now.
    Running,
    /// Not started, or started and interrupted (then `partial` is true: files without a record).
    Pending { partial: bool },
}

impl State {
    /// `done`, `failed`, `running` or `pending`.
    pub fn name(&self) -> &'static str {
        match self {
            State::Done(_) => "done",
            State::Failed(_) => "failed",
            State::Running => "running",
            State::Pending { .. } => "pending",
        }
    }
}

/// The global fit's diagnostics of a galaxy.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FitFacts {
    /// Model name.
    pub model: String,
    /// `nuts` or `laplace`.
    pub method: String,
    /// Spaxels fit (connected to the reference).
    pub n_fit: usize,
    /// Usable edges of the graph.
    pub n_edges: usize,
    /// Largest R̂ over velocities (NaN for Laplace).
    #[serde(deserialize_with = "nan_if_null")]
    pub max_rhat: f64,
    /// Smallest bulk and tail ESS over velocities (NaN for Laplace).
    #[serde(deserialize_with = "nan_if_null")]
    pub min_ess_bulk: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub min_ess_tail: f64,
    /// Divergent transitions, all chains.
    pub divergences: u64,
    /// Edges the posterior predictive check flags (|z| above its threshold).
    pub outlier_edges: usize,
    /// Posterior mean and sd of the edge-error scale s (dimensionless; 1 = the local σ
    /// as given), the hyperparameter the intervals' coverage rests on; NaN when the model has none.
    #[serde(deserialize_with = "nan_if_null")]
    pub scale_mean: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub scale_sd: f64,
    /// The fit's warnings.
    pub warnings: Vec<String>,
}

/// The rotation-curve summary of a galaxy (see [`super::rotation`]).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RotationFacts {
    /// Effective radius used, spaxels, and where it came from (`manifest` or `half-light`).
    #[serde(deserialize_with = "nan_if_null")]
    pub re_spaxels: f64,
    pub re_source: String,
    /// Projected rotation speed at 1 and 2 R_e and its 1σ error, km/s (NaN: no spaxel there).
    #[serde(deserialize_with = "nan_if_null")]
    pub v_1re_kms: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub v_1re_err_kms: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub v_2re_kms: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub v_2re_err_kms: f64,
    /// `fit` (posterior draws) or `map` (local map).
    pub source: String,
    /// The folded major-axis curve: radius (spaxels) and speed (km/s), one point per spaxel of radius.
    pub curve_r: Vec<f64>,
    pub curve_v: Vec<f64>,
}

/// Wall times of a galaxy, seconds.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Times {
    #[serde(deserialize_with = "nan_if_null")]
    pub read_s: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub map_s: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub fit_s: f64,
    #[serde(deserialize_with = "nan_if_null")]
    pub total_s: f64,
}

/// Everything the survey table says about one galaxy: `OUT/ID/status.json`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GalaxyRecord {
    pub id: String,
    pub status: Outcome,
    /// One sentence (failed galaxies), naming the file or the problem.
    pub reason: Option<String>,
    /// Stage that failed or ended: `read`, `map`, `fit`, `write`, `done`.
    pub stage: String,
    /// The cube, as given by the manifest.
    pub input: String,
    /// PLATEIFU / OBJECT and the target position from the header, when present.
    pub object: Option<String>,
    pub ra_deg: Option<f64>,
    pub dec_deg: Option<f64>,
    /// Redshift used for the line mask and its source (`given`, `file`, `measured`, ...).
    pub z: Option<f64>,
    pub z_source: Option<String>,
    /// Grid size, spaxels.
    pub nx: Option<usize>,
    pub ny: Option<usize>,
    /// The centre: reference spaxel (zero-based) of the velocities.
    pub ref_x: Option<usize>,
    pub ref_y: Option<usize>,
    /// Position angle used, degrees east of north.
    pub pa_deg: Option<f64>,
    /// Spaxels selected, and with a local velocity.
    pub n_selected: Option<usize>,
    pub n_fit_local: Option<usize>,
    /// The global fit (absent with `--no-fit` or when it failed).
    pub fit: Option<FitFacts>,
    pub rotation: Option<RotationFacts>,
    pub times: Times,
    /// Rayon threads, host name and Slurm job/task (`JOB_TASK`) of the run.
    pub threads: usize,
    pub host: String,
    pub slurm_task: Option<String>,
    /// The velmap version that wrote the record.
    pub velmap_version: String,
    /// Output files, relative to the galaxy's directory (done galaxies).
    pub files: Vec<String>,
}

impl GalaxyRecord {
    /// A record with only the identity filled in.
    pub fn new(id: &str, input: &Path) -> Self {
        Self {
            id: id.to_string(),
            status: Outcome::Failed,
            reason: None,
            stage: "read".into(),
            input: input.display().to_string(),
            object: None,
            ra_deg: None,
            dec_deg: None,
            z: None,
            z_source: None,
            nx: None,
            ny: None,
            ref_x: None,
            ref_y: None,
            pa_deg: None,
            n_selected: None,
            n_fit_local: None,
            fit: None,
            rotation: None,
            times: Times::default(),
            threads: rayon::current_num_threads(),
            host: host_name(),
            slurm_task: slurm_task(),
            velmap_version: env!("CARGO_PKG_VERSION").to_string(),
            files: Vec::new(),
        }
    }
}

/// This machine's host name (empty when unknown).
fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .or_else(|_| std::env::var("HOSTNAME"))
        .unwrap_or_default()
}

/// `JOB_TASK` of the Slurm array task this process runs in, if any.
fn slurm_task() -> Option<String> {
    let job = std::env::var("SLURM_ARRAY_JOB_ID").ok()?;
    let task = std::env::var("SLURM_ARRAY_TASK_ID").ok()?;
    Some(format!("{job}_{task}"))
}

/// A galaxy's directory `out/id`.
pub fn galaxy_dir(out: &Path, id: &str) -> PathBuf {
    out.join(id)
}

/// Read `dir/status.json`: `None` when absent or unreadable (a record is written by one
/// rename, so an unreadable one was never completed by velmap).
pub fn read_record(dir: &Path) -> Option<GalaxyRecord> {
    let text = std::fs::read_to_string(dir.join(STATUS_FILE)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Write `dir/status.json` by writing a temporary file and renaming it into place.
pub fn write_record(dir: &Path, rec: &GalaxyRecord) -> Result<()> {
    let fin = dir.join(STATUS_FILE);
    let tmp = dir.join(format!(".{STATUS_FILE}.tmp-{}", std::process::id()));
    let text = serde_json::to_string_pretty(rec)
        .map_err(|e| Error::output(&fin, format!("cannot serialise the record: {e}")))?;
    let write = || -> std::io::Result<()> {
        use std::io::Write;
        let mut f = File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, &fin)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::output(&fin, e.to_string())
    })
}

/// The state of a done or failed record: done only when every file it lists exists.
fn state_of(dir: &Path, rec: GalaxyRecord) -> Option<State> {
    match rec.status {
        Outcome::Done if rec.files.iter().all(|f| dir.join(f).is_file()) => {
            Some(State::Done(Box::new(rec)))
        }
        Outcome::Done => None,
        Outcome::Failed => Some(State::Failed(Box::new(rec))),
    }
}

/// Whether `dir` holds anything but its lock file.
fn has_files(dir: &Path) -> bool {
    std::fs::read_dir(dir)
        .map(|rd| rd.flatten().any(|e| e.file_name() != LOCK_FILE))
        .unwrap_or(false)
}

/// The state of the galaxy in `dir`, without taking its lock for longer than a check.
pub fn state(dir: &Path) -> State {
    if let Some(s) = read_record(dir).and_then(|r| state_of(dir, r)) {
        return s;
    }
    if let Ok(f) = File::open(dir.join(LOCK_FILE)) {
        if f.try_lock_shared().is_err() {
            return State::Running;
        }
    }
    State::Pending {
        partial: has_files(dir),
    }
}

/// The exclusive lock of one galaxy's directory, held while a task works on it.
#[derive(Debug)]
pub struct GalaxyLock {
    dir: PathBuf,
    _file: File,
}

impl GalaxyLock {
    /// Take the lock of `dir` (created if missing); `Ok(None)` when another process holds it.
    pub fn try_take(dir: &Path) -> Result<Option<GalaxyLock>> {
        std::fs::create_dir_all(dir).map_err(|e| Error::output(dir, e.to_string()))?;
        let p = dir.join(LOCK_FILE);
        let f = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&p)
            .map_err(|e| Error::output(&p, e.to_string()))?;
        match f.try_lock() {
            Ok(()) => Ok(Some(GalaxyLock {
                dir: dir.to_path_buf(),
                _file: f,
            })),
            Err(std::fs::TryLockError::WouldBlock) => Ok(None),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(Error::output(&p, format!("cannot lock: {e}")))
            }
        }
    }

    /// The state under the lock: `Done`, `Failed` or `Pending` (never `Running`).
    pub fn state(&self) -> State {
        match read_record(&self.dir).and_then(|r| state_of(&self.dir, r)) {
            Some(s) => s,
            None => State::Pending {
                partial: has_files(&self.dir),
            },
        }
    }

    /// Remove everything in the directory but the lock: the leftovers of an interrupted
    /// run, or a record about to be redone.
    pub fn clear(&self) -> Result<()> {
        let rd =
            std::fs::read_dir(&self.dir).map_err(|e| Error::output(&self.dir, e.to_string()))?;
        for e in rd.flatten() {
            if e.file_name() == LOCK_FILE {
                continue;
            }
            let p = e.path();
            let r = if e.file_type().map(|t| t.is_dir()).unwrap_or(false) {
                std::fs::remove_dir_all(&p)
            } else {
                std::fs::remove_file(&p)
            };
            r.map_err(|e| Error::output(&p, format!("cannot remove a partial output: {e}")))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_with_missing_values_reads_back_equal() {
        let d = tempfile::tempdir().unwrap();
        let mut rec = GalaxyRecord::new("g", Path::new("c.fits"));
        rec.rotation = Some(RotationFacts {
            re_spaxels: 5.0,
            re_source: "half-light".into(),
            v_1re_kms: 100.0,
            v_1re_err_kms: 2.0,
            v_2re_kms: f64::NAN,
            v_2re_err_kms: f64::NAN,
            source: "fit".into(),
            curve_r: vec![1.0],
            curve_v: vec![20.0],
        });
        write_record(d.path(), &rec).unwrap();
        let back = read_record(d.path()).unwrap();
        let r = back.rotation.as_ref().unwrap();
        assert!(r.v_2re_kms.is_nan() && r.v_2re_err_kms.is_nan());
        assert_eq!(r.v_1re_kms, 100.0);
        assert_eq!(back.id, "g");
    }

    #[test]
    fn done_needs_every_listed_file_and_the_lock_excludes_a_second_taker() {
        let d = tempfile::tempdir().unwrap();
        let g = d.path().join("g1");
        assert_eq!(state(&g), State::Pending { partial: false });
        let lock = GalaxyLock::try_take(&g).unwrap().unwrap();
        assert!(GalaxyLock::try_take(&g).unwrap().is_none());
        assert_eq!(state(&g), State::Running);
        std::fs::create_dir_all(g.join("map")).unwrap();
        std::fs::write(g.join("map/a.txt"), "x").unwrap();
        assert_eq!(lock.state(), State::Pending { partial: true });
        let mut rec = GalaxyRecord::new("g1", Path::new("c.fits"));
        rec.status = Outcome::Done;
        rec.files = vec!["map/a.txt".into(), "map/b.txt".into()];
        write_record(&g, &rec).unwrap();
        // b.txt is missing: not done
        assert_eq!(lock.state(), State::Pending { partial: true });
        std::fs::write(g.join("map/b.txt"), "y").unwrap();
        assert!(matches!(lock.state(), State::Done(_)));
        lock.clear().unwrap();
        assert_eq!(lock.state(), State::Pending { partial: false });
        assert!(g.join(LOCK_FILE).exists());
        drop(lock);
        assert_eq!(state(&g), State::Pending { partial: false });
        assert!(GalaxyLock::try_take(&g).unwrap().is_some());
    }
}
