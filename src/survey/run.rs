//! `velmap survey run`: every galaxy of a shard, one after the other, each into `OUT/ID/`
//! (see [`super::record`] for the layout), skipping those already done or failed.

use super::manifest::Galaxy;
use super::record::{
    galaxy_dir, write_record, FitFacts, GalaxyLock, GalaxyRecord, Outcome, RotationFacts, State,
};
use super::rotation::{half_light_radius, summarise, Velocities};
use super::shard::Shard;
use crate::cube::correlation::SpatialCorrelation;
use crate::global::graph::{EdgeSetConfig, GivenDistances};
use crate::global::model::choice::ModelChoice;
use crate::global::model::ModelSpec;
use crate::global::FitConfig;
use crate::output::figures::FigureOptions;
use crate::output::local::{local_figures, write_local_outputs, LOCAL_OUTPUTS};
use crate::output::posterior::{fit_outputs, write_fit_outputs, FitGeometry};
use crate::progress::NoProgress;
use crate::technique::MapConfig;
use crate::{Error, OutputSet, Result};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The map and fit output sets of a galaxy, relative to its directory.
pub const MAP_DIR: &str = "map";
pub const FIT_DIR: &str = "fit";

/// The global fit of a survey.
#[derive(Debug, Clone)]
pub struct FitSettings {
    /// The model, or `auto`; chosen and given each cube's correlation length by
    /// [`ModelChoice::for_cube`].
    pub model: ModelChoice,
    pub fit: FitConfig,
    /// The edge sets; their distances are each cube's ([`EdgeSetConfig::for_cube`]) but
    /// those in `distances`.
    pub edges: EdgeSetConfig,
    /// Edge distances for every cube, spaxels (`--neighbour-min-distance`,
    /// `--bright-min-distance`); `None` (the default) = from each cube's noise correlation,
    /// as `velmap fit`.
    pub distances: GivenDistances,
    /// Keep every `thin`-th draw in `draws.fits` (1 = all).
    pub thin: usize,
}

impl FitSettings {
    /// The model and edge sets of a cube whose noise correlation is `c`.
    pub fn for_cube(&self, c: &SpatialCorrelation) -> Result<(ModelSpec, EdgeSetConfig)> {
        Ok((
            self.model.for_cube(c)?,
            self.edges.for_cube(c, self.distances),
        ))
    }
}

/// How every galaxy of a survey is run.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The local method; a galaxy's manifest `z`, `pa`, `ref_x`/`ref_y` replace its
    /// `redshift`, `anchors.pa_deg` and `reference`, and the anchor distances are each
    /// cube's ([`crate::technique::AnchorConfig::with_noise_correlation`]) unless
    /// `min_pair_distance` is given. The technique must be `anchors` when there is a fit
    /// (the global graph is built on the anchors).
    pub map: MapConfig,
    /// `anchors.min_pair_distance` for every cube, spaxels (`--min-pair-distance`); `None`
    /// (the default) = from each cube's noise correlation, as `velmap map`.
    pub min_pair_distance: Option<f64>,
    /// The global fit, or `None` for maps only.
    pub fit: Option<FitSettings>,
    /// Run failed galaxies again (default: a failure is final until asked).
    pub retry_failed: bool,
    /// Format of every galaxy's figures.
    pub figure_format: crate::output::plot::FigureFormat,
}

/// What happened to one galaxy in this run.
#[derive(Debug, Clone, PartialEq)]
pub enum Ran {
    /// Run now, with its record (done or failed).
    Ran(Box<GalaxyRecord>),
    /// Left alone: `done`, `failed` or `running` (another task holds it).
    Skipped(&'static str),
}

/// Counts of a run.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RunCounts {
    pub done: usize,
    pub failed: usize,
    pub skipped_done: usize,
    pub skipped_failed: usize,
    pub skipped_running: usize,
}

/// The map configuration of galaxy `g`, whose cube's noise correlation is `noise`.
fn galaxy_map_config(cfg: &RunConfig, g: &Galaxy, noise: &SpatialCorrelation) -> MapConfig {
    let mut c = cfg.map.clone();
    c.anchors = c.anchors.with_noise_correlation(noise);
    if let Some(d) = cfg.min_pair_distance {
        c.anchors.min_pair_distance = d;
    }
    if g.z.is_some() {
        c.redshift = g.z;
    }
    if g.pa_deg.is_some() {
        c.anchors.pa_deg = g.pa_deg;
    }
    if g.reference.is_some() {
        c.reference = g.reference;
    }
    c
}

fn relative(files: Vec<PathBuf>, dir: &Path) -> Vec<String> {
    files
        .iter()
        .map(|f| f.strip_prefix(dir).unwrap_or(f).display().to_string())
        .collect()
}

