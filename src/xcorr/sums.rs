//! The weighted correlation sums of one bin at one trial shift, and their kernels: from an
//! exactly evaluated model ([`sums_kernel`]) or the coarse grid's interpolation computed on
//! the fly ([`coarse_sums`]); each portable and with AVX2, giving the same bits.

/// Weighted sums of one bin at one trial shift (values offset by the spectra's means).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Sums {
    n: usize,
    w: f64,
    wa: f64,
    wb: f64,
    waa: f64,
    wbb: f64,
    wab: f64,
}

impl Sums {
    /// Remove `x` from the cross-sum Σ w a b: the expected part of noise both spectra share
    /// (`shared.rs`).
    #[inline]
    pub(super) fn remove_cross(&mut self, x: f64) {
        self.wab -= x;
    }

    #[inline]
    pub(super) fn r(&self, min_pixels: usize) -> f64 {
        if self.n < min_pixels || self.w <= 0.0 {
            return f64::NAN;
        }
        let caa = self.waa - self.wa * self.wa / self.w;
        let cbb = self.wbb - self.wb * self.wb / self.w;
        let cab = self.wab - self.wa * self.wb / self.w;
        if caa <= 0.0 || cbb <= 0.0 {
            return f64::NAN;
        }
        cab / (caa * cbb).sqrt()
    }
}

/// Lanes of the sums' accumulators (independent partial sums, so that the loop vectorises).
const LANES: usize = 4;

/// The sums over pixels from the per-pixel coverage weight `c` (in [0, 1]) and
/// `a = model − src.flux_ref` (any finite value where c = 0), with the target's `tw` =
/// weight, `twb` = weight · b and `twbb` = weight · b² (b = flux − tgt.flux_ref): per pixel
/// w = tw·c, Σw a, Σw a², Σw b = Σ c twb, Σw b² = Σ c twbb, Σw a b = Σ a c twb.
/// Branch-free, in [`LANES`] partial sums (pixel i in lane i mod 4, the tail in lane 0, the
/// lanes added in order); with AVX2 intrinsics where the CPU has them, the same arithmetic
/// (no fused multiply-add), so the same bits.
pub(super) fn sums_kernel(tw: &[f64], twb: &[f64], twbb: &[f64], c: &[f64], a: &[f64]) -> Sums {
    let len = c.len();
    let (tw, twb, twbb, a) = (&tw[..len], &twb[..len], &twbb[..len], &a[..len]);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above); all slices have `len` values.
            return unsafe { sums_avx2(tw, twb, twbb, c, a) };
        }
    }
    sums_lanes(tw, twb, twbb, c, a)
}

/// [`sums_kernel`] with AVX2 intrinsics: one lane per pixel i mod 4, as [`sums_lanes`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sums_avx2(tw: &[f64], twb: &[f64], twbb: &[f64], c: &[f64], a: &[f64]) -> Sums {
    use std::arch::x86_64::*;
    let len = c.len();
    let nch = len / LANES;
    let mut st = AccAvx2::new();
    for k in 0..nch {
        let i = k * LANES;
        // SAFETY: i + 4 <= len for every slice.
        let (cv, av, tv, tbv, tbbv) = unsafe {
            (
                _mm256_loadu_pd(c.as_ptr().add(i)),
                _mm256_loadu_pd(a.as_ptr().add(i)),
                _mm256_loadu_pd(tw.as_ptr().add(i)),
                _mm256_loadu_pd(twb.as_ptr().add(i)),
                _mm256_loadu_pd(twbb.as_ptr().add(i)),
            )
        };
        st.add(cv, av, tv, tbv, tbbv);
    }
    let mut acc = st.lanes();
    for i in nch * LANES..len {
        sums_add(&mut acc, 0, c[i], a[i], tw[i], twb[i], twbb[i]);
    }
    sums_total(&acc)
}

