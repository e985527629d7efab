//! The spatial correlation of a cube's noise measured from its own spectra, for cubes that
//! carry no DRP correlation table ([`super::correlation`]).
//!
//! Two spaxels of one galaxy have nearly the same spectrum, so their fluxes correlate whatever
//! their noise does. What is compared is each spectrum's pixel-to-pixel residual: the flux
//! minus its running mean over [`HALF_WINDOW`] pixels either side, in units of its own noise
//! (`√ivar`). The continuum and broad features leave nothing in it; narrow absorption lines,
//! which neighbours share, leave a little, small against the noise in the spaxels used (median
//! S/N per pixel within [`SNR_RANGE`]); emission and sky lines, strong enough to matter, are
//! clipped (|residual| > [`CLIP_SIGMA`]). The measured correlation is the median Pearson ρ of the residuals of adjacent
//! spaxels (D = 1, along x and along y) minus the same at D = [`FAR_DISTANCE`], where MaNGA's
//! noise correlation is 0.008 (Westfall et al. 2019, §6.2) and what remains is the spectra's
//! own shared structure. MaNGA's ρ(1) is 0.87; spaxels with independent noise give 0.
//!
//! Measured (`velmap info CUBE` prints it for a cube without a table): 0.81-0.86 on the five
//! realistic mock configurations written without their `RCORREL` table (their noise has ρ(1) =
//! 0.87; `tests/noise_measure.rs` checks 0.84 on a small realistic-disc), 0.00-0.01 on the
//! paper-2d mock and on realistic-disc with its noise made independent (gas, sky residuals and
//! gradients kept). [`super::correlation::RHO_CORRELATED`] separates the two. It costs under
//! 0.1 s on a MaNGA cube, and is made on reading only for cubes without a table.

use super::Cube;
use rayon::prelude::*;

/// Half-width of the running mean the residual is taken from, pixels (7 pixels in all, about
/// 480 km/s on a MaNGA grid: wider than the instrument's line width, narrow against the
/// continuum).
pub const HALF_WINDOW: usize = 3;
/// Residuals beyond this many σ are left out (emission lines, sky-line residuals, cosmic rays).
pub const CLIP_SIGMA: f64 = 4.0;
/// The median S/N per pixel of the spaxels used, `[lo, hi]`: noise-dominated residuals.
pub const SNR_RANGE: (f64, f64) = (1.0, 10.0);
/// The distance of the reference pairs, spaxels: beyond MaNGA's correlation length.
pub const FAR_DISTANCE: usize = 6;
/// Pixels good in both spectra that a pair needs.
pub const MIN_PIXELS: usize = 500;
/// Pairs at each distance the measurement needs; fewer and it reports nothing.
pub const MIN_PAIRS: usize = 20;
/// Pairs at each distance it uses at most (spread over the grid; the median of 400 ρ is
/// known to about ±0.01, and the measurement stays below 0.1 s on a MaNGA cube).
pub const MAX_PAIRS: usize = 400;

/// The noise correlation of adjacent spaxels measured from the spectra.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredCorrelation {
    /// ρ at D = 1 minus ρ at D = [`FAR_DISTANCE`] (dimensionless).
    pub adjacent_rho: f64,
    /// Adjacent pairs it was measured from.
    pub n_pairs: usize,
}

/// Whether spaxel `i` is noise-dominated: its median S/N per pixel within [`SNR_RANGE`], with
/// at least [`MIN_PIXELS`] good pixels.
fn faint(cube: &Cube, i: usize) -> bool {
    let (f, v, g) = (cube.flux_of(i), cube.ivar_of(i), cube.good_of(i));
    let mut snr: Vec<f64> = (0..f.len())
        .filter(|&k| g[k])
        .map(|k| f[k] as f64 * (v[k] as f64).sqrt())
        .collect();
    if snr.len() < MIN_PIXELS {
        return false;
    }
    let mid = snr.len() / 2;
    let m = *snr.select_nth_unstable_by(mid, f64::total_cmp).1;
    (SNR_RANGE.0..=SNR_RANGE.1).contains(&m)
}

