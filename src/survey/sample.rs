//! The sample of a survey directory: `OUT/survey.json` lists every galaxy ever given to a
//! run or a submission into `OUT` (id and cube), so that `status` and `collect` need only
//! `OUT`. A later manifest may add galaxies; a galaxy already listed must keep its cube.

use super::manifest::Galaxy;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The sample file, relative to the survey directory.
pub const SAMPLE_FILE: &str = "survey.json";
const LOCK: &str = ".survey.lock";

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
struct SampleFile {
    /// The manifests merged in, absolute paths, in order.
    manifests: Vec<PathBuf>,
    galaxies: Vec<Galaxy>,
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// Read the sample of `out`.
pub fn load(out: &Path) -> Result<Vec<Galaxy>> {
    Ok(read_file(out)?.galaxies)
}

fn read_file(out: &Path) -> Result<SampleFile> {
    let p = out.join(SAMPLE_FILE);
    if !p.exists() {
        return Err(Error::input(
            out,
            "is not a survey directory (it has no survey.json; start one with `velmap survey run` or `velmap survey slurm`)",
        ));
    }
    let text =
        std::fs::read_to_string(&p).map_err(|e| Error::input(&p, format!("cannot read: {e}")))?;
    serde_json::from_str(&text)
        .map_err(|e| Error::input(&p, format!("is not a velmap survey sample: {e}")))
}

/// Add the galaxies of `manifest` to the sample of `out` (created if missing), with their
/// cube paths made absolute. Errors when a listed id now names another cube.
pub fn register(out: &Path, manifest: &Path, galaxies: &[Galaxy]) -> Result<()> {
    std::fs::create_dir_all(out).map_err(|e| Error::output(out, e.to_string()))?;
    let lock_path = out.join(LOCK);
    let lock = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&lock_path)
        .map_err(|e| Error::output(&lock_path, e.to_string()))?;
    lock.lock()
        .map_err(|e| Error::output(&lock_path, format!("cannot lock: {e}")))?;
    let p = out.join(SAMPLE_FILE);
    let mut s = if p.exists() {
        read_file(out)?
    } else {
        SampleFile {
            manifests: Vec::new(),
            galaxies: Vec::new(),
        }
    };
    let before = s.clone();
    let m = absolute(manifest);
    if !s.manifests.contains(&m) {
        s.manifests.push(m);
    }
    for g in galaxies {
        let mut g = g.clone();
        g.path = absolute(&g.path);
        match s.galaxies.iter().find(|o| o.id == g.id) {
            Some(o) if o.path != g.path => {
                return Err(Error::input(
                    manifest,
                    format!(
                    "galaxy '{}' is {} here but {} in {}: give it another id or use another --out",
                    g.id,
                    g.path.display(),
                    o.path.display(),
                    p.display()
                ),
                ))
            }
            Some(_) => {}
            None => s.galaxies.push(g),
        }
    }
    if s == before {
        return Ok(());
    }
    let text = serde_json::to_string_pretty(&s)
        .map_err(|e| Error::output(&p, format!("cannot serialise: {e}")))?;
    let tmp = out.join(format!(".{SAMPLE_FILE}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, &p))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::output(&p, e.to_string())
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn g(id: &str, path: &str) -> Galaxy {
        Galaxy {
            id: id.into(),
            path: PathBuf::from(path),
            z: None,
            pa_deg: None,
            reference: None,
            re_spaxels: None,
        }
    }

    #[test]
    fn merges_new_galaxies_and_refuses_a_changed_cube() {
        let d = tempfile::tempdir().unwrap();
        let m = d.path().join("m.csv");
        register(d.path(), &m, &[g("a", "/x/a.fits"), g("b", "/x/b.fits")]).unwrap();
        register(d.path(), &m, &[g("b", "/x/b.fits"), g("c", "/x/c.fits")]).unwrap();
        let ids: Vec<String> = load(d.path()).unwrap().into_iter().map(|g| g.id).collect();
        assert_eq!(ids, ["a", "b", "c"]);
        let e = register(d.path(), &m, &[g("a", "/y/a.fits")]).unwrap_err();
        assert!(e.to_string().contains("galaxy 'a' is /y/a.fits"), "{e}");
        assert!(load(&d.path().join("nothing")).is_err());
    }
}
