//! The anchor network: the anchors' velocities from every link between them, not only the
//! direct reference → anchor estimate (a check the paper does not make).
//!
//! In the paper's anchor technique each anchor's velocity is its one estimate against the
//! reference, and every spaxel of its patch inherits it: one bad link offsets a whole patch.
//! With nine anchors there are 36 links (8 to the reference, 28 between the outer anchors);
//! around every cycle of them the velocity differences must sum to zero, so a link that
//! disagrees with the paths around it is found and outvoted.
//!
//! The velocities solve the weighted least-squares problem
//!
//! ```text
//! min Σ_e ω_e (v_b − v_a − dv_e)² / s_e²,     v_reference = 0,
//! s_e² = σ_e² / n_e + s_floor²,
//! ```
//!
//! with `σ_e / √n_e` the error of the mean of a link's `n_e` passing bins (its two directions
//! share the spectra's noise, so a bin counts once) and `s_floor` ([`NetworkConfig::floor_kms`])
//! for what the bin scatter misses (template mismatch between distant spectra). The weights
//! `ω_e` are Huber's (k = 1.5) on the standardised residuals, iterated, with the residual scale
//! re-estimated each time by the normalised median absolute deviation; a link whose final
//! standardised residual exceeds [`NetworkConfig::outlier_z`] gets ω = 0 and is reported.
//! The solution's covariance is the inverse normal matrix times the Birge ratio χ²/dof when
//! that exceeds 1 (errors never shrink below the links' own). The dense solve of at most
//! eight unknowns uses nalgebra's Cholesky factorisation.

use nalgebra::{DMatrix, DVector};

/// Settings of the anchor network.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct NetworkConfig {
    /// Solve the anchors from all their links (true, default) or take each anchor's direct
    /// estimate against the reference (false: the paper's anchor technique).
    pub enabled: bool,
    /// Systematic floor s_floor added in quadrature to every link's error, km/s. Default 5
    /// (about the bin-to-bin scatter of a high-S/N pair of different populations on the
    /// realistic mocks; the Birge ratio rescales it when the links disagree more).
    pub floor_kms: f64,
    /// Standardised residual beyond which a link is rejected, dimensionless. Default 3.
    pub outlier_z: f64,
}

impl Default for NetworkConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            floor_kms: 5.0,
            outlier_z: 3.0,
        }
    }
}

/// One link: node indices `a`, `b` (0 = the reference) and the estimate of v_b − v_a with its
/// bin scatter and number of passing bins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    pub a: usize,
    pub b: usize,
    pub dv_kms: f64,
    pub sigma_kms: f64,
    pub n_bins: usize,
}

/// The solved network.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkSolution {
    /// Velocity of each node relative to node 0, km/s (0 for node 0; NaN for a node no used
    /// link reaches).
    pub v_kms: Vec<f64>,
    /// Its 1σ error, km/s.
    pub sigma_kms: Vec<f64>,
    /// Indices into the links of those rejected as outliers.
    pub rejected: Vec<usize>,
    /// Standardised residual of every link at the solution (NaN for unusable links).
    pub z: Vec<f64>,
    /// The Birge ratio χ²/dof of the kept links (1 when dof = 0).
    pub birge: f64,
}

fn link_scale(l: &Link, floor: f64) -> f64 {
    let n = l.n_bins.max(1) as f64;
    (l.sigma_kms * l.sigma_kms / n + floor * floor).sqrt()
}

/// Weighted least squares for nodes 1..n with node 0 fixed at 0; `None` if singular.
fn solve_wls(
    n: usize,
    links: &[Link],
    w: &[f64],
    floor: f64,
) -> Option<(DVector<f64>, DMatrix<f64>)> {
    let m = n - 1;
    let mut a = DMatrix::<f64>::zeros(m, m);
    let mut rhs = DVector::<f64>::zeros(m);
    for (l, &wi) in links.iter().zip(w) {
        if wi <= 0.0 {
            continue;
        }
        let s = link_scale(l, floor);
        let q = wi / (s * s);
        // Residual r = v_b − v_a − dv; row has +1 at b, −1 at a (node 0 dropped).
        let idx = |k: usize| (k > 0).then(|| k - 1);
        let (ia, ib) = (idx(l.a), idx(l.b));
        if let Some(i) = ib {
            a[(i, i)] += q;
            rhs[i] += q * l.dv_kms;
        }
        if let Some(j) = ia {
            a[(j, j)] += q;
            rhs[j] -= q * l.dv_kms;
        }
        if let (Some(i), Some(j)) = (ib, ia) {
            a[(i, j)] -= q;
            a[(j, i)] -= q;
        }
    }
    let chol = a.cholesky()?;
    let x = chol.solve(&rhs);
    Some((x, chol.inverse()))
}

