//! `velmap fit INPUT --out DIR`: the global probabilistic fit of all spaxel velocities.
//!
//! INPUT is a cube (the local stage runs first, anchors technique, and the graph's extra
//! edges are estimated), a `velmap map` output directory (the same graph as from its cube:
//! the cube named in its `summary.json` is read, the map's `pairs.csv` estimates are reused
//! and only the missing edge sets are estimated), or an edge CSV file written by a previous
//! fit (`edges.csv`).

use super::common::{strs, Bar, FigureArgs, MethodArgs};
use super::map::parse_xy;
use clap::Args;
use std::path::PathBuf;
use velmap::cube::CubeMeta;
use velmap::global::graph::{EdgeSetConfig, GivenDistances, Graph};
use velmap::global::model::choice::ModelChoice;
use velmap::global::nuts::NutsConfig;
use velmap::global::{FitConfig, FitResult, Method};
use velmap::output::figures::FigureOptions;
use velmap::output::posterior::{fit_outputs, write_fit_outputs, FitGeometry};
use velmap::technique::graph::{build_graph_from_dir, MapDir};
use velmap::technique::{MapConfig, Technique};
use velmap::{Error, OutputSet};

#[derive(Debug, Clone, Args)]
pub struct SamplerArgs {
    /// Probabilistic model: `auto` (`realistic` when the cube's neighbouring spaxels share noise, by its *CORREL table or else measured from its spectra; `robust` otherwise and for an edge file), a name in models/global (`gaussian`, `robust`, `realistic`, `smooth`; see each file for what it assumes and what its constants were tuned on) or a TOML path.
    #[arg(long, default_value = velmap::global::model::choice::AUTO)]
    pub model: String,
    /// `nuts` (Hamiltonian Monte Carlo around the Laplace approximation) or `laplace` (seconds).
    #[arg(long, default_value = "nuts")]
    pub method: String,
    /// Chains, run in parallel.
    #[arg(long, default_value_t = NutsConfig::default().chains)]
    pub chains: usize,
    /// Tuning iterations per chain (discarded).
    #[arg(long, default_value_t = NutsConfig::default().tune)]
    pub tune: u64,
    /// Kept draws per chain.
    #[arg(long, default_value_t = NutsConfig::default().draws)]
    pub draws: u64,
    /// Seed of the sampler (same seed, same draws, whatever the thread count).
    #[arg(long, default_value_t = NutsConfig::default().seed)]
    pub seed: u64,
    /// Target acceptance probability of the step-size adaptation.
    #[arg(long, default_value_t = NutsConfig::default().target_accept)]
    pub target_accept: f64,
    /// Maximum tree depth (at most 2^depth steps per draw).
    #[arg(long, default_value_t = NutsConfig::default().max_depth)]
    pub max_depth: u64,
    /// Keep every N-th draw in draws.fits.
    #[arg(long, default_value_t = 1)]
    pub thin: usize,
    /// Nearest neighbours per spaxel within its patch (spaxel-neighbour edges; 0 = none).
    #[arg(long, default_value_t = 4)]
    pub neighbour_k: usize,
    /// Smallest distance of a neighbour edge, spaxels. Default: where the cube's noise
    /// correlation falls to 0.11 (its *CORREL table, else MaNGA's exp(−(D/1.92)²/2): 4
    /// spaxels); 1 = the nearest spaxels, for independent noise.
    #[arg(long, value_name = "SPAXELS")]
    pub neighbour_min_distance: Option<f64>,
    /// Smallest distance of a neighbour or spaxel-centre edge between two spectra that both
    /// reach --bright-snr, spaxels (`EdgeSetConfig::bright_min_distance`). Default: where
    /// the cube's noise correlation falls to 0.01 (6 spaxels for MaNGA's), none for a cube
    /// whose noise is not correlated; 0 = no such rule (the graph before session 17).
    #[arg(long, value_name = "SPAXELS")]
    pub bright_min_distance: Option<f64>,
    /// DER_SNR per pixel from which a spectrum counts as bright for --bright-min-distance.
    #[arg(long, value_name = "SNR", default_value_t = EdgeSetConfig::default().bright_snr)]
    pub bright_snr: f64,
    /// Let a spaxel's neighbour edges reach spaxels of other anchors' patches
    /// (`EdgeSetConfig::neighbour_across_patches`).
    #[arg(long, value_name = "BOOL", default_value_t = EdgeSetConfig::default().neighbour_across_patches, action = clap::ArgAction::Set)]
    pub neighbour_across_patches: bool,
    /// Add every pair within each patch (the paper's 9(N/9)² edges; slow, for high precision).
    #[arg(long)]
    pub within_patch: bool,
    /// Remove from every edge the population offset of its bins bluer than 4000 Å rest, as
    /// the edges' own bins measure it (`EdgeSetConfig::population_offset`; `false` = the
    /// paper's estimator's edges).
    #[arg(long, value_name = "BOOL", default_value_t = EdgeSetConfig::default().population_offset, action = clap::ArgAction::Set)]
    pub population_offset: bool,
    /// Gaussian σ of the sky smoothing of the population offset, spaxels.
    #[arg(long, value_name = "SPAXELS", default_value_t = EdgeSetConfig::default().population_smoothing_spaxels)]
    pub population_smoothing: f64,
}

