//! The estimator's settings ([`PairConfig`]) and their validation.

use crate::consts::C_KMS;
use crate::{Error, Result};

/// Settings of the pairwise estimator.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct PairConfig {
    /// Number of wavelength bins (equal pixel counts on the log grid). Default 4 (the paper).
    pub n_bins: usize,
    /// Bin edges in B's observed frame, Å, `n_bins + 1` increasing values; `None` (default)
    /// = automatic equal-pixel bins over the common usable range.
    pub bin_edges_aa: Option<Vec<f64>>,
    /// Centre of the search range for v_B − v_A, km/s. Default 0.
    pub center_kms: f64,
    /// Half-width of the search range, km/s: dv is searched in center ± range. Default 800.
    pub range_kms: f64,
    /// Step of the coarse grid over the search range, km/s. Default 20 (0.29 MaNGA pixel;
    /// the correlation peak is ≳ 150 km/s wide).
    pub coarse_step_kms: f64,
    /// Tolerance of the Brent refinement of the peak, km/s. Default 0.01.
    pub tol_kms: f64,
    /// Criterion scale c (`--crit-scale`). Default 1.
    pub crit_scale: f64,
    /// Fractional part of the criterion (the paper's 0.05). Default 0.05.
    pub crit_frac: f64,
    /// Floor of the criterion, km/s (the paper's 10 km/s). Default 10.
    pub crit_floor_kms: f64,
    /// Bins that must pass for the pair to count as fit. Default 2 (of 4, the paper).
    pub min_bins_pass: usize,
    /// Cross-bin consistency, km/s (a check the paper does not make): a bin that passes the
    /// criterion still fails if its estimate, the mean (dv_ab − dv_ba)/2, lies farther than this
    /// from the median of the passing bins' estimates. The symmetry criterion cannot reject a
    /// wrong correlation peak that both directions find (at low S/N both find the same noise
    /// feature of the noisier spectrum); wrong peaks land at unrelated velocities in different
    /// bins, right ones agree. `f64::INFINITY` = off (the paper). Default 150 (about the
    /// correlation peak's width, two MaNGA pixels); see docs/validation.md for the evidence.
    pub consistency_kms: f64,
    /// Fewest pixels a bin's correlation may use at a trial shift; fewer gives no value.
    /// Default 50.
    pub min_pixels: usize,
    /// Measure the relative broadening σ_B² − σ_A² (km²/s², [`super::broadening`]) of pairs
    /// whose spectra carry their held-out versions ([`super::attach_held_out`]; the local map
    /// makes them when this is on, `velmap map --broadening`). It never changes a velocity.
    /// Default false: it costs about 2.4× the map's CPU time (one more smoothing per spectrum,
    /// two broadened models per pair and 42 correlations per passing bin) and is not yet
    /// reliable on realistic spectra (docs/method.md, "Relative broadening").
    pub broadening: bool,
    /// Step h of the three shifts e − h, e, e + h at which the width of a correlation peak is
    /// measured, km/s: about the peaks' widths W on MaNGA (130–270 km/s), as large as the
    /// Gaussian shape allows since the curvature read grows as h² against the same noise
    /// (on the analytic test at S/N 30, h = 100 km/s scatters 6× more). Default 200.
    pub width_step_kms: f64,
    /// Lag L of the baseline of a correlation peak's width, km/s: the mean of r at e ± L and
    /// e ± 2L is subtracted before the width is read (beyond the peak, ≥ 5 widths, and well
    /// within the continuum division's scale; [`super::broadening`]). Default 1500.
    pub width_baseline_kms: f64,
    /// Remove from the correlation sums the expected part of the noise two spaxels of one
    /// cube share (`shared.rs`): applied where the caller gives the pair's noise correlation,
    /// which the local map and the global fit's edges do when the cube carries a measured
    /// one (a DRP `*CORREL` table, as MaNGA's cubes and the realistic mocks do;
    /// `--shared-noise true`). Default false (the paper's estimator): it removes the pull of
    /// every pair towards zero shift (on realistic seed 6 the global rms at S/N ≥ 20 falls
    /// from 10–16 to 6–11 km/s on four of five configurations), but below S/N 5 the pull was
    /// what held the neighbour edges to their true small differences, and without it the
    /// global rms there doubles (docs/method.md, "Noise shared by the two spectra").
    pub shared_noise: bool,
    /// With `shared_noise`: apply it only to pairs whose spectra both have DER_SNR at least
    /// this (dimensionless; `--shared-noise-min-snr`). Default 0: every pair. Where the pull
    /// towards zero shift is a bias (high S/N) it is removed, where it held low-S/N edges to
    /// their small true differences it stays (docs/method.md, "Noise shared by the two
    /// spectra", session 16).
    pub shared_noise_min_snr: f64,
    /// How the passing bins are combined into the pair's dv and σ (`--bin-weights`):
    /// [`BinWeights::Equal`] (default, the paper's mean) or [`BinWeights::Information`].
    pub bin_weights: BinWeights,
}

/// The weights of the passing bins in a pair's mean ([`PairConfig::bin_weights`]).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
pub enum BinWeights {
    /// Every passing bin alike: the paper's mean of the 2k estimates. The default.
    #[default]
    Equal,
    /// Each bin weighted by the inverse of its Cramér-Rao variance, 1/I_A + 1/I_B, from the
    /// shift information of both spectra over the bin's pixels
    /// ([`Prepared::shift_information`](super::Prepared::shift_information)): a bin whose
    /// spectra hold few or shallow features counts for little. On held-out realistic cubes
    /// it lowers the rms at
    /// S/N ≥ 20 by 5–18% (local anchors map) and 3–13% (global fit), is even below S/N 10,
    /// and moves the global fit's coverage, whose error model was tuned with equal weights,
    /// across the band's edges in four cells (docs/method.md, "Bins weighted by their
    /// information"); hence not the default until that model is re-derived with it. A pair
    /// with a passing bin whose error is unknown (its slopes no larger than their noise's,
    /// or a map read from a file made before bins had one) keeps equal weights.
    Information,
}

