//! The population offset of the blue bins, measured from the graph's own edges and removed
//! from every edge before the global fit (docs/method.md, "The population offset removed
//! from the edges (session 8)").
//!
//! Cross-correlating spectra of different stellar populations shifts the bins bluer than
//! about 4000 Å rest (the Balmer break, the high-order Balmer series, Ca H + K and the Ca H +
//! Hε blend change shape with age and metallicity), while the redder bins stay within a few
//! km/s (docs/method.md, "The population offset: where it is"). The shift is a property of
//! each spectrum's population, so for an edge a → b the blue bins read
//! `v_b − v_a + u(b) − u(a)` and the red ones `v_b − v_a`: the blue bins' *excess* over the
//! red ones, `d = mean(blue) − mean(red)`, measures `u(b) − u(a)`. That is a potential: it
//! closes around every cycle, so the global fit cannot see it in the closures, and along the
//! graph it adds up to a coherent offset of every spaxel whose population differs from the
//! reference's (+20 km/s over the outer disc of realistic-disc seed 6).
//!
//! Here the potential `u` is fitted to every edge's excess by least squares on the graph
//! (the reference fixed at 0), smoothed over the sky with a Gaussian of
//! `EdgeSetConfig::population_smoothing_spaxels` (a population changes over many spaxels; one
//! edge's excess is noisy), and each edge's estimate loses the blue bins' share of it:
//! `dv ← dv − f (ũ(b) − ũ(a))`, `f` the blue bins' share of the passing bins' weight in the
//! pair's mean (`n_blue / n_pass` with equal weights). The blue bins' noise stays in the
//! estimate; their systematic leaves it.
//! The red bins are the yardstick: whatever offset they share is not removed.

use crate::global::graph::Edge;
use crate::xcorr::{bin_weight, informed, BinWeights, PairEstimate};

/// Rest wavelength, Å, below which a bin counts as blue: a bin whose lower limit (in its
/// observed frame, divided by 1 + z) is bluer than this. 4000: the Balmer break, the
/// high-order Balmer series and Ca H + K with the Ca H + Hε blend, the windows that move
/// with the population on noiseless MaStar pairs (docs/method.md); the same wavelength as
/// the `--min-rest-aa` cut, which drops these bins instead.
pub const SPLIT_REST_AA: f64 = 4000.0;

/// Refuse a smoothing length that cannot be used, naming the option.
pub fn check_smoothing(smoothing_spaxels: f64) -> crate::Result<()> {
    if smoothing_spaxels.is_finite() && smoothing_spaxels > 0.0 {
        Ok(())
    } else {
        Err(crate::Error::config(format!(
            "--population-smoothing {smoothing_spaxels} must be a positive number of spaxels"
        )))
    }
}

/// The observed wavelength, Å, below which a bin is blue: [`SPLIT_REST_AA`] (1 + z), in the
/// observed frame when the redshift is unknown.
pub fn split_obs_aa(redshift: Option<f64>) -> f64 {
    SPLIT_REST_AA * (1.0 + redshift.unwrap_or(0.0))
}

/// What one pair estimate says of its blue bins: their excess over the red bins, km/s, and
/// their weight in the pair's `dv_kms` (the blue bins' share of the passing bins' weight:
/// their fraction with equal weights).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlueExcess {
    /// mean(blue passing bins) − mean(red passing bins), km/s.
    pub d_kms: f64,
    /// Σ_blue w / Σ_pass w (n_blue / n_pass with equal weights).
    pub weight: f64,
}

/// The blue excess of a fitted pair whose passing bins include at least one blue and one
/// red bin; bins with a lower limit below `split_obs_aa` (observed frame, Å) are blue, and
/// weigh in the pair's mean as `how` says.
pub fn blue_excess(est: &PairEstimate, how: BinWeights, split_obs_aa: f64) -> Option<BlueExcess> {
    if !est.fit {
        return None;
    }
    let passing =
        est.bins
            .iter()
            .filter(|b| b.pass)
            .filter_map(|b| match (b.dv_ab_kms, b.dv_ba_kms) {
                (Some(ab), Some(ba)) => Some((b.lo_aa, ab, ba, b.sd_kms)),
                _ => None,
            });
    excess_of_bins(passing, how, split_obs_aa)
}

