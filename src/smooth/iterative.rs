//! Iterative smoothing (Shafieloo et al. 2006, 2007), exactly evaluable at any wavelength.
//!
//! With a Gaussian kernel `K(d) = exp(−d² / 2Δ²)` in the log-grid coordinate `u` (pixels,
//! [`super::LogGrid`]), truncated to `|d| ≤ T·Δ`, and weights `w_i = 1/σ_i²` (0 for unusable
//! pixels), the iteration is
//!
//! ```text
//! S_{n+1}(u) = S_n(u) + Σ_i K(u − u_i) w_i (F_i − S_n(u_i)) / Σ_i K(u − u_i) w_i ,
//! ```
//!
//! started from the one-pass kernel smooth `S_0(u) = Σ_i K w_i F_i / Σ_i K w_i`. Because the
//! kernel and weights never change, every iterate has the form
//! `S_n(u) = Σ_i K(u − u_i) w_i R_i^{(n)} / Σ_i K(u − u_i) w_i` with the accumulated residuals
//! `R^{(0)} = F`, `R^{(n+1)} = R^{(n)} + F − S_n(u_i)`. So after the `N_it` iterations only the
//! `R_i` are stored, and `S_{N_it}` is evaluated exactly at any `u` in O(kernel width) — no
//! interpolation between pixels. Each iteration costs O(n · kernel width).
//!
//! Why Δ in log-λ pixels: a Doppler shift is a constant shift in ln λ, so a kernel of fixed
//! width in ln λ smooths every spectral feature by the same velocity width (Δ = 1.5 pixels =
//! 104 km/s on MaNGA, below the instrumental σ of about 70 km/s × √2 for two features), which
//! keeps the smoothing from distorting the shift. A kernel fixed in Å would smooth the blue end
//! by more velocity than the red end.

use super::{check_inputs, LogGrid, SmoothConfig, Smoother};
use crate::Result;

super::simd::multiversion! {
    /// `out[k] = Σ_t taps[t] · x[k + t]` for every k of `out` (`x` has at least
    /// `out.len() + taps.len() − 1` values), each point's sum in tap order from 0.
    fn tap_sums(taps: &[f64], x: &[f64], out: &mut [f64]) = tap_sums_body;
}

/// Points summed together by [`tap_sums`] and [`tap_sums2`]: their partial sums stay in
/// registers over all the taps (four AVX2 vectors per input), instead of a pass over the
/// output per tap.
const TAP_BLOCK: usize = 16;

#[inline(always)]
fn tap_sums_body(taps: &[f64], x: &[f64], out: &mut [f64]) {
    let mut blocks = out.chunks_exact_mut(TAP_BLOCK);
    let mut k0 = 0;
    for o in &mut blocks {
        let mut acc = [0.0f64; TAP_BLOCK];
        for (t, &kt) in taps.iter().enumerate() {
            let x = &x[k0 + t..k0 + t + TAP_BLOCK];
            for e in 0..TAP_BLOCK {
                acc[e] += kt * x[e];
            }
        }
        o.copy_from_slice(&acc);
        k0 += TAP_BLOCK;
    }
    for (k, o) in (k0..).zip(blocks.into_remainder()) {
        let mut acc = 0.0;
        for (t, &kt) in taps.iter().enumerate() {
            acc += kt * x[k + t];
        }
        *o = acc;
    }
}

super::simd::multiversion! {
    /// The model and its coverage from the kernel sums of [`Smoother::eval_u_uniform`]'s
    /// points: coverage c = `here` · `g` + `next` · `fb` (the 0/1 usable flags of each point's
    /// pixel and the next one, g = 1 − f and fb = f, or 0 at f = 0: [`LogGrid::coverage`]);
    /// where c and the weight sum `den` are positive `num` becomes num / den and `den` becomes
    /// c, elsewhere NaN and 0. Branch-free, so that it vectorises.
    fn model_and_coverage(num: &mut [f64], den: &mut [f64], here: &[f64], next: &[f64], g: f64, fb: f64) = model_and_coverage_body;
}

#[inline(always)]
fn model_and_coverage_body(
    num: &mut [f64],
    den: &mut [f64],
    here: &[f64],
    next: &[f64],
    g: f64,
    fb: f64,
) {
    let px = num
        .iter_mut()
        .zip(den.iter_mut())
        .zip(here.iter().zip(next));
    for ((x, d), (&u0, &u1)) in px {
        let c = u0 * g + u1 * fb;
        let ok = (c > 0.0) & (*d > 0.0);
        let v = *x / *d;
        *x = if ok { v } else { f64::NAN };
        *d = if ok { c } else { 0.0 };
    }
}