impl SamplerArgs {
    /// The edge distances given on the command line.
    pub fn distances(&self) -> GivenDistances {
        GivenDistances {
            neighbour: self.neighbour_min_distance,
            bright: self.bright_min_distance,
        }
    }

    /// The model, the fit settings and the edge sets these options describe.
    pub fn configs(&self) -> velmap::Result<(ModelChoice, FitConfig, EdgeSetConfig)> {
        let spec = ModelChoice::load(&self.model)?;
        let method = match self.method.as_str() {
            "nuts" => Method::Nuts,
            "laplace" => Method::Laplace,
            m => {
                return Err(Error::config(format!(
                    "--method must be 'nuts' or 'laplace', got '{m}'"
                )))
            }
        };
        if self.chains == 0 || self.draws == 0 {
            return Err(Error::config("--chains and --draws must be at least 1"));
        }
        if !(self.target_accept > 0.0 && self.target_accept < 1.0) {
            return Err(Error::config(format!(
                "--target-accept must be in (0, 1), got {}",
                self.target_accept
            )));
        }
        if self.thin == 0 {
            return Err(Error::config(
                "--thin must be at least 1 (1 keeps every draw)",
            ));
        }
        if self.max_depth == 0 || self.max_depth > 20 {
            return Err(Error::config(format!(
                "--max-depth must be 1..20, got {}",
                self.max_depth
            )));
        }
        let nuts = NutsConfig {
            chains: self.chains,
            tune: self.tune,
            draws: self.draws,
            seed: self.seed,
            target_accept: self.target_accept,
            max_depth: self.max_depth,
            ..NutsConfig::default()
        };
        let cfg = FitConfig {
            method,
            nuts,
            ..FitConfig::default()
        };
        for (name, d) in [
            ("--neighbour-min-distance", self.neighbour_min_distance),
            ("--bright-min-distance", self.bright_min_distance),
        ] {
            if let Some(d) = d {
                if !(d.is_finite() && d >= 0.0) {
                    return Err(Error::config(format!(
                        "{name} must be a distance ≥ 0 in spaxels, got {d}"
                    )));
                }
            }
        }
        EdgeSetConfig::check_bright_snr(self.bright_snr, "--bright-snr")?;
        let sets = EdgeSetConfig {
            spaxel_neighbour: self.neighbour_k > 0,
            neighbour_k: self.neighbour_k.max(1),
            neighbour_across_patches: self.neighbour_across_patches,
            neighbour_min_distance: self
                .neighbour_min_distance
                .unwrap_or(EdgeSetConfig::default().neighbour_min_distance),
            bright_min_distance: self
                .bright_min_distance
                .unwrap_or(EdgeSetConfig::default().bright_min_distance),
            bright_snr: self.bright_snr,
            within_patch: self.within_patch,
            population_offset: self.population_offset,
            population_smoothing_spaxels: self.population_smoothing,
            ..EdgeSetConfig::default()
        };
        velmap::technique::population::check_smoothing(self.population_smoothing)?;
        Ok((spec, cfg, sets))
    }
}

#[derive(Debug, Args)]
pub struct FitArgs {
    /// A cube, a `velmap map` output directory, or an edge CSV file (`edges.csv`).
    pub input: PathBuf,
    /// Output directory (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Overwrite existing outputs.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub sampler: SamplerArgs,
    #[command(flatten)]
    pub method: MethodArgs,
    #[command(flatten)]
    pub figures: FigureArgs,
    /// Reference spaxel `X,Y` (cube input only).
    #[arg(long, value_parser = parse_xy)]
    pub reference: Option<(usize, usize)>,
    /// Position angle of the major axis, degrees east of north (cube input only).
    #[arg(long)]
    pub pa: Option<f64>,
}

/// Print the end-of-fit report: timings, diagnostics and warnings.
pub fn report_fit(fit: &FitResult) {
    let s = &fit.summary;
    let t = &s.timings;
    println!(
        "fit: model {}, {} nodes fit, {} edges; warm start {:.2} s, Laplace {:.2} s, sampling {:.2} s",
        s.model.name, s.n_fitted, s.graph.n_edges, t.warm_start_s, t.laplace_s, t.nuts_s
    );
    if let Some(sm) = &s.sampler {
        println!(
            "sampler: {} chains, max R-hat {:.4}, min bulk ESS {:.0}, min tail ESS {:.0}, {} divergences",
            sm.chains.len(),
            sm.max_rhat,
            sm.min_ess_bulk,
            sm.min_ess_tail,
            sm.divergences
        );
    }
    for w in &s.warnings {
        println!("warning: {w}");
    }
}

