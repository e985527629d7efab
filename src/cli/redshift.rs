//! `velmap redshift FILE --template T`: absolute cz of each spectrum against a rest-frame template.

use clap::Args;
use std::path::PathBuf;
use velmap::smooth::{SmoothConfig, SmoothingKind};
use velmap::xcorr::redshift::{self, RedshiftConfig, RedshiftResult};
use velmap::{Error, Result};

/// Measure cz (km/s, 1 + z = λ_obs/λ_rest, the DAP convention) of every spectrum in FILE by the
/// paper's estimator against a rest-frame template: a wide scan, then the 4-bin mirror estimate.
#[derive(Debug, Args)]
pub struct RedshiftArgs {
    /// A file of spectra (DAP spectrum rows, a cube, a text spectrum, ...): every spectrum in it.
    pub file: PathBuf,
    /// Template: a bundled MaStar SSP name (e.g. `MaStar-SSP-A09.000-Z+0.00`) or a file with one
    /// rest-frame spectrum.
    #[arg(long, default_value = redshift::DEFAULT_TEMPLATE)]
    pub template: String,
    /// Smoother: `iterative` or `spline`.
    #[arg(long, default_value = "iterative")]
    pub smoothing: SmoothingKind,
    /// Iterative smoothing length Δ, log-λ pixels.
    #[arg(long, default_value_t = 1.5)]
    pub delta: f64,
    /// Criterion scale c.
    #[arg(long, default_value_t = 1.0)]
    pub crit_scale: f64,
    /// Lower end of the cz scan, km/s.
    #[arg(long, default_value_t = 0.0)]
    pub cz_min: f64,
    /// Upper end of the cz scan, km/s.
    #[arg(long, default_value_t = 30000.0)]
    pub cz_max: f64,
    /// Do not mask gas emission lines and sky lines.
    #[arg(long)]
    pub no_line_mask: bool,
    /// Mask the strong OH sky lines too (as `velmap map --oh-mask`).
    #[arg(long, value_name = "BOOL", default_value_t = velmap::spectrum::lines::LineMaskConfig::default().oh, action = clap::ArgAction::Set)]
    pub oh_mask: bool,
    /// Print a JSON list instead of a table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: RedshiftArgs) -> Result<()> {
    if !(args.cz_min.is_finite()
        && args.cz_max.is_finite()
        && args.cz_max > args.cz_min + 1000.0
        && args.cz_min > -50000.0)
    {
        return Err(Error::config(format!(
            "--cz-min/--cz-max must be finite with cz_max > cz_min + 1000 km/s, got {} .. {}",
            args.cz_min, args.cz_max
        )));
    }
    let smooth = SmoothConfig {
        kind: args.smoothing,
        delta_pix: args.delta,
        ..Default::default()
    };
    smooth.validate()?;
    let mut cfg = RedshiftConfig {
        cz_min_kms: args.cz_min,
        cz_max_kms: args.cz_max,
        smooth,
        no_line_mask: args.no_line_mask,
        ..Default::default()
    };
    cfg.pair.crit_scale = args.crit_scale;
    cfg.mask.oh = args.oh_mask;
    cfg.pair.validate()?;
    let cube = velmap::cube::read(&args.file)?;
    let tpl_spec = redshift::read_template(&args.template)?;
    let tpl = redshift::prepare_template(&tpl_spec, &cfg)
        .map_err(|e| Error::data(format!("template {}: {e}", args.template)))?;
    let mut out: Vec<RedshiftResult> = Vec::with_capacity(cube.nspaxels());
    for i in 0..cube.nspaxels() {
        let mut r = redshift::measure_cz_prepared(&cube.spectrum(i), &tpl, &cfg);
        r.index = i;
        out.push(r);
    }
    if args.json {
        let v: Vec<serde_json::Value> = out
            .iter()
            .map(|r| {
                serde_json::json!({
                    "index": r.index,
                    "cz_kms": r.cz_kms.is_finite().then_some(r.cz_kms),
                    "sigma_kms": r.sigma_kms.is_finite().then_some(r.sigma_kms),
                    "status": r.status,
                    "reason": r.reason,
                    "n_bins_pass": r.n_bins_pass,
                    "wide_cz_kms": r.wide_cz_kms.is_finite().then_some(r.wide_cz_kms),
                    "bins": r.estimate.as_ref().map(|e| &e.bins),
                })
            })
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&v).map_err(|e| Error::data(e.to_string()))?
        );
    } else {
        println!(
            "{:>5} {:>10} {:>8} {:>5} {:>9}  reason",
            "index", "cz_kms", "sigma", "bins", "status"
        );
        for r in &out {
            println!(
                "{:>5} {:>10.1} {:>8.1} {:>5} {:>9}  {}",
                r.index, r.cz_kms, r.sigma_kms, r.n_bins_pass, r.status, r.reason
            );
        }
    }
    Ok(())
}
