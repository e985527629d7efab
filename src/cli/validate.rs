//! `velmap validate`: the local method against mocks with known truth (paper §3, §4).
use std::path::PathBuf;
use velmap::mock::config::Layout;
use velmap::mock::{load_mock, MockConfig};
use velmap::smooth::SmoothingKind;
use velmap::technique::{MapConfig, Technique};
use velmap::validate::paper2d::{paper_2d, Paper2dConfig, Paper2dValidation};
use velmap::validate::{figures, paper_1d, requirements, Paper1dConfig, PAPER_LEVELS};

/// Validate the local method on a mock with known truth, over S/N(0) levels and seeds.
///
/// A 1-D mock (paper-1d): both smoothers, every spaxel against the centre spaxel; writes
/// `DIR/validation.json` (per level: bias A, scale bias κ, rms, with standard errors; the
/// paper's §3 requirements checked), `DIR/bias_vs_snr.png` and `DIR/rms_vs_snr.png`.
///
/// A 2-D mock (paper-2d): both techniques × both smoothers, each seed's cube mapped as
/// `velmap map` does; writes `DIR/validation.json` (per technique × smoother: pass fractions
/// per unit S/N bin and cumulative, bins-passed counts, bias and rms against the truth, with
/// standard errors over seeds; the paper's §4 statements checked), `DIR/pass_fraction_vs_snr.png`,
/// `DIR/cumulative_pass_vs_snr.png`, `DIR/rms_vs_snr.png` and one
/// `DIR/bins_passed_<technique>_<smoothing>.png` per combination. Progress goes to stderr.
#[derive(clap::Args, Debug)]
pub struct ValidateArgs {
    /// The mock: a bundled name (paper-1d, paper-2d) or a mock TOML path; a major-axis layout
    /// runs the 1-D validation, a hexagon the 2-D one.
    #[arg(long, value_name = "NAME|PATH", default_value = "paper-1d")]
    pub mock: String,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub figures: super::common::FigureArgs,
    /// S/N(0) levels, comma separated. Default: 1-D, the paper's 50,35,25,18,12.3,10,7,5.5,4.5,4;
    /// 2-D, the mock's own S/N(0) (50 for paper-2d).
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub levels: Option<Vec<f64>>,
    /// Seeds (noise realisations) per level; for 1-D the fewest (more are added, see
    /// --max-seeds). Default 100 (1-D), 5 (2-D).
    #[arg(long, value_name = "N")]
    pub seeds: Option<usize>,
    /// 1-D only. Most seeds per level: seeds are added in batches of --batch until scale_bias_se ≤
    /// --target-se at every level of median S/N ≥ 4, or this cap. Default 1000.
    #[arg(long, value_name = "N", default_value_t = 1000)]
    pub max_seeds: usize,
    /// 1-D only. Seeds added per round once --seeds are done. Default 50.
    #[arg(long, value_name = "N", default_value_t = 50)]
    pub batch: usize,
    /// 1-D only. Target standard error of κ, as a fraction (0.003 = 0.3 points). Default 0.003.
    #[arg(long, value_name = "FRACTION", default_value_t = 0.003)]
    pub target_se: f64,
    /// First seed; a level uses seeds first, first+1, ... Default 0 (1-D), 1 (2-D, the seed
    /// of `velmap demo`).
    #[arg(long, value_name = "N")]
    pub first_seed: Option<u64>,
    /// A quick look that checks no requirement (they are printed for information, and the
    /// exit status is 0). 1-D: levels 50, 12.3, 7, 4 with 10 seeds each (no adaptive seeds);
    /// 2-D: 2 seeds; `--global` and realistic: one seed. Without it, a failed requirement
    /// makes the exit status 1.
    #[arg(long)]
    pub quick: bool,
    /// 2-D only. Technique(s): `both`, `center` or `anchors`. Default both.
    #[arg(long, value_name = "KIND", default_value = "both")]
    pub technique: String,
    /// Smoother(s): `both`, `iterative` or `spline`. Default both.
    #[arg(long, value_name = "KIND", default_value = "both")]
    pub smoothing: String,
    /// Iterative smoothing length Δ, log-λ pixels. Default 1.5 (the paper).
    #[arg(long, default_value_t = 1.5)]
    pub delta: f64,
    /// Spline smoothing bound s (χ² per point). Default 0.5 (`SmoothConfig::spline_s`).
    #[arg(long, default_value_t = velmap::smooth::SmoothConfig::default().spline_s)]
    pub spline_s: f64,
    /// Criterion scale c. Default 1 (the paper).
    #[arg(long, default_value_t = 1.0)]
    pub crit_scale: f64,
    /// Mask gas emission and sky lines at the mock's redshift, and the red end (see
    /// --max-wave-aa); the mocks have no gas and no sky. Default false (1-D, the paper's test),
    /// true (2-D, as `velmap map`).
    #[arg(long, value_name = "BOOL")]
    pub line_mask: Option<bool>,
    /// With the line mask: mask everything redder than this observed wavelength, Å (`inf`
    /// keeps the whole red end). Default 7700 (as `velmap map`).
    #[arg(long, value_name = "AA", default_value_t = velmap::spectrum::lines::LineMaskConfig::default().max_wave_aa)]
    pub max_wave_aa: f64,
    /// With the line mask: mask the strong OH sky lines too (as `velmap map --oh-mask`).
    #[arg(long, value_name = "BOOL", default_value_t = velmap::spectrum::lines::LineMaskConfig::default().oh, action = clap::ArgAction::Set)]
    pub oh_mask: bool,
    /// With the line mask: mask everything bluer than this rest-frame wavelength, Å (see
    /// `LineMaskConfig::min_rest_aa`; 0 keeps all). Default as `velmap map`.
    #[arg(long, value_name = "AA", default_value_t = velmap::spectrum::lines::LineMaskConfig::default().min_rest_aa)]
    pub min_rest_aa: f64,
    /// Cross-bin consistency tolerance, km/s (`inf` = off, the paper). Default 150 (as
    /// `velmap map`).
    #[arg(long, value_name = "KMS", default_value_t = velmap::xcorr::PairConfig::default().consistency_kms)]
    pub consistency_kms: f64,
    /// Remove the expected part of the noise two spaxels share from each pair's correlation,
    /// where the cube's correlation is measured (as `velmap map --shared-noise`).
    #[arg(long, value_name = "BOOL", default_value_t = velmap::xcorr::PairConfig::default().shared_noise, action = clap::ArgAction::Set)]
    pub shared_noise: bool,
    /// With `--shared-noise true`: only for pairs whose spectra both have DER_SNR at least
    /// this (as `velmap map --shared-noise-min-snr`); 0 = every pair.
    #[arg(long, value_name = "SNR", default_value_t = velmap::xcorr::PairConfig::default().shared_noise_min_snr)]
    pub shared_noise_min_snr: f64,
    /// How a pair's passing bins are weighted in its mean, `equal` or `information` (as
    /// `velmap map --bin-weights`).
    #[arg(long, value_name = "HOW", value_enum, hide_possible_values = true, default_value_t = velmap::xcorr::PairConfig::default().bin_weights)]
    pub bin_weights: velmap::xcorr::BinWeights,
    /// Continuum division half-width, log-λ pixels (0 = off, the paper's raw spectra).
    /// Default 100 (as `velmap map`).
    #[arg(long, value_name = "PIX", default_value_t = velmap::smooth::SmoothConfig::default().continuum_pix)]
    pub continuum_pix: f64,
    /// Validate the global fit instead (a 2-D mock such as paper-2d): see the --global-* options.
    #[arg(long)]
    pub global: bool,
    #[command(flatten)]
    pub global_opts: super::validate_global::GlobalOpts,
    /// Realistic family only: a peer's rms per configuration and S/N bin (JSON written by
    /// benches/peers/ppxf_compare.py), for the rms-ratio requirements.
    #[arg(long, value_name = "FILE")]
    pub peer: Option<PathBuf>,
    /// Solve the anchors from every anchor link (`true`, as `velmap map`) or take the direct
    /// reference → anchor estimates (`false`, the paper).
    #[arg(long, value_name = "BOOL", default_value_t = true, action = clap::ArgAction::Set)]
    pub anchor_network: bool,
    /// Patches leave out spaxels closer than this to their anchor, spaxels (0 = the paper's
    /// nearest-anchor patches). Default 4 (as `velmap map`).
    #[arg(long, value_name = "SPAXELS", default_value_t = velmap::technique::AnchorConfig::default().min_pair_distance)]
    pub min_pair_distance: f64,
    /// Realistic family only: local maps only (no global fit).
    #[arg(long)]
    pub local_only: bool,
}

