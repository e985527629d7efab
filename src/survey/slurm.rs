//! `velmap survey slurm`: the sbatch job-array script of a survey (one array task per
//! shard, a log per task) and its submission with `sbatch`.
//!
//! Each task runs `velmap survey run MANIFEST --out OUT [RUN OPTIONS]`; `survey run` reads
//! its shard from `SLURM_ARRAY_TASK_ID` / `SLURM_ARRAY_TASK_COUNT`, uses
//! `SLURM_CPUS_PER_TASK` threads, and skips galaxies that are done, failed or held by
//! another task, so a resubmission runs only what is left.

use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// The job's resources.
#[derive(Debug, Clone, PartialEq)]
pub struct SlurmResources {
    /// Array tasks (shards), at least 1.
    pub tasks: usize,
    /// CPUs per task (`--cpus-per-task`); also the task's thread count.
    pub cpus_per_task: usize,
    /// Memory per task as sbatch takes it (`--mem`, e.g. `2G`).
    pub mem: String,
    /// Wall-time limit per task as sbatch takes it (`--time`, e.g. `02:00:00`).
    pub time: String,
    /// Partition (`--partition`); `None`: the cluster's default.
    pub partition: Option<String>,
    /// Job name (`--job-name`).
    pub job_name: String,
}

/// The script's directory and log directory, relative to the survey directory.
pub const SLURM_DIR: &str = "slurm";
pub const SCRIPT: &str = "survey.sbatch";
pub const LOG_DIR: &str = "slurm/logs";

/// Quote `s` for a POSIX shell (single quotes).
pub fn shell_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

fn check_sbatch_value(name: &str, v: &str) -> Result<()> {
    if v.is_empty()
        || !v
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_:.,".contains(c))
    {
        return Err(Error::config(format!(
            "--{name} '{v}' must be letters, digits and - _ : . , (as sbatch takes it)"
        )));
    }
    Ok(())
}

impl SlurmResources {
    /// Check the values before they go into a script.
    pub fn validate(&self) -> Result<()> {
        if self.tasks == 0 {
            return Err(Error::config("--tasks must be at least 1"));
        }
        if self.cpus_per_task == 0 {
            return Err(Error::config("--cpus-per-task must be at least 1"));
        }
        check_sbatch_value("mem", &self.mem)?;
        check_sbatch_value("time", &self.time)?;
        check_sbatch_value("job-name", &self.job_name)?;
        if let Some(p) = &self.partition {
            check_sbatch_value("partition", p)?;
        }
        Ok(())
    }
}

/// The script text. `velmap` is the executable to run, `manifest` and `out` absolute
/// paths, `run_args` the extra `survey run` options. Errors when `out` holds white space
/// or `%` (sbatch takes its `--output` path unquoted and expands `%`).
pub fn script(
    res: &SlurmResources,
    velmap: &Path,
    manifest: &Path,
    out: &Path,
    run_args: &[String],
) -> Result<String> {
    let q = |p: &Path| shell_quote(&p.display().to_string());
    let logs = out.join(LOG_DIR);
    if out
        .display()
        .to_string()
        .contains(|c: char| c.is_whitespace() || c == '%')
    {
        return Err(Error::output(
            out,
            "holds white space or '%', which sbatch cannot take in a log path; choose another --out",
        ));
    }
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(
        "# velmap survey job array: one task per shard; written by `velmap survey slurm`.\n",
    );
    s.push_str(&format!("#SBATCH --job-name={}\n", res.job_name));
    s.push_str(&format!("#SBATCH --array=0-{}\n", res.tasks - 1));
    s.push_str("#SBATCH --ntasks=1\n");
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", res.cpus_per_task));
    s.push_str(&format!("#SBATCH --mem={}\n", res.mem));
    s.push_str(&format!("#SBATCH --time={}\n", res.time));
    if let Some(p) = &res.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    // sbatch does not quote these: the log directory must not hold spaces (checked by the caller).
    s.push_str(&format!(
        "#SBATCH --output={}/task-%A_%a.log\n",
        logs.display()
    ));
    s.push_str("set -eu\n");
    s.push_str(&format!(
        "export RAYON_NUM_THREADS=\"${{SLURM_CPUS_PER_TASK:-{}}}\"\n",
        res.cpus_per_task
    ));
    let mut cmd = vec![
        q(velmap),
        "survey".into(),
        "run".into(),
        q(manifest),
        "--out".into(),
        q(out),
    ];
    cmd.extend(run_args.iter().map(|a| shell_quote(a)));
    s.push_str(&format!("exec {}\n", cmd.join(" ")));
    Ok(s)
}

/// Write the script into `out/slurm/survey.sbatch` (and create the log directory);
/// returns its path.
pub fn write_script(out: &Path, text: &str) -> Result<PathBuf> {
    let logs = out.join(LOG_DIR);
    std::fs::create_dir_all(&logs).map_err(|e| Error::output(&logs, e.to_string()))?;
    let p = out.join(SLURM_DIR).join(SCRIPT);
    let tmp = out
        .join(SLURM_DIR)
        .join(format!(".{SCRIPT}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, text)
        .and_then(|_| std::fs::rename(&tmp, &p))
        .map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::output(&p, e.to_string())
        })?;
    Ok(p)
}

/// Submit `script` with `sbatch --parsable`; returns the job id.
pub fn submit(script: &Path) -> Result<String> {
    let out = std::process::Command::new("sbatch")
        .arg("--parsable")
        .arg(script)
        .output()
        .map_err(|e| {
            Error::config(format!(
                "cannot run sbatch ({e}): is this a Slurm login node? The script is {}",
                script.display()
            ))
        })?;
    if !out.status.success() {
        let msg = String::from_utf8_lossy(&out.stderr);
        return Err(Error::input(
            script,
            format!(
                "sbatch refused it: {}",
                msg.trim().lines().last().unwrap_or("(no message)")
            ),
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(Error::input(
            script,
            format!("sbatch printed '{}', not a job id", text.trim()),
        ));
    }
    Ok(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn script_holds_the_array_resources_and_the_quoted_command() {
        let res = SlurmResources {
            tasks: 4,
            cpus_per_task: 2,
            mem: "3G".into(),
            time: "01:30:00".into(),
            partition: Some("short".into()),
            job_name: "velmap-survey".into(),
        };
        res.validate().unwrap();
        let s = script(
            &res,
            Path::new("/opt/velmap"),
            Path::new("/data/my sample.csv"),
            Path::new("/scratch/out"),
            &["--no-fit".into(), "--model".into(), "it's".into()],
        )
        .unwrap();
        assert!(s.contains("#SBATCH --array=0-3\n"));
        assert!(s.contains("#SBATCH --cpus-per-task=2\n#SBATCH --mem=3G\n#SBATCH --time=01:30:00\n#SBATCH --partition=short\n"));
        assert!(s.contains("#SBATCH --output=/scratch/out/slurm/logs/task-%A_%a.log\n"));
        assert!(s.ends_with(
            "exec /opt/velmap survey run '/data/my sample.csv' --out /scratch/out --no-fit --model 'it'\\''s'\n"
        ));
        let bad = SlurmResources {
            mem: "3G; rm".into(),
            ..res.clone()
        };
        assert!(bad.validate().is_err());
        assert!(SlurmResources { tasks: 0, ..res }.validate().is_err());
    }
}