/// The blue excess of passing bins given as (lower limit in the observed frame, Å;
/// `dv_ab_kms`; `dv_ba_kms`; `sd_kms`), each bin's value being (dv_ab − dv_ba) / 2 and its
/// weight its weight in the pair's mean ([`crate::xcorr::bin_weight`] under `how`): the
/// weighted means of the blue and the red bins, and the blue bins' share of the weight;
/// `None` without a blue and a red bin.
pub fn excess_of_bins(
    passing: impl IntoIterator<Item = (f64, f64, f64, f64)>,
    how: BinWeights,
    split_obs_aa: f64,
) -> Option<BlueExcess> {
    let bins: Vec<(f64, f64, f64, f64)> = passing.into_iter().collect();
    let informed = informed(how, bins.iter().map(|b| b.3));
    // (Σ w x, Σ w, count) of each side; with equal weights the sums of the paper's mean.
    let (mut blue, mut red) = ((0.0, 0.0, 0usize), (0.0, 0.0, 0usize));
    for &(lo, ab, ba, sd) in &bins {
        let side = if lo < split_obs_aa {
            &mut blue
        } else {
            &mut red
        };
        let w = bin_weight(informed, sd);
        side.0 += w * (0.5 * (ab - ba));
        side.1 += w;
        side.2 += 1;
    }
    if blue.2 == 0 || red.2 == 0 {
        return None;
    }
    Some(BlueExcess {
        d_kms: blue.0 / blue.1 - red.0 / red.1,
        weight: blue.1 / (blue.1 + red.1),
    })
}

/// The smoothed potential ũ at every node: least squares of `u_b − u_a = d` over `edges`
/// (node a, node b, d), `u[reference] = 0` (nodes in a part of the graph without the
/// reference are tied to 0 by a weak ridge), then smoothed over `positions`: at each node the
/// value of a plane fitted by least squares to the nodes that have an edge, with Gaussian
/// weights of σ `smoothing` spaxels (local-linear smoothing: unlike a weighted mean it keeps
/// a gradient at the border of the field, where a population gradient is largest). The
/// nodes are weighted alike (weighting by the number of edges would pull every spaxel near
/// the reference or an anchor, which have hundreds, to their value). NaN at a node with no
/// such node within 3σ.
pub fn offset_field(
    positions: &[(f64, f64)],
    reference: usize,
    edges: &[(usize, usize, f64)],
    smoothing: f64,
) -> Vec<f64> {
    let n = positions.len();
    let mut degree = vec![0.0f64; n];
    for &(a, b, _) in edges {
        degree[a] += 1.0;
        degree[b] += 1.0;
    }
    // Normal equations (L + ridge) u = r, L the graph Laplacian; the reference pinned by a
    // weight far above any degree, every node held to 0 by a ridge far below one edge.
    let pin = 1e6;
    let ridge = 1e-6;
    let mut rhs = vec![0.0; n];
    for &(a, b, d) in edges {
        rhs[b] += d;
        rhs[a] -= d;
    }
    let diag: Vec<f64> = (0..n)
        .map(|i| degree[i] + ridge + if i == reference { pin } else { 0.0 })
        .collect();
    let apply = |u: &[f64], out: &mut [f64]| {
        for i in 0..n {
            out[i] = diag[i] * u[i];
        }
        for &(a, b, _) in edges {
            out[a] -= u[b];
            out[b] -= u[a];
        }
    };
    let u = conjugate_gradient(n, &diag, &rhs, apply);

    // Sky smoothing, on a grid of the positions (cell 1 spaxel).
    let s = smoothing;
    let reach = (3.0 * s).ceil() as i64;
    let cell = |p: (f64, f64)| (p.0.round() as i64, p.1.round() as i64);
    let mut grid: std::collections::HashMap<(i64, i64), Vec<usize>> = Default::default();
    for (i, &p) in positions.iter().enumerate() {
        if degree[i] > 0.0 {
            grid.entry(cell(p)).or_default().push(i);
        }
    }
    (0..n)
        .map(|i| {
            let (xi, yi) = positions[i];
            let (cx, cy) = cell(positions[i]);
            // Weighted sums for the local plane u ≈ c0 + c1 dx + c2 dy.
            let mut m = [[0.0f64; 3]; 3];
            let mut v = [0.0f64; 3];
            for gy in cy - reach..=cy + reach {
                for gx in cx - reach..=cx + reach {
                    let Some(js) = grid.get(&(gx, gy)) else {
                        continue;
                    };
                    for &j in js {
                        let (dx, dy) = (positions[j].0 - xi, positions[j].1 - yi);
                        let w = (-(dx * dx + dy * dy) / (2.0 * s * s)).exp();
                        let basis = [1.0, dx, dy];
                        for a in 0..3 {
                            v[a] += w * basis[a] * u[j];
                            for b in 0..3 {
                                m[a][b] += w * basis[a] * basis[b];
                            }
                        }
                    }
                }
            }
            if !(m[0][0] > 0.0) {
                return f64::NAN;
            }
            // The plane's value at the node; the weighted mean where the neighbourhood does
            // not pin a plane (a line of spaxels, a lone spaxel).
            solve3(m, v).unwrap_or(v[0] / m[0][0])
        })
        .collect()
}

