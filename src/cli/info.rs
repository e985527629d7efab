//! `velmap info FILE`: what was read from a file, before any measurement.
use std::path::PathBuf;
use velmap::cube::info::info;
use velmap::cube::select::{SelectionConfig, DEFAULT_MIN_GOOD_FRACTION};

/// Describe a cube or spectrum file: its kind, dimensions, wavelength grid (range, sampling
/// in km/s per pixel, air or vacuum), header identity, which spaxels would be used and why
/// the others would not, and their DER_SNR distribution.
#[derive(clap::Args, Debug)]
pub struct InfoArgs {
    /// The file to describe: a MaNGA LOGCUBE (.fits or .fits.gz), a MUSE-style cube, a file
    /// of spectra as rows (MaNGA DAP test-spectra layout), a MaStar template or a text
    /// spectrum (columns: wavelength Å, flux, ivar, flag 1 = good). The kind is detected
    /// from the content.
    pub file: PathBuf,
    /// Print the report as JSON (for scripts) instead of text.
    #[arg(long)]
    pub json: bool,
    /// Minimum fraction of the wavelength grid's pixels that must be good for a spaxel to be
    /// selected, in [0, 1]. Default 0.8284 = 3780/4563, the paper's threshold on the MaNGA grid.
    #[arg(long, value_name = "FRACTION", default_value_t = DEFAULT_MIN_GOOD_FRACTION)]
    pub min_good_fraction: f64,
    /// Minimum number of good pixels for a spaxel to be selected; replaces
    /// --min-good-fraction when given. Default: unset.
    #[arg(long, value_name = "N")]
    pub min_good_pixels: Option<usize>,
    /// Minimum DER_SNR (dimensionless) for a spaxel to be selected. Default: no cut.
    #[arg(long, value_name = "SNR")]
    pub min_snr: Option<f64>,
}

/// Read the file, select spaxels and print the report.
pub fn run(args: InfoArgs) -> velmap::Result<()> {
    let cfg = SelectionConfig {
        min_good_fraction: args.min_good_fraction,
        min_good_pixels: args.min_good_pixels,
        min_snr: args.min_snr,
    };
    cfg.validate()
        .map_err(|e| velmap::Error::config(format!("--{}", e.to_string().replace('_', "-"))))?;
    let cube = velmap::cube::read(&args.file)?;
    let report = info(&cube, &cfg)?;
    let text = if args.json {
        let s = serde_json::to_string_pretty(&report)
            .map_err(|e| velmap::Error::data(format!("cannot format the report as JSON: {e}")))?;
        format!("{s}\n")
    } else {
        report.to_string()
    };
    // Through the CLI's stdout rules: a closed pipe ends quietly, a full disk is an error.
    println!("{}", text.strip_suffix('\n').unwrap_or(&text));
    Ok(())
}