fn smoothings(s: &str) -> velmap::Result<Vec<SmoothingKind>> {
    Ok(match s {
        "both" => vec![SmoothingKind::Iterative, SmoothingKind::Spline],
        "iterative" => vec![SmoothingKind::Iterative],
        "spline" => vec![SmoothingKind::Spline],
        s => {
            return Err(velmap::Error::config(format!(
                "--smoothing must be both, iterative or spline, not '{s}'"
            )))
        }
    })
}

fn write_json(out: &mut velmap::OutputSet, json: &serde_json::Value) -> velmap::Result<()> {
    let p = out.reserve("validation.json")?;
    let text =
        serde_json::to_string_pretty(json).map_err(|e| velmap::Error::output(&p, e.to_string()))?;
    std::fs::write(&p, text + "\n").map_err(|e| velmap::Error::output(&p, e.to_string()))
}

/// The 2-D validation (paper-2d): both techniques × both smoothers over seeds and levels.
/// The local-method options of a 2-D validation (local or `--global`) applied to `map`.
fn map_settings(args: &ValidateArgs, mut map: MapConfig) -> MapConfig {
    map.smooth.delta_pix = args.delta;
    map.smooth.spline_s = args.spline_s;
    map.smooth.continuum_pix = args.continuum_pix;
    map.pair.crit_scale = args.crit_scale;
    map.pair.consistency_kms = args.consistency_kms;
    map.pair.shared_noise = args.shared_noise;
    map.pair.shared_noise_min_snr = args.shared_noise_min_snr;
    map.pair.bin_weights = args.bin_weights;
    map.line_mask = args.line_mask.unwrap_or(true);
    map.mask.max_wave_aa = args.max_wave_aa;
    map.mask.min_rest_aa = args.min_rest_aa;
    map.mask.oh = args.oh_mask;
    map.network.enabled = args.anchor_network;
    map.anchors.min_pair_distance = args.min_pair_distance;
    map
}

