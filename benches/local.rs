//! Criterion benches of the per-spectrum stages on the paper-2d mock (seed 1): reading the
//! cube, smoothing one spectrum (both smoothers, via `xcorr::prepare`), one pair estimate.
//! `cargo bench --bench local`. The whole-pipeline stages are in `benches/pipeline.rs`;
//! `velmap bench --json` gives the same figures as medians in one JSON report.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use velmap::bench::{default_mask, write_mock_cube, TempDir};
use velmap::smooth::{SmoothConfig, SmoothingKind};
use velmap::xcorr::{estimate_pair, prepare, PairConfig};

fn local(c: &mut Criterion) {
    let dir = TempDir::new("criterion-local").unwrap();
    let path = write_mock_cube("paper-2d", 1, dir.path()).unwrap();
    let cube = velmap::cube::read(&path).unwrap();
    let mask = default_mask(&cube);
    // The centre (reference-like) spaxel and one 8 spaxels out along x.
    let (cx, cy) = (cube.nx / 2, cube.ny / 2);
    let a = cube.spectrum(cube.index(cx, cy));
    let b = cube.spectrum(cube.index(cx + 8, cy));

    let mut g = c.benchmark_group("local");
    g.sample_size(10);
    g.bench_function("read_cube", |bch| {
        bch.iter(|| black_box(velmap::cube::read(&path).unwrap()))
    });
    for kind in [SmoothingKind::Iterative, SmoothingKind::Spline] {
        let sc = SmoothConfig {
            kind,
            ..SmoothConfig::default()
        };
        g.bench_function(format!("smooth_{kind:?}").to_lowercase(), |bch| {
            bch.iter(|| black_box(prepare(black_box(&b), &sc, &mask).unwrap()))
        });
    }
    let sc = SmoothConfig::default();
    let (pa, pb) = (
        prepare(&a, &sc, &mask).unwrap(),
        prepare(&b, &sc, &mask).unwrap(),
    );
    let pc = PairConfig::default();
    g.bench_function("pair", |bch| {
        bch.iter(|| black_box(estimate_pair(&pa, &pb, &pc)))
    });
    g.finish();
}

criterion_group!(benches, local);
criterion_main!(benches);
