//! One bin in one direction: the shift maximising the correlation of a smoothed, shifted
//! spectrum with a raw one (paper eq. 1).
//!
//! Direction AB: A is smoothed ([`crate::smooth`]), the model is evaluated *exactly* at the
//! shifted wavelengths λ_{B,i} / (1 + dv/c) (no interpolation between pixels), and correlated
//! with the raw flux of B at λ_{B,i}:
//!
//! ```text
//! r(dv) = Σ w_i ΔS_i ΔF_i / sqrt(Σ w_i ΔS_i² · Σ w_i ΔF_i²),   w_i = 1/σ_{B,i}²,
//! ```
//!
//! with ΔS, ΔF the values minus their w-weighted means, all sums over the pixels i of the bin
//! where B is usable *and* A's model is valid at that trial shift (both A pixels around the
//! shifted wavelength usable). `dv_ab` maximises r over `center ± range` (coarse grid, then
//! Brent's method in the bracket around the best grid point). A maximum at the first or last
//! grid point is flagged (`at_edge_ab`) and gives no value.
//!
//! Direction BA (the mirror): B smoothed and evaluated at λ_{A,i} (1 + dv/c), correlated with
//! raw A, weights 1/σ_A². Its maximiser `dv` is the mirror's estimate of v_B − v_A, and it is
//! reported as `dv_ba_kms = −dv`, the estimate of v_A − v_B, so that the symmetry
//! `dv_ab ≈ −dv_ba` holds exactly (not only to first order) even at redshift-size shifts.
//!
//! The sums of r are in `sums.rs`, Brent's method in `brent.rs`; the expected part of noise
//! the two spectra share, removed from the cross-sum at every trial shift, in `shared.rs`.

use super::brent::brent_min;
use super::shared::{SharedNoise, SharedTerm};
use super::sums::{coarse_poly, sums_kernel, CoarsePoly, Sums};
use super::{PairConfig, Prepared};
use crate::consts::C_KMS;
use crate::smooth::Smoother;

/// The coarse grid's sums of the last whole-pixel offset seen ([`Direction::coarse_r`]).
#[derive(Default)]
struct OffsetPolys {
    /// The offset (none yet: `None`).
    off: Option<i64>,
    /// Per bin its [`CoarsePoly`] and target pixel range `i0..i1`.
    bins: Vec<(CoarsePoly, usize, usize)>,
}

/// One direction: `src` smoothed and shifted, `tgt` raw; `sign` = +1 (AB) or −1 (BA).
pub(super) struct Direction<'a> {
    src: &'a Prepared,
    tgt: &'a Prepared,
    sign: f64,
    /// Pixel ranges of the bins on the target grid.
    bins: Vec<(usize, usize)>,
    /// Off a single log step ([`Self::one_log_step`]): the source grid coordinate of each
    /// target pixel at zero shift, (ln λ_i − x0) / h of the source grid, so that a trial
    /// shift q in ln λ puts pixel i at `tgt_u[i] − q / h`. Empty otherwise.
    tgt_u: Vec<f64>,
    /// The noise shared with the source, when given and both spectra lie on one log-uniform
    /// grid (`shared.rs`).
    shared: Option<SharedTerm<'a>>,
}

impl<'a> Direction<'a> {
    pub(super) fn new(
        src: &'a Prepared,
        tgt: &'a Prepared,
        sign: f64,
        bins: Vec<(usize, usize)>,
        shared: Option<SharedNoise<'a>>,
    ) -> Self {
        let mut d = Direction {
            src,
            tgt,
            sign,
            bins,
            tgt_u: Vec::new(),
            shared: None,
        };
        if !d.one_log_step() {
            let (gs, gt) = (src.grid(), tgt.grid());
            d.tgt_u = (0..gt.len()).map(|i| gs.u_of_ln(gt.ln_of(i))).collect();
        } else if let Some(s) = shared {
            let (gs, gt) = (src.grid(), tgt.grid());
            if gs.len() == gt.len() && (gs.x0 - gt.x0).abs() < 1e-6 * gs.h {
                d.shared = SharedTerm::new(s, &src.weight, &tgt.weight);
            }
        }
        d
    }

    /// The trial shift of v_B − v_A = `dv` km/s in units of the source grid's step.
    #[inline]
    fn shift_u(&self, dv: f64) -> f64 {
        self.sign * (dv / C_KMS).ln_1p() / self.src.grid().h
    }