super::simd::multiversion! {
    /// [`tap_sums`] of two inputs at once: `num` from `a`, `den` from `w` (`den` at least as
    /// long as `num`; only its first `num.len()` values are set).
    fn tap_sums2(taps: &[f64], a: &[f64], w: &[f64], num: &mut [f64], den: &mut [f64]) = tap_sums2_body;
}

#[inline(always)]
fn tap_sums2_body(taps: &[f64], a: &[f64], w: &[f64], num: &mut [f64], den: &mut [f64]) {
    let m = num.len();
    let mut blocks = num
        .chunks_exact_mut(TAP_BLOCK)
        .zip(den[..m].chunks_exact_mut(TAP_BLOCK));
    let mut k0 = 0;
    for (n, d) in &mut blocks {
        let (mut an, mut ad) = ([0.0f64; TAP_BLOCK], [0.0f64; TAP_BLOCK]);
        for (t, &kt) in taps.iter().enumerate() {
            let (a, w) = (
                &a[k0 + t..k0 + t + TAP_BLOCK],
                &w[k0 + t..k0 + t + TAP_BLOCK],
            );
            for e in 0..TAP_BLOCK {
                an[e] += kt * a[e];
                ad[e] += kt * w[e];
            }
        }
        n.copy_from_slice(&an);
        d.copy_from_slice(&ad);
        k0 += TAP_BLOCK;
    }
    for k in k0..m {
        let (mut sn, mut sd) = (0.0, 0.0);
        for (t, &kt) in taps.iter().enumerate() {
            sn += kt * a[k + t];
            sd += kt * w[k + t];
        }
        num[k] = sn;
        den[k] = sd;
    }
}

/// Lanes of the kernel sums of a point with taps of its own ([`window_sums`]): tap t of its
/// window (pixel `jlo + t`) goes to lane t mod 4 and the lanes are added in order at the end,
/// so that the loops vectorise and every evaluation of the same point gives the same bits.
const LANES: usize = 4;

/// ln 2 in two parts (Cody–Waite): `LN2_HI` has 32 significant bits, so k · `LN2_HI` is exact.
const LN2_HI: f64 = 6.931_471_803_691_238e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// 1.5 · 2^52: adding it rounds to an integer, which then sits in the low mantissa bits.
const EXP_SHIFT: f64 = 6_755_399_441_055_744.0;
/// Smallest argument of [`exp_neg`] (smaller ones are clamped to it).
const EXP_MIN: f64 = -700.0;
/// Degree of the Taylor polynomial of [`exp_neg`].
const EXP_DEG: usize = 13;
/// 1 / i!, i = 0..=[`EXP_DEG`].
const EXP_C: [f64; EXP_DEG + 1] = {
    let mut c = [1.0f64; EXP_DEG + 1];
    let mut i = 1;
    while i <= EXP_DEG {
        c[i] = c[i - 1] / i as f64;
        i += 1;
    }
    c
};

/// e^x for x ≤ 0 in plain multiplications and additions, so that it vectorises (a libm
/// `exp` call per kernel tap was most of the time of an exact evaluation off a log-uniform
/// grid). x = k ln 2 + r with k = round(x / ln 2), |r| ≤ ln 2 / 2 ([`LN2_HI`], [`LN2_LO`]),
/// e^r by its Taylor polynomial of degree 13 (truncation error below 5e-18, Horner), times
/// 2^k written into the exponent bits. x is clamped to ≥ −700 (the kernel never needs less
/// than e^−200). Within 1 ulp of libm's e^x (tested). [`window_sums_avx2`] does the
/// same operations four at a time (same bits).
#[inline(always)]
fn exp_neg(x: f64) -> f64 {
    let x = x.max(EXP_MIN);
    let t = x * std::f64::consts::LOG2_E + EXP_SHIFT;
    let kf = t - EXP_SHIFT;
    let r = (x - kf * LN2_HI) - kf * LN2_LO;
    let mut p = EXP_C[EXP_DEG];
    for &c in EXP_C[..EXP_DEG].iter().rev() {
        p = p * r + c;
    }
    // k = t − SHIFT as an integer (two's complement in the low bits), −1010 ≤ k ≤ 0.
    let k = t.to_bits().wrapping_sub(EXP_SHIFT.to_bits());
    p * f64::from_bits(k.wrapping_add(1023) << 52)
}

/// The truncated Gaussian kernel K(d) = exp(−d² / 2Δ²) for |d| ≤ `cut`, 0 beyond
/// (`inv2d2` = 1 / 2Δ²); branch-free.
#[inline(always)]
fn kernel(d: f64, cut: f64, inv2d2: f64) -> f64 {
    let e = exp_neg(-d * d * inv2d2);
    if d.abs() <= cut {
        e
    } else {
        0.0
    }
}

