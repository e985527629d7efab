//! `velmap survey`: a run over small mocks (one corrupt), its records and table, a second
//! run that does no work, a task killed midway and resumed (no duplicate or partial
//! outputs), shards that partition the sample, and the Slurm script.
#[path = "common/fits_file.rs"]
mod fits_file;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};
use velmap::mock::output::{write_mock, TemplateSource};
use velmap::mock::{load_mock, simulate};

const VELMAP: &str = env!("CARGO_BIN_EXE_velmap");
/// Fast fit settings (the survey machinery, not the sampler, is under test).
const FAST_FIT: &[&str] = &["--chains", "2", "--tune", "150", "--draws", "150"];

fn small_mock(dir: &Path, seed: u64) -> PathBuf {
    let cfg = load_mock(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/slurm/survey-small.toml")
            .to_str()
            .unwrap(),
    )
    .unwrap();
    let mock = simulate(&cfg, seed, None).unwrap();
    let mut out = velmap::OutputSet::new(dir, false).unwrap();
    write_mock(&mock, &TemplateSource { file: None, z: 0.0 }, &mut out).unwrap();
    out.commit().unwrap();
    dir.join("cube.fits")
}

/// A sample of `n` good small mocks and one corrupt cube (`bad`), with its manifest.
fn sample(root: &Path, n: usize) -> PathBuf {
    let mut m = String::from("id,path,re\n");
    for k in 0..n {
        let id = format!("g{k}");
        small_mock(&root.join("cubes").join(&id), 10 + k as u64);
        // relative paths are relative to the manifest
        m += &format!("{id},cubes/{id}/cube.fits,\n");
    }
    std::fs::write(
        root.join("cubes/bad.fits"),
        b"SIMPLE  =  this is not a FITS cube",
    )
    .unwrap();
    m += "bad,cubes/bad.fits,4\n";
    let p = root.join("manifest.csv");
    std::fs::write(&p, m).unwrap();
    p
}

fn velmap(args: &[&str]) -> (i32, String, String) {
    let o = Command::new(VELMAP)
        .args(args)
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .unwrap();
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn record(out: &Path, id: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join(id).join("status.json")).unwrap())
        .unwrap()
}

fn mtime(p: &Path) -> SystemTime {
    std::fs::metadata(p).unwrap().modified().unwrap()
}

/// Every file under `dir` (relative), directories excluded.
fn tree(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.file_type().unwrap().is_dir() {
                stack.push(e.path());
            } else {
                out.push(e.path().strip_prefix(dir).unwrap().display().to_string());
            }
        }
    }
    out.sort();
    out
}

/// A done galaxy's directory holds exactly its record's files, the record and the lock.
fn assert_complete(out: &Path, id: &str) {
    let rec = record(out, id);
    assert_eq!(rec["status"], "done", "{id}: {rec}");
    let mut want: Vec<String> = rec["files"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap().to_string())
        .collect();
    assert!(want.iter().any(|f| f == "map/maps.fits"), "{want:?}");
    assert!(want.iter().any(|f| f == "fit/posterior.fits"), "{want:?}");
    want.push("status.json".into());
    want.push(".lock".into());
    want.sort();
    assert_eq!(tree(&out.join(id)), want, "{id}");
}