    /// Fill `buf.val`, `buf.cov` over `lo..hi` with the source model and its coverage at the
    /// target pixels shifted for a trial v_B − v_A of `dv` km/s (exact evaluation).
    pub(super) fn fill(&self, dv: f64, lo: usize, hi: usize, buf: &mut Work) {
        let gs = self.src.grid();
        let gt = self.tgt.grid();
        if gt.uniform {
            let q = self.sign * (dv / C_KMS).ln_1p();
            let u_start = (gt.ln_of(lo) - q - gs.x0) / gs.h;
            self.src.model.eval_u_uniform(
                u_start,
                gt.h / gs.h,
                &mut buf.val[lo..hi],
                &mut buf.cov[lo..hi],
            );
        } else {
            let qu = self.shift_u(dv);
            for (u, &t) in buf.u[lo..hi].iter_mut().zip(&self.tgt_u[lo..hi]) {
                *u = t - qu;
            }
            self.src.model.eval_u_increasing(
                &buf.u[lo..hi],
                &mut buf.val[lo..hi],
                &mut buf.cov[lo..hi],
            );
        }
    }

    /// `buf.cov` over `lo..hi` as [`Self::fill`] leaves it wherever it is ≥ 1 (all the
    /// refinement's fixed pixel set needs). Off a single log step only the coverage is
    /// computed, without the model: where the coverage is ≥ 1 the pixel's own kernel weight
    /// makes Σ K w > 0, so the model exists and [`Self::fill`] gives the same coverage.
    fn fill_for_cover(&self, dv: f64, lo: usize, hi: usize, buf: &mut Work) {
        if self.one_log_step() {
            return self.fill(dv, lo, hi, buf);
        }
        let qu = self.shift_u(dv);
        let gs = self.src.grid();
        let mut hint = 0;
        for i in lo..hi {
            let u = self.tgt_u[i] - qu;
            buf.cov[i] = match gs.locate_from(u, hint) {
                Some((k, f)) => {
                    hint = k;
                    gs.coverage(k, f)
                }
                None => 0.0,
            };
        }
    }

    /// Set the sums' inputs `buf.c`, `buf.a` over `lo..hi` from a filled buffer, with the
    /// coverage `buf.cov` or, with `fixed`, the refinement's fixed 0/1 weights `buf.fix`.
    fn weights_from_fill(&self, lo: usize, hi: usize, fixed: bool, buf: &mut Work) {
        let ra = self.src.flux_ref;
        for i in lo..hi {
            let c = if fixed { buf.fix[i] } else { buf.cov[i] };
            buf.c[i] = c;
            buf.a[i] = if c > 0.0 { buf.val[i] - ra } else { 0.0 };
        }
    }

    /// Sums of bin pixel range `lo..hi` from `buf.c`, `buf.a`.
    #[inline]
    fn sums(&self, lo: usize, hi: usize, buf: &Work) -> Sums {
        let t = self.tgt;
        sums_kernel(
            &t.weight[lo..hi],
            &t.wb[lo..hi],
            &t.wbb[lo..hi],
            &buf.c[lo..hi],
            &buf.a[lo..hi],
        )
    }

    /// r of bin `j` at trial dv (exact model; coverage weights, or the fixed ones with `fixed`).
    /// The fill of bin `j` at `dv` comes from `buf`'s memo of the last fills when it is there
    /// (the refinement starts at the climb's last grid point) and goes into it otherwise.
    pub(super) fn r_bin(
        &self,
        j: usize,
        dv: f64,
        fixed: bool,
        buf: &mut Work,
        min_pixels: usize,
    ) -> f64 {
        let (lo, hi) = self.bins[j];
        let key = (j, dv.to_bits());
        if let Some(m) = buf.memo.iter().find(|m| m.key == Some(key)) {
            buf.val[lo..hi].copy_from_slice(&m.val);
            buf.cov[lo..hi].copy_from_slice(&m.cov);
        } else {
            self.fill(dv, lo, hi, buf);
            let m = &mut buf.memo[buf.memo_next];
            buf.memo_next = (buf.memo_next + 1) % MEMO_FILLS;
            m.key = Some(key);
            m.val.clear();
            m.val.extend_from_slice(&buf.val[lo..hi]);
            m.cov.clear();
            m.cov.extend_from_slice(&buf.cov[lo..hi]);
        }
        self.weights_from_fill(lo, hi, fixed, buf);
        let mut sums = self.sums(lo, hi, buf);
        if let Some(t) = &self.shared {
            sums.remove_cross(t.expected(-self.shift_u(dv), lo, &buf.c[lo..hi]));
        }
        sums.r(min_pixels)
    }

