//! The per-robot cost of a fleet step from N = 100 to N = 10,000 robots (M = N / 10), on the
//! navigation scene with the expert agent: the app (`app.update()`) and the bare loop of
//! `bare/mod.rs` at each size, checked to give the same metrics before timing.
//!
//! `cargo bench --bench scaling`; criterion's throughput is robot-steps per second, so the cost
//! per robot-step is its inverse.

#![allow(missing_docs)] // criterion_group! generates undocumented functions

#[allow(dead_code)] // the learner's pair, which only the overhead bench runs
mod bare;

use bare::{BareFleet, WARM_UP, app, check_same_work, scene};
use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};

fn bench_scaling(c: &mut Criterion) {
    let mut group = c.benchmark_group("scaling");
    for robots in [100, 1_000, 10_000] {
        let resolved = scene(robots, robots / 10);
        check_same_work(&resolved, WARM_UP + 100, false);
        group.throughput(Throughput::Elements(robots as u64));
        let mut app = app(&resolved);
        let mut bare = BareFleet::new(&resolved);
        for _ in 0..WARM_UP {
            app.update();
            bare.step();
        }
        group.bench_function(BenchmarkId::new("app", robots), |b| b.iter(|| app.update()));
        group.bench_function(BenchmarkId::new("bare", robots), |b| b.iter(|| bare.step()));
    }
    group.finish();
}

criterion_group!(benches, bench_scaling);
criterion_main!(benches);