/// Σ_j K(u − u_j) a_j and Σ_j K(u − u_j) w_j over the window `jlo..jhi` (the pixels within
/// the cut of `u`, [`IterativeSmoother::window_from`]), in [`LANES`] partial sums. `up` = the
/// smoother's `u_pad`, `a`, `w` = its padded arrays from pixel 0 (each with at least
/// `LANES − 1` values past the last pixel, where K or the value is 0). With AVX2 where the
/// CPU has it, the same arithmetic lane by lane (no fused multiply-add), so the same bits.
#[inline]
fn window_sums(
    u: f64,
    (jlo, jhi): (usize, usize),
    up: &[f64],
    a: &[f64],
    w: &[f64],
    cut: f64,
    inv2d2: f64,
) -> (f64, f64) {
    let end = jlo + (jhi - jlo).div_ceil(LANES) * LANES;
    let (up, a, w) = (&up[jlo..end], &a[jlo..end], &w[jlo..end]);
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above); the slices have equal
            // lengths, a multiple of LANES.
            return unsafe { window_sums_avx2(u, up, a, w, cut, inv2d2) };
        }
    }
    window_sums_lanes(u, up, a, w, cut, inv2d2)
}

/// [`window_sums`] in portable code over whole chunks of [`LANES`] pixels (the slices'
/// common length is a multiple of it).
fn window_sums_lanes(
    u: f64,
    up: &[f64],
    a: &[f64],
    w: &[f64],
    cut: f64,
    inv2d2: f64,
) -> (f64, f64) {
    let (mut num, mut den) = ([0.0; LANES], [0.0; LANES]);
    for ((uu, aa), ww) in up
        .chunks_exact(LANES)
        .zip(a.chunks_exact(LANES))
        .zip(w.chunks_exact(LANES))
    {
        for l in 0..LANES {
            let e = kernel(u - uu[l], cut, inv2d2);
            num[l] += e * aa[l];
            den[l] += e * ww[l];
        }
    }
    (lanes_total(&num), lanes_total(&den))
}

/// [`kernel`] of four distances `d` with AVX2 intrinsics: the same operations lane by lane
/// (no fused multiply-add), so the same bits.
#[cfg(target_arch = "x86_64")]
#[inline]
#[target_feature(enable = "avx2")]
fn kernel_avx2(d: std::arch::x86_64::__m256d, cut: f64, inv2d2: f64) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    let set = _mm256_set1_pd;
    let sign = set(-0.0);
    // -d * d * inv2d2, then exp_neg.
    let x = _mm256_mul_pd(_mm256_mul_pd(_mm256_xor_pd(d, sign), d), set(inv2d2));
    let x = _mm256_max_pd(x, set(EXP_MIN));
    let shift = set(EXP_SHIFT);
    let t = _mm256_add_pd(_mm256_mul_pd(x, set(std::f64::consts::LOG2_E)), shift);
    let kf = _mm256_sub_pd(t, shift);
    let r = _mm256_sub_pd(
        _mm256_sub_pd(x, _mm256_mul_pd(kf, set(LN2_HI))),
        _mm256_mul_pd(kf, set(LN2_LO)),
    );
    let mut p = set(EXP_C[EXP_DEG]);
    for &c in EXP_C[..EXP_DEG].iter().rev() {
        p = _mm256_add_pd(_mm256_mul_pd(p, r), set(c));
    }
    let k = _mm256_sub_epi64(_mm256_castpd_si256(t), _mm256_castpd_si256(shift));
    let bias = _mm256_set1_epi64x(1023);
    let scale = _mm256_castsi256_pd(_mm256_slli_epi64::<52>(_mm256_add_epi64(k, bias)));
    let e = _mm256_mul_pd(p, scale);
    let inside = _mm256_cmp_pd::<_CMP_LE_OQ>(_mm256_andnot_pd(sign, d), set(cut));
    _mm256_and_pd(e, inside)
}

