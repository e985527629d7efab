//! `velmap._velmap`: the Python binding, a thin layer over the velmap library.
//!
//! Options arrive as command-line words (the Python wrapper turns `delta=2.0` into
//! `--delta 2.0`) and are parsed by the CLI's own clap arguments, so names, defaults,
//! validation and documentation have one source. Long calls run on a worker thread with
//! the GIL released; the calling thread wakes every 100 ms to forward progress to the
//! Python callback and to check for Ctrl-C, which cancels the work through
//! [`velmap::progress::Progress::cancelled`].

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::Duration;

use clap::{Args, CommandFactory, FromArgMatches};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use rayon::prelude::*;

use velmap::cli::fit::FitArgs;
use velmap::cli::map::MapArgs;
use velmap::cli::pair::PairArgs;
use velmap::cube::{Cube, HeaderValue};
use velmap::global::graph::{EdgeSetConfig, Graph};
use velmap::global::model::choice::ModelChoice;
use velmap::global::{FitConfig, FitResult};
use velmap::output::posterior::{fit_draws, posterior_images, write_fit_outputs, FitGeometry};
use velmap::progress::Progress;
use velmap::technique::LocalMap;
use velmap::xcorr::{self, PairEstimate};
use velmap::{OutputSet, Spectrum};

// ---------------------------------------------------------------- errors

/// A library error as the matching Python exception: bad files and outputs are `OSError`,
/// bad options `ValueError`, data the method cannot use `RuntimeError`, a stop
/// `KeyboardInterrupt`. The message is the library's one sentence.
fn to_py(e: velmap::Error) -> PyErr {
    match e {
        velmap::Error::Input { .. } | velmap::Error::Output { .. } => {
            PyOSError::new_err(e.to_string())
        }
        velmap::Error::Config(_) => PyValueError::new_err(e.to_string()),
        velmap::Error::Data(_) => PyRuntimeError::new_err(e.to_string()),
        velmap::Error::Interrupted => PyKeyboardInterrupt::new_err("velmap: interrupted"),
    }
}

// ---------------------------------------------------------------- options

/// One subcommand's arguments, parsed on their own.
#[derive(clap::Parser)]
#[command(no_binary_name = true)]
struct Only<A: Args> {
    #[command(flatten)]
    args: A,
}

/// The words of a command line before the options: placeholders for what the Python call
/// passes as objects (the cube, the output directory).
fn positional(command: &str) -> Result<&'static [&'static str], PyErr> {
    match command {
        "map" => Ok(&["CUBE", "--out", "OUT"]),
        "fit" => Ok(&["INPUT", "--out", "OUT"]),
        "pair" => Ok(&["A", "B"]),
        c => Err(PyValueError::new_err(format!("no options for '{c}'"))),
    }
}

/// The Python call that owns each option group's placeholders: these are not options.
const NOT_OPTIONS: &[&str] = &["cube", "out", "force", "input", "a", "b", "json"];

fn parse<A: Args + FromArgMatches>(command: &str, argv: Vec<String>) -> PyResult<A> {
    let mut words: Vec<String> = positional(command)?.iter().map(|s| s.to_string()).collect();
    words.extend(argv);
    let m = <Only<A> as CommandFactory>::command()
        .try_get_matches_from(words)
        .map_err(|e| {
            // clap's first line is the sentence ("error: unexpected argument '--x' found").
            let text = e.to_string();
            let first = text.lines().next().unwrap_or("bad option").trim();
            PyValueError::new_err(format!(
                "velmap.{command}: {}",
                first.trim_start_matches("error: ")
            ))
        })?;
    Only::<A>::from_arg_matches(&m)
        .map(|o| o.args)
        .map_err(|e| PyValueError::new_err(format!("velmap.{command}: {e}")))
}

