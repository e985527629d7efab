//! All-or-nothing output directories.
//!
//! An [`OutputSet`] is one output directory (`--out DIR`) written as a whole:
//!
//! 1. [`OutputSet::new`] takes an exclusive lock, `.DIR.velmap-lock` beside `DIR` (in its
//!    parent), before any work, so two runs can never write one `DIR` at once; the second
//!    is refused with one sentence. With the lock held it removes whatever a killed earlier
//!    run on the same `DIR` left beside it (its staging directory, see below). `DIR` itself
//!    is not created.
//! 2. [`OutputSet::check_free`] declares the names the run will (or may) write and refuses,
//!    before any work, if one of them exists and `force` is off.
//! 3. [`OutputSet::reserve`] gives the path to write a file to: it lies in a fresh staging
//!    directory `.DIR.velmap-staging-PID` beside `DIR`.
//! 4. [`OutputSet::commit`] makes the staging directory the new `DIR` in one step: files of
//!    an existing `DIR` that are not the run's own (names never passed to `check_free` or
//!    `reserve`) are first hard-linked into the staging directory, then the two directories
//!    are swapped with one atomic `renameat2(RENAME_EXCHANGE)` (or, on a filesystem without
//!    it, moved in with two renames that the next run completes if a crash falls between
//!    them), and the old directory is deleted.
//!
//! What a crash of the process (kill -9, SIGTERM, an abort) at any point leaves: `DIR`
//! holds either the complete old set or the complete new set, never a mixture; beside it
//! there may be a stale `.DIR.velmap-staging-PID` (or `.DIR.velmap-old-PID`) directory and
//! the lock file, which the next run on `DIR` (or [`remove_stale`]) recognises by name and
//! removes. Nothing of this is ever written inside `DIR`. Files are not fsynced one by one,
//! so a power loss right after a commit may leave files of the new set short. A run that fails with an error removes its staging
//! directory and lock file itself (when the `OutputSet` is dropped).
//!
//! Programs that list a directory of output directories (e.g. one per galaxy) should skip
//! the names for which [`is_work_name`] is true.

use crate::error::{Error, Result};
use std::cell::RefCell;
use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

/// Most entries (files and directories, counted recursively) an existing output directory
/// may hold: its other files are carried over into the new directory at each commit, so a
/// directory that is not a velmap output directory (a home directory, say) is refused.
pub const MAX_CARRIED_ENTRIES: usize = 10_000;

const LOCK_SUFFIX: &str = ".velmap-lock";
const STAGING_TAG: &str = ".velmap-staging-";
const OLD_TAG: &str = ".velmap-old-";

/// A set of output files in one directory, committed together (see the module docs).
///
/// ```no_run
/// # fn main() -> velmap::Result<()> {
/// let mut out = velmap::OutputSet::new("run1", false)?; // lock taken; run1 not created yet
/// out.check_free(&["summary.json"])?;                   // refuse early if it exists
/// let path = out.reserve("summary.json")?;              // a path in the staging directory
/// std::fs::write(&path, b"{}").unwrap();
/// out.commit()?;                                        // now run1/summary.json exists
/// # Ok(()) }
/// ```
#[derive(Debug)]
pub struct OutputSet {
    /// The directory as the caller named it (for messages and the returned paths).
    given: PathBuf,
    /// The final directory (canonical when it existed).
    dir: PathBuf,
    /// Its parent, where the lock and the staging directory live.
    parent: PathBuf,
    /// The final directory's own name.
    name: String,
    force: bool,
    /// `.NAME.velmap-staging-PID` in `parent`; created at the first `reserve`.
    staging: PathBuf,
    staging_made: bool,
    /// Relative names reserved (must exist at commit).
    reserved: Vec<String>,
    /// Relative names that belong to the set: reserved or declared by `check_free`.
    owned: RefCell<BTreeSet<String>>,
    _lock: Lock,
}

