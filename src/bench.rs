//! Stage timings of velmap (`velmap bench`), and the synthetic inputs they run on.
//!
//! [`run_bench`] simulates the paper-2d mock (deterministic seed) into a temporary directory
//! and times every stage, each the median of repeated runs, in seconds of wall time:
//!
//! | key | what is timed |
//! |---|---|
//! | `read_cube_s` | `cube::read` of the mock's MaNGA-layout LOGCUBE (uncompressed FITS) |
//! | `smooth_iterative_s`, `smooth_spline_s` | `xcorr::prepare` of one spectrum (mask, weights, continuum, smoothing), mean over [`SPECTRA_PER_SAMPLE`] spectra |
//! | `pair_s` | `xcorr::estimate_pair` of one prepared pair (reference → spaxel), mean over [`SPECTRA_PER_SAMPLE`] pairs |
//! | `map_anchors_iterative_s`, `map_anchors_spline_s` | read + `technique::run_map` (anchors) + `output::local::write_local_outputs` (maps, pairs, summary, figures) |
//! | `graph_s` | `technique::graph::build_graph` with the default edge sets, from the iterative map |
//! | `warmstart_s` | model set-up, `global::initial_map` and `global::warmstart::warm_start` (default model) |
//! | `laplace_s` | `global::laplace::laplace` from the warm start (default model) |
//! | `nuts_1000_s` | `global::nuts::sample`, default model and sampler settings, 4 chains × (default tuning, 500, + 1000 kept draws), all chains in parallel |
//! | `min_ess_bulk` | the smallest bulk ESS over all velocities of that run |
//! | `nuts_gaussian_ess_per_s` | the `gaussian` model, same graph and sampler settings: smallest bulk ESS over velocities / sampler wall time (tuning included) |
//! | `nuts_gaussian_draws_s` | of that run, the wall time of the kept draws only (tuning excluded, slowest chain) |
//!
//! `cores` is the number of hardware threads, `threads` rayon's pool size.
//!
//! [`all_pairs`] (`velmap bench --all-pairs`) times the graph of every pair within each
//! patch (`EdgeSetConfig::within_patch` on top of the default sets) from the iterative map,
//! with its CPU time and the process's peak resident memory.

use crate::cube::{Cube, Spectrum};
use crate::global::{self, model::ModelSpec, FitConfig, Method};
use crate::mock::{load_mock, simulate};
use crate::output::local::write_local_outputs;
use crate::progress::NoProgress;
use crate::smooth::{SmoothConfig, SmoothingKind};
use crate::spectrum::lines::{LineMask, LineMaskConfig};
use crate::technique::{run_map, LocalMap, MapConfig, Technique};
use crate::xcorr::{estimate_pair, prepare, PairConfig};
use crate::{Error, OutputSet, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Spectra (or pairs) timed per sample of the per-spectrum stages; the sample is their mean.
pub const SPECTRA_PER_SAMPLE: usize = 16;

/// What `velmap bench` runs.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchConfig {
    /// Repeats of each local stage (read, smooth, pair, map); the median is reported. Default 3.
    pub repeat: usize,
    /// Repeats of each global stage (graph, warm start, Laplace, NUTS), which are far
    /// slower; the median is reported. Default 1.
    pub global_repeat: usize,
    /// Mock to simulate (a built-in name or a TOML path). Default `paper-2d`.
    pub mock: String,
    /// Seed of the mock's noise. Default 1.
    pub seed: u64,
    /// Skip the global stages (graph, warm start, Laplace, NUTS). Default false.
    pub local_only: bool,
}

impl Default for BenchConfig {
    fn default() -> Self {
        BenchConfig {
            repeat: 3,
            global_repeat: 1,
            mock: "paper-2d".into(),
            seed: 1,
            local_only: false,
        }
    }
}