/// Add one pixel to lane `l` of the accumulators (n, w, wa, waa, wb, wbb, wab).
#[inline(always)]
fn sums_add(acc: &mut [[f64; LANES]; 7], l: usize, c: f64, a: f64, tw: f64, twb: f64, twbb: f64) {
    let w = tw * c;
    let wa = w * a;
    let cb = c * twb;
    acc[0][l] += if w > 0.0 { 1.0 } else { 0.0 };
    acc[1][l] += w;
    acc[2][l] += wa;
    acc[3][l] += wa * a;
    acc[4][l] += cb;
    acc[5][l] += c * twbb;
    acc[6][l] += cb * a;
}

/// The lanes added in order.
#[inline(always)]
fn sums_total(acc: &[[f64; LANES]; 7]) -> Sums {
    let t = |k: usize| {
        let mut s = 0.0;
        for v in acc[k] {
            s += v;
        }
        s
    };
    Sums {
        n: t(0) as usize,
        w: t(1),
        wa: t(2),
        waa: t(3),
        wb: t(4),
        wbb: t(5),
        wab: t(6),
    }
}

/// [`sums_kernel`] in portable code: one lane per pixel i mod 4, as [`sums_avx2`].
fn sums_lanes(tw: &[f64], twb: &[f64], twbb: &[f64], c: &[f64], a: &[f64]) -> Sums {
    let len = c.len();
    let nch = len / LANES;
    let mut acc = [[0.0f64; LANES]; 7];
    for k in 0..nch {
        for l in 0..LANES {
            let i = k * LANES + l;
            sums_add(&mut acc, l, c[i], a[i], tw[i], twb[i], twbb[i]);
        }
    }
    for i in nch * LANES..len {
        sums_add(&mut acc, 0, c[i], a[i], tw[i], twb[i], twbb[i]);
    }
    sums_total(&acc)
}

/// The coarse grid's sums at interpolation fraction `f`: [`sums_kernel`] with the coverage
/// c = (1 − f) u0 + f u1 and a = (1 − f) l + f r − `ra` computed on the fly from the
/// source's `coarse_l`, `coarse_r` and usable flags on either side (see [`Prepared::coarse_l`](super::Prepared::coarse_l)).
#[allow(clippy::too_many_arguments)]
pub(super) fn coarse_sums(
    f: f64,
    ra: f64,
    src: [&[f64]; 4],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) -> Sums {
    let len = tw.len();
    let [l, r, u0, u1] = src.map(|x| &x[..len]);
    let (twb, twbb) = (&twb[..len], &twbb[..len]);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above); all slices have `len` values.
            return unsafe { coarse_sums_avx2(f, ra, [l, r, u0, u1], tw, twb, twbb) };
        }
    }
    let g = 1.0 - f;
    let nch = len / LANES;
    let mut acc = [[0.0f64; LANES]; 7];
    for k in 0..nch {
        for ln in 0..LANES {
            let i = k * LANES + ln;
            let c = g * u0[i] + f * u1[i];
            let a = (g * l[i] + f * r[i]) - ra;
            sums_add(&mut acc, ln, c, a, tw[i], twb[i], twbb[i]);
        }
    }
    coarse_tail(&mut acc, nch * LANES, f, ra, src, tw, twb, twbb);
    sums_total(&acc)
}

/// The pixels `from..` past the last whole lane chunk of a coarse sum, added to lane 0 (shared
/// by the portable and AVX2 kernels, so both give the same bits).
#[inline]
#[allow(clippy::too_many_arguments)]
fn coarse_tail(
    acc: &mut [[f64; LANES]; 7],
    from: usize,
    f: f64,
    ra: f64,
    src: [&[f64]; 4],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) {
    let [l, r, u0, u1] = src;
    let g = 1.0 - f;
    for i in from..tw.len() {
        let c = g * u0[i] + f * u1[i];
        let a = (g * l[i] + f * r[i]) - ra;
        sums_add(acc, 0, c, a, tw[i], twb[i], twbb[i]);
    }
}

