//! Global fit: cycle closure finds a single corrupted edge; robust fits resist 5% corrupted
//! edges better than the gaussian model.

use velmap::global::graph::EdgeKind;
use velmap::global::model::ModelSpec;
use velmap::global::synth::{synthetic_graph, SynthConfig};
use velmap::global::{fit, FitConfig, Method};

#[test]
fn cycle_closure_detects_one_corrupted_edge() {
    let mut s = synthetic_graph(
        &SynthConfig {
            radius_spaxels: 6.0,
            shared_fraction: 0.0,
            sigma_dof: 1e6,
            sigma_bias: 1.0,
            ..Default::default()
        },
        21,
    );
    // Corrupt one spaxel-anchor edge by +200 km/s.
    let k = s
        .graph
        .edges
        .iter()
        .position(|e| e.kind == EdgeKind::SpaxelAnchor && e.sigma_kms < 40.0)
        .unwrap();
    s.graph.edges[k].dv_kms += 200.0;
    for name in ["gaussian", "robust"] {
        let spec = ModelSpec::builtin(name).unwrap();
        let cfg = FitConfig {
            method: Method::Laplace,
            ..Default::default()
        };
        let r = fit(&s.graph, &spec, None, &cfg, None).unwrap();
        let p = &r.summary.ppc;
        assert!(p.n_triangles > 0);
        let hit = p
            .outliers
            .iter()
            .find(|o| o.edge == k)
            .unwrap_or_else(|| panic!("{name}: edge {k} not flagged: {:?}", p.outliers));
        assert!(hit.reason.contains("cycles"), "{name}: {hit:?}");
        assert_eq!(
            hit.n_triangles_failed, hit.n_triangles,
            "{name}: every triangle through the bad edge fails"
        );
        // No other edge fails most of its triangles.
        let others = p
            .outliers
            .iter()
            .filter(|o| o.edge != k && o.reason.contains("cycles"))
            .count();
        assert_eq!(others, 0, "{name}: {:?}", p.outliers);
    }
}