impl OutputSet {
    /// Prepare to write output directory `dir`: check the path, create its parent if
    /// missing, take the lock (refused if another run holds it) and remove what a killed
    /// earlier run left. With `force = false` a reserved or declared name that already
    /// exists in `dir` is an error.
    pub fn new(dir: impl AsRef<Path>, force: bool) -> Result<Self> {
        let given = dir.as_ref();
        let (parent, name) = split_dir(given)?;
        let dir = parent.join(&name);
        if let Ok(md) = std::fs::metadata(&dir) {
            if !md.is_dir() {
                return Err(Error::output(given, "exists and is not a directory"));
            }
        }
        let staging = parent.join(format!(".{name}{STAGING_TAG}{}", std::process::id()));
        let lock = Lock::take(&parent.join(format!(".{name}{LOCK_SUFFIX}")), given)?;
        clean_stale(&parent, &name)?;
        if dir.is_dir() {
            check_carryable(&dir, given)?;
        }
        Ok(Self {
            given: given.to_path_buf(),
            dir,
            parent,
            name,
            force,
            staging,
            staging_made: false,
            reserved: Vec::new(),
            owned: RefCell::new(BTreeSet::new()),
            _lock: lock,
        })
    }

    /// The output directory, as given to [`OutputSet::new`].
    pub fn dir(&self) -> &Path {
        &self.given
    }

    /// Declare `names` (relative to the directory) part of this set and check that none of
    /// them exists (unless forced), so that a run fails before doing its work rather than
    /// at the end. A declared name that is not reserved is removed from the directory at
    /// commit (an old set's file that the new run does not write is not left beside it).
    pub fn check_free(&self, names: &[&str]) -> Result<()> {
        for n in names {
            self.owned.borrow_mut().insert(clean_name(n)?);
        }
        if self.force {
            return Ok(());
        }
        for n in names {
            if self.dir.join(n).symlink_metadata().is_ok() {
                return Err(Error::output(
                    self.given.join(n),
                    "already exists (use --force to overwrite)",
                ));
            }
        }
        Ok(())
    }

    /// Reserve `name` (relative to the directory): returns the path to write it to, in the
    /// staging directory. Fails, before anything is written, if the final file exists and
    /// `force` is off.
    pub fn reserve(&mut self, name: &str) -> Result<PathBuf> {
        let rel = clean_name(name)?;
        let fin = self.given.join(&rel);
        if !self.force && self.dir.join(&rel).symlink_metadata().is_ok() {
            return Err(Error::output(
                &fin,
                "already exists (use --force to overwrite)",
            ));
        }
        if !self.staging_made {
            std::fs::create_dir(&self.staging).map_err(|e| {
                Error::output(
                    &self.given,
                    format!("cannot create {}: {e}", self.staging.display()),
                )
            })?;
            self.staging_made = true;
        }
        let path = self.staging.join(&rel);
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p).map_err(|e| Error::output(&fin, e.to_string()))?;
        }
        let _ = std::fs::remove_file(&path);
        self.owned.borrow_mut().insert(rel.clone());
        self.reserved.push(rel);
        Ok(path)
    }

    /// Make the staging directory the output directory in one step (see the module docs).
    /// Returns the final paths of the reserved files.
    pub fn commit(mut self) -> Result<Vec<PathBuf>> {
        if !self.staging_made {
            std::fs::create_dir(&self.staging)
                .map_err(|e| Error::output(&self.given, e.to_string()))?;
            self.staging_made = true;
        }
        for r in &self.reserved {
            if self.staging.join(r).symlink_metadata().is_err() {
                return Err(Error::output(
                    self.given.join(r),
                    "was reserved but never written",
                ));
            }
        }
        let werr = |e: std::io::Error| Error::output(&self.given, e.to_string());
        if let Ok(md) = std::fs::metadata(&self.dir) {
            carry_over(
                &self.dir,
                &self.staging,
                Path::new(""),
                &self.owned.borrow(),
            )
            .map_err(werr)?;
            std::fs::set_permissions(&self.staging, md.permissions()).map_err(werr)?;
            sync_dir(&self.staging);
            swap_in(&self.staging, &self.dir, &self.parent, &self.name).map_err(werr)?;
            // The staging path now holds the old directory.
            std::fs::remove_dir_all(&self.staging).map_err(werr)?;
        } else {
            sync_dir(&self.staging);
            std::fs::rename(&self.staging, &self.dir).map_err(werr)?;
        }
        self.staging_made = false;
        sync_dir(&self.parent);
        Ok(self.reserved.iter().map(|r| self.given.join(r)).collect())
    }
}

