//! Whether a velocity's posterior is multimodal: the one decision, [`posterior_multimodal`],
//! made for every velocity of a NUTS fit whose R̂ says its chains did not mix.
//!
//! Three tests on the chains of one scalar, any one of which calls it multimodal, all with
//! the same scale [`MODE_SEPARATION_SDS`]:
//!
//! 1. *chains in separate modes*: two chains' means are more than that many pooled
//!    within-chain sds apart (each chain stuck in its own mode);
//! 2. *a gap within one chain*: one chain's sorted draws have an empty gap wider than that
//!    many sds of the larger side (a chain that hopped between modes once);
//! 3. *two groups in the pooled draws* ([`best_two_group_split`]): the best two-group split
//!    of all chains' draws together has Ashman's D above it, with at least
//!    [`MIN_MODE_FRACTION`] of the draws in the smaller group. This one tolerates chains that
//!    all cross between the modes with transit draws filling the valley, which 1 and 2 miss
//!    (realistic-young seed 6, spaxel (17, 54): docs/global.md, "Mixing on realistic-edge
//!    seed 6").
//!
//! And one decision about the velocities near them, [`coupled_to_modes`]: a velocity whose
//! chains disagree only because a multimodal velocity within [`COUPLING_HOPS`] edges sits in
//! different modes in different chains ([`mixed_given_modes`]) is reported as multimodal
//! too (realistic-young seed 8, (29, 12) and (30, 12) beside the bimodal (25, 12) and
//! (26, 12): docs/global.md, "Session 10").

use super::diagnostics::Diagnoser;

/// The separation, in sds, above which a poorly mixed velocity is called multimodal: 4.
///
/// - Chain means: a unimodal posterior that mixes slowly leaves chain means about one sd
///   apart (each chain has explored most of the mode); chains stuck in two modes of a spaxel
///   whose edges fall into two inconsistent groups (the Student-t's "either group may be the
///   outlier") sit many sds apart.
/// - Ashman's D of the pooled draws' best two-group split: a split always manufactures some
///   separation, so D of a unimodal sample is not 0 but, for large samples, 2.65 for a
///   Gaussian (derived at [`best_two_group_split`]), 2.0 for a Student-t(4), 2.6 or less for
///   skewed shapes (exponential, gamma(2), lognormal σ = 1), 3.46 for a uniform (the flattest
///   common unimodal shape); 4 chains of slowly mixing AR(1) draws (φ = 0.99) of one Gaussian
///   give 2.5–3.1. A mixture of two unit Gaussians d apart gives D ≈ d once they separate
///   (numerically, 4000 draws: d = 4 gives 4.2 at equal weights and 3.7 with 15% in one, d =
///   5 gives 5.1, d = 11 gives 11), and 2.9 (equal) or 2.6 (15%) at d = 2, where the mixture
///   is one flat-topped bump. So 4 is above every unimodal value, calls modes about 4–5 sds
///   apart separate, and is the same "modes 4 sds apart" as the chain-means test: one
///   constant serves all three tests.
pub const MODE_SEPARATION_SDS: f64 = 4.0;

/// The smallest share of the draws a mode must hold to count (the gap test and the pooled
/// split): 5%. A few far draws are a tail, not a mode; and the split is searched only among
/// those leaving this share on each side, so one extreme draw cannot win it.
pub const MIN_MODE_FRACTION: f64 = 0.05;

/// Draws a chain (gap test) or the pooled draws (split test) need before their shape is
/// judged: 40.
const MIN_DRAWS: usize = 40;

/// The best two-group split of a sample (see [`best_two_group_split`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TwoGroupSplit {
    /// The split point: the first draw of the upper group.
    pub cut: f64,
    /// Share of the draws in the smaller group.
    pub minor_fraction: f64,
    /// Means of the lower and upper groups.
    pub means: [f64; 2],
    /// Standard deviations (1/n) of the lower and upper groups.
    pub sds: [f64; 2],
    /// Ashman's D = |μ₁ − μ₂| / √((σ₁² + σ₂²)/2).
    pub ashman_d: f64,
}

