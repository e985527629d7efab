//! Convergence diagnostics (Vehtari, Gelman, Simpson, Carpenter & Bürkner 2021, "Rank-
//! normalization, folding, and localization: an improved R̂"): rank-normalised split R̂
//! (the larger of the bulk and folded versions), bulk ESS (rank-normalised split chains),
//! tail ESS (the smaller ESS of the 5% and 95% quantile indicators), the ESS of the mean
//! and Monte Carlo standard errors. Autocorrelations by FFT, Geyer's initial monotone
//! sequence, as in Stan and ArviZ.

use std::sync::Arc;

use realfft::{ComplexToReal, RealFftPlanner, RealToComplex};
use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, Normal};

/// Diagnostics of one scalar quantity over all chains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ScalarDiagnostics {
    /// Rank-normalised split R̂ (max of bulk and folded). NaN for a constant quantity.
    pub rhat: f64,
    /// Bulk effective sample size.
    pub ess_bulk: f64,
    /// Tail effective sample size.
    pub ess_tail: f64,
    /// Effective sample size of the mean (for the Monte Carlo standard error).
    pub ess_mean: f64,
    /// Monte Carlo standard error of the mean: sd / sqrt(ess_mean).
    pub mcse_mean: f64,
}

/// Inverse standard normal CDF (statrs' `Normal::inverse_cdf`); −∞ at 0 and below, +∞ at 1
/// and above.
pub fn norm_ppf(p: f64) -> f64 {
    if p <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if p >= 1.0 {
        return f64::INFINITY;
    }
    Normal::standard().inverse_cdf(p)
}

/// Sample quantile (linear interpolation between order statistics, numpy's default) of
/// sorted values.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = (sorted.len() - 1) as f64 * q;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// Reusable FFT plans for chains of one length.
pub struct Diagnoser {
    n: usize,
    len: usize,
    fwd: Arc<dyn RealToComplex<f64>>,
    inv: Arc<dyn ComplexToReal<f64>>,
}

impl Diagnoser {
    /// Plans for split chains of `n` draws each.
    pub fn new(n: usize) -> Diagnoser {
        let len = (2 * n.max(1)).next_power_of_two();
        let mut planner = RealFftPlanner::<f64>::new();
        Diagnoser {
            n,
            len,
            fwd: planner.plan_fft_forward(len),
            inv: planner.plan_fft_inverse(len),
        }
    }

    /// Biased autocovariance of one chain at lags 0..n.
    fn autocov(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        let mean = x.iter().sum::<f64>() / n as f64;
        let mut buf = vec![0.0; self.len];
        for (b, v) in buf.iter_mut().zip(x) {
            *b = v - mean;
        }
        let mut spec = self.fwd.make_output_vec();
        self.fwd
            .process(&mut buf, &mut spec)
            .expect("fft sizes match");
        for c in spec.iter_mut() {
            *c = realfft::num_complex::Complex::new(c.norm_sqr(), 0.0);
        }
        let mut out = self.inv.make_output_vec();
        self.inv
            .process(&mut spec, &mut out)
            .expect("fft sizes match");
        let scale = 1.0 / (self.len as f64 * n as f64);
        out.truncate(n);
        out.iter_mut().for_each(|v| *v *= scale);
        out
    }

    /// ESS of split chains (each of length `self.n`), ArviZ's `_ess`.
    pub fn ess(&self, chains: &[Vec<f64>]) -> f64 {
        let m = chains.len();
        let n = self.n;
        if m == 0 || n < 4 {
            return f64::NAN;
        }
        let acov: Vec<Vec<f64>> = chains.iter().map(|c| self.autocov(c)).collect();
        let means: Vec<f64> = chains
            .iter()
            .map(|c| c.iter().sum::<f64>() / n as f64)
            .collect();
        let mean_var = acov
            .iter()
            .map(|a| a[0] * n as f64 / (n as f64 - 1.0))
            .sum::<f64>()
            / m as f64;
        let mut var_plus = mean_var * (n as f64 - 1.0) / n as f64;
        if m > 1 {
            let mm = means.iter().sum::<f64>() / m as f64;
            var_plus += means.iter().map(|x| (x - mm).powi(2)).sum::<f64>() / (m as f64 - 1.0);
        }
        if !(var_plus > 0.0) || !var_plus.is_finite() {
            return f64::NAN;
        }
        let acm = |t: usize| acov.iter().map(|a| a[t]).sum::<f64>() / m as f64;
        let mut rho = vec![0.0; n];
        let mut even = 1.0;
        rho[0] = 1.0;
        let mut odd = 1.0 - (mean_var - acm(1)) / var_plus;
        rho[1] = odd;
        let mut t = 1;
        while t < n - 3 && even + odd > 0.0 {
            even = 1.0 - (mean_var - acm(t + 1)) / var_plus;
            odd = 1.0 - (mean_var - acm(t + 2)) / var_plus;
            if even + odd >= 0.0 {
                rho[t + 1] = even;
                rho[t + 2] = odd;
            }
            t += 2;
        }
        let max_t = t - 2;
        if even > 0.0 && max_t + 1 < n {
            rho[max_t + 1] = even;
        }
        let mut t = 1;
        while t + 2 <= max_t {
            if rho[t + 1] + rho[t + 2] > rho[t - 1] + rho[t] {
                rho[t + 1] = (rho[t - 1] + rho[t]) / 2.0;
                rho[t + 2] = rho[t + 1];
            }
            t += 2;
        }
        let total = (m * n) as f64;
        let mut tau = -1.0 + 2.0 * rho[..=max_t].iter().sum::<f64>();
        if max_t + 1 < n {
            tau += rho[max_t + 1];
        }
        let tau = tau.max(1.0 / total.log10());
        total / tau
    }
}