/// The options of `command` (`map`, `fit`, `pair`) as the CLI documents them: a list of
/// `(name, help, default, is_flag)`, `name` in Python spelling (`search_kms`), `default` the
/// CLI's default as text (from the library's `Default` impls) or None.
#[pyfunction]
fn options(command: &str) -> PyResult<Vec<(String, String, Option<String>, bool)>> {
    let cmd = match command {
        "map" => <Only<MapArgs> as CommandFactory>::command(),
        "fit" => <Only<FitArgs> as CommandFactory>::command(),
        "pair" => <Only<PairArgs> as CommandFactory>::command(),
        c => return Err(PyValueError::new_err(format!("no options for '{c}'"))),
    };
    let mut out = Vec::new();
    for a in cmd.get_arguments() {
        let Some(long) = a.get_long() else { continue };
        let name = long.replace('-', "_");
        if NOT_OPTIONS.contains(&name.as_str()) || name == "help" {
            continue;
        }
        let help = a
            .get_long_help()
            .or(a.get_help())
            .map(|h| h.to_string())
            .unwrap_or_default();
        let default = a
            .get_default_values()
            .first()
            .map(|v| v.to_string_lossy().into_owned());
        let flag = !a.get_action().takes_values();
        out.push((name, help, default, flag));
    }
    Ok(out)
}

// ---------------------------------------------------------------- progress and Ctrl-C

/// Progress shared between the worker thread (the library) and the calling thread.
#[derive(Default)]
struct Shared {
    stage: Mutex<(String, u64)>,
    done: AtomicU64,
    cancel: AtomicBool,
    /// Stages finished since the last report, (name, total): each is reported complete even
    /// when the next stage began between two polls.
    finished: Mutex<Vec<(String, u64)>>,
}

impl Progress for Shared {
    fn stage(&self, name: &str, total: u64) {
        *self.stage.lock().expect("progress lock") = (name.to_string(), total);
        self.done.store(0, Ordering::Relaxed);
    }
    fn inc(&self, n: u64) {
        self.done.fetch_add(n, Ordering::Relaxed);
    }
    fn finish_stage(&self) {
        let stage = self.stage.lock().expect("progress lock").clone();
        self.finished.lock().expect("progress lock").push(stage);
    }
    fn cancelled(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }
}

/// Report the progress of `shared` to `cb` where it changed since `last`: each stage finished
/// since then as `(stage, total, total)`, then the current stage as `(stage, done, total)`.
fn report(cb: &Bound<'_, PyAny>, shared: &Shared, last: &mut (String, u64)) -> PyResult<()> {
    let finished = std::mem::take(&mut *shared.finished.lock().expect("progress lock"));
    for (name, total) in finished {
        if (name.as_str(), total) != (last.0.as_str(), last.1) {
            *last = (name.clone(), total);
            cb.call1((name, total, total))?;
        }
    }
    let (name, total) = shared.stage.lock().expect("progress lock").clone();
    let done = shared.done.load(Ordering::Relaxed);
    if !name.is_empty() && (name.as_str(), done) != (last.0.as_str(), last.1) {
        *last = (name.clone(), done);
        cb.call1((name, done, total))?;
    }
    Ok(())
}

/// Run `work` on a worker thread (in a pool of `threads` threads, or rayon's global pool),
/// with the GIL released. Every 100 ms the calling thread checks for signals (Ctrl-C
/// cancels the work and raises `KeyboardInterrupt` once it has stopped) and calls
/// `callback(stage, done, total)` when the progress changed ([`report`]).
fn run<T: Send>(
    py: Python<'_>,
    threads: Option<usize>,
    callback: Option<&Bound<'_, PyAny>>,
    work: impl FnOnce(&Shared) -> velmap::Result<T> + Send,
) -> PyResult<T> {
    let pool = match threads {
        None => None,
        Some(0) => return Err(PyValueError::new_err("threads must be at least 1")),
        Some(n) => Some(
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("threads={n}: {e}")))?,
        ),
    };
    let shared = Shared::default();
    let mut raised: Option<PyErr> = None;
    let mut last = (String::new(), u64::MAX);
    let result = std::thread::scope(|scope| {
        let (tx, rx) = mpsc::channel();
        let sh = &shared;
        let pool = pool.as_ref();
        scope.spawn(move || {
            let r = match pool {
                Some(p) => p.install(|| work(sh)),
                None => work(sh),
            };
            // The receiver outlives the scope's threads.
            let _ = tx.send(r);
        });
        let rx = Mutex::new(rx);
        loop {
            let got = py.detach(|| {
                rx.lock()
                    .expect("result channel")
                    .recv_timeout(Duration::from_millis(100))
            });
            match got {
                Ok(r) => break r,
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    break Err(velmap::Error::data("the velmap worker thread stopped"))
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {}
            }
            if raised.is_some() {
                continue; // cancelled: wait for the worker to stop
            }
            if let Err(e) = py.check_signals() {
                shared.cancel.store(true, Ordering::Relaxed);
                raised = Some(e);
                continue;
            }
            if let Some(cb) = callback {
                if let Err(e) = report(cb, &shared, &mut last) {
                    shared.cancel.store(true, Ordering::Relaxed);
                    raised = Some(e);
                }
            }
        }
    });
    if let Some(e) = raised {
        return Err(e);
    }
    if let Some(cb) = callback {
        report(cb, &shared, &mut last)?;
    }
    result.map_err(to_py)
}

