//! `velmap map CUBE --out DIR`: the paper's local method on a cube.

use super::common::{strs, Bar, FigureArgs, MethodArgs};
use clap::Args;
use std::path::PathBuf;
use velmap::output::figures::FigureOptions;
use velmap::output::local::{local_figures, write_local_outputs, LOCAL_OUTPUTS};
use velmap::technique::{MapConfig, Technique};
use velmap::OutputSet;

#[derive(Debug, Args)]
pub struct MapArgs {
    /// Input cube (MaNGA LOGCUBE .fits/.fits.gz, MUSE-style cube, or any file `velmap info` reads).
    pub cube: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite existing outputs.
    #[arg(long)]
    pub force: bool,
    /// `center` (every spaxel against the reference) or `anchors` (nine anchors and their patches).
    #[arg(long, default_value = "anchors")]
    pub technique: Technique,
    #[command(flatten)]
    pub method: MethodArgs,
    #[command(flatten)]
    pub figures: FigureArgs,
    /// Reference spaxel `X,Y` (zero-based). Default: highest S/N within 5 spaxels of the footprint centre.
    #[arg(long, value_parser = parse_xy)]
    pub reference: Option<(usize, usize)>,
    /// Position angle of the major axis, degrees east of north (north = +y). Default: measured
    /// from the white-light image.
    #[arg(long)]
    pub pa: Option<f64>,
    /// Anchor radii in spaxels `MAJOR,MINOR,DIAG+,DIAG-` (the paper used 16,8,7,7 for
    /// 7991-12701). Default: automatic (largest radius with good S/N and all bins passing).
    #[arg(long, value_parser = parse_radii)]
    pub anchor_radii: Option<[f64; 4]>,
    /// Minimum good-pixel fraction for a spaxel to be used (default 3780/4563, the paper's).
    #[arg(long)]
    pub min_good_fraction: Option<f64>,
    /// Also measure the relative broadening σ² − σ_ref² from the correlation peaks' widths
    /// (Tonry & Davis; `STELLAR_SIGMA2_REL` in maps.fits, `dsigma2_kms2` in pairs.csv). Costs
    /// about 1.6× the map's time and is not yet reliable on realistic spectra
    /// (docs/method.md); without it those are written empty.
    #[arg(long)]
    pub broadening: bool,
}

/// Parse `X,Y`.
pub fn parse_xy(s: &str) -> Result<(usize, usize), String> {
    let v: Vec<&str> = s.split(',').collect();
    match v.as_slice() {
        [x, y] => Ok((
            x.trim()
                .parse()
                .map_err(|_| format!("'{s}' is not X,Y with whole numbers"))?,
            y.trim()
                .parse()
                .map_err(|_| format!("'{s}' is not X,Y with whole numbers"))?,
        )),
        _ => Err(format!("'{s}' is not X,Y")),
    }
}

fn parse_radii(s: &str) -> Result<[f64; 4], String> {
    let v: Result<Vec<f64>, _> = s.split(',').map(|t| t.trim().parse::<f64>()).collect();
    match v {
        Ok(v) if v.len() == 4 && v.iter().all(|r| r.is_finite() && *r >= 1.0) => {
            Ok([v[0], v[1], v[2], v[3]])
        }
        _ => Err(format!(
            "'{s}' is not four radii MAJOR,MINOR,DIAG+,DIAG- of at least 1 spaxel"
        )),
    }
}

impl MapArgs {
    /// The library configuration these options describe.
    pub fn config(&self) -> velmap::Result<MapConfig> {
        self.method.validate()?;
        super::common::check_pa(self.pa)?;
        let mut cfg = self.method.map_config(self.technique);
        cfg.reference = self.reference;
        cfg.anchors.pa_deg = self.pa;
        cfg.pair.broadening = self.broadening;
        cfg.anchors.radii = self.anchor_radii;
        if let Some(f) = self.min_good_fraction {
            cfg.selection.min_good_fraction = f;
        }
        cfg.selection.validate()?;
        Ok(cfg)
    }
}

pub fn run(args: MapArgs) -> velmap::Result<()> {
    let mut cfg = args.config()?;
    let out = OutputSet::new(&args.out, args.force)?;
    out.check_free(LOCAL_OUTPUTS)?;
    let figures = FigureOptions::new(args.figures.figure_format);
    out.check_free(&strs(&local_figures(&figures)))?;
    let cube = velmap::cube::read(&args.cube)?;
    args.method
        .apply_noise_correlation(&mut cfg, &cube.meta.noise_correlation);
    let map = velmap::technique::run_map(&cube, &cfg, &Bar::new())
        .map_err(|e| super::common::name_input(e, &args.cube))?;
    let mut out = out;
    write_local_outputs(&map, &cube.meta, &figures, &mut out)?;
    let files = out.commit()?;
    let stats = velmap::output::summary::pass_stats(&map);
    let r = &map.spaxels[map.reference];
    println!(
        "{}: {} selected spaxels, {} fit ({:.1}% of the others), reference ({}, {}) S/N {:.1}, technique {}, {} anchors, {:.2} s on {} threads",
        args.cube.display(),
        map.spaxels.len(),
        map.n_fit(),
        100.0 * stats.fit_fraction,
        r.x,
        r.y,
        r.snr,
        cfg.technique,
        map.anchors.len(),
        map.timings.total_s,
        rayon::current_num_threads()
    );
    for w in &map.warnings {
        println!("warning: {w}");
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}
