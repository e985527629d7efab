//! Emission-line and sky-line masks.
//!
//! A "stellar" velocity from cross-correlation follows whatever features the spectra share; gas
//! emission lines move with the gas and sky lines do not move at all. So by default velmap
//! masks, in the observed frame of a galaxy at redshift `z` (vacuum wavelengths, Å):
//!
//! - gas lines, each over `λ_rest (1 + z) (1 ± gas_half_width_kms / c)` (default ±450 km/s:
//!   rotation up to ±300 km/s plus about 2.5 σ of a 60 km/s wide line):
//!   [OII] 3727.09, 3729.88; Hδ 4102.89; Hγ 4341.69; Hβ 4862.68; [OIII] 4960.30, 5008.24;
//!   HeI 5877.25; NaI D 5891.58, 5897.56 (its interstellar absorption follows the gas, not
//!   the stars: on 7991-12701 the NaD window alone gives +104 km/s against +150 elsewhere);
//!   [OI] 6302.05, 6365.54; [NII] 6549.86, 6585.27; Hα 6564.61; [SII] 6718.29, 6732.67
//!   (vacuum rest wavelengths from the MaNGA DAP line lists);
//! - sky lines, each over `λ ± sky_half_width_aa` (default ±4 Å, about 1.5 instrumental FWHM
//!   of MaNGA at 5600 Å): [OI] 5578.89, NaI 5891.58 and 5897.56 (street-light sodium),
//!   [OI] 6302.05 and 6365.54 (vacuum); and optionally (`oh`, default off) the 24 strong OH
//!   lines of the Meinel bands from 6866 to 8961 Å listed in [`OH_LINES_AA`]. Sky
//!   subtraction leaves residuals there that DRP cubes do not flag and IVAR does not
//!   describe; at a fixed observed wavelength they correlate with themselves in every pair
//!   and pull its velocity difference towards 0;
//! - everything redder than `max_wave_aa` (observed, default 7700 Å): beyond it MaNGA spectra
//!   are dominated by OH sky and H₂O telluric residuals that sit at the same observed
//!   wavelength in every spaxel and pull velocity differences towards 0 (on 7991-12701,
//!   250 Å windows there give −79, +66, −26 km/s for a true +160); the DAP's own stellar
//!   kinematics stop at 7400 Å rest for the same reason (the MILES range). Set it to
//!   infinity to keep the red end (mocks without sky can use it);
//! - optionally (`telluric`, default off) the 257 telluric absorption regions of the bundled
//!   list `telluric.txt` (start Å, end Å, depth, centre Å; from the velmap data folder for
//!   MaNGA 7991-12701, SDSS-IV MaNGA public data, free to use with the SDSS acknowledgement).
//!
//! [`LineMask::none`] masks nothing (`--no-line-mask`).

use crate::consts::C_KMS;

/// Vacuum rest wavelengths (Å) of the gas emission lines masked by default.
pub const GAS_LINES_AA: [(&str, f64); 17] = [
    ("[OII]3727", 3727.092),
    ("[OII]3729", 3729.875),
    ("Hdelta", 4102.892),
    ("Hgamma", 4341.692),
    ("Hbeta", 4862.683),
    ("[OIII]4960", 4960.295),
    ("[OIII]5008", 5008.240),
    ("HeI5877", 5877.249),
    ("NaD5892-ISM", 5891.583),
    ("NaD5898-ISM", 5897.558),
    ("[OI]6302", 6302.046),
    ("[OI]6365", 6365.535),
    ("[NII]6550", 6549.86),
    ("Halpha", 6564.608),
    ("[NII]6585", 6585.27),
    ("[SII]6718", 6718.295),
    ("[SII]6733", 6732.674),
];

/// Vacuum observed-frame wavelengths (Å) of the strong sky lines masked by default.
pub const SKY_LINES_AA: [(&str, f64); 5] = [
    ("[OI]5577", 5578.887),
    ("NaI5890", 5891.583),
    ("NaI5896", 5897.558),
    ("[OI]6300", 6302.046),
    ("[OI]6364", 6365.535),
];

