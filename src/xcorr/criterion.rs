//! The symmetry criterion of one bin (paper eq. 2) and the cross-bin consistency check.
//!
//! Bin j passes at scale c when `|dv_ab + dv_ba| ≤ c · max(0.05 |dv_ab − dv_ba|, 10 km/s)`,
//! i.e. when `c ≥ c_min,j = |dv_ab + dv_ba| / max(0.05 |dv_ab − dv_ba|, 10 km/s)` (∞ when a
//! direction has no value). With a search centre `center_kms` ≠ 0 (absolute redshifts) the
//! criterion is applied to the estimates relative to it, `dv_ab − center` and
//! `dv_ba + center`, so that its 5 % term is 5 % of the velocity offset found, not of 2 cz.
//!
//! A passing bin whose estimate (dv_ab − dv_ba)/2 lies more than `consistency_kms` (150 km/s)
//! from the median of the passing bins' estimates then fails too (cross-bin consistency, not
//! in the paper: it rejects wrong peaks that both directions find).

use super::BinEstimate;

/// `c_min` of one bin: |a + b| / max(frac |a − b|, floor). ∞ if a value is missing.
pub fn bin_c_min(dv_ab: Option<f64>, dv_ba: Option<f64>, frac: f64, floor_kms: f64) -> f64 {
    match (dv_ab, dv_ba) {
        (Some(a), Some(b)) => {
            let den = (frac * (a - b).abs()).max(floor_kms);
            let s = (a + b).abs();
            if den > 0.0 {
                s / den
            } else if s == 0.0 {
                0.0
            } else {
                f64::INFINITY
            }
        }
        _ => f64::INFINITY,
    }
}

/// The cross-bin consistency check ([`PairConfig::consistency_kms`](super::PairConfig::consistency_kms)): every passing bin whose
/// estimate (dv_ab − dv_ba)/2 is farther than `tol_kms` from the median of the passing bins'
/// estimates (the mean of the middle two for an even count) is set to fail.
pub fn consistency(bins: &mut [BinEstimate], tol_kms: f64) {
    let est =
        |b: &BinEstimate| 0.5 * (b.dv_ab_kms.unwrap_or(f64::NAN) - b.dv_ba_kms.unwrap_or(f64::NAN));
    let mut m: Vec<f64> = bins.iter().filter(|b| b.pass).map(est).collect();
    if m.is_empty() {
        return;
    }
    m.sort_by(f64::total_cmp);
    let k = m.len();
    let med = if k % 2 == 1 {
        m[k / 2]
    } else {
        0.5 * (m[k / 2 - 1] + m[k / 2])
    };
    for b in bins.iter_mut().filter(|b| b.pass) {
        if !((est(b) - med).abs() <= tol_kms) {
            b.pass = false;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c_min_by_hand() {
        // sum 4, diff 100 -> max(5, 10) = 10 -> c_min 0.4
        assert!((bin_c_min(Some(52.0), Some(-48.0), 0.05, 10.0) - 0.4).abs() < 1e-12);
        // sum 30, diff 400 -> max(20, 10) = 20 -> 1.5
        assert!((bin_c_min(Some(215.0), Some(-185.0), 0.05, 10.0) - 1.5).abs() < 1e-12);
        assert!(bin_c_min(None, Some(1.0), 0.05, 10.0).is_infinite());
    }
}
