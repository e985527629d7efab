//! Criterion benches of the whole-pipeline stages on the paper-2d mock (seed 1): the anchors
//! map end to end (read + select + smooth + pairs + write, both smoothers), graph building
//! (default edge sets), warm start, Laplace, and NUTS (default model, 4 chains × (1000 tuning
//! + 1000 draws)). Slow (minimum 10 samples each): `cargo bench --bench pipeline`, or one
//! stage with `cargo bench --bench pipeline -- warmstart`.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::sync::Arc;
use velmap::bench::{map_end_to_end, write_mock_cube, TempDir};
use velmap::global::{self, model::Model, model::ModelSpec};
use velmap::progress::NoProgress;
use velmap::smooth::SmoothingKind;

fn pipeline(c: &mut Criterion) {
    let dir = TempDir::new("criterion-pipeline").unwrap();
    let path = write_mock_cube("paper-2d", 1, dir.path()).unwrap();
    let mut g = c.benchmark_group("pipeline");
    g.sample_size(10);
    for kind in [SmoothingKind::Iterative, SmoothingKind::Spline] {
        g.bench_function(format!("map_anchors_{kind:?}").to_lowercase(), |bch| {
            bch.iter(|| black_box(map_end_to_end(&path, kind).unwrap().2))
        });
    }
    let (map, cube, _) = map_end_to_end(&path, SmoothingKind::Iterative).unwrap();
    let sets = global::graph::EdgeSetConfig::default();
    g.bench_function("graph", |bch| {
        bch.iter(|| {
            black_box(
                velmap::technique::graph::build_graph(&cube, &map, &sets, &NoProgress).unwrap(),
            )
        })
    });
    let graph = velmap::technique::graph::build_graph(&cube, &map, &sets, &NoProgress).unwrap();
    let spec = ModelSpec::builtin("robust").unwrap();
    let model = Model::new(&spec, &graph).unwrap();
    let theta0 = model.initial_theta(&global::initial_map(&graph));
    g.bench_function("warmstart", |bch| {
        bch.iter(|| {
            black_box(
                global::warmstart::warm_start(&model, theta0.clone(), &Default::default()).unwrap(),
            )
        })
    });
    let (theta, _) =
        global::warmstart::warm_start(&model, theta0.clone(), &Default::default()).unwrap();
    g.bench_function("laplace", |bch| {
        bch.iter(|| {
            black_box(
                global::laplace::laplace(&model, theta.clone(), &Default::default())
                    .unwrap()
                    .mode,
            )
        })
    });
    let lap = global::laplace::laplace(&model, theta.clone(), &Default::default()).unwrap();
    let (model, factor) = (Arc::new(model), Arc::new(lap.factor.clone()));
    let ncfg = global::nuts::NutsConfig::default();
    g.bench_function("nuts_1000", |bch| {
        bch.iter(|| {
            black_box(global::nuts::sample(&model, &lap.mode, &factor, &ncfg, None).unwrap())
        })
    });
    g.finish();
}

criterion_group!(benches, pipeline);
criterion_main!(benches);
