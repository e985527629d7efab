//! Faults and aborts (issue 12): the output and abort paths keep the promise the readers
//! keep. Every test runs the built `velmap` binary as a child process (set `VELMAP_BIN` to
//! run them against another build, e.g. the main branch's) on a small mock cube and checks:
//! exit code 0 or 2, at most one line on stderr, and an `--out` that holds the complete old
//! set or the complete new set of outputs with nothing else beside it, whatever happens to
//! the process (kill -9, SIGTERM, a second run on the same `--out`, a closed or full
//! standard output).
mod common;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

fn bin() -> PathBuf {
    std::env::var_os("VELMAP_BIN")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_velmap")))
}

/// A `velmap` command; RUST_BACKTRACE is set so that any backtrace would show up.
fn cmd(args: &[&str], cwd: &Path) -> Command {
    let mut c = Command::new(bin());
    c.args(args)
        .current_dir(cwd)
        .env("RUST_BACKTRACE", "1")
        .stdin(Stdio::null());
    c
}

/// Run to the end, killing the child after `limit` (then `None`).
fn run_limited(mut c: Command, limit: Duration) -> Option<Output> {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn velmap");
    let t0 = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            return Some(child.wait_with_output().unwrap());
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn run(args: &[&str], cwd: &Path) -> Output {
    run_limited(cmd(args, cwd), Duration::from_secs(120)).expect("velmap did not finish in 120 s")
}

/// The failure contract: exit 2, exactly one line on stderr containing every `expect`.
fn refused(o: &Output, expect: &[&str]) -> String {
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(2), "exit {:?}: {e}", o.status);
    assert_eq!(e.lines().count(), 1, "stderr should be one line: {e}");
    for x in expect {
        assert!(e.contains(x), "expected {x:?} in: {e}");
    }
    e
}

