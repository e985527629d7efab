//! One spectrum made ready for the estimator, once for all its pairs: the usable pixels and
//! their weights, the flux divided by its broad continuum (optional), the smoothed model, and
//! the coarse search grid's precomputed inputs.

use super::sums::CoarseSource;
use super::HeldOut;
use crate::smooth::{continuum, EquivalentKernel, LogGrid, SmoothConfig, SmoothModel, Smoother};
use crate::spectrum::lines::LineMask;
use crate::{Error, Result, Spectrum};

/// One spectrum made ready for the estimator: built once per spaxel and reused for all its pairs.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Wavelengths, Å (vacuum, observed frame).
    pub wave_aa: Vec<f64>,
    /// Raw flux (divided by its broad continuum when `SmoothConfig::continuum_pix` > 0).
    pub flux: Vec<f64>,
    /// Weights 1/σ² of `flux` (ivar, times the continuum² when divided) where usable, 0 elsewhere.
    pub weight: Vec<f64>,
    /// Usable pixels: good ∧ finite ∧ ivar > 0 ∧ not line-masked.
    pub usable: Vec<bool>,
    /// Number of usable pixels.
    pub n_usable: usize,
    /// Weighted mean flux over the usable pixels (subtracted before summing, for accuracy).
    pub flux_ref: f64,
    /// The smoothed model of the flux (evaluable at any wavelength).
    pub model: SmoothModel,
    /// The coarse search grid's interpolation of the model as a source ([`CoarseSource`]).
    pub coarse: CoarseSource,
    /// `weight · (flux − flux_ref)` per pixel (0 where not usable), for the sums as a target.
    pub wb: Vec<f64>,
    /// `weight · (flux − flux_ref)²` per pixel (0 where not usable).
    pub wbb: Vec<f64>,
    /// Its held-out version for the broadening ([`attach_held_out`](super::attach_held_out));
    /// `None` from [`prepare`].
    pub held_out: Option<Box<HeldOut>>,
    /// Running sums of each pixel's shift information, (km/s)⁻² (n + 1 values, from 0): see
    /// [`Self::shift_information`].
    pub info_cum: Vec<f64>,
}

impl Prepared {
    /// The pixel range `[a, b)` of this spectrum within wavelength limits `[lo_aa, hi_aa]`
    /// scaled by `scale` (λ here = λ · scale); `last` includes a pixel at the upper limit.
    pub(super) fn pixel_range(
        &self,
        lo_aa: f64,
        hi_aa: f64,
        scale: f64,
        last: bool,
    ) -> (usize, usize) {
        let (l, h) = (lo_aa * scale, hi_aa * scale);
        let a = self.wave_aa.partition_point(|&w| w < l);
        let b = if last {
            self.wave_aa.partition_point(|&w| w <= h)
        } else {
            self.wave_aa.partition_point(|&w| w < h)
        };
        (a, b.max(a))
    }
    /// The Fisher information of a velocity shift carried by pixels `lo..hi`, (km/s)⁻²:
    /// Σ w_k (dM/dv)_k² with M the smoothed model and w = 1/σ², less the part of the model's
    /// slope that is its own smoothed noise (the smoother's
    /// [`slope_noise`](crate::smooth::EquivalentKernel::slope_noise) per pixel; none for the
    /// spline); over pixels whose two neighbours are usable too, and never below 0. One over
    /// it is the Cramér-Rao bound of a shift measured on those pixels against a noiseless
    /// copy of the spectrum: the weight of a bin in the pair's mean
    /// ([`BinWeights::Information`](super::BinWeights::Information)).
    pub fn shift_information(&self, lo: usize, hi: usize) -> f64 {
        let (lo, hi) = (lo.min(self.len()), hi.min(self.len()));
        if hi <= lo {
            return 0.0;
        }
        (self.info_cum[hi] - self.info_cum[lo]).max(0.0)
    }

    /// The log-λ grid (from the model).
    pub fn grid(&self) -> &LogGrid {
        self.model.grid()
    }
    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.wave_aa.len()
    }
    /// True if there are no pixels.
    pub fn is_empty(&self) -> bool {
        self.wave_aa.is_empty()
    }
}

/// Fewest usable pixels [`prepare`] accepts.
pub const MIN_USABLE_PIXELS: usize = 20;

/// Make `spec` ready: usable = good ∧ finite flux ∧ finite ivar > 0 ∧ not masked by `mask`;
/// weights 1/σ²; the smoothed model per `smooth` ([`Preparer::prepare`] for one spectrum).
pub fn prepare(spec: &Spectrum, smooth: &SmoothConfig, mask: &LineMask) -> Result<Prepared> {
    Preparer::new(&spec.wave_aa, smooth, mask).prepare(spec)
}

/// The part of [`prepare`] that depends only on the wavelengths, the smoothing and the line
/// mask, worked out once for all the spectra that share them (the spaxels of a cube): the
/// mask's flag per wavelength and the log-λ grid.
pub struct Preparer<'a> {
    wave_aa: &'a [f64],
    smooth: &'a SmoothConfig,
    /// The line mask's flag (true = masked) per wavelength.
    masked: Vec<bool>,
    /// The log-λ grid of the wavelengths (every pixel usable), or why the wavelengths have
    /// none: reported by each [`Self::prepare`] after the checks of the spectrum's own
    /// pixels, as for a spectrum on its own.
    grid: Result<LogGrid>,
}

impl<'a> Preparer<'a> {
    /// For spectra on wavelengths `wave_aa` (Å), smoothed per `smooth`, masked by `mask`.
    pub fn new(wave_aa: &'a [f64], smooth: &'a SmoothConfig, mask: &LineMask) -> Self {
        Preparer {
            wave_aa,
            smooth,
            masked: mask.flags(wave_aa),
            grid: LogGrid::new(wave_aa, &vec![true; wave_aa.len()]),
        }
    }

