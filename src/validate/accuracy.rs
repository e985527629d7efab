//! Accuracy against a mock's truth: rms and bias of a local map or a posterior, and the
//! coverage of credible intervals. Used by `velmap demo` and the validation commands.

use crate::global::graph::Graph;
use crate::global::FitResult;
use crate::technique::LocalMap;

/// Errors of a set of velocities against the truth (km/s), excluding the reference.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Accuracy {
    /// Spaxels compared (fit, with a finite truth).
    pub n: usize,
    /// Root mean square of v − v_true, km/s.
    pub rms_kms: f64,
    /// Mean of v − v_true, km/s.
    pub bias_kms: f64,
    /// Median |v − v_true|, km/s.
    pub median_abs_kms: f64,
    /// Fraction of spaxels whose 68% (95%) interval covers the truth (posterior only).
    pub cover68: Option<f64>,
    pub cover95: Option<f64>,
}

pub(crate) fn summarise(errors: &[f64], cover: Option<(f64, f64)>) -> Accuracy {
    let n = errors.len();
    let nf = n.max(1) as f64;
    let mut abs: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
    abs.sort_by(f64::total_cmp);
    Accuracy {
        n,
        rms_kms: (errors.iter().map(|e| e * e).sum::<f64>() / nf).sqrt(),
        bias_kms: errors.iter().sum::<f64>() / nf,
        median_abs_kms: if n == 0 { f64::NAN } else { abs[n / 2] },
        cover68: cover.map(|c| c.0),
        cover95: cover.map(|c| c.1),
    }
}

/// Accuracy of a local map; `truth_kms` is indexed by flat spaxel index.
pub fn local_accuracy(map: &LocalMap, truth_kms: &[f64]) -> Accuracy {
    let e: Vec<f64> = map
        .spaxels
        .iter()
        .enumerate()
        .filter(|(i, s)| *i != map.reference && s.fit && truth_kms[s.index].is_finite())
        .map(|(_, s)| s.v_kms - truth_kms[s.index])
        .collect();
    summarise(&e, None)
}

/// Accuracy and interval coverage of a posterior on `graph` (nodes on an `nx`-wide grid).
pub fn posterior_accuracy(
    graph: &Graph,
    fit: &FitResult,
    truth_kms: &[f64],
    nx: usize,
) -> Accuracy {
    let ns = &fit.nodes;
    let (mut e, mut c68, mut c95) = (Vec::new(), 0usize, 0usize);
    for (k, n) in graph.nodes.iter().enumerate() {
        let t = truth_kms[n.y as usize * nx + n.x as usize];
        if k == graph.reference || !ns.fitted[k] || !t.is_finite() || !ns.mean[k].is_finite() {
            continue;
        }
        e.push(ns.mean[k] - t);
        c68 += (ns.q160[k] <= t && t <= ns.q840[k]) as usize;
        c95 += (ns.q025[k] <= t && t <= ns.q975[k]) as usize;
    }
    let nf = e.len().max(1) as f64;
    summarise(&e, Some((c68 as f64 / nf, c95 as f64 / nf)))
}
