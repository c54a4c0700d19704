//! The cost of the ECS framework: one fleet step as the app runs it (`app.update()`, all nine
//! system sets) against a hand-written loop over plain vectors doing the same work with the same
//! parts (`bare/mod.rs`): the navigation environment and its supervisor, the expert agent, C.U.R.
//! ranking, the pure `Allocator::plan`, the same bookkeeping of interventions, metrics and the
//! dataset D.
//!
//! Before timing, both run side by side from the same seed for 3,000 steps and must produce the
//! same metrics at every step and the same dataset, so they do the same work.
//!
//! `cargo bench --bench overhead` (N = 100, M = 10, the two side by side in one group).
//!
//! For instruction counts, `FLEET_PROFILE_STEPS=K` runs K more steps of each side after the
//! warm-up, in `profile_app` and `profile_bare`, so that a profiler can count those alone:
//! `valgrind --tool=callgrind --toggle-collect='*profile_app*' … --bench nomatch` (BENCHMARKS.md).

#![allow(missing_docs)] // criterion_group! generates undocumented functions

mod bare;

use bare::{BareFleet, WARM_UP, app, check_same_work, scene};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench_overhead(c: &mut Criterion) {
    let resolved = scene(100, 10);
    check_same_work(&resolved, 3000, true);
    let mut group = c.benchmark_group("overhead");
    let mut app = app(&resolved);
    let mut bare = BareFleet::new(&resolved);
    for _ in 0..WARM_UP {
        app.update();
        bare.step();
    }
    if let Some(steps) = std::env::var("FLEET_PROFILE_STEPS").ok().and_then(|s| s.parse().ok()) {
        profile_app(&mut app, steps);
        profile_bare(&mut bare, steps);
    }
    group.bench_function("app/N=100,M=10", |b| b.iter(|| app.update()));
    group.bench_function("bare/N=100,M=10", |b| b.iter(|| bare.step()));
    group.finish();
}

/// Steps the app `steps` times, in steady state (schedule built, warm-up done).
#[inline(never)]
fn profile_app(app: &mut bevy_app::App, steps: usize) {
    for _ in 0..steps {
        app.update();
    }
}

/// Steps the bare loop `steps` times, in steady state.
#[inline(never)]
fn profile_bare(bare: &mut BareFleet, steps: usize) {
    for _ in 0..steps {
        bare.step();
    }
}

criterion_group!(benches, bench_overhead);
criterion_main!(benches);
