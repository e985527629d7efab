//! The pieces of `velmap validate --global` that can be checked without a mock: the local
//! anchor map rebuilt from a graph's edges, and the corrupted-edge experiment's corruption.

use velmap::global::graph::{Edge, EdgeKind, Graph, Node};
use velmap::technique::MapConfig;
use velmap::validate::global::{corrupt_edges, graph_cache_name, local_map_from_graph};

fn edge(a: usize, b: usize, dv: f64, kind: EdgeKind) -> Edge {
    Edge {
        a,
        b,
        dv_kms: dv,
        sigma_kms: 5.0,
        n_bins_pass: 3,
        kind,
    }
}

/// Reference 0 (centre patch 0, with spaxel 1); anchor 2 (patch 1, with spaxels 3 and 4);
/// anchor 5 (patch 2, its estimate against the reference failed, with spaxel 6).
fn graph() -> Graph {
    let patch = [0, 0, 1, 1, 1, 2, 2];
    let nodes = patch
        .iter()
        .enumerate()
        .map(|(i, &p)| Node {
            x: i as f64,
            y: 0.0,
            snr: 10.0,
            patch: Some(p),
        })
        .collect();
    let mut failed = edge(0, 5, f64::NAN, EdgeKind::AnchorCentre);
    failed.sigma_kms = f64::NAN;
    let edges = vec![
        edge(0, 1, 10.0, EdgeKind::SpaxelCentre),
        edge(0, 2, 100.0, EdgeKind::AnchorCentre),
        edge(2, 3, 5.0, EdgeKind::SpaxelAnchor),
        edge(2, 4, -7.0, EdgeKind::SpaxelAnchor),
        failed,
        edge(5, 6, 3.0, EdgeKind::SpaxelAnchor),
        // Edges the local map does not use must not change it.
        edge(0, 3, 999.0, EdgeKind::SpaxelCentre),
        edge(3, 4, 999.0, EdgeKind::SpaxelNeighbour),
        edge(2, 5, 999.0, EdgeKind::AnchorAnchor),
    ];
    Graph {
        nodes,
        edges,
        reference: 0,
    }
}

#[test]
fn local_map_is_the_vector_addition_along_the_anchor_chain() {
    let v = local_map_from_graph(&graph());
    assert_eq!(v[0], 0.0);
    assert_eq!(v[1], 10.0);
    assert_eq!(v[2], 100.0);
    assert_eq!(v[3], 105.0);
    assert_eq!(v[4], 93.0);
    assert!(
        v[5].is_nan(),
        "anchor whose own estimate failed has no velocity"
    );
    assert!(
        v[6].is_nan(),
        "a spaxel of a failed anchor's patch has no velocity"
    );
}

#[test]
fn corruption_offsets_only_usable_edges_and_is_seeded() {
    let g = graph();
    let (c, bad) = corrupt_edges(&g, 0.5, 200.0, 3);
    let (c2, bad2) = corrupt_edges(&g, 0.5, 200.0, 3);
    assert_eq!(bad, bad2, "same seed, same edges");
    assert_eq!(c.edges.len(), g.edges.len());
    for (k, (e, o)) in c.edges.iter().zip(&g.edges).enumerate() {
        if bad[k] {
            assert!(o.usable(g.nodes.len()), "only usable edges are corrupted");
            assert_eq!(e.dv_kms, o.dv_kms + 200.0);
        } else if o.dv_kms.is_finite() {
            assert_eq!(e.dv_kms, o.dv_kms);
        }
        assert_eq!(e.dv_kms.to_bits(), c2.edges[k].dv_kms.to_bits());
    }
    let (_, none) = corrupt_edges(&g, 0.0, 200.0, 3);
    assert!(none.iter().all(|b| !b));
    let (_, all) = corrupt_edges(&g, 0.999_999, 200.0, 3);
    assert_eq!(
        all.iter().filter(|&&b| b).count(),
        g.edges.iter().filter(|e| e.usable(g.nodes.len())).count()
    );
}

#[test]
fn cached_graphs_are_keyed_on_the_estimator_settings() {
    let a = MapConfig::default();
    let mut b = a.clone();
    b.pair.consistency_kms = 100.0;
    let mut c = a.clone();
    c.smooth.delta_pix = 2.0;
    let name = |m: &MapConfig| graph_cache_name("paper-2d", 7.0, 1, m);
    assert_eq!(name(&a), name(&a.clone()), "same settings, same file");
    assert_ne!(name(&a), name(&b), "another criterion, another file");
    assert_ne!(name(&a), name(&c), "another smoothing length, another file");
    assert_ne!(name(&a), graph_cache_name("paper-2d", 7.0, 2, &a));
    assert!(name(&a).starts_with("paper-2d_snr7_seed1_") && name(&a).ends_with(".csv"));
}
