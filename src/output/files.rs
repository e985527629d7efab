//! All-or-nothing output: files are written under temporary names and renamed into place
//! only when the whole run has succeeded, and an existing output is never replaced unless
//! the user said `--force`.

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

/// A set of output files in one directory, committed together.
///
/// ```no_run
/// # fn main() -> velmap::Result<()> {
/// let mut out = velmap::OutputSet::new("run1", false)?;
/// let tmp = out.reserve("summary.json")?;      // write to `tmp` ...
/// std::fs::write(&tmp, b"{}").unwrap();
/// out.commit()?;                                // ... now run1/summary.json exists
/// # Ok(()) }
/// ```
#[derive(Debug)]
pub struct OutputSet {
    dir: PathBuf,
    force: bool,
    /// (temporary path, final path)
    pending: Vec<(PathBuf, PathBuf)>,
    committed: bool,
}

impl OutputSet {
    /// Prepare output directory `dir` (created if missing). With `force = false` any file
    /// later reserved that already exists is an error.
    pub fn new(dir: impl AsRef<Path>, force: bool) -> Result<Self> {
        let dir = dir.as_ref().to_path_buf();
        if dir.exists() && !dir.is_dir() {
            return Err(Error::output(&dir, "exists and is not a directory"));
        }
        std::fs::create_dir_all(&dir).map_err(|e| Error::output(&dir, e.to_string()))?;
        Ok(Self {
            dir,
            force,
            pending: Vec::new(),
            committed: false,
        })
    }

    /// The output directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Reserve `name` (relative to the directory): returns the temporary path to write
    /// it to. Fails, before anything is written, if the final file exists and `force` is off.
    pub fn reserve(&mut self, name: &str) -> Result<PathBuf> {
        let fin = self.dir.join(name);
        if fin.exists() && !self.force {
            return Err(Error::output(
                &fin,
                "already exists (use --force to overwrite)",
            ));
        }
        if let Some(parent) = fin.parent() {
            std::fs::create_dir_all(parent).map_err(|e| Error::output(parent, e.to_string()))?;
        }
        let fname = fin
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let tmp = fin.with_file_name(format!(".{fname}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        self.pending.push((tmp.clone(), fin));
        Ok(tmp)
    }

    /// Check up front that none of `names` exists (unless forced), so that a run fails
    /// before doing its work rather than at the end.
    pub fn check_free(&self, names: &[&str]) -> Result<()> {
        if self.force {
            return Ok(());
        }
        for n in names {
            let p = self.dir.join(n);
            if p.exists() {
                return Err(Error::output(
                    &p,
                    "already exists (use --force to overwrite)",
                ));
            }
        }
        Ok(())
    }

    /// Rename every reserved file into place.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        let mut done = Vec::new();
        for (tmp, fin) in std::mem::take(&mut self.pending) {
            if !tmp.exists() {
                return Err(Error::output(&fin, "was reserved but never written"));
            }
            std::fs::rename(&tmp, &fin).map_err(|e| Error::output(&fin, e.to_string()))?;
            done.push(fin);
        }
        self.committed = true;
        Ok(done)
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        if !self.committed {
            for (tmp, _) in &self.pending {
                let _ = std::fs::remove_file(tmp);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uncommitted_outputs_leave_nothing_and_existing_files_are_protected() {
        let d = tempfile::tempdir().unwrap();
        {
            let mut o = OutputSet::new(d.path(), false).unwrap();
            let t = o.reserve("a.txt").unwrap();
            std::fs::write(&t, "x").unwrap();
            // dropped without commit
        }
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
        let mut o = OutputSet::new(d.path(), false).unwrap();
        let t = o.reserve("a.txt").unwrap();
        std::fs::write(&t, "x").unwrap();
        o.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(d.path().join("a.txt")).unwrap(),
            "x"
        );
        let mut o = OutputSet::new(d.path(), false).unwrap();
        assert!(o.reserve("a.txt").is_err());
        let mut o = OutputSet::new(d.path(), true).unwrap();
        let t = o.reserve("a.txt").unwrap();
        std::fs::write(&t, "y").unwrap();
        o.commit().unwrap();
        assert_eq!(
            std::fs::read_to_string(d.path().join("a.txt")).unwrap(),
            "y"
        );
    }
}
