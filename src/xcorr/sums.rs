//! The weighted correlation sums of one bin at one trial shift, and their kernels: from an
//! exactly evaluated model ([`sums_kernel`]) or, for the coarse grid, as polynomials in the
//! interpolation fraction of all the trial shifts that share a whole-pixel offset
//! ([`coarse_poly`]); each portable and with AVX2, giving the same bits.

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

/// The lanes of one accumulator added in order.
#[inline(always)]
fn lane_sum(x: &[f64; LANES]) -> f64 {
    let mut s = 0.0;
    for &v in x {
        s += v;
    }
    s
}

/// The lanes added in order.
#[inline(always)]
fn sums_total(acc: &[[f64; LANES]; 7]) -> Sums {
    let t = |k: usize| lane_sum(&acc[k]);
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

/// The coarse grid's interpolated source over the pixels of one spectrum (see
/// [`Prepared::coarse`](super::Prepared::coarse)): between source pixels p and p + 1 at
/// fraction f ∈ [0, 1) the coverage is c = c0 + f c1 = `cov[p] + f dcov[p]` and the value,
/// less the spectrum's `flux_ref`, a = a0 + f a1 = `val[p] + f dval[p]`; with the products
/// c a and c a² as polynomials in f (`ca`, `caa`), so that the sums of a whole-pixel offset
/// ([`CoarsePoly`]) need one product per coefficient and pixel.
#[derive(Debug, Clone, Default)]
pub struct CoarseSource {
    /// c0 = u_p: 1 where pixel p is usable, 0 elsewhere, and one trailing 0 (n + 1 values).
    pub cov: Vec<f64>,
    /// c1 = u_{p+1} − u_p (n values).
    pub dcov: Vec<f64>,
    /// a0: the interpolation's value at f = 0 less `flux_ref`, m_p + (1 − u_p) m_{p+1} −
    /// flux_ref, m_p the model at pixel p where usable (0 elsewhere and at p = n).
    pub val: Vec<f64>,
    /// a1: its change to f → 1, m_{p+1} + (1 − u_{p+1}) m_p − (m_p + (1 − u_p) m_{p+1}), so that
    /// at a gap's edge the value is the usable pixel's.
    pub dval: Vec<f64>,
    /// Coefficients of c a in f from f⁰: c0 a0, c0 a1 + c1 a0, c1 a1.
    pub ca: [Vec<f64>; 3],
    /// Coefficients of c a² in f from f⁰: c0 a0², c1 a0² + 2 c0 a0 a1, c0 a1² + 2 c1 a0 a1,
    /// c1 a1².
    pub caa: [Vec<f64>; 4],
    /// 1 where u_p or u_{p+1} is 1 (a positive coverage at any f > 0), 0 elsewhere (n values).
    pub either: Vec<f64>,
}

impl CoarseSource {
    /// From the model `m` at the pixels (n + 1 values, 0 where not usable and at n), the
    /// usable flags `u` (n + 1 values, a trailing 0) and the spectrum's `flux_ref`.
    pub(super) fn new(m: &[f64], u: &[f64], flux_ref: f64) -> Self {
        let n = m.len() - 1;
        let l = |p: usize| m[p] + (1.0 - u[p]) * m[p + 1];
        let r = |p: usize| m[p + 1] + (1.0 - u[p + 1]) * m[p];
        let dcov: Vec<f64> = (0..n).map(|p| u[p + 1] - u[p]).collect();
        let val: Vec<f64> = (0..n).map(|p| l(p) - flux_ref).collect();
        let dval: Vec<f64> = (0..n).map(|p| r(p) - l(p)).collect();
        let per = |g: &dyn Fn(f64, f64, f64, f64) -> f64| -> Vec<f64> {
            (0..n).map(|p| g(u[p], dcov[p], val[p], dval[p])).collect()
        };
        CoarseSource {
            ca: [
                per(&|c0, _, a0, _| c0 * a0),
                per(&|c0, c1, a0, a1| c0 * a1 + c1 * a0),
                per(&|_, c1, _, a1| c1 * a1),
            ],
            caa: [
                per(&|c0, _, a0, _| c0 * a0 * a0),
                per(&|c0, c1, a0, a1| c1 * a0 * a0 + 2.0 * c0 * a0 * a1),
                per(&|c0, c1, a0, a1| c0 * a1 * a1 + 2.0 * c1 * a0 * a1),
                per(&|_, c1, _, a1| c1 * a1 * a1),
            ],
            either: (0..n).map(|p| u[p].max(u[p + 1])).collect(),
            cov: u.to_vec(),
            dcov,
            val,
            dval,
        }
    }

    /// The source slices of [`coarse_poly`] over pixels `p0..p1`: c0, c1, the three of c a,
    /// the four of c a², either.
    pub(super) fn slices(&self, p0: usize, p1: usize) -> [&[f64]; POLY_SRC] {
        let [ca0, ca1, ca2] = &self.ca;
        let [q0, q1, q2, q3] = &self.caa;
        [
            &self.cov,
            &self.dcov,
            ca0,
            ca1,
            ca2,
            q0,
            q1,
            q2,
            q3,
            &self.either,
        ]
        .map(|x| &x[p0..p1])
    }
}

/// Source arrays [`coarse_poly`] reads ([`CoarseSource::slices`]).
pub(super) const POLY_SRC: usize = 10;

/// One bin's coarse sums at one whole-pixel offset between source and target, as
/// polynomials in the interpolation fraction f: with c = c0 + f c1 and a = a0 + f a1 per
/// pixel ([`CoarseSource`]) each of Σw, Σwa, Σwa², Σwb, Σwb², Σwab is a polynomial of degree
/// ≤ 3 in f whose coefficients are sums over the pixels, so all the trial shifts of the grid
/// that share an offset (about 3.5 at 20 km/s on MaNGA) cost one pass over the pixels.
/// Coefficients are stored from f⁰ up.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct CoarsePoly {
    /// Pixels with w > 0 at f = 0 and at any f > 0.
    n0: f64,
    n1: f64,
    w: [f64; 2],
    wa: [f64; 3],
    waa: [f64; 4],
    wb: [f64; 2],
    wbb: [f64; 2],
    wab: [f64; 3],
}

