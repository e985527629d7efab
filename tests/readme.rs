//! Every command of README.md works as written: this test reads the README, extracts its shell
//! commands and runs them, in README order, in one temporary directory, asserting exit status 0
//! and, where the README shows what a command prints, that the real output contains those lines.
//!
//! What counts as a command (the README is parsed on every run, so a new line is tested with
//! no change here):
//!
//! - every line of a ` ```sh ` block (blank lines and `#` comment lines aside);
//! - every `$ ...` line of a plain ` ``` ` block; the lines after it, up to the next `$` line or
//!   the end of the block, are its output as the README shows it. A line `...` means "lines
//!   left out here" (at the end: more follows); a line ending in `...` is a prefix of the real
//!   line. Each run of shown lines between `...` lines must appear in the real output (stdout,
//!   then stderr) as consecutive lines, and the runs in the README's order;
//! - every inline `` `velmap ...` `` span of the prose with arguments. A span that is only
//!   `velmap SUBCOMMAND` names the subcommand (as in "`velmap bench`") and is not run.
//!
//! The exceptions are the short list [`NOT_RUN`] (each with the reason, and each must still be
//! in the README) and two rewrites, both documented in the README:
//!
//! - `cargo run --release -- ARGS` runs as `velmap ARGS`: the binary cargo would run is the
//!   one under test, and cargo inside `cargo test` would wait for the build lock or rebuild;
//! - `velmap validate ...` runs with `--quick` appended (before the line's `#` comment): the
//!   full validations take from 10 minutes to hours. The quick run must exit 0 and say that it
//!   checks no requirement.
//!
//! Otherwise the text is run as written by `bash -c`, with the built `velmap` first on the PATH.
//! The working directory is a temporary directory that looks like a clone: a symlink to each
//! top-level entry of the repository (`tests/data`, `python/tests/data`, ... reachable by the
//! README's relative paths), except `target`, dot entries and the README's own `--out`
//! directories, so that the outputs land in the temporary directory and nothing is written
//! into the repository.
//!
//! `--nocapture` shows each command's run time.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// README text that looks like a command but is not run, and why. The test fails when one of
/// these is no longer in the README, so the list stays short and true.
const NOT_RUN: &[(&str, &str)] = &[
    (
        "tests/all.sh",
        "the whole test suite, this test included: running it here would recurse",
    ),
    (
        "velmap validate --mock realistic --out valr",
        "even with --quick (one seed) it maps and fits five realistic mocks: 155 s of CPU \
         (18 min wall on a loaded 2-core machine), while this whole test, without it, already \
         takes about 5 min on 2 cores; the quick validations of paper-1d, paper-2d and --global \
         do run",
    ),
    (
        "velmap COMMAND --help",
        "COMMAND is a placeholder; tests/cli_doc.rs runs `--help` of every subcommand",
    ),
    (
        "velmap compare MAPDIR manga-PLATE-IFU-MAPS-DAPTYPE.fits.gz",
        "MAPDIR and the DAP MAPS file are placeholders (no DAP file of a real cube is in the \
         repository); tests/compare.rs runs `velmap map` and `velmap compare` on a DAP-format \
         MAPS file it writes",
    ),
    (
        "velmap survey slurm --submit",
        "needs a survey manifest and a Slurm cluster; tests/slurm/run.sh runs it for real",
    ),
];

/// Longest a single README command may take (the slowest, the quick `--global` validation,
/// takes about 100 s on two cores; the whole test about 5 min).
const TIMEOUT: Duration = Duration::from_secs(900);

#[derive(Debug, Clone, Copy, PartialEq)]
enum Kind {
    /// A line of a ```sh block.
    Sh,
    /// A `$ ...` line of a plain ``` block.
    Session,
    /// An inline `velmap ...` span.
    Inline,
}

#[derive(Debug)]
struct Cmd {
    /// 1-based README line.
    line: usize,
    kind: Kind,
    /// As written in the README.
    text: String,
    /// The output the README shows (Session only).
    shown: Vec<String>,
}

