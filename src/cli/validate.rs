//! `velmap validate`: the local method against mocks with known truth (paper §3).
use std::path::PathBuf;
use velmap::mock::load_mock;
use velmap::smooth::SmoothingKind;
use velmap::validate::{figures, paper_1d, requirements, Paper1dConfig, PAPER_LEVELS};

/// Run a 1-D mock (paper-1d) over S/N(0) levels and seeds with both smoothers, every spaxel
/// against the centre spaxel, and compare with the truth: writes `DIR/validation.json`
/// (per level: bias A, scale bias κ, rms, with standard errors; the paper's requirements checked),
/// `DIR/bias_vs_snr.png` and `DIR/rms_vs_snr.png`. Progress goes to stderr.
#[derive(clap::Args, Debug)]
pub struct ValidateArgs {
    /// The mock: a bundled name or a mock TOML path; must be a 1-D (major-axis) mock.
    #[arg(long, value_name = "NAME|PATH", default_value = "paper-1d")]
    pub mock: String,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    /// S/N(0) levels, comma separated. Default: the paper's 50,35,25,18,12.3,10,7,5.5,4.5,4.
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub levels: Option<Vec<f64>>,
    /// Fewest seeds (noise realisations) per level. Default 100.
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub seeds: usize,
    /// Most seeds per level: seeds are added in batches of --batch until scale_bias_se ≤
    /// --target-se at every level of median S/N ≥ 4, or this cap. Default 1000.
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub max_seeds: usize,
    /// Seeds added per round once --seeds are done. Default 50.
    #[arg(long, value_name = "N", default_value_t = 50)]
    pub batch: usize,
    /// Target standard error of κ, as a fraction (0.003 = 0.3 points). Default 0.003.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.003)]
    pub target_se: f64,
    /// First seed; a level uses seeds first, first+1, ... Default 0.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub first_seed: u64,
    /// A quick look: levels 50, 12.3, 7, 4 with 10 seeds each (no adaptive seeds).
    #[arg(long)]
    pub quick: bool,
    /// Smoother(s): `both`, `iterative` or `spline`. Default both.
    #[arg(long, value_name = "KIND", default_value = "both")]
    pub smoothing: String,
    /// Iterative smoothing length Δ, log-λ pixels. Default 1.5 (the paper).
    #[arg(long, default_value_t = 1.5)]
    pub delta: f64,
    /// Spline smoothing bound s (χ² per point). Default 1 (the paper).
    #[arg(long, default_value_t = 1.0)]
    pub spline_s: f64,
    /// Criterion scale c. Default 1 (the paper).
    #[arg(long, default_value_t = 1.0)]
    pub crit_scale: f64,
    /// Mask gas emission and sky lines at the mock's redshift (the mock has none). Default off.
    #[arg(long)]
    pub line_mask: bool,
    /// Validate the global fit instead (a 2-D mock such as paper-2d): see the --global-* options.
    #[arg(long)]
    pub global: bool,
    #[command(flatten)]
    pub global_opts: super::validate_global::GlobalOpts,
}

/// Run the validation and write its outputs.
pub fn run(args: ValidateArgs) -> velmap::Result<()> {
    if args.global {
        return super::validate_global::run(&args.mock, &args.out, args.force, &args.global_opts);
    }
    let mock = load_mock(&args.mock)?;
    let mut cfg = Paper1dConfig::new(mock);
    cfg.smoothings = match args.smoothing.as_str() {
        "both" => vec![SmoothingKind::Iterative, SmoothingKind::Spline],
        "iterative" => vec![SmoothingKind::Iterative],
        "spline" => vec![SmoothingKind::Spline],
        s => {
            return Err(velmap::Error::config(format!(
                "--smoothing must be both, iterative or spline, not '{s}'"
            )))
        }
    };
    if !(args.target_se.is_finite() && args.target_se > 0.0) {
        return Err(velmap::Error::config(format!(
            "--target-se must be positive, got {}",
            args.target_se
        )));
    }
    if !(args.crit_scale.is_finite() && args.crit_scale > 0.0) {
        return Err(velmap::Error::config(format!(
            "--crit-scale must be positive, got {}",
            args.crit_scale
        )));
    }
    cfg.levels = args.levels.clone().unwrap_or_else(|| PAPER_LEVELS.to_vec());
    cfg.min_seeds = args.seeds;
    cfg.max_seeds = args.max_seeds;
    cfg.batch = args.batch;
    cfg.target_scale_bias_se = args.target_se;
    cfg.first_seed = args.first_seed;
    cfg.smooth.delta_pix = args.delta;
    cfg.smooth.spline_s = args.spline_s;
    cfg.pair.crit_scale = args.crit_scale;
    cfg.line_mask = args.line_mask;
    if args.quick {
        if args.levels.is_none() {
            cfg.levels = vec![50.0, 12.3, 7.0, 4.0];
        }
        cfg.min_seeds = 10;
        cfg.max_seeds = 10;
    }
    let names = ["validation.json", "bias_vs_snr.png", "rms_vs_snr.png"];
    let mut out = velmap::OutputSet::new(&args.out, args.force)?;
    out.check_free(&names)?;
    let t0 = std::time::Instant::now();
    let log = |r: &velmap::validate::LevelResult, done: bool| {
        eprintln!(
            "{} S/N(0) {:>5} (median {:5.2}) seeds {:>4}: A {:+6.2} ± {:.2}%  κ {:+6.2} ± {:.2}%  rms {:6.2} km/s (S/N>4 {:6.2})  fit {}/{}  {:.0} s{}",
            r.smoothing,
            r.snr0,
            r.median_snr,
            r.seeds,
            100.0 * r.bias,
            100.0 * r.bias_se,
            100.0 * r.scale_bias,
            100.0 * r.scale_bias_se,
            r.rms_kms,
            r.rms_kms_snr_gt4,
            r.n_fit,
            r.n_total,
            r.seconds,
            if done { if r.converged { "  done" } else { "  done (seed cap reached)" } } else { "" }
        );
    };
    let v = paper_1d(&cfg, &log)?;
    let checks = requirements(&v);
    let json = serde_json::json!({
        "velmap_version": env!("CARGO_PKG_VERSION"),
        "mock": v.settings.mock.name,
        "technique": "center",
        "settings": v.settings,
        "levels": v.levels,
        "requirements": checks,
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "threads": rayon::current_num_threads(),
    });
    let p = out.reserve("validation.json")?;
    let text = serde_json::to_string_pretty(&json)
        .map_err(|e| velmap::Error::output(&p, e.to_string()))?;
    std::fs::write(&p, text + "\n").map_err(|e| velmap::Error::output(&p, e.to_string()))?;
    let p = out.reserve("bias_vs_snr.png")?;
    figures::bias_vs_snr(&v, &p)?;
    let p = out.reserve("rms_vs_snr.png")?;
    figures::rms_vs_snr(&v, &p)?;
    for f in out.commit()? {
        println!("wrote {}", f.display());
    }
    for c in &checks {
        println!("{} {}", if c.pass { "PASS" } else { "FAIL" }, c.requirement);
        for l in &c.levels {
            println!(
                "    S/N(0) {:>5} (median {:5.2}): {} {}",
                l.snr0,
                l.median_snr,
                if l.pass { "ok  " } else { "FAIL" },
                l.detail
            );
        }
    }
    Ok(())
}