fn run_2d(args: &ValidateArgs, mock: MockConfig) -> velmap::Result<()> {
    let mut cfg = Paper2dConfig::new(mock);
    cfg.smoothings = smoothings(&args.smoothing)?;
    cfg.techniques = match args.technique.as_str() {
        "both" => vec![Technique::Center, Technique::Anchors],
        t => vec![t.parse::<Technique>()?],
    };
    if let Some(l) = &args.levels {
        cfg.levels = l.clone();
    }
    cfg.seeds = match (args.seeds, args.quick) {
        (Some(n), _) => n,
        (None, true) => 2,
        (None, false) => cfg.seeds,
    };
    if let Some(s) = args.first_seed {
        cfg.first_seed = s;
    }
    cfg.map = map_settings(args, cfg.map);
    let fmt = args.figures.figure_format;
    let combos: Vec<String> = cfg
        .techniques
        .iter()
        .flat_map(|t| {
            cfg.smoothings
                .iter()
                .map(move |k| fmt.file(&format!("bins_passed_{t}_{k}")))
        })
        .collect();
    let mut names: Vec<String> = vec![
        "validation.json".to_string(),
        fmt.file("pass_fraction_vs_snr"),
        fmt.file("cumulative_pass_vs_snr"),
        fmt.file("rms_vs_snr"),
    ];
    names.extend(combos);
    let name_refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    let mut out = velmap::OutputSet::new(&args.out, args.force)?;
    out.check_free(&name_refs)?;
    let t0 = std::time::Instant::now();
    let v = paper_2d(&cfg, &|line| eprintln!("{line}"))?;
    let json = serde_json::json!({
        "velmap_version": env!("CARGO_PKG_VERSION"),
        "mock": v.settings.mock.name,
        "settings": v.settings,
        "combinations": v.combinations,
        "requirements": v.requirements,
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "threads": rayon::current_num_threads(),
    });
    write_json(&mut out, &json)?;
    figures::pass_fraction_2d(&v, &out.reserve(&fmt.file("pass_fraction_vs_snr"))?)?;
    figures::cumulative_pass_2d(&v, &out.reserve(&fmt.file("cumulative_pass_vs_snr"))?)?;
    figures::rms_2d(&v, &out.reserve(&fmt.file("rms_vs_snr"))?)?;
    for c in &v.combinations {
        let name = fmt.file(&format!("bins_passed_{}_{}", c.technique, c.smoothing));
        figures::bins_passed_2d(&v, c, &out.reserve(&name)?)?;
    }
    for f in out.commit()? {
        println!("wrote {}", f.display());
    }
    print_2d(&v);
    let failed = v.requirements.iter().any(|r| !r.pass);
    finish_requirements(args.quick, failed);
    Ok(())
}

