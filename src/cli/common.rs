//! Options shared by the subcommands: the local method's (`map`, `pair`, `fit`, `demo`),
//! `--threads` (every command), and the progress display.

use clap::Args;
use velmap::progress::Progress;
use velmap::smooth::{SmoothConfig, SmoothingKind};
use velmap::technique::network::NetworkConfig;
use velmap::xcorr::PairConfig;

/// The local method's options: smoother, estimator, criterion, line mask.
#[derive(Debug, Clone, Args)]
pub struct MethodArgs {
    /// Smoother: `iterative` (Shafieloo et al., the paper's main method) or `spline`
    /// (cubic smoothing spline, χ²/point ≤ s).
    #[arg(long, default_value = "iterative")]
    pub smoothing: SmoothingKind,
    /// Iterative smoothing length Δ, in pixels of the log-λ grid (1.5 px ≈ 104 km/s on MaNGA).
    #[arg(long, default_value_t = SmoothConfig::default().delta_pix)]
    pub delta: f64,
    /// Iterations N_it of the iterative smoother.
    #[arg(long, default_value_t = SmoothConfig::default().n_iter)]
    pub n_iter: usize,
    /// Spline smoothing bound s (χ² per point; see `SmoothConfig::spline_s` for the choice).
    #[arg(long, default_value_t = SmoothConfig::default().spline_s)]
    pub spline_s: f64,
    /// Continuum division half-width, log-λ pixels (0 = off, the paper's raw spectra; see
    /// `SmoothConfig::continuum_pix`).
    #[arg(long, value_name = "PIX", default_value_t = SmoothConfig::default().continuum_pix)]
    pub continuum_pix: f64,
    /// Criterion scale c of the symmetry criterion (paper eq. 2).
    #[arg(long, default_value_t = PairConfig::default().crit_scale)]
    pub crit_scale: f64,
    /// Half-width of the velocity search range, km/s.
    #[arg(long, default_value_t = PairConfig::default().range_kms)]
    pub search_kms: f64,
    /// Cross-bin consistency, km/s: a passing bin farther than this from the median of the
    /// passing bins fails (not in the paper; `inf` turns it off, the paper's estimator).
    #[arg(long, value_name = "KMS", default_value_t = PairConfig::default().consistency_kms)]
    pub consistency_kms: f64,
    /// Remove from each pair's correlation the expected part of the noise two spaxels of one
    /// cube share, when the cube carries a measured correlation (a DRP `*CORREL` table; see
    /// `PairConfig::shared_noise` for what it gains above S/N 7 and costs below 5); `false` =
    /// the paper's estimator.
    #[arg(long, value_name = "BOOL", default_value_t = PairConfig::default().shared_noise, action = clap::ArgAction::Set)]
    pub shared_noise: bool,
    /// With `--shared-noise true`: only for pairs whose spectra both have DER_SNR at least
    /// this (`PairConfig::shared_noise_min_snr`); 0 = every pair.
    #[arg(long, value_name = "SNR", default_value_t = PairConfig::default().shared_noise_min_snr)]
    pub shared_noise_min_snr: f64,
    /// How a pair's passing bins are weighted in its mean: `equal` (the paper's mean) or
    /// `information` (by the inverse of each bin's Cramér-Rao variance from both spectra's
    /// slopes and noise; see `BinWeights::Information` for what it gains and costs).
    #[arg(long, value_name = "HOW", value_enum, hide_possible_values = true, default_value_t = PairConfig::default().bin_weights)]
    pub bin_weights: velmap::xcorr::BinWeights,
    /// Galaxy redshift z for the emission-line mask. Default: from the file, else measured
    /// against the bundled MaStar template.
    #[arg(long)]
    pub z: Option<f64>,
    /// Do not mask gas emission lines and sky lines.
    #[arg(long)]
    pub no_line_mask: bool,
    /// With the line mask: mask the 24 strong OH sky lines of `OH_LINES_AA` too (see
    /// `LineMaskConfig::oh` for what it gains and costs); `false` = the five atomic sky lines.
    #[arg(long, value_name = "BOOL", default_value_t = velmap::spectrum::lines::LineMaskConfig::default().oh, action = clap::ArgAction::Set)]
    pub oh_mask: bool,
    /// Mask everything bluer than this rest-frame wavelength, Å (the population-sensitive
    /// Balmer-break region; see `LineMaskConfig::min_rest_aa`). 0 keeps all.
    #[arg(long, value_name = "AA", default_value_t = velmap::spectrum::lines::LineMaskConfig::default().min_rest_aa)]
    pub min_rest_aa: f64,
    /// Solve the anchors' velocities from every link between anchors (`true`), or take each
    /// anchor's direct estimate against the reference (`false`, the paper's technique).
    #[arg(long, value_name = "BOOL", default_value_t = NetworkConfig::default().enabled, action = clap::ArgAction::Set)]
    pub anchor_network: bool,
    /// Patches leave out spaxels closer than this to their anchor, spaxels; 0 = the paper's
    /// nearest-anchor patches. Default 4, where MaNGA's noise correlation falls to 0.11
    /// (Westfall et al. 2019); `velmap map` takes where the cube's own correlation falls to
    /// 0.11 when the cube has an RCORREL (else GCORREL, ICORREL, ZCORREL) table.
    #[arg(long, value_name = "SPAXELS")]
    pub min_pair_distance: Option<f64>,
}