/// Median stage timings, seconds (None: not run).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BenchReport {
    /// Hardware threads of the machine.
    pub cores: usize,
    /// Threads of rayon's pool.
    pub threads: usize,
    /// Repeats of the local and of the global stages.
    pub repeat: usize,
    pub global_repeat: usize,
    /// The mock and its seed.
    pub mock: String,
    pub seed: u64,
    /// Spaxels selected by the map, and pixels per spectrum.
    pub n_selected: usize,
    pub n_pixels: usize,
    pub read_cube_s: f64,
    pub smooth_iterative_s: f64,
    pub smooth_spline_s: f64,
    pub pair_s: f64,
    pub map_anchors_iterative_s: f64,
    pub map_anchors_spline_s: f64,
    pub graph_s: Option<f64>,
    /// Edges of the graph (all kinds).
    pub graph_edges: Option<usize>,
    pub warmstart_s: Option<f64>,
    pub laplace_s: Option<f64>,
    pub nuts_1000_s: Option<f64>,
    pub min_ess_bulk: Option<f64>,
    /// Divergences of the default-model run.
    pub nuts_divergences: Option<u64>,
    pub nuts_gaussian_s: Option<f64>,
    pub nuts_gaussian_min_ess_bulk: Option<f64>,
    pub nuts_gaussian_ess_per_s: Option<f64>,
    pub nuts_gaussian_draws_s: Option<f64>,
    /// Every sample of every stage, seconds, in run order.
    pub samples: Vec<(String, Vec<f64>)>,
}