#[test]
fn run_records_every_galaxy_skips_on_rerun_and_collects_one_table() {
    let d = tempfile::tempdir().unwrap();
    let manifest = sample(d.path(), 2);
    let out = d.path().join("out");
    let (m, o) = (manifest.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["survey", "run", m, "--out", o];
    args.extend(FAST_FIT);
    let (code, stdout, stderr) = velmap(&args);
    assert_eq!(code, 0, "{stdout}\n{stderr}");
    for id in ["g0", "g1"] {
        assert_complete(&out, id);
        let rec = record(&out, id);
        assert!(rec["fit"]["max_rhat"].as_f64().unwrap() < 1.2, "{rec}");
        // the small mock rotates at ~100-170 km/s projected; the summary must see it
        // Independent check: on the major axis the mock's speed is exactly its 1-D curve,
        // |V(R)| = 170 tanh(R / 7.5) - 0.133 R km/s (tests/slurm/survey-small.toml).
        let rot = &rec["rotation"];
        assert_eq!(rot["re_source"], "half-light");
        let re = rot["re_spaxels"].as_f64().unwrap();
        assert!(re > 3.0 && re < 9.0, "{id}: R_e = {re} spaxels");
        let truth = 170.0 * (re / 7.5).tanh() - 0.133 * re;
        let (v1, e1) = (
            rot["v_1re_kms"].as_f64().unwrap(),
            rot["v_1re_err_kms"].as_f64().unwrap(),
        );
        assert!(e1 > 0.0 && e1 < 15.0, "{id}: error {e1}");
        assert!(
            (v1 - truth).abs() < 4.0 * e1 + 5.0,
            "{id}: V(1 Re) = {v1} ± {e1}, truth {truth}"
        );
        // 2 R_e lies outside the 9-spaxel footprint: no value, not a made-up one
        assert!(rot["v_2re_kms"].is_null());
    }
    // the corrupt cube: failed, at the read stage, its one-sentence reason names the file
    let bad = record(&out, "bad");
    assert_eq!(bad["status"], "failed");
    assert_eq!(bad["stage"], "read");
    let reason = bad["reason"].as_str().unwrap();
    assert!(
        reason.contains("bad.fits") && !reason.contains('\n'),
        "{reason}"
    );
    assert_eq!(tree(&out.join("bad")), [".lock", "status.json"]);
    assert!(
        stdout.contains("shard 0/1: 2 done and 1 failed now"),
        "{stdout}"
    );

    // A second run does no work: every galaxy skipped, no record rewritten.
    let before: Vec<SystemTime> = ["g0", "g1", "bad"]
        .iter()
        .map(|id| mtime(&out.join(id).join("status.json")))
        .collect();
    let (code, stdout, _) = velmap(&args);
    assert_eq!(code, 0);
    assert!(
        stdout.contains("0 done and 0 failed now; skipped 2 done, 1 failed"),
        "{stdout}"
    );
    let after: Vec<SystemTime> = ["g0", "g1", "bad"]
        .iter()
        .map(|id| mtime(&out.join(id).join("status.json")))
        .collect();
    assert_eq!(before, after);

    // status and collect
    let (code, stdout, _) = velmap(&["survey", "status", o]);
    assert_eq!(code, 0);
    assert!(
        stdout.contains("3 galaxies: 2 done, 1 failed, 0 running, 0 pending"),
        "{stdout}"
    );
    assert!(stdout.contains("failed   bad (read): "), "{stdout}");
    let (code, stdout, stderr) = velmap(&["survey", "collect", o]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let csv = std::fs::read_to_string(out.join("table/survey.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 4, "{csv}");
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let cells = |k: usize| -> Vec<String> { lines[k].split(',').map(str::to_string).collect() };
    assert_eq!(cells(1)[col("ID")], "g0");
    assert_eq!(cells(1)[col("STATUS")], "done");
    assert_eq!(cells(3)[col("STATUS")], "failed");
    assert!(!cells(1)[col("MAX_RHAT")].is_empty());
    assert!(cells(3)[col("MAX_RHAT")].is_empty());
    // the FITS table has the same rows and values
    let mut f = fits_file::FitsFile::open(out.join("table/survey.fits")).unwrap();
    let hdu = f.hdu("GALAXIES").unwrap();
    let ids: Vec<String> = hdu.read_col(&mut f, "ID").unwrap();
    let status: Vec<String> = hdu.read_col(&mut f, "STATUS").unwrap();
    let n_fit: Vec<i64> = hdu.read_col(&mut f, "N_FIT_GLOBAL").unwrap();
    assert_eq!(ids, ["g0", "g1", "bad"]);
    assert_eq!(status, ["done", "done", "failed"]);
    assert_eq!(
        n_fit[0],
        record(&out, "g0")["fit"]["n_fit"].as_i64().unwrap()
    );
    assert_eq!(n_fit[2], -1);
    assert!(out.join("table/survey.png").metadata().unwrap().len() > 1000);

    // --retry-failed runs the failure again (and it fails again, with the same reason)
    let mut retry = args.clone();
    retry.push("--retry-failed");
    let (_, stdout, _) = velmap(&retry);
    assert!(
        stdout.contains("0 done and 1 failed now; skipped 2 done"),
        "{stdout}"
    );
}

#[test]
fn a_task_killed_midway_resumes_without_duplicate_or_partial_outputs() {
    let d = tempfile::tempdir().unwrap();
    let manifest = sample(d.path(), 3);
    let out = d.path().join("out");
    let (m, o) = (manifest.to_str().unwrap(), out.to_str().unwrap());
    let mut args = vec!["survey", "run", m, "--out", o];
    args.extend(FAST_FIT);
    let mut child = Command::new(VELMAP)
        .args(&args)
        .env("RAYON_NUM_THREADS", "2")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once g0 is done and g1 has begun writing its outputs.
    let t0 = Instant::now();
    loop {
        let g0_done = out.join("g0/status.json").exists();
        let g1_started = out.join("g1/map").exists();
        if g0_done && g1_started {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "the run did not reach g1 in 300 s"
        );
        assert!(
            child.try_wait().unwrap().is_none(),
            "the run ended before it was killed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    assert!(
        !out.join("g1/status.json").exists(),
        "killed too late to test a partial galaxy"
    );
    let g0_record = std::fs::read_to_string(out.join("g0/status.json")).unwrap();
    let (_, stdout, _) = velmap(&["survey", "status", o]);
    assert!(
        stdout.contains("1 done, 0 failed, 0 running, 3 pending (1 with partial outputs"),
        "{stdout}"
    );
    assert!(stdout.contains("pending  g1 (partial outputs)"), "{stdout}");

    // Resume: g0 is not redone, g1 restarts from nothing, all end complete.
    let (code, stdout, stderr) = velmap(&args);
    assert_eq!(code, 0, "{stdout}{stderr}");
    assert!(stdout.contains("g0: skipped (done)"), "{stdout}");
    assert!(
        stdout.contains("shard 0/1: 2 done and 1 failed now; skipped 1 done"),
        "{stdout}"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("g0/status.json")).unwrap(),
        g0_record
    );
    for id in ["g0", "g1", "g2"] {
        assert_complete(&out, id);
    }
    // nothing stray at the top: the sample, its lock, and one directory per galaxy
    let mut top: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    top.sort();
    assert_eq!(
        top,
        [".survey.lock", "bad", "g0", "g1", "g2", "survey.json"]
    );
}

#[test]
fn shards_from_slurm_variables_partition_the_sample_and_a_held_galaxy_is_skipped() {
    let d = tempfile::tempdir().unwrap();
    let manifest = sample(d.path(), 3); // g0 g1 g2 bad
    let out = d.path().join("out");
    let (m, o) = (manifest.to_str().unwrap(), out.to_str().unwrap());
    let run = |task: &str| {
        let o = Command::new(VELMAP)
            .args(["survey", "run", m, "--out", o, "--no-fit"])
            .env("SLURM_ARRAY_TASK_ID", task)
            .env("SLURM_ARRAY_TASK_COUNT", "2")
            .env("RAYON_NUM_THREADS", "2")
            .output()
            .unwrap();
        assert!(o.status.success());
        String::from_utf8_lossy(&o.stdout).into_owned()
    };
    // Hold g2's lock as another task would: task 0 (g0, g2) must skip it.
    let held = velmap::survey::record::GalaxyLock::try_take(&out.join("g2"))
        .unwrap()
        .unwrap();
    let s0 = run("0");
    assert!(
        s0.contains("shard 0/2: 1 done and 0 failed now; skipped 0 done, 0 failed, 1 running"),
        "{s0}"
    );
    assert!(s0.contains("g2: skipped (running)"), "{s0}");
    drop(held);
    let s1 = run("1");
    assert!(s1.contains("shard 1/2: 1 done and 1 failed now"), "{s1}");
    assert!(!s1.contains("g0") && !s1.contains("g2"), "{s1}");
    let s0 = run("0");
    assert!(
        s0.contains("shard 0/2: 1 done and 0 failed now; skipped 1 done"),
        "{s0}"
    );
    let rec = record(&out, "g1");
    assert!(rec["fit"].is_null());
    assert_eq!(rec["rotation"]["source"], "map");
    // a bad shard variable is one sentence and exit 2
    let o2 = Command::new(VELMAP)
        .args(["survey", "run", m, "--out", o, "--no-fit"])
        .env("SLURM_ARRAY_TASK_ID", "x")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .output()
        .unwrap();
    assert_eq!(o2.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o2.stderr).contains("SLURM_ARRAY_TASK_ID is 'x'"));
}

#[test]
fn slurm_writes_the_array_script_and_checks_the_run_options() {
    let d = tempfile::tempdir().unwrap();
    let manifest = d.path().join("m.csv");
    std::fs::write(&manifest, "id,path\na,a.fits\nb,b.fits\nc,c.fits\n").unwrap();
    let out = d.path().join("out");
    let (m, o) = (manifest.to_str().unwrap(), out.to_str().unwrap());
    let (code, stdout, stderr) = velmap(&[
        "survey",
        "slurm",
        m,
        "--out",
        o,
        "--cpus-per-task",
        "3",
        "--mem",
        "5G",
        "--",
        "--no-fit",
    ]);
    assert_eq!(code, 0, "{stdout}{stderr}");
    let s = std::fs::read_to_string(out.join("slurm/survey.sbatch")).unwrap();
    // three galaxies pending: three tasks by default
    assert!(s.contains("#SBATCH --array=0-2\n"), "{s}");
    assert!(
        s.contains("#SBATCH --cpus-per-task=3\n#SBATCH --mem=5G\n"),
        "{s}"
    );
    assert!(
        s.contains(&format!(" survey run {m} --out {o} --no-fit\n")),
        "{s}"
    );
    assert!(out.join("slurm/logs").is_dir());
    let (code, _, stderr) = velmap(&["survey", "slurm", m, "--out", o, "--", "--draws", "x"]);
    assert_eq!(code, 2);
    assert!(
        stderr.contains("the options after -- are not `survey run` options"),
        "{stderr}"
    );
    let (code, _, stderr) = velmap(&["survey", "slurm", m, "--out", o, "--", "--shard", "0/2"]);
    assert_eq!(code, 2);
    assert!(stderr.contains("no --shard"), "{stderr}");
}

/// `OUT/ID/SUB/NAME` as JSON.
fn json(out: &Path, id: &str, sub: &str, name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join(id).join(sub).join(name)).unwrap())
        .unwrap()
}

#[test]
fn each_cubes_noise_correlation_sets_its_distances_and_eta_length() {
    // A cube with an L ≈ 3 correlation table: its anchors, neighbour edges and η field follow
    // that L, as in `velmap map` and `velmap fit`; explicit distances win.
    let d = tempfile::tempdir().unwrap();
    let mut cfg = load_mock(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/slurm/survey-small.toml")
            .to_str()
            .unwrap(),
    )
    .unwrap();
    cfg.noise_correlation = Some(velmap::mock::config::NoiseCorrelation {
        length_spaxels: 3.0,
    });
    let mock = simulate(&cfg, 3, None).unwrap();
    let dir = d.path().join("cubes/l3");
    let mut out = velmap::OutputSet::new(&dir, false).unwrap();
    write_mock(&mock, &TemplateSource { file: None, z: 0.0 }, &mut out).unwrap();
    out.commit().unwrap();
    let l = velmap::cube::read(&dir.join("cube.fits"))
        .unwrap()
        .meta
        .noise_correlation
        .length_spaxels;
    // On this small footprint the table reads back a little long (L ≈ 3.1; the edge effect of
    // tests/io_correlation.rs); the distances are where ρ(D) = exp(−(D/L)²/2) falls to 0.11
    // and 0.03, rounded, far from the Westfall et al. 4 and 5.
    assert!((l - 3.0).abs() < 0.2, "L = {l} read back");
    let at = |rho: f64| (l * (-2.0 * f64::ln(rho)).sqrt()).round();
    let (pair, radius) = (at(0.11), at(0.03));
    assert!(pair >= 6.0 && radius >= 8.0, "{pair} {radius}");
    let manifest = d.path().join("manifest.csv");
    std::fs::write(&manifest, "id,path\nl3,cubes/l3/cube.fits\n").unwrap();
    let neighbour_distances = |out: &Path| -> Vec<f64> {
        let g = velmap::global::graph::Graph::read_csv(&out.join("l3/fit/edges.csv")).unwrap();
        g.edges
            .iter()
            .filter(|e| e.kind == velmap::global::graph::EdgeKind::SpaxelNeighbour)
            .map(|e| (g.nodes[e.a].x - g.nodes[e.b].x).hypot(g.nodes[e.a].y - g.nodes[e.b].y))
            .collect()
    };
    let run = |name: &str, extra: &[&str]| -> PathBuf {
        let out = d.path().join(name);
        let (m, o) = (manifest.to_str().unwrap(), out.to_str().unwrap());
        let mut args = vec![
            "survey",
            "run",
            m,
            "--out",
            o,
            "--model",
            "realistic",
            "--method",
            "laplace",
        ];
        args.extend_from_slice(extra);
        let (code, stdout, stderr) = velmap(&args);
        assert_eq!(code, 0, "{stdout}\n{stderr}");
        assert_eq!(record(&out, "l3")["status"], "done");
        out
    };

    let out = run("auto", &[]);
    let map = json(&out, "l3", "map", "summary.json");
    assert_eq!(map["input"]["noise_correlation"]["source"], "RCORREL");
    assert_eq!(map["settings"]["anchors"]["min_pair_distance"], pair);
    assert_eq!(map["settings"]["anchors"]["min_radius"], radius);
    let fit = json(&out, "l3", "fit", "fit_summary.json");
    assert_eq!(fit["eta_correlation_length_spaxels"].as_f64().unwrap(), l);
    let auto = neighbour_distances(&out);
    assert!(
        !auto.is_empty() && auto.iter().all(|&x| x >= pair),
        "{auto:?}"
    );

    let out = run(
        "given",
        &["--min-pair-distance", "3", "--neighbour-min-distance", "1"],
    );
    let map = json(&out, "l3", "map", "summary.json");
    assert_eq!(map["settings"]["anchors"]["min_pair_distance"], 3.0);
    assert_eq!(map["settings"]["anchors"]["min_radius"], radius);
    let given = neighbour_distances(&out);
    assert!(given.iter().any(|&x| x < 4.0), "{given:?}");
}
