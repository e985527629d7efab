//! The [`Cube`] and [`Spectrum`] types, the readers and the writer, and spaxel selection.
//!
//! Every supported input (a MaNGA LOGCUBE, a MUSE-style cube, a file of spectra as rows,
//! a text spectrum, a MaStar template) is read into one [`Cube`]: a grid of `nx × ny`
//! spaxels, each with a spectrum on a common wavelength axis. A file of `N` spectra is a
//! cube with `nx = N`, `ny = 1`.
//!
//! Storage is spaxel-major: the spectrum of spaxel `(x, y)` is the contiguous slice
//! `[(y * nx + x) * nwave .. + nwave]` of `flux`, `ivar` and `good`. (FITS stores the
//! wavelength axis slowest; the readers transpose.)

pub mod correlation;
pub mod info;
pub mod noise_measure;
pub mod read;
pub mod select;
pub mod write;

pub use read::read;
pub use write::write_logcube;

/// What kind of file a cube was read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CubeKind {
    /// MaNGA DRP LOGCUBE (FLUX, IVAR, MASK, WAVE HDUs).
    MangaLogcube,
    /// MUSE-style cube (DATA, STAT, DQ; linear wavelength axis from WCS keywords).
    MuseCube,
    /// Spectra as rows of image HDUs (the MaNGA DAP test-spectra layout).
    SpectrumRows,
    /// A four-column text spectrum (wavelength, flux, ivar, good flag).
    TextSpectrum,
    /// A 1-D template spectrum (MaStar SSP: primary HDU flux, log-linear WCS).
    Template,
}

/// Whether the wavelengths are in vacuum or air.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WaveMedium {
    Vacuum,
    Air,
}

/// Facts read from the file's headers, kept to identify the data and to write outputs
/// on the same grid.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct CubeMeta {
    /// The file the cube was read from (empty for a simulated cube).
    pub path: String,
    /// MaNGA PLATEIFU (or OBJECT for other instruments), when present.
    pub object: Option<String>,
    /// Target right ascension, degrees (OBJRA / RA).
    pub ra_deg: Option<f64>,
    /// Target declination, degrees (OBJDEC / DEC).
    pub dec_deg: Option<f64>,
    /// Flux unit (BUNIT of the flux HDU).
    pub bunit: Option<String>,
    /// Redshift given by the file (e.g. the DAP test spectra's Z, or a mock's), if any.
    pub redshift: Option<f64>,
    /// Spatial WCS cards of the flux HDU (CTYPE1/2, CRVAL1/2, CRPIX1/2, CD1_1 ..),
    /// copied verbatim so that outputs land on the same sky grid.
    pub spatial_wcs: Vec<(String, HeaderValue)>,
    /// Per-spaxel redshifts given by the file (the DAP test spectra's Z HDU), in spaxel
    /// order; empty when the file gives none.
    #[serde(default)]
    pub spaxel_redshift: Vec<f64>,
    /// The spatial correlation of the noise: from the file's `RCORREL` (else `GCORREL`,
    /// `ICORREL`, `ZCORREL`) table, else MaNGA's Westfall et al. (2019) Gaussian; see
    /// [`correlation`]. It sets the distances that keep edges and patches beyond it.
    #[serde(default)]
    pub noise_correlation: correlation::SpatialCorrelation,
    /// The keyword cards of the file's primary header `(key, value, comment)` in order,
    /// without the structural ones (SIMPLE, BITPIX, NAXISn, EXTEND, checksums); copied into
    /// the primary header of the map products (the DAP copies the DRP's). Not kept in the
    /// JSON summaries.
    #[serde(skip)]
    pub primary_header: Vec<(String, HeaderValue, String)>,
}

/// A header card value kept for copying into outputs.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(untagged)]
pub enum HeaderValue {
    Float(f64),
    Int(i64),
    Str(String),
}

/// A spectral cube on a spatial grid. See the module docs for the memory layout.
#[derive(Debug, Clone)]
pub struct Cube {
    pub kind: CubeKind,
    /// Spaxels along FITS NAXIS1.
    pub nx: usize,
    /// Spaxels along FITS NAXIS2.
    pub ny: usize,
    /// Wavelength of each pixel, Angstrom, strictly increasing.
    pub wave_aa: Vec<f64>,
    pub medium: WaveMedium,
    /// Flux, spaxel-major (`nx * ny * nwave`), in the unit `meta.bunit`.
    pub flux: Vec<f32>,
    /// Inverse variance of the flux, same layout; 0 where unknown.
    pub ivar: Vec<f32>,
    /// Good-pixel flag, same layout: finite flux, finite ivar > 0 and no
    /// DONOTUSE/FORESTAR (or DQ) flag.
    pub good: Vec<bool>,
    /// Spectral resolution R = λ/FWHM per pixel (SPECRES/SRES), when the file has it.
    pub specres: Option<Vec<f64>>,
    pub meta: CubeMeta,
}

impl Cube {
    /// Number of wavelength pixels.
    pub fn nwave(&self) -> usize {
        self.wave_aa.len()
    }
    /// Number of spaxels, `nx * ny`.
    pub fn nspaxels(&self) -> usize {
        self.nx * self.ny
    }
    /// Flat index of spaxel `(x, y)`.
    pub fn index(&self, x: usize, y: usize) -> usize {
        y * self.nx + x
    }
    /// `(x, y)` of flat index `i`.
    pub fn xy(&self, i: usize) -> (usize, usize) {
        (i % self.nx, i / self.nx)
    }
    fn range(&self, i: usize) -> std::ops::Range<usize> {
        let n = self.nwave();
        i * n..(i + 1) * n
    }
    /// The flux of spaxel `i` (flat index).
    pub fn flux_of(&self, i: usize) -> &[f32] {
        &self.flux[self.range(i)]
    }
    /// The inverse variance of spaxel `i`.
    pub fn ivar_of(&self, i: usize) -> &[f32] {
        &self.ivar[self.range(i)]
    }
    /// The good-pixel flags of spaxel `i`.
    pub fn good_of(&self, i: usize) -> &[bool] {
        &self.good[self.range(i)]
    }
    /// The spectrum of spaxel `i` as an owned, f64 [`Spectrum`].
    pub fn spectrum(&self, i: usize) -> Spectrum {
        Spectrum {
            wave_aa: self.wave_aa.clone(),
            flux: self.flux_of(i).iter().map(|&v| v as f64).collect(),
            ivar: self.ivar_of(i).iter().map(|&v| v as f64).collect(),
            good: self.good_of(i).to_vec(),
        }
    }
}

/// One spectrum: wavelengths (Angstrom, increasing), flux, inverse variance and
/// good-pixel flags, all the same length. Bad pixels keep whatever values they had;
/// only `good` says whether they may be used.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    pub wave_aa: Vec<f64>,
    pub flux: Vec<f64>,
    pub ivar: Vec<f64>,
    pub good: Vec<bool>,
}

impl Spectrum {
    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.wave_aa.len()
    }
    /// True when the spectrum has no pixel.
    pub fn is_empty(&self) -> bool {
        self.wave_aa.is_empty()
    }
    /// Number of good pixels.
    pub fn n_good(&self) -> usize {
        self.good.iter().filter(|&&g| g).count()
    }
}