impl MethodArgs {
    /// The smoother settings.
    pub fn smooth(&self) -> SmoothConfig {
        SmoothConfig {
            kind: self.smoothing,
            delta_pix: self.delta,
            n_iter: self.n_iter,
            spline_s: self.spline_s,
            continuum_pix: self.continuum_pix,
            ..SmoothConfig::default()
        }
    }
    /// The estimator settings.
    pub fn pair(&self) -> PairConfig {
        PairConfig {
            crit_scale: self.crit_scale,
            range_kms: self.search_kms,
            consistency_kms: self.consistency_kms,
            shared_noise: self.shared_noise,
            shared_noise_min_snr: self.shared_noise_min_snr,
            bin_weights: self.bin_weights,
            ..PairConfig::default()
        }
    }
    /// The local map's settings these options describe, for `technique` (reference, PA and
    /// anchor radii automatic: the subcommands that take them set them).
    pub fn map_config(
        &self,
        technique: velmap::technique::Technique,
    ) -> velmap::technique::MapConfig {
        velmap::technique::MapConfig {
            technique,
            smooth: self.smooth(),
            pair: self.pair(),
            network: self.network(),
            anchors: self.anchors(),
            redshift: self.z,
            line_mask: !self.no_line_mask,
            mask: velmap::spectrum::lines::LineMaskConfig {
                min_rest_aa: self.min_rest_aa,
                oh: self.oh_mask,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    /// The anchor settings these options set (PA and radii stay automatic; the distances of
    /// the Westfall et al. 2019 correlation unless `--min-pair-distance` is given).
    pub fn anchors(&self) -> velmap::technique::AnchorConfig {
        let d = velmap::technique::AnchorConfig::default();
        velmap::technique::AnchorConfig {
            min_pair_distance: self.min_pair_distance.unwrap_or(d.min_pair_distance),
            ..d
        }
    }
    /// Set the anchor distances of `cfg` from the noise correlation `c` of its cube
    /// ([`velmap::technique::AnchorConfig::with_noise_correlation`]), an explicit
    /// `--min-pair-distance` kept.
    pub fn apply_noise_correlation(
        &self,
        cfg: &mut velmap::technique::MapConfig,
        c: &velmap::cube::correlation::SpatialCorrelation,
    ) {
        cfg.anchors = cfg.anchors.clone().with_noise_correlation(c);
        if let Some(d) = self.min_pair_distance {
            cfg.anchors.min_pair_distance = d;
        }
    }
    /// The anchor-network settings.
    pub fn network(&self) -> NetworkConfig {
        NetworkConfig {
            enabled: self.anchor_network,
            ..NetworkConfig::default()
        }
    }
    /// Check values that clap cannot.
    pub fn validate(&self) -> velmap::Result<()> {
        if !(self.crit_scale.is_finite() && self.crit_scale > 0.0) {
            return Err(velmap::Error::config(format!(
                "--crit-scale must be positive, got {}",
                self.crit_scale
            )));
        }
        if let Some(z) = self.z {
            let (lo, hi) = velmap::consts::Z_RANGE;
            if !(z > lo && z < hi) {
                return Err(velmap::Error::config(format!(
                    "--z must be in ({lo}, {hi}), got {z}"
                )));
            }
        }
        if !(self.min_rest_aa.is_finite() && self.min_rest_aa >= 0.0) {
            return Err(velmap::Error::config(format!(
                "--min-rest-aa must be a finite wavelength >= 0 Å, got {}",
                self.min_rest_aa
            )));
        }
        self.smooth().validate()?;
        self.pair().validate()
    }
}

/// Check `--pa` (degrees east of north): a finite angle within ±360°.
pub fn check_pa(pa: Option<f64>) -> velmap::Result<()> {
    match pa {
        Some(p) if !(p.abs() <= 360.0) => Err(velmap::Error::config(format!(
            "--pa must be an angle in degrees from -360 to 360, got {p}"
        ))),
        _ => Ok(()),
    }
}

/// A data error of the method ("no usable spaxel", "the log posterior is not finite"),
/// reported as a problem of the input `path` it came from; other errors already name
/// their file or option.
pub fn name_input(e: velmap::Error, path: &std::path::Path) -> velmap::Error {
    match e {
        velmap::Error::Data(m) if !m.starts_with(&path.display().to_string()) => {
            velmap::Error::input(path, m)
        }
        other => other,
    }
}

/// `--figure-format`, an option of every command that writes figures.
#[derive(Debug, Clone, Args)]
pub struct FigureArgs {
    /// File format of the figures: `png` (8-bit RGB raster at 96 pixels per inch), `svg`
    /// (vector; text as SVG text in the sans-serif family) or `pdf` (vector, one page per
    /// figure, text as DejaVu Sans outlines; for a journal). Each figure is written as
    /// NAME.png, NAME.svg or NAME.pdf.
    #[arg(long, value_name = "FORMAT", default_value_t = velmap::output::plot::FigureFormat::Png)]
    pub figure_format: velmap::output::plot::FigureFormat,
}

/// `names` as the `&str` slice `OutputSet::check_free` takes.
pub fn strs(names: &[String]) -> Vec<&str> {
    names.iter().map(String::as_str).collect()
}

/// `--threads N`, an option of every command: the size of rayon's thread pool.
#[derive(Debug, Clone, Args)]
pub struct ThreadArgs {
    /// Worker threads for the parallel stages (smoothing, pairs, chains). Default: one per
    /// core (or `RAYON_NUM_THREADS`). Results do not depend on it.
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,
}

impl ThreadArgs {
    /// Build the global thread pool with `--threads` threads (no-op without the option).
    pub fn install_global(&self) -> velmap::Result<()> {
        let Some(n) = self.threads else {
            return Ok(());
        };
        if n == 0 {
            return Err(velmap::Error::config("--threads must be at least 1"));
        }
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
            .map_err(|e| velmap::Error::config(format!("--threads {n}: {e}")))
    }
}

/// Progress on stderr: an indicatif bar on a terminal, otherwise (a log file, a pipe, a
/// notebook) a plain line every 10 seconds and at the end of each stage.
pub enum Bar {
    Terminal(indicatif::ProgressBar),
    Lines(velmap::progress::LineProgress),
}

/// Seconds between two progress lines when stderr is not a terminal.
const LINE_EVERY_S: u64 = 10;

impl Bar {
    pub fn new() -> Self {
        use std::io::IsTerminal;
        if !std::io::stderr().is_terminal() {
            return Bar::Lines(velmap::progress::LineProgress::new(
                std::time::Duration::from_secs(LINE_EVERY_S),
            ));
        }
        let bar = indicatif::ProgressBar::new(0);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg:>10} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        Bar::Terminal(bar)
    }
}

impl Progress for Bar {
    fn stage(&self, name: &str, total: u64) {
        match self {
            Bar::Terminal(bar) => {
                bar.reset();
                bar.set_length(total);
                bar.set_position(0);
                bar.set_message(name.to_string());
            }
            Bar::Lines(l) => l.stage(name, total),
        }
    }
    fn inc(&self, n: u64) {
        match self {
            Bar::Terminal(bar) => bar.inc(n),
            Bar::Lines(l) => l.inc(n),
        }
    }
    fn finish_stage(&self) {
        match self {
            Bar::Terminal(bar) => bar.finish_and_clear(),
            Bar::Lines(l) => l.finish_stage(),
        }
    }
}
