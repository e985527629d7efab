//! `velmap simulate`: write a mock galaxy cube with its truth.
use std::path::PathBuf;
use velmap::mock::output::{write_mock, TemplateSource};
use velmap::mock::{load_mock, simulate};
use velmap::templates::Template;

/// Simulate a mock galaxy (DESIGN §7, the paper's §3) and write `DIR/cube.fits` (MaNGA
/// LOGCUBE layout), `DIR/truth.fits` (TRUE_VEL km/s relative to the reference spaxel REFX,
/// REFY; TRUE_SNR) and `DIR/mock.json` (the full configuration and seed).
#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// The mock: a bundled name (`paper-1d`, `paper-2d`) or the path of a mock TOML file
    /// (see models/mocks/ for the documented fields).
    #[arg(long, value_name = "NAME|PATH", default_value = "paper-2d")]
    pub mock: String,
    /// Central S/N, S/N(0) (DER_SNR per pixel), replacing the mock's `snr.snr0`. Default: the mock's (50).
    #[arg(long, value_name = "X")]
    pub snr0: Option<f64>,
    /// Seed of the noise (any unsigned 64-bit integer); the same seed gives the same files.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,
    /// A spectrum file (any kind velmap reads, holding one spectrum) to use as the template of
    /// every spaxel instead of the mock's bundled MaStar templates (no population gradient then).
    /// The real central spaxel of 7991-12701 is the paper-faithful choice (with --template-z 0.0282).
    #[arg(long, value_name = "FILE")]
    pub template: Option<PathBuf>,
    /// Redshift of the --template spectrum (0 for a rest-frame model such as a MaStar SSP).
    #[arg(long, value_name = "Z", default_value_t = 0.0)]
    pub template_z: f64,
    /// Output directory (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Overwrite existing output files.
    #[arg(long)]
    pub force: bool,
}

/// Load the mock, simulate it and write the three files.
pub fn run(args: SimulateArgs) -> velmap::Result<()> {
    let mut cfg = load_mock(&args.mock)?;
    if let Some(s) = args.snr0 {
        if !(s.is_finite() && s > 0.0) {
            return Err(velmap::Error::config(format!(
                "--snr0 must be a positive number, got {s}"
            )));
        }
        cfg.snr.snr0 = s;
    }
    if !(args.template_z.is_finite() && args.template_z > -0.5) {
        return Err(velmap::Error::config(format!(
            "--template-z must be a redshift > -0.5, got {}",
            args.template_z
        )));
    }
    let mut out = velmap::OutputSet::new(&args.out, args.force)?;
    out.check_free(&velmap::mock::output::MOCK_FILES)?;
    let template = match &args.template {
        Some(p) => Some(Template::from_file(p, args.template_z)?),
        None => None,
    };
    let mock = simulate(&cfg, args.seed, template.as_ref())?;
    let source = TemplateSource {
        file: args.template.as_ref().map(|p| p.display().to_string()),
        z: args.template_z,
    };
    write_mock(&mock, &source, &mut out)?;
    let files = out.commit()?;
    let t = &mock.truth;
    let n_data = t
        .inside
        .iter()
        .zip(&t.dead)
        .filter(|(&i, &d)| i && !d)
        .count();
    println!(
        "mock {} (seed {}): {} × {} spaxels, {} with data, {} pixels from {:.1} to {:.1} Å; reference spaxel ({}, {})",
        cfg.name,
        args.seed,
        t.nx,
        t.ny,
        n_data,
        mock.cube.nwave(),
        mock.cube.wave_aa[0],
        mock.cube.wave_aa[mock.cube.nwave() - 1],
        t.ref_x,
        t.ref_y
    );
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
