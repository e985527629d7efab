//! The bins of a pair weighted by their information (`--bin-weights information`) against
//! the paper's equal mean (docs/method.md, "Bins weighted by their information").
//!
//! Two spectra of one bundled MaStar SSP with σ = 100 km/s LOSVDs, the second shifted by the
//! mock's rotation, with independent noise at S/N 12 per pixel, in one case the reddest
//! quarter of the spectrum 4× noisier (its ivar saying so, as a spectrum's own ivar does).
//! Over the realisations each bin's Cramér-Rao error `sd_kms` sees the noisier bin (unknown,
//! or well above the others'), the pair's bound stays below its error, and the weighted mean
//! is no worse than the equal one. (It is not better here either: the criterion already
//! drops the noisy bin in three pairs of four, and the estimator's own scatter, about 2.3×
//! the bound in every bin, is not shared by the bins in proportion to their bounds. Its gain
//! is on realistic cubes, docs/method.md.)
mod common;

use common::spectra::{gaussian_pair, Lcg};
use velmap::smooth::SmoothConfig;
use velmap::spectrum::lines::{LineMask, LineMaskConfig};
use velmap::xcorr::{estimate_pair, prepare, BinWeights, PairConfig};

const SNR: f64 = 12.0;
const REALISATIONS: usize = 60;

/// Per realisation: (error with information weights, error with equal weights, each bin's
/// `sd_kms`), for noise `noise_factor(λ)` times the base σ.
fn run(noise_factor: &dyn Fn(f64) -> f64, seed: u64) -> (f64, Vec<(f64, f64, Vec<f64>)>) {
    let (clean, truth, redshift) = gaussian_pair(100.0);
    let mask = LineMask::with_config(redshift, &LineMaskConfig::default());
    let smooth = SmoothConfig::default();
    let info = PairConfig {
        bin_weights: BinWeights::Information,
        ..PairConfig::default()
    };
    let equal = PairConfig::default();
    assert_eq!(equal.bin_weights, BinWeights::Equal);
    let mut rng = Lcg(seed);
    let mut out = Vec::new();
    for _ in 0..REALISATIONS {
        let noisy: Vec<_> = clean
            .iter()
            .map(|s| {
                let mut f = s.flux.clone();
                f.sort_by(f64::total_cmp);
                let base = f[f.len() / 2] / SNR;
                let mut s = s.clone();
                for ((f, iv), &w) in s.flux.iter_mut().zip(s.ivar.iter_mut()).zip(&s.wave_aa) {
                    let sg = base * noise_factor(w);
                    *f += sg * rng.gauss();
                    *iv = 1.0 / (sg * sg);
                }
                s
            })
            .collect();
        let a = prepare(&noisy[0], &smooth, &mask).unwrap();
        let b = prepare(&noisy[1], &smooth, &mask).unwrap();
        let (ei, ee) = (estimate_pair(&a, &b, &info), estimate_pair(&a, &b, &equal));
        if ei.fit && ee.fit {
            let sd = ei.bins.iter().map(|b| b.sd_kms).collect();
            out.push((ei.dv_kms - truth, ee.dv_kms - truth, sd));
        }
    }
    assert!(
        out.len() >= REALISATIONS * 3 / 4,
        "only {} of {REALISATIONS} pairs fit",
        out.len()
    );
    (truth, out)
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = v.collect();
    (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The pair's Cramér-Rao error from its bins' (1/√Σ 1/sd² over those with one), median over
/// realisations.
fn bound(out: &[(f64, f64, Vec<f64>)]) -> f64 {
    median(
        out.iter()
            .map(|o| {
                1.0 / o
                    .2
                    .iter()
                    .filter(|s| s.is_finite())
                    .map(|s| 1.0 / (s * s))
                    .sum::<f64>()
                    .sqrt()
            })
            .collect(),
    )
}

#[test]
fn a_noisier_bin_is_seen_and_the_weighted_mean_is_no_worse() {
    // The reddest quarter of the pair's common range (B frame, bins of equal pixel count
    // from 3622 to the 7700 Å cut: the last bin starts near 6400 Å).
    let red = |w: f64| if w > 6500.0 { 4.0 } else { 1.0 };
    let (truth, out) = run(&red, 20261224);
    assert!(
        truth.abs() > 100.0,
        "the pair's true difference is {truth} km/s"
    );
    // The quiet bins' errors are known in most pairs (at S/N 12 with 100 km/s lines the
    // debiased information of bin 2, 5280-6376 Å, is itself noisy: known in 47 of 60); the
    // noisy bin's is unknown (its slopes no larger than its noise's) or well above theirs.
    let known = |j: usize| out.iter().filter(|o| o.2[j].is_finite()).count();
    for j in 0..3 {
        assert!(
            known(j) * 3 >= out.len() * 2,
            "quiet bin {j} has an error in only {} of {} pairs",
            known(j),
            out.len()
        );
    }
    let quiet: Vec<f64> = (0..3)
        .map(|j| {
            median(
                out.iter()
                    .map(|o| o.2[j])
                    .filter(|s| s.is_finite())
                    .collect(),
            )
        })
        .collect();
    let low = quiet.iter().cloned().fold(f64::INFINITY, f64::min);
    let seen = out
        .iter()
        .filter(|o| !o.2[3].is_finite() || o.2[3] > 2.5 * low)
        .count();
    let (ri, re) = (rms(out.iter().map(|o| o.0)), rms(out.iter().map(|o| o.1)));
    println!(
        "quiet bins' sd known in {}/{}/{} pairs, median {:.1} {:.1} {:.1} km/s; noisy bin unknown or > 2.5x in {seen} of {} pairs; pair bound {:.1}; rms error: information {ri:.2}, equal {re:.2} km/s",
        known(0),
        known(1),
        known(2),
        quiet[0],
        quiet[1],
        quiet[2],
        out.len(),
        bound(&out),
    );
    assert!(
        seen * 4 >= out.len() * 3,
        "the 4x noisier bin stands out in only {seen} of {} pairs",
        out.len()
    );
    assert!(
        bound(&out) < ri,
        "the bound {:.1} km/s is above the error {ri:.1}",
        bound(&out)
    );
    assert!(
        ri < 1.15 * re,
        "information weights: rms {ri:.2} km/s against equal {re:.2}"
    );
}

#[test]
fn with_the_same_noise_everywhere_the_weighted_mean_is_no_worse() {
    let (_, out) = run(&|_| 1.0, 7);
    let (ri, re) = (rms(out.iter().map(|o| o.0)), rms(out.iter().map(|o| o.1)));
    println!(
        "pair bound {:.1} km/s; rms error: information {ri:.2}, equal {re:.2} km/s over {} pairs",
        bound(&out),
        out.len()
    );
    assert!(bound(&out) < ri);
    assert!(
        ri < 1.1 * re,
        "information weights: rms {ri:.2} km/s against equal {re:.2}"
    );
}
