//! Posterior predictive checks: standardised edge residuals and cycle-closure residuals
//! around the graph's triangles, with outlier edges flagged.
//!
//! - Edge residual: z_e = (dv_e − (ŵ_b − ŵ_a)) / σ̂_e at a posterior point (the posterior
//!   mean of θ after NUTS, the mode for Laplace), σ̂_e² = (ŝ σ_local)² + τ̂².
//! - Cycle closure of a triangle (i, j, k): c = dv_ij + dv_jk + dv_ki (an edge used against
//!   its direction counts with a minus sign), which is zero for true velocities whatever
//!   the fit; standardised by sqrt(σ̂_ij² + σ̂_jk² + σ̂_ki²). It needs no fit at all, so a
//!   bad edge is found even where it pulled the map.
//!
//! An edge is flagged when |z_e| > `outlier_z`, or when it lies on at least two triangles
//! and more than half of them fail (|c_z| > `outlier_z`).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::graph::Graph;
use super::model::Model;

/// One flagged edge.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FlaggedEdge {
    /// Index into [`Graph::edges`].
    pub edge: usize,
    /// First node.
    pub a: usize,
    /// Second node.
    pub b: usize,
    /// Edge kind name.
    pub kind: String,
    /// Local estimate, km/s.
    pub dv_kms: f64,
    /// Fitted w_b − w_a, km/s.
    pub fitted_kms: f64,
    /// Standardised residual.
    pub z: f64,
    /// Triangles through this edge.
    pub n_triangles: usize,
    /// Of which fail closure.
    pub n_triangles_failed: usize,
    /// Why it is flagged: "residual", "cycles" or "residual+cycles".
    pub reason: String,
}

/// The posterior predictive summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PpcSummary {
    /// Edges checked.
    pub n_edges: usize,
    /// Root mean square of z_e (≈1 for a calibrated Gaussian model).
    pub residual_rms: f64,
    /// Median |z_e| (0.674 for a standard normal).
    pub residual_median_abs: f64,
    /// Fraction with |z_e| > 2 (0.046 for a standard normal).
    pub frac_abs_gt2: f64,
    /// Fraction with |z_e| > 3 (0.0027 for a standard normal).
    pub frac_abs_gt3: f64,
    /// Triangles checked.
    pub n_triangles: usize,
    /// Whether triangle enumeration stopped at its cap.
    pub triangles_truncated: bool,
    /// RMS of standardised closures.
    pub closure_rms: f64,
    /// Fraction of triangles with |c_z| > outlier_z.
    pub closure_frac_failed: f64,
    /// Threshold used.
    pub outlier_z: f64,
    /// Flagged edges, worst first.
    pub outliers: Vec<FlaggedEdge>,
    /// Flagged edges by kind.
    pub outliers_by_kind: BTreeMap<String, usize>,
    /// Every model edge: (index into [`Graph::edges`], standardised residual z, the model's
    /// σ̂_e in km/s at the posterior point).
    #[serde(skip)]
    pub residuals: Vec<(usize, f64, f64)>,
}

/// Maximum number of triangles enumerated (all-pairs graphs have tens of millions).
pub const MAX_TRIANGLES: usize = 500_000;