/// [`window_sums`] with AVX2 intrinsics ([`kernel_avx2`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn window_sums_avx2(
    u: f64,
    up: &[f64],
    a: &[f64],
    w: &[f64],
    cut: f64,
    inv2d2: f64,
) -> (f64, f64) {
    use std::arch::x86_64::*;
    let uv = _mm256_set1_pd(u);
    let (mut num, mut den) = (_mm256_setzero_pd(), _mm256_setzero_pd());
    for j in (0..up.len()).step_by(LANES) {
        // SAFETY: j + 4 <= len for every slice.
        let (uu, aa, ww) = unsafe {
            (
                _mm256_loadu_pd(up.as_ptr().add(j)),
                _mm256_loadu_pd(a.as_ptr().add(j)),
                _mm256_loadu_pd(w.as_ptr().add(j)),
            )
        };
        let e = kernel_avx2(_mm256_sub_pd(uv, uu), cut, inv2d2);
        num = _mm256_add_pd(num, _mm256_mul_pd(e, aa));
        den = _mm256_add_pd(den, _mm256_mul_pd(e, ww));
    }
    let (mut n4, mut d4) = ([0.0; LANES], [0.0; LANES]);
    // SAFETY: each array holds 4 f64.
    unsafe {
        _mm256_storeu_pd(n4.as_mut_ptr(), num);
        _mm256_storeu_pd(d4.as_mut_ptr(), den);
    }
    (lanes_total(&n4), lanes_total(&d4))
}

/// `out[t] = K(u − up[t])` ([`kernel`]) for every t (equal lengths, a multiple of
/// [`LANES`]); with AVX2 where the CPU has it (same bits).
fn window_taps(u: f64, up: &[f64], out: &mut [f64], cut: f64, inv2d2: f64) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above); equal lengths, a multiple
            // of LANES.
            return unsafe { window_taps_avx2(u, up, out, cut, inv2d2) };
        }
    }
    for (o, &v) in out.iter_mut().zip(up) {
        *o = kernel(u - v, cut, inv2d2);
    }
}

/// [`window_taps`] with AVX2 intrinsics ([`kernel_avx2`]).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn window_taps_avx2(u: f64, up: &[f64], out: &mut [f64], cut: f64, inv2d2: f64) {
    use std::arch::x86_64::*;
    let uv = _mm256_set1_pd(u);
    for j in (0..up.len()).step_by(LANES) {
        // SAFETY: j + 4 <= len for both slices.
        unsafe {
            let d = _mm256_sub_pd(uv, _mm256_loadu_pd(up.as_ptr().add(j)));
            _mm256_storeu_pd(out.as_mut_ptr().add(j), kernel_avx2(d, cut, inv2d2));
        }
    }
}

/// The lanes added in order.
#[inline(always)]
fn lanes_total(x: &[f64; LANES]) -> f64 {
    let mut s = 0.0;
    for &v in x {
        s += v;
    }
    s
}

/// [`Smoother::eval_u_increasing`] of the iterative smoother: each point's kernel window
/// moved on from the previous point's (u increasing), its sums by [`window_sums`].
fn eval_increasing(s: &IterativeSmoother, u: &[f64], out: &mut [f64], cov: &mut [f64]) {
    let g = &s.grid;
    let (a, w) = (&s.a_pad[s.pad..], &s.w_pad[s.pad..]);
    let (mut hint, mut win, mut prev) = (0, (0, 0), f64::NEG_INFINITY);
    for ((&ui, o), c) in u.iter().zip(out.iter_mut()).zip(cov.iter_mut()) {
        (*o, *c) = (f64::NAN, 0.0);
        let Some((k, f)) = g.locate_from(ui, hint) else {
            continue;
        };
        hint = k;
        let cv = g.coverage(k, f);
        if cv <= 0.0 {
            continue;
        }
        if ui < prev {
            win = (0, 0);
        }
        prev = ui;
        win = s.window_from(ui, win);
        let (num, den) = window_sums(ui, win, &s.u_pad, a, w, s.cut, s.inv2d2);
        if den > 0.0 {
            (*o, *c) = (num / den, cv);
        }
    }
}

/// The kernel between the pixels of a non-uniform grid, K(u_i − u_j) for the window of each
/// pixel i in the lane layout of [`window_sums`] at u = u_i (the window padded to whole
/// chunks of [`LANES`] taps, zeros past its end): computed once per spectrum, so that each
/// iteration's pixel sums are the same numbers as an evaluation at u_i, without an `exp`
/// per tap.
struct PixelTaps {
    /// Pixel i's taps are `k[off[i]..off[i + 1]]`, for the pixels from `jlo[i]` on.
    off: Vec<usize>,
    /// First pixel of each pixel's window.
    jlo: Vec<usize>,
    /// Kernel values.
    k: Vec<f64>,
}

impl PixelTaps {
    fn new(s: &IterativeSmoother) -> Self {
        let u = &s.grid.u;
        let (mut off, mut jlo, mut k) = (vec![0], Vec::with_capacity(u.len()), Vec::new());
        let mut win = (0, 0);
        for &ui in u {
            win = s.window_from(ui, win);
            let end = win.0 + (win.1 - win.0).div_ceil(LANES) * LANES;
            let from = k.len();
            k.resize(from + end - win.0, 0.0);
            window_taps(ui, &s.u_pad[win.0..end], &mut k[from..], s.cut, s.inv2d2);
            jlo.push(win.0);
            off.push(k.len());
        }
        PixelTaps { off, jlo, k }
    }