/// After the requirement lines: a quick run says it checked none; otherwise a failed one
/// exits with status 1 (the outputs are already written).
fn finish_requirements(quick: bool, failed: bool) {
    if quick {
        println!("quick run: no requirement is checked (the lines above are for information; run without --quick to check them)");
    } else if failed {
        eprintln!("velmap: validation: a requirement failed (see above)");
        std::process::exit(1);
    }
}

fn print_2d(v: &Paper2dValidation) {
    println!(
        "{:<20} {:>5} {:>16} {:>16} {:>16} {:>14} {:>14} {:>9}",
        "", "maps", "fit (all)", "fit S/N>=4", "fit S/N 4-5", "bias km/s", "rms km/s", "med|err|"
    );
    let pct = |f: f64, se: f64| format!("{:.1} ± {:.1}%", 100.0 * f, 100.0 * se);
    for c in &v.combinations {
        let ge4 = c.cumulative.iter().find(|x| x.snr_lo == 4.0);
        let b45 = c.per_snr_bin.iter().find(|x| x.snr_lo == 4.0);
        let show = |x: Option<&velmap::validate::paper2d::SnrCell>| {
            x.map_or("-".to_string(), |x| {
                pct(x.cell.fit_fraction, x.cell.fit_fraction_se)
            })
        };
        println!(
            "{:<20} {:>5} {:>16} {:>16} {:>16} {:>14} {:>14} {:>9.2}",
            format!("{} + {}", c.technique, c.smoothing),
            c.runs,
            pct(c.all.fit_fraction, c.all.fit_fraction_se),
            show(ge4),
            show(b45),
            format!("{:+.2} ± {:.2}", c.all.bias_kms, c.all.bias_kms_se),
            format!("{:.2} ± {:.2}", c.all.rms_kms, c.all.rms_kms_se),
            c.all.median_abs_kms,
        );
    }
    for r in &v.requirements {
        println!(
            "{} {}\n    {}",
            if r.pass { "PASS" } else { "FAIL" },
            r.requirement,
            r.detail
        );
    }
}

/// The realistic family (`--mock realistic` or one `realistic-NAME`): both local techniques and
/// the global fit (model and method from `--global-models`' first entry and
/// `--global-method`), seeds `--first-seed` (1) onwards, `--seeds` (5) of them; `--quick`: one
/// seed, and no requirement is checked.
fn run_realistic(args: &ValidateArgs) -> velmap::Result<()> {
    let mocks = super::validate_realistic::realistic_mocks(&args.mock)?;
    let n = if args.quick {
        1
    } else {
        args.seeds.unwrap_or(5)
    };
    if n == 0 {
        return Err(velmap::Error::config("--seeds must be at least 1"));
    }
    let first = args.first_seed.unwrap_or(1);
    let model = args
        .global_opts
        .global_models
        .first()
        .map(|s| s.as_str())
        .unwrap_or(velmap::global::model::choice::AUTO);
    let run = super::validate_realistic::RealisticRun {
        mocks,
        seeds: (first..first + n as u64).collect(),
        map: map_settings(args, MapConfig::default()),
        figure_format: args.figures.figure_format,
        global: !args.local_only,
        model,
        method: &args.global_opts.global_method,
        edges: velmap::global::graph::EdgeSetConfig {
            population_offset: args.global_opts.global_population_offset,
            bright_snr: args.global_opts.global_bright_snr,
            neighbour_across_patches: args.global_opts.global_neighbour_across_patches,
            ..Default::default()
        },
        peer: args.peer.as_deref(),
        out: &args.out,
        force: args.force,
        check: !args.quick,
    };
    super::validate_realistic::run(run)
}

