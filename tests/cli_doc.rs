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

fn generate() -> String {
    let top = help(&[]);
    let mut doc = String::from("# velmap command line\n\n");
    doc.push_str(&format!(
        "Generated from `velmap COMMAND --help` (velmap {}); every option's unit and default are \
         in its help line. Exit code 0 on success, 2 on bad input or a bad option (one sentence \
         on stderr, no partial output).\n\n",
        env!("CARGO_PKG_VERSION")
    ));
    doc.push_str(&format!("```\n{}```\n", top));
    let subs = subcommands(&top);
    assert!(subs.len() >= 8, "expected the subcommands, got {subs:?}");
    for sub in subs {
        doc.push_str(&format!("\n## velmap {sub}\n\n```\n{}```\n", help(&[&sub])));
    }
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
