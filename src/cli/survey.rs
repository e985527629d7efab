//! `velmap survey {run, slurm, status, collect}`: many cubes, resumable, on a workstation
//! or as a Slurm job array, with one table of results (library: `velmap::survey`).

use super::common::MethodArgs;
use super::fit::SamplerArgs;
use clap::{Args, Parser, Subcommand};
use std::path::{Path, PathBuf};
use velmap::survey::record::State;
use velmap::survey::slurm::SlurmResources;
use velmap::survey::{manifest, sample, table, FitSettings, Ran, RunConfig, Shard};
use velmap::technique::Technique;
use velmap::Error;

#[derive(Debug, Args)]
pub struct SurveyArgs {
    #[command(subcommand)]
    pub command: SurveyCommand,
}

#[derive(Debug, Subcommand)]
pub enum SurveyCommand {
    /// Map (and fit) every galaxy of a manifest into OUT/ID/, skipping those done or failed.
    Run(RunArgs),
    /// Write the sbatch job-array script of a survey (and with --submit, submit it).
    Slurm(SlurmArgs),
    /// Show which galaxies are done, failed, running or pending.
    Status(StatusArgs),
    /// Write the table of the sample (FITS binary table and CSV) and its figure into OUT/table/.
    Collect(CollectArgs),
}

#[derive(Debug, Clone, Args)]
pub struct RunArgs {
    /// The manifest: CSV with columns id, path and optionally z, pa, ref_x, ref_y, re (docs/survey.md).
    pub manifest: PathBuf,
    /// Survey directory: one sub-directory per galaxy, survey.json, table/ (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Take every N-th galaxy starting at the I-th (zero-based `I/N`). Default: from
    /// SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT when set, else all.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Local maps only, no global fit.
    #[arg(long)]
    pub no_fit: bool,
    /// Run galaxies that failed before again.
    #[arg(long)]
    pub retry_failed: bool,
    /// `anchors` or `center` (`center` needs --no-fit: the global fit is built on the anchors).
    #[arg(long, default_value = "anchors")]
    pub technique: Technique,
    #[command(flatten)]
    pub method: MethodArgs,
    #[command(flatten)]
    pub sampler: SamplerArgs,
    #[command(flatten)]
    pub figures: super::common::FigureArgs,
}

impl RunArgs {
    fn config(&self) -> velmap::Result<RunConfig> {
        self.method.validate()?;
        let map = self.method.map_config(self.technique);
        let fit = if self.no_fit {
            None
        } else {
            if self.sampler.thin == 0 {
                return Err(Error::config("--thin must be at least 1"));
            }
            let (model, fit, edges) = self.sampler.configs()?;
            Some(FitSettings {
                model,
                fit,
                edges,
                distances: self.sampler.distances(),
                thin: self.sampler.thin,
            })
        };
        Ok(RunConfig {
            map,
            min_pair_distance: self.method.min_pair_distance,
            fit,
            retry_failed: self.retry_failed,
            figure_format: self.figures.figure_format,
        })
    }
}

/// `survey run` options alone, to check the options given to `survey slurm` after `--`.
#[derive(Debug, Parser)]
#[command(name = "velmap survey run", no_binary_name = false)]
struct RunOnly {
    #[command(flatten)]
    args: RunArgs,
}

#[derive(Debug, Args)]
pub struct SlurmArgs {
    /// The manifest (as for `survey run`).
    pub manifest: PathBuf,
    /// Survey directory (as for `survey run`); the script goes to OUT/slurm/survey.sbatch,
    /// the task logs to OUT/slurm/logs/.
    #[arg(long)]
    pub out: PathBuf,
    /// Array tasks (shards). Default: the galaxies not yet done or failed, at most 1000.
    #[arg(long)]
    pub tasks: Option<usize>,
    /// CPUs (threads) per task.
    #[arg(long, default_value_t = 2)]
    pub cpus_per_task: usize,
    /// Memory per task, as sbatch's --mem (measured peak per MaNGA-size cube: 0.25 GB map only, 1.7 GB with the default fit; docs/survey.md).
    #[arg(long, default_value = "3G")]
    pub mem: String,
    /// Wall-time limit per task, as sbatch's --time.
    #[arg(long, default_value = "04:00:00")]
    pub time: String,
    /// Partition. Default: the cluster's default.
    #[arg(long)]
    pub partition: Option<String>,
    /// Job name.
    #[arg(long, default_value = "velmap-survey")]
    pub job_name: String,
    /// Submit the script with sbatch (not when nothing is left to run).
    #[arg(long)]
    pub submit: bool,
    /// Options for `survey run` in every task (e.g. `-- --no-fit` or `-- --draws 500`).
    #[arg(last = true, value_name = "RUN OPTIONS")]
    pub run_options: Vec<String>,
}