// ---------------------------------------------------------------- cubes

/// A cube (or spectra file) held in memory: read once, mapped and paired many times.
#[pyclass(frozen, module = "velmap._velmap")]
struct CubeData {
    cube: Arc<Cube>,
}

impl CubeData {
    /// A per-pixel array of the cube (spaxel-major, as `Cube` stores it) as a numpy array of
    /// shape `(ny, nx, nwave)`.
    fn per_pixel<'py, T: numpy::Element + Copy>(
        &self,
        py: Python<'py>,
        values: &[T],
    ) -> PyResult<Bound<'py, PyAny>> {
        let c = &self.cube;
        Ok(PyArray1::from_slice(py, values)
            .reshape([c.ny, c.nx, c.nwave()])?
            .into_any())
    }
}

#[pymethods]
impl CubeData {
    /// Spaxels along FITS NAXIS1 (numpy's last spatial axis).
    #[getter]
    fn nx(&self) -> usize {
        self.cube.nx
    }
    /// Spaxels along FITS NAXIS2.
    #[getter]
    fn ny(&self) -> usize {
        self.cube.ny
    }
    /// Wavelength pixels.
    #[getter]
    fn nwave(&self) -> usize {
        self.cube.nwave()
    }
    /// The file it was read from.
    #[getter]
    fn path(&self) -> String {
        self.cube.meta.path.clone()
    }
    /// Object name (OBJECT / PLATEIFU), if the file has one.
    #[getter]
    fn object(&self) -> Option<String> {
        self.cube.meta.object.clone()
    }
    /// Redshift z the file gives (e.g. a mock's, the DAP test spectra's), if any.
    #[getter]
    fn redshift(&self) -> Option<f64> {
        self.cube.meta.redshift
    }
    /// Flux unit (BUNIT), if given.
    #[getter]
    fn bunit(&self) -> Option<String> {
        self.cube.meta.bunit.clone()
    }
    /// `vacuum`, `air` or `unknown`.
    #[getter]
    fn medium(&self) -> String {
        format!("{:?}", self.cube.medium).to_lowercase()
    }
    /// Vacuum wavelengths, Å, shape `(nwave,)`.
    #[getter]
    fn wave<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.cube.wave_aa)
    }
    /// Flux, shape `(ny, nx, nwave)`, float32, in the file's unit.
    #[getter]
    fn flux<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.per_pixel(py, &self.cube.flux)
    }
    /// Inverse variance of the flux, shape `(ny, nx, nwave)`, float32, (flux unit)^-2.
    #[getter]
    fn ivar<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.per_pixel(py, &self.cube.ivar)
    }
    /// Good pixels (the file's mask and ivar > 0), shape `(ny, nx, nwave)`, bool.
    #[getter]
    fn good<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        self.per_pixel(py, &self.cube.good)
    }
    /// The cube's spatial WCS header cards, `{keyword: value}` (for `astropy.wcs.WCS`).
    #[getter]
    fn wcs_cards<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        for card in velmap::output::maps::spatial_wcs_cards(&self.cube.meta) {
            match &card.value {
                HeaderValue::Int(i) => d.set_item(&card.key, *i)?,
                HeaderValue::Float(f) => d.set_item(&card.key, *f)?,
                HeaderValue::Str(s) => d.set_item(&card.key, s)?,
            }
        }
        Ok(d)
    }
}

