//! One pair (A, B): the bins, both directions' searches over them, and the combination.
//!
//! # Bins
//!
//! `n_bins` (4) bins of equal pixel count on B's grid (equal width in ln λ, i.e. in velocity),
//! spanning the pixels where B is usable and A's model is valid at the search centre. The
//! mirror uses the same wavelength limits carried into A's frame by the search centre, so each
//! bin holds the same spectral features in both directions. Or give `bin_edges_aa`.
//!
//! After the combination, the relative broadening of the pair (`broadening.rs`) where both
//! spectra carry their held-out versions.
//!
//! Two spaxels of one cube share part of their noise ([`estimate_pair_shared`], `shared.rs`);
//! [`estimate_pair`] is the estimate for spectra whose noise is independent.

use super::broadening::measure;
use super::search::{Direction, Work};
use super::shared::SharedNoise;
use super::{combine, BinEstimate, PairConfig, PairEstimate, Prepared};
use crate::consts::C_KMS;

/// The bins' wavelength limits (B frame, Å): explicit, or equal pixel counts over the pixels
/// where B is usable and A's model is valid at the search centre.
fn bin_limits(a: &Prepared, b: &Prepared, cfg: &PairConfig, buf: &mut Work) -> Vec<(f64, f64)> {
    if let Some(e) = &cfg.bin_edges_aa {
        return e.windows(2).map(|w| (w[0], w[1])).collect();
    }
    let dir = Direction::new(a, b, 1.0, Vec::new(), None);
    let n = b.len();
    dir.fill(cfg.center_kms, 0, n, buf);
    let first = (0..n).find(|&i| b.usable[i] && buf.cov[i] > 0.0);
    let last = (0..n).rev().find(|&i| b.usable[i] && buf.cov[i] > 0.0);
    let (first, last) = match (first, last) {
        (Some(f), Some(l)) if l > f => (f, l),
        _ => return Vec::new(),
    };
    let npx = last - first + 1;
    let nb = cfg.n_bins;
    (0..nb)
        .map(|j| {
            let s = first + j * npx / nb;
            let e = first + (j + 1) * npx / nb; // exclusive
                                                // Limits halfway between pixels so that no pixel is on a boundary.
            let lo = if s == 0 {
                b.wave_aa[0] * (1.0 - 1e-9)
            } else {
                (b.wave_aa[s - 1] * b.wave_aa[s]).sqrt()
            };
            let hi = if e >= n {
                b.wave_aa[n - 1] * (1.0 + 1e-9)
            } else {
                (b.wave_aa[e - 1] * b.wave_aa[e]).sqrt()
            };
            (lo, hi)
        })
        .collect()
}

/// The pairwise estimate between `a` and `b` (see [the module docs](crate::xcorr)): dv = v_B − v_A,
/// for spectra whose noise is independent ([`estimate_pair_shared`] with none shared).
///
/// `cfg` must be valid ([`PairConfig::validate`]); an invalid one gives a no-fit estimate.
pub fn estimate_pair(a: &Prepared, b: &Prepared, cfg: &PairConfig) -> PairEstimate {
    estimate_pair_shared(a, b, None, cfg)
}

/// [`estimate_pair`] for spectra that share part of their noise (two spaxels of one cube):
/// its expected part of the correlation is removed at every trial shift (`shared.rs`).
pub fn estimate_pair_shared(
    a: &Prepared,
    b: &Prepared,
    shared: Option<SharedNoise>,
    cfg: &PairConfig,
) -> PairEstimate {
    if cfg.validate().is_err() {
        return combine(
            Vec::new(),
            &PairConfig {
                min_bins_pass: 1,
                ..PairConfig::default()
            },
        );
    }
    let mut buf = Work::new(a.len().max(b.len()));
    let limits = bin_limits(a, b, cfg, &mut buf);
    if limits.is_empty() {
        let bins = (0..cfg.n_bins)
            .map(|_| BinEstimate {
                lo_aa: f64::NAN,
                hi_aa: f64::NAN,
                dv_ab_kms: None,
                dv_ba_kms: None,
                at_edge_ab: false,
                at_edge_ba: false,
                pass: false,
                c_min: f64::INFINITY,
                sd_kms: f64::NAN,
            })
            .collect();
        return combine(bins, cfg);
    }
    let nl = limits.len();
    let scale_a = 1.0 / (1.0 + cfg.center_kms / C_KMS);
    let range_b: Vec<(usize, usize)> = limits
        .iter()
        .enumerate()
        .map(|(j, &(l, h))| b.pixel_range(l, h, 1.0, j + 1 == nl))
        .collect();
    let range_a: Vec<(usize, usize)> = limits
        .iter()
        .enumerate()
        .map(|(j, &(l, h))| a.pixel_range(l, h, scale_a, j + 1 == nl))
        .collect();
    // Each bin's Cramér-Rao error from both spectra's information over its pixels; unknown
    // (NaN) where either shows none beyond its noise's (its estimate, noisy itself, is then
    // no guide to the bin's weight).
    let sd: Vec<f64> = range_a
        .iter()
        .zip(&range_b)
        .map(|(&(al, ah), &(bl, bh))| {
            let (ia, ib) = (a.shift_information(al, ah), b.shift_information(bl, bh));
            if ia > 0.0 && ib > 0.0 {
                (1.0 / ia + 1.0 / ib).sqrt()
            } else {
                f64::NAN
            }
        })
        .collect();
    let ab = Direction::new(a, b, 1.0, range_b, shared);
    let ba = Direction::new(b, a, -1.0, range_a, shared);
    let rab = ab.search(cfg, &mut buf);
    let rba = ba.search(cfg, &mut buf);
    let bins = (0..nl)
        .map(|j| BinEstimate {
            lo_aa: limits[j].0,
            hi_aa: limits[j].1,
            dv_ab_kms: rab[j].0,
            dv_ba_kms: rba[j].0.map(|v| -v),
            at_edge_ab: rab[j].1,
            at_edge_ba: rba[j].1,
            pass: false,
            c_min: f64::INFINITY,
            sd_kms: sd[j],
        })
        .collect();
    let mut est = combine(bins, cfg);
    if let (true, Some(ha), Some(hb)) = (cfg.broadening, &a.held_out, &b.held_out) {
        measure(ha, hb, cfg, &mut est);
    }
    est
}

/// The correlation r(dv) of one direction over one wavelength interval (B frame, Å), for
/// diagnostics and tests: `smoothed` is smoothed and shifted by the trial v_raw − v_smoothed
/// = `dv_kms`, `raw` is raw. NaN where fewer than `min_pixels` pixels overlap.
pub fn correlation(
    smoothed: &Prepared,
    raw: &Prepared,
    lo_aa: f64,
    hi_aa: f64,
    dv_kms: f64,
    min_pixels: usize,
) -> f64 {
    let dir = Direction::new(
        smoothed,
        raw,
        1.0,
        vec![raw.pixel_range(lo_aa, hi_aa, 1.0, true)],
        None,
    );
    let mut buf = Work::new(raw.len());
    dir.r_bin(0, dv_kms, false, &mut buf, min_pixels)
}