    /// [`prepare`] of `spec`, whose wavelengths must be this preparer's.
    pub fn prepare(&self, spec: &Spectrum) -> Result<Prepared> {
        let smooth = self.smooth;
        let n = spec.len();
        if spec.flux.len() != n || spec.ivar.len() != n || spec.good.len() != n {
            return Err(Error::data("spectrum arrays differ in length"));
        }
        if spec.wave_aa != self.wave_aa {
            return Err(Error::data(
                "the spectrum's wavelengths are not those it was prepared for",
            ));
        }
        let mut usable = vec![false; n];
        let mut weight = vec![0.0; n];
        let (mut sw, mut swf) = (0.0, 0.0);
        let mut n_usable = 0;
        for i in 0..n {
            let ok = spec.good[i]
                && spec.flux[i].is_finite()
                && spec.ivar[i].is_finite()
                && spec.ivar[i] > 0.0
                && !self.masked[i];
            if ok {
                usable[i] = true;
                weight[i] = spec.ivar[i];
                sw += spec.ivar[i];
                swf += spec.ivar[i] * spec.flux[i];
                n_usable += 1;
            }
        }
        if n_usable < MIN_USABLE_PIXELS {
            return Err(Error::data(format!(
                "spectrum has {n_usable} usable pixels (good, unmasked, ivar > 0); at least {MIN_USABLE_PIXELS} are needed"
            )));
        }
        let mut flux = spec.flux.clone();
        let mut flux_ref = swf / sw;
        if smooth.continuum_pix > 0.0 {
            let cont = continuum(
                &flux,
                &usable,
                smooth.continuum_pix.round().max(1.0) as usize,
            );
            let (mut sw, mut swf) = (0.0, 0.0);
            for i in 0..n {
                let c = cont[i];
                if usable[i] && c.is_finite() && c > 0.0 {
                    flux[i] /= c;
                    weight[i] *= c * c;
                    sw += weight[i];
                    swf += weight[i] * flux[i];
                } else if usable[i] {
                    // A non-positive continuum (a noise-dominated stretch): unusable.
                    usable[i] = false;
                    weight[i] = 0.0;
                    n_usable -= 1;
                }
            }
            if n_usable < MIN_USABLE_PIXELS || sw <= 0.0 {
                return Err(Error::data(format!(
                    "spectrum has {n_usable} usable pixels with a positive continuum; at least {MIN_USABLE_PIXELS} are needed"
                )));
            }
            flux_ref = swf / sw;
        }
        let grid = match &self.grid {
            Ok(g) => g.with_usable(&usable),
            Err(e) => return Err(Error::data(e.to_string())),
        };
        let model = SmoothModel::build(grid, &flux, &weight, smooth)?;
        let mut m = vec![0.0; n + 1];
        let mut cov = vec![0.0; n];
        if model.grid().uniform {
            model.eval_u_uniform(0.0, 1.0, &mut m[..n], &mut cov);
        } else {
            model.eval_u_increasing(&model.grid().u, &mut m[..n], &mut cov);
        }
        let mut usable_px = vec![0.0; n + 1];
        let (mut wb, mut wbb) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            if usable[i] {
                usable_px[i] = 1.0;
                let b = flux[i] - flux_ref;
                wb[i] = weight[i] * b;
                wbb[i] = weight[i] * b * b;
            } else {
                m[i] = 0.0;
            }
        }
        let info_cum = information_sums(&model, &m[..n], &weight, &usable, smooth)?;
        let coarse = CoarseSource::new(&m, &usable_px, flux_ref);
        Ok(Prepared {
            coarse,
            wb,
            wbb,
            held_out: None,
            info_cum,
            wave_aa: spec.wave_aa.clone(),
            flux,
            weight,
            usable,
            n_usable,
            flux_ref,
            model,
        })
    }
}

/// The running sums behind [`Prepared::shift_information`] from the model `m` at the pixels:
/// at pixel k with k − 1, k, k + 1 usable, the slope dM/dv = (m_{k+1} − m_{k−1}) /
/// (ln λ_{k+1} − ln λ_{k−1}) / c and the information w_k (dM/dv)² − S_D / (Δ_k c)², S_D the
/// smoother's slope noise and Δ_k = (ln λ_{k+1} − ln λ_{k−1}) / 2 (the expected square of the
/// slope of the model's own smoothed noise, removed so that a noisy spectrum's slope does not
/// count as information). The sums may dip below 0 over noise-only stretches; a bin's total is
/// clipped at 0.
fn information_sums(
    model: &SmoothModel,
    m: &[f64],
    weight: &[f64],
    usable: &[bool],
    smooth: &SmoothConfig,
) -> Result<Vec<f64>> {
    let n = m.len();
    let slope_noise = EquivalentKernel::slope_noise_of(smooth)?;
    let grid = model.grid();
    let c2 = crate::consts::C_KMS * crate::consts::C_KMS;
    let mut cum = vec![0.0; n + 1];
    for k in 0..n {
        let mut x = 0.0;
        if k >= 1 && k + 1 < n && usable[k - 1] && usable[k] && usable[k + 1] {
            let half = 0.5 * (grid.ln_of(k + 1) - grid.ln_of(k - 1));
            let slope = 0.5 * (m[k + 1] - m[k - 1]) / half;
            x = (weight[k] * slope * slope - slope_noise / (half * half)) / c2;
        }
        cum[k + 1] = cum[k] + x;
    }
    Ok(cum)
}