impl CoarsePoly {
    /// The sums at fraction `f` (Horner).
    #[inline]
    pub(super) fn at(&self, f: f64) -> Sums {
        let h = |c: &[f64]| c.iter().rev().fold(0.0, |acc, &x| acc * f + x);
        Sums {
            n: (if f > 0.0 { self.n1 } else { self.n0 }) as usize,
            w: h(&self.w),
            wa: h(&self.wa),
            waa: h(&self.waa),
            wb: h(&self.wb),
            wbb: h(&self.wbb),
            wab: h(&self.wab),
        }
    }
}

/// Accumulators of [`coarse_poly`], one row per coefficient (n0, n1, w, wa, waa, wb, wbb,
/// wab in [`CoarsePoly`]'s order).
const POLY_ROWS: usize = 18;

/// The [`CoarsePoly`] of one bin at one offset: source slices `src` of
/// [`CoarseSource::slices`] at the source pixels of the target pixels `tw`, `twb`, `twbb`
/// (target weight, weight · b, weight · b²; equal lengths). Branch-free, in [`LANES`]
/// partial sums (pixel i in lane i mod 4, the tail in lane 0, the lanes added in order);
/// with AVX2 intrinsics where the CPU has them, the same arithmetic (no fused
/// multiply-add), so the same bits.
pub(super) fn coarse_poly(
    src: [&[f64]; POLY_SRC],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) -> CoarsePoly {
    let len = tw.len();
    let src = src.map(|x| &x[..len]);
    let (twb, twbb) = (&twb[..len], &twbb[..len]);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above); all slices have `len` values.
            return unsafe { coarse_poly_avx2(src, tw, twb, twbb) };
        }
    }
    coarse_poly_lanes(src, tw, twb, twbb)
}

/// [`coarse_poly`] in portable code: one lane per pixel i mod 4, as [`coarse_poly_avx2`].
fn coarse_poly_lanes(src: [&[f64]; POLY_SRC], tw: &[f64], twb: &[f64], twbb: &[f64]) -> CoarsePoly {
    let len = tw.len();
    let mut acc = [[0.0f64; LANES]; POLY_ROWS];
    let nch = len / LANES;
    for k in 0..nch {
        for l in 0..LANES {
            let i = k * LANES + l;
            poly_add(&mut acc, l, src.map(|x| x[i]), [tw[i], twb[i], twbb[i]]);
        }
    }
    poly_tail(&mut acc, nch * LANES, src, tw, twb, twbb);
    poly_total(&acc)
}

