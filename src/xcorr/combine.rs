//! The combination of one pair's bins into its estimate.
//!
//! After the criterion (`criterion.rs`), the pair is *fit* when at least `min_bins_pass` (2)
//! bins pass at `crit_scale`; then `dv_kms` is the weighted mean of the 2k passing estimates
//! {dv_ab,j, −dv_ba,j} and `sigma_kms` their weighted standard deviation (population form:
//! Σ w (x − mean)² / Σ w), both estimates of bin j with the bin's weight w_j: 1 with
//! [`BinWeights::Equal`] (the default: the paper's mean, and numpy's `std`), 1/`sd_kms`² with
//! [`BinWeights::Information`] (when the pair is [`informed`]). The pair's `c_min` is the
//! smallest c at which `min_bins_pass` bins pass: the `min_bins_pass`-th smallest c_min,j.
//! The broadening fields are filled afterwards, by `broadening.rs`.

use super::{bin_c_min, consistency, BinWeights, PairConfig};

/// One wavelength bin's two estimates and its criterion.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BinEstimate {
    /// Bin limits in B's observed frame, Å.
    pub lo_aa: f64,
    pub hi_aa: f64,
    /// Estimate of v_B − v_A from smoothing A (km/s); `None` at the range edge or no overlap.
    pub dv_ab_kms: Option<f64>,
    /// Estimate of v_A − v_B from smoothing B (km/s); `None` at the range edge or no overlap.
    pub dv_ba_kms: Option<f64>,
    /// The AB correlation peaked at the edge of the search range.
    pub at_edge_ab: bool,
    /// The BA correlation peaked at the edge of the search range.
    pub at_edge_ba: bool,
    /// Passes the criterion at `crit_scale` (and agrees with the other passing bins within
    /// [`PairConfig::consistency_kms`]).
    pub pass: bool,
    /// Smallest criterion scale at which this bin passes (∞ without both values).
    pub c_min: f64,
    /// The bin's Cramér-Rao error, km/s: √(1/I_A + 1/I_B) from both spectra's shift
    /// information over the bin's pixels
    /// ([`Prepared::shift_information`](super::Prepared::shift_information)). It sets the
    /// bin's weight in the pair's mean; it is a lower bound, not the estimate's error (on
    /// realistic cubes the bins scatter several times more, mostly from the spectra's
    /// differences). NaN where either spectrum's slopes over the bin are no larger than its
    /// noise's, or not computed (a file from before bins had one).
    #[serde(default = "nan")]
    pub sd_kms: f64,
}

/// The estimate for one pair (A, B).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairEstimate {
    /// v_B − v_A, km/s: mean of the passing estimates; NaN unless `fit`.
    pub dv_kms: f64,
    /// Standard deviation of the passing estimates, km/s; NaN unless `fit`.
    pub sigma_kms: f64,
    /// Bins passing the criterion at `crit_scale`.
    pub n_bins_pass: usize,
    /// At least `min_bins_pass` bins pass.
    pub fit: bool,
    /// Smallest criterion scale at which `min_bins_pass` bins pass (∞ if never).
    pub c_min: f64,
    /// σ_B² − σ_A², km²/s²: the relative broadening of the LOSVDs from the widths of the
    /// correlation peaks ([`super::broadening`]); NaN unless measured (both spectra carry
    /// their held-out versions, [`attach_held_out`](super::attach_held_out), and at least `min_bins_pass` passing bins have widths).
    #[serde(default = "nan")]
    pub dsigma2_kms2: f64,
    /// 1σ error of `dsigma2_kms2`, km²/s²; NaN unless measured.
    #[serde(default = "nan")]
    pub dsigma2_err_kms2: f64,
    /// Passing bins with all four peak widths (the bins `dsigma2_kms2` averages).
    #[serde(default)]
    pub n_bins_width: usize,
    /// Per-bin details.
    pub bins: Vec<BinEstimate>,
}

/// Whether a pair's passing bins, with errors `passing_sd_kms`, are weighted by their
/// information: with `how` = [`BinWeights::Information`] and every error finite and > 0 (a
/// pair with a bin whose error is unknown keeps equal weights: dropping that bin, or weighing
/// the others by bounds it cannot be compared with, measured worse on realistic cubes,
/// docs/method.md).
pub fn informed(how: BinWeights, passing_sd_kms: impl IntoIterator<Item = f64>) -> bool {
    how == BinWeights::Information
        && passing_sd_kms
            .into_iter()
            .all(|sd| sd.is_finite() && sd > 0.0)
}

/// A passing bin's weight in its pair's mean: 1/`sd_kms`² when the pair is [`informed`], else 1.
pub fn bin_weight(informed: bool, sd_kms: f64) -> f64 {
    if informed {
        1.0 / (sd_kms * sd_kms)
    } else {
        1.0
    }
}

/// NaN, the default of a quantity absent from a file written before it existed.
fn nan() -> f64 {
    f64::NAN
}