/// The median of `v` (mean of the middle two for even lengths); NaN when empty.
pub fn median(v: &[f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// A directory under the system temporary directory, removed when dropped.
pub struct TempDir(PathBuf);

impl TempDir {
    /// A new, empty directory named after `tag`, the process id and a counter.
    pub fn new(tag: &str) -> Result<TempDir> {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static N: AtomicUsize = AtomicUsize::new(0);
        let p = std::env::temp_dir().join(format!(
            "velmap-{tag}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        if p.exists() {
            std::fs::remove_dir_all(&p).map_err(|e| Error::output(&p, e.to_string()))?;
        }
        std::fs::create_dir_all(&p).map_err(|e| Error::output(&p, e.to_string()))?;
        Ok(TempDir(p))
    }
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Simulate mock `name` with `seed` and write its cube as `dir/cube.fits` (MaNGA layout).
pub fn write_mock_cube(name: &str, seed: u64, dir: &Path) -> Result<PathBuf> {
    let cfg = load_mock(name)?;
    let mock = simulate(&cfg, seed, None)?;
    let path = dir.join("cube.fits");
    crate::cube::write_logcube(&mock.cube, &path)?;
    Ok(path)
}

/// The line mask `run_map` uses for `cube` with the default settings (header redshift).
pub fn default_mask(cube: &Cube) -> LineMask {
    match cube.meta.redshift {
        Some(z) => LineMask::with_config(z, &LineMaskConfig::default()),
        None => LineMask::none(),
    }
}

/// The anchors map of `cube_path`, read + map + write (into a fresh temporary directory).
pub fn map_end_to_end(cube_path: &Path, smooth: SmoothingKind) -> Result<(LocalMap, Cube, f64)> {
    let t = Instant::now();
    let cube = crate::cube::read(cube_path)?;
    let cfg = MapConfig {
        technique: Technique::Anchors,
        smooth: SmoothConfig {
            kind: smooth,
            ..SmoothConfig::default()
        },
        ..MapConfig::default()
    };
    let map = run_map(&cube, &cfg, &NoProgress)?;
    let dir = TempDir::new("bench-map")?;
    let mut out = OutputSet::new(dir.path().join("out"), true)?;
    write_local_outputs(
        &map,
        &cube.meta,
        &crate::output::figures::FigureOptions::default(),
        &mut out,
    )?;
    out.commit()?;
    Ok((map, cube, t.elapsed().as_secs_f64()))
}

/// Spectra of `map`'s spaxels spread over the S/N range: every k-th selected spaxel.
fn sample_spectra(cube: &Cube, map: &LocalMap, n: usize) -> Vec<Spectrum> {
    let step = (map.spaxels.len() / n).max(1);
    map.spaxels
        .iter()
        .step_by(step)
        .take(n)
        .map(|s| cube.spectrum(s.index))
        .collect()
}

/// Mean seconds per spectrum of `prepare` with `smooth` over `spectra`.
pub fn time_prepare(spectra: &[Spectrum], smooth: &SmoothConfig, mask: &LineMask) -> f64 {
    let t = Instant::now();
    for s in spectra {
        std::hint::black_box(prepare(std::hint::black_box(s), smooth, mask).ok());
    }
    t.elapsed().as_secs_f64() / spectra.len().max(1) as f64
}

/// Run the benchmark. `log` receives one line per finished stage.
pub fn run_bench(cfg: &BenchConfig, log: &dyn Fn(&str)) -> Result<BenchReport> {
    if cfg.repeat == 0 || cfg.global_repeat == 0 {
        return Err(Error::config(
            "--repeat and --global-repeat must be at least 1",
        ));
    }
    let dir = TempDir::new("bench")?;
    let cube_path = write_mock_cube(&cfg.mock, cfg.seed, dir.path())?;
    log(&format!(
        "simulated {} (seed {}) into {}",
        cfg.mock,
        cfg.seed,
        cube_path.display()
    ));
    let mut samples: Vec<(String, Vec<f64>)> = Vec::new();
    let mut record = |name: &str, v: Vec<f64>| -> f64 {
        let m = median(&v);
        log(&format!("{name}: median {m:.6} s of {:?}", v));
        samples.push((name.to_string(), v));
        m
    };

    let mut t = Vec::new();
    for _ in 0..cfg.repeat {
        let t0 = Instant::now();
        std::hint::black_box(crate::cube::read(&cube_path)?);
        t.push(t0.elapsed().as_secs_f64());
    }
    let read_cube_s = record("read_cube_s", t);

    // Full maps (they also give the spaxels to time single spectra and pairs on).
    let mut maps = Vec::new();
    let mut t = Vec::new();
    for _ in 0..cfg.repeat {
        let (m, c, s) = map_end_to_end(&cube_path, SmoothingKind::Iterative)?;
        t.push(s);
        maps = vec![(m, c)];
    }
    let map_anchors_iterative_s = record("map_anchors_iterative_s", t);
    let mut t = Vec::new();
    for _ in 0..cfg.repeat {
        t.push(map_end_to_end(&cube_path, SmoothingKind::Spline)?.2);
    }
    let map_anchors_spline_s = record("map_anchors_spline_s", t);
    let (map, cube) = maps.pop().expect("repeat >= 1");

    let mask = default_mask(&cube);
    let spectra = sample_spectra(&cube, &map, SPECTRA_PER_SAMPLE);
    let it = SmoothConfig::default();
    let sp = SmoothConfig {
        kind: SmoothingKind::Spline,
        ..SmoothConfig::default()
    };
    let smooth_iterative_s = record(
        "smooth_iterative_s",
        (0..cfg.repeat)
            .map(|_| time_prepare(&spectra, &it, &mask))
            .collect(),
    );
    let smooth_spline_s = record(
        "smooth_spline_s",
        (0..cfg.repeat)
            .map(|_| time_prepare(&spectra, &sp, &mask))
            .collect(),
    );

    let pc = PairConfig::default();
    let reference = prepare(&cube.spectrum(map.spaxels[map.reference].index), &it, &mask)?;
    let others: Vec<_> = spectra
        .iter()
        .filter_map(|s| prepare(s, &it, &mask).ok())
        .collect();
    let pair_s = record(
        "pair_s",
        (0..cfg.repeat)
            .map(|_| {
                let t0 = Instant::now();
                for b in &others {
                    std::hint::black_box(estimate_pair(&reference, b, &pc));
                }
                t0.elapsed().as_secs_f64() / others.len().max(1) as f64
            })
            .collect(),
    );

    let mut report = BenchReport {
        cores: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        threads: rayon::current_num_threads(),
        repeat: cfg.repeat,
        global_repeat: cfg.global_repeat,
        mock: cfg.mock.clone(),
        seed: cfg.seed,
        n_selected: map.spaxels.len(),
        n_pixels: cube.nwave(),
        read_cube_s,
        smooth_iterative_s,
        smooth_spline_s,
        pair_s,
        map_anchors_iterative_s,
        map_anchors_spline_s,
        graph_s: None,
        graph_edges: None,
        warmstart_s: None,
        laplace_s: None,
        nuts_1000_s: None,
        min_ess_bulk: None,
        nuts_divergences: None,
        nuts_gaussian_s: None,
        nuts_gaussian_min_ess_bulk: None,
        nuts_gaussian_ess_per_s: None,
        nuts_gaussian_draws_s: None,
        samples: Vec::new(),
    };
    if cfg.local_only {
        report.samples = samples;
        return Ok(report);
    }

    // Global stages.
    let sets = global::graph::EdgeSetConfig::default()
        .with_noise_correlation(&cube.meta.noise_correlation);
    let mut t = Vec::new();
    let mut graph = None;
    for _ in 0..cfg.global_repeat {
        let t0 = Instant::now();
        let g = crate::technique::graph::build_graph(&cube, &map, &sets, &NoProgress)?;
        t.push(t0.elapsed().as_secs_f64());
        graph = Some(g);
    }
    report.graph_s = Some(record("graph_s", t));
    let graph = graph.expect("global_repeat >= 1");
    report.graph_edges = Some(graph.edges.len());

    let robust = ModelSpec::builtin("robust")?;
    let (mut tw, mut tl) = (Vec::new(), Vec::new());
    for _ in 0..cfg.global_repeat {
        let t0 = Instant::now();
        let model = global::model::Model::new(&robust, &graph)?;
        let theta0 = model.initial_theta(&global::initial_map(&graph));
        let (theta, _) = global::warmstart::warm_start(&model, theta0, &Default::default())?;
        tw.push(t0.elapsed().as_secs_f64());
        let t1 = Instant::now();
        std::hint::black_box(global::laplace::laplace(
            &model,
            theta,
            &Default::default(),
        )?);
        tl.push(t1.elapsed().as_secs_f64());
    }
    report.warmstart_s = Some(record("warmstart_s", tw));
    report.laplace_s = Some(record("laplace_s", tl));

    let nuts_cfg = FitConfig {
        method: Method::Nuts,
        ..FitConfig::default()
    };
    let (mut tn, mut ess, mut div) = (Vec::new(), Vec::new(), 0);
    for _ in 0..cfg.global_repeat {
        let r = global::fit(&graph, &robust, None, &nuts_cfg, None)?;
        let s = r
            .summary
            .sampler
            .as_ref()
            .expect("NUTS method has a sampler summary");
        tn.push(s.time_s);
        ess.push(s.min_ess_bulk);
        div = s.divergences;
    }
    report.nuts_1000_s = Some(record("nuts_1000_s", tn));
    report.min_ess_bulk = Some(median(&ess));
    report.nuts_divergences = Some(div);

    let gauss = ModelSpec::builtin("gaussian")?;
    let (mut tg, mut td, mut eg, mut rate) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..cfg.global_repeat {
        let r = global::fit(&graph, &gauss, None, &nuts_cfg, None)?;
        let s = r
            .summary
            .sampler
            .as_ref()
            .expect("NUTS method has a sampler summary");
        tg.push(s.time_s);
        td.push(s.draws_time_s);
        eg.push(s.min_ess_bulk);
        rate.push(s.min_ess_bulk / s.time_s);
    }
    report.nuts_gaussian_s = Some(record("nuts_gaussian_s", tg));
    report.nuts_gaussian_min_ess_bulk = Some(median(&eg));
    report.nuts_gaussian_ess_per_s = Some(median(&rate));
    report.nuts_gaussian_draws_s = Some(median(&td));
    report.samples = samples;
    Ok(report)
}

/// One point of a scaling measurement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ScalePoint {
    /// Selected spaxels and pixels per spectrum.
    pub n_spaxels: usize,
    pub n_pixels: usize,
    /// Median wall time of `run_map` (anchors, iterative), seconds.
    pub map_s: f64,
}

/// Slope b of log t = a + b log n by least squares, with its standard error.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogLogFit {
    pub slope: f64,
    pub slope_se: f64,
}

/// Least-squares fit of log y against log x (at least three points for an error).
pub fn loglog_fit(x: &[f64], y: &[f64]) -> LogLogFit {
    let n = x.len() as f64;
    let lx: Vec<f64> = x.iter().map(|v| v.ln()).collect();
    let ly: Vec<f64> = y.iter().map(|v| v.ln()).collect();
    let mx = lx.iter().sum::<f64>() / n;
    let my = ly.iter().sum::<f64>() / n;
    let sxx: f64 = lx.iter().map(|v| (v - mx).powi(2)).sum();
    let sxy: f64 = lx.iter().zip(&ly).map(|(a, b)| (a - mx) * (b - my)).sum();
    let slope = sxy / sxx;
    let res: f64 = lx
        .iter()
        .zip(&ly)
        .map(|(a, b)| (b - my - slope * (a - mx)).powi(2))
        .sum();
    let slope_se = if n > 2.0 {
        (res / (n - 2.0) / sxx).sqrt()
    } else {
        f64::NAN
    };
    LogLogFit { slope, slope_se }
}

/// Scaling of the anchors map (iterative smoother) on paper-2d-like mocks: against the
/// number of spaxels (hexagon radii `radii`, full wavelength range) and against pixels per
/// spectrum (`npix` pixels from the start of the grid, hexagon radius `radii[0]`).
pub fn scaling(
    radii: &[f64],
    npix: &[usize],
    repeat: usize,
    seed: u64,
    log: &dyn Fn(&str),
) -> Result<(Vec<ScalePoint>, Vec<ScalePoint>)> {
    use crate::mock::config::Layout;
    let base = load_mock("paper-2d")?;
    let time_map = |cfg: &crate::mock::MockConfig| -> Result<ScalePoint> {
        let mock = simulate(cfg, seed, None)?;
        let mcfg = MapConfig::default();
        let mut t = Vec::new();
        let mut n = 0;
        for _ in 0..repeat.max(1) {
            let t0 = Instant::now();
            let m = run_map(&mock.cube, &mcfg, &NoProgress)?;
            t.push(t0.elapsed().as_secs_f64());
            n = m.spaxels.len();
        }
        let p = ScalePoint {
            n_spaxels: n,
            n_pixels: mock.cube.nwave(),
            map_s: median(&t),
        };
        log(&format!(
            "{} spaxels, {} pixels: {:.3} s",
            p.n_spaxels, p.n_pixels, p.map_s
        ));
        Ok(p)
    };
    let with_radius = |r: f64| {
        let mut c = base.clone();
        if let Layout::Hexagon {
            hex_radius_spaxels, ..
        } = &mut c.layout
        {
            *hex_radius_spaxels = r;
        }
        c
    };
    let mut by_spaxels = Vec::new();
    for &r in radii {
        by_spaxels.push(time_map(&with_radius(r))?);
    }
    // Pixels per spectrum: the first `np` pixels of one full-range simulation (re-simulating
    // on a shorter grid would change the noise calibration).
    let full = simulate(&with_radius(radii[0]), seed, None)?;
    let mut by_pixels = Vec::new();
    for &np in npix {
        let c = &full.cube;
        let (nw, np) = (c.nwave(), np.min(c.nwave()));
        let cut = |v: &[f32]| -> Vec<f32> {
            v.chunks(nw).flat_map(|s| s[..np].iter().copied()).collect()
        };
        let cube = Cube {
            kind: c.kind,
            nx: c.nx,
            ny: c.ny,
            wave_aa: c.wave_aa[..np].to_vec(),
            medium: c.medium,
            flux: cut(&c.flux),
            ivar: cut(&c.ivar),
            good: c
                .good
                .chunks(nw)
                .flat_map(|s| s[..np].iter().copied())
                .collect(),
            specres: c.specres.as_ref().map(|r| r[..np].to_vec()),
            meta: c.meta.clone(),
        };
        let mcfg = MapConfig::default();
        let mut t = Vec::new();
        let mut n = 0;
        for _ in 0..repeat.max(1) {
            let t0 = Instant::now();
            let m = run_map(&cube, &mcfg, &NoProgress)?;
            t.push(t0.elapsed().as_secs_f64());
            n = m.spaxels.len();
        }
        let p = ScalePoint {
            n_spaxels: n,
            n_pixels: np,
            map_s: median(&t),
        };
        log(&format!(
            "{} spaxels, {} pixels: {:.3} s",
            p.n_spaxels, p.n_pixels, p.map_s
        ));
        by_pixels.push(p);
    }
    Ok((by_spaxels, by_pixels))
}

/// Size and content of a synthetic MUSE-like cube ([`write_muse_like`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MuseLikeConfig {
    /// Spaxels along x and y. MUSE WFM: 300 × 300 (the default).
    pub nx: usize,
    pub ny: usize,
    /// Wavelength pixels; first wavelength and step, Å (air). MUSE: 3681 from 4750 Å by 1.25 Å.
    pub nwave: usize,
    pub start_aa: f64,
    pub step_aa: f64,
    /// Galaxy redshift (dimensionless). Default 0.005.
    pub redshift: f64,
    /// Rotation amplitude (km/s) and turnover radius (spaxels) of `v = vc tanh(r/rt) cos φ`,
    /// disc position angle of the major axis along +x. Defaults 150 km/s, 30 spaxels.
    pub vc_kms: f64,
    pub rt_spaxels: f64,
    /// Per-pixel S/N at the centre and its exponential scale length, spaxels; floor 2.
    /// Defaults 40 and 150.
    pub snr0: f64,
    pub snr_scale_spaxels: f64,
}

impl Default for MuseLikeConfig {
    fn default() -> Self {
        MuseLikeConfig {
            nx: 300,
            ny: 300,
            nwave: 3681,
            start_aa: 4750.0,
            step_aa: 1.25,
            redshift: 0.005,
            vc_kms: 150.0,
            rt_spaxels: 30.0,
            snr0: 40.0,
            snr_scale_spaxels: 150.0,
        }
    }
}

struct FitsCards(Vec<u8>);

impl FitsCards {
    fn new() -> Self {
        FitsCards(Vec::new())
    }
    fn raw(&mut self, s: &str) {
        let mut c = format!("{s:<80}");
        c.truncate(80);
        self.0.extend_from_slice(c.as_bytes());
    }
    fn val(&mut self, key: &str, v: &str) {
        self.raw(&format!("{key:<8}= {v:>20}"));
    }
    fn str(&mut self, key: &str, v: &str) {
        self.raw(&format!("{key:<8}= '{v:<8}'"));
    }
    fn finish(mut self) -> Vec<u8> {
        self.raw("END");
        while self.0.len() % 2880 != 0 {
            self.0.push(b' ');
        }
        self.0
    }
}

/// Write a synthetic MUSE-like cube (primary HDU, then `DATA` and `STAT` float32 and `DQ`
/// int16 image extensions, NAXIS1 = x, NAXIS2 = y, NAXIS3 = wavelength, linear air
/// wavelengths `CRVAL3 + CD3_3 (p − 1)`) to `path`, plane by plane, holding one plane per
/// extension at a time. Spectra: the bundled old-population MaStar template, Doppler shifted
/// by the rotation field of `cfg`, scaled by an exponential light profile, with Gaussian
/// noise from a generator seeded by `seed` and the plane index (deterministic).
pub fn write_muse_like(cfg: &MuseLikeConfig, seed: u64, path: &Path) -> Result<()> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    use std::io::Write;
    let err = |e: std::io::Error| Error::output(path, e.to_string());
    let tpl = crate::templates::Template::bundled(crate::technique::map::REDSHIFT_TEMPLATE)?;
    let (nx, ny, nw) = (cfg.nx, cfg.ny, cfg.nwave);
    let nsp = nx * ny;
    let (cx, cy) = ((nx as f64 - 1.0) / 2.0, (ny as f64 - 1.0) / 2.0);
    // Per spaxel: Doppler factor, light level, noise sd.
    let mut dop = vec![0.0; nsp];
    let mut level = vec![0.0; nsp];
    let mut sd = vec![0.0; nsp];
    // The template's mean over the range sets the noise scale.
    let lam: Vec<f64> = (0..nw)
        .map(|k| cfg.start_aa + cfg.step_aa * k as f64)
        .collect();
    let rest: Vec<f64> = lam.iter().map(|l| l / (1.0 + cfg.redshift)).collect();
    let (mut t, mut g) = (vec![0.0; nw], vec![false; nw]);
    tpl.eval_rest(&rest, &mut t, &mut g);
    let tmean = t.iter().zip(&g).filter(|p| *p.1).map(|p| *p.0).sum::<f64>()
        / g.iter().filter(|b| **b).count().max(1) as f64;
    for y in 0..ny {
        for x in 0..nx {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            let r = dx.hypot(dy);
            let cosphi = if r > 0.0 { dx / r } else { 0.0 };
            let v = cfg.vc_kms * (r / cfg.rt_spaxels).tanh() * cosphi;
            let i = y * nx + x;
            dop[i] = (1.0 + cfg.redshift) * (1.0 + v / crate::consts::C_KMS);
            level[i] = (-r / 50.0).exp() / tmean;
            let snr = (cfg.snr0 * (-r / cfg.snr_scale_spaxels).exp()).max(2.0);
            sd[i] = level[i] * tmean / snr;
        }
    }
    let f = std::fs::File::create(path).map_err(err)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 22, f);
    let mut p = FitsCards::new();
    p.val("SIMPLE", "T");
    p.val("BITPIX", "8");
    p.val("NAXIS", "0");
    p.val("EXTEND", "T");
    p.str("OBJECT", "velmap MUSE-like synthetic");
    w.write_all(&p.finish()).map_err(err)?;
    let header = |name: &str, bitpix: i32| {
        let mut h = FitsCards::new();
        h.str("XTENSION", "IMAGE");
        h.val("BITPIX", &bitpix.to_string());
        h.val("NAXIS", "3");
        h.val("NAXIS1", &nx.to_string());
        h.val("NAXIS2", &ny.to_string());
        h.val("NAXIS3", &nw.to_string());
        h.val("PCOUNT", "0");
        h.val("GCOUNT", "1");
        h.str("EXTNAME", name);
        if name != "DQ" {
            h.str(
                "BUNIT",
                if name == "DATA" {
                    "10**(-20)*erg/s/cm**2/Angstrom"
                } else {
                    "(10**(-20)*erg/s/cm**2/Angstrom)**2"
                },
            );
        }
        h.str("CTYPE1", "RA---TAN");
        h.str("CTYPE2", "DEC--TAN");
        h.val("CD1_1", "-5.55555555555556E-05");
        h.val("CD2_2", "5.55555555555556E-05");
        h.str("CTYPE3", "AWAV");
        h.str("CUNIT3", "Angstrom");
        h.val("CRVAL3", &format!("{:.6}", cfg.start_aa));
        h.val("CRPIX3", "1.0");
        h.val("CD3_3", &format!("{:.6}", cfg.step_aa));
        h.finish()
    };
    let pad = |w: &mut std::io::BufWriter<std::fs::File>, bytes: usize| -> std::io::Result<()> {
        let r = bytes % 2880;
        if r != 0 {
            w.write_all(&vec![0u8; 2880 - r])?;
        }
        Ok(())
    };
    // DATA, then STAT (the same noise model, so it needs no second pass), then DQ.
    w.write_all(&header("DATA", -32)).map_err(err)?;
    let mut buf = vec![0u8; nsp * 4];
    let (mut one, mut ok) = ([0.0f64], [false]);
    for k in 0..nw {
        let mut rng =
            rand::rngs::StdRng::seed_from_u64(crate::global::nuts::mix_seed(seed, k as u64));
        for i in 0..nsp {
            tpl.eval_rest(&[lam[k] / dop[i]], &mut one, &mut ok);
            let noise: f64 = StandardNormal.sample(&mut rng);
            let v = (level[i] * one[0] + sd[i] * noise) as f32;
            buf[4 * i..4 * i + 4].copy_from_slice(&v.to_be_bytes());
        }
        w.write_all(&buf).map_err(err)?;
    }
    pad(&mut w, nsp * nw * 4).map_err(err)?;
    w.write_all(&header("STAT", -32)).map_err(err)?;
    for i in 0..nsp {
        buf[4 * i..4 * i + 4].copy_from_slice(&((sd[i] * sd[i]) as f32).to_be_bytes());
    }
    for _ in 0..nw {
        w.write_all(&buf).map_err(err)?;
    }
    pad(&mut w, nsp * nw * 4).map_err(err)?;
    w.write_all(&header("DQ", 16)).map_err(err)?;
    let zeros = vec![0u8; nsp * 2];
    for _ in 0..nw {
        w.write_all(&zeros).map_err(err)?;
    }
    pad(&mut w, nsp * nw * 2).map_err(err)?;
    w.flush().map_err(err)?;
    Ok(())
}

