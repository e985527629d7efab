//! Spatially coherent draws of the per-spaxel offsets η.
//!
//! The η_i (a spaxel's noise shared by all of its edges, and its systematic offset) are
//! drawn after the sampler (see [`super::Model::eta_posthoc`]) as η_i = ω_i ψ_i with ψ a
//! unit-variance field. With independent spectra ψ is white. In a real IFU cube it is not:
//! the cube's noise is correlated between spaxels (MaNGA: ρ(D) = exp(−(D/1.92)²/2), Westfall
//! et al. 2019 §6.2), so the noise offsets of nearby spaxels are correlated in the same way,
//! and so is the template-mismatch offset of spectra that look alike. Near the reference
//! spaxel this matters: v_i = w_i − η_i + η_ref, whose η part has variance
//! ω_i² + ω_ref² − 2 ρ(D) ω_i ω_ref, far less than ω_i² + ω_ref² within a few spaxels.
//!
//! ψ is white noise on the spaxel grid (padded by the kernel's reach) convolved with a
//! separable Gaussian kernel of sd ℓ/√2 spaxels whose squares sum to 1: a stationary field
//! of unit variance and correlation ρ(D) = exp(−D²/(2ℓ²)) (exact for the continuous
//! kernel; the sampled kernel's correlation is within 1% of it for ℓ ≥ 1.5).

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// A unit-variance Gaussian random field of correlation length ℓ, sampled at given nodes.
#[derive(Debug, Clone)]
pub struct CoherentField {
    /// One-dimensional kernel taps k_{−r..r}, Σ (k_i k_j)² = 1 over the 2-D product.
    taps: Vec<f64>,
    /// Padded grid width and height (nodes' bounding box + 2 r).
    nx: usize,
    ny: usize,
    /// Flat index into the padded grid of each node.
    cell: Vec<usize>,
}

impl CoherentField {
    /// The field of correlation length `length_spaxels` (ℓ > 0) at the positions `pos`
    /// (spaxels; rounded to the nearest grid point).
    pub fn new(pos: &[(f64, f64)], length_spaxels: f64) -> CoherentField {
        let sd = length_spaxels / std::f64::consts::SQRT_2;
        let r = (4.0 * sd).ceil().max(1.0) as usize;
        let mut taps: Vec<f64> = (0..=2 * r)
            .map(|i| {
                let d = i as f64 - r as f64;
                (-0.5 * d * d / (sd * sd)).exp()
            })
            .collect();
        let norm = taps.iter().map(|t| t * t).sum::<f64>().sqrt();
        taps.iter_mut().for_each(|t| *t /= norm);
        let round = |v: f64| v.round() as i64;
        let (x0, x1) = pos.iter().fold((i64::MAX, i64::MIN), |(a, b), p| {
            (a.min(round(p.0)), b.max(round(p.0)))
        });
        let (y0, y1) = pos.iter().fold((i64::MAX, i64::MIN), |(a, b), p| {
            (a.min(round(p.1)), b.max(round(p.1)))
        });
        let (nx, ny) = if pos.is_empty() {
            (2 * r + 1, 2 * r + 1)
        } else {
            (
                (x1 - x0) as usize + 1 + 2 * r,
                (y1 - y0) as usize + 1 + 2 * r,
            )
        };
        let cell = pos
            .iter()
            .map(|p| {
                let ix = (round(p.0) - x0) as usize + r;
                let iy = (round(p.1) - y0) as usize + r;
                iy * nx + ix
            })
            .collect();
        CoherentField { taps, nx, ny, cell }
    }

    /// One draw of ψ at the nodes.
    pub fn draw(&self, rng: &mut impl Rng) -> Vec<f64> {
        let (nx, ny) = (self.nx, self.ny);
        let r = self.taps.len() / 2;
        let white: Vec<f64> = (0..nx * ny).map(|_| StandardNormal.sample(rng)).collect();
        // Rows, then columns (only the interior, where every node lies).
        let mut rows = vec![0.0; nx * ny];
        for y in 0..ny {
            for x in r..nx - r {
                let mut s = 0.0;
                for (j, t) in self.taps.iter().enumerate() {
                    s += t * white[y * nx + x + j - r];
                }
                rows[y * nx + x] = s;
            }
        }
        self.cell
            .iter()
            .map(|&c| {
                let (x, y) = (c % nx, c / nx);
                self.taps
                    .iter()
                    .enumerate()
                    .map(|(j, t)| t * rows[(y + j - r) * nx + x])
                    .sum()
            })
            .collect()
    }

    /// The correlation of ψ between nodes `a` and `b` implied by the sampled kernel.
    pub fn correlation(&self, a: usize, b: usize) -> f64 {
        let nx = self.nx as i64;
        let (ca, cb) = (self.cell[a] as i64, self.cell[b] as i64);
        let (dx, dy) = ((cb % nx - ca % nx).abs(), (cb / nx - ca / nx).abs());
        let lag = |d: i64| -> f64 {
            let d = d as usize;
            if d >= self.taps.len() {
                return 0.0;
            }
            self.taps
                .iter()
                .zip(&self.taps[d..])
                .map(|(p, q)| p * q)
                .sum::<f64>()
                / self.taps.iter().map(|t| t * t).sum::<f64>()
        };
        lag(dx) * lag(dy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Unit variance and ρ(D) = exp(−D²/(2ℓ²)) between grid neighbours at D = 1, 2, 3
    /// (empirical over many draws, and from the kernel).
    #[test]
    fn unit_variance_and_gaussian_correlation() {
        let ell = 1.92;
        let pos: Vec<(f64, f64)> = (0..4)
            .map(|i| (i as f64, 0.0))
            .chain([(0.0, 2.0)])
            .collect();
        let f = CoherentField::new(&pos, ell);
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let n = 40_000;
        let (mut s2, mut c) = (vec![0.0; 5], vec![0.0; 5]);
        for _ in 0..n {
            let p = f.draw(&mut rng);
            for k in 0..5 {
                s2[k] += p[k] * p[k];
                c[k] += p[0] * p[k];
            }
        }
        for k in 0..5 {
            assert!(
                (s2[k] / n as f64 - 1.0).abs() < 0.03,
                "variance {k}: {}",
                s2[k] / n as f64
            );
        }
        for (k, d) in [(1, 1.0), (2, 2.0), (3, 3.0), (4, 2.0)] {
            let want = (-d * d / (2.0 * ell * ell)).exp();
            let emp = c[k] / n as f64;
            assert!((emp - want).abs() < 0.03, "D = {d}: {emp} against {want}");
            assert!(
                (f.correlation(0, k) - want).abs() < 0.01 * want.max(0.1),
                "kernel D = {d}"
            );
        }
    }
}
