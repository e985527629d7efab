//! Where a map's spaxels are on the sky, for the figures: sky offsets in arcsec from the
//! cube's spatial WCS, the compass, the PSF and the object name; and the angular scale
//! (kpc per arcsec) at a redshift.
//!
//! Offsets are the tangent-plane offsets of the WCS's linear part (`CDi_j`, else
//! `PCi_j × CDELTi`, else `CDELTi`, else `CROTA2` with `CDELTi`): ΔRA·cos δ (east) and ΔDec
//! (north) in arcsec, exact to ~1e-8 relative over an IFU's 30″. Map figures put east to
//! the left and north up, as on the sky, so a rotated cube's spaxels are drawn as rotated
//! squares and the compass shows where the cube's +x and +y point.
//!
//! Without a celestial WCS (a plain image, a hand-made cube) the figures assume
//! [`DEFAULT_SPAXEL_ARCSEC`] spaxels with north up and east to the left (MaNGA's layout)
//! and say so in the axis label.

use crate::cube::{CubeMeta, HeaderValue};

/// The spaxel size assumed without a WCS, arcsec (MaNGA's 0.5″ cube spaxels).
pub const DEFAULT_SPAXEL_ARCSEC: f64 = 0.5;

/// The PSF FWHM assumed for a MaNGA-like cube whose header gives none, arcsec (MaNGA's
/// reconstructed r-band PSF is 2.5″ FWHM on average; Law et al. 2016).
pub const DEFAULT_PSF_FWHM_ARCSEC: f64 = 2.5;

/// The PSF circle a map figure draws.
#[derive(Debug, Clone, PartialEq)]
pub struct Psf {
    /// FWHM, arcsec.
    pub fwhm_arcsec: f64,
    /// Where it came from: a header keyword (`RFWHM`, …) or "assumed".
    pub source: String,
}

/// The sky frame of a map figure: the spaxel grid, its WCS, the origin of the offsets and
/// the decorations (reference spaxel, PSF, object name).
#[derive(Debug, Clone, PartialEq)]
pub struct MapFrame {
    pub nx: usize,
    pub ny: usize,
    /// arcsec on the sky per spaxel step, `[[dE/dx, dE/dy], [dN/dx, dN/dy]]` (E toward +RA,
    /// N toward +Dec).
    pub cd_arcsec: [[f64; 2]; 2],
    /// Whether `cd_arcsec` is the cube's WCS (`false`: assumed, see the module docs).
    pub from_wcs: bool,
    /// The zero-based spaxel position the offsets are measured from.
    pub origin: (f64, f64),
    /// What the origin is, for the axis labels ("reference spaxel", "cube centre").
    pub origin_name: String,
    /// A spaxel to mark with a cross (the reference), zero-based.
    pub reference: Option<(usize, usize)>,
    /// The PSF circle, if any.
    pub psf: Option<Psf>,
    /// The object's name for the titles (empty: none).
    pub object: String,
}

fn card_f64(v: &HeaderValue) -> Option<f64> {
    match v {
        HeaderValue::Float(f) => Some(*f),
        HeaderValue::Int(i) => Some(*i as f64),
        HeaderValue::Str(s) => s.trim().parse().ok(),
    }
}

/// The linear part of a spatial WCS given as `(key, value)` cards, in degrees per pixel
/// step, `[[dE/dx, dE/dy], [dN/dx, dN/dy]]`; `None` unless CTYPE1 is a right ascension
/// (`RA--…`) and CTYPE2 a declination, or the matrix is singular.
pub fn wcs_matrix_deg(cards: &[(String, HeaderValue)]) -> Option<[[f64; 2]; 2]> {
    let get = |k: &str| {
        cards
            .iter()
            .find(|(key, _)| key == k)
            .and_then(|(_, v)| card_f64(v))
    };
    let s = |k: &str| {
        cards
            .iter()
            .find(|(key, _)| key == k)
            .and_then(|(_, v)| match v {
                HeaderValue::Str(s) => Some(s.trim().to_ascii_uppercase()),
                _ => None,
            })
    };
    let (c1, c2) = (s("CTYPE1")?, s("CTYPE2")?);
    if !(c1.starts_with("RA") && c2.starts_with("DEC")) {
        return None;
    }
    let cd = |i: usize, j: usize| get(&format!("CD{i}_{j}"));
    let m = if (1..=2).any(|i| (1..=2).any(|j| cd(i, j).is_some())) {
        [
            [cd(1, 1).unwrap_or(0.0), cd(1, 2).unwrap_or(0.0)],
            [cd(2, 1).unwrap_or(0.0), cd(2, 2).unwrap_or(0.0)],
        ]
    } else {
        let (d1, d2) = (get("CDELT1")?, get("CDELT2")?);
        let has_pc = (1..=2).any(|i| (1..=2).any(|j| get(&format!("PC{i}_{j}")).is_some()));
        if has_pc {
            let pc = |i: usize, j: usize| {
                get(&format!("PC{i}_{j}")).unwrap_or(f64::from(u8::from(i == j)))
            };
            [
                [d1 * pc(1, 1), d1 * pc(1, 2)],
                [d2 * pc(2, 1), d2 * pc(2, 2)],
            ]
        } else {
            // AIPS convention: CROTA2 rotates the pixel axes counter-clockwise.
            let r = get("CROTA2").unwrap_or(0.0).to_radians();
            let (c, sn) = (r.cos(), r.sin());
            [[d1 * c, -d2 * sn], [d1 * sn, d2 * c]]
        }
    };
    let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    (m.iter().flatten().all(|v| v.is_finite()) && det != 0.0).then_some(m)
}

