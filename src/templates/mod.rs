//! The bundled template spectra and their loading (DESIGN §2), and their accurate evaluation at
//! shifted wavelengths. Used by the redshift measurement, the mocks and the benchmarks.
//!
//! A template is evaluated at rest wavelengths off its pixel grid (a mock spectrum is the
//! template at `lambda / ((1 + z)(1 + v / c))`). Linear interpolation there would imprint a
//! pixel-phase pattern on the spectrum and bias velocities measured from it towards whole pixels
//! (DESIGN §4, "pixel locking"). A cubic spline alone is not enough either: a noiseless MaStar
//! SSP has lines as narrow as the instrument (sigma ≈ 1 pixel), where a cubic spline through the
//! pixels errs by ~1% of the continuum. Templates on a uniform grid (in ln lambda, or in lambda)
//! are therefore first upsampled [`UPSAMPLE`]-fold by band-limited (Fourier) interpolation of
//! their mirror-extended pixels, and the natural cubic spline ([`CubicSpline`]) runs through the
//! upsampled points: exact for a band-limited spectrum up to the spline's error on the fine grid,
//! which is ~UPSAMPLE⁴ times smaller (below 1e-4 of the continuum, and < 0.01 km/s in a
//! velocity fit). Templates on other grids get the spline through their pixels.

pub mod spline;

pub use spline::{upsample_bandlimited, CubicSpline, Upsampler, UPSAMPLE};

use crate::cube::{Cube, Spectrum};
use crate::error::{Error, Result};
use std::path::Path;

/// The templates embedded in the binary: (name = file stem, gzip FITS bytes).
/// See `models/templates/README.md` for their origin and licence (BSD 3-Clause, SDSS).
pub const BUNDLED_TEMPLATES: &[(&str, &[u8])] = &[
    (
        "MaStar-SSP-A09.000-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A09.000-Z+0.00.fits.gz"),
    ),
    (
        "MaStar-SSP-A03.000-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A03.000-Z+0.00.fits.gz"),
    ),
    (
        "MaStar-SSP-A01.000-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A01.000-Z+0.00.fits.gz"),
    ),
    (
        "MaStar-SSP-A00.100-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A00.100-Z+0.00.fits.gz"),
    ),
    (
        "MaStar-SSP-A14.000-Z+0.00",
        include_bytes!("../../models/templates/MaStar-SSP-A14.000-Z+0.00.fits.gz"),
    ),
    (
        "MaStar-SSP-A09.000-Z-0.33",
        include_bytes!("../../models/templates/MaStar-SSP-A09.000-Z-0.33.fits.gz"),
    ),
    (
        "MaStar-SSP-A03.000-Z-0.33",
        include_bytes!("../../models/templates/MaStar-SSP-A03.000-Z-0.33.fits.gz"),
    ),
];

/// Whether `name` is one of the [`BUNDLED_TEMPLATES`].
pub fn is_bundled(name: &str) -> bool {
    BUNDLED_TEMPLATES.iter().any(|(n, _)| *n == name)
}

/// The names of the [`BUNDLED_TEMPLATES`], comma separated (for messages).
pub fn bundled_names() -> String {
    let names: Vec<&str> = BUNDLED_TEMPLATES.iter().map(|(n, _)| *n).collect();
    names.join(", ")
}