    /// Σ_j K(u_i − u_j) x_j for `x` from pixel 0 with at least `LANES − 1` values past the
    /// last pixel (the same sum as [`window_sums`] at u = u_i).
    #[inline]
    fn sum(&self, i: usize, x: &[f64]) -> f64 {
        let taps = &self.k[self.off[i]..self.off[i + 1]];
        let x = &x[self.jlo[i]..self.jlo[i] + taps.len()];
        let mut acc = [0.0; LANES];
        for (kc, xc) in taps.chunks_exact(LANES).zip(x.chunks_exact(LANES)) {
            for l in 0..LANES {
                acc[l] += kc[l] * xc[l];
            }
        }
        lanes_total(&acc)
    }
}

/// The iterative smoother's result: the accumulated residuals and the kernel.
#[derive(Debug, Clone)]
pub struct IterativeSmoother {
    grid: LogGrid,
    /// Kernel standard deviation Δ, pixels.
    delta: f64,
    /// Kernel cut radius T·Δ, pixels.
    cut: f64,
    /// 1 / (2Δ²).
    inv2d2: f64,
    /// Padding on each side of `a_pad`, `w_pad`.
    pad: usize,
    /// w_i R_i, zero-padded by `pad` on both sides.
    a_pad: Vec<f64>,
    /// w_i, zero-padded by `pad` on both sides.
    w_pad: Vec<f64>,
    /// The usable flags as 1.0 / 0.0, and one trailing 0.0 (n + 1 values).
    usable_f: Vec<f64>,
    /// The pixel coordinates u_i and [`LANES`] values past the last one, beyond the cut of
    /// every point of the grid (for whole lane chunks of [`window_sums`]).
    u_pad: Vec<f64>,
    /// The usable span `[first, last + 1)`: no pixel outside it has a model or a coverage
    /// (MaNGA's red end past the default 7700 Å cut is 28% of the pixels), so the smoothing
    /// sums skip it.
    span: (usize, usize),
}

impl IterativeSmoother {
    /// Run the iteration on `flux` with weights `weight` over the usable pixels of `grid`,
    /// with Δ = `cfg.delta_pix`, N_it = `cfg.n_iter`, truncation `cfg.kernel_trunc`.
    pub fn new(grid: LogGrid, flux: &[f64], weight: &[f64], cfg: &SmoothConfig) -> Result<Self> {
        check_inputs(&grid, flux, weight)?;
        let n = grid.len();
        let delta = cfg.delta_pix;
        let cut = cfg.kernel_trunc * delta;
        let inv2d2 = 1.0 / (2.0 * delta * delta);
        let pad = cut.ceil() as usize + 2;
        let mut w_pad = vec![0.0; n + 2 * pad];
        let mut f = vec![0.0; n];
        for i in 0..n {
            if grid.usable[i] {
                w_pad[pad + i] = weight[i];
                f[i] = flux[i];
            }
        }
        let far = grid.u[n - 1] + cut + 1.0;
        let u_pad = grid.u.iter().copied().chain([far; LANES]).collect();
        let usable_f = grid
            .usable
            .iter()
            .map(|&u| if u { 1.0 } else { 0.0 })
            .chain([0.0])
            .collect();
        // check_inputs found a usable pixel.
        let first = grid.usable.iter().position(|&u| u).unwrap_or(0);
        let last = grid.usable.iter().rposition(|&u| u).unwrap_or(0);
        let mut s = IterativeSmoother {
            span: (first, last + 1),
            usable_f,
            grid,
            u_pad,
            delta,
            cut,
            inv2d2,
            pad,
            a_pad: vec![0.0; n + 2 * pad],
            w_pad,
        };
        // R^{(0)} = F.
        let mut r = f.clone();
        let mut sm = vec![0.0; n];
        let taps = (!s.grid.uniform).then(|| PixelTaps::new(&s));
        // 1 / Σ_j K w_j at the usable pixels (0 elsewhere).
        let inv_den: Vec<f64> = s
            .pixel_sums_den(taps.as_ref())
            .iter()
            .zip(&s.grid.usable)
            .map(|(&d, &u)| if u { 1.0 / d } else { 0.0 })
            .collect();
        // Outside the usable span w = f = sm = 0, so r and a = w R stay 0 there.
        let (lo, hi) = s.span;
        for _ in 0..cfg.n_iter {
            for i in lo..hi {
                s.a_pad[s.pad + i] = s.w_pad[s.pad + i] * r[i];
            }
            s.pixel_smooth(taps.as_ref(), &inv_den, &mut sm);
            // f = 0 and sm = 0 (inv_den = 0) where not usable: r stays 0 there.
            for ((ri, &fi), &si) in r[lo..hi].iter_mut().zip(&f[lo..hi]).zip(&sm[lo..hi]) {
                *ri += fi - si;
            }
        }
        for i in lo..hi {
            s.a_pad[s.pad + i] = s.w_pad[s.pad + i] * r[i];
        }
        Ok(s)
    }

