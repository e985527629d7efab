//! Noise shared by the two spectra of a pair, and its expected part of the correlation
//! removed from the sums.
//!
//! A MaNGA cube is resampled from dithered fibres, so two spaxels D apart share a fraction
//! ρ(D) of their noise in every wavelength channel (Westfall et al. 2019, §6.2;
//! [`crate::cube::correlation`]). In direction AB the sums correlate A's smoothed model at
//! the shifted position u_i − q with B's raw pixel i. The model is linear in A's flux,
//! `S_A(u) = Σ_j m_j(u) F_{A,j}`, and only A's pixel i shares noise with B's pixel i, so the
//! cross-sum `Σ c w (S_A − ref)(F_B − ref)` (w = 1/σ_B²) has the expectation of the signal plus
//!
//! ```text
//! E_shared(q) = ρ L(−q) Σ_i c_i w_i σ_{A,i} σ_{B,i} = ρ L(−q) Σ_i c_i σ_{A,i} / σ_{B,i},
//! ```
//!
//! with L the smoother's equivalent kernel ([`crate::smooth::EquivalentKernel`], L(0) ≈ 0.5
//! for the paper's smoother) and q the trial shift in pixels. That is a peak at zero shift in
//! the observed frame, about as wide as the kernel (≈ 100 km/s on MaNGA), which every bin
//! sees: where the shared noise is comparable with the signal (low S/N, broad lines, ρ ≳ 0.1)
//! the bins agree on a shift near zero, with a small scatter, whatever the true difference.
//! On a nearly face-on disc with σ 250 → 120 km/s and MaNGA's ρ(D) (docs/method.md, "Noise
//! shared by the two spectra") the spaxel-neighbour edges at S/N < 7 (ρ ≤ 0.11) had a slope of
//! −0.5 against the truth with a median σ of 19 km/s. The correction subtracts E_shared from
//! the cross-sum at every trial shift (coarse grid and refinement alike), so what is left of
//! the shared noise is a zero-mean fluctuation. The mirror BA is the same with A and B
//! swapped. Applied only where both spectra lie on one log-uniform grid (one cube) and the
//! smoother has an equivalent kernel (the iterative one); the coarse grid takes the coverage
//! as 1 on the pixels usable in both (it only picks the bracket).

use crate::smooth::EquivalentKernel;

/// The noise two spectra share: the correlation coefficient of their pixels' noise in the same
/// channel (dimensionless, 0 ≤ ρ < 1) and the smoother's equivalent kernel.
#[derive(Debug, Clone, Copy)]
pub struct SharedNoise<'k> {
    /// ρ between the two spectra's noise in one channel, e.g. ρ(D) of the cube's correlation
    /// model for two spaxels D apart.
    pub rho: f64,
    /// The equivalent kernel of the smoother the spectra were prepared with.
    pub kernel: &'k EquivalentKernel,
}

/// One direction's part of [`SharedNoise`]: ρ, the kernel, and σ_src/σ_tgt per target pixel
/// (0 where either spectrum is not usable) with its running sums.
pub(super) struct SharedTerm<'k> {
    rho: f64,
    kernel: &'k EquivalentKernel,
    ratio: Vec<f64>,
    /// `cum[i]` = Σ_{j < i} ratio_j (n + 1 values), so that the coarse grid's sum over a pixel
    /// range is one difference instead of a pass at every trial shift.
    cum: Vec<f64>,
}

impl<'k> SharedTerm<'k> {
    /// The term of a direction with source weights `w_src` and target weights `w_tgt` (1/σ², 0
    /// where unusable) on the same pixels; `None` when ρ is 0.
    pub(super) fn new(s: SharedNoise<'k>, w_src: &[f64], w_tgt: &[f64]) -> Option<Self> {
        if s.rho.is_nan() || s.rho <= 0.0 {
            return None;
        }
        let ratio: Vec<f64> = w_src
            .iter()
            .zip(w_tgt)
            .map(|(&ws, &wt)| {
                if ws > 0.0 && wt > 0.0 {
                    (wt / ws).sqrt()
                } else {
                    0.0
                }
            })
            .collect();
        let cum = std::iter::once(0.0)
            .chain(ratio.iter().scan(0.0, |acc, &e| {
                *acc += e;
                Some(*acc)
            }))
            .collect();
        Some(SharedTerm {
            rho: s.rho.min(1.0),
            kernel: s.kernel,
            ratio,
            cum,
        })
    }

    /// E_shared at a source-pixel offset `d` (= −q) with the coverage weights `c` of the
    /// target pixels `lo..lo + c.len()`.
    pub(super) fn expected(&self, d: f64, lo: usize, c: &[f64]) -> f64 {
        let s: f64 = c
            .iter()
            .zip(&self.ratio[lo..lo + c.len()])
            .map(|(&c, &e)| c * e)
            .sum();
        self.rho * self.kernel.at(d) * s
    }

    /// E_shared at offset `d` with coverage 1 on the pixels `lo..hi` usable in both.
    pub(super) fn expected_full(&self, d: f64, lo: usize, hi: usize) -> f64 {
        self.rho * self.kernel.at(d) * (self.cum[hi] - self.cum[lo])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smooth::SmoothConfig;

    #[test]
    fn the_term_is_rho_times_the_kernel_times_the_sigma_ratios() {
        let k = EquivalentKernel::of(&SmoothConfig::default())
            .unwrap()
            .unwrap();
        let s = SharedNoise {
            rho: 0.2,
            kernel: &k,
        };
        // σ_src = 1/√4 = 0.5, σ_tgt = 1: ratio 0.5; a pixel unusable in the source counts 0.
        let t = SharedTerm::new(s, &[4.0, 4.0, 0.0, 4.0], &[1.0; 4]).unwrap();
        let want = 0.2 * k.at(0.4) * (0.5 + 0.5 * 0.5 + 0.0 + 0.5);
        assert!((t.expected(0.4, 0, &[1.0, 0.5, 1.0, 1.0]) - want).abs() < 1e-15);
        assert!((t.expected_full(0.4, 1, 4) - 0.2 * k.at(0.4) * 1.0).abs() < 1e-15);
        assert!(SharedTerm::new(
            SharedNoise {
                rho: 0.0,
                kernel: &k
            },
            &[1.0],
            &[1.0]
        )
        .is_none());
    }
}
