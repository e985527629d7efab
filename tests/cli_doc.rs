//! docs/cli.md is the `--help` of every subcommand, verbatim: this test regenerates it from
//! the binary and fails when the file is out of date (an option added, renamed or re-documented
//! without the docs following). After an intended CLI change:
//!
//! ```text
//! VELMAP_BLESS=1 cargo test --release --test cli_doc
//! ```

use std::path::PathBuf;
use std::process::Command;

fn help(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_velmap"))
        .args(args)
        .arg("--help")
        .output()
        .expect("run velmap --help");
    assert!(out.status.success(), "velmap {args:?} --help failed");
    String::from_utf8(out.stdout).expect("help is UTF-8")
}

/// The subcommands listed under "Commands:" of the top-level help (without `help`).
fn subcommands(top: &str) -> Vec<String> {
    top.lines()
        .skip_while(|l| !l.starts_with("Commands:"))
        .skip(1)
        .take_while(|l| l.starts_with("  "))
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .filter(|c| c != "help")
        .collect()
}

/// The exit codes and the output guarantee, as tests/faults.rs and tests/bad_input.rs check them.
const GUARANTEES: &str = r#"
## Exit codes and the output guarantee

Exit codes (checked by `tests/faults.rs` and `tests/bad_input.rs`):

- **0**: success. Also when standard output is closed before velmap has printed everything
  (`velmap redshift FILE | head -1`): the run ends quietly, as Unix filters do.
- **2**: any error: an unreadable or malformed input file (cube, edge CSV, header keyword such
  as `Z` outside (-0.01, 10)), a bad option value (non-finite numbers such as `--pa=nan`
  included), a misspelt option, an output that cannot be written, a full standard output,
  another run writing the same `--out`. Standard error holds exactly one line,
  `velmap: error: ...`, naming the file or option and the problem, with control characters
  escaped; `--debug` adds a second line with the error's internal form. Nothing on standard
  error depends on `RUST_BACKTRACE`.
- **101**: an internal failure (a bug, never bad input): one line `velmap: internal error:
  ... at FILE:LINE`; `--debug` adds a backtrace.

Inputs are read once, from the start, so a pipe or FIFO (`velmap info /dev/stdin < cube.fits.gz`)
reads like the file. A file that is not FITS is refused within its first 4096-byte line, a
gzip-compressed FITS file once more than 16 MiB follow its last HDU, and a plain FITS file
whose HDU declares more data than the file holds before anything is allocated.

Output directories (`--out DIR` of `map`, `fit`, `simulate`, `validate`, `compare` (default
`MAPDIR/compare`), and `DIR/mock`,
`DIR/map`, `DIR/fit` of `demo`, each a set of its own):

1. Before any work, velmap takes an exclusive lock, the file `.DIR.velmap-lock` beside `DIR`;
   a second run on the same `DIR` is refused (exit 2) while the first one holds it.
2. Without `--force`, a run any of whose outputs already exists in `DIR` is refused before any
   work, and `DIR` is left as it was. A run refused for any reason does not create `DIR`
   (missing parent directories of `DIR` are created before the lock is taken).
3. The outputs are written into a staging directory `.DIR.velmap-staging-PID` beside `DIR`,
   and the finished set replaces `DIR` with one atomic rename (`renameat2` exchange). Files in
   `DIR` that are not outputs of the run are kept; with `--force`, old outputs of the run's
   kind that the new run does not write are removed with the old set. An existing `DIR` with
   more than 10000 entries is refused.
4. Whatever stops the run (an error, SIGTERM, kill -9, a crash) at whatever point, `DIR` holds
   either the complete old set or the complete new set, never a mixture, and never a
   temporary file. What a killed run leaves beside `DIR` (its staging directory and the lock
   file) is recognised by name and removed by the next run on `DIR`.
"#;

fn generate() -> String {
    let top = help(&[]);
    let mut doc = String::from("# velmap command line\n\n");
    doc.push_str(&format!(
        "Generated from `velmap COMMAND --help` (velmap {}); every option's unit and default are \
         in its help line. Exit codes and the output guarantee: see the last section.\n\n",
        env!("CARGO_PKG_VERSION")
    ));
    doc.push_str(&format!("```\n{}```\n", top));
    let subs = subcommands(&top);
    assert!(subs.len() >= 8, "expected the subcommands, got {subs:?}");
    for sub in subs {
        doc.push_str(&format!("\n## velmap {sub}\n\n```\n{}```\n", help(&[&sub])));
    }
    doc.push_str(GUARANTEES);
    doc
}

#[test]
fn cli_doc_is_current() {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("docs/cli.md");
    let now = generate();
    if std::env::var_os("VELMAP_BLESS").is_some() {
        std::fs::write(&path, &now).expect("write docs/cli.md");
        return;
    }
    let stored = std::fs::read_to_string(&path).expect("read docs/cli.md");
    if stored != now {
        let first = stored
            .lines()
            .zip(now.lines())
            .position(|(a, b)| a != b)
            .unwrap_or(stored.lines().count().min(now.lines().count()));
        panic!(
            "docs/cli.md is out of date (first difference at line {}: {:?} vs {:?}); \
             regenerate with VELMAP_BLESS=1 cargo test --release --test cli_doc",
            first + 1,
            stored.lines().nth(first),
            now.lines().nth(first)
        );
    }
}
