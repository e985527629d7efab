//! The local stage for the global fit: the pair estimates of every edge of the graph.
//!
//! The edge sets ([`crate::global::graph::EdgeSetConfig`]) are listed on the nodes and
//! anchors of a local map; an edge the map has already estimated (reference → spaxel,
//! reference → anchor, anchor → spaxel) is reused, every other one is estimated here with
//! the map's own smoother, estimator and line mask. Each spectrum is prepared once and
//! shared by all its edges.

use super::map::{LocalMap, PairKind};
use crate::cube::Cube;
use crate::global::graph::{edge_pairs, Edge, EdgeKind, EdgeSetConfig, Graph, Node};
use crate::progress::Progress;
use crate::xcorr::{estimate_pair, prepare, PairEstimate, Prepared};
use crate::Result;
use rayon::prelude::*;
use std::collections::HashMap;

/// The edge of a local-map pair: its kind in the graph.
fn graph_kind(k: PairKind) -> Option<EdgeKind> {
    match k {
        PairKind::RefSpaxel => Some(EdgeKind::SpaxelCentre),
        PairKind::RefAnchor => Some(EdgeKind::AnchorCentre),
        PairKind::AnchorSpaxel => Some(EdgeKind::SpaxelAnchor),
        PairKind::AnchorCandidate => None,
        PairKind::AnchorAnchor => Some(EdgeKind::AnchorAnchor),
    }
}

fn edge_of(a: usize, b: usize, kind: EdgeKind, e: &PairEstimate) -> Edge {
    Edge {
        a,
        b,
        dv_kms: if e.fit { e.dv_kms } else { f64::NAN },
        sigma_kms: if e.fit { e.sigma_kms } else { f64::NAN },
        n_bins_pass: e.n_bins_pass as u32,
        kind,
    }
}

/// The nodes of the graph of `map`: its selected spaxels, in the map's order.
pub fn graph_nodes(map: &LocalMap) -> Vec<Node> {
    map.spaxels
        .iter()
        .map(|s| Node {
            x: s.x as f64,
            y: s.y as f64,
            snr: s.snr,
            patch: Some(s.patch),
        })
        .collect()
}

/// Estimate every edge of the sets `sets` on the nodes and anchors of `map` (computed
/// from `cube`), reusing the map's own estimates.
pub fn build_graph(
    cube: &Cube,
    map: &LocalMap,
    sets: &EdgeSetConfig,
    progress: &dyn Progress,
) -> Result<Graph> {
    let nodes = graph_nodes(map);
    let positions: Vec<(f64, f64)> = nodes.iter().map(|n| (n.x, n.y)).collect();
    let anchors: Vec<usize> = map.anchors.iter().map(|a| a.node).collect();
    let patch: Vec<usize> = map.spaxels.iter().map(|s| s.patch).collect();
    let wanted = edge_pairs(&positions, &anchors, map.reference, &patch, sets);

    let mut known: HashMap<(usize, usize), &PairEstimate> = HashMap::new();
    for p in &map.pairs {
        if graph_kind(p.kind).is_some() {
            known.insert((p.a, p.b), &p.estimate);
        }
    }
    let missing: Vec<usize> = (0..wanted.len())
        .filter(|&i| {
            let (a, b, _) = wanted[i];
            !known.contains_key(&(a, b)) && !known.contains_key(&(b, a))
        })
        .collect();
    // Prepare each spectrum a missing edge needs, once.
    let mut need = vec![false; nodes.len()];
    for &i in &missing {
        need[wanted[i].0] = true;
        need[wanted[i].1] = true;
    }
    let need: Vec<usize> = (0..nodes.len()).filter(|&n| need[n]).collect();
    progress.stage("smooth", need.len() as u64);
    let prepared: Vec<(usize, Option<Prepared>)> = need
        .par_iter()
        .map(|&n| {
            if progress.cancelled() {
                return (n, None);
            }
            let p = prepare(
                &cube.spectrum(map.spaxels[n].index),
                &map.config.smooth,
                &map.mask,
            )
            .ok();
            progress.inc(1);
            (n, p)
        })
        .collect();
    progress.finish_stage();
    progress.check()?;
    let prepared: HashMap<usize, Prepared> = prepared
        .into_iter()
        .filter_map(|(n, p)| p.map(|p| (n, p)))
        .collect();

    progress.stage("edges", missing.len() as u64);
    let new: Vec<(usize, Edge)> = missing
        .par_iter()
        .map(|&i| {
            let (a, b, kind) = wanted[i];
            let est = match (prepared.get(&a), prepared.get(&b)) {
                _ if progress.cancelled() => crate::xcorr::combine(Vec::new(), &map.config.pair),
                (Some(pa), Some(pb)) => estimate_pair(pa, pb, &map.config.pair),
                _ => crate::xcorr::combine(Vec::new(), &map.config.pair),
            };
            progress.inc(1);
            (i, edge_of(a, b, kind, &est))
        })
        .collect();
    progress.finish_stage();
    progress.check()?;
    let new: HashMap<usize, Edge> = new.into_iter().collect();

    let edges = wanted
        .iter()
        .enumerate()
        .map(|(i, &(a, b, kind))| {
            if let Some(e) = new.get(&i) {
                return *e;
            }
            if let Some(e) = known.get(&(a, b)) {
                return edge_of(a, b, kind, e);
            }
            // Known in the other orientation: v_a − v_b estimated, so flip it.
            let e = known[&(b, a)];
            edge_of(b, a, kind, e)
        })
        .collect();
    Ok(Graph {
        nodes,
        edges,
        reference: map.reference,
    })
}
