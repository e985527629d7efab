//! The equivalent kernel of the iterative smoother: how much of one pixel's own flux its
//! model carries at a distance.
//!
//! The iterative smoother is linear in the flux: its model is `S(u) = Σ_j m_j(u) F_j` with
//! weights `m_j(u)` that depend on the kernel, the iterations and the pixel weights only. On a
//! log-uniform grid with equal weights they depend on `u − u_j` alone, `m_j(u) = L(u − u_j)`:
//! the equivalent kernel L, here the model of a unit impulse. With N_it = 10 iterations of a
//! Δ = 1.5 pixel Gaussian (the paper's) L(0) ≈ 0.5: the smoothed spectrum keeps about half of
//! each pixel's own noise, which is what makes noise shared by two spectra show in their
//! correlation ([`crate::xcorr`], "Noise shared by the two spectra"). Weights that change
//! slowly along the spectrum (as 1/σ² does) leave L nearly unchanged; masked gaps change it
//! near their edges, which the users of L accept as an approximation.
//!
//! The cubic smoothing spline has no such kernel independent of the data (its smoothing
//! parameter is found from the spectrum's own χ²), so [`EquivalentKernel::of`] gives none.

use super::{LogGrid, SmoothConfig, SmoothModel, Smoother, SmoothingKind};
use crate::Result;

/// The equivalent kernel L(d) of one smoother configuration (see the module docs).
#[derive(Debug, Clone)]
pub struct EquivalentKernel {
    /// The smoother's model of a unit impulse at pixel `centre` of a uniform grid.
    model: SmoothModel,
    /// Grid coordinate of the impulse.
    centre: f64,
}

impl EquivalentKernel {
    /// The equivalent kernel of `cfg`'s smoother, or `None` for a smoother without one (the
    /// spline). Built once per configuration: it smooths one impulse on a grid as wide as the
    /// kernel's reach after the iterations.
    pub fn of(cfg: &SmoothConfig) -> Result<Option<Self>> {
        if cfg.kind != SmoothingKind::Iterative {
            return Ok(None);
        }
        cfg.validate()?;
        // The model at u reaches the residuals within one cut, and each iteration adds a cut.
        let reach = ((cfg.n_iter + 1) as f64 * cfg.kernel_trunc * cfg.delta_pix).ceil() as usize;
        let half = reach.min(20_000) + 8;
        let n = 2 * half + 1;
        // MaNGA's step; any log-uniform grid gives the same kernel in pixels.
        let h = 1e-4 * std::f64::consts::LN_10;
        let wave: Vec<f64> = (0..n).map(|i| 4000.0 * (i as f64 * h).exp()).collect();
        let usable = vec![true; n];
        let mut flux = vec![0.0; n];
        flux[half] = 1.0;
        let grid = LogGrid::new(&wave, &usable)?;
        let model = SmoothModel::build(grid, &flux, &vec![1.0; n], cfg)?;
        Ok(Some(EquivalentKernel {
            model,
            centre: half as f64,
        }))
    }

    /// L(d): the weight of a pixel's own flux in the model at `d` pixels from it (0 beyond the
    /// kernel's reach).
    pub fn at(&self, d_pix: f64) -> f64 {
        self.model.eval_u(self.centre + d_pix).unwrap_or(0.0)
    }

    /// [`Self::slope_noise`] of `cfg`'s smoother, 0 for one without an equivalent kernel (the
    /// spline); kept for the process per configuration (every spectrum prepared with one
    /// configuration needs the same value).
    pub fn slope_noise_of(cfg: &SmoothConfig) -> Result<f64> {
        use std::sync::Mutex;
        type Key = (u64, usize, u64);
        static KNOWN: Mutex<Vec<(Key, f64)>> = Mutex::new(Vec::new());
        if cfg.kind != SmoothingKind::Iterative {
            return Ok(0.0);
        }
        let key = (
            cfg.delta_pix.to_bits(),
            cfg.n_iter,
            cfg.kernel_trunc.to_bits(),
        );
        let known = |k: &Key| {
            KNOWN
                .lock()
                .ok()
                .and_then(|v| v.iter().find(|(kk, _)| kk == k).map(|(_, s)| *s))
        };
        if let Some(s) = known(&key) {
            return Ok(s);
        }
        let s = Self::of(cfg)?.map_or(0.0, |k| k.slope_noise());
        if let Ok(mut v) = KNOWN.lock() {
            v.push((key, s));
        }
        Ok(s)
    }

