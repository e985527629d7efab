//! The intrinsic-CAR spatial prior of the `smooth` model.
//!
//! p(v | λ) ∝ λ^{(m−k)/2} exp(−λ/2 Σ_{i~j} (v_i − v_j)²) over the pairs i~j of spatial
//! neighbours (centre distance ≤ `radius_spaxels`), m nodes, k connected components of the
//! neighbour graph (the rank deficiency of the intrinsic CAR). σ_car = λ^{−1/2} is the
//! typical velocity difference between neighbouring spaxels, km/s, learnt with a
//! half-normal prior; the sampler uses u = ln λ.

use std::collections::HashMap;

/// Pairs of nodes whose centres are at most `radius` apart (spaxels), each once, and the
/// number of connected components of that neighbour graph.
pub fn neighbour_pairs(pos: &[(f64, f64)], radius: f64) -> (Vec<(usize, usize)>, usize) {
    let cell = radius.max(1e-9);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, &(x, y)) in pos.iter().enumerate() {
        if x.is_finite() && y.is_finite() {
            grid.entry(((x / cell).floor() as i64, (y / cell).floor() as i64))
                .or_default()
                .push(i);
        }
    }
    let mut pairs = Vec::new();
    for (i, &(x, y)) in pos.iter().enumerate() {
        if !(x.is_finite() && y.is_finite()) {
            continue;
        }
        let (cx, cy) = ((x / cell).floor() as i64, (y / cell).floor() as i64);
        for gx in cx - 1..=cx + 1 {
            for gy in cy - 1..=cy + 1 {
                if let Some(v) = grid.get(&(gx, gy)) {
                    for &j in v {
                        if j > i
                            && (pos[j].0 - x).powi(2) + (pos[j].1 - y).powi(2)
                                <= radius * radius + 1e-9
                        {
                            pairs.push((i, j));
                        }
                    }
                }
            }
        }
    }
    pairs.sort_unstable();
    // Components by union-find.
    let mut parent: Vec<usize> = (0..pos.len()).collect();
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    for &(i, j) in &pairs {
        let (a, b) = (find(&mut parent, i), find(&mut parent, j));
        if a != b {
            parent[a.max(b)] = a.min(b);
        }
    }
    let k = (0..pos.len())
        .filter(|&i| find(&mut parent, i) == i)
        .count();
    (pairs, k)
}

/// CAR log density (up to a constant) given u = ln λ: returns ℓ, adds ∂ℓ/∂v to `gv` and
/// returns ∂ℓ/∂u as the second value. `rank` = m − k.
pub fn car_logp(
    v: &[f64],
    pairs: &[(usize, usize)],
    u: f64,
    rank: f64,
    gv: &mut [f64],
) -> (f64, f64) {
    let lam = u.exp();
    let mut ss = 0.0;
    for &(i, j) in pairs {
        let d = v[i] - v[j];
        ss += d * d;
        gv[i] -= lam * d;
        gv[j] += lam * d;
    }
    (0.5 * rank * u - 0.5 * lam * ss, 0.5 * rank - 0.5 * lam * ss)
}