/// Map (and fit) one galaxy into `dir`, filling `rec` as it goes; `rec.stage` names the
/// stage an error comes from.
fn process(g: &Galaxy, cfg: &RunConfig, dir: &Path, rec: &mut GalaxyRecord) -> Result<()> {
    let t0 = Instant::now();
    rec.stage = "read".into();
    let cube = crate::cube::read(&g.path)?;
    rec.times.read_s = t0.elapsed().as_secs_f64();
    rec.object = cube.meta.object.clone();
    rec.ra_deg = cube.meta.ra_deg;
    rec.dec_deg = cube.meta.dec_deg;
    rec.nx = Some(cube.nx);
    rec.ny = Some(cube.ny);

    rec.stage = "map".into();
    let t1 = Instant::now();
    let map_cfg = galaxy_map_config(cfg, g, &cube.meta.noise_correlation);
    let map = crate::technique::run_map(&cube, &map_cfg, &NoProgress)?;
    rec.z = map.redshift;
    rec.z_source = serde_json::to_value(map.redshift_source)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string));
    let r = &map.spaxels[map.reference];
    rec.ref_x = Some(r.x);
    rec.ref_y = Some(r.y);
    let pa = map.pa_deg.or(map.moments.map(|m| m.pa_deg));
    rec.pa_deg = pa;
    rec.n_selected = Some(map.spaxels.len());
    rec.n_fit_local = Some(map.n_fit());
    let map_dir = dir.join(MAP_DIR);
    let mut out = OutputSet::new(&map_dir, false)?;
    out.check_free(LOCAL_OUTPUTS)?;
    let figures = FigureOptions::new(cfg.figure_format);
    let names = local_figures(&figures);
    out.check_free(&names.iter().map(String::as_str).collect::<Vec<_>>())?;
    write_local_outputs(&map, &cube.meta, &figures, &mut out)?;
    let mut files = relative(out.commit()?, dir);
    rec.times.map_s = t1.elapsed().as_secs_f64();

    let centre = (r.x as f64, r.y as f64);
    let re = match g.re_spaxels {
        Some(re) => Some((re, "manifest")),
        None => {
            let white: Vec<(f64, f64, f64)> = map
                .spaxels
                .iter()
                .map(|s| {
                    let f = crate::technique::map::mean_good_flux(&cube, s.index);
                    (s.x as f64, s.y as f64, f)
                })
                .collect();
            let q = map.moments.map_or(1.0, |m| m.axis_ratio);
            pa.and_then(|pa| half_light_radius(&white, centre, pa, q))
                .map(|re| (re, "half-light"))
        }
    };

    let rotation_from_map = || {
        let fit: Vec<_> = map.spaxels.iter().filter(|s| s.fit).collect();
        let pos: Vec<(f64, f64)> = fit.iter().map(|s| (s.x as f64, s.y as f64)).collect();
        let mean: Vec<f64> = fit.iter().map(|s| s.v_kms).collect();
        let sd: Vec<f64> = fit.iter().map(|s| s.sigma_kms).collect();
        rotation(
            &pos,
            centre,
            pa,
            re,
            Velocities::Gaussian {
                mean: &mean,
                sd: &sd,
            },
            "map",
        )
    };

    if let Some(fs) = &cfg.fit {
        rec.stage = "fit".into();
        let t2 = Instant::now();
        let (model, edges) = fs.for_cube(&cube.meta.noise_correlation)?;
        let graph = crate::technique::graph::build_graph(&cube, &map, &edges, &NoProgress)?;
        let fit = crate::global::fit(&graph, &model, None, &fs.fit, None)?;
        let s = &fit.summary;
        let sm = s.sampler.as_ref();
        let scale = s.hypers.iter().find(|h| h.name == "scale");
        rec.fit = Some(FitFacts {
            model: s.model.name.clone(),
            method: if sm.is_some() { "nuts" } else { "laplace" }.into(),
            n_fit: s.n_fitted,
            n_edges: s.graph.n_usable_edges,
            max_rhat: sm.map_or(f64::NAN, |m| m.max_rhat),
            min_ess_bulk: sm.map_or(f64::NAN, |m| m.min_ess_bulk),
            min_ess_tail: sm.map_or(f64::NAN, |m| m.min_ess_tail),
            divergences: sm.map_or(0, |m| m.divergences),
            outlier_edges: s.ppc.outliers.len(),
            scale_mean: scale.map_or(f64::NAN, |h| h.mean),
            scale_sd: scale.map_or(f64::NAN, |h| h.sd),
            warnings: s.warnings.clone(),
        });
        let config_json = serde_json::json!({
            "model": model,
            "fit": fs.fit,
            "edges": edges,
            "noise_correlation": cube.meta.noise_correlation,
        })
        .to_string();
        let geo = FitGeometry {
            meta: &cube.meta,
            nx: cube.nx,
            ny: cube.ny,
            pa_deg: map.pa_deg,
            ref_cz_kms: map.redshift.map(|z| z * velmap::consts::C_KMS),
            config_json,
            thin: fs.thin,
            figures,
        };
        rec.stage = "write".into();
        let mut out = OutputSet::new(dir.join(FIT_DIR), false)?;
        let names = fit_outputs(&figures);
        out.check_free(&names.iter().map(String::as_str).collect::<Vec<_>>())?;
        write_fit_outputs(&graph, &fit, &geo, &mut out)?;
        files.extend(relative(out.commit()?, dir));
        rec.times.fit_s = t2.elapsed().as_secs_f64();
        let d = &fit.draws;
        let pos: Vec<(f64, f64)> = d
            .nodes
            .iter()
            .map(|&k| (graph.nodes[k].x, graph.nodes[k].y))
            .collect();
        let rn = &graph.nodes[graph.reference];
        rec.rotation = rotation(
            &pos,
            (rn.x, rn.y),
            pa,
            re,
            Velocities::Draws {
                values: &d.velocities,
                n: d.nodes.len(),
            },
            "fit",
        );
    } else {
        rec.rotation = rotation_from_map();
    }
    rec.files = files;
    rec.stage = "done".into();
    rec.times.total_s = t0.elapsed().as_secs_f64();
    Ok(())
}

