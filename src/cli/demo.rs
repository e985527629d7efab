//! `velmap demo --out DIR`: the built-in main job. Simulates the paper-2d galaxy from the
//! bundled MaStar templates, maps it with the anchor technique, fits it globally with the
//! default model, and compares both with the truth.

use super::common::{strs, Bar, FigureArgs, MethodArgs};
use super::fit::{report_fit, SamplerArgs};
use clap::Args;
use std::path::PathBuf;
use velmap::mock::output::{write_mock, TemplateSource, MOCK_FILES};
use velmap::output::figures::FigureOptions;
use velmap::output::local::{local_figures, write_local_outputs, LOCAL_OUTPUTS};
use velmap::output::posterior::{fit_outputs, write_fit_outputs, FitGeometry};
use velmap::technique::Technique;
use velmap::validate::accuracy::{local_accuracy, posterior_accuracy};
use velmap::OutputSet;

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Output directory: DIR/mock, DIR/map and DIR/fit are written inside it.
    #[arg(long, default_value = "velmap-demo")]
    pub out: PathBuf,
    /// Overwrite existing outputs.
    #[arg(long)]
    pub force: bool,
    /// Seed of the mock's noise.
    #[arg(long, default_value_t = 1)]
    pub mock_seed: u64,
    /// Central S/N of the mock (default: the paper-2d file's, 50).
    #[arg(long)]
    pub snr0: Option<f64>,
    #[command(flatten)]
    pub sampler: SamplerArgs,
    #[command(flatten)]
    pub method: MethodArgs,
    #[command(flatten)]
    pub figures: FigureArgs,
}

pub fn run(args: DemoArgs) -> velmap::Result<()> {
    let (spec, fit_cfg, sets) = args.sampler.configs()?;
    args.method.validate()?;
    let mut out_mock = OutputSet::new(args.out.join("mock"), args.force)?;
    out_mock.check_free(&MOCK_FILES)?;
    let mut out_map = OutputSet::new(args.out.join("map"), args.force)?;
    out_map.check_free(LOCAL_OUTPUTS)?;
    // The truth is only known after the simulation; the names only depend on there being one.
    let with_truth = FigureOptions {
        format: args.figures.figure_format,
        truth: Some(&[]),
    };
    out_map.check_free(&strs(&local_figures(&with_truth)))?;
    let mut out_fit = OutputSet::new(args.out.join("fit"), args.force)?;
    out_fit.check_free(&strs(&fit_outputs(&with_truth)))?;
    let t0 = std::time::Instant::now();

    let mut mcfg = velmap::mock::load_mock("paper-2d")?;
    if let Some(s) = args.snr0 {
        if !(s.is_finite() && s > 0.0) {
            return Err(velmap::Error::config(format!(
                "--snr0 must be a positive number, got {s}"
            )));
        }
        mcfg.snr.snr0 = s;
    }
    let mock = velmap::mock::simulate(&mcfg, args.mock_seed, None)?;
    write_mock(&mock, &TemplateSource { file: None, z: 0.0 }, &mut out_mock)?;
    let t_sim = t0.elapsed().as_secs_f64();

    let bar = Bar::new();
    let map_cfg = args.method.map_config(Technique::Anchors);
    let map = velmap::technique::run_map(&mock.cube, &map_cfg, &bar)?;
    let figures = FigureOptions {
        format: args.figures.figure_format,
        truth: Some(&mock.truth.vel_kms),
    };
    write_local_outputs(&map, &mock.cube.meta, &figures, &mut out_map)?;

    let t1 = std::time::Instant::now();
    let sets = sets.for_cube(&mock.cube.meta.noise_correlation, args.sampler.distances());
    let graph = velmap::technique::graph::build_graph(&mock.cube, &map, &sets, &bar)?;
    let t_graph = t1.elapsed().as_secs_f64();
    let progress = velmap::global::nuts::progress_callback(
        &bar,
        fit_cfg.nuts.chains,
        fit_cfg.nuts.tune + fit_cfg.nuts.draws,
    );
    let spec = spec.for_cube(&mock.cube.meta.noise_correlation)?;
    let fit = velmap::global::fit(&graph, &spec, None, &fit_cfg, Some(&progress))?;
    velmap::progress::Progress::finish_stage(&bar);
    let config_json = serde_json::json!({ "mock": mcfg, "mock_seed": args.mock_seed, "map": map_cfg, "model": spec, "fit": fit_cfg, "edges": sets }).to_string();
    let geo = FitGeometry {
        meta: &mock.cube.meta,
        nx: map.nx,
        ny: map.ny,
        pa_deg: map.pa_deg,
        config_json,
        thin: args.sampler.thin,
        ref_cz_kms: map.redshift.map(|z| z * velmap::consts::C_KMS),
        figures,
    };
    write_fit_outputs(&graph, &fit, &geo, &mut out_fit)?;
    out_mock.commit()?;
    out_map.commit()?;
    out_fit.commit()?;

    let truth = &mock.truth.vel_kms;
    let la = local_accuracy(&map, truth);
    let pa = posterior_accuracy(&graph, &fit, truth, map.nx);
    let n_sel = map.spaxels.len();
    println!(
        "velmap demo: paper-2d mock (seed {}, S/N(0) {}), {} selected spaxels",
        args.mock_seed, mcfg.snr.snr0, n_sel
    );
    println!("{:<28} {:>10} {:>10}", "", "local map", "global fit");
    println!(
        "{:<28} {:>10} {:>10}",
        "spaxels with a velocity",
        la.n + 1,
        pa.n + 1
    );
    println!(
        "{:<28} {:>9.1}% {:>9.1}%",
        "fraction of selected",
        100.0 * (la.n + 1) as f64 / n_sel as f64,
        100.0 * (pa.n + 1) as f64 / n_sel as f64
    );
    println!(
        "{:<28} {:>10.2} {:>10.2}",
        "rms vs truth (km/s)", la.rms_kms, pa.rms_kms
    );
    println!(
        "{:<28} {:>10.2} {:>10.2}",
        "mean error (km/s)", la.bias_kms, pa.bias_kms
    );
    println!(
        "{:<28} {:>10} {:>9.1}%",
        "68% interval coverage",
        "-",
        100.0 * pa.cover68.unwrap_or(f64::NAN)
    );
    println!(
        "{:<28} {:>10} {:>9.1}%",
        "95% interval coverage",
        "-",
        100.0 * pa.cover95.unwrap_or(f64::NAN)
    );
    println!(
        "timings: simulate {:.1} s, local map {:.1} s, graph edges {:.1} s, fit {:.1} s, total {:.1} s ({} threads)",
        t_sim,
        map.timings.total_s,
        t_graph,
        fit.summary.timings.total_s,
        t0.elapsed().as_secs_f64(),
        rayon::current_num_threads()
    );
    report_fit(&fit);
    println!("outputs in {}/{{mock,map,fit}}", args.out.display());
    Ok(())
}