    /// The coarse grid's r of every bin at trial `dv`, into `out`: the source model's values
    /// at its own pixels (precomputed) interpolated linearly to the shifted positions, with
    /// the same coverage as [`Self::fill`]; at the edge of a gap (one bracketing pixel
    /// usable) the value of the usable one ([`CoarseSource`](super::CoarseSource)). Only
    /// used to pick the bracket; the refinement evaluates the model exactly. On one log step
    /// every target pixel has the same source interval offset and fraction f, and the sums
    /// are polynomials in f whose coefficients depend on the offset only: `polys` keeps them
    /// for the last offset seen, so that the grid's
    /// shifts that share it cost one pass. Where the grids are not log-uniform with one step
    /// (MUSE's linear λ), the same interpolation with each target pixel's own source interval
    /// and fraction (located by a walk), a gather instead of contiguous slices.
    #[allow(clippy::too_many_arguments)]
    fn coarse_r(
        &self,
        dv: f64,
        lo: usize,
        hi: usize,
        min_pixels: usize,
        buf: &mut Work,
        polys: &mut OffsetPolys,
        out: &mut [f64],
    ) {
        let gs = self.src.grid();
        let gt = self.tgt.grid();
        let (s, t) = (self.src, self.tgt);
        let cs = &s.coarse;
        if !self.one_log_step() {
            // The same interpolation with a per-pixel interval and phase (a gather), the
            // interval found by a walk from the previous pixel's (as `LogGrid::locate_from`).
            let qu = self.shift_u(dv);
            let us = &gs.u[..];
            let n = us.len();
            let (first, last) = (us[0], us[n - 1]);
            let mut k = 0;
            let px = self.tgt_u[lo..hi]
                .iter()
                .zip(&mut buf.c[lo..hi])
                .zip(&mut buf.a[lo..hi]);
            for ((&tu, c), a) in px {
                let u = tu - qu;
                if !(u >= first && u <= last) {
                    (*c, *a) = (0.0, 0.0);
                    continue;
                }
                while us[k] > u {
                    k -= 1;
                }
                while k + 1 < n && us[k + 1] <= u {
                    k += 1;
                }
                let f = if k + 1 < n {
                    (u - us[k]) / (us[k + 1] - us[k])
                } else {
                    0.0
                };
                *c = cs.cov[k] + f * cs.dcov[k];
                *a = cs.val[k] + f * cs.dval[k];
            }
            for (o, &(blo, bhi)) in out.iter_mut().zip(&self.bins) {
                *o = self.sums(blo, bhi, buf).r(min_pixels);
            }
            return;
        }
        let q = self.sign * (dv / C_KMS).ln_1p();
        let u_start = (gt.ln_of(lo) - q - gs.x0) / gs.h;
        let n = gs.len() as i64;
        let k0f = u_start.floor();
        let f = u_start - k0f;
        // Source pixel p = i + off for target pixel i; only 0 <= p < n has coverage.
        let off = k0f as i64 - lo as i64;
        if polys.off != Some(off) {
            polys.bins.clear();
            polys.bins.extend(self.bins.iter().map(|&(blo, bhi)| {
                let i0 = (blo as i64).max(-off).min(bhi as i64) as usize;
                let i1 = (bhi as i64).min(n - off).max(i0 as i64) as usize;
                let p0 = (i0 as i64 + off) as usize;
                let p1 = p0 + (i1 - i0);
                let poly = if i1 > i0 {
                    coarse_poly(
                        cs.slices(p0, p1),
                        &t.weight[i0..i1],
                        &t.wb[i0..i1],
                        &t.wbb[i0..i1],
                    )
                } else {
                    CoarsePoly::default()
                };
                (poly, i0, i1)
            }));
            polys.off = Some(off);
        }
        for (o, &(poly, i0, i1)) in out.iter_mut().zip(&polys.bins) {
            let mut sums = poly.at(f);
            if let Some(t) = &self.shared {
                sums.remove_cross(t.expected_full(-self.shift_u(dv), i0, i1));
            }
            *o = sums.r(min_pixels);
        }
    }