/// Nodes reachable from node 0 through links with positive weight.
fn reachable(n: usize, links: &[Link], w: &[f64]) -> Vec<bool> {
    let mut seen = vec![false; n];
    seen[0] = true;
    loop {
        let mut grew = false;
        for (l, &wi) in links.iter().zip(w) {
            if wi > 0.0 && seen[l.a] != seen[l.b] {
                seen[l.a] = true;
                seen[l.b] = true;
                grew = true;
            }
        }
        if !grew {
            return seen;
        }
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let k = v.len();
    if k == 0 {
        f64::NAN
    } else if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    }
}

/// Solve the network of `n` nodes (node 0 the reference) from `links`. Links whose estimate
/// or error is not finite are ignored. Nodes that no usable link connects to node 0 get NaN.
pub fn solve(n: usize, links: &[Link], cfg: &NetworkConfig) -> NetworkSolution {
    let usable: Vec<bool> = links
        .iter()
        .map(|l| {
            l.a < n && l.b < n && l.a != l.b && l.dv_kms.is_finite() && l.sigma_kms.is_finite()
        })
        .collect();
    let mut w: Vec<f64> = usable.iter().map(|&u| if u { 1.0 } else { 0.0 }).collect();
    let nan = NetworkSolution {
        v_kms: (0..n)
            .map(|k| if k == 0 { 0.0 } else { f64::NAN })
            .collect(),
        sigma_kms: (0..n)
            .map(|k| if k == 0 { 0.0 } else { f64::NAN })
            .collect(),
        rejected: Vec::new(),
        z: vec![f64::NAN; links.len()],
        birge: 1.0,
    };
    if n < 2 {
        return nan;
    }
    let floor = cfg.floor_kms;
    // Solve on the connected part only (the normal matrix of a disconnected node is singular).
    let solve_connected = |w: &[f64]| -> Option<(Vec<f64>, Vec<f64>)> {
        let seen = reachable(n, links, w);
        let map: Vec<Option<usize>> = {
            let mut k = 0;
            seen.iter()
                .map(|&s| {
                    s.then(|| {
                        k += 1;
                        k - 1
                    })
                })
                .collect()
        };
        let nn = seen.iter().filter(|&&s| s).count();
        if nn < 2 {
            return Some((nan.v_kms.clone(), nan.sigma_kms.clone()));
        }
        let sub: Vec<Link> = links
            .iter()
            .map(|l| {
                match (
                    map.get(l.a).copied().flatten(),
                    map.get(l.b).copied().flatten(),
                ) {
                    (Some(a), Some(b)) => Link { a, b, ..*l },
                    _ => Link { a: 0, b: 0, ..*l },
                }
            })
            .collect();
        let ws: Vec<f64> = sub
            .iter()
            .zip(w)
            .map(|(l, &wi)| if l.a == l.b { 0.0 } else { wi })
            .collect();
        let (x, cov) = solve_wls(nn, &sub, &ws, floor)?;
        let mut v = vec![f64::NAN; n];
        let mut s = vec![f64::NAN; n];
        for k in 0..n {
            match map[k] {
                Some(0) => {
                    v[k] = 0.0;
                    s[k] = 0.0;
                }
                Some(i) => {
                    v[k] = x[i - 1];
                    s[k] = cov[(i - 1, i - 1)].max(0.0).sqrt();
                }
                None => {}
            }
        }
        Some((v, s))
    };
    let resid = |v: &[f64]| -> Vec<f64> {
        links
            .iter()
            .zip(&usable)
            .map(|(l, &u)| {
                if u && v[l.a].is_finite() && v[l.b].is_finite() {
                    (v[l.b] - v[l.a] - l.dv_kms) / link_scale(l, floor)
                } else {
                    f64::NAN
                }
            })
            .collect()
    };
    let Some((mut v, mut s)) = solve_connected(&w) else {
        return nan;
    };
    // Huber iterations with a MAD scale.
    for _ in 0..20 {
        let z = resid(&v);
        let zs: Vec<f64> = z.iter().copied().filter(|x| x.is_finite()).collect();
        let scale = (1.4826 * median(zs.iter().map(|x| x.abs()).collect())).max(1.0);
        let new_w: Vec<f64> = z
            .iter()
            .zip(&usable)
            .map(|(zi, &u)| {
                if !u || !zi.is_finite() {
                    if u {
                        1.0
                    } else {
                        0.0
                    }
                } else {
                    let t = zi.abs() / scale;
                    if t <= 1.5 {
                        1.0
                    } else {
                        1.5 / t
                    }
                }
            })
            .collect();
        let change = new_w
            .iter()
            .zip(&w)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        w = new_w;
        match solve_connected(&w) {
            Some((v2, s2)) => {
                v = v2;
                s = s2;
            }
            None => break,
        }
        if change < 1e-6 {
            break;
        }
    }
    // Hard rejection of outliers, then a final unweighted solve of the kept links.
    let z = resid(&v);
    let scale = (1.4826
        * median(
            z.iter()
                .filter(|x| x.is_finite())
                .map(|x| x.abs())
                .collect(),
        ))
    .max(1.0);
    let mut rejected = Vec::new();
    let mut keep: Vec<f64> = usable.iter().map(|&u| if u { 1.0 } else { 0.0 }).collect();
    for (i, zi) in z.iter().enumerate() {
        if zi.is_finite() && zi.abs() / scale > cfg.outlier_z {
            keep[i] = 0.0;
            rejected.push(i);
        }
    }
    if let Some((v2, s2)) = solve_connected(&keep) {
        v = v2;
        s = s2;
    }
    let z = resid(&v);
    let kept: Vec<f64> = z
        .iter()
        .zip(&keep)
        .filter(|(zi, &k)| k > 0.0 && zi.is_finite())
        .map(|(zi, _)| zi * zi)
        .collect();
    let n_used = v.iter().filter(|x| x.is_finite()).count();
    let dof = kept.len() as f64 - (n_used as f64 - 1.0);
    let birge = if dof >= 1.0 {
        kept.iter().sum::<f64>() / dof
    } else {
        1.0
    };
    let inflate = birge.max(1.0).sqrt();
    for x in s.iter_mut() {
        *x *= inflate;
    }
    NetworkSolution {
        v_kms: v,
        sigma_kms: s,
        rejected,
        z,
        birge,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_links(truth: &[f64], err: impl Fn(usize, usize) -> f64) -> Vec<Link> {
        let n = truth.len();
        let mut out = Vec::new();
        for a in 0..n {
            for b in a + 1..n {
                out.push(Link {
                    a,
                    b,
                    dv_kms: truth[b] - truth[a] + err(a, b),
                    sigma_kms: 4.0,
                    n_bins: 4,
                });
            }
        }
        out
    }

    /// Consistent links give back the truth exactly.
    #[test]
    fn consistent_links_give_the_truth() {
        let truth = [0.0, 120.0, -80.0, 35.0, -150.0];
        let s = solve(5, &all_links(&truth, |_, _| 0.0), &NetworkConfig::default());
        for k in 0..5 {
            assert!((s.v_kms[k] - truth[k]).abs() < 1e-9, "{k}: {}", s.v_kms[k]);
        }
        assert!(s.rejected.is_empty());
    }

    /// One reference → anchor link off by 80 km/s is rejected and its anchor recovered from
    /// the other paths; the direct estimate would have offset its whole patch by 80 km/s.
    #[test]
    fn one_bad_link_is_outvoted() {
        let truth = [0.0, 120.0, -80.0, 35.0, -150.0, 60.0, -20.0, 90.0, -110.0];
        let noise = |a: usize, b: usize| ((a * 7 + b * 13) % 5) as f64 - 2.0; // ±2 km/s
        let mut links = all_links(&truth, noise);
        let bad = links.iter().position(|l| l.a == 0 && l.b == 3).unwrap();
        links[bad].dv_kms += 80.0;
        let s = solve(9, &links, &NetworkConfig::default());
        assert!(s.rejected.contains(&bad), "rejected {:?}", s.rejected);
        assert!(
            (s.v_kms[3] - truth[3]).abs() < 3.0,
            "anchor 3: {}",
            s.v_kms[3]
        );
    }

    /// A node with no usable link gets NaN; the others are still solved.
    #[test]
    fn unreached_nodes_are_nan() {
        let links = vec![Link {
            a: 0,
            b: 1,
            dv_kms: 50.0,
            sigma_kms: 3.0,
            n_bins: 3,
        }];
        let s = solve(3, &links, &NetworkConfig::default());
        assert!((s.v_kms[1] - 50.0).abs() < 1e-9);
        assert!(s.v_kms[2].is_nan());
    }
}