/// The PSF FWHM from a primary header, arcsec: MaNGA's `RFWHM` (r band), else `GFWHM`,
/// `IFWHM`, `ZFWHM`, else a generic `PSFFWHM`/`FWHM`/`SEEING`; with the keyword used.
pub fn header_psf(primary: &[(String, HeaderValue, String)]) -> Option<Psf> {
    for k in [
        "RFWHM", "GFWHM", "IFWHM", "ZFWHM", "PSFFWHM", "FWHM", "SEEING",
    ] {
        if let Some(v) = primary
            .iter()
            .find(|(key, _, _)| key == k)
            .and_then(|(_, v, _)| card_f64(v))
        {
            if v.is_finite() && v > 0.0 && v < 60.0 {
                return Some(Psf {
                    fwhm_arcsec: v,
                    source: k.to_string(),
                });
            }
        }
    }
    None
}

/// The object's name: `meta.object` (PLATEIFU, OBJECT), else the primary header's
/// `PLATEIFU`, `MANGAID`, `OBJECT`, else the input file's stem (`.fits`/`.gz` dropped),
/// else empty.
pub fn object_name(meta: &CubeMeta) -> String {
    if let Some(o) = meta.object.as_ref().filter(|o| !o.trim().is_empty()) {
        return o.trim().to_string();
    }
    for k in ["PLATEIFU", "MANGAID", "OBJECT"] {
        if let Some((_, HeaderValue::Str(s), _)) =
            meta.primary_header.iter().find(|(key, _, _)| key == k)
        {
            if !s.trim().is_empty() {
                return s.trim().to_string();
            }
        }
    }
    let name = std::path::Path::new(&meta.path)
        .file_name()
        .and_then(|f| f.to_str())
        .unwrap_or("");
    let mut stem = name;
    for ext in [".gz", ".fz", ".fits", ".fit", ".fts"] {
        stem = stem.strip_suffix(ext).unwrap_or(stem);
    }
    stem.to_string()
}

impl MapFrame {
    /// A frame without a WCS: `DEFAULT_SPAXEL_ARCSEC` spaxels, north up, east left, offsets
    /// from the grid's centre, no PSF, no name.
    pub fn assumed(nx: usize, ny: usize) -> Self {
        let s = DEFAULT_SPAXEL_ARCSEC;
        Self {
            nx,
            ny,
            cd_arcsec: [[-s, 0.0], [0.0, s]],
            from_wcs: false,
            origin: ((nx as f64 - 1.0) / 2.0, (ny as f64 - 1.0) / 2.0),
            origin_name: "cube centre".into(),
            reference: None,
            psf: None,
            object: String::new(),
        }
    }