/// Read a cube or spectra file (MaNGA LOGCUBE, MUSE-style cube, DAP test spectra, text).
#[pyfunction]
fn read_cube(py: Python<'_>, path: PathBuf) -> PyResult<CubeData> {
    let cube = py.detach(|| velmap::cube::read(&path)).map_err(to_py)?;
    Ok(CubeData {
        cube: Arc::new(cube),
    })
}

// ---------------------------------------------------------------- pairs

fn spectra_rows(
    what: &str,
    wave: &[f64],
    flux: &PyReadonlyArray2<'_, f64>,
    ivar: &PyReadonlyArray2<'_, f64>,
    good: &PyReadonlyArray2<'_, bool>,
) -> PyResult<Vec<Spectrum>> {
    let shape = flux.shape();
    if shape[1] != wave.len() || ivar.shape() != shape || good.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{what}: flux, ivar and good must have the wavelength axis of wave ({} pixels) last and one shape; got flux {:?}, ivar {:?}, good {:?}",
            wave.len(),
            shape,
            ivar.shape(),
            good.shape()
        )));
    }
    let (f, i, g) = (flux.as_array(), ivar.as_array(), good.as_array());
    Ok((0..shape[0])
        .map(|r| Spectrum {
            wave_aa: wave.to_vec(),
            flux: f.row(r).to_vec(),
            ivar: i.row(r).to_vec(),
            good: g.row(r).to_vec(),
        })
        .collect())
}

fn nan_none(v: Option<f64>) -> f64 {
    v.unwrap_or(f64::NAN)
}

