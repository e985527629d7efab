//! `velmap compare MAPDIR DAP_MAPS.fits`: velmap's map against a MaNGA DAP MAPS file's
//! stellar velocities (the library's `velmap::compare` does the work).
use std::path::PathBuf;
use velmap::compare::output::{compare_figure_files, write_compare_outputs, COMPARE_OUTPUTS};
use velmap::compare::{compare_files, CompareConfig, SnrSource};
use velmap::OutputSet;

/// Compare velmap's velocity map with the stellar velocities of a MaNGA DAP MAPS file of the
/// same cube: both are put in the DAP's frame exactly (relativistic composition, REFCZ and
/// SCINPVEL), the one free constant (velmap's reference velocity) is removed as a weighted
/// median, and the differences are summarised per S/N bin (N, median, rms, robust sigma, and
/// chi with both quoted errors) with the slope velmap/DAP at S/N >= 4. A DAP bin of several
/// spaxels is compared once (against velmap's weighted mean over it); DONOTUSE spaxels are
/// excluded. Writes compare.json, compare.csv and figures (docs/validation.md, "Comparing
/// with the MaNGA DAP").
#[derive(clap::Args, Debug)]
pub struct CompareArgs {
    /// velmap's output directory (`velmap map --out`), or its maps.fits.
    pub map_dir: PathBuf,
    /// The DAP's MAPS file of the same cube (manga-PLATE-IFU-MAPS-DAPTYPE.fits[.gz]).
    pub dap_maps: PathBuf,
    /// Output directory. Default: MAPDIR/compare.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Overwrite existing outputs.
    #[arg(long)]
    pub force: bool,
    /// c z of the DAP's velocity frame, km/s, instead of the file's SCINPVEL (or Z, NSA_Z).
    #[arg(long, value_name = "KMS")]
    pub dap_cz: Option<f64>,
    /// Whose S/N places a spaxel (or DAP bin) in the S/N bins: the DAP's SPX_SNR or velmap's.
    #[arg(long, value_enum, default_value = "dap")]
    pub snr: SnrSource,
    #[command(flatten)]
    pub figures: super::common::FigureArgs,
}

pub fn run(args: CompareArgs) -> velmap::Result<()> {
    let cfg = CompareConfig {
        dap_cz_kms: args.dap_cz,
        snr: args.snr,
        ..CompareConfig::default()
    };
    let out_dir = args.out.clone().unwrap_or_else(|| {
        if args.map_dir.is_dir() {
            args.map_dir.join("compare")
        } else {
            args.map_dir
                .parent()
                .map(|p| p.join("compare"))
                .unwrap_or_else(|| PathBuf::from("compare"))
        }
    });
    let mut out = OutputSet::new(&out_dir, args.force)?;
    out.check_free(COMPARE_OUTPUTS)?;
    let figure_files = compare_figure_files(args.figures.figure_format);
    out.check_free(&super::common::strs(&figure_files))?;
    let c = compare_files(&args.map_dir, &args.dap_maps, &cfg)?;
    write_compare_outputs(&c, args.figures.figure_format, &mut out)?;
    let files = out.commit()?;
    let opt = |v: Option<f64>| {
        v.map(|v| format!("{v:+.1} km/s"))
            .unwrap_or_else(|| "n/a".into())
    };
    println!(
        "{} vs {}: {} units compared ({} DAP bins of several spaxels, {} spaxels), DAP frame c z = {:.1} km/s ({}), REFCZ = {}",
        c.velmap_maps,
        c.dap_maps,
        c.n_units,
        c.n_units_binned,
        c.n_spaxels_compared,
        c.dap_cz_kms,
        c.dap_cz_source,
        c.refcz_kms.map(|v| format!("{v:.1} km/s")).unwrap_or_else(|| "unknown".into())
    );
    println!(
        "offset velmap - DAP: {} at the reference spaxel ({}, {}), {:+.1} km/s robust (weighted median; removed below)",
        opt(c.offset_at_reference_kms),
        c.reference_x,
        c.reference_y,
        c.offset_robust_kms
    );
    println!(
        "{:<9} {:>6} {:>10} {:>9} {:>10} {:>9} {:>8} {:>8}",
        "S/N", "N", "median", "rms", "robust_sd", "err_med", "chi_rms", "chi_rsd"
    );
    let dash = |v: f64, p: usize| {
        if v.is_finite() {
            format!("{v:.p$}")
        } else {
            "-".into()
        }
    };
    for b in c.snr_bins.iter().chain(std::iter::once(&c.all)) {
        println!(
            "{:<9} {:>6} {:>10} {:>9} {:>10} {:>9} {:>8} {:>8}",
            b.label,
            b.n,
            dash(b.median_diff_kms, 1),
            dash(b.rms_diff_kms, 1),
            dash(b.robust_sigma_kms, 1),
            dash(b.median_error_kms, 1),
            dash(b.chi_rms, 2),
            dash(b.chi_robust_sigma, 2)
        );
    }
    println!(
        "(km/s; S/N of the {}; {} units below S/N 2 only in 'all')",
        match c.snr_source {
            SnrSource::Dap => "DAP's SPX_SNR",
            SnrSource::Velmap => "velmap's SPX_SNR",
        },
        c.n_below_snr2
    );
    println!(
        "slope velmap/DAP at S/N >= {}: {} ± {} ({} units; least squares {})",
        c.slope.min_snr,
        dash(c.slope.slope, 4),
        dash(c.slope.slope_se, 4),
        c.slope.n,
        dash(c.slope.slope_ols, 4)
    );
    for w in &c.warnings {
        println!("warning: {w}");
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