/// The commands of `readme`, in order.
fn extract(readme: &str) -> Vec<Cmd> {
    let mut cmds = Vec::new();
    let mut fence: Option<String> = None;
    let mut prose: Vec<(usize, &str)> = Vec::new();
    let mut session = false; // a `$` line seen in the current plain block
    for (i, raw) in readme.lines().enumerate() {
        let line = i + 1;
        let t = raw.trim();
        if let Some(rest) = t.strip_prefix("```") {
            match fence {
                None => {
                    inline_commands(&prose, &mut cmds);
                    prose.clear();
                    fence = Some(rest.trim().to_string());
                    session = false;
                }
                Some(_) => fence = None,
            }
            continue;
        }
        match fence.as_deref() {
            None => {
                if t.is_empty() {
                    inline_commands(&prose, &mut cmds);
                    prose.clear();
                } else {
                    prose.push((line, raw));
                }
            }
            Some("sh" | "bash" | "shell") => {
                if !t.is_empty() && !t.starts_with('#') {
                    cmds.push(Cmd {
                        line,
                        kind: Kind::Sh,
                        text: t.to_string(),
                        shown: vec![],
                    });
                }
            }
            Some("" | "text" | "console") => {
                if let Some(c) = t.strip_prefix("$ ") {
                    cmds.push(Cmd {
                        line,
                        kind: Kind::Session,
                        text: c.trim().to_string(),
                        shown: vec![],
                    });
                    session = true;
                } else if session {
                    // What the `$` line above, in this block, prints.
                    cmds.last_mut()
                        .unwrap()
                        .shown
                        .push(raw.trim_end().to_string());
                }
            }
            Some(_) => {} // python etc.: tests of their own (python/tests/test_readme.py)
        }
    }
    inline_commands(&prose, &mut cmds);
    for c in &mut cmds {
        while c.shown.last().is_some_and(|l| l.trim().is_empty()) {
            c.shown.pop();
        }
    }
    cmds
}

/// The inline `velmap ...` spans with arguments of one paragraph of prose.
fn inline_commands(prose: &[(usize, &str)], cmds: &mut Vec<Cmd>) {
    if prose.is_empty() {
        return;
    }
    let text: Vec<&str> = prose.iter().map(|(_, l)| *l).collect();
    let text = text.join("\n");
    for (k, span) in text.split('`').enumerate() {
        if k % 2 == 0 {
            continue;
        }
        let span = span.split_whitespace().collect::<Vec<_>>().join(" ");
        if span.starts_with("velmap ") && span.split(' ').count() > 2 {
            // The line of the span: count the newlines before it.
            let before: usize = text.split('`').take(k).map(|s| s.len() + 1).sum();
            let line = prose[0].0 + text[..before.min(text.len())].matches('\n').count();
            cmds.push(Cmd {
                line,
                kind: Kind::Inline,
                text: span,
                shown: vec![],
            });
        }
    }
}

/// The command part of a shell line: before a ` #` comment (the README's lines have no `#`
/// inside quotes).
fn split_comment(text: &str) -> (&str, &str) {
    match text.find(" #") {
        Some(i) => (text[..i].trim_end(), &text[text[..i].trim_end().len()..]),
        None => (text, ""),
    }
}

/// What is run for README text `text`: `None` when it is in [`NOT_RUN`].
fn to_run(text: &str) -> Option<String> {
    let (cmd, comment) = split_comment(text);
    if NOT_RUN.iter().any(|(n, _)| *n == cmd) {
        return None;
    }
    if let Some(args) = cmd.strip_prefix("cargo run --release -- ") {
        return Some(format!("velmap {args}{comment}"));
    }
    if is_validate(cmd) && !cmd.split_whitespace().any(|w| w == "--quick") {
        return Some(format!("{cmd} --quick{comment}"));
    }
    Some(text.to_string()) // as written
}

fn is_validate(cmd: &str) -> bool {
    cmd.split_whitespace().take(2).eq(["velmap", "validate"])
}