/// The all-pairs-within-patch graph (`velmap bench --all-pairs`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AllPairsReport {
    /// Hardware threads and rayon's pool size.
    pub cores: usize,
    pub threads: usize,
    /// The mock and its seed.
    pub mock: String,
    pub seed: u64,
    /// Selected spaxels of the map.
    pub n_selected: usize,
    /// Wall time of the anchors map (iterative; `run_map` only), seconds.
    pub map_s: f64,
    /// Edges of the graph: the default sets plus every other pair within each patch.
    pub all_pairs_edges: usize,
    /// Edges with a fit estimate.
    pub all_pairs_fit_edges: usize,
    /// Wall time of `technique::graph::build_graph` with `within_patch`, seconds.
    pub all_pairs_s: f64,
    /// CPU time (user + system, all threads) of the process during it, seconds; NaN where
    /// `/proc/self/stat` is not available.
    pub all_pairs_cpu_s: f64,
    /// Peak resident memory of the whole process (`VmHWM` of `/proc/self/status`) after it,
    /// GB (10⁹ bytes); NaN where not available.
    pub peak_rss_gb: f64,
}

/// CPU time (user + system) of this process so far, seconds, from `/proc/self/stat`
/// (fields 14 and 15, in clock ticks of 1/100 s, Linux's `USER_HZ`); NaN elsewhere.
fn process_cpu_s() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return f64::NAN;
    };
    // Fields after the parenthesised command name (which may hold spaces).
    let Some(rest) = s.rfind(')').map(|i| &s[i + 1..]) else {
        return f64::NAN;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    // `rest` starts at field 3 (state): utime is field 14, stime 15.
    match (
        f.get(11).and_then(|v| v.parse::<f64>().ok()),
        f.get(12).and_then(|v| v.parse::<f64>().ok()),
    ) {
        (Some(u), Some(st)) => (u + st) / 100.0,
        _ => f64::NAN,
    }
}

