//! Progress reporting from long library calls, and their cancellation, without tying the
//! library to a terminal.
//!
//! The library calls a [`Progress`]; the CLI passes a terminal bar or, when stderr is not a
//! terminal (batch logs, Jupyter), [`LineProgress`], which prints a line now and then; the
//! Python package passes one that forwards to a Python callback and asks for a stop when
//! the user presses Ctrl-C; tests and library users pass [`NoProgress`].

use std::io::Write;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Receives progress of a long computation. Implementations must be cheap and thread-safe:
/// `inc` and `cancelled` are called from rayon worker threads.
pub trait Progress: Sync {
    /// A new stage begins with `total` units of work.
    fn stage(&self, name: &str, total: u64);
    /// `n` more units of the current stage are done.
    fn inc(&self, n: u64);
    /// The current stage is done.
    fn finish_stage(&self) {}
    /// Whether the caller asked the computation to stop. Long loops skip their remaining
    /// work when this turns true and the call returns [`crate::Error::Interrupted`].
    fn cancelled(&self) -> bool {
        false
    }
    /// `Err(Error::Interrupted)` when [`Progress::cancelled`], else `Ok`.
    fn check(&self) -> crate::Result<()> {
        if self.cancelled() {
            Err(crate::Error::Interrupted)
        } else {
            Ok(())
        }
    }
}

/// Reports nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn stage(&self, _name: &str, _total: u64) {}
    fn inc(&self, _n: u64) {}
}

/// Progress as plain lines on stderr, at most one every `every` (and one when a stage ends):
/// `velmap: pairs 1200/2739 (43.8%) 4.1 s`. For logs and notebooks, where a redrawn bar
/// either vanishes or floods the output.
#[derive(Debug)]
pub struct LineProgress {
    every: Duration,
    state: Mutex<LineState>,
}

#[derive(Debug)]
struct LineState {
    name: String,
    total: u64,
    done: u64,
    started: Instant,
    last: Instant,
}

impl LineProgress {
    /// A reporter printing at most one line every `every`.
    pub fn new(every: Duration) -> Self {
        let now = Instant::now();
        LineProgress {
            every,
            state: Mutex::new(LineState {
                name: String::new(),
                total: 0,
                done: 0,
                started: now,
                last: now,
            }),
        }
    }

    fn line(s: &LineState) -> String {
        let pct = if s.total > 0 {
            format!(" ({:.1}%)", 100.0 * s.done as f64 / s.total as f64)
        } else {
            String::new()
        };
        format!(
            "velmap: {} {}/{}{} {:.1} s",
            s.name,
            s.done,
            s.total,
            pct,
            s.started.elapsed().as_secs_f64()
        )
    }

    fn emit(line: &str) {
        // A progress line that cannot be written is not worth failing the computation for.
        let _ = writeln!(std::io::stderr().lock(), "{line}");
    }
}

impl Progress for LineProgress {
    fn stage(&self, name: &str, total: u64) {
        let mut s = self.state.lock().expect("progress lock");
        let now = Instant::now();
        *s = LineState {
            name: name.to_string(),
            total,
            done: 0,
            started: now,
            last: now,
        };
    }
    fn inc(&self, n: u64) {
        let mut s = self.state.lock().expect("progress lock");
        s.done += n;
        if s.last.elapsed() >= self.every {
            s.last = Instant::now();
            Self::emit(&Self::line(&s));
        }
    }
    fn finish_stage(&self) {
        // Stages shorter than one period end silently: a short run's log (and its one error
        // line, the failure contract of the CLI) is not cluttered by progress.
        let s = self.state.lock().expect("progress lock");
        if !s.name.is_empty() && s.started.elapsed() >= self.every {
            Self::emit(&format!("{} done", Self::line(&s)));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_follows_cancelled() {
        struct Stop;
        impl Progress for Stop {
            fn stage(&self, _: &str, _: u64) {}
            fn inc(&self, _: u64) {}
            fn cancelled(&self) -> bool {
                true
            }
        }
        assert!(NoProgress.check().is_ok());
        assert!(matches!(Stop.check(), Err(crate::Error::Interrupted)));
    }

    #[test]
    fn line_progress_counts_and_formats() {
        let p = LineProgress::new(Duration::from_secs(3600));
        p.stage("pairs", 4);
        p.inc(1);
        p.inc(2);
        let s = p.state.lock().unwrap();
        assert_eq!(s.done, 3);
        let l = LineProgress::line(&s);
        assert!(l.starts_with("velmap: pairs 3/4 (75.0%) "), "{l}");
    }
}