/// The pairwise estimates v_B − v_A of rows of A against rows of B (one row broadcasts),
/// as a dict of numpy arrays; see `velmap.pair`.
#[pyfunction]
#[pyo3(signature = (wave, flux_a, ivar_a, good_a, flux_b, ivar_b, good_b, argv, threads=None, progress=None))]
#[allow(clippy::too_many_arguments)]
fn pair<'py>(
    py: Python<'py>,
    wave: PyReadonlyArray1<'py, f64>,
    flux_a: PyReadonlyArray2<'py, f64>,
    ivar_a: PyReadonlyArray2<'py, f64>,
    good_a: PyReadonlyArray2<'py, bool>,
    flux_b: PyReadonlyArray2<'py, f64>,
    ivar_b: PyReadonlyArray2<'py, f64>,
    good_b: PyReadonlyArray2<'py, bool>,
    argv: Vec<String>,
    threads: Option<usize>,
    progress: Option<&Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let args: PairArgs = parse("pair", argv)?;
    let wave = wave.as_slice()?.to_vec();
    let sa = spectra_rows("A", &wave, &flux_a, &ivar_a, &good_a)?;
    let sb = spectra_rows("B", &wave, &flux_b, &ivar_b, &good_b)?;
    let n = sa.len().max(sb.len());
    if (sa.len() != 1 && sa.len() != n) || (sb.len() != 1 && sb.len() != n) || n == 0 {
        return Err(PyValueError::new_err(format!(
            "A has {} spectra and B {}: give one or the same number of each",
            sa.len(),
            sb.len()
        )));
    }
    let (smooth, pc, _) = args.configs().map_err(to_py)?;
    let (estimates, z_info) = run(py, threads, progress, |p| {
        let (mask, z_info) = args.line_mask(&sa[0], None, None)?;
        // Every row shares `wave`: the mask's flags and the log grid once for all of them.
        let preparer = xcorr::Preparer::new(&wave, &smooth, &mask);
        let prep_all = |s: &[Spectrum], name: &str| {
            p.stage(name, s.len() as u64);
            let v: Vec<Option<xcorr::Prepared>> = s
                .par_iter()
                .map(|sp| {
                    if p.cancelled() {
                        return None;
                    }
                    let r = preparer.prepare(sp).ok();
                    p.inc(1);
                    r
                })
                .collect();
            p.check().map(|()| v)
        };
        let pa = prep_all(&sa, "smooth A")?;
        let pb = prep_all(&sb, "smooth B")?;
        p.stage("pairs", n as u64);
        let est: Vec<PairEstimate> = (0..n)
            .into_par_iter()
            .map(|k| {
                let a = &pa[if pa.len() == 1 { 0 } else { k }];
                let b = &pb[if pb.len() == 1 { 0 } else { k }];
                let e = match (a, b) {
                    _ if p.cancelled() => xcorr::combine(Vec::new(), &pc),
                    (Some(a), Some(b)) => xcorr::estimate_pair(a, b, &pc),
                    _ => xcorr::combine(Vec::new(), &pc),
                };
                p.inc(1);
                e
            })
            .collect();
        p.check()?;
        Ok((est, z_info))
    })?;
    let nb = pc.n_bins;
    let d = PyDict::new(py);
    let col = |f: &dyn Fn(&PairEstimate) -> f64| -> Vec<f64> { estimates.iter().map(f).collect() };
    d.set_item("dv_kms", PyArray1::from_vec(py, col(&|e| e.dv_kms)))?;
    d.set_item("sigma_kms", PyArray1::from_vec(py, col(&|e| e.sigma_kms)))?;
    d.set_item("c_min", PyArray1::from_vec(py, col(&|e| e.c_min)))?;
    d.set_item(
        "n_bins_pass",
        PyArray1::from_vec(py, estimates.iter().map(|e| e.n_bins_pass as i64).collect()),
    )?;
    d.set_item(
        "fit",
        PyArray1::from_vec(py, estimates.iter().map(|e| e.fit).collect()),
    )?;
    let bins = |f: &dyn Fn(&xcorr::BinEstimate) -> f64| -> PyResult<Bound<'py, PyAny>> {
        let mut v = vec![f64::NAN; n * nb];
        for (k, e) in estimates.iter().enumerate() {
            for (j, b) in e.bins.iter().take(nb).enumerate() {
                v[k * nb + j] = f(b);
            }
        }
        Ok(PyArray1::from_vec(py, v).reshape([n, nb])?.into_any())
    };
    d.set_item("bin_lo_aa", bins(&|b| b.lo_aa)?)?;
    d.set_item("bin_hi_aa", bins(&|b| b.hi_aa)?)?;
    d.set_item("bin_dv_ab_kms", bins(&|b| nan_none(b.dv_ab_kms))?)?;
    d.set_item("bin_dv_ba_kms", bins(&|b| nan_none(b.dv_ba_kms))?)?;
    d.set_item(
        "bin_at_edge_ab",
        bins(&|b| f64::from(u8::from(b.at_edge_ab)))?,
    )?;
    d.set_item(
        "bin_at_edge_ba",
        bins(&|b| f64::from(u8::from(b.at_edge_ba)))?,
    )?;
    d.set_item("bin_pass", bins(&|b| f64::from(u8::from(b.pass)))?)?;
    d.set_item("bin_c_min", bins(&|b| b.c_min)?)?;
    d.set_item("line_mask_z", z_info.as_ref().map(|z| z.0))?;
    d.set_item("line_mask_source", z_info.map(|z| z.1))?;
    Ok(d)
}

// ---------------------------------------------------------------- maps

/// A local map with the cube it was measured on.
#[pyclass(frozen, module = "velmap._velmap")]
struct MapData {
    cube: Arc<Cube>,
    map: Arc<LocalMap>,
}