    /// S_D = Σ_d ((L(d + 1) − L(d − 1)) / 2)²: the variance of the model's central-difference
    /// slope (M_{k+1} − M_{k−1}) / 2 at a pixel, in units of that pixel's own noise variance,
    /// for noise independent between pixels of a slowly varying σ. The slope of a smoothed
    /// noisy spectrum squared overstates the slope of its signal by this much on average
    /// ([`crate::xcorr::Prepared::shift_information`] removes it).
    pub fn slope_noise(&self) -> f64 {
        let reach = self.centre as i64;
        (-reach..=reach)
            .map(|d| {
                let s = 0.5 * (self.at(d as f64 + 1.0) - self.at(d as f64 - 1.0));
                s * s
            })
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kernel_is_symmetric_sums_to_one_and_keeps_half_a_pixel() {
        let k = EquivalentKernel::of(&SmoothConfig::default())
            .unwrap()
            .unwrap();
        for d in [0.3, 1.0, 2.7, 6.0] {
            assert!(
                (k.at(d) - k.at(-d)).abs() < 1e-12,
                "L({d}) = {}, L(-{d}) = {}",
                k.at(d),
                k.at(-d)
            );
        }
        // The model of a constant is the constant: the weights at one point sum to 1.
        let sum: f64 = (-200..=200).map(|j| k.at(0.37 + j as f64)).sum();
        assert!((sum - 1.0).abs() < 1e-9, "Σ L = {sum}");
        // Ten iterations of a 1.5-pixel Gaussian: well above one pass's 1/(√(2π) 1.5) = 0.27
        // and below an interpolation's 1.
        let l0 = k.at(0.0);
        assert!(l0 > 0.35 && l0 < 0.8, "L(0) = {l0}");
        // One pass (N_it = 0) is the normalised Gaussian itself.
        let one = EquivalentKernel::of(&SmoothConfig {
            n_iter: 0,
            ..SmoothConfig::default()
        })
        .unwrap()
        .unwrap();
        let g = |d: f64| (-d * d / (2.0 * 1.5 * 1.5)).exp();
        let norm: f64 = (-7..=7).map(|j| g(j as f64)).sum();
        assert!((one.at(0.0) - 1.0 / norm).abs() < 1e-12);
        assert!((one.at(2.0) - g(2.0) / norm).abs() < 1e-12);
    }

    #[test]
    fn the_slope_noise_is_that_of_the_kernel_s_differences() {
        // One pass of a Gaussian (N_it = 0): L is the normalised 15-tap Gaussian, so S_D is
        // the sum of its halved central differences squared, computed here by hand.
        let one = EquivalentKernel::of(&SmoothConfig {
            n_iter: 0,
            ..SmoothConfig::default()
        })
        .unwrap()
        .unwrap();
        let g = |d: i64| {
            if d.abs() > 7 {
                0.0
            } else {
                (-(d * d) as f64 / (2.0 * 1.5 * 1.5)).exp()
            }
        };
        let norm: f64 = (-7..=7).map(g).sum();
        let want: f64 = (-9..=9)
            .map(|d| (0.5 * (g(d + 1) - g(d - 1)) / norm).powi(2))
            .sum();
        assert!(
            (one.slope_noise() - want).abs() < 1e-12 * want.max(1e-30),
            "{} vs {want}",
            one.slope_noise()
        );
        // More iterations follow the noise more closely: a larger slope noise.
        let ten = EquivalentKernel::of(&SmoothConfig::default())
            .unwrap()
            .unwrap();
        assert!(ten.slope_noise() > one.slope_noise());
    }

    #[test]
    fn the_spline_has_no_equivalent_kernel() {
        let cfg = SmoothConfig {
            kind: SmoothingKind::Spline,
            ..SmoothConfig::default()
        };
        assert!(EquivalentKernel::of(&cfg).unwrap().is_none());
    }
}