/// The first component of the solution of the 3 × 3 system `m x = v` (Cramer's rule), or
/// `None` when `m` is near singular (relative determinant below 1e-9).
fn solve3(m: [[f64; 3]; 3], v: [f64; 3]) -> Option<f64> {
    let det = |a: [[f64; 3]; 3]| {
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    };
    let d = det(m);
    let scale = m[0][0] * m[1][1] * m[2][2];
    if !(scale > 0.0) || d.abs() < 1e-9 * scale {
        return None;
    }
    let mut m0 = m;
    for r in 0..3 {
        m0[r][0] = v[r];
    }
    Some(det(m0) / d)
}

/// Solve `A x = b` for a symmetric positive-definite `A` given as `apply` (with diagonal
/// `diag` for a Jacobi preconditioner), to a relative residual of 1e-10 or 10n iterations.
fn conjugate_gradient(
    n: usize,
    diag: &[f64],
    b: &[f64],
    apply: impl Fn(&[f64], &mut [f64]),
) -> Vec<f64> {
    let mut x = vec![0.0; n];
    let mut r = b.to_vec();
    let norm_b = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm_b == 0.0 {
        return x;
    }
    let mut z: Vec<f64> = r.iter().zip(diag).map(|(r, d)| r / d).collect();
    let mut p = z.clone();
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut ap = vec![0.0; n];
    for _ in 0..10 * n.max(1) {
        apply(&p, &mut ap);
        let pap: f64 = p.iter().zip(&ap).map(|(a, b)| a * b).sum();
        if !(pap > 0.0) {
            break;
        }
        let alpha = rz / pap;
        for i in 0..n {
            x[i] += alpha * p[i];
            r[i] -= alpha * ap[i];
        }
        if r.iter().map(|v| v * v).sum::<f64>().sqrt() <= 1e-10 * norm_b {
            break;
        }
        for i in 0..n {
            z[i] = r[i] / diag[i];
        }
        let rz_new: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
        let beta = rz_new / rz;
        rz = rz_new;
        for i in 0..n {
            p[i] = z[i] + beta * p[i];
        }
    }
    x
}

