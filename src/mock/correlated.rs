//! Spatially correlated noise, as in MaNGA's datacubes.
//!
//! MaNGA cubes are built from dithered fibre exposures by a Gaussian-weighted reconstruction, so
//! neighbouring spaxels share photons: their noise is correlated with, empirically,
//! `rho(D) = exp(-(D / L)^2 / 2)` at a spaxel distance D, `L = 1.92` spaxels (Westfall et al.
//! 2019, AJ 158, 231, §6.2: rho = 0.87 at D = 1, 0.58 at 2, 0.30 at 3). The cube's IVAR gives
//! the per-spaxel variance only.
//!
//! A mock makes it by convolving independent per-spaxel white noise `z_j` (each spaxel's own
//! random stream) with a Gaussian spatial kernel of standard deviation `L / sqrt(2)` (two such
//! kernels convolve to one of standard deviation L, hence the target rho on an infinite grid),
//! over the spaxels with data within `4 L / sqrt(2)`, and renormalising so that every spaxel
//! keeps unit variance (also near the footprint's edge and dead fibres, where fewer spaxels
//! contribute):
//!
//! ```text
//! n_i = sum_j K(D_ij) z_j / sqrt(sum_j K(D_ij)^2),   K(D) = exp(-D^2 / L^2).
//! ```
//!
//! The noise stays white along the wavelength axis (so DER_SNR is unchanged). The sums run in a
//! fixed order per output spaxel, so the result does not depend on the thread count.

use crate::cube::correlation::{CorrelationPair, CorrelationTable};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// The smallest correlation a mock's `RCORREL` table lists (dimensionless): 1e-3, reached at
/// 3.7 L (7.1 spaxels for L = 1.92), beyond the distances the reader fits (6 spaxels).
pub const TABLE_CUTOFF: f64 = 1e-3;

/// The wavelength whose channel a mock's `RCORREL` names in `BBINDEX`, Angstrom: the SDSS r
/// band's effective wavelength, 6231 Å (Fukugita et al. 1996). The noise correlation of a mock
/// is the same at every wavelength.
pub const R_BAND_AA: f64 = 6231.0;

/// The `[noise_correlation]` section of a mock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseCorrelation {
    /// Correlation length L of `rho(D) = exp(-(D / L)^2 / 2)`, spaxels (MaNGA: 1.92, Westfall
    /// et al. 2019). No default (the section is off when absent).
    pub length_spaxels: f64,
}

impl NoiseCorrelation {
    /// The correlation between two spaxels `d_spaxels` apart on an infinite grid.
    pub fn rho(&self, d_spaxels: f64) -> f64 {
        (-0.5 * (d_spaxels / self.length_spaxels).powi(2)).exp()
    }