fn rhat_basic(chains: &[Vec<f64>]) -> f64 {
    let m = chains.len();
    let n = chains.first().map_or(0, |c| c.len());
    if m < 2 || n < 2 {
        return f64::NAN;
    }
    let means: Vec<f64> = chains
        .iter()
        .map(|c| c.iter().sum::<f64>() / n as f64)
        .collect();
    let vars: Vec<f64> = chains
        .iter()
        .zip(&means)
        .map(|(c, mu)| c.iter().map(|x| (x - mu).powi(2)).sum::<f64>() / (n as f64 - 1.0))
        .collect();
    let mm = means.iter().sum::<f64>() / m as f64;
    let b = n as f64 * means.iter().map(|x| (x - mm).powi(2)).sum::<f64>() / (m as f64 - 1.0);
    let w = vars.iter().sum::<f64>() / m as f64;
    if !(w > 0.0) {
        return f64::NAN;
    }
    ((b / w + n as f64 - 1.0) / n as f64).sqrt()
}

/// Splits each chain into two halves (the middle draw dropped if odd).
pub fn split(chains: &[&[f64]]) -> Vec<Vec<f64>> {
    let mut out = Vec::with_capacity(2 * chains.len());
    for c in chains {
        let h = c.len() / 2;
        out.push(c[..h].to_vec());
        out.push(c[c.len() - h..].to_vec());
    }
    out
}

/// Normal scores of pooled ranks (average ranks for ties): Φ⁻¹((r − 3/8)/(S + 1/4)).
fn rank_normalize(chains: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let s: usize = chains.iter().map(|c| c.len()).sum();
    let mut all: Vec<(f64, usize)> = chains
        .iter()
        .flatten()
        .copied()
        .enumerate()
        .map(|(i, x)| (x, i))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut ranks = vec![0.0; s];
    let mut i = 0;
    while i < s {
        let mut j = i;
        while j + 1 < s && all[j + 1].0 == all[i].0 {
            j += 1;
        }
        let r = (i + j) as f64 / 2.0 + 1.0;
        for k in i..=j {
            ranks[all[k].1] = r;
        }
        i = j + 1;
    }
    let mut out = Vec::with_capacity(chains.len());
    let mut off = 0;
    for c in chains {
        out.push(
            ranks[off..off + c.len()]
                .iter()
                .map(|&r| norm_ppf((r - 0.375) / (s as f64 + 0.25)))
                .collect(),
        );
        off += c.len();
    }
    out
}

impl Diagnoser {
    /// All diagnostics of one quantity; `chains[c]` holds chain c's draws (equal lengths,
    /// `2 * self.n` or `2 * self.n + 1` each).
    pub fn scalar(&self, chains: &[&[f64]]) -> ScalarDiagnostics {
        let nan = ScalarDiagnostics {
            rhat: f64::NAN,
            ess_bulk: f64::NAN,
            ess_tail: f64::NAN,
            ess_mean: f64::NAN,
            mcse_mean: f64::NAN,
        };
        let all: Vec<f64> = chains.iter().flat_map(|c| c.iter().copied()).collect();
        if all.is_empty() || all.iter().any(|x| !x.is_finite()) {
            return nan;
        }
        let mut sorted = all.clone();
        sorted.sort_by(f64::total_cmp);
        if sorted[0] == sorted[sorted.len() - 1] {
            return nan;
        }
        let sp = split(chains);
        let z = rank_normalize(&sp);
        let med = quantile_sorted(&sorted, 0.5);
        let folded: Vec<Vec<f64>> = sp
            .iter()
            .map(|c| c.iter().map(|x| (x - med).abs()).collect())
            .collect();
        let zf = rank_normalize(&folded);
        let rhat = rhat_basic(&z).max(rhat_basic(&zf));
        let ess_bulk = self.ess(&z);
        let (q05, q95) = (
            quantile_sorted(&sorted, 0.05),
            quantile_sorted(&sorted, 0.95),
        );
        let ind = |q: f64| -> Vec<Vec<f64>> {
            sp.iter()
                .map(|c| c.iter().map(|&x| if x <= q { 1.0 } else { 0.0 }).collect())
                .collect()
        };
        let ess_tail = self.ess(&ind(q05)).min(self.ess(&ind(q95)));
        let ess_mean = self.ess(&sp);
        let n = all.len() as f64;
        let mean = all.iter().sum::<f64>() / n;
        let sd = (all.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        ScalarDiagnostics {
            rhat,
            ess_bulk,
            ess_tail,
            ess_mean,
            mcse_mean: sd / ess_mean.sqrt(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn norm_ppf_matches_reference_values() {
        // scipy.stats.norm.ppf
        for (p, z) in [
            (0.5, 0.0),
            (0.975, 1.959963984540054),
            (0.84134474606854293, 1.0),
            (1e-10, -6.361340902404056),
        ] {
            assert!((norm_ppf(p) - z).abs() < 1e-9, "{p}: {}", norm_ppf(p));
            assert!((norm_ppf(1.0 - p) + z).abs() < 1e-6, "{p}");
        }
        assert_eq!(norm_ppf(0.0), f64::NEG_INFINITY);
        assert_eq!(norm_ppf(1.0), f64::INFINITY);
    }
}