/// Remove the blue bins' offset from every edge that has a [`BlueExcess`] (`excess[i]` of
/// `edges[i]`): fits ũ to all the excesses of edges with a finite estimate
/// ([`offset_field`]); `dv ← dv − f (ũ(b) − ũ(a))`. Edges without an excess (no blue or no
/// red bin passing), or with ũ undefined at an end, are unchanged.
pub fn correct_edges(
    positions: &[(f64, f64)],
    reference: usize,
    edges: &mut [Edge],
    excess: &[Option<BlueExcess>],
    smoothing_spaxels: f64,
) {
    let data: Vec<(usize, usize, f64)> = edges
        .iter()
        .zip(excess)
        .filter_map(|(e, x)| {
            x.filter(|x| e.dv_kms.is_finite() && x.d_kms.is_finite())
                .map(|x| (e.a, e.b, x.d_kms))
        })
        .collect();
    let u = offset_field(positions, reference, &data, smoothing_spaxels);
    for (e, x) in edges.iter_mut().zip(excess) {
        if let Some(x) = x {
            let du = u[e.b] - u[e.a];
            if du.is_finite() && e.dv_kms.is_finite() {
                e.dv_kms -= x.weight * du;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::global::graph::EdgeKind;
    use crate::xcorr::BinEstimate;

    fn bin(lo: f64, v: f64, pass: bool) -> BinEstimate {
        BinEstimate {
            lo_aa: lo,
            hi_aa: lo + 500.0,
            dv_ab_kms: Some(v + 1.0),
            dv_ba_kms: Some(-(v - 1.0)),
            at_edge_ab: false,
            at_edge_ba: false,
            pass,
            c_min: 0.5,
            sd_kms: 10.0,
        }
    }

    fn estimate(bins: Vec<BinEstimate>) -> PairEstimate {
        PairEstimate {
            dv_kms: 0.0,
            sigma_kms: 1.0,
            n_bins_pass: bins.iter().filter(|b| b.pass).count(),
            fit: true,
            c_min: 0.5,
            dsigma2_kms2: f64::NAN,
            dsigma2_err_kms2: f64::NAN,
            n_bins_width: 0,
            bins,
        }
    }

    #[test]
    fn the_excess_is_blue_minus_red_with_the_blue_share() {
        let e = estimate(vec![
            bin(3700.0, 60.0, true),
            bin(4500.0, 10.0, true),
            bin(5300.0, 14.0, true),
            bin(6100.0, 900.0, false),
        ]);
        let x = blue_excess(&e, BinWeights::Equal, 4100.0).unwrap();
        assert!((x.d_kms - 48.0).abs() < 1e-12, "{x:?}");
        assert!((x.weight - 1.0 / 3.0).abs() < 1e-12);
        // Weighted by information: the red bins' mean and the blue share follow the weights.
        let mut e = e;
        e.bins[2].sd_kms = 20.0; // weight 1/4 of the others'
        let x = blue_excess(&e, BinWeights::Information, 4100.0).unwrap();
        let red = (10.0 + 0.25 * 14.0) / 1.25;
        assert!((x.d_kms - (60.0 - red)).abs() < 1e-12, "{x:?}");
        assert!((x.weight - 1.0 / 2.25).abs() < 1e-12);
        // No blue bin passing, or no red one: nothing to say.
        let e = estimate(vec![bin(3700.0, 60.0, false), bin(4500.0, 10.0, true)]);
        assert_eq!(blue_excess(&e, BinWeights::Equal, 4100.0), None);
        assert_eq!(blue_excess(&e, BinWeights::Equal, 3000.0), None);
    }

    /// A potential on a grid, seen through noiseless edges of a spanning star and a ring of
    /// neighbours, is recovered exactly (up to the gauge) before smoothing, and a smooth one
    /// after smoothing; the corrected edges then carry no offset.
    #[test]
    fn a_smooth_potential_is_recovered_and_removed() {
        let side = 21;
        let positions: Vec<(f64, f64)> = (0..side * side)
            .map(|i| ((i % side) as f64, (i / side) as f64))
            .collect();
        let reference = (side / 2) * side + side / 2;
        // A planar offset (a population gradient), 2 and 1 km/s per spaxel along x and y.
        let u = |i: usize| 2.0 * positions[i].0 + positions[i].1;
        let mut pairs: Vec<(usize, usize)> = (0..side * side)
            .filter(|&i| i != reference)
            .map(|i| (reference, i))
            .collect();
        for i in 0..side * side {
            if i % side + 1 < side {
                pairs.push((i, i + 1));
            }
        }
        let data: Vec<(usize, usize, f64)> =
            pairs.iter().map(|&(a, b)| (a, b, u(b) - u(a))).collect();
        // Without smoothing to speak of: exact.
        let got = offset_field(&positions, reference, &data, 0.05);
        for i in 0..side * side {
            assert!(
                (got[i] - got[reference] - (u(i) - u(reference))).abs() < 1e-3,
                "{i}"
            );
        }
        // Smoothed with σ = 2: the local plane keeps a plane everywhere, the border too.
        let got = offset_field(&positions, reference, &data, 2.0);
        for i in 0..side * side {
            let want = u(i) - u(reference);
            assert!((got[i] - got[reference] - want).abs() < 1e-3, "{i}");
        }
        // A curved field is smoothed: a bump of one spaxel loses most of its height.
        let mut bumped = data.clone();
        let peak = reference + 3;
        for e in bumped.iter_mut() {
            if e.1 == peak {
                e.2 += 50.0;
            }
            if e.0 == peak {
                e.2 -= 50.0;
            }
        }
        let sharp = offset_field(&positions, reference, &bumped, 0.05);
        let smooth = offset_field(&positions, reference, &bumped, 2.0);
        assert!((sharp[peak] - sharp[reference] - u(peak) + u(reference) - 50.0).abs() < 1e-3);
        assert!(smooth[peak] - smooth[reference] - u(peak) + u(reference) < 10.0);
        // The correction: every edge's blue share of the offset leaves it.
        let mut edges: Vec<Edge> = data
            .iter()
            .map(|&(a, b, d)| Edge {
                a,
                b,
                dv_kms: 100.0 + 0.25 * d,
                sigma_kms: 1.0,
                n_bins_pass: 4,
                kind: EdgeKind::SpaxelNeighbour,
            })
            .collect();
        let excess: Vec<Option<BlueExcess>> = data
            .iter()
            .map(|&(_, _, d)| {
                Some(BlueExcess {
                    d_kms: d,
                    weight: 0.25,
                })
            })
            .collect();
        correct_edges(&positions, reference, &mut edges, &excess, 0.05);
        assert!(edges.iter().all(|e| (e.dv_kms - 100.0).abs() < 1e-3));
    }
}