    /// Check the value; a sentence naming the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.length_spaxels.is_finite()
            && self.length_spaxels > 0.0
            && self.length_spaxels <= 10.0)
        {
            return Err(format!(
                "noise_correlation.length_spaxels must be in (0, 10] spaxels, not {}",
                self.length_spaxels
            ));
        }
        Ok(())
    }

    /// Correlate `white` (one unit-variance vector per spaxel, flat index `y * nx + x`, empty for
    /// spaxels without data; all non-empty vectors of one length) over the `nx × ny` grid.
    /// Returns the correlated vectors (empty where `white` is).
    pub fn correlate(&self, white: &[Vec<f64>], nx: usize, ny: usize) -> Vec<Vec<f64>> {
        assert_eq!(white.len(), nx * ny, "one noise vector per spaxel");
        let taps = self.taps();
        (0..nx * ny)
            .into_par_iter()
            .map(|i| {
                if white[i].is_empty() {
                    return Vec::new();
                }
                let (x, y) = ((i % nx) as i64, (i / nx) as i64);
                let mut out = vec![0.0; white[i].len()];
                let mut norm = 0.0;
                for &(dx, dy, w) in &taps {
                    let (u, v) = (x + dx, y + dy);
                    if u < 0 || v < 0 || u >= nx as i64 || v >= ny as i64 {
                        continue;
                    }
                    let src = &white[v as usize * nx + u as usize];
                    if src.is_empty() {
                        continue;
                    }
                    norm += w * w;
                    out.iter_mut().zip(src).for_each(|(o, z)| *o += w * z);
                }
                let scale = 1.0 / norm.sqrt();
                out.iter_mut().for_each(|o| *o *= scale);
                out
            })
            .collect()
    }

    /// The kernel's offsets within [`Self::reach`], in a fixed order, with their weights
    /// `K(D) = exp(-D^2 / L^2)`.
    fn taps(&self) -> Vec<(i64, i64, f64)> {
        let s2 = self.length_spaxels * self.length_spaxels;
        let reach = self.reach();
        let mut taps: Vec<(i64, i64, f64)> = Vec::new();
        for dy in -reach..=reach {
            for dx in -reach..=reach {
                let d2 = (dx * dx + dy * dy) as f64;
                if d2 <= (reach * reach) as f64 {
                    taps.push((dx, dy, (-d2 / s2).exp()));
                }
            }
        }
        taps
    }

    /// The kernel's reach, `4 L / sqrt(2)` rounded up, spaxels.
    fn reach(&self) -> i64 {
        (4.0 * self.length_spaxels / std::f64::consts::SQRT_2).ceil() as i64
    }

    /// The exact correlation that [`Self::correlate`] gives the noise of every two spaxels with
    /// data (`has_data`, flat index `y * nx + x`) at each wavelength, also near the footprint's
    /// edge and dead fibres: `rho_ij = sum_k a_ik a_jk`, with `a_ik = K(D_ik) / sqrt(sum_k
    /// K(D_ik)^2)` the normalised weight of spaxel k in spaxel i. The pairs with `rho >= cutoff`
    /// (the diagonal, rho = 1, included) as a DRP correlation table of channel `bbindex`: the
    /// upper triangle in x-major order, as the DRP writes it.
    pub fn table(
        &self,
        has_data: &[bool],
        nx: usize,
        ny: usize,
        cutoff: f64,
        bbindex: usize,
    ) -> CorrelationTable {
        assert_eq!(has_data.len(), nx * ny, "one flag per spaxel");
        let taps = self.taps();
        let reach = self.reach();
        let side = (2 * reach + 1) as usize;
        let inside = |u: i64, v: i64| {
            u >= 0
                && v >= 0
                && u < nx as i64
                && v < ny as i64
                && has_data[v as usize * nx + u as usize]
        };
        // Per spaxel with data, its normalised weights on the (2 reach + 1)^2 patch around it.
        let weights: Vec<Vec<f64>> = (0..nx * ny)
            .into_par_iter()
            .map(|i| {
                if !has_data[i] {
                    return Vec::new();
                }
                let (x, y) = ((i % nx) as i64, (i / nx) as i64);
                let mut w = vec![0.0; side * side];
                let mut norm = 0.0;
                for &(dx, dy, k) in &taps {
                    if inside(x + dx, y + dy) {
                        w[(dy + reach) as usize * side + (dx + reach) as usize] = k;
                        norm += k * k;
                    }
                }
                let scale = 1.0 / norm.sqrt();
                w.iter_mut().for_each(|v| *v *= scale);
                w
            })
            .collect();
        // Spaxels in x-major order (the DRP's flattening), each with the later ones it overlaps.
        let order: Vec<usize> = (0..nx)
            .flat_map(|x| (0..ny).map(move |y| y * nx + x))
            .collect();
        let pairs: Vec<CorrelationPair> = order
            .par_iter()
            .flat_map_iter(|&i| {
                let (xi, yi) = ((i % nx) as i64, (i / nx) as i64);
                let mut out = Vec::new();
                if !has_data[i] {
                    return out;
                }
                let wi = &weights[i];
                for xj in xi..=(xi + 2 * reach).min(nx as i64 - 1) {
                    for yj in (yi - 2 * reach).max(0)..=(yi + 2 * reach).min(ny as i64 - 1) {
                        if (xj == xi && yj < yi) || !inside(xj, yj) {
                            continue;
                        }
                        let wj = &weights[yj as usize * nx + xj as usize];
                        let (ox, oy) = (xj - xi, yj - yi);
                        // Patch cell (u, v) of j is cell (u + ox, v + oy) of i.
                        let mut rho = 0.0;
                        for v in 0..side as i64 {
                            let vi = v + oy;
                            if !(0..side as i64).contains(&vi) {
                                continue;
                            }
                            for u in 0..side as i64 {
                                let ui = u + ox;
                                if (0..side as i64).contains(&ui) {
                                    rho += wj[v as usize * side + u as usize]
                                        * wi[vi as usize * side + ui as usize];
                                }
                            }
                        }
                        if rho >= cutoff {
                            out.push(CorrelationPair {
                                i: (xi as usize, yi as usize),
                                j: (xj as usize, yj as usize),
                                rho,
                            });
                        }
                    }
                }
                out
            })
            .collect();
        CorrelationTable {
            grid: (nx, ny),
            bbindex,
            pairs,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_isolated_spaxel_keeps_its_own_noise() {
        // One spaxel with data: the kernel has only itself, the noise is unchanged.
        let c = NoiseCorrelation {
            length_spaxels: 1.92,
        };
        let mut white = vec![Vec::new(); 9];
        white[4] = vec![0.5, -1.25, 2.0];
        let out = c.correlate(&white, 3, 3);
        assert_eq!(out[4], white[4]);
        assert!(out[0].is_empty());
    }

    #[test]
    fn the_table_is_the_gaussian_inside_and_larger_at_the_edge() {
        let c = NoiseCorrelation {
            length_spaxels: 1.92,
        };
        let (nx, ny) = (30, 30);
        let t = c.table(&vec![true; nx * ny], nx, ny, TABLE_CUTOFF, 7);
        assert_eq!((t.grid, t.bbindex), ((nx, ny), 7));
        let find = |i: (usize, usize), j: (usize, usize)| {
            t.pairs.iter().find(|p| p.i == i && p.j == j).unwrap().rho
        };
        assert!((find((15, 15), (15, 15)) - 1.0).abs() < 1e-12);
        for d in 1..=4 {
            let inside = find((15, 15), (15 + d, 15));
            assert!((inside - c.rho(d as f64)).abs() < 1e-4, "D = {d}: {inside}");
        }
        // A corner spaxel has fewer neighbours to share noise with: more of it is shared.
        assert!(find((0, 0), (1, 0)) > c.rho(1.0) + 1e-3);
        // Upper triangle in x-major order, every pair at or above the cutoff.
        assert!(t
            .pairs
            .iter()
            .all(|p| (p.i.0, p.i.1) <= (p.j.0, p.j.1) && p.rho >= TABLE_CUTOFF));
    }
}
