//! Everything `velmap fit` writes: `posterior.fits`, `draws.fits`, `edges.csv`,
//! `fit_summary.json` and the posterior figures.

use crate::cube::CubeMeta;
use crate::global::graph::Graph;
use crate::global::FitResult;
use crate::output::figures as fig;
use crate::output::maps::{
    write_draws, write_posterior, Draws, HyperSummary, PosteriorImages, DISCONNECTED, MULTIMODAL,
    NOCOV, UNCONVERGED,
};
use crate::output::summary::to_json;
use crate::output::OutputSet;
use crate::{Error, Result};

/// The files a fit writes with PNG figures and no truth, relative to its output directory
/// ([`fit_outputs`] in general).
pub const FIT_OUTPUTS: &[&str] = &[
    "posterior.fits",
    "draws.fits",
    "edges.csv",
    "fit_summary.json",
    "posterior_mean.png",
    "posterior_sd.png",
    "posterior_rotation_curves.png",
    "edge_residuals.png",
    "rank_plot.png",
];

/// The figures a mock's truth adds (see [`fig::FigureOptions::truth`]).
pub const FIT_TRUTH_FIGURES: &[&str] = &["truth_velocity_map.png", "posterior_error_map.png"];

/// The files [`write_fit_outputs`] writes with `figures`.
pub fn fit_outputs(figures: &fig::FigureOptions) -> Vec<String> {
    let truth: &[&str] = if figures.truth.is_some() {
        FIT_TRUTH_FIGURES
    } else {
        &[]
    };
    FIT_OUTPUTS
        .iter()
        .chain(truth)
        .map(|n| match n.strip_suffix(".png") {
            Some(stem) => figures.format.file(stem),
            None => n.to_string(),
        })
        .collect()
}

/// Where the fit's spaxels sit: the grid, the header facts, and the geometry of the
/// rotation-curve slices.
#[derive(Debug, Clone)]
pub struct FitGeometry<'a> {
    pub meta: &'a CubeMeta,
    pub nx: usize,
    pub ny: usize,
    /// Position angle of the major axis, degrees east of north, for the slices (if known).
    pub pa_deg: Option<f64>,
    /// The run's configuration, as JSON (written in every FITS primary header).
    pub config_json: String,
    /// Keep every `thin`-th draw in `draws.fits` (1 = all).
    pub thin: usize,
    /// c·z of the reference spaxel, km/s (`REFCZ`), when known (also gives the figures'
    /// kpc scale).
    pub ref_cz_kms: Option<f64>,
    /// Format of the figures, and a mock's truth to overlay.
    pub figures: fig::FigureOptions<'a>,
}

fn units(name: &str) -> String {
    if name.ends_with("_kms") {
        "km/s".into()
    } else {
        String::new()
    }
}

/// Write all fit outputs into `out` (under temporary names until `out` is committed).
pub fn write_fit_outputs(
    graph: &Graph,
    fit: &FitResult,
    geo: &FitGeometry,
    out: &mut OutputSet,
) -> Result<()> {
    write_posterior(
        &out.reserve("posterior.fits")?,
        &posterior_images(graph, fit, geo),
    )?;
    write_draws(&out.reserve("draws.fits")?, &fit_draws(graph, fit, geo))?;
    graph.write_csv(&out.reserve("edges.csv")?)?;
    let p = out.reserve("fit_summary.json")?;
    std::fs::write(&p, to_json(&fit.summary)?).map_err(|e| Error::output(&p, e.to_string()))?;
    write_fit_figures(graph, fit, geo, out)
}

