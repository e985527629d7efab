//! DER_SNR: the signal-to-noise ratio of a spectrum estimated from the spectrum alone
//! (Stoehr et al. 2008, ASP Conf. Ser. 394, 505), as DESIGN §3 defines it for velmap.
//!
//! ```text
//! signal = median(F_i)                                   over good pixels i
//! noise  = 0.6052697 × median |2 F_i − F_{i−2} − F_{i+2}|  over i with i−2, i, i+2 all good
//! S/N    = signal / noise
//! ```
//!
//! The factor 0.6052697 = 1 / (√6 × 0.6745) turns the median absolute second difference of
//! independent Gaussian noise into its standard deviation. The second difference over pixels
//! two apart removes a locally linear continuum and is insensitive to the correlation of
//! neighbouring pixels.
//!
//! Gaps: the triplets are taken on the original pixel grid and only those whose three pixels
//! are all good count. (Stoehr's reference code drops bad pixels first and differences the
//! compacted array, which would difference pixels on either side of a masked line or chip gap
//! as if they were neighbours; keeping the grid avoids those spurious jumps.) Medians of an
//! even number of values are the mean of the two middle ones.

/// Noise factor of DER_SNR: 1.482602 / √6.
pub const DER_SNR_FACTOR: f64 = 0.6052697;

/// DER_SNR of `flux` over the pixels where `good` is true (and the flux finite).
///
/// Returns `None` when there is no good pixel, no triplet of good pixels, or the noise
/// estimate is zero or not finite (e.g. a constant or exactly linear spectrum). The value
/// can be negative when the median flux is (sky-dominated spectra).
///
/// # Panics
/// If `flux` and `good` differ in length (a programming error, not bad input).
pub fn der_snr(flux: &[f64], good: &[bool]) -> Option<f64> {
    assert_eq!(
        flux.len(),
        good.len(),
        "der_snr: flux and good must have the same length"
    );
    let ok = |i: usize| good[i] && flux[i].is_finite();
    let mut sig: Vec<f64> = (0..flux.len())
        .filter(|&i| ok(i))
        .map(|i| flux[i])
        .collect();
    let signal = median(&mut sig)?;
    let mut d: Vec<f64> = (2..flux.len().saturating_sub(2))
        .filter(|&i| ok(i - 2) && ok(i) && ok(i + 2))
        .map(|i| (2.0 * flux[i] - flux[i - 2] - flux[i + 2]).abs())
        .collect();
    let noise = DER_SNR_FACTOR * median(&mut d)?;
    if !(noise.is_finite() && noise > 0.0) {
        return None;
    }
    let snr = signal / noise;
    snr.is_finite().then_some(snr)
}

/// DER_SNR of a single-precision spectrum (as stored in a cube), computed in f64.
pub fn der_snr_f32(flux: &[f32], good: &[bool]) -> Option<f64> {
    let f: Vec<f64> = flux.iter().map(|&v| v as f64).collect();
    der_snr(&f, good)
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let n = v.len();
    let mid = n / 2;
    v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    let hi = v[mid];
    if n % 2 == 1 {
        return Some(hi);
    }
    let lo = v[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(0.5 * (lo + hi))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_value() {
        // signal = median{1,3,2,5,4,6,3} = 3; second differences at i = 2, 3, 4:
        // |4-1-4| = 1, |10-3-6| = 1, |8-2-3| = 3 -> median 1; S/N = 3 / 0.6052697.
        let f = [1.0, 3.0, 2.0, 5.0, 4.0, 6.0, 3.0];
        let g = [true; 7];
        let s = der_snr(&f, &g).unwrap();
        assert!((s - 3.0 / 0.6052697).abs() < 1e-12, "{s}");
        assert!((s - 4.956464).abs() < 1e-5);
    }

    #[test]
    fn gaps_drop_triplets_that_touch_a_bad_pixel() {
        // Pixel 3 bad: signal = median{1,3,2,4,6,3} = 3; triplets i=2 (0,2,4): 1 and
        // i=4 (2,4,6): 3 -> noise median 2 -> S/N = 3 / (2 × 0.6052697).
        let f = [1.0, 3.0, 2.0, 5.0, 4.0, 6.0, 3.0];
        let mut g = [true; 7];
        g[3] = false;
        let s = der_snr(&f, &g).unwrap();
        assert!((s - 3.0 / (2.0 * 0.6052697)).abs() < 1e-12, "{s}");
    }

    #[test]
    fn undefined_cases() {
        assert_eq!(der_snr(&[], &[]), None);
        assert_eq!(der_snr(&[1.0, 2.0, 3.0], &[true; 3]), None); // no triplet
        assert_eq!(der_snr(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0], &[true; 6]), None); // linear: zero noise
        assert_eq!(der_snr(&[1.0; 8], &[false; 8]), None);
    }

    #[test]
    fn gaussian_noise_gives_the_true_snr() {
        // Deterministic pseudo-Gaussian noise (sum of 12 uniforms from an LCG).
        let mut s: u64 = 12345;
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        let n = 20000;
        let f: Vec<f64> = (0..n)
            .map(|_| 50.0 + (0..12).map(|_| u()).sum::<f64>() - 6.0)
            .collect();
        let snr = der_snr(&f, &vec![true; n]).unwrap();
        assert!((snr - 50.0).abs() < 2.0, "{snr}");
    }
}