/// Vacuum observed-frame wavelengths (Å) of the strong OH night-sky lines masked with
/// `LineMaskConfig::oh`: the Meinel bands' strongest lines from 6800 to 9000 Å, air
/// wavelengths of Osterbrock et al. 1996 (PASP 108, 277; CDS III/211) converted to vacuum
/// with the IAU formula (Morton 2000). Between 6800 Å and the default red end of 7700 Å these
/// are the 7-2 band (6866, 6925, 6951), the 8-3 band (7278-7404) and the 9-4 band's start
/// (7526, 7574); the rest matter only with a redder `max_wave_aa`.
pub const OH_LINES_AA: [(&str, f64); 24] = [
    ("OH6864", 6865.849),
    ("OH6923", 6925.130),
    ("OH6949", 6950.853),
    ("OH7276", 7278.410),
    ("OH7316", 7318.298),
    ("OH7341", 7342.907),
    ("OH7369", 7371.278),
    ("OH7402", 7403.724),
    ("OH7524", 7526.154),
    ("OH7572", 7573.831),
    ("OH7751", 7752.773),
    ("OH7794", 7796.257),
    ("OH7822", 7823.655),
    ("OH7914", 7915.885),
    ("OH7965", 7966.841),
    ("OH7993", 7995.531),
    ("OH8345", 8346.896),
    ("OH8399", 8401.478),
    ("OH8430", 8432.491),
    ("OH8465", 8467.534),
    ("OH8827", 8829.520),
    ("OH8886", 8888.290),
    ("OH8920", 8922.084),
    ("OH8958", 8960.543),
];

/// The bundled telluric region list (start Å, end Å, depth, centre Å per line).
const TELLURIC_TXT: &str = include_str!("telluric.txt");

/// What to mask and how wide.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct LineMaskConfig {
    /// Mask the gas emission lines at the galaxy's redshift. Default true.
    pub gas: bool,
    /// Half-width of each gas-line mask, km/s about the line at redshift z. Default 450.
    pub gas_half_width_kms: f64,
    /// Mask the strong sky lines (observed frame). Default true.
    pub sky: bool,
    /// With `sky`: mask the strong OH lines of [`OH_LINES_AA`] too. Default false (the five
    /// atomic sky lines alone); see docs/method.md "OH sky lines" for what it gains on the
    /// realistic mocks and on real redshifts, and why it is not the default (the real pair).
    pub oh: bool,
    /// Half-width of each sky-line mask, Å. Default 4.
    pub sky_half_width_aa: f64,
    /// Mask the bundled telluric absorption regions (observed frame). Default false.
    pub telluric: bool,
    /// Mask everything redder than this observed wavelength, Å (sky/telluric-dominated red
    /// end). `f64::INFINITY` = keep all. Default 7700.
    pub max_wave_aa: f64,
    /// Mask everything bluer than this rest-frame wavelength, Å, at the galaxy's redshift
    /// (λ < `min_rest_aa` (1 + z)): the region of the Balmer break, the high-order Balmer
    /// series and Ca H + Hε, whose features change shape with stellar age and metallicity.
    /// 0 = keep all.
    pub min_rest_aa: f64,
}

impl Default for LineMaskConfig {
    fn default() -> Self {
        LineMaskConfig {
            gas: true,
            gas_half_width_kms: 450.0,
            sky: true,
            oh: false,
            sky_half_width_aa: 4.0,
            telluric: false,
            max_wave_aa: 7700.0,
            min_rest_aa: 0.0,
        }
    }
}

/// A set of masked observed-frame wavelength intervals (vacuum Å), sorted and merged.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct LineMask {
    /// Masked intervals `[lo, hi]`, Å, sorted by `lo`, non-overlapping.
    pub intervals_aa: Vec<(f64, f64)>,
}

impl LineMask {
    /// Mask nothing.
    pub fn none() -> Self {
        LineMask {
            intervals_aa: Vec::new(),
        }
    }

    /// The default mask (gas lines ± `gas_half_width_kms` at redshift `z`, sky lines ± 4 Å,
    /// nothing redder than 7700 Å).
    pub fn new(z: f64, gas_half_width_kms: f64) -> Self {
        Self::with_config(
            z,
            &LineMaskConfig {
                gas_half_width_kms,
                ..Default::default()
            },
        )
    }

    /// The mask described by `cfg` for a galaxy at redshift `z` (gas lines at
    /// λ_rest (1 + z); sky and telluric lines do not depend on z).
    pub fn with_config(z: f64, cfg: &LineMaskConfig) -> Self {
        let mut iv = Vec::new();
        if cfg.gas && z.is_finite() && z > -1.0 {
            let f = cfg.gas_half_width_kms / C_KMS;
            for &(_, l0) in GAS_LINES_AA.iter() {
                let c = l0 * (1.0 + z);
                iv.push((c * (1.0 - f), c * (1.0 + f)));
            }
        }
        if cfg.sky {
            let oh: &[(&str, f64)] = if cfg.oh { &OH_LINES_AA } else { &[] };
            for &(_, l) in SKY_LINES_AA.iter().chain(oh) {
                iv.push((l - cfg.sky_half_width_aa, l + cfg.sky_half_width_aa));
            }
        }
        if cfg.telluric {
            iv.extend(telluric_regions());
        }
        if cfg.max_wave_aa.is_finite() {
            iv.push((cfg.max_wave_aa, f64::MAX));
        }
        if cfg.min_rest_aa > 0.0 && z.is_finite() && z > -1.0 {
            iv.push((0.0, cfg.min_rest_aa * (1.0 + z)));
        }
        Self::from_intervals(iv)
    }

