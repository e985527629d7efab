//! The command line, top layer of the library: one file per subcommand, its clap arguments
//! and a `run` that calls the library. The `velmap` binary dispatches to these; the Python
//! package parses its keyword options with the same clap arguments (same names, defaults
//! and documentation). Here, what all subcommands share for talking to the terminal:
//! standard output, the error line and internal failures.
//!
//! Exit codes: 0 success (also when standard output is closed early, `velmap ... | head`);
//! 2 any error (bad input, bad option, a full standard output), reported as one line
//! `velmap: error: ...` on standard error; 101 an internal failure (a bug), one line unless
//! `--debug` asks for a backtrace.

/// Every line the subcommands print goes through [`stdout_line`] (this shadows the standard
/// macro in the subcommand modules).
macro_rules! println {
    () => { $crate::cli::stdout_line(format_args!("")) };
    ($($t:tt)*) => { $crate::cli::stdout_line(format_args!($($t)*)) };
}

pub mod bench;
pub mod common;
pub mod compare;
pub mod demo;
pub mod fit;
pub mod info;
pub mod map;
pub mod pair;
pub mod redshift;
pub mod simulate;
pub mod survey;
pub mod validate;
pub mod validate_global;
pub mod validate_realistic;

use std::io::Write;

/// Write one line to standard output. A closed reader (broken pipe) ends the run quietly
/// with exit 0, as Unix filters do; any other write failure (a full disk behind `>`) ends it
/// with exit 2 and one sentence.
pub fn stdout_line(args: std::fmt::Arguments) {
    let mut out = std::io::stdout().lock();
    let r = out.write_fmt(args).and_then(|_| out.write_all(b"\n"));
    if let Err(e) = r {
        stdout_failed(e);
    }
}

/// Flush standard output at the end of a run, with the same rules as [`stdout_line`].
pub fn finish_stdout() {
    if let Err(e) = std::io::stdout().lock().flush() {
        stdout_failed(e);
    }
}

fn stdout_failed(e: std::io::Error) -> ! {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        std::process::exit(0);
    }
    let msg = e.to_string();
    let msg = msg.split(" (os error").next().unwrap_or("").to_lowercase();
    fail(&format!("cannot write to standard output: {msg}"), None);
}

/// Print the error line (control characters escaped, so that bytes from a hostile input
/// cannot drive the terminal) and, with `--debug`, the error's internal form; exit 2.
pub fn fail(msg: &str, debug: Option<String>) -> ! {
    let mut err = std::io::stderr().lock();
    let _ = writeln!(err, "velmap: error: {}", printable(msg));
    if let Some(d) = debug {
        let _ = writeln!(err, "velmap: debug: {}", printable(&d));
    }
    // Whatever was printed before the error still reaches a pipe.
    let _ = std::io::stdout().lock().flush();
    std::process::exit(2);
}

/// `s` with control characters (newlines included) written as `\u{..}` escapes.
pub fn printable(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_control() {
                c.escape_unicode().to_string()
            } else {
                c.to_string()
            }
        })
        .collect()
}

/// Internal failures (panics: a bug, never bad input) print one line naming where it
/// happened and exit 101; `debug` adds the backtrace whatever RUST_BACKTRACE says.
pub fn install_panic_hook(debug: bool) {
    std::panic::set_hook(Box::new(move |info| {
        let what = info
            .payload()
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| info.payload().downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "unknown failure".into());
        let at = info
            .location()
            .map(|l| format!(" at {}:{}", l.file(), l.line()))
            .unwrap_or_default();
        let mut err = std::io::stderr().lock();
        let _ = writeln!(
            err,
            "velmap: internal error: {}{at} (a bug: please report it{})",
            printable(&what),
            if debug {
                ""
            } else {
                "; --debug prints a backtrace"
            }
        );
        if debug {
            let _ = writeln!(err, "{}", std::backtrace::Backtrace::force_capture());
        }
    }));
}
