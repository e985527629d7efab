//! `velmap pair A B`: the paper's pairwise estimate between two spectra.

use super::common::MethodArgs;
use clap::Args;
use std::path::PathBuf;
use velmap::smooth::SmoothConfig;
use velmap::spectrum::lines::{LineMask, LineMaskConfig};
use velmap::technique::noise::CubeNoise;
use velmap::xcorr::{self, PairEstimate};
use velmap::{Error, Result, Spectrum};

/// Estimate v_B − v_A between two spectra (paper §2: smoothed, shifted A against raw B in four
/// bins, the mirror, the symmetry criterion).
#[derive(Debug, Args)]
pub struct PairArgs {
    /// Spectrum A: any file `velmap` reads (its spectrum 0), or `CUBE:x,y` for the spaxel
    /// (x, y) of a cube (zero-based, x along NAXIS1).
    pub a: String,
    /// Spectrum B, as A. The estimate is dv = v_B − v_A (km/s, positive = B more redshifted).
    pub b: String,
    #[command(flatten)]
    pub method: MethodArgs,
    /// Number of wavelength bins (equal pixel counts on the log grid).
    #[arg(long, default_value_t = 4)]
    pub n_bins: usize,
    /// Half-width of the gas emission-line masks, km/s about each line at redshift z.
    #[arg(long, default_value_t = 450.0)]
    pub line_half_width_kms: f64,
    /// Mask the bundled telluric absorption regions too.
    #[arg(long)]
    pub telluric: bool,
    /// Keep wavelengths redder than this observed wavelength (Å); default: mask beyond 7700 Å.
    /// Pass `inf` to keep the whole red end.
    #[arg(long, default_value_t = 7700.0)]
    pub max_wave_aa: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// A spaxel of a cube given as `CUBE:x,y`: the cube's path, (x, y) and noise correlation.
struct Spaxel {
    path: PathBuf,
    xy: (usize, usize),
    correlation: velmap::cube::correlation::SpatialCorrelation,
}

/// A spectrum argument: `PATH` or `PATH:x,y` (then also the spaxel).
fn read_spec(arg: &str) -> Result<(Spectrum, Option<f64>, String, Option<Spaxel>)> {
    if let Some((path, xy)) = arg.rsplit_once(':') {
        if let Some((xs, ys)) = xy.split_once(',') {
            if let (Ok(x), Ok(y)) = (xs.trim().parse::<usize>(), ys.trim().parse::<usize>()) {
                let p = PathBuf::from(path);
                let cube = velmap::cube::read(&p)?;
                if x >= cube.nx || y >= cube.ny {
                    return Err(Error::input(
                        &p,
                        format!(
                            "spaxel ({x}, {y}) is outside the {} x {} grid",
                            cube.nx, cube.ny
                        ),
                    ));
                }
                let i = cube.index(x, y);
                let spaxel = Spaxel {
                    path: p,
                    xy: (x, y),
                    correlation: cube.meta.noise_correlation.clone(),
                };
                return Ok((
                    cube.spectrum(i),
                    cube.meta.redshift,
                    arg.to_string(),
                    Some(spaxel),
                ));
            }
        }
    }
    let p = PathBuf::from(arg);
    let cube = velmap::cube::read(&p)?;
    Ok((cube.spectrum(0), cube.meta.redshift, arg.to_string(), None))
}

impl PairArgs {
    /// The smoother, estimator and line-mask settings these options describe (validated).
    pub fn configs(&self) -> Result<(SmoothConfig, xcorr::PairConfig, LineMaskConfig)> {
        self.method.validate()?;
        let mask = LineMaskConfig {
            gas_half_width_kms: self.line_half_width_kms,
            telluric: self.telluric,
            max_wave_aa: self.max_wave_aa,
            min_rest_aa: self.method.min_rest_aa,
            oh: self.method.oh_mask,
            ..Default::default()
        };
        let pair = xcorr::PairConfig {
            n_bins: self.n_bins,
            ..self.method.pair()
        };
        pair.validate()?;
        Ok((self.method.smooth(), pair, mask))
    }