fn rotation(
    pos: &[(f64, f64)],
    centre: (f64, f64),
    pa: Option<f64>,
    re: Option<(f64, &str)>,
    vel: Velocities,
    source: &str,
) -> Option<RotationFacts> {
    let (pa, (re, re_source)) = (pa?, re?);
    let (v1, e1, v2, e2, curve_r, curve_v) = summarise(pos, centre, pa, re, vel);
    Some(RotationFacts {
        re_spaxels: re,
        re_source: re_source.into(),
        v_1re_kms: v1,
        v_1re_err_kms: e1,
        v_2re_kms: v2,
        v_2re_err_kms: e2,
        source: source.into(),
        curve_r,
        curve_v,
    })
}

/// The message of a panic payload.
fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".into()
    }
}

/// Run one galaxy into `out/ID/` unless it is done, failed (and not retried) or held by
/// another task. A failure of the galaxy (bad cube, no redshift, sampler problem, even a
/// panic) is recorded in its `status.json` and returned as `Ran`; an `Err` means the
/// survey directory itself cannot be written.
pub fn run_galaxy(g: &Galaxy, cfg: &RunConfig, out: &Path) -> Result<Ran> {
    let dir = galaxy_dir(out, &g.id);
    let Some(lock) = GalaxyLock::try_take(&dir)? else {
        return Ok(Ran::Skipped("running"));
    };
    match lock.state() {
        State::Done(_) => return Ok(Ran::Skipped("done")),
        State::Failed(_) if !cfg.retry_failed => return Ok(Ran::Skipped("failed")),
        _ => {}
    }
    lock.clear()?;
    let t0 = Instant::now();
    let mut rec = GalaxyRecord::new(&g.id, &g.path);
    let res = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        process(g, cfg, &dir, &mut rec)
    }));
    let failure = match res {
        Ok(Ok(())) => None,
        Ok(Err(e)) => Some(e.to_string()),
        Err(p) => Some(format!(
            "internal error (a bug in velmap, please report it): {}",
            panic_message(p.as_ref())
        )),
    };
    match failure {
        None => rec.status = Outcome::Done,
        Some(reason) => {
            // Nothing of a failed galaxy but its record stays.
            lock.clear()?;
            rec.status = Outcome::Failed;
            rec.reason = Some(reason);
            rec.files.clear();
            rec.times.total_s = t0.elapsed().as_secs_f64();
        }
    }
    write_record(&dir, &rec)?;
    Ok(Ran::Ran(Box::new(rec)))
}

/// Run the galaxies of `shard`, reporting each one to `report` as it ends.
pub fn run(
    galaxies: &[Galaxy],
    shard: Shard,
    cfg: &RunConfig,
    out: &Path,
    mut report: impl FnMut(&Galaxy, &Ran),
) -> Result<RunCounts> {
    if cfg.fit.is_some() && cfg.map.technique != crate::technique::Technique::Anchors {
        return Err(Error::config(
            "the global fit needs the anchors technique: use --technique anchors or --no-fit",
        ));
    }
    let mut n = RunCounts::default();
    for (k, g) in galaxies.iter().enumerate() {
        if !shard.takes(k) {
            continue;
        }
        let ran = run_galaxy(g, cfg, out)?;
        match &ran {
            Ran::Ran(r) if r.status == Outcome::Done => n.done += 1,
            Ran::Ran(_) => n.failed += 1,
            Ran::Skipped("done") => n.skipped_done += 1,
            Ran::Skipped("failed") => n.skipped_failed += 1,
            Ran::Skipped(_) => n.skipped_running += 1,
        }
        report(g, &ran);
    }
    Ok(n)
}