/// The posterior summary images of `fit` (the content of `posterior.fits`).
pub fn posterior_images<'a>(
    graph: &Graph,
    fit: &FitResult,
    geo: &FitGeometry<'a>,
) -> PosteriorImages<'a> {
    let (nx, ny) = (geo.nx, geo.ny);
    let grid = |v: &[f64]| graph.node_grid(v, nx, ny);
    let ns = &fit.nodes;
    let rx = graph.nodes[graph.reference].x as usize;
    let ry = graph.nodes[graph.reference].y as usize;
    let s = &fit.summary;
    let mut mask = vec![NOCOV; nx * ny];
    for (k, n) in graph.nodes.iter().enumerate() {
        if !(n.x >= 0.0 && n.y >= 0.0 && (n.x as usize) < nx && (n.y as usize) < ny) {
            continue; // off the grid, as in `node_grid`
        }
        let i = n.y as usize * nx + n.x as usize;
        mask[i] = if !ns.fitted[k] {
            DISCONNECTED
        } else if ns.multimodal.get(k).copied().unwrap_or(false) {
            MULTIMODAL | UNCONVERGED
        } else if k != graph.reference
            && crate::global::unmixed(
                ns.rhat[k],
                ns.ess_bulk[k],
                s.settings.rhat_warn,
                s.settings.ess_warn,
            )
        {
            UNCONVERGED
        } else {
            0
        };
    }
    let hyper: Vec<HyperSummary> = s
        .hypers
        .iter()
        .map(|h| HyperSummary {
            name: h.name.clone(),
            unit: units(&h.name),
            mean: h.mean,
            sd: h.sd,
            q025: h.q025,
            q160: f64::NAN,
            q500: h.q500,
            q840: f64::NAN,
            q975: h.q975,
            rhat: h.rhat,
            ess_bulk: h.ess_bulk,
            ess_tail: h.ess_tail,
        })
        .collect();
    let method = if s.sampler.is_some() {
        "nuts"
    } else {
        "laplace"
    };
    PosteriorImages {
        meta: geo.meta,
        nx,
        ny,
        vel_mean: grid(&ns.mean),
        vel_sd: grid(&ns.sd),
        vel_q025: grid(&ns.q025),
        vel_q160: grid(&ns.q160),
        vel_q500: grid(&ns.q500),
        vel_q840: grid(&ns.q840),
        vel_q975: grid(&ns.q975),
        rhat: grid(&ns.rhat),
        ess_bulk: grid(&ns.ess_bulk),
        ess_tail: grid(&ns.ess_tail),
        vel_mask: mask,
        ref_xy: (rx, ry),
        ref_cz_kms: geo.ref_cz_kms,
        model: s.model.name.clone(),
        method: method.into(),
        hyper,
        config_json: geo.config_json.clone(),
        extra_primary: Vec::new(),
    }
}

/// The posterior draws of `fit`, thinned by `geo.thin` (the content of `draws.fits`).
pub fn fit_draws<'a>(graph: &Graph, fit: &FitResult, geo: &FitGeometry<'a>) -> Draws<'a> {
    let s = &fit.summary;
    let rx = graph.nodes[graph.reference].x as usize;
    let ry = graph.nodes[graph.reference].y as usize;
    let d = &fit.draws;
    let thin = geo.thin.max(1);
    let kept: Vec<usize> = (0..d.n_draws).step_by(thin).collect();
    let nn = d.nodes.len();
    let nh = d.hyper_names.len();
    let mut vel = Vec::with_capacity(d.n_chains * kept.len() * nn);
    let mut hyp = Vec::with_capacity(d.n_chains * kept.len() * nh);
    for c in 0..d.n_chains {
        for &k in &kept {
            let row = c * d.n_draws + k;
            vel.extend_from_slice(&d.velocities[row * nn..(row + 1) * nn]);
            hyp.extend_from_slice(&d.hypers[row * nh..(row + 1) * nh]);
        }
    }
    Draws {
        meta: geo.meta,
        n_chains: d.n_chains,
        n_draws: kept.len(),
        node_xy: d
            .nodes
            .iter()
            .map(|&k| (graph.nodes[k].x as usize, graph.nodes[k].y as usize))
            .collect(),
        vel_kms: vel,
        hyper_names: d.hyper_names.clone(),
        hyper_units: d.hyper_names.iter().map(|n| units(n)).collect(),
        hyper: hyp,
        sample_stats: d
            .sample_stats
            .iter()
            .map(|(name, v)| {
                let kept_v = (0..d.n_chains)
                    .flat_map(|c| kept.iter().map(move |&k| v[c * d.n_draws + k]))
                    .collect();
                (name.clone(), kept_v)
            })
            .collect(),
        thin,
        ref_xy: (rx, ry),
        ref_cz_kms: geo.ref_cz_kms,
        model: s.model.name.clone(),
        config_json: geo.config_json.clone(),
        extra_primary: Vec::new(),
    }
}