/// One of the [`BUNDLED_TEMPLATES`], by name, as the 1 × 1 cube the reader makes of it.
pub fn bundled_cube(name: &str) -> Result<Cube> {
    let Some((_, bytes)) = BUNDLED_TEMPLATES.iter().find(|(n, _)| *n == name) else {
        return Err(Error::config(format!(
            "template '{name}' is not bundled; bundled templates: {}",
            bundled_names()
        )));
    };
    // The reader works on files: write the embedded bytes to a private temporary file.
    static COUNTER: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let k = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = std::env::temp_dir().join(format!(
        "velmap-template-{}-{k}-{name}.fits.gz",
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).map_err(|e| Error::output(&tmp, e.to_string()))?;
    let cube = crate::cube::read(&tmp);
    let _ = std::fs::remove_file(&tmp);
    cube.map_err(|e| Error::data(format!("bundled template {name} could not be read: {e}")))
}

/// A template spectrum in its rest frame, normalised to median 1 over its good pixels.
#[derive(Debug, Clone)]
pub struct Template {
    /// Name (bundled file stem, or the file path).
    pub name: String,
    /// Rest-frame wavelengths, Angstrom, increasing.
    pub rest_wave_aa: Vec<f64>,
    /// Flux normalised to median 1 (bad pixels filled by linear interpolation).
    pub flux: Vec<f64>,
    /// Good-pixel flags of the source.
    pub good: Vec<bool>,
    /// Spectral resolution R per pixel, when the source has it.
    pub specres: Option<Vec<f64>>,
    spline: CubicSpline,
    /// Knots of the spline per template pixel ([`UPSAMPLE`] for a uniform grid, else 1).
    knots_per_pixel: usize,
}

impl Template {
    /// A template from a spectrum observed at redshift `z` (0 for a rest-frame model such as a
    /// MaStar SSP; e.g. 0.0282 for the real central spaxel of 7991-12701).
    pub fn from_spectrum(
        name: &str,
        spec: &Spectrum,
        z: f64,
        specres: Option<Vec<f64>>,
    ) -> Result<Self> {
        let n = spec.len();
        let bad = |msg: String| Error::input(name, msg);
        if n < 16 {
            return Err(bad(format!("has {n} pixels; a template needs at least 16")));
        }
        if !(z.is_finite() && z > -0.5) {
            return Err(bad(format!("template redshift {z} is not valid")));
        }
        if spec.wave_aa.windows(2).any(|w| !(w[1] > w[0]))
            || spec.wave_aa.iter().any(|w| !(*w > 0.0))
        {
            return Err(bad(
                "wavelengths are not positive and strictly increasing".into()
            ));
        }
        let good: Vec<bool> = (0..n)
            .map(|i| spec.good[i] && spec.flux[i].is_finite())
            .collect();
        let ng = good.iter().filter(|&&g| g).count();
        if ng < 16 {
            return Err(bad(format!(
                "has only {ng} good pixels; a template needs at least 16"
            )));
        }
        let mut vals: Vec<f64> = (0..n).filter(|&i| good[i]).map(|i| spec.flux[i]).collect();
        vals.sort_by(f64::total_cmp);
        let med = vals[vals.len() / 2];
        if !(med > 0.0) {
            return Err(bad(format!("median flux {med} is not positive")));
        }
        // Fill bad pixels linearly between good neighbours (they stay flagged bad; mock pixels
        // that depend on them are masked), so the spline sees no wild values.
        let mut flux: Vec<f64> = spec.flux.iter().map(|f| f / med).collect();
        let idx: Vec<usize> = (0..n).filter(|&i| good[i]).collect();
        for i in 0..n {
            if !good[i] {
                let p = idx.partition_point(|&j| j < i);
                flux[i] = match (p.checked_sub(1).map(|q| idx[q]), idx.get(p).copied()) {
                    (Some(a), Some(b)) => {
                        let t = (i - a) as f64 / (b - a) as f64;
                        flux[a] * (1.0 - t) + flux[b] * t
                    }
                    (Some(a), None) => flux[a],
                    (None, Some(b)) => flux[b],
                    (None, None) => unreachable!("at least 16 good pixels"),
                };
            }
        }
        let rest_wave_aa: Vec<f64> = spec.wave_aa.iter().map(|w| w / (1.0 + z)).collect();
        let ln: Vec<f64> = rest_wave_aa.iter().map(|w| w.ln()).collect();
        let uniform = |x: &[f64]| {
            let step = (x[n - 1] - x[0]) / (n - 1) as f64;
            x.windows(2)
                .all(|w| ((w[1] - w[0]) - step).abs() <= 1e-3 * step)
        };
        let (knots, values, knots_per_pixel) = if uniform(&ln) || uniform(&rest_wave_aa) {
            let k = UPSAMPLE;
            let fine = upsample_bandlimited(&flux, k);
            let x: Vec<f64> = if uniform(&ln) {
                let step = (ln[n - 1] - ln[0]) / (n - 1) as f64;
                (0..fine.len())
                    .map(|m| ln[0] + step * m as f64 / k as f64)
                    .collect()
            } else {
                let (w0, w1) = (rest_wave_aa[0], rest_wave_aa[n - 1]);
                let step = (w1 - w0) / (n - 1) as f64;
                (0..fine.len())
                    .map(|m| (w0 + step * m as f64 / k as f64).ln())
                    .collect()
            };
            (x, fine, k)
        } else {
            (ln, flux.clone(), 1)
        };
        let spline = CubicSpline::new(knots, values);
        Ok(Self {
            name: name.to_string(),
            rest_wave_aa,
            flux,
            good,
            specres,
            spline,
            knots_per_pixel,
        })
    }

    /// A template from a cube holding exactly one spectrum (a MaStar template, a text spectrum).
    pub fn from_cube(name: &str, cube: &Cube, z: f64) -> Result<Self> {
        if cube.nspaxels() != 1 {
            return Err(Error::input(
                name,
                format!(
                    "holds {} spectra; a template file must hold exactly one",
                    cube.nspaxels()
                ),
            ));
        }
        Self::from_spectrum(name, &cube.spectrum(0), z, cube.specres.clone())
    }

    /// Read a template from any spectrum file velmap reads, observed at redshift `z`.
    pub fn from_file(path: &Path, z: f64) -> Result<Self> {
        let cube = crate::cube::read(path)?;
        Self::from_cube(&path.display().to_string(), &cube, z)
    }

    /// One of the [`BUNDLED_TEMPLATES`], by name.
    pub fn bundled(name: &str) -> Result<Self> {
        Self::from_cube(name, &bundled_cube(name)?, 0.0)
    }

    /// Evaluate at the rest wavelengths `lambda_rest_aa` (increasing), writing values into `out`
    /// and into `good` whether each value is trustworthy: inside the template's range, and not
    /// depending on a bad template pixel (the two knots of its interval and their neighbours).
    pub fn eval_rest(&self, lambda_rest_aa: &[f64], out: &mut [f64], good: &mut [bool]) {
        let knots = self.spline.knots();
        let n = knots.len();
        let (lo, hi) = (knots[0], knots[n - 1]);
        for (k, &lam) in lambda_rest_aa.iter().enumerate() {
            let t = lam.ln();
            if !(t >= lo && t <= hi) {
                out[k] = 0.0;
                good[k] = false;
                continue;
            }
            let i = self.spline.interval(t);
            out[k] = self.spline.eval_in(i, t);
            let p = i / self.knots_per_pixel;
            let np = self.good.len();
            good[k] = (p.saturating_sub(1)..=(p + 2).min(np - 1)).all(|j| self.good[j]);
        }
    }

    /// Spectral resolution R at rest wavelength `lambda_rest_aa` (nearest pixel), if known.
    pub fn specres_at(&self, lambda_rest_aa: f64) -> Option<f64> {
        let r = self.specres.as_ref()?;
        let p = self
            .rest_wave_aa
            .partition_point(|&w| w < lambda_rest_aa)
            .min(r.len() - 1);
        Some(r[p])
    }
}