fn ok(o: &Output) {
    assert_eq!(
        o.status.code(),
        Some(0),
        "exit {:?}: {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

fn listing(d: &Path) -> Vec<String> {
    let mut v: Vec<String> = match std::fs::read_dir(d) {
        Ok(r) => r
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect(),
        Err(_) => return Vec::new(),
    };
    v.sort();
    v
}

fn contents(d: &Path) -> BTreeMap<String, Vec<u8>> {
    listing(d)
        .into_iter()
        .map(|n| {
            let b = std::fs::read(d.join(&n)).unwrap_or_default();
            (n, b)
        })
        .collect()
}

/// The small-hexagon mock cube (21 × 21 spaxels, ~200 with data), written once per test
/// process to one fixed path in cargo's test scratch directory (rewritten each time under
/// a temporary name and renamed, so runs neither pile up files nor see a half-written one).
fn cube() -> &'static Path {
    static CUBE: OnceLock<PathBuf> = OnceLock::new();
    CUBE.get_or_init(|| {
        let d = Path::new(env!("CARGO_TARGET_TMPDIR"));
        std::fs::create_dir_all(d).unwrap();
        let p = d.join("faults-small-hexagon.fits");
        let tmp = d.join(format!("faults-small-hexagon.fits.{}", std::process::id()));
        let mock = common::mocks::small_hexagon(50.0, 1);
        velmap::cube::write::write_logcube(&mock.cube, &tmp).unwrap();
        std::fs::rename(&tmp, &p).unwrap();
        p
    })
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A finished `velmap map` output directory of the mock in `dir/name`.
fn map_dir(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let out = dir.join(name);
    let mut a = vec!["map", s(cube()), "--out", s(&out)];
    a.extend_from_slice(extra);
    ok(&run(&a, dir));
    out
}

#[test]
fn a_closed_stdout_ends_quietly_and_a_full_one_is_one_error() {
    let d = tempfile::tempdir().unwrap();
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let spectra = data.join("MaNGA_test_spectra.fits.gz");
    let (a, b) = (data.join("spaxel-38-26.txt"), data.join("spaxel-38-38.txt"));
    // The reader is gone before velmap prints (`velmap redshift ... | :`).
    for args in [
        vec!["redshift", s(&spectra)],
        vec!["pair", s(&a), s(&b), "--z", "0.0282"],
    ] {
        let mut child = cmd(&args, d.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        drop(child.stdout.take());
        let o = child.wait_with_output().unwrap();
        assert_eq!(
            o.status.code(),
            Some(0),
            "{args:?}: {:?} {}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            o.stderr.is_empty(),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    // A full standard output: exit 2, one sentence; the map outputs are complete.
    let full = || {
        std::fs::OpenOptions::new()
            .write(true)
            .open("/dev/full")
            .unwrap()
    };
    let o = cmd(&["pair", s(&a), s(&b), "--z", "0.0282"], d.path())
        .stdout(full())
        .output()
        .unwrap();
    refused(&o, &["standard output"]);
    let out = d.path().join("m");
    let o = cmd(&["map", s(cube()), "--out", s(&out)], d.path())
        .stdout(full())
        .output()
        .unwrap();
    refused(&o, &["standard output"]);
    assert_eq!(
        listing(&out).len(),
        velmap::output::local::LOCAL_OUTPUTS.len() + velmap::output::local::LOCAL_FIGURES.len(),
        "{:?}",
        listing(&out)
    );
    assert_eq!(listing(d.path()), ["m"]);
}

#[test]
fn non_finite_or_silly_options_are_refused_at_once() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("o");
    for (opt, name) in [
        ("--pa=nan", "--pa"),
        ("--pa=inf", "--pa"),
        ("--pa=-1e300", "--pa"),
        ("--delta=nan", "delta"),
        ("--search-kms=nan", "search"),
    ] {
        let o = run_limited(
            cmd(&["map", s(cube()), "--out", s(&out), opt], d.path()),
            Duration::from_secs(20),
        )
        .unwrap_or_else(|| panic!("{opt}: still running after 20 s"));
        refused(&o, &[name]);
    }
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let (a, b) = (data.join("spaxel-38-26.txt"), data.join("spaxel-38-38.txt"));
    for (opt, name) in [
        ("--line-half-width-kms=nan", "--line-half-width-kms"),
        ("--max-wave-aa=nan", "--max-wave-aa"),
    ] {
        let o = run(&["pair", s(&a), s(&b), "--z", "0.0282", opt], d.path());
        refused(&o, &[name]);
    }
    let m = map_dir(d.path(), "m", &[]);
    for (opt, name) in [("--thin=0", "--thin"), ("--pa=nan", "--pa")] {
        let o = run_limited(
            cmd(
                &["fit", s(&m), "--out", s(&out), "--method", "laplace", opt],
                d.path(),
            ),
            Duration::from_secs(20),
        )
        .unwrap_or_else(|| panic!("{opt}: still running after 20 s"));
        refused(&o, &[name]);
    }
    // Nothing was created for the refused runs.
    assert_eq!(listing(d.path()), ["m"]);
}

/// Replace field `col` of data row `row` (0-based, after the header) of a CSV file.
fn edit_csv(path: &Path, header_starts: &str, row: usize, col: &str, value: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut out = String::new();
    let mut header: Vec<String> = Vec::new();
    let mut k = 0usize;
    for line in text.lines() {
        if line.starts_with('#') || line.trim().is_empty() {
            out += line;
        } else if header.is_empty() {
            assert!(line.starts_with(header_starts), "{line}");
            header = line.split(',').map(|x| x.to_string()).collect();
            out += line;
        } else {
            let mut f: Vec<String> = line.split(',').map(|x| x.to_string()).collect();
            if k == row {
                let i = header.iter().position(|h| h == col).unwrap();
                f[i] = value.to_string();
            }
            k += 1;
            out += &f.join(",");
        }
        out.push('\n');
    }
    std::fs::write(path, out).unwrap();
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for n in listing(from) {
        std::fs::copy(from.join(&n), to.join(&n)).unwrap();
    }
}

#[test]
fn edge_rows_outside_the_grid_or_out_of_range_are_refused_naming_the_file() {
    let d = tempfile::tempdir().unwrap();
    let m = map_dir(d.path(), "m", &[]);
    let fit = d.path().join("f");
    ok(&run(
        &[
            "fit",
            s(&m),
            "--out",
            s(&fit),
            "--model",
            "gaussian",
            "--method",
            "laplace",
        ],
        d.path(),
    ));
    let limit = Duration::from_secs(30);
    // pairs.csv of a map directory: a coordinate far outside, just outside the 21 × 21
    // grid, and velocity differences no spectrum pair can have.
    for (col, value, expect) in [
        ("a_x", "99999", "99999"),
        ("b_y", "21", ",21"),
        ("dv_kms", "1e308", "dv_kms"),
        ("sigma_kms", "0", "sigma_kms"),
        ("dv_kms", "inf", "dv_kms"),
    ] {
        let bad = d.path().join("bad");
        let _ = std::fs::remove_dir_all(&bad);
        copy_dir(&m, &bad);
        edit_csv(&bad.join("pairs.csv"), "a_x,", 5, col, value);
        let out = d.path().join("o");
        let o = run_limited(
            cmd(
                &[
                    "fit",
                    s(&bad),
                    "--out",
                    s(&out),
                    "--model",
                    "gaussian",
                    "--method",
                    "laplace",
                ],
                d.path(),
            ),
            limit,
        )
        .unwrap_or_else(|| panic!("{col}={value}: still running after {limit:?}"));
        refused(&o, &["pairs.csv", expect]);
        assert!(!out.exists());
    }
    // edges.csv of a fit.
    for (col, value) in [("dv_kms", "1e308"), ("ax", "1e300"), ("sigma_kms", "-1")] {
        let e = d.path().join("edges.csv");
        std::fs::copy(fit.join("edges.csv"), &e).unwrap();
        edit_csv(&e, "a,b,", 3, col, value);
        let out = d.path().join("o");
        let o = run_limited(
            cmd(
                &[
                    "fit",
                    s(&e),
                    "--out",
                    s(&out),
                    "--model",
                    "gaussian",
                    "--method",
                    "laplace",
                ],
                d.path(),
            ),
            limit,
        )
        .unwrap_or_else(|| panic!("{col}={value}: still running after {limit:?}"));
        refused(&o, &["edges.csv", col]);
    }
}

/// The names `velmap map` writes.
fn map_names() -> Vec<String> {
    let mut v: Vec<String> = velmap::output::local::LOCAL_OUTPUTS
        .iter()
        .chain(velmap::output::local::LOCAL_FIGURES)
        .map(|s| s.to_string())
        .collect();
    v.sort();
    v
}

#[test]
fn a_failed_forced_commit_never_leaves_a_mixed_set() {
    let d = tempfile::tempdir().unwrap();
    // The old set is made with another smoothing length, so every estimate differs.
    let out = map_dir(d.path(), "out", &["--technique", "center", "--delta", "3"]);
    // One output name is now a directory (with a file in it).
    std::fs::remove_file(out.join("velocity_map.png")).unwrap();
    std::fs::create_dir(out.join("velocity_map.png")).unwrap();
    std::fs::write(out.join("velocity_map.png/x"), "x").unwrap();
    let old = contents(&out);
    let o = run(&["map", s(cube()), "--out", s(&out), "--force"], d.path());
    let now = contents(&out);
    match o.status.code() {
        Some(0) => {
            assert_eq!(listing(&out), map_names());
            // The estimates differ (another smoothing length), so these files must be new;
            // a figure may legitimately be identical (the patch map of a small hexagon).
            for n in ["maps.fits", "pairs.csv", "summary.json"] {
                assert_ne!(now.get(n), old.get(n), "{n} is still the old file");
            }
        }
        _ => {
            refused(&o, &[]);
            assert_eq!(now, old, "a failed commit changed the old set");
        }
    }
    assert_eq!(listing(d.path()), ["out"], "stray files beside --out");
}

/// Poll `parent` until `pred(listing)` or `limit`.
fn wait_for(parent: &Path, child: &mut Child, limit: Duration, pred: &dyn Fn(&[String]) -> bool) {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if pred(&listing(parent)) || child.try_wait().unwrap().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_micros(500));
    }
}

fn staging_files(parent: &Path) -> usize {
    listing(parent)
        .iter()
        .filter(|n| n.contains(".velmap-staging-"))
        .map(|n| listing(&parent.join(n)).len())
        .sum()
}

/// How a run is interrupted.
#[derive(Clone, Copy, Debug)]
enum Kill {
    /// After this long.
    After(Duration),
    /// Once the staging directory holds at least this many files.
    StagedFiles(usize),
}

fn interrupt(child: &mut Child, parent: &Path, how: Kill, sigterm: bool) {
    match how {
        Kill::After(t) => {
            let t0 = Instant::now();
            while t0.elapsed() < t && child.try_wait().unwrap().is_none() {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        Kill::StagedFiles(n) => wait_for(parent, child, Duration::from_secs(60), &|_| {
            staging_files(parent) >= n
        }),
    }
    if sigterm {
        // SAFETY: a signal to our own child.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    } else {
        let _ = child.kill();
    }
    let _ = child.wait();
}

/// After an interrupted run into `parent/out`: `out` is absent or exactly the old set or a
/// complete new set (every file that differs between `old` and `new` is from one of them),
/// and beside it only velmap's own work names (which the next run removes).
fn check_after_kill(
    parent: &Path,
    out: &Path,
    names: &[String],
    old: Option<&BTreeMap<String, Vec<u8>>>,
    new: &BTreeMap<String, Vec<u8>>,
    what: &str,
) -> &'static str {
    for n in listing(parent) {
        assert!(
            n == "out" || n == "keep" || (n.starts_with(".out.velmap-")),
            "{what}: stray {n} beside --out"
        );
    }
    if !out.exists() {
        assert!(old.is_none(), "{what}: the old set disappeared");
        return "absent";
    }
    assert_eq!(listing(out), names, "{what}: incomplete set");
    let now = contents(out);
    let Some(old) = old else { return "new" };
    let differ: Vec<&String> = names.iter().filter(|n| old[*n] != new[*n]).collect();
    assert!(!differ.is_empty());
    let from_old = differ.iter().filter(|n| now[**n] == old[**n]).count();
    assert!(
        from_old == 0 || from_old == differ.len(),
        "{what}: mixed set: {from_old} of {} differing files are old",
        differ.len()
    );
    if from_old == 0 {
        "new"
    } else {
        "old"
    }
}

/// Run `args` (with `--out parent/out` appended) interrupted at each of `points`, with and
/// without an old set, and check the outcome each time and the next run's.
fn kill_at_points(
    args: &[&str],
    old_args: &[&str],
    names: &[String],
    points: &[(Kill, bool)],
) -> Vec<String> {
    let mut outcomes = Vec::new();
    let d = tempfile::tempdir().unwrap();
    let keep = d.path().join("keep");
    std::fs::create_dir(&keep).unwrap();
    // Reference outputs of the old and new settings, uninterrupted.
    let with_out = |a: &[&str], out: &Path, force: bool| -> Command {
        let mut v: Vec<&str> = a.to_vec();
        v.push("--out");
        v.push(out.to_str().unwrap());
        if force {
            v.push("--force");
        }
        cmd(&v, d.path())
    };
    let r_old = keep.join("old");
    let r_new = keep.join("new");
    ok(&with_out(old_args, &r_old, false).output().unwrap());
    ok(&with_out(args, &r_new, false).output().unwrap());
    let (old, new) = (contents(&r_old), contents(&r_new));
    assert_eq!(listing(&r_new), names);
    let out = d.path().join("out");
    for &(how, sigterm) in points {
        for with_old in [false, true] {
            let _ = std::fs::remove_dir_all(&out);
            if with_old {
                copy_dir(&r_old, &out);
            }
            let what =
                format!("{args:?} interrupted {how:?} (SIGTERM {sigterm}, old set {with_old})");
            let mut child = with_out(args, &out, with_old)
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .unwrap();
            interrupt(&mut child, d.path(), how, sigterm);
            let state =
                check_after_kill(d.path(), &out, names, with_old.then_some(&old), &new, &what);
            outcomes.push(format!(
                "{how:?}/{}: {state}",
                if with_old { "old" } else { "fresh" }
            ));
            // The next run without --force: succeeds where nothing was committed, refuses
            // cleanly where a set exists; either way it clears the stale work files.
            let o = with_out(args, &out, false).output().unwrap();
            if state == "absent" {
                ok(&o);
                assert_eq!(listing(&out), names, "{what}: next run");
            } else {
                refused(&o, &["already exists", "--force"]);
                check_after_kill(d.path(), &out, names, with_old.then_some(&old), &new, &what);
            }
            assert_eq!(
                listing(d.path()),
                ["keep", "out"],
                "{what}: the next run left work files"
            );
        }
    }
    outcomes
}

#[test]
fn kill_during_map_leaves_the_old_or_the_new_set() {
    let args = ["map", s(cube())];
    let old = ["map", s(cube()), "--technique", "center"];
    let mut points: Vec<(Kill, bool)> = [1, 3, 6, 9]
        .iter()
        .map(|&n| (Kill::StagedFiles(n), false))
        .collect();
    for ms in [150, 500, 900, 1400] {
        points.push((Kill::After(Duration::from_millis(ms)), false));
    }
    points.push((Kill::StagedFiles(4), true));
    let o = kill_at_points(&args, &old, &map_names(), &points);
    println!("{o:#?}");
}

#[test]
fn kill_during_fit_leaves_the_old_or_the_new_set() {
    let d = tempfile::tempdir().unwrap();
    let m = map_dir(d.path(), "m", &[]);
    let args = [
        "fit",
        s(&m),
        "--model",
        "gaussian",
        "--draws",
        "1500",
        "--tune",
        "300",
    ];
    let old = ["fit", s(&m), "--model", "gaussian", "--method", "laplace"];
    let mut names: Vec<String> = velmap::output::posterior::FIT_OUTPUTS
        .iter()
        .map(|s| s.to_string())
        .collect();
    names.sort();
    let mut points: Vec<(Kill, bool)> = [1, 4, 8]
        .iter()
        .map(|&n| (Kill::StagedFiles(n), false))
        .collect();
    for ms in [300, 1000] {
        points.push((Kill::After(Duration::from_millis(ms)), false));
    }
    points.push((Kill::After(Duration::from_millis(600)), true));
    let o = kill_at_points(&args, &old, &names, &points);
    println!("{o:#?}");
}

#[test]
fn two_runs_on_one_out_never_both_write_it() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("out");
    let spawn = || {
        cmd(&["map", s(cube()), "--out", s(&out)], d.path())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };
    let lock = d.path().join(".out.velmap-lock");
    for trial in 0..6 {
        let _ = std::fs::remove_dir_all(&out);
        // Trials 0-2: both started together. Trials 3-5: the second starts while the first
        // is still computing (its lock file exists; a map of the mock takes ~1 s), so it
        // must be refused at once, not after its own computation.
        let a = spawn();
        if trial >= 3 {
            let t0 = Instant::now();
            while !lock.exists() && t0.elapsed() < Duration::from_secs(3) {
                std::thread::sleep(Duration::from_millis(1));
            }
        }
        let t_b = Instant::now();
        let b = spawn();
        let ob = b.wait_with_output().unwrap();
        let b_s = t_b.elapsed().as_secs_f64();
        let oa = a.wait_with_output().unwrap();
        let codes = [oa.status.code(), ob.status.code()];
        assert_eq!(
            codes.iter().filter(|c| **c == Some(0)).count(),
            1,
            "trial {trial}: exit codes {codes:?}"
        );
        let loser = if codes[0] == Some(0) { &ob } else { &oa };
        let e = refused(loser, &[]);
        if trial >= 3 {
            assert_eq!(codes[0], Some(0), "trial {trial}: the first run failed");
            assert!(e.contains("another velmap run"), "trial {trial}: {e}");
            assert!(
                b_s < 0.5,
                "trial {trial}: the second run took {b_s:.2} s to be refused"
            );
        } else {
            assert!(
                e.contains("another velmap run") || e.contains("already exists"),
                "trial {trial}: {e}"
            );
        }
        assert_eq!(listing(&out), map_names(), "trial {trial}");
        assert_eq!(listing(d.path()), ["out"], "trial {trial}");
    }
}

/// Run with the address space limited to `bytes`.
fn limited_memory(mut c: Command, bytes: u64) -> Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: setrlimit is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        c.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: bytes,
                rlim_max: bytes,
            };
            if libc::setrlimit(libc::RLIMIT_AS, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c
}

#[test]
fn non_fits_input_is_read_in_bounded_memory() {
    let d = tempfile::tempdir().unwrap();
    // The address space is limited to 2 GiB. 64 MB of zeros, gzip-compressed to ~64 kB (a 9 MB .fits.gz of zeros took 2.1 GB).
    let zeros = d.path().join("zeros.fits.gz");
    {
        let f = std::fs::File::create(&zeros).unwrap();
        let mut e = flate2::write::GzEncoder::new(f, flate2::Compression::best());
        let block = vec![0u8; 1 << 20];
        for _ in 0..64 {
            e.write_all(&block).unwrap();
        }
        e.finish().unwrap();
    }
    // A text "line" that never ends.
    let long = d.path().join("long.txt");
    std::fs::write(&long, "1".repeat(8 << 20)).unwrap();
    for f in [Path::new("/dev/zero"), zeros.as_path(), long.as_path()] {
        let mut c = limited_memory(cmd(&["info", s(f)], d.path()), 2 << 30);
        c.env("RAYON_NUM_THREADS", "2");
        let o = run_limited(c, Duration::from_secs(30))
            .unwrap_or_else(|| panic!("{}: still running after 30 s", f.display()));
        refused(&o, &[s(f)]);
    }
}

#[test]
fn an_out_path_with_brackets_or_parentheses_is_an_ordinary_path() {
    // velmap writes FITS through its own writer, which takes any path as it is.
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("a[1](2)");
    let o = run(&["map", s(cube()), "--out", s(&out)], d.path());
    ok(&o);
    assert!(out.join("maps.fits").is_file(), "{:?}", listing(&out));
}

#[test]
fn errors_name_the_file_and_are_one_clean_line() {
    let d = tempfile::tempdir().unwrap();
    // A cube whose redshift cannot be measured (featureless spectra, no Z, no --z).
    let flat = d.path().join("flat.fits");
    common::write_fits(&flat, &common::manga_hdus(3, 3, 3000));
    let o = run(&["map", s(&flat), "--out", "o"], d.path());
    refused(&o, &[s(&flat)]);
    // A model that cannot start on these edges: the message names the input, no backtrace.
    let m = map_dir(d.path(), "m", &[]);
    let o = run(
        &[
            "fit",
            s(&m),
            "--out",
            "o",
            "--model",
            "robust",
            "--draws",
            "50",
            "--tune",
            "50",
        ],
        d.path(),
    );
    let fit_ok = o.status.code() == Some(0);
    if !fit_ok {
        refused(&o, &[s(&m)]);
    }
    // A bad option: one line, not a usage screen.
    let o = run(&["map", s(cube()), "--out", "o", "--bogus"], d.path());
    refused(&o, &["--bogus", "velmap map --help"]);
    let o = run(&["map"], d.path());
    assert_eq!(o.status.code(), Some(2));
    // Control characters from a file are escaped, not sent to the terminal.
    let evil = d.path().join("evil.txt");
    std::fs::write(&evil, "3700 1\n3701 \x1b[31mred\x07\n").unwrap();
    let o = run(&["info", s(&evil)], d.path());
    let e = refused(&o, &[s(&evil)]);
    assert!(!e.bytes().any(|b| b < 0x20 && b != b'\n'), "{e:?}");
    // Nothing was created for the refused runs (`o` only by the fit, when it succeeded).
    let mut expect = vec!["evil.txt", "flat.fits", "m"];
    if fit_ok {
        expect.push("o");
    }
    assert_eq!(listing(d.path()), expect);
}

#[test]
fn a_fifo_or_stdin_reads_like_the_file() {
    let d = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(cube()).unwrap();
    let gz = common::gzip(&bytes);
    let want = run(&["info", s(cube()), "--json"], d.path());
    ok(&want);
    let kind = |o: &Output| -> String {
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        format!(
            "{} {} {} {}",
            v["kind"], v["nx"], v["nwave"], v["good_pixel_fraction"]
        )
    };
    for data in [&bytes, &gz] {
        // stdin
        let mut child = cmd(&["info", "/dev/stdin", "--json"], d.path())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut w = child.stdin.take().unwrap();
        let data2 = data.clone();
        let t = std::thread::spawn(move || {
            let _ = w.write_all(&data2);
        });
        let o = child.wait_with_output().unwrap();
        t.join().unwrap();
        ok(&o);
        assert_eq!(kind(&o), kind(&want));
        // a FIFO
        let fifo = d.path().join("cube.fifo");
        let _ = std::fs::remove_file(&fifo);
        let c = std::ffi::CString::new(s(&fifo)).unwrap();
        // SAFETY: a valid path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let (f2, data2) = (fifo.clone(), data.clone());
        let t = std::thread::spawn(move || {
            let mut w = std::fs::OpenOptions::new().write(true).open(&f2).unwrap();
            let _ = w.write_all(&data2);
        });
        let o = run(&["info", s(&fifo), "--json"], d.path());
        t.join().unwrap();
        ok(&o);
        assert_eq!(kind(&o), kind(&want));
    }
}

#[test]
fn a_header_redshift_outside_the_range_of_z_is_refused() {
    let d = tempfile::tempdir().unwrap();
    let mut h = common::manga_hdus(3, 2, 40);
    h[0].cards.push(common::f("Z", 0.0282));
    let good = common::fits_bytes(&h);
    let p = d.path().join("good.fits");
    std::fs::write(&p, &good).unwrap();
    ok(&run(&["info", s(&p)], d.path()));
    // The same file with the card's value text replaced.
    let at = good
        .chunks(80)
        .position(|c| c.starts_with(b"Z       = "))
        .unwrap()
        * 80;
    for (i, value) in ["-1.0", "NaN", "1E10", "'abc'", ""].iter().enumerate() {
        let mut b = good.clone();
        let card = format!("Z       = {value:>20}");
        b[at..at + 80].copy_from_slice(format!("{card:<80}").as_bytes());
        let p = d.path().join(format!("z{i}.fits"));
        std::fs::write(&p, &b).unwrap();
        let o = run(&["info", s(&p)], d.path());
        refused(&o, &[s(&p), "Z ="]);
    }
}