    /// The frame of an `nx × ny` map of the cube described by `meta`, with offsets from
    /// the reference spaxel `reference` (zero-based): the WCS's matrix when it has a
    /// celestial one (else [`MapFrame::assumed`]'s), the PSF from the header (else
    /// [`DEFAULT_PSF_FWHM_ARCSEC`] for a cube with 0.5″ spaxels, else none), the object
    /// name ([`object_name`]).
    pub fn of_cube(meta: &CubeMeta, nx: usize, ny: usize, reference: (usize, usize)) -> Self {
        let mut f = Self::assumed(nx, ny);
        if let Some(m) = wcs_matrix_deg(&meta.spatial_wcs) {
            f.cd_arcsec = [
                [3600.0 * m[0][0], 3600.0 * m[0][1]],
                [3600.0 * m[1][0], 3600.0 * m[1][1]],
            ];
            f.from_wcs = true;
        }
        f.origin = (reference.0 as f64, reference.1 as f64);
        f.origin_name = "reference spaxel".into();
        f.reference = Some(reference);
        f.psf = header_psf(&meta.primary_header).or_else(|| {
            ((f.spaxel_arcsec() - DEFAULT_SPAXEL_ARCSEC).abs() < 0.01).then(|| Psf {
                fwhm_arcsec: DEFAULT_PSF_FWHM_ARCSEC,
                source: "assumed".into(),
            })
        });
        f.object = object_name(meta);
        f
    }

    /// Sky offset (east, north) in arcsec of the zero-based pixel position `(x, y)`.
    pub fn offset(&self, x: f64, y: f64) -> (f64, f64) {
        let (dx, dy) = (x - self.origin.0, y - self.origin.1);
        let m = &self.cd_arcsec;
        (m[0][0] * dx + m[0][1] * dy, m[1][0] * dx + m[1][1] * dy)
    }

    /// The spaxel size, arcsec (square root of the pixel area on the sky).
    pub fn spaxel_arcsec(&self) -> f64 {
        let m = &self.cd_arcsec;
        (m[0][0] * m[1][1] - m[0][1] * m[1][0]).abs().sqrt()
    }

    /// The four sky corners (east, north) of spaxel `(x, y)`, arcsec.
    pub fn spaxel_corners(&self, x: usize, y: usize) -> [(f64, f64); 4] {
        let (x, y) = (x as f64, y as f64);
        [
            self.offset(x - 0.5, y - 0.5),
            self.offset(x + 0.5, y - 0.5),
            self.offset(x + 0.5, y + 0.5),
            self.offset(x - 0.5, y + 0.5),
        ]
    }

    /// `(east_min, east_max, north_min, north_max)` covered by the grid, arcsec.
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let mut e = (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        );
        let (xm, ym) = (self.nx.max(1) - 1, self.ny.max(1) - 1);
        for (x, y) in [(0, 0), (xm, 0), (0, ym), (xm, ym)] {
            for (a, b) in self.spaxel_corners(x, y) {
                e = (e.0.min(a), e.1.max(a), e.2.min(b), e.3.max(b));
            }
        }
        e
    }

    /// Unit vectors, in pixel (x, y) coordinates, pointing north and east on the sky:
    /// the columns of the inverse of the WCS matrix, normalised.
    pub fn north_east_in_pixels(&self) -> ((f64, f64), (f64, f64)) {
        let m = &self.cd_arcsec;
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        // inverse = [[m11, -m01], [-m10, m00]] / det; north = inverse · (0, 1), east = · (1, 0)
        let unit = |v: (f64, f64)| {
            let n = v.0.hypot(v.1);
            (v.0 / n, v.1 / n)
        };
        let north = unit((-m[0][1] / det, m[0][0] / det));
        let east = unit((m[1][1] / det, -m[1][0] / det));
        (north, east)
    }

    /// Position angles (degrees east of north, in [0, 360)) on the sky of the pixel +x and
    /// +y axes.
    pub fn pixel_axes_pa(&self) -> (f64, f64) {
        let m = &self.cd_arcsec;
        let pa = |e: f64, n: f64| e.atan2(n).to_degrees().rem_euclid(360.0);
        (pa(m[0][0], m[1][0]), pa(m[0][1], m[1][1]))
    }

    /// The axis labels: ΔRA (east to the left) and ΔDec, arcsec from the origin.
    pub fn axis_labels(&self) -> (String, String) {
        let what = if self.from_wcs {
            String::new()
        } else {
            format!(", no WCS: {DEFAULT_SPAXEL_ARCSEC}″ spaxels assumed")
        };
        (
            format!(
                "ΔRA (arcsec from the {}; east left{what})",
                self.origin_name
            ),
            format!("ΔDec (arcsec from the {})", self.origin_name),
        )
    }

    /// `"<object>: <what>"`, or `what` without a name.
    pub fn title(&self, what: &str) -> String {
        if self.object.is_empty() {
            what.to_string()
        } else {
            format!("{}: {what}", self.object)
        }
    }
}

