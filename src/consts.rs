//! Physical constants and MaNGA facts used throughout.

/// Speed of light in vacuum, km/s.
pub const C_KMS: f64 = 299_792.458;

/// MaNGA DRP3PIXMASK bit 10: DONOTUSE.
pub const MANGA_DONOTUSE_BIT: u32 = 10;
/// MaNGA DRP3PIXMASK bit 3: FORESTAR (a foreground star covers the spaxel).
pub const MANGA_FORESTAR_BIT: u32 = 3;

/// Galaxy redshifts velmap accepts, open interval (dimensionless): from a slight blueshift
/// (nearby galaxies) to z = 10, for `--z` and for a file's `Z` header keyword.
pub const Z_RANGE: (f64, f64) = (-0.01, 10.0);