impl Default for PairConfig {
    fn default() -> Self {
        PairConfig {
            n_bins: 4,
            bin_edges_aa: None,
            center_kms: 0.0,
            range_kms: 800.0,
            coarse_step_kms: 20.0,
            tol_kms: 0.01,
            crit_scale: 1.0,
            crit_frac: 0.05,
            crit_floor_kms: 10.0,
            min_bins_pass: 2,
            consistency_kms: 150.0,
            min_pixels: 50,
            broadening: false,
            width_step_kms: 200.0,
            width_baseline_kms: 1500.0,
            shared_noise: false,
            shared_noise_min_snr: 0.0,
            bin_weights: BinWeights::Equal,
        }
    }
}

impl PairConfig {
    /// Whether a pair of spectra with DER_SNR `snr_a` and `snr_b` gets the shared-noise
    /// correction, given that they share noise: `shared_noise` on and both at least
    /// `shared_noise_min_snr` (an unknown S/N counts as below it unless the gate is 0).
    pub fn shares_noise_at(&self, snr_a: f64, snr_b: f64) -> bool {
        self.shared_noise
            && (self.shared_noise_min_snr <= 0.0
                || (snr_a >= self.shared_noise_min_snr && snr_b >= self.shared_noise_min_snr))
    }

    /// Check the values; one sentence naming the bad option.
    pub fn validate(&self) -> Result<()> {
        if !(self.shared_noise_min_snr.is_finite() && self.shared_noise_min_snr >= 0.0) {
            return Err(Error::config(format!(
                "--shared-noise-min-snr must be a S/N of 0 or more, got {}",
                self.shared_noise_min_snr
            )));
        }
        if self.n_bins == 0 || self.n_bins > 64 {
            return Err(Error::config(format!(
                "n_bins must be 1..64, got {}",
                self.n_bins
            )));
        }
        if let Some(e) = &self.bin_edges_aa {
            if e.len() != self.n_bins + 1 || e.windows(2).any(|w| !(w[1] > w[0])) {
                return Err(Error::config(format!(
                    "bin edges must be {} increasing wavelengths, got {:?}",
                    self.n_bins + 1,
                    e
                )));
            }
        }
        if !(self.range_kms.is_finite() && self.range_kms > 0.0 && self.range_kms < 0.5 * C_KMS) {
            return Err(Error::config(format!(
                "search range must be in (0, {}) km/s, got {}",
                0.5 * C_KMS,
                self.range_kms
            )));
        }
        if !(self.center_kms.is_finite()
            && (self.center_kms - self.range_kms) > -0.9 * C_KMS
            && self.center_kms < C_KMS)
        {
            return Err(Error::config(format!(
                "search centre {} km/s is not usable with range {} km/s",
                self.center_kms, self.range_kms
            )));
        }
        if !(self.coarse_step_kms.is_finite()
            && self.coarse_step_kms > 0.0
            && self.coarse_step_kms * 2.0 < self.range_kms)
        {
            return Err(Error::config(format!(
                "coarse step must be positive and below half the range, got {} km/s",
                self.coarse_step_kms
            )));
        }
        if (2.0 * self.range_kms / self.coarse_step_kms) > 1e6 {
            return Err(Error::config(
                "search grid too fine: over a million trial shifts",
            ));
        }
        if !(self.tol_kms.is_finite() && self.tol_kms > 0.0) {
            return Err(Error::config(format!(
                "tolerance must be positive, got {}",
                self.tol_kms
            )));
        }
        if !(self.crit_scale.is_finite() && self.crit_scale >= 0.0) {
            return Err(Error::config(format!(
                "crit scale must be finite and >= 0, got {}",
                self.crit_scale
            )));
        }
        if !(self.crit_frac >= 0.0 && self.crit_floor_kms >= 0.0) {
            return Err(Error::config("criterion fraction and floor must be >= 0"));
        }
        if self.min_bins_pass == 0 || self.min_bins_pass > self.n_bins {
            return Err(Error::config(format!(
                "min bins passing must be 1..={}, got {}",
                self.n_bins, self.min_bins_pass
            )));
        }
        if !(self.consistency_kms > 0.0) {
            return Err(Error::config(format!(
                "cross-bin consistency must be positive km/s (inf = off), got {}",
                self.consistency_kms
            )));
        }
        // The widths' settings matter (and are checked) only when the broadening is measured.
        if self.broadening
            && !(self.width_step_kms.is_finite()
                && self.width_step_kms > 0.0
                && self.width_step_kms < self.range_kms)
        {
            return Err(Error::config(format!(
                "width step must be positive km/s and below the search range, got {}",
                self.width_step_kms
            )));
        }
        if self.broadening
            && !(self.width_baseline_kms.is_finite()
                && self.width_baseline_kms >= 2.0 * self.width_step_kms
                && self.width_baseline_kms < 0.1 * C_KMS)
        {
            return Err(Error::config(format!(
                "width baseline lag must be at least twice the width step and below 0.1 c, got {} km/s",
                self.width_baseline_kms
            )));
        }
        if self.min_pixels < 3 {
            return Err(Error::config("min_pixels must be at least 3"));
        }
        Ok(())
    }
}