/// Hubble constant of the distance scale, km/s/Mpc (flat ΛCDM).
pub const H0_KMS_MPC: f64 = 70.0;
/// Matter density of the distance scale (flat ΛCDM, Ω_Λ = 1 − Ω_m, radiation neglected).
pub const OMEGA_M: f64 = 0.3;

/// Angular-diameter distance to redshift `z` in a flat ΛCDM cosmology with
/// H0 = [`H0_KMS_MPC`] and Ω_m = [`OMEGA_M`], Mpc: D_A = (c/H0) ∫₀^z dz'/E(z') / (1 + z),
/// E(z) = √(Ω_m (1+z)³ + 1 − Ω_m), by Simpson's rule on 2000 intervals (relative error
/// < 1e-10 for z < 10). NaN for z ≤ 0 or non-finite z.
pub fn angular_diameter_distance_mpc(z: f64) -> f64 {
    if !(z.is_finite() && z > 0.0) {
        return f64::NAN;
    }
    let e = |z: f64| 1.0 / (OMEGA_M * (1.0 + z).powi(3) + 1.0 - OMEGA_M).sqrt();
    let n = 2000;
    let h = z / n as f64;
    let mut s = e(0.0) + e(z);
    for k in 1..n {
        s += if k % 2 == 1 { 4.0 } else { 2.0 } * e(k as f64 * h);
    }
    let dc = crate::consts::C_KMS / H0_KMS_MPC * s * h / 3.0;
    dc / (1.0 + z)
}