/// Combine per-bin estimates into the pair estimate (criterion, cross-bin consistency, mean,
/// σ, c_min).
pub fn combine(mut bins: Vec<BinEstimate>, cfg: &PairConfig) -> PairEstimate {
    let mut vals = Vec::with_capacity(2 * bins.len());
    let mut cmins = Vec::with_capacity(bins.len());
    // The criterion compares the estimates relative to the search centre (for a centre of 0,
    // the paper's; for an absolute redshift it keeps the 5 % term relative, not 5 % of 2 cz).
    let c0 = cfg.center_kms;
    for b in bins.iter_mut() {
        b.c_min = bin_c_min(
            b.dv_ab_kms.map(|v| v - c0),
            b.dv_ba_kms.map(|v| v + c0),
            cfg.crit_frac,
            cfg.crit_floor_kms,
        );
        b.pass = b.c_min.is_finite() && b.c_min <= cfg.crit_scale;
        cmins.push(b.c_min);
    }
    if cfg.consistency_kms.is_finite() {
        consistency(&mut bins, cfg.consistency_kms);
    }
    let informed = informed(
        cfg.bin_weights,
        bins.iter().filter(|b| b.pass).map(|b| b.sd_kms),
    );
    for b in bins.iter().filter(|b| b.pass) {
        let w = bin_weight(informed, b.sd_kms);
        vals.push((b.dv_ab_kms.unwrap(), w));
        vals.push((-b.dv_ba_kms.unwrap(), w));
    }
    let n_pass = bins.iter().filter(|b| b.pass).count();
    cmins.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let c_min = if cfg.min_bins_pass >= 1 && cmins.len() >= cfg.min_bins_pass {
        cmins[cfg.min_bins_pass - 1]
    } else {
        f64::INFINITY
    };
    let fit = n_pass >= cfg.min_bins_pass;
    let (dv, sd) = if fit {
        // With every w = 1 these are Σ x / 2k and Σ (x − m)² / 2k, bit for bit.
        let sw = vals.iter().map(|(_, w)| w).sum::<f64>();
        let m = vals.iter().map(|(x, w)| w * x).sum::<f64>() / sw;
        let v = vals.iter().map(|(x, w)| w * (x - m) * (x - m)).sum::<f64>() / sw;
        (m, v.sqrt())
    } else {
        (f64::NAN, f64::NAN)
    };
    PairEstimate {
        dv_kms: dv,
        sigma_kms: sd,
        n_bins_pass: n_pass,
        fit,
        c_min,
        dsigma2_kms2: f64::NAN,
        dsigma2_err_kms2: f64::NAN,
        n_bins_width: 0,
        bins,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A bin with both estimates and error `sd` (NaN: none), not yet judged.
    fn bin(ab: f64, ba: f64, sd: f64) -> BinEstimate {
        BinEstimate {
            lo_aa: 0.0,
            hi_aa: 1.0,
            dv_ab_kms: Some(ab),
            dv_ba_kms: Some(ba),
            at_edge_ab: false,
            at_edge_ba: false,
            pass: false,
            c_min: 0.0,
            sd_kms: sd,
        }
    }

    #[test]
    fn criterion_and_combination_by_hand() {
        let mk = |ab: f64, ba: f64| bin(ab, ba, f64::NAN);
        let cfg = PairConfig::default();
        let bins = vec![
            mk(100.0, -98.0),
            mk(104.0, -100.0),
            mk(215.0, -185.0),
            mk(0.0, 50.0),
        ];
        let e = combine(bins, &cfg);
        assert_eq!(e.n_bins_pass, 2);
        assert!(e.fit);
        // passing values 100, 98, 104, 100: mean 100.5, population sd sqrt(4.75)
        assert!((e.dv_kms - 100.5).abs() < 1e-12);
        assert!((e.sigma_kms - 4.75f64.sqrt()).abs() < 1e-12);
        // c_mins: 2/10 = 0.2, 4/10.2 = 0.392, 30/20 = 1.5, 50/10 = 5 -> pair c_min = 4/10.2
        assert!((e.c_min - 4.0 / 10.2).abs() < 1e-12);
        let e2 = combine(
            e.bins.clone(),
            &PairConfig {
                crit_scale: 0.3,
                ..cfg.clone()
            },
        );
        assert!(!e2.fit && e2.n_bins_pass == 1 && e2.dv_kms.is_nan());
        let e3 = combine(
            e.bins,
            &PairConfig {
                crit_scale: 1.5,
                ..cfg
            },
        );
        assert_eq!(e3.n_bins_pass, 3);
    }

    #[test]
    fn information_weights_by_hand() {
        // Bins at 100 (both directions) with sd 1 and at 110 with sd 2: weights 1 and 1/4.
        let bins = vec![bin(100.0, -100.0, 1.0), bin(110.0, -110.0, 2.0)];
        let info = PairConfig {
            bin_weights: BinWeights::Information,
            ..PairConfig::default()
        };
        let e = combine(bins.clone(), &info);
        let m = (100.0 + 0.25 * 110.0) / 1.25;
        assert!((e.dv_kms - m).abs() < 1e-12, "{}", e.dv_kms);
        let v = (1.0 * (100.0 - m) * (100.0 - m) + 0.25 * (110.0 - m) * (110.0 - m)) / 1.25;
        assert!((e.sigma_kms - v.sqrt()).abs() < 1e-12);
        // Equal weights (the default): the paper's mean.
        let eq = combine(bins.clone(), &PairConfig::default());
        assert!((eq.dv_kms - 105.0).abs() < 1e-12 && (eq.sigma_kms - 5.0).abs() < 1e-12);
        // A passing bin without an error (NaN): equal weights for the pair.
        let mut nan = bins;
        nan[1].sd_kms = f64::NAN;
        let e = combine(nan, &info);
        assert!((e.dv_kms - 105.0).abs() < 1e-12);
    }
}
