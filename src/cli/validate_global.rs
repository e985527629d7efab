//! `velmap validate --mock paper-2d --global --out DIR`: the global fit against mocks with
//! known truth (coverage, rms against the local anchor map, fit counts, corrupted edges).
//! Writes `DIR/validation-global.json`, `DIR/coverage_vs_snr.png`, `DIR/rms_ratio_vs_snr.png`;
//! caches the edge graphs in `DIR/graphs` (or `--global-cache`). Progress goes to stderr.
use std::path::{Path, PathBuf};
use velmap::global::model::ModelSpec;
use velmap::global::Method;
use velmap::mock::MockConfig;
use velmap::technique::MapConfig;
use velmap::validate::global::{global_figures, global_validation, GlobalValidationConfig};
use velmap::Error;

/// Options of `velmap validate --global` (all global-only).
#[derive(clap::Args, Debug, Clone)]
pub struct GlobalOpts {
    /// S/N(0) levels of the global validation, comma separated. Default 7,12.3,25.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "7,12.3,25"
    )]
    pub global_levels: Vec<f64>,
    /// Seeds (noise realisations) per level for the global validation. Default 5.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub global_seeds: usize,
    /// First seed of the global validation. Default 1.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub global_first_seed: u64,
    /// Models fitted (names or TOML paths), comma separated; the first is the one checked
    /// against the requirements. Default: robust,gaussian for paper-2d (`--global`); `auto`
    /// (`realistic` for cubes whose noise is correlated, else `robust`) for `--mock realistic`.
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub global_models: Vec<String>,
    /// Posterior method of every global-validation fit: `laplace` (seconds) or `nuts`.
    /// Default laplace.
    #[arg(long, value_name = "METHOD", default_value = "laplace")]
    pub global_method: String,
    /// Skip the NUTS fit of the first model on each level's first seed (run to compare NUTS
    /// with the Laplace fits).
    #[arg(long)]
    pub global_no_nuts_check: bool,
    /// Fraction of usable edges corrupted in the corrupted-edge experiment (0 skips it).
    /// Default 0.05.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.05)]
    pub global_corrupt_frac: f64,
    /// Offset added to each corrupted edge, km/s. Default 200.
    #[arg(long, value_name = "KMS", default_value_t = 200.0)]
    pub global_corrupt_kms: f64,
    /// Directory of cached edge graphs (read if present, written otherwise). Default DIR/graphs.
    #[arg(long, value_name = "DIR")]
    pub global_cache: Option<PathBuf>,
    /// Simulation-based calibration instead of the coverage validation: this many replicates
    /// (≥ 200 for the test; 0 = off) of the first model on the subgraph within
    /// `--global-sbc-radius` of the reference of the first level's first-seed graph, fit with
    /// `--global-method` (use nuts). Writes DIR/sbc.json; exit status 1 if a rank test fails
    /// (p ≤ 0.01). Default 0.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub global_sbc: usize,
    /// Radius of the SBC subgraph around the reference, spaxels. Default 8 (~200 spaxels).
    #[arg(long, value_name = "SPAXELS", default_value_t = 8.0)]
    pub global_sbc_radius: f64,
    /// Realistic family: remove the blue bins' population offset from the fit's edges (as
    /// `velmap fit --population-offset`). Default as `velmap fit`.
    #[arg(long, value_name = "BOOL", default_value_t = velmap::global::graph::EdgeSetConfig::default().population_offset, action = clap::ArgAction::Set)]
    pub global_population_offset: bool,
    /// Realistic family: DER_SNR from which two spectra are a bright pair, held to the
    /// cube's bright-pair edge distance (as `velmap fit --bright-snr`; a value above every
    /// spaxel's S/N, e.g. 1e9, turns the rule off). Default as `velmap fit`.
    #[arg(long, value_name = "SNR", default_value_t = velmap::global::graph::EdgeSetConfig::default().bright_snr)]
    pub global_bright_snr: f64,
    /// Realistic family: neighbour edges across patches (as `velmap fit
    /// --neighbour-across-patches`). Default as `velmap fit`.
    #[arg(long, value_name = "BOOL", default_value_t = velmap::global::graph::EdgeSetConfig::default().neighbour_across_patches, action = clap::ArgAction::Set)]
    pub global_neighbour_across_patches: bool,
}

