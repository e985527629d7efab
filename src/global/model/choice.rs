//! The model a fit uses: one the user names, or `auto`, chosen per cube by its noise.
//!
//! `auto` (the default of `velmap fit`, `survey`, `demo`, `validate --mock realistic` and
//! `velmap.fit`) takes `realistic` for a cube whose neighbouring spaxels share noise
//! ([`SpatialCorrelation::correlated`]: its DRP `*CORREL` table says so or, without one, its
//! spectra do) and `robust` otherwise. The reason is what each model was calibrated on:
//! `robust` on the paper's one-template mocks with independent noise, `realistic` on mocks with
//! MaNGA's noise correlation, LOSVD and population gradients, gas and sky residuals (its file
//! lists the seeds). A cube resampled from fibres or slices (every MaNGA and MUSE cube) is the
//! second kind: held out, `robust`'s 68%/95% intervals cover 0.55/0.83 of the truth there,
//! `realistic`'s 0.66/0.94 (docs/global.md, "Session 16").

use super::ModelSpec;
use crate::cube::correlation::SpatialCorrelation;
use crate::error::Result;

/// The name that asks for the model to be chosen per cube.
pub const AUTO: &str = "auto";
/// The model `auto` takes for a cube with spatially correlated noise.
pub const AUTO_CORRELATED: &str = "realistic";
/// The model `auto` takes otherwise (independent noise, or nothing known: an edge file).
pub const AUTO_INDEPENDENT: &str = "robust";

/// A model named by the user, or chosen per cube.
#[derive(Debug, Clone)]
pub enum ModelChoice {
    /// Chosen per cube by [`Self::for_cube`].
    Auto,
    /// This model for every cube.
    Given(ModelSpec),
}

/// Written as `"auto"` or as the model itself (in the outputs' recorded settings).
impl serde::Serialize for ModelChoice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            ModelChoice::Auto => s.serialize_str(AUTO),
            ModelChoice::Given(m) => m.serialize(s),
        }
    }
}

impl ModelChoice {
    /// `auto`, a built-in name or the path of a model TOML file.
    pub fn load(name_or_path: &str) -> Result<ModelChoice> {
        if name_or_path == AUTO {
            Ok(ModelChoice::Auto)
        } else {
            ModelSpec::load(name_or_path).map(ModelChoice::Given)
        }
    }

    /// The model for a cube whose noise correlation is `c`, with `c`'s correlation length
    /// ([`ModelSpec::with_noise_correlation`]).
    pub fn for_cube(&self, c: &SpatialCorrelation) -> Result<ModelSpec> {
        let spec = match self {
            ModelChoice::Auto => ModelSpec::builtin(if c.correlated() {
                AUTO_CORRELATED
            } else {
                AUTO_INDEPENDENT
            })?,
            ModelChoice::Given(s) => s.clone(),
        };
        Ok(spec.with_noise_correlation(c))
    }
}
