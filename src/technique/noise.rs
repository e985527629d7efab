//! Which pairs of a cube share noise, and how much: the ρ(D) of the cube's measured noise
//! correlation between two spaxels D apart, given to the estimator with the smoother's
//! equivalent kernel ([`crate::xcorr::estimate_pair_shared`]).
//!
//! Only a measured correlation counts (a DRP `*CORREL` table): a cube without one may have
//! independent noise (the paper's mocks, most instruments' cubes), and removing a shared part
//! that is not there would bias the pairs the other way. Such a cube keeps the Westfall et al.
//! default for its distances only ([`crate::cube::correlation`]).

use crate::cube::correlation::{CorrelationSource, SpatialCorrelation};
use crate::cube::Cube;
use crate::smooth::{EquivalentKernel, SmoothConfig};
use crate::spectrum::snr::der_snr_f32;
use crate::xcorr::{PairConfig, SharedNoise};
use crate::Result;
use rayon::prelude::*;

/// Smallest ρ passed on: below it the shared part is negligible (dimensionless).
const RHO_MIN: f64 = 1e-3;

/// The shared noise of a cube's pairs (see the module docs).
#[derive(Debug, Clone)]
pub struct CubeNoise {
    /// The measured correlation and the kernel, or `None` when nothing is removed.
    model: Option<(SpatialCorrelation, EquivalentKernel)>,
    /// With `PairConfig::shared_noise_min_snr` > 0: the estimator settings and every
    /// spaxel's DER_SNR (grid width, values by flat index), which gate the pairs.
    gate: Option<(PairConfig, usize, Vec<f64>)>,
}

impl CubeNoise {
    /// The shared noise of `cube`'s pairs under the estimator settings `pair` and the smoother
    /// `smooth`: none when `pair.shared_noise` is off, the cube's correlation is not measured,
    /// or the smoother has no equivalent kernel (the spline).
    pub fn new(cube: &Cube, smooth: &SmoothConfig, pair: &PairConfig) -> Result<Self> {
        let mut n = Self::of_correlation(&cube.meta.noise_correlation, smooth, pair)?;
        if n.model.is_some() && pair.shared_noise_min_snr > 0.0 {
            let snr = (0..cube.nspaxels())
                .into_par_iter()
                .map(|i| der_snr_f32(cube.flux_of(i), cube.good_of(i)).unwrap_or(f64::NAN))
                .collect();
            n.gate = Some((pair.clone(), cube.nx, snr));
        }
        Ok(n)
    }

    /// [`Self::new`] from a cube's correlation `corr` ([`crate::cube::CubeMeta`]'s).
    pub fn of_correlation(
        corr: &SpatialCorrelation,
        smooth: &SmoothConfig,
        pair: &PairConfig,
    ) -> Result<Self> {
        if !pair.shared_noise || corr.source == CorrelationSource::Westfall2019 {
            return Ok(CubeNoise {
                model: None,
                gate: None,
            });
        }
        Ok(CubeNoise {
            model: EquivalentKernel::of(smooth)?.map(|k| (corr.clone(), k)),
            gate: None,
        })
    }

    /// The noise shared by the spaxels at grid positions `a` and `b` (x, y), if any: none
    /// when either is below the S/N gate ([`PairConfig::shares_noise_at`]) of a cube's noise
    /// ([`Self::new`]; [`Self::of_correlation`] has no gate, its caller applies it).
    pub fn between(&self, a: (usize, usize), b: (usize, usize)) -> Option<SharedNoise<'_>> {
        let (corr, kernel) = self.model.as_ref()?;
        if let Some((pair, nx, snr)) = &self.gate {
            if !pair.shares_noise_at(snr[a.1 * nx + a.0], snr[b.1 * nx + b.0]) {
                return None;
            }
        }
        let d = ((a.0 as f64 - b.0 as f64).powi(2) + (a.1 as f64 - b.1 as f64).powi(2)).sqrt();
        let rho = corr.rho(d);
        (rho >= RHO_MIN).then_some(SharedNoise { rho, kernel })
    }
}