/// `--global-sbc N`: simulation-based calibration of the first model on a small real graph
/// of `mock` (see [`velmap::global::sbc`]).
pub fn run_sbc(
    mcfg: MockConfig,
    out: &Path,
    force: bool,
    opts: &GlobalOpts,
    map: MapConfig,
) -> velmap::Result<()> {
    let cache = opts
        .global_cache
        .clone()
        .unwrap_or_else(|| out.join("graphs"));
    let snr0 = *opts
        .global_levels
        .first()
        .ok_or_else(|| Error::config("--global-levels is empty"))?;
    if !(opts.global_sbc_radius > 0.0) {
        return Err(Error::config("--global-sbc-radius must be positive"));
    }
    let spec = ModelSpec::load(&paper_models(opts)[0])?;
    let mut cfg = velmap::global::FitConfig::default();
    cfg.method = match opts.global_method.as_str() {
        "laplace" => Method::Laplace,
        "nuts" => Method::Nuts,
        m => {
            return Err(Error::config(format!(
                "--global-method must be 'laplace' or 'nuts', got '{m}'"
            )))
        }
    };
    // 4 chains × 500 draws thinned by 10: 200 nearly independent draws per replicate.
    cfg.nuts.tune = 300;
    cfg.nuts.draws = 500;
    let mut set = velmap::OutputSet::new(out, force)?;
    set.check_free(&["sbc.json"])?;
    let (g, _) =
        velmap::validate::global::mock_graph(&mcfg, snr0, opts.global_first_seed, &map, &cache)?;
    let sub = g.within_radius(opts.global_sbc_radius);
    eprintln!(
        "SBC: {} replicates of {} on {} spaxels, {} edges ({} at S/N(0) {snr0}, seed {})",
        opts.global_sbc,
        spec.name,
        sub.nodes.len(),
        sub.edges.len(),
        mcfg.name,
        opts.global_first_seed
    );
    let r = velmap::global::sbc::sbc(&sub, &spec, &cfg, opts.global_sbc, 10, 20, 1)?;
    let json = serde_json::json!({
        "velmap_version": env!("CARGO_PKG_VERSION"),
        "mock": mcfg.name,
        "snr0": snr0,
        "seed": opts.global_first_seed,
        "radius_spaxels": opts.global_sbc_radius,
        "n_nodes": sub.nodes.len(),
        "n_edges": sub.edges.len(),
        "method": opts.global_method,
        "sbc": r,
    });
    let p = set.reserve("sbc.json")?;
    let text = serde_json::to_string_pretty(&json)
        .map_err(|e| Error::output(&p, format!("cannot serialise: {e}")))?;
    std::fs::write(&p, text).map_err(|e| Error::output(&p, e.to_string()))?;
    set.commit()?;
    let show = |h: &[u64]| {
        h.iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!(
        "velocity ranks ({} bins): {}  p = {:.3}",
        r.bins,
        show(&r.hist_velocity),
        r.p_velocity
    );
    if !r.hist_scale.is_empty() {
        println!(
            "scale s ranks:            {}  p = {:.3}",
            show(&r.hist_scale),
            r.p_scale
        );
    }
    for f in &r.failures {
        println!("failed: {f}");
    }
    println!(
        "wrote {} ({:.0} s)",
        out.join("sbc.json").display(),
        r.time_s
    );
    let pass_v = r.p_velocity > 0.01;
    let pass_s = r.hist_scale.is_empty() || r.p_scale > 0.01;
    println!(
        "{} SBC velocity ranks uniform (p > 0.01)\n{} SBC scale ranks uniform (p > 0.01)",
        if pass_v { "PASS" } else { "FAIL" },
        if pass_s { "PASS" } else { "FAIL" }
    );
    if !(pass_v && pass_s) || !r.failures.is_empty() {
        eprintln!("velmap: validation: a requirement failed (see above)");
        std::process::exit(1);
    }
    Ok(())
}

/// Runs the global validation on `mock` and writes its outputs into `out`. `quick`: one
/// seed per level and no requirement checked (said so); otherwise a failed requirement
/// exits with status 1 after everything is written.
pub fn run(
    mcfg: MockConfig,
    out: &Path,
    force: bool,
    opts: &GlobalOpts,
    map: MapConfig,
    quick: bool,
    fmt: velmap::output::plot::FigureFormat,
) -> velmap::Result<()> {
    let cache = opts
        .global_cache
        .clone()
        .unwrap_or_else(|| out.join("graphs"));
    let mut cfg = GlobalValidationConfig::new(mcfg, cache)?;
    if opts
        .global_levels
        .iter()
        .any(|s| !(s.is_finite() && *s > 0.0))
    {
        return Err(Error::config(format!(
            "--global-levels must be positive numbers, got {:?}",
            opts.global_levels
        )));
    }
    cfg.levels = opts.global_levels.clone();
    cfg.seeds = if quick { 1 } else { opts.global_seeds };
    cfg.first_seed = opts.global_first_seed;
    cfg.models = paper_models(opts)
        .iter()
        .map(|m| ModelSpec::load(m))
        .collect::<velmap::Result<_>>()?;
    cfg.fit.method = match opts.global_method.as_str() {
        "laplace" => Method::Laplace,
        "nuts" => Method::Nuts,
        m => {
            return Err(Error::config(format!(
                "--global-method must be 'laplace' or 'nuts', got '{m}'"
            )))
        }
    };
    cfg.nuts_check = !opts.global_no_nuts_check;
    if !(opts.global_corrupt_kms.is_finite()) {
        return Err(Error::config("--global-corrupt-kms must be a number"));
    }
    cfg.corrupt_fraction = opts.global_corrupt_frac;
    cfg.corrupt_kms = opts.global_corrupt_kms;
    cfg.map = map;
    let (cov_name, ratio_name) = (fmt.file("coverage_vs_snr"), fmt.file("rms_ratio_vs_snr"));
    let names = [
        "validation-global.json",
        cov_name.as_str(),
        ratio_name.as_str(),
    ];
    let mut set = velmap::OutputSet::new(out, force)?;
    set.check_free(&names)?;
    let t0 = std::time::Instant::now();
    let v = global_validation(&cfg, &|line| eprintln!("{line}"))?;
    let json = serde_json::json!({
        "velmap_version": env!("CARGO_PKG_VERSION"),
        "mock": v.settings.mock.name,
        "validation": v,
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "threads": rayon::current_num_threads(),
    });
    let p = set.reserve("validation-global.json")?;
    let text = serde_json::to_string_pretty(&json)
        .map_err(|e| Error::output(&p, format!("cannot serialise: {e}")))?;
    std::fs::write(&p, text).map_err(|e| Error::output(&p, e.to_string()))?;
    let pc = set.reserve(&cov_name)?;
    let pr = set.reserve(&ratio_name)?;
    global_figures(&v, &pc, &pr)?;
    set.commit()?;
    println!(
        "{:<8} {:<10} {:<8} {:>5} {:>14} {:>14} {:>14} {:>12}",
        "S/N(0)",
        "model",
        "method",
        "runs",
        "cover 68%",
        "cover 95%",
        "rms / local",
        "fit vs local"
    );
    for l in &v.levels {
        println!(
            "{:<8} {:<10} {:<8} {:>5} {:>7.3} ± {:.3} {:>7.3} ± {:.3} {:>7.3} ± {:.3} {:>6.0}/{:.0}",
            l.snr0,
            l.model,
            format!("{:?}", l.method).to_lowercase(),
            l.runs,
            l.cover68,
            l.cover68_sd,
            l.cover95,
            l.cover95_sd,
            l.rms_ratio,
            l.rms_ratio_sd,
            l.n_fit_global,
            l.n_fit_local
        );
    }
    println!(
        "wrote {} (graphs {:.0} s, fits {:.0} s, total {:.0} s)",
        out.join("validation-global.json").display(),
        v.graph_s,
        v.fit_s,
        t0.elapsed().as_secs_f64()
    );
    if quick {
        println!("quick run (one seed per level): no requirement is checked (run without --quick for the PASS/FAIL lines)");
        return Ok(());
    }
    for c in &v.checks {
        println!(
            "{} {}: {}",
            if c.pass { "PASS" } else { "FAIL" },
            c.what,
            c.value
        );
    }
    if v.checks.iter().any(|c| !c.pass) {
        eprintln!("velmap: validation: a requirement failed (see above)");
        std::process::exit(1);
    }
    Ok(())
}

/// The models of the paper-2d global validation: `--global-models`, default robust,gaussian.
fn paper_models(opts: &GlobalOpts) -> Vec<String> {
    if opts.global_models.is_empty() {
        vec!["robust".to_string(), "gaussian".to_string()]
    } else {
        opts.global_models.clone()
    }
}