impl Drop for OutputSet {
    fn drop(&mut self) {
        if self.staging_made {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
        // The lock (a field) is released after this, removing its file.
    }
}

/// True for the names velmap uses for its own work beside an output directory: the lock
/// file, staging directories and (after a crash) the old directory being replaced. They
/// are never outputs.
pub fn is_work_name(name: &str) -> bool {
    work_target(name).is_some() || (name.starts_with('.') && name.ends_with(LOCK_SUFFIX))
}

/// Remove every stale staging (or old) directory in `parent` left by a killed run, for
/// every output directory of `parent` that no running velmap holds. Returns how many were
/// removed. [`OutputSet::new`] does this for its own directory; a program that writes many
/// output directories in one parent can call it once for all.
pub fn remove_stale(parent: &Path) -> Result<usize> {
    let mut names = BTreeSet::new();
    for e in std::fs::read_dir(parent).map_err(|e| Error::output(parent, e.to_string()))? {
        let e = e.map_err(|e| Error::output(parent, e.to_string()))?;
        if let Some(n) = work_target(&e.file_name().to_string_lossy()) {
            names.insert(n.to_string());
        }
    }
    let mut n = 0;
    for name in names {
        let shown = parent.join(&name);
        match Lock::take(&parent.join(format!(".{name}{LOCK_SUFFIX}")), &shown) {
            Ok(_lock) => n += clean_stale(parent, &name)?,
            Err(_) => continue, // held by a running velmap: its staging is not stale
        }
    }
    Ok(n)
}

/// For a staging or old directory name `.NAME.velmap-staging-PID`, `NAME`.
fn work_target(entry: &str) -> Option<&str> {
    let rest = entry.strip_prefix('.')?;
    for tag in [STAGING_TAG, OLD_TAG] {
        if let Some(i) = rest.rfind(tag) {
            let pid = &rest[i + tag.len()..];
            if i > 0 && !pid.is_empty() && pid.bytes().all(|b| b.is_ascii_digit()) {
                return Some(&rest[..i]);
            }
        }
    }
    None
}

/// With the lock on `name` held: finish or undo what a killed run left beside
/// `parent/name`. An old directory whose replacement never arrived is put back; every
/// other staging or old directory is deleted. Returns how many entries were removed.
fn clean_stale(parent: &Path, name: &str) -> Result<usize> {
    let dir = parent.join(name);
    let mut stale: Vec<(PathBuf, bool)> = Vec::new();
    let rd = std::fs::read_dir(parent).map_err(|e| Error::output(parent, e.to_string()))?;
    for e in rd {
        let e = e.map_err(|e| Error::output(parent, e.to_string()))?;
        let fname = e.file_name().to_string_lossy().into_owned();
        if work_target(&fname) == Some(name) {
            let is_old = fname.contains(OLD_TAG);
            stale.push((e.path(), is_old));
        }
    }
    let mut n = 0;
    for (p, is_old) in stale {
        if is_old && dir.symlink_metadata().is_err() {
            std::fs::rename(&p, &dir).map_err(|e| {
                Error::output(
                    &dir,
                    format!(
                        "cannot restore the previous outputs from {}: {e}",
                        p.display()
                    ),
                )
            })?;
            continue;
        }
        std::fs::remove_dir_all(&p)
            .or_else(|_| std::fs::remove_file(&p))
            .map_err(|e| {
                Error::output(
                    &dir,
                    format!("cannot remove the stale {}: {e}", p.display()),
                )
            })?;
        n += 1;
    }
    Ok(n)
}

/// The parent directory and the final name of output directory `given`.
fn split_dir(given: &Path) -> Result<(PathBuf, String)> {
    let resolved = if given.exists() {
        std::fs::canonicalize(given).map_err(|e| Error::output(given, e.to_string()))?
    } else {
        given.to_path_buf()
    };
    let name = match resolved.file_name() {
        Some(n) if n != "." && n != ".." => n.to_string_lossy().into_owned(),
        _ => return Err(Error::output(given, "is not a directory name velmap can write as a whole (give a named directory, not '.', '..' or '/')")),
    };
    if name.contains(STAGING_TAG) || name.contains(OLD_TAG) || name.ends_with(LOCK_SUFFIX) {
        return Err(Error::output(
            given,
            "has a name velmap uses for its own temporary files",
        ));
    }
    let parent = match resolved.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::create_dir_all(&parent).map_err(|e| Error::output(&parent, e.to_string()))?;
    Ok((parent, name))
}

/// A relative name inside the set: no absolute paths, `..` or empty components.
fn clean_name(name: &str) -> Result<String> {
    let p = Path::new(name);
    let ok = !name.is_empty()
        && p.components()
            .all(|c| matches!(c, std::path::Component::Normal(_)));
    if !ok {
        return Err(Error::config(format!(
            "output name {name:?} is not a plain relative name"
        )));
    }
    Ok(name.trim_end_matches('/').to_string())
}

/// Refuse an existing output directory that is too big to carry over, or that holds
/// something other than files, directories and symbolic links.
fn check_carryable(dir: &Path, given: &Path) -> Result<()> {
    let mut n = 0usize;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let rd = std::fs::read_dir(&d).map_err(|e| Error::output(given, e.to_string()))?;
        for e in rd {
            let e = e.map_err(|e| Error::output(given, e.to_string()))?;
            n += 1;
            if n > MAX_CARRIED_ENTRIES {
                return Err(Error::output(given, format!("holds more than {MAX_CARRIED_ENTRIES} files: velmap replaces its output directory as a whole (keeping the files that are not its outputs), so give it a directory of its own")));
            }
            let ft = e
                .file_type()
                .map_err(|e| Error::output(given, e.to_string()))?;
            if ft.is_dir() {
                stack.push(e.path());
            } else if !ft.is_file() && !ft.is_symlink() {
                return Err(Error::output(
                    given,
                    format!(
                        "holds {}, which is neither a file nor a directory",
                        e.path().display()
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Hard-link (or copy) every entry of `src/rel` that is not owned by the set and not
/// already in `dst/rel` into `dst/rel`.
fn carry_over(src: &Path, dst: &Path, rel: &Path, owned: &BTreeSet<String>) -> std::io::Result<()> {
    for e in std::fs::read_dir(src.join(rel))? {
        let e = e?;
        let r = rel.join(e.file_name());
        if owned.contains(&*r.to_string_lossy()) {
            continue;
        }
        let (from, to) = (src.join(&r), dst.join(&r));
        let ft = e.file_type()?;
        let exists = to.symlink_metadata();
        if ft.is_dir() {
            match exists {
                Ok(m) if m.is_dir() => {}
                Ok(_) => continue,
                Err(_) => std::fs::create_dir(&to)?,
            }
            carry_over(src, dst, &r, owned)?;
        } else if exists.is_err() {
            if ft.is_symlink() {
                std::os::unix::fs::symlink(std::fs::read_link(&from)?, &to)?;
            } else if std::fs::hard_link(&from, &to).is_err() {
                std::fs::copy(&from, &to)?;
            }
        }
    }
    Ok(())
}

/// Replace directory `dir` by `staging` in one step; afterwards `staging` holds the old
/// directory.
fn swap_in(staging: &Path, dir: &Path, parent: &Path, name: &str) -> std::io::Result<()> {
    match exchange(staging, dir) {
        Ok(()) => Ok(()),
        Err(e) if matches!(e.raw_os_error(), Some(code) if code == libc::EINVAL || code == libc::ENOSYS || code == libc::EOPNOTSUPP) =>
        {
            // No atomic exchange on this filesystem: move the old directory aside under a
            // name the next run recognises (and moves back if the crash falls here).
            let old = parent.join(format!(".{name}{OLD_TAG}{}", std::process::id()));
            std::fs::rename(dir, &old)?;
            std::fs::rename(staging, dir)?;
            std::fs::rename(&old, staging)
        }
        Err(e) => Err(e),
    }
}

#[cfg(target_os = "linux")]
fn exchange(a: &Path, b: &Path) -> std::io::Result<()> {
    use std::ffi::CString;
    use std::os::unix::ffi::OsStrExt;
    let ca = CString::new(a.as_os_str().as_bytes())?;
    let cb = CString::new(b.as_os_str().as_bytes())?;
    // SAFETY: two valid NUL-terminated paths; renameat2 reads them and touches nothing else.
    let r = unsafe {
        libc::syscall(
            libc::SYS_renameat2,
            libc::AT_FDCWD,
            ca.as_ptr(),
            libc::AT_FDCWD,
            cb.as_ptr(),
            libc::RENAME_EXCHANGE,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn exchange(_a: &Path, _b: &Path) -> std::io::Result<()> {
    Err(std::io::Error::from_raw_os_error(libc::ENOSYS))
}

/// Flush a directory's entries to disk (best effort: a crash after a commit then keeps it).
fn sync_dir(d: &Path) {
    if let Ok(f) = File::open(d) {
        let _ = f.sync_all();
    }
}

/// An exclusive advisory lock (`flock`) on a lock file, removed when dropped.
#[derive(Debug)]
struct Lock {
    path: PathBuf,
    file: File,
}

impl Lock {
    /// Take the lock at `path` for output directory `shown`, or fail at once if another
    /// process holds it.
    fn take(path: &Path, shown: &Path) -> Result<Lock> {
        use std::os::unix::io::AsRawFd;
        let err = |e: std::io::Error| {
            Error::output(
                shown,
                format!("cannot create the lock file {}: {e}", path.display()),
            )
        };
        loop {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(path)
                .map_err(err)?;
            // SAFETY: flock on a file descriptor we own.
            let r = unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) };
            if r != 0 {
                let e = std::io::Error::last_os_error();
                if e.kind() == std::io::ErrorKind::WouldBlock {
                    let mut s = String::new();
                    let _ = file.read_to_string(&mut s);
                    let who = match s.trim().parse::<u32>() {
                        Ok(pid) => format!("another velmap run (process {pid})"),
                        Err(_) => "another velmap run".to_string(),
                    };
                    return Err(Error::output(shown, format!("{who} is writing this directory (lock file {}); wait for it to finish or choose another --out", path.display())));
                }
                return Err(err(e));
            }
            // The holder before us may have removed the file after we opened it: the lock
            // counts only if the path still names the file we locked.
            let ours = file.metadata().map_err(err)?;
            match std::fs::metadata(path) {
                Ok(m) if m.ino() == ours.ino() && m.dev() == ours.dev() => {}
                _ => continue,
            }
            file.set_len(0).map_err(err)?;
            write!(file, "{}", std::process::id()).map_err(err)?;
            return Ok(Lock {
                path: path.to_path_buf(),
                file,
            });
        }
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Removed while still held; closing `file` afterwards releases the lock.
        let _ = std::fs::remove_file(&self.path);
        let _ = &self.file;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn listing(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn uncommitted_outputs_leave_nothing_and_existing_files_are_protected() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("out");
        {
            let mut o = OutputSet::new(&out, false).unwrap();
            let t = o.reserve("a.txt").unwrap();
            std::fs::write(&t, "x").unwrap();
            // dropped without commit
        }
        assert!(listing(d.path()).is_empty(), "{:?}", listing(d.path()));
        let mut o = OutputSet::new(&out, false).unwrap();
        let t = o.reserve("a.txt").unwrap();
        std::fs::write(&t, "x").unwrap();
        o.commit().unwrap();
        assert_eq!(std::fs::read_to_string(out.join("a.txt")).unwrap(), "x");
        assert_eq!(listing(d.path()), ["out"]);
        let mut o = OutputSet::new(&out, false).unwrap();
        assert!(o.reserve("a.txt").is_err());
        assert!(o.check_free(&["a.txt"]).is_err());
        drop(o);
        let mut o = OutputSet::new(&out, true).unwrap();
        let t = o.reserve("a.txt").unwrap();
        std::fs::write(&t, "y").unwrap();
        o.commit().unwrap();
        assert_eq!(std::fs::read_to_string(out.join("a.txt")).unwrap(), "y");
        assert_eq!(listing(d.path()), ["out"]);
    }

    #[test]
    fn commit_keeps_other_files_and_drops_declared_names_not_rewritten() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("out");
        std::fs::create_dir(&out).unwrap();
        std::fs::write(out.join("notes.txt"), "mine").unwrap();
        std::fs::create_dir(out.join("sub")).unwrap();
        std::fs::write(out.join("sub/k.txt"), "kept").unwrap();
        std::fs::write(out.join("old.png"), "old").unwrap();
        std::fs::write(out.join("a.txt"), "old").unwrap();
        let mut o = OutputSet::new(&out, true).unwrap();
        o.check_free(&["a.txt", "old.png"]).unwrap();
        std::fs::write(o.reserve("a.txt").unwrap(), "new").unwrap();
        o.commit().unwrap();
        assert_eq!(listing(&out), ["a.txt", "notes.txt", "sub"]);
        assert_eq!(std::fs::read_to_string(out.join("a.txt")).unwrap(), "new");
        assert_eq!(
            std::fs::read_to_string(out.join("notes.txt")).unwrap(),
            "mine"
        );
        assert_eq!(
            std::fs::read_to_string(out.join("sub/k.txt")).unwrap(),
            "kept"
        );
        assert_eq!(listing(d.path()), ["out"]);
    }

    #[test]
    fn a_second_set_on_the_same_directory_is_refused_while_the_first_is_open() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("out");
        let first = OutputSet::new(&out, false).unwrap();
        let e = OutputSet::new(&out, true).unwrap_err().to_string();
        assert!(e.contains("another velmap run") && e.contains("out"), "{e}");
        drop(first);
        assert!(OutputSet::new(&out, true).is_ok());
    }

    #[test]
    fn stale_staging_is_removed_and_an_interrupted_swap_is_undone() {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("out");
        // A killed run's staging directory (a PID that is not ours) and a lock file.
        let stale = d.path().join(".out.velmap-staging-999999999");
        std::fs::create_dir(&stale).unwrap();
        std::fs::write(stale.join("maps.fits"), "partial").unwrap();
        std::fs::write(d.path().join(".out.velmap-lock"), "999999999").unwrap();
        // A name that only looks similar is not touched.
        std::fs::create_dir(d.path().join(".out.velmap-staging-x")).unwrap();
        assert!(is_work_name(".out.velmap-staging-999999999"));
        assert!(is_work_name(".out.velmap-lock"));
        assert!(!is_work_name("out"));
        assert!(!is_work_name(".out.velmap-staging-x"));
        drop(OutputSet::new(&out, false).unwrap());
        assert_eq!(listing(d.path()), [".out.velmap-staging-x"]);
        // A crash between the two renames of the fallback swap: the old set is put back.
        let old = d.path().join(".out.velmap-old-999999999");
        std::fs::create_dir(&old).unwrap();
        std::fs::write(old.join("maps.fits"), "old set").unwrap();
        assert_eq!(remove_stale(d.path()).unwrap(), 0);
        assert_eq!(
            std::fs::read_to_string(out.join("maps.fits")).unwrap(),
            "old set"
        );
        std::fs::create_dir(&stale).unwrap();
        assert_eq!(remove_stale(d.path()).unwrap(), 1);
        assert_eq!(listing(d.path()), [".out.velmap-staging-x", "out"]);
    }

    #[test]
    fn any_directory_name_is_accepted() {
        // The FITS writer takes paths as they are: brackets and parentheses are ordinary.
        let d = tempfile::tempdir().unwrap();
        for name in ["run[1]", "run(1)"] {
            let mut set = OutputSet::new(d.path().join(name), false).unwrap();
            std::fs::write(set.reserve("a.txt").unwrap(), "x").unwrap();
            set.commit().unwrap();
            assert!(d.path().join(name).join("a.txt").is_file());
        }
    }
}