/// The `--out` directories the README's commands write.
fn outs(cmds: &[Cmd]) -> Vec<String> {
    let mut v = Vec::new();
    for c in cmds {
        let w: Vec<&str> = split_comment(&c.text).0.split_whitespace().collect();
        for p in w.windows(2) {
            if p[0] == "--out" {
                v.push(p[1].trim_end_matches('/').to_string());
            }
        }
    }
    v
}

/// A temporary directory that looks like a clone of the repository (see the module docs).
fn clone_view(repo: &Path, skip: &[String]) -> tempfile::TempDir {
    let dir = tempfile::Builder::new()
        .prefix("velmap-readme.")
        .tempdir()
        .unwrap();
    for e in fs::read_dir(repo).unwrap() {
        let name = e.unwrap().file_name().into_string().unwrap();
        if name == "target" || name.starts_with('.') || skip.contains(&name) {
            continue;
        }
        std::os::unix::fs::symlink(repo.join(&name), dir.path().join(&name)).unwrap();
    }
    dir
}

struct Run {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    secs: f64,
}

/// `bash -c text` in `cwd` with `bin` first on the PATH; output to files (no pipe to fill).
fn run(text: &str, cwd: &Path, bin: &Path, logs: &Path, n: usize) -> Run {
    let path = format!(
        "{}:{}",
        bin.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let (so, se) = (logs.join(format!("{n}.out")), logs.join(format!("{n}.err")));
    let t0 = Instant::now();
    let mut child = Command::new("bash")
        .args(["-o", "pipefail", "-c", text])
        .current_dir(cwd)
        .env("PATH", path)
        .stdin(Stdio::null())
        .stdout(fs::File::create(&so).unwrap())
        .stderr(fs::File::create(&se).unwrap())
        .spawn()
        .expect("run bash");
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break Some(s);
        }
        if t0.elapsed() > TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    Run {
        code: status.and_then(|s| s.code()),
        stdout: fs::read_to_string(&so).unwrap(),
        stderr: fs::read_to_string(&se).unwrap(),
        secs: t0.elapsed().as_secs_f64(),
    }
}

/// Whether real line `real` is what the README shows as `shown` (a trailing `...` = prefix).
fn line_matches(shown: &str, real: &str) -> bool {
    let (s, r) = (shown.trim_end(), real.trim_end());
    match s.strip_suffix("...") {
        Some(prefix) if !prefix.trim().is_empty() => r.starts_with(prefix),
        _ => s == r,
    }
}

/// Checks the shown output against the real one: `Err` names the first run of shown lines
/// that is not in `real` (after the previous run).
fn check_shown(shown: &[String], real: &str) -> Result<(), String> {
    let real: Vec<&str> = real.lines().collect();
    let mut from = 0;
    for seg in shown.split(|l| l.trim() == "...") {
        if seg.is_empty() {
            continue;
        }
        let found = (from..real.len())
            .filter(|&i| i + seg.len() <= real.len())
            .find(|&i| seg.iter().zip(&real[i..]).all(|(s, r)| line_matches(s, r)));
        match found {
            Some(i) => from = i + seg.len(),
            None => return Err(format!("these lines, consecutive:\n{}", seg.join("\n"))),
        }
    }
    Ok(())
}

#[test]
fn shown_output_matching() {
    let real = "a\nb\nc\nd\ne\n";
    let v = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    assert!(check_shown(&v(&["b", "c"]), real).is_ok());
    assert!(check_shown(&v(&["b", "c", "..."]), real).is_ok());
    assert!(check_shown(&v(&["a", "...", "d", "e"]), real).is_ok());
    assert!(
        check_shown(&v(&["b", "d"]), real).is_err(),
        "not consecutive"
    );
    assert!(
        check_shown(&v(&["d", "...", "b"]), real).is_err(),
        "out of order"
    );
    assert!(check_shown(&v(&["e", "f"]), real).is_err(), "past the end");
    assert!(check_shown(&v(&["x..."]), "xyz\n").is_ok());
    assert!(check_shown(&v(&["xz..."]), "xyz\n").is_err());
}