#[derive(Debug, Args)]
pub struct StatusArgs {
    /// Survey directory.
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct CollectArgs {
    /// Survey directory.
    pub out: PathBuf,
    #[command(flatten)]
    pub figures: super::common::FigureArgs,
}

pub fn run(args: SurveyArgs) -> velmap::Result<()> {
    match args.command {
        SurveyCommand::Run(a) => run_survey(a),
        SurveyCommand::Slurm(a) => slurm(a),
        SurveyCommand::Status(a) => status(&a.out),
        SurveyCommand::Collect(a) => collect(&a.out, a.figures.figure_format),
    }
}

fn run_survey(a: RunArgs) -> velmap::Result<()> {
    let cfg = a.config()?;
    let shard = match &a.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::from_slurm(|k| std::env::var(k).ok())?.unwrap_or(Shard::ALL),
    };
    let galaxies = manifest::read(&a.manifest)?;
    sample::register(&a.out, &a.manifest, &galaxies)?;
    println!(
        "survey {}: {} galaxies in {}, shard {shard}, {}, {} threads",
        a.out.display(),
        galaxies.len(),
        a.manifest.display(),
        if cfg.fit.is_some() {
            "map + fit"
        } else {
            "map only"
        },
        rayon::current_num_threads()
    );
    let n = velmap::survey::run(&galaxies, shard, &cfg, &a.out, |g, ran| match ran {
        Ran::Ran(r) if r.reason.is_none() => {
            let t = &r.times;
            let mut line = format!(
                "{}: done in {:.1} s (read {:.1} s, map {:.1} s, fit {:.1} s), {} spaxels, {} with a local velocity",
                g.id,
                t.total_s,
                t.read_s,
                t.map_s,
                t.fit_s,
                r.n_selected.unwrap_or(0),
                r.n_fit_local.unwrap_or(0)
            );
            if let Some(f) = &r.fit {
                line += &format!(
                    ", max R-hat {:.3}, {} divergences",
                    f.max_rhat, f.divergences
                );
            }
            if let Some(rot) = &r.rotation {
                line += &format!(
                    ", V(1 Re) {:.1} ± {:.1} km/s",
                    rot.v_1re_kms, rot.v_1re_err_kms
                );
            }
            println!("{line}");
        }
        Ran::Ran(r) => println!(
            "{}: failed ({}): {}",
            g.id,
            r.stage,
            r.reason.as_deref().unwrap_or("")
        ),
        Ran::Skipped(why) => println!("{}: skipped ({why})", g.id),
    })?;
    println!(
        "shard {shard}: {} done and {} failed now; skipped {} done, {} failed, {} running elsewhere",
        n.done, n.failed, n.skipped_done, n.skipped_failed, n.skipped_running
    );
    Ok(())
}

fn absolute(p: &Path) -> velmap::Result<PathBuf> {
    std::path::absolute(p)
        .map_err(|e| Error::input(p, format!("cannot make the path absolute: {e}")))
}