#[pymethods]
impl MapData {
    /// Write `maps.fits` alone to `path`.
    fn write_maps_fits(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| {
            let images = velmap::output::local::map_images(&self.map, &self.cube.meta)?;
            velmap::output::maps::write_local_maps(&path, &images)
        })
        .map_err(to_py)
    }
    /// Write everything `velmap map` writes into `dir` (figures as `figure_format`: png,
    /// svg or pdf); returns the paths.
    #[pyo3(signature = (dir, force=false, figure_format="png"))]
    fn write(
        &self,
        py: Python<'_>,
        dir: PathBuf,
        force: bool,
        figure_format: &str,
    ) -> PyResult<Vec<PathBuf>> {
        let format = figure_format.parse().map_err(PyValueError::new_err)?;
        py.detach(|| {
            let mut out = OutputSet::new(&dir, force)?;
            velmap::output::local::write_local_outputs(
                &self.map,
                &self.cube.meta,
                &velmap::output::figures::FigureOptions::new(format),
                &mut out,
            )?;
            out.commit()
        })
        .map_err(to_py)
    }
    /// Position angle of the major axis used for the rotation curves, degrees east of
    /// north (given, else measured from the white-light image), or None.
    #[getter]
    fn pa_deg(&self) -> Option<f64> {
        self.map.pa_deg.or(self.map.moments.map(|m| m.pa_deg))
    }
    /// The redshift the map used, or None.
    #[getter]
    fn redshift(&self) -> Option<f64> {
        self.map.redshift
    }
    /// The run's summary (`summary.json`) as a JSON string.
    fn summary_json(&self) -> PyResult<String> {
        velmap::output::summary::to_json(&velmap::output::summary::map_summary(
            &self.map,
            &self.cube.meta,
        ))
        .map_err(to_py)
    }
    /// The cube the map was measured on.
    #[getter]
    fn cube(&self) -> CubeData {
        CubeData {
            cube: self.cube.clone(),
        }
    }
}

/// The local map of `cube` (the `velmap map` options as command-line words in `argv`).
#[pyfunction]
#[pyo3(signature = (cube, argv, threads=None, progress=None))]
fn map(
    py: Python<'_>,
    cube: &CubeData,
    argv: Vec<String>,
    threads: Option<usize>,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<MapData> {
    let args: MapArgs = parse("map", argv)?;
    let mut cfg = args.config().map_err(to_py)?;
    args.method
        .apply_noise_correlation(&mut cfg, &cube.cube.meta.noise_correlation);
    let c = cube.cube.clone();
    let m = run(py, threads, progress, |p| {
        velmap::technique::run_map(&c, &cfg, p)
    })?;
    Ok(MapData {
        cube: cube.cube.clone(),
        map: Arc::new(m),
    })
}

// ---------------------------------------------------------------- fits

/// A global fit with its graph and the geometry of its outputs.
#[pyclass(frozen, module = "velmap._velmap")]
struct FitData {
    graph: Graph,
    fit: FitResult,
    meta: velmap::cube::CubeMeta,
    nx: usize,
    ny: usize,
    pa_deg: Option<f64>,
    config_json: String,
    thin: usize,
    ref_cz_kms: Option<f64>,
}

impl FitData {
    fn geometry(&self) -> FitGeometry<'_> {
        self.geometry_as(velmap::output::plot::FigureFormat::Png)
    }
    fn geometry_as(&self, format: velmap::output::plot::FigureFormat) -> FitGeometry<'_> {
        FitGeometry {
            meta: &self.meta,
            nx: self.nx,
            ny: self.ny,
            pa_deg: self.pa_deg,
            config_json: self.config_json.clone(),
            thin: self.thin,
            ref_cz_kms: self.ref_cz_kms,
            figures: velmap::output::figures::FigureOptions::new(format),
        }
    }
}