    /// Both grids log-uniform with the same step: the coarse grid's interpolation runs over
    /// contiguous slices and picks the bracket alone (see [`Self::search`]).
    fn one_log_step(&self) -> bool {
        let (gs, gt) = (self.src.grid(), self.tgt.grid());
        gs.uniform && gt.uniform && (gt.h / gs.h - 1.0).abs() < 1e-9
    }

    /// From coarse grid point `g` of bin `j`, climb the exact r (coverage weights, the
    /// model evaluated exactly at the trial shifts `v0 + g·step`) to a grid point whose
    /// neighbours are not higher: the grid point the exact coarse grid's maximum would give
    /// when it is the local maximum nearest the interpolated one.
    #[allow(clippy::too_many_arguments)]
    fn climb(
        &self,
        j: usize,
        g: usize,
        v0: f64,
        step: f64,
        ng: usize,
        min_pixels: usize,
        buf: &mut Work,
    ) -> usize {
        let r_at = |g: usize, buf: &mut Work| {
            let r = self.r_bin(j, v0 + g as f64 * step, false, buf, min_pixels);
            if r.is_finite() {
                r
            } else {
                f64::NEG_INFINITY
            }
        };
        let mut g = g;
        let mut rg = r_at(g, buf);
        let mut left = if g > 0 {
            r_at(g - 1, buf)
        } else {
            f64::NEG_INFINITY
        };
        let mut right = if g + 1 < ng {
            r_at(g + 1, buf)
        } else {
            f64::NEG_INFINITY
        };
        loop {
            if left > rg && left >= right {
                right = rg;
                rg = left;
                g -= 1;
                left = if g > 0 {
                    r_at(g - 1, buf)
                } else {
                    f64::NEG_INFINITY
                };
            } else if right > rg {
                left = rg;
                rg = right;
                g += 1;
                right = if g + 1 < ng {
                    r_at(g + 1, buf)
                } else {
                    f64::NEG_INFINITY
                };
            } else {
                return g;
            }
        }
    }

    /// Set the fixed weights `buf.fix` of bin `j` to 1 on the pixels fully covered at both
    /// trial shifts `a` and `b` (km/s), 0 elsewhere: the pixel set of a smooth r between them.
    fn fix_covered(&self, j: usize, a: f64, b: f64, buf: &mut Work) {
        let (blo, bhi) = self.bins[j];
        self.fill_for_cover(a, blo, bhi, buf);
        for i in blo..bhi {
            buf.fix[i] = if buf.cov[i] >= 1.0 { 1.0 } else { 0.0 };
        }
        self.fill_for_cover(b, blo, bhi, buf);
        for i in blo..bhi {
            if buf.cov[i] < 1.0 {
                buf.fix[i] = 0.0;
            }
        }
    }

    /// Maximise r of bin `j` by Brent's method in the bracket around grid point `g`, on the
    /// pixel set fully covered at both ends of the bracket (so that r is smooth there and no
    /// pixel enters or leaves at a whole-pixel shift). Returns (dv, r) or None.
    fn refine(
        &self,
        j: usize,
        a: f64,
        x0: f64,
        b: f64,
        cfg: &PairConfig,
        buf: &mut Work,
    ) -> Option<(f64, f64)> {
        self.fix_covered(j, a, b, buf);
        let r0 = self.r_bin(j, x0, true, buf, cfg.min_pixels);
        let mut f = |dv: f64| {
            let r = self.r_bin(j, dv, true, buf, cfg.min_pixels);
            if r.is_finite() {
                -r
            } else {
                f64::INFINITY
            }
        };
        let f0 = if r0.is_finite() { -r0 } else { f64::INFINITY };
        let (x, fx) = brent_min(&mut f, a, x0, b, f0, cfg.tol_kms);
        fx.is_finite().then_some((x, -fx))
    }