    /// The line mask and where its redshift came from (`None` with `--no-line-mask`): the
    /// redshift is `--z`, else a file's (`za`, `zb`), else measured on A against the
    /// bundled template.
    pub fn line_mask(
        &self,
        a: &Spectrum,
        za: Option<f64>,
        zb: Option<f64>,
    ) -> Result<(LineMask, Option<(f64, String)>)> {
        if self.method.no_line_mask {
            return Ok((LineMask::none(), None));
        }
        let (_, _, cfg) = self.configs()?;
        let (z, src) = mask_redshift(self, a, za, zb)?;
        Ok((LineMask::with_config(z, &cfg), Some((z, src))))
    }
}

/// The redshift for the line mask: `--z`, else the file's, else measured on A against the
/// bundled template.
fn mask_redshift(
    args: &PairArgs,
    a: &Spectrum,
    za: Option<f64>,
    zb: Option<f64>,
) -> Result<(f64, String)> {
    if let Some(z) = args.method.z {
        return Ok((z, "--z".into()));
    }
    if let Some(z) = za.or(zb) {
        return Ok((z, "file header".into()));
    }
    let tpl = xcorr::redshift::read_template(xcorr::redshift::DEFAULT_TEMPLATE)?;
    let cfg = xcorr::redshift::RedshiftConfig {
        smooth: args.method.smooth(),
        ..Default::default()
    };
    let r = xcorr::redshift::measure_cz(a, &tpl, &cfg);
    if r.status == "ok" {
        Ok((
            r.cz_kms / velmap::consts::C_KMS,
            format!(
                "measured on A against {}",
                xcorr::redshift::DEFAULT_TEMPLATE
            ),
        ))
    } else {
        Err(Error::data(format!(
            "{}: no redshift for the line mask (none in the file, and measuring it failed: {}); pass --z or --no-line-mask",
            args.a, r.reason
        )))
    }
}

pub fn run(args: PairArgs) -> Result<()> {
    let (smooth, pc, _) = args.configs()?;
    if !(args.line_half_width_kms.is_finite() && args.line_half_width_kms >= 0.0) {
        return Err(Error::config(format!(
            "--line-half-width-kms must be a finite width >= 0 km/s, got {}",
            args.line_half_width_kms
        )));
    }
    if !(args.max_wave_aa > 0.0) {
        return Err(Error::config(format!(
            "--max-wave-aa must be a positive wavelength in Å (or inf), got {}",
            args.max_wave_aa
        )));
    }
    let (sa, za, la, xa) = read_spec(&args.a)?;
    let (sb, zb, lb, xb) = read_spec(&args.b)?;
    // Two spaxels of one cube share noise (`--shared-noise`).
    let noise = match (&xa, &xb) {
        (Some(a), Some(b)) if a.path == b.path => {
            Some(CubeNoise::of_correlation(&a.correlation, &smooth, &pc)?)
        }
        _ => None,
    };
    let snr = |s: &velmap::cube::Spectrum| {
        velmap::spectrum::snr::der_snr(&s.flux, &s.good).unwrap_or(f64::NAN)
    };
    let shared = match (&noise, &xa, &xb) {
        (Some(n), Some(a), Some(b)) if pc.shares_noise_at(snr(&sa), snr(&sb)) => {
            n.between(a.xy, b.xy)
        }
        _ => None,
    };
    let (mask, z_info) = args.line_mask(&sa, za, zb)?;
    let pa = xcorr::prepare(&sa, &smooth, &mask).map_err(|e| Error::data(format!("{la}: {e}")))?;
    let pb = xcorr::prepare(&sb, &smooth, &mask).map_err(|e| Error::data(format!("{lb}: {e}")))?;
    let t0 = std::time::Instant::now();
    let e = xcorr::estimate_pair_shared(&pa, &pb, shared, &pc);
    let ms = t0.elapsed().as_secs_f64() * 1e3;
    if args.json {
        let v = serde_json::json!({
            "a": la, "b": lb,
            "smoothing": smooth.kind.to_string(),
            "crit_scale": pc.crit_scale,
            "line_mask": z_info.as_ref().map(|(z, s)| serde_json::json!({"z": z, "source": s})),
            "dv_kms": finite(e.dv_kms),
            "sigma_kms": finite(e.sigma_kms),
            "n_bins_pass": e.n_bins_pass,
            "fit": e.fit,
            "c_min": finite(e.c_min),
            "bins": e.bins,
            "elapsed_ms": ms,
        });
        println!(
            "{}",
            serde_json::to_string_pretty(&v).map_err(|e| Error::data(e.to_string()))?
        );
    } else {
        print_table(&la, &lb, &e, z_info.as_ref(), ms, pc.min_bins_pass);
    }
    Ok(())
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

fn print_table(
    la: &str,
    lb: &str,
    e: &PairEstimate,
    z: Option<&(f64, String)>,
    ms: f64,
    need: usize,
) {
    println!("A = {la}");
    println!("B = {lb}");
    match z {
        Some((z, s)) => println!("line mask at z = {z:.5} ({s})"),
        None => println!("line mask: off"),
    }
    println!(
        "{:>9} {:>9} {:>10} {:>10} {:>5} {:>7} {:>7}",
        "lo_aa", "hi_aa", "dv_ab", "dv_ba", "pass", "c_min", "sd"
    );
    for b in &e.bins {
        let f = |v: Option<f64>, edge: bool| match v {
            Some(v) => format!("{v:.1}"),
            None if edge => "edge".into(),
            None => "-".into(),
        };
        println!(
            "{:>9.1} {:>9.1} {:>10} {:>10} {:>5} {:>7.2} {:>7.2}",
            b.lo_aa,
            b.hi_aa,
            f(b.dv_ab_kms, b.at_edge_ab),
            f(b.dv_ba_kms, b.at_edge_ba),
            if b.pass { "yes" } else { "no" },
            b.c_min,
            b.sd_kms
        );
    }
    if e.fit {
        println!(
            "dv_kms = {:.1} ± {:.1} (v_B − v_A), {} bins pass, c_min {:.2}",
            e.dv_kms, e.sigma_kms, e.n_bins_pass, e.c_min
        );
    } else {
        println!(
            "no fit: {} bins pass (need {need}), c_min {:.2}",
            e.n_bins_pass, e.c_min
        );
    }
    println!("({ms:.1} ms)");
}