#[pymethods]
impl FitData {
    /// Position angle of the major axis used for the rotation curves, degrees east of
    /// north, or None.
    #[getter]
    fn pa_deg(&self) -> Option<f64> {
        self.pa_deg
    }
    /// The redshift of the reference spaxel (REFCZ / c), or None.
    #[getter]
    fn redshift(&self) -> Option<f64> {
        self.ref_cz_kms.map(|cz| cz / velmap::consts::C_KMS)
    }
    /// Write `posterior.fits` alone to `path`.
    fn write_posterior_fits(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| {
            velmap::output::maps::write_posterior(
                &path,
                &posterior_images(&self.graph, &self.fit, &self.geometry()),
            )
        })
        .map_err(to_py)
    }
    /// Write `draws.fits` alone to `path`.
    fn write_draws_fits(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| {
            velmap::output::maps::write_draws(
                &path,
                &fit_draws(&self.graph, &self.fit, &self.geometry()),
            )
        })
        .map_err(to_py)
    }
    /// Write everything `velmap fit` writes into `dir` (figures as `figure_format`: png,
    /// svg or pdf); returns the paths.
    #[pyo3(signature = (dir, force=false, figure_format="png"))]
    fn write(
        &self,
        py: Python<'_>,
        dir: PathBuf,
        force: bool,
        figure_format: &str,
    ) -> PyResult<Vec<PathBuf>> {
        let format = figure_format.parse().map_err(PyValueError::new_err)?;
        py.detach(|| {
            let mut out = OutputSet::new(&dir, force)?;
            write_fit_outputs(&self.graph, &self.fit, &self.geometry_as(format), &mut out)?;
            out.commit()
        })
        .map_err(to_py)
    }
    /// The fit's summary (`fit_summary.json`) as a JSON string.
    fn summary_json(&self) -> PyResult<String> {
        velmap::output::summary::to_json(&self.fit.summary).map_err(to_py)
    }
    /// The graph's edges (the observed data of the fit) as a dict of numpy arrays:
    /// `a`, `b` (node indices), `ax`, `ay`, `bx`, `by` (spaxels), `dv_kms` (local estimate
    /// of v_b − v_a, km/s), `sigma_kms` (its uncertainty, km/s), `n_bins_pass`, `kind`,
    /// `usable` (entered the fit).
    fn edges<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let g = &self.graph;
        let e = &g.edges;
        let nn = g.nodes.len();
        let d = PyDict::new(py);
        let ints = |f: &dyn Fn(&velmap::global::graph::Edge) -> i64| -> Vec<i64> {
            e.iter().map(f).collect()
        };
        d.set_item("a", PyArray1::from_vec(py, ints(&|x| x.a as i64)))?;
        d.set_item("b", PyArray1::from_vec(py, ints(&|x| x.b as i64)))?;
        d.set_item(
            "ax",
            PyArray1::from_vec(py, ints(&|x| g.nodes[x.a].x as i64)),
        )?;
        d.set_item(
            "ay",
            PyArray1::from_vec(py, ints(&|x| g.nodes[x.a].y as i64)),
        )?;
        d.set_item(
            "bx",
            PyArray1::from_vec(py, ints(&|x| g.nodes[x.b].x as i64)),
        )?;
        d.set_item(
            "by",
            PyArray1::from_vec(py, ints(&|x| g.nodes[x.b].y as i64)),
        )?;
        d.set_item(
            "dv_kms",
            PyArray1::from_vec(py, e.iter().map(|x| x.dv_kms).collect()),
        )?;
        d.set_item(
            "sigma_kms",
            PyArray1::from_vec(py, e.iter().map(|x| x.sigma_kms).collect()),
        )?;
        d.set_item(
            "n_bins_pass",
            PyArray1::from_vec(py, ints(&|x| i64::from(x.n_bins_pass))),
        )?;
        let kinds: Vec<String> = e
            .iter()
            .map(|x| {
                serde_json::to_value(x.kind)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default()
            })
            .collect();
        d.set_item("kind", PyList::new(py, kinds)?)?;
        d.set_item(
            "usable",
            PyArray1::from_vec(py, e.iter().map(|x| x.usable(nn)).collect()),
        )?;
        Ok(d)
    }
}

