//! `velmap validate --mock realistic --out DIR`: the realistic mock family against its truth
//! (local maps and the global fit, per S/N bin and patch, against the CRLB and a peer's rms).
//! Writes `DIR/validation-realistic.json` and `DIR/rms_<config>.png`; prints every
//! requirement PASS/FAIL and exits with status 1 when one fails (after writing the outputs).
use std::path::Path;
use velmap::global::graph::EdgeSetConfig;
use velmap::global::model::choice::ModelChoice;
use velmap::global::{FitConfig, Method};
use velmap::mock::{load_mock, MockConfig, BUNDLED_MOCKS};
use velmap::technique::MapConfig;
use velmap::validate::figures::rms_realistic;
use velmap::validate::realistic::{realistic, PeerTable, RealisticConfig, SNR_BINS};
use velmap::Error;

/// The configurations `name` selects: `realistic` = every bundled `realistic-*` mock, else
/// the one mock it names.
pub fn realistic_mocks(name: &str) -> velmap::Result<Vec<MockConfig>> {
    if name == "realistic" {
        return BUNDLED_MOCKS
            .iter()
            .filter(|(n, _)| n.starts_with("realistic-"))
            .map(|(n, _)| load_mock(n))
            .collect();
    }
    Ok(vec![load_mock(name)?])
}

/// Options of the realistic validation, resolved by `velmap validate`.
pub struct RealisticRun<'a> {
    pub mocks: Vec<MockConfig>,
    pub seeds: Vec<u64>,
    pub map: MapConfig,
    /// Format of the figures.
    pub figure_format: velmap::output::plot::FigureFormat,
    pub global: bool,
    pub model: &'a str,
    pub method: &'a str,
    /// The fits' edge sets (`--global-population-offset`, `--global-bright-snr`,
    /// `--global-neighbour-across-patches`); each cube's noise correlation sets the distances.
    pub edges: EdgeSetConfig,
    pub peer: Option<&'a Path>,
    pub out: &'a Path,
    pub force: bool,
    /// Check the requirements (false for `--quick`, which says so).
    pub check: bool,
}

pub fn run(r: RealisticRun) -> velmap::Result<()> {
    let model = ModelChoice::load(r.model)?;
    EdgeSetConfig::check_bright_snr(r.edges.bright_snr, "--global-bright-snr")?;
    let method = match r.method {
        "nuts" => Method::Nuts,
        "laplace" => Method::Laplace,
        m => {
            return Err(Error::config(format!(
                "--global-method must be 'nuts' or 'laplace', got '{m}'"
            )))
        }
    };
    let peer = match r.peer {
        None => None,
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .map_err(|e| Error::input(p, format!("cannot be read: {e}")))?;
            Some(serde_json::from_str::<PeerTable>(&text).map_err(|e| {
                Error::input(
                    p,
                    format!("is not a peer table (see docs/validation.md): {e}"),
                )
            })?)
        }
    };
    let mut names = vec!["validation-realistic.json".to_string()];
    names.extend(
        r.mocks
            .iter()
            .map(|m| r.figure_format.file(&format!("rms_{}", m.name))),
    );
    let refs: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
    let mut out = velmap::OutputSet::new(r.out, r.force)?;
    out.check_free(&refs)?;
    let cfg = RealisticConfig {
        mocks: r.mocks,
        seeds: r.seeds,
        map: r.map,
        global: r.global,
        model,
        fit: FitConfig {
            method,
            ..FitConfig::default()
        },
        edges: r.edges,
        peer,
    };
    let t0 = std::time::Instant::now();
    let v = realistic(&cfg, &|l| eprintln!("{l}"))?;
    let json = serde_json::json!({
        "velmap_version": env!("CARGO_PKG_VERSION"),
        "settings": cfg,
        "result": v,
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "threads": rayon::current_num_threads(),
    });
    let p = out.reserve("validation-realistic.json")?;
    let text = serde_json::to_string_pretty(&json).map_err(|e| Error::output(&p, e.to_string()))?;
    std::fs::write(&p, text + "\n").map_err(|e| Error::output(&p, e.to_string()))?;
    for c in &v.configs {
        let peer = cfg
            .peer
            .as_ref()
            .and_then(|t| t.configs.get(&c.name).map(|row| (t.name.as_str(), row)));
        let name = r.figure_format.file(&format!("rms_{}", c.name));
        rms_realistic(c, peer, &out.reserve(&name)?)?;
    }
    for f in out.commit()? {
        println!("wrote {}", f.display());
    }
    for c in &v.configs {
        println!("\n{} ({} seeds)", c.name, v.seeds.len());
        println!(
            "  {:<8} {:<9} {:>6} {:>6} {:>8} {:>9} {:>8} {:>7} {:>8} {:>9} {:>13}",
            "method",
            "S/N",
            "n",
            "fit%",
            "rms",
            "med|err|",
            "A%",
            "kappa%",
            "kappa_m%",
            "rms/CRLB",
            "cover 68/95"
        );
        for m in &c.methods {
            for (k, b) in m.bins.iter().enumerate().filter(|(_, b)| b.n > 0) {
                let (lo, hi) = SNR_BINS[k];
                let bin = if hi.is_finite() {
                    format!("[{lo},{hi})")
                } else {
                    format!(">={lo}")
                };
                let cov = match (b.cover68, b.cover95) {
                    (Some(a), Some(b)) => format!("{a:.2}/{b:.2}"),
                    _ => "-".into(),
                };
                println!(
                    "  {:<8} {:<9} {:>6} {:>6.1} {:>8.1} {:>9.1} {:>+8.2} {:>+7.2} {:>+8.2} {:>9.2} {:>13}",
                    m.method,
                    bin,
                    b.n,
                    100.0 * b.fit_fraction,
                    b.rms_kms,
                    b.median_abs_kms,
                    100.0 * b.bias_a,
                    100.0 * b.scale_bias,
                    100.0 * b.scale_bias_mean,
                    b.rms_over_crlb,
                    cov
                );
            }
        }
    }
    for c in &v.configs {
        for m in c.methods.iter().filter(|m| !m.coverage.is_empty()) {
            println!(
                "\n{} {}: 68% / 95% coverage (± standard error, tiles of {} spaxels as clusters)",
                c.name,
                m.method,
                velmap::validate::realistic::COVERAGE_TILE_SPAXELS
            );
            for b in &m.coverage {
                let band = if b.hi.is_finite() {
                    format!("{} [{}, {})", b.by, b.lo, b.hi)
                } else {
                    format!("{} >= {}", b.by, b.lo)
                };
                println!(
                    "  {band:<20} {:>6} spaxels {:>4} tiles  {:.3} ± {:.3} / {:.3} ± {:.3}",
                    b.n, b.n_tiles, b.cover68, b.cover68_se, b.cover95, b.cover95_se
                );
            }
        }
    }
    println!();
    if !r.check {
        println!(
            "quick run: no requirement is checked (run without --quick for the PASS/FAIL lines)"
        );
        return Ok(());
    }
    for q in &v.requirements {
        println!(
            "{} {}: {}\n    {}",
            if q.pass { "PASS" } else { "FAIL" },
            q.config,
            q.requirement,
            q.detail
        );
    }
    if !v.all_pass() {
        eprintln!("velmap: validation: a requirement failed (see above)");
        std::process::exit(1);
    }
    Ok(())
}