    /// A mask from arbitrary intervals (Å); they are sorted and merged.
    pub fn from_intervals(mut iv: Vec<(f64, f64)>) -> Self {
        iv.retain(|(a, b)| a.is_finite() && b.is_finite() && b >= a);
        iv.sort_by(|a, b| a.0.partial_cmp(&b.0).unwrap());
        let mut out: Vec<(f64, f64)> = Vec::with_capacity(iv.len());
        for (a, b) in iv {
            match out.last_mut() {
                Some(last) if a <= last.1 => last.1 = last.1.max(b),
                _ => out.push((a, b)),
            }
        }
        LineMask { intervals_aa: out }
    }

    /// True when nothing is masked.
    pub fn is_empty(&self) -> bool {
        self.intervals_aa.is_empty()
    }

    /// Whether wavelength `lambda_aa` (Å) is masked.
    pub fn is_masked(&self, lambda_aa: f64) -> bool {
        // First interval whose hi >= lambda.
        let k = self.intervals_aa.partition_point(|&(_, hi)| hi < lambda_aa);
        k < self.intervals_aa.len() && self.intervals_aa[k].0 <= lambda_aa
    }

    /// The masked flag (true = masked) for each wavelength of `wave_aa`.
    pub fn flags(&self, wave_aa: &[f64]) -> Vec<bool> {
        wave_aa.iter().map(|&l| self.is_masked(l)).collect()
    }
}

/// The bundled telluric regions `(start, end)`, Å.
pub fn telluric_regions() -> Vec<(f64, f64)> {
    TELLURIC_TXT
        .lines()
        .filter_map(|l| {
            let mut it = l.split_whitespace().map(|t| t.parse::<f64>());
            match (it.next(), it.next()) {
                (Some(Ok(a)), Some(Ok(b))) => Some((a, b)),
                _ => None,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halpha_masked_at_redshift() {
        let m = LineMask::new(0.0282, 450.0);
        let ha = 6564.608 * 1.0282;
        assert!(m.is_masked(ha));
        assert!(m.is_masked(ha * (1.0 + 400.0 / C_KMS)));
        assert!(!m.is_masked(6000.0));
        assert!(m.is_masked(5578.9));
        assert!(!m.is_masked(5584.0));
        assert!(LineMask::none().flags(&[5578.9, ha]).iter().all(|&f| !f));
    }

    #[test]
    fn oh_lines_masked_only_when_switched_on() {
        let on = LineMaskConfig {
            oh: true,
            max_wave_aa: f64::INFINITY,
            ..Default::default()
        };
        let off = LineMaskConfig {
            oh: false,
            ..on.clone()
        };
        let (m_on, m_off) = (
            LineMask::with_config(0.0, &on),
            LineMask::with_config(0.0, &off),
        );
        // OH 8-3 P1 7340.885 Å in air is 7342.91 Å in vacuum (n(air) - 1 = 2.75e-4 there).
        assert!(m_on.is_masked(7342.9) && !m_off.is_masked(7342.9));
        assert!(m_on.is_masked(8960.5) && !m_off.is_masked(8960.5));
        assert!(!m_on.is_masked(7330.0));
        // The atomic lines stay masked either way.
        assert!(m_on.is_masked(5578.9) && m_off.is_masked(5578.9));
        // Sorted, inside 6800-9000 Å, and each at least two mask widths from the next.
        for w in OH_LINES_AA.windows(2) {
            assert!(w[1].1 - w[0].1 > 2.0 * on.sky_half_width_aa, "{w:?}");
        }
        assert!(OH_LINES_AA
            .iter()
            .all(|&(_, l)| (6800.0..9000.0).contains(&l)));
    }

    #[test]
    fn telluric_list_parses() {
        let t = telluric_regions();
        assert_eq!(t.len(), 257);
        assert!(t.iter().all(|(a, b)| b > a && *a > 5000.0));
    }

    #[test]
    fn intervals_merge() {
        let m = LineMask::from_intervals(vec![(10.0, 20.0), (15.0, 30.0), (40.0, 41.0)]);
        assert_eq!(m.intervals_aa, vec![(10.0, 30.0), (40.0, 41.0)]);
    }
}