/// Runs the checks at the posterior point `theta`.
pub fn ppc(model: &Model, graph: &Graph, theta: &[f64]) -> PpcSummary {
    let m = model.active.len();
    let (s, _) = model.scale_floor(theta);
    let mut w = vec![0.0; m];
    for k in 0..m {
        w[k] = model.layout.vel[k].map_or(0.0, |i| theta[i]);
        if let Some(z0) = model.layout.zeta {
            w[k] += model.omega(k, s).0 * theta[z0 + k];
        }
    }
    let ne = model.edges.len();
    let sig: Vec<f64> = model
        .edges
        .iter()
        .enumerate()
        .map(|(k, _)| model.edge_sigma(theta, k))
        .collect();
    let z: Vec<f64> = model
        .edges
        .iter()
        .zip(&sig)
        .map(|(e, s)| (e.d - (w[e.b] - w[e.a])) / s)
        .collect();
    let thr = model.spec.ppc.outlier_z;
    // Triangles: adjacency (neighbour, model edge) sorted by neighbour; first edge of a pair.
    let mut adj: Vec<Vec<(usize, usize)>> = vec![Vec::new(); m];
    for (k, e) in model.edges.iter().enumerate() {
        adj[e.a].push((e.b, k));
        adj[e.b].push((e.a, k));
    }
    for a in adj.iter_mut() {
        a.sort_unstable();
        a.dedup_by_key(|x| x.0);
    }
    let signed = |k: usize, from: usize| -> f64 {
        let e = &model.edges[k];
        if e.a == from {
            e.d
        } else {
            -e.d
        }
    };
    let mut tri_n = vec![0usize; ne];
    let mut tri_fail = vec![0usize; ne];
    let (mut n_tri, mut c2, mut n_fail) = (0usize, 0.0, 0usize);
    let mut truncated = false;
    'outer: for u in 0..m {
        for &(v, euv) in adj[u].iter().filter(|x| x.0 > u) {
            // Common neighbours w > v of u and v.
            let (mut i, mut j) = (0, 0);
            let (au, av) = (&adj[u], &adj[v]);
            while i < au.len() && j < av.len() {
                let (x, y) = (au[i].0, av[j].0);
                if x < y {
                    i += 1;
                } else if y < x {
                    j += 1;
                } else {
                    if x > v {
                        let (euw, evw) = (au[i].1, av[j].1);
                        let c = signed(euv, u) + signed(evw, v) + signed(euw, x);
                        let cz =
                            c / (sig[euv].powi(2) + sig[evw].powi(2) + sig[euw].powi(2)).sqrt();
                        n_tri += 1;
                        c2 += cz * cz;
                        let fail = cz.abs() > thr;
                        for k in [euv, evw, euw] {
                            tri_n[k] += 1;
                            if fail {
                                tri_fail[k] += 1;
                            }
                        }
                        if fail {
                            n_fail += 1;
                        }
                        if n_tri >= MAX_TRIANGLES {
                            truncated = true;
                            break 'outer;
                        }
                    }
                    i += 1;
                    j += 1;
                }
            }
        }
    }
    let mut outliers = Vec::new();
    let mut by_kind = BTreeMap::new();
    for (k, e) in model.edges.iter().enumerate() {
        let by_res = z[k].abs() > thr;
        let by_cyc = tri_n[k] >= 2 && 2 * tri_fail[k] > tri_n[k];
        if by_res || by_cyc {
            let ge = &graph.edges[e.graph_edge];
            let kind = ge.kind.name().to_string();
            *by_kind.entry(kind.clone()).or_insert(0) += 1;
            outliers.push(FlaggedEdge {
                edge: e.graph_edge,
                a: ge.a,
                b: ge.b,
                kind,
                dv_kms: e.d,
                fitted_kms: w[e.b] - w[e.a],
                z: z[k],
                n_triangles: tri_n[k],
                n_triangles_failed: tri_fail[k],
                reason: match (by_res, by_cyc) {
                    (true, true) => "residual+cycles",
                    (true, false) => "residual",
                    _ => "cycles",
                }
                .to_string(),
            });
        }
    }
    outliers.sort_by(|p, q| q.z.abs().total_cmp(&p.z.abs()).then(p.edge.cmp(&q.edge)));
    let mut absz: Vec<f64> = z.iter().map(|x| x.abs()).collect();
    absz.sort_by(f64::total_cmp);
    let nf = ne.max(1) as f64;
    PpcSummary {
        n_edges: ne,
        residual_rms: (z.iter().map(|x| x * x).sum::<f64>() / nf).sqrt(),
        residual_median_abs: super::diagnostics::quantile_sorted(&absz, 0.5),
        frac_abs_gt2: absz.iter().filter(|&&x| x > 2.0).count() as f64 / nf,
        frac_abs_gt3: absz.iter().filter(|&&x| x > 3.0).count() as f64 / nf,
        n_triangles: n_tri,
        triangles_truncated: truncated,
        closure_rms: if n_tri > 0 {
            (c2 / n_tri as f64).sqrt()
        } else {
            f64::NAN
        },
        closure_frac_failed: if n_tri > 0 {
            n_fail as f64 / n_tri as f64
        } else {
            f64::NAN
        },
        outlier_z: thr,
        outliers,
        outliers_by_kind: by_kind,
        residuals: model
            .edges
            .iter()
            .zip(z.iter().zip(&sig))
            .map(|(e, (&zz, &se))| (e.graph_edge, zz, se))
            .collect(),
    }
}