/// The posterior figures: mean and sd maps, rotation-curve slices with 68% and 95%
/// bands, the standardised edge-residual histogram, and rank plots of the worst-mixing
/// velocities.
fn write_fit_figures(
    graph: &Graph,
    fit: &FitResult,
    geo: &FitGeometry,
    out: &mut OutputSet,
) -> Result<()> {
    let (nx, ny) = (geo.nx, geo.ny);
    let ns = &fit.nodes;
    let model = &fit.summary.model.name;
    let r = &graph.nodes[graph.reference];
    let frame = fig::MapFrame::of_cube(geo.meta, nx, ny, (r.x as usize, r.y as usize));
    let figs = &geo.figures;
    let name = |stem: &str| figs.format.file(stem);
    let mean = graph.node_grid(&ns.mean, nx, ny);
    fig::velocity_map(
        &out.reserve(&name("posterior_mean"))?,
        &frame,
        &mean,
        &frame.title(&format!("posterior mean velocity ({model})")),
        "velocity relative to the reference (km/s)",
        None,
    )?;
    fig::sd_map(
        &out.reserve(&name("posterior_sd"))?,
        &frame,
        &graph.node_grid(&ns.sd, nx, ny),
        &frame.title(&format!("posterior sd of the velocity ({model})")),
        "posterior sd (km/s)",
        None,
    )?;
    let truth = figs.truth.filter(|t| t.len() == nx * ny);
    if let Some(truth) = truth {
        fig::truth_and_error_maps(
            &out.reserve(&name("truth_velocity_map"))?,
            &out.reserve(&name("posterior_error_map"))?,
            &frame,
            &mean,
            truth,
            &frame.title(&format!("error: posterior mean − true velocity ({model})")),
            "posterior mean − true (km/s)",
        )?;
    }

    // Rotation-curve slices through the reference.
    let positions: Vec<(usize, usize)> = graph
        .nodes
        .iter()
        .map(|n| (n.x as usize, n.y as usize))
        .collect();
    let slices = crate::technique::anchors::major_and_diagonal_slices(
        &positions,
        graph.reference,
        geo.pa_deg.unwrap_or(0.0),
        nx,
        ny,
    );
    let z = geo.ref_cz_kms.map(|cz| cz / crate::consts::C_KMS);
    let (arcsec, x_label, kpc) = crate::output::local::radius_axes(&frame, z);
    let panels: Vec<fig::Panel> = slices
        .into_iter()
        .map(|(title, nodes)| {
            let keep: Vec<&(f64, usize)> = nodes.iter().filter(|(_, k)| ns.fitted[*k]).collect();
            let col = |v: &[f64]| keep.iter().map(|(_, k)| v[*k]).collect::<Vec<f64>>();
            let x: Vec<f64> = keep.iter().map(|(r, _)| r * arcsec).collect();
            let mut series = vec![fig::Series::line(
                format!("posterior mean ({model})"),
                x.clone(),
                col(&ns.mean),
            )
            .with_bands(
                (col(&ns.q160), col(&ns.q840)),
                Some((col(&ns.q025), col(&ns.q975))),
            )
            .line_points()
            .colour(0)];
            if let Some(truth) = truth {
                let tv = keep
                    .iter()
                    .map(|(_, k)| {
                        let n = &graph.nodes[*k];
                        truth
                            .get(n.y as usize * nx + n.x as usize)
                            .copied()
                            .unwrap_or(f64::NAN)
                    })
                    .collect();
                series.push(fig::Series::line("truth", x, tv).dashed().colour(3));
            }
            fig::Panel { title, series }
        })
        .collect();
    fig::curves_with_bands(
        &out.reserve(&name("posterior_rotation_curves"))?,
        &panels,
        &frame.title("rotation-curve slices, 68% and 95% credible bands"),
        &x_label,
        "velocity relative to the reference (km/s)",
        kpc.as_ref().map(|(k, l)| (*k, l.as_str())),
    )?;

    let z: Vec<f64> = fit.summary.ppc.residuals.iter().map(|r| r.1).collect();
    fig::histogram(
        &out.reserve(&name("edge_residuals"))?,
        &z,
        50,
        None,
        &frame.title("standardised edge residuals"),
        "z = (dv − (v_b − v_a)) / σ_edge",
        true,
    )?;

    // Rank plots of the (up to) six velocities with the largest R-hat.
    let d = &fit.draws;
    let nn = d.nodes.len();
    let mut order: Vec<usize> = (0..nn)
        .filter(|&j| ns.rhat[d.nodes[j]].is_finite())
        .collect();
    order.sort_by(|&a, &b| ns.rhat[d.nodes[b]].total_cmp(&ns.rhat[d.nodes[a]]));
    let params: Vec<(String, Vec<Vec<f64>>)> = order
        .iter()
        .take(6)
        .map(|&j| {
            let k = d.nodes[j];
            let chains = (0..d.n_chains)
                .map(|c| {
                    (0..d.n_draws)
                        .map(|t| d.velocities[(c * d.n_draws + t) * nn + j])
                        .collect()
                })
                .collect();
            (
                format!(
                    "v({}, {}) R-hat {:.3}",
                    graph.nodes[k].x, graph.nodes[k].y, ns.rhat[k]
                ),
                chains,
            )
        })
        .collect();
    let rank_path = out.reserve(&name("rank_plot"))?;
    if params.is_empty() || d.n_chains < 2 {
        // Laplace draws or a single chain: no between-chain ranks; say so in the figure.
        fig::histogram(
            &rank_path,
            &[],
            1,
            Some((0.0, 1.0)),
            "rank plot: needs NUTS with at least two chains",
            "rank",
            false,
        )
    } else {
        fig::rank_plot(
            &rank_path,
            &params,
            20,
            "rank plots of the worst-mixing velocities",
        )
    }
}