/// Projected kpc per arcsec at redshift `z` ([`angular_diameter_distance_mpc`]); NaN for
/// z ≤ 0.
pub fn kpc_per_arcsec(z: f64) -> f64 {
    angular_diameter_distance_mpc(z) * 1000.0 * std::f64::consts::PI / 180.0 / 3600.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cards(v: &[(&str, HeaderValue)]) -> Vec<(String, HeaderValue)> {
        v.iter().map(|(k, v)| (k.to_string(), v.clone())).collect()
    }

    #[test]
    fn manga_wcs_offsets_and_compass() {
        let s = 0.5 / 3600.0;
        let f = HeaderValue::Float;
        let t = |s: &str| HeaderValue::Str(s.into());
        let meta = CubeMeta {
            object: Some("7991-12701".into()),
            spatial_wcs: cards(&[
                ("CTYPE1", t("RA---TAN")),
                ("CTYPE2", t("DEC--TAN")),
                ("CD1_1", f(-s)),
                ("CD2_2", f(s)),
            ]),
            primary_header: vec![("RFWHM".into(), f(2.61), "".into())],
            ..Default::default()
        };
        let fr = MapFrame::of_cube(&meta, 74, 74, (37, 36));
        assert!(fr.from_wcs);
        // +x is west (east offset decreases), +y north
        let (e, n) = fr.offset(39.0, 36.0);
        assert!((e + 1.0).abs() < 1e-9 && n.abs() < 1e-12);
        let (e, n) = fr.offset(37.0, 30.0);
        assert!(e.abs() < 1e-12 && (n + 3.0).abs() < 1e-9);
        assert!((fr.spaxel_arcsec() - 0.5).abs() < 1e-12);
        let (north, east) = fr.north_east_in_pixels();
        assert!((north.0).abs() < 1e-12 && (north.1 - 1.0).abs() < 1e-12);
        assert!((east.0 + 1.0).abs() < 1e-12 && east.1.abs() < 1e-12);
        assert_eq!(fr.psf.as_ref().unwrap().source, "RFWHM");
        assert_eq!(fr.title("velocity"), "7991-12701: velocity");
        assert!(fr.axis_labels().0.contains("reference spaxel"));
    }

    #[test]
    fn rotated_cd_matrix_analytic() {
        // Pixel axes rotated by θ = 30° (north is 30° from +y toward... ), east left handed:
        // CD = s · [[-cos θ, sin θ], [sin θ, cos θ]].
        let (s, th) = (0.5 / 3600.0, 30f64.to_radians());
        let f = HeaderValue::Float;
        let t = |s: &str| HeaderValue::Str(s.into());
        let meta = CubeMeta {
            spatial_wcs: cards(&[
                ("CTYPE1", t("RA---TAN")),
                ("CTYPE2", t("DEC--TAN")),
                ("CD1_1", f(-s * th.cos())),
                ("CD1_2", f(s * th.sin())),
                ("CD2_1", f(s * th.sin())),
                ("CD2_2", f(s * th.cos())),
            ]),
            ..Default::default()
        };
        let fr = MapFrame::of_cube(&meta, 10, 10, (0, 0));
        // one spaxel along +y: 0.5″ at PA θ (east of north)
        let (e, n) = fr.offset(0.0, 1.0);
        assert!((e - 0.5 * th.sin()).abs() < 1e-9 && (n - 0.5 * th.cos()).abs() < 1e-9);
        // one spaxel along +x: 0.5″ at PA θ + 270° (west rotated by θ)
        let (e, n) = fr.offset(1.0, 0.0);
        assert!((e + 0.5 * th.cos()).abs() < 1e-9 && (n - 0.5 * th.sin()).abs() < 1e-9);
        let (pax, pay) = fr.pixel_axes_pa();
        assert!(
            (pay - 30.0).abs() < 1e-9 && (pax - 300.0).abs() < 1e-9,
            "{pax} {pay}"
        );
        // north in pixels: (sin θ, cos θ) rotated back, i.e. (sin θ, cos θ) = (0.5, 0.866)
        let (north, east) = fr.north_east_in_pixels();
        assert!((north.0 - th.sin()).abs() < 1e-9 && (north.1 - th.cos()).abs() < 1e-9);
        assert!((east.0 + th.cos()).abs() < 1e-9 && (east.1 - th.sin()).abs() < 1e-9);
        // the same rotation as PC × CDELT and as CROTA2
        let pc = cards(&[
            ("CTYPE1", t("RA---TAN")),
            ("CTYPE2", t("DEC--TAN")),
            ("CDELT1", f(-s)),
            ("CDELT2", f(s)),
            ("PC1_1", f(th.cos())),
            ("PC1_2", f(-th.sin())),
            ("PC2_1", f(th.sin())),
            ("PC2_2", f(th.cos())),
        ]);
        let m = wcs_matrix_deg(&pc).unwrap();
        let cd = wcs_matrix_deg(&meta.spatial_wcs).unwrap();
        for i in 0..2 {
            for j in 0..2 {
                assert!((m[i][j] - cd[i][j]).abs() < 1e-15);
            }
        }
        let crota = cards(&[
            ("CTYPE1", t("RA---TAN")),
            ("CTYPE2", t("DEC--TAN")),
            ("CDELT1", f(-s)),
            ("CDELT2", f(s)),
            ("CROTA2", f(-30.0)),
        ]);
        let m = wcs_matrix_deg(&crota).unwrap();
        for i in 0..2 {
            for j in 0..2 {
                assert!((m[i][j] - cd[i][j]).abs() < 1e-15, "{m:?} {cd:?}");
            }
        }
        // no celestial WCS: assumed 0.5″, north up, PSF assumed
        let fr = MapFrame::of_cube(&CubeMeta::default(), 10, 10, (5, 5));
        assert!(!fr.from_wcs);
        assert_eq!(fr.psf.as_ref().unwrap().source, "assumed");
        assert!(fr.axis_labels().0.contains("assumed"));
    }

    #[test]
    fn object_names() {
        let mut m = CubeMeta {
            path: "/data/manga-7991-12701-LOGCUBE.fits.gz".into(),
            ..Default::default()
        };
        assert_eq!(object_name(&m), "manga-7991-12701-LOGCUBE");
        m.primary_header = vec![(
            "MANGAID".into(),
            HeaderValue::Str("1-24246".into()),
            String::new(),
        )];
        assert_eq!(object_name(&m), "1-24246");
        m.object = Some("7991-12701".into());
        assert_eq!(object_name(&m), "7991-12701");
    }

    #[test]
    fn distances() {
        // flat ΛCDM H0 = 70, Ωm = 0.3 (Ω_r = 0): D_A(z = 0.1) = 380.413 Mpc (scipy quad
        // of the same integral), 1″ = 1.8443 kpc; at 7991-12701's z = 0.0367, 0.7289 kpc
        let d = angular_diameter_distance_mpc(0.1);
        assert!((d - 380.413).abs() < 0.01, "{d}");
        assert!((kpc_per_arcsec(0.1) - 1.84430).abs() < 1e-4);
        assert!((kpc_per_arcsec(0.0367) - 0.72892).abs() < 1e-4);
        // small z: D_A → cz/H0
        let z = 1e-4;
        let d = angular_diameter_distance_mpc(z);
        assert!((d / (crate::consts::C_KMS * z / 70.0) - 1.0).abs() < 1e-3);
        assert!(kpc_per_arcsec(0.0).is_nan());
    }
}