/// The best two-group split of `draws` (non-finite ones are dropped) and its Ashman's D, or
/// `None` with fewer than 40 finite draws.
///
/// Otsu's rule: of the splits of the sorted draws into a lower and an upper group, each with
/// at least [`MIN_MODE_FRACTION`] of the draws, the one maximising the between-group variance
/// w₁w₂(μ₁ − μ₂)² (equivalently, minimising the pooled within-group variance). Then Ashman's
/// D = |μ₁ − μ₂| / √((σ₁² + σ₂²)/2) measures how far apart the two groups are in units of
/// their own spread (Ashman, Bird & Zepf 1994).
///
/// What a single Gaussian N(0, 1) gives, for large samples: by symmetry the best split is at
/// the median, so each group is a half-normal, with mean ±√(2/π) = ±0.798 and variance
/// E[z²] − E[|z|]² = 1 − 2/π = 0.363. Hence D = 2√(2/π) / √(1 − 2/π) = 2.647, far from 0
/// because the split itself separates the two halves, and below [`MODE_SEPARATION_SDS`]
/// (checked numerically in the tests). A Student-t(4) gives 2 E|t| / √(E t² − (E|t|)²) =
/// 2·1/√(2 − 1) = 2 (its groups' tails are wide).
pub fn best_two_group_split(draws: &[f64]) -> Option<TwoGroupSplit> {
    let mut v: Vec<f64> = draws.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < MIN_DRAWS {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    // Centred, so the prefix sums of x² do not cancel (velocities sit hundreds of km/s from 0
    // with sds of tens).
    let c = v.iter().sum::<f64>() / n as f64;
    let (mut s1, mut s2) = (vec![0.0; n + 1], vec![0.0; n + 1]);
    for i in 0..n {
        let x = v[i] - c;
        s1[i + 1] = s1[i] + x;
        s2[i + 1] = s2[i] + x * x;
    }
    let mean = |a: usize, b: usize| (s1[b] - s1[a]) / (b - a) as f64;
    let var = |a: usize, b: usize| {
        let m = mean(a, b);
        ((s2[b] - s2[a]) / (b - a) as f64 - m * m).max(0.0)
    };
    // Lower group v[..i], upper v[i..]; each at least the minimum share (and one draw).
    let k = ((MIN_MODE_FRACTION * n as f64).ceil() as usize).max(1);
    let mut best: Option<(f64, usize)> = None;
    for i in k..=n - k {
        let (w1, w2) = (i as f64 / n as f64, (n - i) as f64 / n as f64);
        let between = w1 * w2 * (mean(0, i) - mean(i, n)).powi(2);
        if best.is_none_or(|(b, _)| between > b) {
            best = Some((between, i));
        }
    }
    let (_, i) = best?;
    let (m1, m2) = (mean(0, i), mean(i, n));
    let (v1, v2) = (var(0, i), var(i, n));
    Some(TwoGroupSplit {
        cut: v[i],
        minor_fraction: i.min(n - i) as f64 / n as f64,
        means: [m1 + c, m2 + c],
        sds: [v1.sqrt(), v2.sqrt()],
        ashman_d: (m2 - m1).abs() / ((v1 + v2) / 2.0).sqrt(),
    })
}

/// Whether a velocity's chains did not mix: R̂ above `rhat_warn` (1.01 by default) or bulk
/// ESS below `ess_warn` (400). NaN (no R̂ or ESS: Laplace draws, the reference) is mixed.
pub fn unmixed(rhat: f64, ess_bulk: f64, rhat_warn: f64, ess_warn: f64) -> bool {
    rhat > rhat_warn || ess_bulk < ess_warn
}

/// Whether one scalar's posterior is multimodal, from its chains' draws and whether they
/// mixed ([`unmixed`]): the one decision velmap makes (`VEL_MASK` bit `MULTIMODAL`,
/// `n_multimodal`, and the validation's mixing requirement, which leaves such velocities
/// out).
///
/// Judged only where the chains did not mix: a well-mixed velocity is summarised as it is,
/// whatever its shape. Both mixing criteria open the test: two modes that every chain
/// crosses leave R̂ near 1 but the bulk ESS low (the chains cross rarely). Then multimodal if
/// any of
///
/// 1. two chains' means differ by more than [`MODE_SEPARATION_SDS`] pooled within-chain sds;
/// 2. one chain's sorted draws have a gap wider than [`MODE_SEPARATION_SDS`] times the larger
///    side's sd, with at least [`MIN_MODE_FRACTION`] of its draws on each side;
/// 3. the pooled draws' best two-group split ([`best_two_group_split`]) has Ashman's D above
///    [`MODE_SEPARATION_SDS`] (its smaller group holds at least [`MIN_MODE_FRACTION`] by
///    construction): two modes that every chain visits, with transit draws in the valley.
pub fn posterior_multimodal(chains: &[&[f64]], unmixed: bool) -> bool {
    unmixed
        && (chain_means_apart(chains)
            || chains.iter().any(|c| gap_within_chain(c))
            || pooled_two_groups(chains))
}

/// Test 1: some two chains' means differ by more than [`MODE_SEPARATION_SDS`] pooled
/// within-chain sds.
fn chain_means_apart(chains: &[&[f64]]) -> bool {
    let stats: Vec<(f64, f64)> = chains
        .iter()
        .filter(|c| c.len() > 1)
        .map(|c| {
            let n = c.len() as f64;
            let m = c.iter().sum::<f64>() / n;
            (
                m,
                c.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0),
            )
        })
        .collect();
    if stats.is_empty() {
        return false;
    }
    let w = (stats.iter().map(|s| s.1).sum::<f64>() / stats.len() as f64).sqrt();
    if w.is_nan() || w <= 0.0 {
        return false;
    }
    let (lo, hi) = stats
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), s| {
            (a.min(s.0), b.max(s.0))
        });
    hi - lo > MODE_SEPARATION_SDS * w
}