/// [`coarse_poly`] with AVX2 intrinsics: [`poly_add`] on four pixels at a time, in two
/// passes of nine accumulators each (the weight's rows, then the rest) so that every
/// accumulator stays in a register.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn coarse_poly_avx2(
    src: [&[f64]; POLY_SRC],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) -> CoarsePoly {
    use std::arch::x86_64::*;
    let len = tw.len();
    let nch = len / LANES;
    let [c0, c1, p0, p1, p2, q0, q1, q2, q3, e] = src;
    let z = _mm256_setzero_pd;
    let (mul, add) = (|a, b| _mm256_mul_pd(a, b), |a, b| _mm256_add_pd(a, b));
    // Rows 2..=10: Σ tw c0, tw c1, tw ca_k, tw caa_k.
    let mut ra = [z(); 9];
    for k in 0..nch {
        let i = k * LANES;
        // SAFETY: i + 4 <= len for every slice.
        let ld = |x: &[f64]| unsafe { _mm256_loadu_pd(x.as_ptr().add(i)) };
        let t = ld(tw);
        ra[0] = add(ra[0], mul(t, ld(c0)));
        ra[1] = add(ra[1], mul(t, ld(c1)));
        ra[2] = add(ra[2], mul(t, ld(p0)));
        ra[3] = add(ra[3], mul(t, ld(p1)));
        ra[4] = add(ra[4], mul(t, ld(p2)));
        ra[5] = add(ra[5], mul(t, ld(q0)));
        ra[6] = add(ra[6], mul(t, ld(q1)));
        ra[7] = add(ra[7], mul(t, ld(q2)));
        ra[8] = add(ra[8], mul(t, ld(q3)));
    }
    // Rows 0, 1 and 11..=17: the counts, Σ twb c_k, twbb c_k, twb ca_k.
    let mut rb = [z(); 9];
    let one = _mm256_set1_pd(1.0);
    for k in 0..nch {
        let i = k * LANES;
        // SAFETY: i + 4 <= len for every slice.
        let ld = |x: &[f64]| unsafe { _mm256_loadu_pd(x.as_ptr().add(i)) };
        let on = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(ld(tw), z()), one);
        let (vc0, vc1, tb, tbb) = (ld(c0), ld(c1), ld(twb), ld(twbb));
        rb[0] = add(rb[0], mul(on, vc0));
        rb[1] = add(rb[1], mul(on, ld(e)));
        rb[2] = add(rb[2], mul(tb, vc0));
        rb[3] = add(rb[3], mul(tb, vc1));
        rb[4] = add(rb[4], mul(tbb, vc0));
        rb[5] = add(rb[5], mul(tbb, vc1));
        rb[6] = add(rb[6], mul(tb, ld(p0)));
        rb[7] = add(rb[7], mul(tb, ld(p1)));
        rb[8] = add(rb[8], mul(tb, ld(p2)));
    }
    let rows = [
        rb[0], rb[1], ra[0], ra[1], ra[2], ra[3], ra[4], ra[5], ra[6], ra[7], ra[8], rb[2], rb[3],
        rb[4], rb[5], rb[6], rb[7], rb[8],
    ];
    let mut acc = [[0.0f64; LANES]; POLY_ROWS];
    for (o, v) in acc.iter_mut().zip(&rows) {
        // SAFETY: `o` holds 4 f64.
        unsafe { _mm256_storeu_pd(o.as_mut_ptr(), *v) };
    }
    poly_tail(&mut acc, nch * LANES, src, tw, twb, twbb);
    poly_total(&acc)
}

/// The pixels `from..` past the last whole lane chunk of [`coarse_poly`], added to lane 0
/// (shared by the portable and AVX2 kernels, so both give the same bits).
#[inline]
fn poly_tail(
    acc: &mut [[f64; LANES]; POLY_ROWS],
    from: usize,
    src: [&[f64]; POLY_SRC],
    tw: &[f64],
    twb: &[f64],
    twbb: &[f64],
) {
    for i in from..tw.len() {
        poly_add(acc, 0, src.map(|x| x[i]), [tw[i], twb[i], twbb[i]]);
    }
}

/// Add one pixel, source values `[c0, c1, ca0, ca1, ca2, caa0, caa1, caa2, caa3, either]` and
/// target `[tw, twb, twbb]`, to lane `l` of [`coarse_poly`]'s accumulators.
#[inline(always)]
fn poly_add(acc: &mut [[f64; LANES]; POLY_ROWS], l: usize, s: [f64; POLY_SRC], t: [f64; 3]) {
    let [c0, c1, p0, p1, p2, q0, q1, q2, q3, e] = s;
    let [tw, tb, tbb] = t;
    let on = if tw > 0.0 { 1.0 } else { 0.0 };
    let row = [
        on * c0,
        on * e,
        tw * c0,
        tw * c1,
        tw * p0,
        tw * p1,
        tw * p2,
        tw * q0,
        tw * q1,
        tw * q2,
        tw * q3,
        tb * c0,
        tb * c1,
        tbb * c0,
        tbb * c1,
        tb * p0,
        tb * p1,
        tb * p2,
    ];
    for (a, v) in acc.iter_mut().zip(row) {
        a[l] += v;
    }
}