#[test]
fn extraction() {
    let md = "Run `velmap info a.fits` or `velmap\nbench`, see `velmap map`.\n\n```sh\nvelmap simulate --out m   # c\n# note\n\n```\n\n```\n$ velmap pair a b\nx\n...\n$ velmap info b\ny\n```\n\n```python\nimport velmap\n```\n";
    let c = extract(md);
    let t: Vec<(&str, Kind, usize)> = c
        .iter()
        .map(|c| (c.text.as_str(), c.kind, c.line))
        .collect();
    assert_eq!(
        t,
        [
            ("velmap info a.fits", Kind::Inline, 1),
            ("velmap simulate --out m   # c", Kind::Sh, 5),
            ("velmap pair a b", Kind::Session, 11),
            ("velmap info b", Kind::Session, 14),
        ]
    );
    assert_eq!(c[2].shown, ["x", "..."]);
    assert_eq!(c[3].shown, ["y"]);
    assert_eq!(
        to_run("velmap validate --mock paper-1d --out val   # about 50 min").unwrap(),
        "velmap validate --mock paper-1d --out val --quick   # about 50 min"
    );
    assert_eq!(
        to_run("cargo run --release -- demo --out d").unwrap(),
        "velmap demo --out d"
    );
    assert_eq!(to_run("tests/all.sh"), None);
}

#[test]
fn every_readme_command_works_as_written() {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let readme = fs::read_to_string(repo.join("README.md")).unwrap();
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_velmap"));
    let bin_dir = bin.parent().unwrap();
    let cmds = extract(&readme);

    // The parser found the README's commands (a broken parser would find none and pass).
    assert!(
        cmds.len() >= 10,
        "only {} commands found in README.md: {cmds:?}",
        cmds.len()
    );
    assert!(
        cmds.iter().any(|c| !c.shown.is_empty()),
        "no command with shown output found"
    );
    for (text, why) in NOT_RUN {
        assert!(
            cmds.iter().any(|c| split_comment(&c.text).0 == *text),
            "NOT_RUN lists `{text}` ({why}), which is no longer a command of README.md: remove it"
        );
    }

    let dir = clone_view(&repo, &outs(&cmds));
    let logs = tempfile::tempdir().unwrap();
    let mut failures = Vec::new();
    let t_all = Instant::now();
    for (n, c) in cmds.iter().enumerate() {
        let Some(text) = to_run(&c.text) else {
            let why = NOT_RUN
                .iter()
                .find(|(t, _)| *t == split_comment(&c.text).0)
                .unwrap()
                .1;
            println!("README.md:{}: not run: {}: {why}", c.line, c.text);
            continue;
        };
        let r = run(&text, dir.path(), bin_dir, logs.path(), n);
        println!("README.md:{}: {:6.1} s  {text}", c.line, r.secs);
        let all = format!("{}{}", r.stdout, r.stderr);
        let tail = |s: &str| {
            s.lines()
                .rev()
                .take(15)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect::<Vec<_>>()
                .join("\n")
        };
        if r.code != Some(0) {
            failures.push(format!(
                "README.md:{}: `{text}`: exit {:?} after {:.0} s\n--- stdout (end)\n{}\n--- stderr (end)\n{}",
                c.line, r.code, r.secs, tail(&r.stdout), tail(&r.stderr)
            ));
            continue;
        }
        if let Err(e) = check_shown(&c.shown, &all) {
            failures.push(format!(
                "README.md:{}: `{text}`: the README shows output that it does not print: {e}\n--- real output\n{all}",
                c.line
            ));
        }
        if is_validate(split_comment(&text).0)
            && !all
                .lines()
                .any(|l| l.starts_with("quick run") && l.contains("no requirement is checked"))
        {
            failures.push(format!(
                "README.md:{}: `{text}`: no 'quick run ... no requirement is checked' line\n{}",
                c.line,
                tail(&all)
            ));
        }
    }
    println!(
        "all README commands: {:.1} s",
        t_all.elapsed().as_secs_f64()
    );
    assert!(
        failures.is_empty(),
        "{} README command(s) failed:\n\n{}",
        failures.len(),
        failures.join("\n\n")
    );
}