    /// Kernel standard deviation Δ, pixels.
    pub fn delta_pix(&self) -> f64 {
        self.delta
    }

    /// K(d) with libm's `exp`, for the taps that all points of a uniform grid share (the
    /// smoothing iteration on it, and [`Smoother::eval_u_uniform`] with a unit step: at most
    /// 2 T Δ + 1 values per call, whose cost does not matter), so that maps of log-uniform
    /// cubes keep the bits they had before [`kernel`]. Every other evaluation (a point on its
    /// own, any point of a non-uniform grid) has taps of its own, computed by [`kernel`].
    #[inline]
    fn kern_uniform(&self, d: f64) -> f64 {
        if d.abs() <= self.cut {
            (-d * d * self.inv2d2).exp()
        } else {
            0.0
        }
    }

    /// The kernel window of `u`: `(jlo, jhi)` with `jlo..jhi` the pixels j with
    /// |u − u_j| ≤ cut (contiguous, u_j increasing), found by walking up from `from`, a
    /// window of a point ≤ u (or `(0, 0)`).
    #[inline(always)]
    fn window_from(&self, u: f64, from: (usize, usize)) -> (usize, usize) {
        let g = &self.grid.u;
        let n = g.len();
        let (mut jlo, mut jhi) = from;
        while jlo < n && u - g[jlo] > self.cut {
            jlo += 1;
        }
        jhi = jhi.max(jlo);
        while jhi < n && -(u - g[jhi]) <= self.cut {
            jhi += 1;
        }
        (jlo, jhi)
    }

    /// Σ_j K(u_i − u_j) w_j at every pixel (`taps`: the pixel-to-pixel kernel of a
    /// non-uniform grid, `None` on a uniform one).
    fn pixel_sums_den(&self, taps: Option<&PixelTaps>) -> Vec<f64> {
        let n = self.grid.len();
        let mut den = vec![0.0; n];
        match taps {
            None => self.integer_smooth(&self.w_pad, &mut den),
            Some(t) => {
                for (i, d) in den.iter_mut().enumerate() {
                    if self.grid.usable[i] {
                        *d = t.sum(i, &self.w_pad[self.pad..]);
                    }
                }
            }
        }
        den
    }

    /// Smooth the current `a_pad` (= w R) onto the pixels: out_i = Σ K a · inv_den_i
    /// (`inv_den` = 1 / Σ K w at the usable pixels, 0 elsewhere; `taps` as in
    /// [`Self::pixel_sums_den`]); outside the usable span `out` keeps its zeros.
    fn pixel_smooth(&self, taps: Option<&PixelTaps>, inv_den: &[f64], out: &mut [f64]) {
        let n = self.grid.len();
        match taps {
            None => {
                self.integer_smooth(&self.a_pad, out);
                let (lo, hi) = self.span;
                for (o, &id) in out[lo..hi].iter_mut().zip(&inv_den[lo..hi]) {
                    *o *= id;
                }
            }
            Some(t) => {
                for i in 0..n {
                    if self.grid.usable[i] {
                        out[i] = t.sum(i, &self.a_pad[self.pad..]) * inv_den[i];
                    }
                }
            }
        }
    }

    /// Kernel values at integer offsets −M..=M, M = floor(cut).
    fn integer_taps(&self) -> Vec<f64> {
        let m = self.cut.floor() as i64;
        (-m..=m).map(|d| self.kern_uniform(d as f64)).collect()
    }

    /// out_i = Σ_d K(d) x_{i+d} over the integer offsets (uniform grid), for a padded `x`
    /// (`a_pad` or `w_pad`), at the pixels of the usable span (`out` is left as it is
    /// elsewhere: the callers' zeros); tap by tap over contiguous slices, each pixel's sum in
    /// tap order.
    fn integer_smooth(&self, x_pad: &[f64], out: &mut [f64]) {
        let (lo, hi) = self.span;
        let taps = self.integer_taps();
        let base = self.pad - taps.len() / 2;
        tap_sums(&taps, &x_pad[base + lo..], &mut out[lo..hi]);
    }
}

