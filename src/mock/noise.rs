//! Setting the Gaussian noise level of a mock spectrum from its target S/N.
//!
//! S/N is DER_SNR (Stoehr et al. 2008) as [`crate::spectrum::snr::der_snr`] computes it:
//! median(F) over the good pixels / (0.6052697 median |2F_i − F_{i−2} − F_{i+2}|) over the
//! triplets of good pixels on the pixel grid. For white noise of sigma on a featureless spectrum
//! that is median(F) / sigma, but a real template is neither featureless nor symmetric:
//! - its own structure on a few-pixel scale counts as noise (the noiseless MaStar A09 SSP alone
//!   has DER_SNR ≈ 60), so sigma = median / target gives too low an S/N at high S/N;
//! - its flux distribution is skewed (absorption lines, a sloped continuum), so as noise grows
//!   the median of the noisy flux moves towards the mean (by 8% at S/N 2 for A09).
//!
//! [`sigma_for_der_snr`] makes the *expected measured* S/N equal the target: with d_i the noiseless
//! second differences and z ~ N(0, 1), the DER noise is 0.6052697 × m where m solves
//! mean_i P(|d_i + sqrt(6) sigma z| ≤ m) = 1/2 (2n_i − n_{i−2} − n_{i+2} has variance 6 sigma²),
//! and the signal is M solving mean_i P(f_i + sigma z ≤ M) = 1/2; sigma is found so that
//! M / (0.6052697 m) = target.

use crate::spectrum::snr::DER_SNR_FACTOR as DER_SNR_CONST;
use statrs::function::erf::erfc;

/// Good pixels, as DER_SNR's signal sees them.
fn compact(flux: &[f64], good: &[bool]) -> Vec<f64> {
    flux.iter()
        .zip(good)
        .filter(|(f, g)| **g && f.is_finite())
        .map(|(f, _)| *f)
        .collect()
}

/// |2F_i − F_{i−2} − F_{i+2}| over the triplets of good pixels, as DER_SNR's noise sees them.
fn second_differences(flux: &[f64], good: &[bool]) -> Vec<f64> {
    let ok = |i: usize| good[i] && flux[i].is_finite();
    (2..flux.len().saturating_sub(2))
        .filter(|&i| ok(i - 2) && ok(i) && ok(i + 2))
        .map(|i| (2.0 * flux[i] - flux[i - 2] - flux[i + 2]).abs())
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// `NQ` evenly spaced quantiles of the sorted values `v` (all of them when there are fewer):
/// they represent the distribution well enough for the smooth mixtures below (<< 0.1% in sigma).
fn quantiles(v: &[f64], nq: usize) -> Vec<f64> {
    if v.len() <= nq {
        return v.to_vec();
    }
    (0..nq)
        .map(|k| v[((k as f64 + 0.5) * v.len() as f64 / nq as f64) as usize])
        .collect()
}

fn phi(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

/// Bisection for the root of a decreasing function `g` on `[lo, hi]` (`g(lo) > 0 > g(hi)`).
fn bisect(mut lo: f64, mut hi: f64, g: impl Fn(f64) -> f64) -> f64 {
    for _ in 0..32 {
        let mid = 0.5 * (lo + hi);
        if g(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Median of the distribution of `f + sigma z` with `f` uniform over the values `fq`.
fn noisy_median(fq: &[f64], sigma: f64) -> f64 {
    let (lo, hi) = (fq[0] - 10.0 * sigma, fq[fq.len() - 1] + 10.0 * sigma);
    let n = fq.len() as f64;
    // mean_i Phi((M - f_i) / sigma) rises with M: bisect its complement.
    bisect(lo, hi, |m| {
        0.5 - fq.iter().map(|&f| phi((m - f) / sigma)).sum::<f64>() / n
    })
}

/// The sigma whose expected DER noise, median |d_i + sqrt(6) sigma z| times the DER factor,
/// equals `noise` (the |d_i| given by their quantiles `dq`, with median below `noise`).
fn sigma_for_der_noise(dq: &[f64], noise: f64) -> f64 {
    let m = noise / DER_SNR_CONST;
    let n = dq.len() as f64;
    let g = |ln_sigma: f64| {
        let s = 6f64.sqrt() * ln_sigma.exp();
        dq.iter()
            .map(|&di| phi((m - di) / s) - phi((-m - di) / s))
            .sum::<f64>()
            / n
            - 0.5
    };
    bisect((1e-6 * m).ln(), (10.0 * m).ln(), g).exp()
}

/// The sigma (flux units) of white Gaussian noise that gives `flux` (noiseless) an expected
/// DER_SNR of `snr` over its `good` pixels: both the signal (the median of the *noisy* flux,
/// which moves towards the mean as noise grows on a skewed spectrum) and the noise (the median
/// second difference) are taken as expectations over the noise. Solved by fixed-point iteration
/// on the signal. `Err(max_snr)` when the target is above the noiseless spectrum's own DER_SNR,
/// which no added noise can reach.
pub fn sigma_for_der_snr(flux: &[f64], good: &[bool], snr: f64) -> Result<f64, f64> {
    let mut f = compact(flux, good);
    let mut d = second_differences(flux, good);
    if f.len() < 8 || d.len() < 4 {
        return Err(0.0);
    }
    f.sort_by(f64::total_cmp);
    d.sort_by(f64::total_cmp);
    let med = median(f.clone());
    let own = median(d.clone());
    if !(own * DER_SNR_CONST * snr < med) {
        return Err(med / (DER_SNR_CONST * own));
    }
    const NQ: usize = 256;
    let (fq, dq) = (quantiles(&f, NQ), quantiles(&d, NQ));
    let mut signal = med;
    let mut sigma = sigma_for_der_noise(&dq, signal / snr);
    for _ in 0..4 {
        signal = noisy_median(&fq, sigma);
        if !(own * DER_SNR_CONST * snr < signal) {
            return Err(signal / (DER_SNR_CONST * own));
        }
        sigma = sigma_for_der_noise(&dq, signal / snr);
    }
    Ok(sigma)
}

/// sigma = median(flux) / snr over the good pixels (the "median" calibration).
pub fn sigma_for_median_snr(flux: &[f64], good: &[bool], snr: f64) -> f64 {
    median(compact(flux, good)) / snr
}