/// Peak resident memory of this process, GB, from `VmHWM` in `/proc/self/status`; NaN elsewhere.
pub fn peak_rss_gb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map_or(f64::NAN, |kb| kb * 1024.0 / 1e9)
}

/// Progress of a long stage as lines through `log`: every 5 % of it, with the rate.
struct LogProgress<'a> {
    log: &'a (dyn Fn(&str) + Sync),
    state: std::sync::Mutex<(String, u64, u64, Instant)>,
}

impl crate::progress::Progress for LogProgress<'_> {
    fn stage(&self, name: &str, total: u64) {
        *self.state.lock().expect("not poisoned") = (name.to_string(), total, 0, Instant::now());
    }
    fn inc(&self, n: u64) {
        let mut st = self.state.lock().expect("not poisoned");
        let step = (st.1 / 20).max(1);
        let before = st.2 / step;
        st.2 += n;
        if st.2 / step > before {
            let t = st.3.elapsed().as_secs_f64();
            (self.log)(&format!(
                "{}: {}/{} in {:.1} s ({:.0} per s)",
                st.0,
                st.2,
                st.1,
                t,
                st.2 as f64 / t.max(1e-9)
            ));
        }
    }
}

/// Simulate `mock` (seed `seed`), map it (anchors, iterative) and time the graph of every
/// pair within each patch ([`AllPairsReport`]); progress through `log`.
pub fn all_pairs(mock: &str, seed: u64, log: &(dyn Fn(&str) + Sync)) -> Result<AllPairsReport> {
    let cfg = load_mock(mock)?;
    let m = simulate(&cfg, seed, None)?;
    let t0 = Instant::now();
    let map = run_map(&m.cube, &MapConfig::default(), &NoProgress)?;
    let map_s = t0.elapsed().as_secs_f64();
    log(&format!(
        "map: {} spaxels in {map_s:.2} s",
        map.spaxels.len()
    ));
    let sets = global::graph::EdgeSetConfig {
        within_patch: true,
        ..global::graph::EdgeSetConfig::default()
    }
    .with_noise_correlation(&m.cube.meta.noise_correlation);
    let progress = LogProgress {
        log,
        state: std::sync::Mutex::new((String::new(), 0, 0, Instant::now())),
    };
    let (c0, t1) = (process_cpu_s(), Instant::now());
    let g = crate::technique::graph::build_graph(&m.cube, &map, &sets, &progress)?;
    let all_pairs_s = t1.elapsed().as_secs_f64();
    let all_pairs_cpu_s = process_cpu_s() - c0;
    Ok(AllPairsReport {
        cores: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        threads: rayon::current_num_threads(),
        mock: mock.to_string(),
        seed,
        n_selected: map.spaxels.len(),
        map_s,
        all_pairs_edges: g.edges.len(),
        all_pairs_fit_edges: g.edges.iter().filter(|e| e.dv_kms.is_finite()).count(),
        all_pairs_s,
        all_pairs_cpu_s,
        peak_rss_gb: peak_rss_gb(),
    })
}