/// Run the validation and write its outputs.
pub fn run(args: ValidateArgs) -> velmap::Result<()> {
    if args.global_opts.global_sbc > 0 {
        let map = map_settings(&args, MapConfig::default());
        let mock = load_mock(&args.mock)?;
        return super::validate_global::run_sbc(
            mock,
            &args.out,
            args.force,
            &args.global_opts,
            map,
        );
    }
    if args.mock == "realistic" {
        return run_realistic(&args);
    }
    let mock = load_mock(&args.mock)?;
    if mock.name.starts_with("realistic") {
        return run_realistic(&args);
    }
    if !(args.crit_scale.is_finite() && args.crit_scale > 0.0) {
        return Err(velmap::Error::config(format!(
            "--crit-scale must be positive, got {}",
            args.crit_scale
        )));
    }
    if !(args.max_wave_aa > 0.0) {
        return Err(velmap::Error::config(format!(
            "--max-wave-aa must be a positive wavelength or inf, got {}",
            args.max_wave_aa
        )));
    }
    if !(args.min_rest_aa.is_finite() && args.min_rest_aa >= 0.0) {
        return Err(velmap::Error::config(format!(
            "--min-rest-aa must be a finite wavelength >= 0 Å, got {}",
            args.min_rest_aa
        )));
    }
    if args.global {
        let map = map_settings(&args, MapConfig::default());
        return super::validate_global::run(
            mock,
            &args.out,
            args.force,
            &args.global_opts,
            map,
            args.quick,
            args.figures.figure_format,
        );
    }
    if matches!(mock.layout, Layout::Hexagon { .. }) {
        return run_2d(&args, mock);
    }
    let mut cfg = Paper1dConfig::new(mock);
    cfg.smoothings = smoothings(&args.smoothing)?;
    if !(args.target_se.is_finite() && args.target_se > 0.0) {
        return Err(velmap::Error::config(format!(
            "--target-se must be positive, got {}",
            args.target_se
        )));
    }
    cfg.levels = args.levels.clone().unwrap_or_else(|| PAPER_LEVELS.to_vec());
    cfg.min_seeds = args.seeds.unwrap_or(cfg.min_seeds);
    cfg.max_seeds = args.max_seeds;
    cfg.batch = args.batch;
    cfg.target_scale_bias_se = args.target_se;
    cfg.first_seed = args.first_seed.unwrap_or(cfg.first_seed);
    cfg.smooth.delta_pix = args.delta;
    cfg.smooth.continuum_pix = args.continuum_pix;
    cfg.mask.max_wave_aa = args.max_wave_aa;
    cfg.mask.min_rest_aa = args.min_rest_aa;
    cfg.mask.oh = args.oh_mask;
    cfg.smooth.spline_s = args.spline_s;
    cfg.pair.crit_scale = args.crit_scale;
    cfg.pair.consistency_kms = args.consistency_kms;
    cfg.pair.shared_noise = args.shared_noise;
    cfg.pair.shared_noise_min_snr = args.shared_noise_min_snr;
    cfg.pair.bin_weights = args.bin_weights;
    cfg.line_mask = args.line_mask.unwrap_or(false);
    if args.quick {
        if args.levels.is_none() {
            cfg.levels = vec![50.0, 12.3, 7.0, 4.0];
        }
        cfg.min_seeds = args.seeds.unwrap_or(10);
        cfg.max_seeds = cfg.min_seeds;
    }
    let fmt = args.figures.figure_format;
    let (bias_name, rms_name) = (fmt.file("bias_vs_snr"), fmt.file("rms_vs_snr"));
    let names = ["validation.json", bias_name.as_str(), rms_name.as_str()];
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
    write_json(&mut out, &json)?;
    let p = out.reserve(&bias_name)?;
    figures::bias_vs_snr(&v, &p)?;
    let p = out.reserve(&rms_name)?;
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
    finish_requirements(args.quick, checks.iter().any(|c| !c.pass));
    Ok(())
}