    /// Search every bin: returns per bin (value, at_edge).
    pub(super) fn search(&self, cfg: &PairConfig, buf: &mut Work) -> Vec<(Option<f64>, bool)> {
        // The memo's keys are this direction's (bin, trial shift).
        buf.forget();
        let nb = self.bins.len();
        let lo = self.bins.iter().map(|b| b.0).min().unwrap_or(0);
        let hi = self.bins.iter().map(|b| b.1).max().unwrap_or(0);
        let ng = (2.0 * cfg.range_kms / cfg.coarse_step_kms).round() as usize + 1;
        let step = 2.0 * cfg.range_kms / (ng - 1) as f64;
        let v0 = cfg.center_kms - cfg.range_kms;
        let mut best = vec![(f64::NEG_INFINITY, usize::MAX); nb];
        let mut rs = vec![f64::NAN; nb];
        if lo < hi {
            let mut polys = OffsetPolys::default();
            for g in 0..ng {
                let dv = v0 + g as f64 * step;
                self.coarse_r(dv, lo, hi, cfg.min_pixels, buf, &mut polys, &mut rs);
                for (j, &r) in rs.iter().enumerate() {
                    if r.is_finite() && r > best[j].0 {
                        best[j] = (r, g);
                    }
                }
            }
        }
        let mut out = Vec::with_capacity(nb);
        let climb = !self.one_log_step();
        for (j, &(_, g0)) in best.iter().enumerate() {
            if g0 == usize::MAX {
                out.push((None, false));
                continue;
            }
            // Off a single log step the interpolation is coarser (up to ~1.5 pixel-units per
            // interval on a linear-λ grid): the exact r decides the bracket's centre.
            let mut g = if climb {
                self.climb(j, g0, v0, step, ng, cfg.min_pixels, buf)
            } else {
                g0
            };
            let mut res = (None, false);
            // If the refined maximum sits on a bracket end, move the bracket one step that
            // way (the coarse grid is approximate) — at most a few times.
            for _ in 0..4 {
                if g == 0 || g == ng - 1 {
                    res = (None, true);
                    break;
                }
                let (a, x0, b) = (
                    v0 + (g - 1) as f64 * step,
                    v0 + g as f64 * step,
                    v0 + (g + 1) as f64 * step,
                );
                match self.refine(j, a, x0, b, cfg, buf) {
                    None => {
                        res = (None, false);
                        break;
                    }
                    Some((x, _)) => {
                        res = (Some(x), false);
                        let near = 3.0 * cfg.tol_kms;
                        if x - a < near {
                            g -= 1;
                        } else if b - x < near {
                            g += 1;
                        } else {
                            break;
                        }
                    }
                }
            }
            out.push(res);
        }
        out
    }
}

/// Scratch buffers of one estimate: the shifted model and its coverage per target pixel,
/// and the inputs of the sums.
pub(super) struct Work {
    val: Vec<f64>,
    pub(super) cov: Vec<f64>,
    /// Fixed pixel weights (0 or 1) used instead of `cov` during a refinement.
    fix: Vec<f64>,
    /// Source grid coordinate of each shifted target pixel (non-uniform grids).
    u: Vec<f64>,
    /// Coverage weight per pixel for the sums (`cov` or `fix`).
    c: Vec<f64>,
    /// `model − src.flux_ref` per pixel (0 where c = 0).
    a: Vec<f64>,
    /// The last [`MEMO_FILLS`] exact fills of one direction ([`Direction::r_bin`]).
    memo: [FillMemo; MEMO_FILLS],
    /// The memo entry the next fill replaces.
    memo_next: usize,
}

/// Fills kept by [`Work::memo`]: the climb's last grid point is one of its last three
/// evaluations (it and its two neighbours), and the refinement starts there.
const MEMO_FILLS: usize = 3;

/// One memoised fill: bin and trial shift (f64 bits), and `val`, `cov` over the bin's pixels.
#[derive(Default)]
struct FillMemo {
    key: Option<(usize, u64)>,
    val: Vec<f64>,
    cov: Vec<f64>,
}

impl Work {
    /// Empty the memo of fills: its keys are one direction's, so call this before using the
    /// buffer for another direction.
    pub(super) fn forget(&mut self) {
        for m in &mut self.memo {
            m.key = None;
        }
    }

    pub(super) fn new(n: usize) -> Self {
        Work {
            val: vec![f64::NAN; n],
            cov: vec![0.0; n],
            fix: vec![0.0; n],
            u: vec![0.0; n],
            c: vec![0.0; n],
            a: vec![0.0; n],
            memo: Default::default(),
            memo_next: 0,
        }
    }
}