impl Smoother for IterativeSmoother {
    fn grid(&self) -> &LogGrid {
        &self.grid
    }

    fn eval_at(&self, u: f64, k: usize, f: f64) -> Option<f64> {
        if self.grid.coverage(k, f) <= 0.0 {
            return None;
        }
        // The window's start is the first pixel within the cut: from k, walk down.
        let g = &self.grid.u;
        let mut jlo = k;
        while jlo > 0 && u - g[jlo - 1] <= self.cut {
            jlo -= 1;
        }
        let win = self.window_from(u, (jlo, k));
        let (num, den) = window_sums(
            u,
            win,
            &self.u_pad,
            &self.a_pad[self.pad..],
            &self.w_pad[self.pad..],
            self.cut,
            self.inv2d2,
        );
        if den > 0.0 {
            Some(num / den)
        } else {
            None
        }
    }

    fn eval_u_increasing(&self, u: &[f64], out: &mut [f64], cov: &mut [f64]) {
        eval_increasing(self, u, out, cov);
    }

    fn eval_u_uniform(&self, u_start: f64, du: f64, out: &mut [f64], cov: &mut [f64]) {
        if !(self.grid.uniform && (du - 1.0).abs() < 1e-9) {
            return super::eval_pointwise(self, u_start, du, out, cov);
        }
        // Target points u_start + k all share the fraction f: one set of kernel taps.
        let k0 = u_start.floor();
        let f = u_start - k0;
        let k0 = k0 as i64;
        let m_lo = (f - self.cut).ceil() as i64;
        let m_hi = (f + self.cut).floor() as i64;
        let taps: Vec<f64> = (m_lo..=m_hi)
            .map(|m| self.kern_uniform(f - m as f64))
            .collect();
        // Points with a data pixel p = k0 + k in 0..n whose pixel or the next one lies in the
        // usable span: k in k_lo..k_hi; the others have no coverage (NaN and 0, as from their
        // sums below).
        let (span_lo, span_hi) = ((self.span.0 as i64 - 1).max(0), self.span.1 as i64);
        let len = out.len() as i64;
        let k_lo = (span_lo - k0).clamp(0, len) as usize;
        let k_hi = (span_hi - k0).clamp(k_lo as i64, len) as usize;
        out[..k_lo].fill(f64::NAN);
        cov[..k_lo].fill(0.0);
        out[k_hi..].fill(f64::NAN);
        cov[k_hi..].fill(0.0);
        if k_hi == k_lo {
            return;
        }
        // Σ_t K_t a_{p+m_lo+t} into `out` and Σ_t K_t w_{p+m_lo+t} into `cov`, tap by tap
        // over contiguous slices (each point's sum still in tap order).
        // p + m_lo >= -pad since |m_lo| <= cut + 1 < pad.
        let base = (self.pad as i64 + k0 + k_lo as i64 + m_lo) as usize;
        let m = k_hi - k_lo;
        let (num, den) = (&mut out[k_lo..k_hi], &mut cov[k_lo..k_hi]);
        tap_sums2(&taps, &self.a_pad[base..], &self.w_pad[base..], num, den);
        // Point k_lo + k sits between data pixels p0 + k and p0 + k + 1.
        let p0 = (k0 + k_lo as i64) as usize;
        let (here, next) = (
            &self.usable_f[p0..p0 + m],
            &self.usable_f[p0 + 1..p0 + m + 1],
        );
        let fb = if f > 0.0 { f } else { 0.0 };
        model_and_coverage(num, den, here, next, 1.0 - f, fb);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two positive finite doubles.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    #[test]
    fn exp_neg_within_one_ulp_of_libm() {
        let mut worst = 0;
        for i in 0..=2_000_000u32 {
            let x = -700.0 * (i as f64 / 2e6).powi(2);
            worst = worst.max(ulps(exp_neg(x), x.exp()));
        }
        for x in [
            0.0,
            -1e-300,
            -1e-12,
            -0.5 * std::f64::consts::LN_2,
            -12.5,
            -200.0,
        ] {
            worst = worst.max(ulps(exp_neg(x), x.exp()));
        }
        assert!(worst <= 1, "exp_neg is {worst} ulp from libm");
        assert_eq!(exp_neg(0.0), 1.0);
        assert_eq!(exp_neg(-800.0), exp_neg(EXP_MIN));
    }

    #[test]
    fn window_sums_avx2_has_the_portable_bits() {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            let n = 64;
            let up: Vec<f64> = (0..n)
                .map(|i| 0.8 * i as f64 + 0.1 * (i as f64).sin())
                .collect();
            let a: Vec<f64> = (0..n).map(|i| (0.3 * i as f64).cos()).collect();
            let w: Vec<f64> = (0..n).map(|i| 1.0 + 0.01 * i as f64).collect();
            for k in 0..200 {
                let u = 0.25 * k as f64 - 3.0;
                let p = window_sums_lanes(u, &up, &a, &w, 7.5, 1.0 / 4.5);
                // SAFETY: AVX2 checked above; equal lengths, a multiple of LANES.
                let v = unsafe { window_sums_avx2(u, &up, &a, &w, 7.5, 1.0 / 4.5) };
                assert_eq!(p.0.to_bits(), v.0.to_bits());
                assert_eq!(p.1.to_bits(), v.1.to_bits());
            }
        }
    }