/// The lanes of [`coarse_poly`]'s accumulators added in order, into a [`CoarsePoly`].
#[inline(always)]
fn poly_total(acc: &[[f64; LANES]; POLY_ROWS]) -> CoarsePoly {
    let t = |k: usize| lane_sum(&acc[k]);
    CoarsePoly {
        n0: t(0),
        n1: t(1),
        w: [t(2), t(3)],
        wa: [t(4), t(5), t(6)],
        waa: [t(7), t(8), t(9), t(10)],
        wb: [t(11), t(12)],
        wbb: [t(13), t(14)],
        wab: [t(15), t(16), t(17)],
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A source of `n` pixels with gaps (and its model), and a target with unusable pixels.
    fn fixture(n: usize) -> (Vec<f64>, Vec<f64>, f64, [Vec<f64>; 3]) {
        let u: Vec<f64> = (0..=n)
            .map(|p| {
                if p == n || p % 7 == 3 || (40..44).contains(&p) {
                    0.0
                } else {
                    1.0
                }
            })
            .collect();
        let m: Vec<f64> = (0..=n)
            .map(|p| {
                if u[p] > 0.0 {
                    1.0 + 0.3 * (0.37 * p as f64).sin()
                } else {
                    0.0
                }
            })
            .collect();
        let tw: Vec<f64> = (0..n)
            .map(|i| {
                if i % 11 == 5 {
                    0.0
                } else {
                    2.0 + (0.1 * i as f64).cos()
                }
            })
            .collect();
        let b: Vec<f64> = (0..n).map(|i| 0.2 * (0.29 * i as f64).cos()).collect();
        let twb: Vec<f64> = tw.iter().zip(&b).map(|(w, b)| w * b).collect();
        let twbb: Vec<f64> = twb.iter().zip(&b).map(|(w, b)| w * b).collect();
        (u, m, 1.02, [tw, twb, twbb])
    }

    #[test]
    fn coarse_poly_is_the_interpolated_sums_at_every_fraction() {
        let n = 203;
        let (u, m, ra, [tw, twb, twbb]) = fixture(n);
        let cs = CoarseSource::new(&m, &u, ra);
        let poly = coarse_poly(cs.slices(0, n), &tw, &twb, &twbb);
        for f in [0.0, 1e-9, 0.1, 0.5, 0.93] {
            // The interpolation evaluated pixel by pixel, then the exact model's kernel.
            let g = 1.0 - f;
            let l = |p: usize| m[p] + (1.0 - u[p]) * m[p + 1];
            let r = |p: usize| m[p + 1] + (1.0 - u[p + 1]) * m[p];
            let c: Vec<f64> = (0..n).map(|p| g * u[p] + f * u[p + 1]).collect();
            let a: Vec<f64> = (0..n).map(|p| g * l(p) + f * r(p) - ra).collect();
            let want = sums_kernel(&tw, &twb, &twbb, &c, &a);
            let got = poly.at(f);
            assert_eq!(got.n, want.n, "pixel count at f = {f}");
            for (x, y, what) in [
                (got.w, want.w, "w"),
                (got.wa, want.wa, "wa"),
                (got.waa, want.waa, "waa"),
                (got.wb, want.wb, "wb"),
                (got.wbb, want.wbb, "wbb"),
                (got.wab, want.wab, "wab"),
            ] {
                assert!(
                    (x - y).abs() <= 1e-12 * y.abs().max(1.0),
                    "{what} at f = {f}: {x} vs {y}"
                );
            }
            assert!((got.r(10) - want.r(10)).abs() < 1e-12, "r at f = {f}");
        }
    }

    #[test]
    fn coarse_poly_avx2_has_the_portable_bits() {
        let n = 203;
        let (u, m, ra, [tw, twb, twbb]) = fixture(n);
        let cs = CoarseSource::new(&m, &u, ra);
        for (p0, p1) in [(0, n), (3, 150), (5, 8)] {
            let src = cs.slices(p0, p1);
            let t = (&tw[p0..p1], &twb[p0..p1], &twbb[p0..p1]);
            let a = coarse_poly(src, t.0, t.1, t.2);
            let b = coarse_poly_lanes(src, t.0, t.1, t.2);
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "pixels {p0}..{p1}");
        }
    }
}