/// [`coarse_sums`] with AVX2 intrinsics, the same arithmetic lane by lane.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn coarse_sums_avx2(
    f: f64,
    ra: f64,
    src: [&[f64]; 4],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) -> Sums {
    use std::arch::x86_64::*;
    let [l, r, u0, u1] = src;
    let len = tw.len();
    let nch = len / LANES;
    let g = 1.0 - f;
    let (gv, fv, rav) = (_mm256_set1_pd(g), _mm256_set1_pd(f), _mm256_set1_pd(ra));
    let mut st = AccAvx2::new();
    for k in 0..nch {
        let i = k * LANES;
        // SAFETY: i + 4 <= len for every slice.
        let (lv, rv, u0v, u1v, tv, tbv, tbbv) = unsafe {
            (
                _mm256_loadu_pd(l.as_ptr().add(i)),
                _mm256_loadu_pd(r.as_ptr().add(i)),
                _mm256_loadu_pd(u0.as_ptr().add(i)),
                _mm256_loadu_pd(u1.as_ptr().add(i)),
                _mm256_loadu_pd(tw.as_ptr().add(i)),
                _mm256_loadu_pd(twb.as_ptr().add(i)),
                _mm256_loadu_pd(twbb.as_ptr().add(i)),
            )
        };
        let cv = _mm256_add_pd(_mm256_mul_pd(gv, u0v), _mm256_mul_pd(fv, u1v));
        let av = _mm256_sub_pd(
            _mm256_add_pd(_mm256_mul_pd(gv, lv), _mm256_mul_pd(fv, rv)),
            rav,
        );
        st.add(cv, av, tv, tbv, tbbv);
    }
    let mut acc = st.lanes();
    coarse_tail(&mut acc, nch * LANES, f, ra, src, tw, twb, twbb);
    sums_total(&acc)
}

/// The seven accumulators of [`sums_add`] in AVX2 registers, one lane per pixel mod 4.
#[cfg(target_arch = "x86_64")]
struct AccAvx2([std::arch::x86_64::__m256d; 7]);

#[cfg(target_arch = "x86_64")]
impl AccAvx2 {
    #[target_feature(enable = "avx2")]
    fn new() -> Self {
        AccAvx2([std::arch::x86_64::_mm256_setzero_pd(); 7])
    }

    /// [`sums_add`] for four pixels.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn add(
        &mut self,
        c: std::arch::x86_64::__m256d,
        a: std::arch::x86_64::__m256d,
        tw: std::arch::x86_64::__m256d,
        twb: std::arch::x86_64::__m256d,
        twbb: std::arch::x86_64::__m256d,
    ) {
        use std::arch::x86_64::*;
        let s = &mut self.0;
        let zero = _mm256_setzero_pd();
        let w = _mm256_mul_pd(tw, c);
        let wa = _mm256_mul_pd(w, a);
        let cb = _mm256_mul_pd(c, twb);
        let one = _mm256_set1_pd(1.0);
        s[0] = _mm256_add_pd(
            s[0],
            _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(w, zero), one),
        );
        s[1] = _mm256_add_pd(s[1], w);
        s[2] = _mm256_add_pd(s[2], wa);
        s[3] = _mm256_add_pd(s[3], _mm256_mul_pd(wa, a));
        s[4] = _mm256_add_pd(s[4], cb);
        s[5] = _mm256_add_pd(s[5], _mm256_mul_pd(c, twbb));
        s[6] = _mm256_add_pd(s[6], _mm256_mul_pd(cb, a));
    }

    #[target_feature(enable = "avx2")]
    fn lanes(&self) -> [[f64; LANES]; 7] {
        let mut o = [[0.0f64; LANES]; 7];
        for (k, v) in self.0.iter().enumerate() {
            // SAFETY: `o[k]` holds 4 f64.
            unsafe { std::arch::x86_64::_mm256_storeu_pd(o[k].as_mut_ptr(), *v) };
        }
        o
    }
}