    /// The blocked tap sums give the bits of the plain definition, a pass over the output
    /// per tap (each point's sum in tap order from 0), for lengths around the block size.
    #[test]
    fn tap_sums_have_the_bits_of_one_pass_per_tap() {
        for nt in [0, 1, 5, 13] {
            let taps: Vec<f64> = (0..nt).map(|t| (-0.1 * (t * t) as f64).exp()).collect();
            for m in [0, 1, 15, 16, 17, 40, 101] {
                let x: Vec<f64> = (0..m + nt).map(|i| (0.7 * i as f64).sin()).collect();
                let y: Vec<f64> = (0..m + nt).map(|i| 1.0 + (0.3 * i as f64).cos()).collect();
                let plain = |x: &[f64]| {
                    let mut out = vec![0.0; m];
                    for (t, &kt) in taps.iter().enumerate() {
                        for k in 0..m {
                            out[k] += kt * x[k + t];
                        }
                    }
                    out
                };
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let mut out = vec![f64::NAN; m];
                tap_sums(&taps, &x, &mut out);
                assert_eq!(bits(&out), bits(&plain(&x)), "{nt} taps, {m} points");
                let (mut num, mut den) = (vec![f64::NAN; m], vec![f64::NAN; m + 2]);
                tap_sums2(&taps, &x, &y, &mut num, &mut den);
                assert_eq!(bits(&num), bits(&plain(&x)), "{nt} taps, {m} points");
                assert_eq!(bits(&den[..m]), bits(&plain(&y)), "{nt} taps, {m} points");
            }
        }
    }

    /// Off a uniform grid the bulk evaluation gives the bits of the point-by-point one, and
    /// the smoothing iteration's pixel sums are those of an evaluation at the pixels.
    #[test]
    fn bulk_and_pointwise_evaluations_agree_off_a_uniform_grid() {
        let n = 400;
        let wave: Vec<f64> = (0..n).map(|i| 4750.0 + 1.25 * i as f64).collect();
        let mut usable = vec![true; n];
        for u in &mut usable[150..160] {
            *u = false;
        }
        let grid = LogGrid::new(&wave, &usable).unwrap();
        assert!(!grid.uniform);
        let flux: Vec<f64> = (0..n)
            .map(|i| 1.0 + 0.3 * (0.21 * i as f64).sin() + 0.05 * (1.7 * i as f64).cos())
            .collect();
        let weight: Vec<f64> = (0..n).map(|i| if usable[i] { 4.0 } else { 0.0 }).collect();
        let cfg = SmoothConfig::default();
        let s = IterativeSmoother::new(grid.clone(), &flux, &weight, &cfg).unwrap();
        let u: Vec<f64> = (0..3000).map(|k| -2.0 + 0.1337 * k as f64).collect();
        let (mut out, mut cov) = (vec![0.0; u.len()], vec![0.0; u.len()]);
        s.eval_u_increasing(&u, &mut out, &mut cov);
        let mut seen = 0;
        for (k, &uk) in u.iter().enumerate() {
            match s.eval_u(uk) {
                Some(v) => {
                    assert_eq!(v.to_bits(), out[k].to_bits(), "u = {uk}");
                    assert_eq!(cov[k], s.coverage_u(uk));
                    seen += 1;
                }
                None => assert!(out[k].is_nan() && cov[k] == 0.0),
            }
        }
        assert!(seen > 2000);
        // The pixel sums of the last iteration: S(u_i) from the taps equals eval at u_i.
        let taps = PixelTaps::new(&s);
        for i in (0..n).filter(|&i| usable[i]) {
            let num = taps.sum(i, &s.a_pad[s.pad..]);
            let den = taps.sum(i, &s.w_pad[s.pad..]);
            assert_eq!(
                (num / den).to_bits(),
                s.eval_u(grid.u[i]).unwrap().to_bits()
            );
        }
    }
}