/// The standardised residual of spaxel `i`, NaN where a pixel is bad or clipped.
fn residual(cube: &Cube, i: usize) -> Vec<f32> {
    let (f, v, g) = (cube.flux_of(i), cube.ivar_of(i), cube.good_of(i));
    let n = f.len();
    // Running sums of the good pixels' flux and count.
    let mut sum = vec![0.0f64; n + 1];
    let mut cnt = vec![0usize; n + 1];
    for k in 0..n {
        sum[k + 1] = sum[k] + if g[k] { f[k] as f64 } else { 0.0 };
        cnt[k + 1] = cnt[k] + g[k] as usize;
    }
    (0..n)
        .map(|k| {
            let (lo, hi) = (k.saturating_sub(HALF_WINDOW), (k + HALF_WINDOW + 1).min(n));
            let c = cnt[hi] - cnt[lo];
            if !g[k] || c < HALF_WINDOW + 1 {
                return f32::NAN;
            }
            let r = (f[k] as f64 - (sum[hi] - sum[lo]) / c as f64) * (v[k] as f64).sqrt();
            if r.abs() <= CLIP_SIGMA {
                r as f32
            } else {
                f32::NAN
            }
        })
        .collect()
}

/// Pearson ρ of two residuals over the pixels both have, if there are enough.
fn pearson(a: &[f32], b: &[f32]) -> Option<f64> {
    let (mut n, mut sa, mut sb, mut saa, mut sbb, mut sab) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (x, y) in a.iter().zip(b) {
        if x.is_finite() && y.is_finite() {
            let (x, y) = (*x as f64, *y as f64);
            n += 1;
            sa += x;
            sb += y;
            saa += x * x;
            sbb += y * y;
            sab += x * y;
        }
    }
    if n < MIN_PIXELS {
        return None;
    }
    let nf = n as f64;
    let va = saa - sa * sa / nf;
    let vb = sbb - sb * sb / nf;
    (va > 0.0 && vb > 0.0).then(|| (sab - sa * sb / nf) / (va * vb).sqrt())
}

fn median(mut x: Vec<f64>) -> f64 {
    let mid = x.len() / 2;
    *x.select_nth_unstable_by(mid, f64::total_cmp).1
}

/// The pairs of faint spaxels `d` apart along x and along y, at most [`MAX_PAIRS`] of them
/// spread evenly over the grid.
fn pairs_at(cube: &Cube, faint: &[bool], d: usize) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    for y in 0..cube.ny {
        for x in 0..cube.nx {
            let a = cube.index(x, y);
            if !faint[a] {
                continue;
            }
            if x + d < cube.nx && faint[cube.index(x + d, y)] {
                pairs.push((a, cube.index(x + d, y)));
            }
            if y + d < cube.ny && faint[cube.index(x, y + d)] {
                pairs.push((a, cube.index(x, y + d)));
            }
        }
    }
    let step = pairs.len().div_ceil(MAX_PAIRS).max(1);
    pairs.into_iter().step_by(step).collect()
}

/// The noise correlation of adjacent spaxels of `cube`, measured from its spectra (module
/// docs); `None` when fewer than [`MIN_PAIRS`] pairs at either distance qualify (a single
/// spectrum, a file of unrelated spectra, a cube without faint spaxels).
pub fn measure(cube: &Cube) -> Option<MeasuredCorrelation> {
    if cube.nx < 2 || cube.ny < 2 {
        return None;
    }
    let faint: Vec<bool> = (0..cube.nspaxels())
        .into_par_iter()
        .map(|i| faint(cube, i))
        .collect();
    let near = pairs_at(cube, &faint, 1);
    let far = pairs_at(cube, &faint, FAR_DISTANCE);
    if near.len() < MIN_PAIRS || far.len() < MIN_PAIRS {
        return None;
    }
    let mut used = vec![false; cube.nspaxels()];
    for &(a, b) in near.iter().chain(&far) {
        used[a] = true;
        used[b] = true;
    }
    let res: Vec<Option<Vec<f32>>> = (0..cube.nspaxels())
        .into_par_iter()
        .map(|i| used[i].then(|| residual(cube, i)))
        .collect();
    let rho = |pairs: &[(usize, usize)]| -> Vec<f64> {
        pairs
            .par_iter()
            .filter_map(|&(a, b)| match (&res[a], &res[b]) {
                (Some(ra), Some(rb)) => pearson(ra, rb),
                _ => None,
            })
            .collect()
    };
    let (near, far) = (rho(&near), rho(&far));
    if near.len() < MIN_PAIRS || far.len() < MIN_PAIRS {
        return None;
    }
    let n_pairs = near.len();
    Some(MeasuredCorrelation {
        adjacent_rho: median(near) - median(far),
        n_pairs,
    })
}