/// Test 2: a chain that hopped between two modes has a wide empty gap in its own draws.
fn gap_within_chain(c: &[f64]) -> bool {
    let mut v: Vec<f64> = c.iter().copied().filter(|x| x.is_finite()).collect();
    if v.len() < MIN_DRAWS {
        return false;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    // Prefix sums of x and x² give each side's sd in O(1).
    let (mut s1, mut s2) = (vec![0.0; n + 1], vec![0.0; n + 1]);
    for i in 0..n {
        s1[i + 1] = s1[i] + v[i];
        s2[i + 1] = s2[i] + v[i] * v[i];
    }
    let sd = |a: usize, b: usize| {
        let k = (b - a) as f64;
        let m = (s1[b] - s1[a]) / k;
        ((s2[b] - s2[a]) / k - m * m).max(0.0).sqrt()
    };
    // A gap after draw i (at least 5% of the draws on each side), compared with the larger
    // side's own spread.
    (n / 20..n - n / 20).any(|i| {
        let gap = v[i] - v[i - 1];
        let spread = sd(0, i).max(sd(i, n));
        spread > 0.0 && gap > MODE_SEPARATION_SDS * spread
    })
}

/// Test 3: the pooled draws fall into two groups more than [`MODE_SEPARATION_SDS`] apart
/// by Ashman's D.
fn pooled_two_groups(chains: &[&[f64]]) -> bool {
    let all: Vec<f64> = chains.iter().flat_map(|c| c.iter().copied()).collect();
    best_two_group_split(&all)
        .is_some_and(|s| s.minor_fraction >= MIN_MODE_FRACTION && s.ashman_d > MODE_SEPARATION_SDS)
}

/// Graph hops within which a velocity can inherit a multimodal velocity's modes: 2 (an
/// edge to it, or to a spaxel that has one). The posterior couples velocities through their
/// edges; further away a shift conditional on the mode is too small to move R̂. The walk
/// leaves out the reference, which is fixed and couples nothing; it does pass through the
/// anchors, whose many edges dilute what they pass on (the test of [`mixed_given_modes`],
/// not the walk, decides).
pub const COUPLING_HOPS: usize = 2;

/// Whether a velocity whose chains did not mix does mix once the mode of a multimodal
/// velocity is accounted for: its chains' disagreement is that velocity's modes, not its own.
///
/// Each draw is labelled by the side of the multimodal velocity's best two-group split
/// ([`best_two_group_split`] of its pooled draws) it falls on; the target's pooled mean on
/// each side gives the shift β; the target's draws less β × label are diagnosed again. Mixed
/// (R̂ ≤ `rhat_warn` and bulk ESS ≥ `ess_warn`, [`unmixed`]) means the target's posterior is
/// a mixture of two shifted components, one per mode of the other velocity, whose weights
/// its chains did not estimate: it is as unreliable as a multimodal velocity, and reported as
/// one. A velocity that mixes slowly on its own stays unmixed after the shift.
pub fn mixed_given_modes(
    target: &[&[f64]],
    modal: &[&[f64]],
    dg: &Diagnoser,
    rhat_warn: f64,
    ess_warn: f64,
) -> bool {
    if target.len() != modal.len() || target.iter().zip(modal).any(|(t, m)| t.len() != m.len()) {
        return false;
    }
    let pooled: Vec<f64> = modal.iter().flat_map(|c| c.iter().copied()).collect();
    let Some(split) = best_two_group_split(&pooled) else {
        return false;
    };
    let (mut n, mut s) = ([0.0f64; 2], [0.0f64; 2]);
    for (t, m) in target.iter().zip(modal) {
        for (&x, &y) in t.iter().zip(m.iter()) {
            let side = (y >= split.cut) as usize;
            n[side] += 1.0;
            s[side] += x;
        }
    }
    if n[0] == 0.0 || n[1] == 0.0 {
        return false;
    }
    let beta = s[1] / n[1] - s[0] / n[0];
    let residual: Vec<Vec<f64>> = target
        .iter()
        .zip(modal)
        .map(|(t, m)| {
            t.iter()
                .zip(m.iter())
                .map(|(&x, &y)| if y >= split.cut { x - beta } else { x })
                .collect()
        })
        .collect();
    let refs: Vec<&[f64]> = residual.iter().map(|c| c.as_slice()).collect();
    let d = dg.scalar(&refs);
    d.rhat.is_finite()
        && d.ess_bulk.is_finite()
        && !unmixed(d.rhat, d.ess_bulk, rhat_warn, ess_warn)
}

/// The velocities whose chains did not mix only through the modes of a multimodal velocity
/// within [`COUPLING_HOPS`] of them ([`mixed_given_modes`]). `neighbours[k]`: the velocities
/// sharing an edge with k; `chains(k)`: k's draws, one vector per chain; `unmixed[k]`,
/// `multimodal[k]`: the per-velocity decisions already made. Multimodal and mixed velocities
/// are never returned.
pub fn coupled_to_modes(
    neighbours: &[Vec<usize>],
    chains: &dyn Fn(usize) -> Vec<Vec<f64>>,
    unmixed: &[bool],
    multimodal: &[bool],
    dg: &Diagnoser,
    rhat_warn: f64,
    ess_warn: f64,
) -> Vec<bool> {
    let n = neighbours.len();
    let mut near: Vec<Vec<usize>> = vec![Vec::new(); n];
    let mut marked = vec![false; n];
    for m in (0..n).filter(|&m| multimodal[m]) {
        let mut seen = vec![m];
        marked[m] = true;
        let mut frontier = vec![m];
        for _ in 0..COUPLING_HOPS {
            let mut next = Vec::new();
            for &u in &frontier {
                for &w in &neighbours[u] {
                    if !marked[w] {
                        marked[w] = true;
                        seen.push(w);
                        next.push(w);
                    }
                }
            }
            frontier = next;
        }
        for &k in &seen {
            marked[k] = false;
            if k != m && unmixed[k] && !multimodal[k] {
                near[k].push(m);
            }
        }
    }
    // Each multimodal velocity's draws, read once.
    let modal: std::collections::HashMap<usize, Vec<Vec<f64>>> = (0..n)
        .filter(|&m| multimodal[m])
        .map(|m| (m, chains(m)))
        .collect();
    near.iter()
        .enumerate()
        .map(|(k, ms)| {
            if ms.is_empty() {
                return false;
            }
            let target = chains(k);
            let tr: Vec<&[f64]> = target.iter().map(|c| c.as_slice()).collect();
            ms.iter().any(|m| {
                let mr: Vec<&[f64]> = modal[m].iter().map(|c| c.as_slice()).collect();
                mixed_given_modes(&tr, &mr, dg, rhat_warn, ess_warn)
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_distr::{Distribution, StandardNormal};

    fn rng(seed: u64) -> rand::rngs::StdRng {
        rand::rngs::StdRng::seed_from_u64(seed)
    }

    fn z(r: &mut rand::rngs::StdRng) -> f64 {
        StandardNormal.sample(r)
    }

    /// `nc` AR(1) chains of `nd` draws with stationary N(0, 1) margins and lag-1
    /// autocorrelation `phi` (slow mixing), each started at its own overdispersed point.
    fn ar1_chains(nc: usize, nd: usize, phi: f64, seed: u64) -> Vec<Vec<f64>> {
        let mut r = rng(seed);
        let e = (1.0 - phi * phi).sqrt();
        (0..nc)
            .map(|c| {
                let mut x = 2.0 * (c as f64 - (nc as f64 - 1.0) / 2.0);
                (0..nd)
                    .map(|_| {
                        x = phi * x + e * z(&mut r);
                        x
                    })
                    .collect()
            })
            .collect()
    }

    fn refs(c: &[Vec<f64>]) -> Vec<&[f64]> {
        c.iter().map(|c| c.as_slice()).collect()
    }

    /// The derivation at `best_two_group_split`: a Gaussian's best split is at its median and
    /// gives D = 2√(2/π)/√(1 − 2/π) = 2.647; a Student-t(4)'s gives 2.
    #[test]
    fn ashman_d_of_one_gaussian_is_2_65() {
        let exact =
            2.0 * (2.0 / std::f64::consts::PI).sqrt() / (1.0 - 2.0 / std::f64::consts::PI).sqrt();
        assert!((exact - 2.647).abs() < 1e-3, "{exact}");
        let mut r = rng(11);
        let x: Vec<f64> = (0..200_000).map(|_| 3.0 + 50.0 * z(&mut r)).collect();
        let s = best_two_group_split(&x).unwrap();
        assert!(
            (s.ashman_d - exact).abs() < 0.02,
            "D {} vs {exact}",
            s.ashman_d
        );
        assert!((s.cut - 3.0).abs() < 2.0, "split at the median: {}", s.cut);
        assert!((s.minor_fraction - 0.5).abs() < 0.01);
        let t: Vec<f64> = (0..200_000).map(|_| student_t4(&mut r)).collect();
        let d = best_two_group_split(&t).unwrap().ashman_d;
        assert!((d - 2.0).abs() < 0.1, "t(4): D {d}");
    }

    fn student_t4(r: &mut rand::rngs::StdRng) -> f64 {
        let chi2: f64 = (0..4).map(|_| z(r).powi(2)).sum();
        z(r) / (chi2 / 4.0).sqrt()
    }

    /// Several slowly mixing chains of one Gaussian mode are not multimodal, even with R̂ far
    /// above the gate: not at φ = 0.95 nor 0.99 (the chains' means then wander ~1 sd).
    #[test]
    fn slow_unimodal_gaussian_chains_are_not_multimodal() {
        for (phi, seed) in [(0.0, 1), (0.9, 2), (0.95, 3), (0.99, 4), (0.99, 5)] {
            let c = ar1_chains(4, 1000, phi, seed);
            let d = best_two_group_split(&c.concat()).unwrap().ashman_d;
            assert!(d < 3.5, "phi {phi}: D {d}");
            assert!(
                !posterior_multimodal(&refs(&c), true),
                "phi {phi}: flagged, D {d}"
            );
        }
    }

    /// Heavy tails are not a second mode: 4 chains of Student-t(4) draws.
    #[test]
    fn student_t4_is_not_multimodal() {
        let mut r = rng(7);
        let c: Vec<Vec<f64>> = (0..4)
            .map(|_| {
                (0..1000)
                    .map(|_| 20.0 + 30.0 * student_t4(&mut r))
                    .collect()
            })
            .collect();
        let d = best_two_group_split(&c.concat()).unwrap().ashman_d;
        assert!(d < 2.6, "D {d}");
        assert!(!posterior_multimodal(&refs(&c), true));
    }

    /// Two modes 11 sd apart, 15% in the minor one, every chain visiting both with transit
    /// draws between them (the case the chain-means and gap tests miss): flagged, by the
    /// pooled split alone; and not flagged below the R̂ gate.
    #[test]
    fn two_modes_every_chain_visits_are_multimodal() {
        let mut r = rng(9);
        // Each chain: runs in a mode (AR(1), φ = 0.9), switching with a walk of transit draws
        // across the valley, so the chain spends ~15% of its time at 11 sd.
        let c: Vec<Vec<f64>> = (0..4)
            .map(|_| {
                let (mut out, mut x, mut minor) = (Vec::new(), 0.0, false);
                while out.len() < 1000 {
                    let len = if minor { 30 } else { 170 };
                    let mu = if minor { 11.0 } else { 0.0 };
                    for _ in 0..len {
                        x = mu + 0.9 * (x - mu) + 0.436 * z(&mut r);
                        out.push(x);
                    }
                    // Transit: 4 draws spread across the valley.
                    let (from, to) = if minor { (11.0, 0.0) } else { (0.0, 11.0) };
                    for j in 1..=4 {
                        let f = j as f64 / 5.0;
                        out.push(from + f * (to - from) + 0.5 * z(&mut r));
                    }
                    x = to;
                    minor = !minor;
                }
                out.truncate(1000);
                out.iter().map(|x| -30.0 + 40.0 * x).collect()
            })
            .collect();
        let rc = refs(&c);
        assert!(!chain_means_apart(&rc), "the chain means agree");
        assert!(
            !rc.iter().any(|c| gap_within_chain(c)),
            "no chain has an empty gap"
        );
        let s = best_two_group_split(&c.concat()).unwrap();
        assert!(
            (0.12..0.2).contains(&s.minor_fraction),
            "minor share {}",
            s.minor_fraction
        );
        assert!(s.ashman_d > 6.0, "D {}", s.ashman_d);
        assert!(posterior_multimodal(&rc, true));
        assert!(
            !posterior_multimodal(&rc, unmixed(1.005, 500.0, 1.01, 400.0)),
            "mixed"
        );
        // Every chain crosses the valley: R̂ can pass while the bulk ESS does not.
        assert!(
            posterior_multimodal(&rc, unmixed(1.005, 300.0, 1.01, 400.0)),
            "low ESS"
        );
    }

    /// Two modes only 2 sd apart (equal weights, or 15% minor) are one broad bump by this
    /// measure: not flagged.
    #[test]
    fn modes_two_sd_apart_are_not_multimodal() {
        let mut r = rng(13);
        for w in [0.5, 0.15] {
            let c: Vec<Vec<f64>> = (0..4)
                .map(|_| {
                    (0..1000)
                        .map(|_| {
                            let mu = if r.random::<f64>() < w { 2.0 } else { 0.0 };
                            mu + z(&mut r)
                        })
                        .collect()
                })
                .collect();
            let d = best_two_group_split(&c.concat()).unwrap().ashman_d;
            assert!(d < 3.5, "w {w}: D {d}");
            assert!(!posterior_multimodal(&refs(&c), true), "w {w}");
        }
    }

    /// The uniform, flattest of the common unimodal shapes, gives D = 1/√(1/12) = 3.46 < 4;
    /// a tail of fewer than 5% of the draws far out is not a mode either.
    #[test]
    fn a_flat_top_or_a_few_far_draws_are_not_modes() {
        let mut r = rng(17);
        let u: Vec<f64> = (0..100_000).map(|_| r.random::<f64>()).collect();
        let d = best_two_group_split(&u).unwrap().ashman_d;
        assert!((d - 12f64.sqrt()).abs() < 0.05, "uniform: D {d}");
        let mut c = ar1_chains(4, 1000, 0.5, 19);
        for x in c[0].iter_mut().take(120) {
            *x += 40.0; // 3% of the pooled draws, 40 sd out
        }
        let s = best_two_group_split(&c.concat()).unwrap();
        assert!(s.minor_fraction >= MIN_MODE_FRACTION);
        assert!(s.ashman_d < MODE_SEPARATION_SDS, "D {}", s.ashman_d);
    }

    #[test]
    fn too_few_or_constant_draws_decide_nothing() {
        assert!(best_two_group_split(&[1.0; 39]).is_none());
        let flat = [5.0; 400];
        assert!(!posterior_multimodal(&[&flat, &flat], true));
        assert!(!posterior_multimodal(&[], true));
        assert!(
            !posterior_multimodal(&[&flat], unmixed(f64::NAN, f64::NAN, 1.01, 400.0)),
            "no R̂"
        );
    }

    /// 4 chains of 1000 draws: a velocity stuck in +6 (chains 0, 2) or −6 (chains 1, 3) with
    /// unit sd, and a neighbour that is its mode's shift (2 × the side) plus independent unit
    /// noise: the neighbour's chains disagree (R̂ far above 1.01) only through the modes.
    fn modal_and_coupled(seed: u64) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
        let mut r = rng(seed);
        let modal: Vec<Vec<f64>> = (0..4)
            .map(|c| {
                let mu = if c % 2 == 0 { 6.0 } else { -6.0 };
                (0..1000).map(|_| mu + z(&mut r)).collect()
            })
            .collect();
        let coupled = modal
            .iter()
            .map(|ch| {
                ch.iter()
                    .map(|&y| if y > 0.0 { 2.0 } else { 0.0 } + z(&mut r))
                    .collect()
            })
            .collect();
        (modal, coupled)
    }

    #[test]
    fn a_velocity_shifted_by_a_neighbours_modes_mixes_given_them() {
        let (modal, coupled) = modal_and_coupled(11);
        let dg = Diagnoser::new(500);
        let mr = refs(&modal);
        let cr = refs(&coupled);
        let d = dg.scalar(&cr);
        assert!(unmixed(d.rhat, d.ess_bulk, 1.01, 400.0), "R-hat {}", d.rhat);
        assert!(
            !posterior_multimodal(&cr, true),
            "2 sds apart is not multimodal itself"
        );
        assert!(mixed_given_modes(&cr, &mr, &dg, 1.01, 400.0));
        // A velocity that mixes slowly on its own (AR(1), φ = 0.995) stays unmixed given the
        // modes: they explain nothing of it.
        let slow = ar1_chains(4, 1000, 0.995, 12);
        let sr = refs(&slow);
        let ds = dg.scalar(&sr);
        assert!(unmixed(ds.rhat, ds.ess_bulk, 1.01, 400.0));
        assert!(!mixed_given_modes(&sr, &mr, &dg, 1.01, 400.0));
    }

    #[test]
    fn coupling_is_looked_for_within_two_hops_of_a_multimodal_velocity_only() {
        // A path 0 - 1 - 2 - 3 - 4: 0 multimodal; 1, 2 and 4 shifted by its modes; 3 slow on
        // its own. 1 and 2 are within two hops and reported; 4 (four hops) is not, and 3
        // (unmixed, unrelated) is not.
        let (modal, c1) = modal_and_coupled(21);
        let (c2, c4) = (c1.clone(), c1.clone());
        let slow = ar1_chains(4, 1000, 0.995, 22);
        let all = [modal, c1, c2, slow, c4];
        let neighbours = vec![vec![1], vec![0, 2], vec![1, 3], vec![2, 4], vec![3]];
        let chains = |k: usize| all[k].clone();
        let dg = Diagnoser::new(500);
        let coupled = |unmixed: &[bool], multimodal: &[bool]| {
            coupled_to_modes(&neighbours, &chains, unmixed, multimodal, &dg, 1.01, 400.0)
        };
        let only_0 = [true, false, false, false, false];
        assert_eq!(
            coupled(&[true; 5], &only_0),
            vec![false, true, true, false, false]
        );
        // Nothing multimodal: nothing coupled; a mixed velocity is never reported.
        assert_eq!(coupled(&[true; 5], &[false; 5]), vec![false; 5]);
        let mixed = coupled(&[true, false, true, true, true], &only_0);
        assert_eq!(mixed, vec![false, false, true, false, false]);
    }
}