fn slurm(a: SlurmArgs) -> velmap::Result<()> {
    let manifest_path = absolute(&a.manifest)?;
    let out = absolute(&a.out)?;
    // The run options must be valid `survey run` options, without a shard (the array sets it).
    let mut argv: Vec<String> = vec![
        "velmap survey run".into(),
        manifest_path.display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    argv.extend(a.run_options.iter().cloned());
    let parsed = RunOnly::try_parse_from(&argv).map_err(|e| {
        let msg = e.to_string();
        let first = msg
            .lines()
            .next()
            .unwrap_or("")
            .trim_start_matches("error: ");
        Error::config(format!(
            "the options after -- are not `survey run` options: {first}"
        ))
    })?;
    if parsed.args.shard.is_some() {
        return Err(Error::config(
            "give no --shard after --: each array task takes its shard from Slurm",
        ));
    }
    parsed.args.config()?;
    let galaxies = manifest::read(&manifest_path)?;
    sample::register(&out, &manifest_path, &galaxies)?;
    let (_, states) = table::SurveyTable::build(&galaxies, &out);
    let left = states
        .iter()
        .filter(|s| {
            matches!(s, State::Pending { .. })
                || (parsed.args.retry_failed && matches!(s, State::Failed(_)))
        })
        .count();
    let res = SlurmResources {
        tasks: a.tasks.unwrap_or(left.clamp(1, 1000)),
        cpus_per_task: a.cpus_per_task,
        mem: a.mem.clone(),
        time: a.time.clone(),
        partition: a.partition.clone(),
        job_name: a.job_name.clone(),
    };
    res.validate()?;
    let exe = std::env::current_exe()
        .map_err(|e| Error::config(format!("cannot find the velmap executable: {e}")))?;
    let text = velmap::survey::slurm::script(&res, &exe, &manifest_path, &out, &a.run_options)?;
    let script = velmap::survey::slurm::write_script(&out, &text)?;
    println!(
        "wrote {} ({} tasks, {} CPUs and {} each, time limit {}); {} of {} galaxies left to run",
        script.display(),
        res.tasks,
        res.cpus_per_task,
        res.mem,
        res.time,
        left,
        galaxies.len()
    );
    if !a.submit {
        println!("submit it with: sbatch {}", script.display());
        return Ok(());
    }
    if left == 0 {
        println!(
            "nothing left to run: not submitted (see `velmap survey status {}`)",
            out.display()
        );
        return Ok(());
    }
    let job = velmap::survey::slurm::submit(&script)?;
    println!("submitted job {job}");
    println!(
        "follow it with: squeue -j {job}; velmap survey status {}; logs in {}",
        out.display(),
        out.join(velmap::survey::slurm::LOG_DIR).display()
    );
    Ok(())
}

fn status(out: &Path) -> velmap::Result<()> {
    let galaxies = sample::load(out)?;
    let (_, states) = table::SurveyTable::build(&galaxies, out);
    let count = |n: &str| states.iter().filter(|s| s.name() == n).count();
    let partial = states
        .iter()
        .filter(|s| matches!(s, State::Pending { partial: true }))
        .count();
    println!(
        "{}: {} galaxies: {} done, {} failed, {} running, {} pending ({} with partial outputs, to be redone)",
        out.display(),
        galaxies.len(),
        count("done"),
        count("failed"),
        count("running"),
        count("pending"),
        partial
    );
    for (g, s) in galaxies.iter().zip(&states) {
        match s {
            State::Failed(r) => println!(
                "failed   {} ({}): {}",
                g.id,
                r.stage,
                r.reason.as_deref().unwrap_or("")
            ),
            State::Running => println!("running  {}", g.id),
            State::Pending { partial } => println!(
                "pending  {}{}",
                g.id,
                if *partial { " (partial outputs)" } else { "" }
            ),
            State::Done(_) => {}
        }
    }
    Ok(())
}

fn collect(out: &Path, format: velmap::output::plot::FigureFormat) -> velmap::Result<()> {
    let galaxies = sample::load(out)?;
    let (files, states) = table::collect(&galaxies, out, format)?;
    let count = |n: &str| states.iter().filter(|s| s.name() == n).count();
    println!(
        "{} galaxies: {} done, {} failed, {} running, {} pending",
        galaxies.len(),
        count("done"),
        count("failed"),
        count("running"),
        count("pending")
    );
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
