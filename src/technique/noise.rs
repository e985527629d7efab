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
use crate::xcorr::{PairConfig, SharedNoise};
use crate::Result;

/// Smallest ρ passed on: below it the shared part is negligible (dimensionless).
const RHO_MIN: f64 = 1e-3;

/// The shared noise of a cube's pairs (see the module docs).
#[derive(Debug, Clone)]
pub struct CubeNoise {
    /// The measured correlation and the kernel, or `None` when nothing is removed.
    model: Option<(SpatialCorrelation, EquivalentKernel)>,
}

impl CubeNoise {
    /// The shared noise of `cube`'s pairs under the estimator settings `pair` and the smoother
    /// `smooth`: none when `pair.shared_noise` is off, the cube's correlation is not measured,
    /// or the smoother has no equivalent kernel (the spline).
    pub fn new(cube: &Cube, smooth: &SmoothConfig, pair: &PairConfig) -> Result<Self> {
        Self::of_correlation(&cube.meta.noise_correlation, smooth, pair)
    }

    /// [`Self::new`] from a cube's correlation `corr` ([`crate::cube::CubeMeta`]'s).
    pub fn of_correlation(
        corr: &SpatialCorrelation,
        smooth: &SmoothConfig,
        pair: &PairConfig,
    ) -> Result<Self> {
        if !pair.shared_noise || corr.source == CorrelationSource::Westfall2019 {
            return Ok(CubeNoise { model: None });
        }
        Ok(CubeNoise {
            model: EquivalentKernel::of(smooth)?.map(|k| (corr.clone(), k)),
        })
    }

    /// The noise shared by the spaxels at grid positions `a` and `b` (x, y), if any.
    pub fn between(&self, a: (usize, usize), b: (usize, usize)) -> Option<SharedNoise<'_>> {
        let d = ((a.0 as f64 - b.0 as f64).powi(2) + (a.1 as f64 - b.1 as f64).powi(2)).sqrt();
        self.at_distance(d)
    }

    /// The noise shared by two spaxels `d` spaxels apart, if any.
    pub fn at_distance(&self, d: f64) -> Option<SharedNoise<'_>> {
        let (corr, kernel) = self.model.as_ref()?;
        let rho = corr.rho(d);
        (rho >= RHO_MIN).then_some(SharedNoise { rho, kernel })
    }
}