/// The global fit of a map (`MapData`) or a cube (`CubeData`; the local map runs first),
/// with the `velmap fit` options as command-line words in `argv`.
#[pyfunction]
#[pyo3(signature = (source, argv, threads=None, progress=None))]
fn fit(
    py: Python<'_>,
    source: &Bound<'_, PyAny>,
    argv: Vec<String>,
    threads: Option<usize>,
    progress: Option<&Bound<'_, PyAny>>,
) -> PyResult<FitData> {
    let args: FitArgs = parse("fit", argv)?;
    let (choice, cfg, sets): (ModelChoice, FitConfig, EdgeSetConfig) =
        args.sampler.configs().map_err(to_py)?;
    args.method.validate().map_err(to_py)?;
    let (cube, map) = if let Ok(m) = source.cast::<MapData>() {
        let m = m.get();
        (m.cube.clone(), Some(m.map.clone()))
    } else if let Ok(c) = source.cast::<CubeData>() {
        (c.get().cube.clone(), None)
    } else {
        return Err(PyValueError::new_err(
            "velmap.fit: give a cube (velmap.read_cube) or a map (velmap.map)",
        ));
    };
    // As `velmap fit`: `auto`'s model, anchor and edge distances and the η field's length
    // from the cube's noise correlation, explicit distances kept.
    let corr = cube.meta.noise_correlation.clone();
    let spec = choice.for_cube(&corr).map_err(to_py)?;
    let sets = sets.for_cube(&corr, args.sampler.distances());
    let mut map_cfg = args.map_config();
    args.method.apply_noise_correlation(&mut map_cfg, &corr);
    let (graph, map, fit) = run(py, threads, progress, |p| {
        let map = match map {
            Some(m) => m,
            None => Arc::new(velmap::technique::run_map(&cube, &map_cfg, p)?),
        };
        let graph = velmap::technique::graph::build_graph(&cube, &map, &sets, p)?;
        let cb = velmap::global::nuts::progress_callback(
            p,
            cfg.nuts.chains,
            cfg.nuts.tune + cfg.nuts.draws,
        );
        let fit = velmap::global::fit(&graph, &spec, None, &cfg, Some(&cb))?;
        Ok((graph, map, fit))
    })?;
    let config_json = serde_json::json!({ "model": spec, "fit": cfg, "edges": sets }).to_string();
    Ok(FitData {
        graph,
        fit,
        meta: cube.meta.clone(),
        nx: cube.nx,
        ny: cube.ny,
        pa_deg: map.pa_deg,
        config_json,
        thin: args.sampler.thin.max(1),
        ref_cz_kms: map.redshift.map(|z| z * velmap::consts::C_KMS),
    })
}

/// velmap's version.
// ---------------------------------------------------------------- compare

/// `velmap compare`: velmap's map (`map_dir` or its maps.fits) against a MaNGA DAP MAPS
/// file. Returns (compare.json text, compare.csv text, written paths); with `out`, the set is
/// also written there as the CLI writes it.
#[pyfunction]
#[pyo3(signature = (map_dir, dap_maps, dap_cz=None, snr="dap", out=None, force=false))]
fn compare(
    py: Python<'_>,
    map_dir: PathBuf,
    dap_maps: PathBuf,
    dap_cz: Option<f64>,
    snr: &str,
    out: Option<PathBuf>,
    force: bool,
) -> PyResult<(String, String, Vec<PathBuf>)> {
    use velmap::compare::{compare_files, output, CompareConfig, SnrSource};
    let snr = match snr {
        "dap" => SnrSource::Dap,
        "velmap" => SnrSource::Velmap,
        other => {
            return Err(PyValueError::new_err(format!(
                "velmap.compare: snr must be 'dap' or 'velmap', got '{other}'"
            )))
        }
    };
    let cfg = CompareConfig {
        dap_cz_kms: dap_cz,
        snr,
        ..CompareConfig::default()
    };
    py.detach(|| {
        let set = match &out {
            Some(dir) => {
                let set = OutputSet::new(dir, force)?;
                set.check_free(output::COMPARE_OUTPUTS)?;
                let figs = output::compare_figure_files(velmap::output::plot::FigureFormat::Png);
                set.check_free(&figs.iter().map(String::as_str).collect::<Vec<_>>())?;
                Some(set)
            }
            None => None,
        };
        let c = compare_files(&map_dir, &dap_maps, &cfg)?;
        let json = velmap::output::summary::to_json(&c)?;
        let csv = output::compare_csv(&c);
        let files = match set {
            Some(mut set) => {
                output::write_compare_outputs(
                    &c,
                    velmap::output::plot::FigureFormat::Png,
                    &mut set,
                )?;
                set.commit()?
            }
            None => Vec::new(),
        };
        Ok((json, csv, files))
    })
    .map_err(to_py)
}

#[pyfunction]
fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[pymodule]
fn _velmap(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(read_cube, m)?)?;
    m.add_function(wrap_pyfunction!(pair, m)?)?;
    m.add_function(wrap_pyfunction!(map, m)?)?;
    m.add_function(wrap_pyfunction!(fit, m)?)?;
    m.add_function(wrap_pyfunction!(options, m)?)?;
    m.add_function(wrap_pyfunction!(compare, m)?)?;
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add_class::<CubeData>()?;
    m.add_class::<MapData>()?;
    m.add_class::<FitData>()?;
    Ok(())
}