pub fn run(args: FitArgs) -> velmap::Result<()> {
    let (spec, cfg, sets) = args.sampler.configs()?;
    args.method.validate()?;
    super::common::check_pa(args.pa)?;
    let out = OutputSet::new(&args.out, args.force)?;
    let figures = FigureOptions::new(args.figures.figure_format);
    out.check_free(&strs(&fit_outputs(&figures)))?;
    let bar = Bar::new();
    let (graph, meta, nx, ny, pa, z, sets) = load_graph(&args, &sets, &bar)?;
    // `auto`'s choice and a `"cube"` correlation length of the η field: by the cube's noise
    // (an edge file's default metadata: `robust`, the Westfall et al. length).
    let spec = spec.for_cube(&meta.noise_correlation)?;
    let progress = velmap::global::nuts::progress_callback(
        &bar,
        cfg.nuts.chains,
        cfg.nuts.tune + cfg.nuts.draws,
    );
    let fit = velmap::global::fit(&graph, &spec, None, &cfg, Some(&progress))
        .map_err(|e| super::common::name_input(e, &args.input))?;
    velmap::progress::Progress::finish_stage(&bar);
    let config_json = serde_json::json!({
        "model_requested": args.sampler.model,
        "model": spec,
        "fit": cfg,
        "edges": sets,
        "noise_correlation": meta.noise_correlation,
    })
    .to_string();
    let geo = FitGeometry {
        meta: &meta,
        nx,
        ny,
        pa_deg: pa,
        config_json,
        thin: args.sampler.thin,
        ref_cz_kms: z.map(|z| z * velmap::consts::C_KMS),
        figures,
    };
    let mut out = out;
    write_fit_outputs(&graph, &fit, &geo, &mut out)?;
    let files = out.commit()?;
    report_fit(&fit);
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

impl FitArgs {
    /// The local map's settings for a cube input (the anchors technique).
    pub fn map_config(&self) -> MapConfig {
        let mut cfg = self.method.map_config(Technique::Anchors);
        cfg.reference = self.reference;
        cfg.anchors.pa_deg = self.pa;
        cfg
    }
}

/// A graph with the header facts, grid size, PA and redshift of its source, and the edge
/// sets it was built with.
type GraphSource = (
    Graph,
    CubeMeta,
    usize,
    usize,
    Option<f64>,
    Option<f64>,
    EdgeSetConfig,
);

/// The graph to fit, with the header facts, grid size, PA and redshift of its source.
fn load_graph(args: &FitArgs, sets: &EdgeSetConfig, bar: &Bar) -> velmap::Result<GraphSource> {
    let input = &args.input;
    // The edge distances from the cube's noise correlation unless given.
    let sets_for = |cube: &velmap::cube::Cube| {
        sets.for_cube(&cube.meta.noise_correlation, args.sampler.distances())
    };
    if input.is_dir() {
        let dir = MapDir::read(input)?;
        let cube = velmap::cube::read(&dir.cube_path)?;
        let used = sets_for(&cube);
        let graph = build_graph_from_dir(&cube, &dir, &used, bar)?;
        return Ok((
            graph,
            cube.meta.clone(),
            cube.nx,
            cube.ny,
            dir.pa_deg,
            dir.redshift,
            used,
        ));
    }
    if input.extension().is_some_and(|e| e == "csv") {
        let graph = Graph::read_csv(input)?;
        let nx = graph
            .nodes
            .iter()
            .map(|n| n.x as usize + 1)
            .max()
            .unwrap_or(1);
        let ny = graph
            .nodes
            .iter()
            .map(|n| n.y as usize + 1)
            .max()
            .unwrap_or(1);
        return Ok((
            graph,
            CubeMeta {
                path: input.display().to_string(),
                ..CubeMeta::default()
            },
            nx,
            ny,
            None,
            None,
            *sets,
        ));
    }
    let cube = velmap::cube::read(input)?;
    let mut mc = args.map_config();
    args.method
        .apply_noise_correlation(&mut mc, &cube.meta.noise_correlation);
    let map = velmap::technique::run_map(&cube, &mc, bar)
        .map_err(|e| super::common::name_input(e, input))?;
    let used = sets_for(&cube);
    let graph = velmap::technique::graph::build_graph(&cube, &map, &used, bar)
        .map_err(|e| super::common::name_input(e, input))?;
    Ok((
        graph,
        cube.meta.clone(),
        cube.nx,
        cube.ny,
        map.pa_deg,
        map.redshift,
        used,
    ))
}
