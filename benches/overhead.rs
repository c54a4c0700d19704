//! The cost of the ECS framework: one fleet step as the app runs it (`app.update()`, all nine
//! system sets) against a hand-written loop over plain vectors doing the same work with the same
//! parts (`bare/mod.rs`): the navigation environment and its supervisor, the expert agent, C.U.R.
//! ranking, the pure `Allocator::plan`, the same bookkeeping of interventions, metrics and the
//! dataset D.
//!
//! Before timing, both run side by side from the same seed for 3,000 steps and must produce the
//! same metrics at every step and the same dataset, so they do the same work.
//!
//! `cargo bench --bench overhead` (N = 100, M = 10, the two side by side in one group). A second
//! group, `overhead-learned`, runs the pair with the scene's learner (pretrained the same way for
//! both), inference only and with online training.
//!
//! For instruction counts, `FLEET_PROFILE_STEPS=K` runs K more steps of each side after the
//! warm-up, in `profile_app` and `profile_bare`, so that a profiler can count those alone:
//! `valgrind --tool=callgrind --toggle-collect='*profile_app*' … --bench nomatch` (BENCHMARKS.md);
//! `FLEET_PROFILE_ROBOTS=N` sets the fleet's size for that (M = N / 10).

#![allow(missing_docs)] // criterion_group! generates undocumented functions

mod bare;

use bare::{BareFleet, WARM_UP, app, check_same_work, learned_scene, scene, step_side_by_side};
use criterion::{Criterion, criterion_group, criterion_main};

fn bench_overhead(c: &mut Criterion) {
    let robots = env_count("FLEET_PROFILE_ROBOTS").unwrap_or(100);
    let resolved = scene(robots, robots / 10);
    check_same_work(&resolved, if robots == 100 { 3000 } else { WARM_UP + 100 }, robots == 100);
    let mut group = c.benchmark_group("overhead");
    let mut app = app(&resolved);
    let mut bare = BareFleet::new(&resolved);
    for _ in 0..WARM_UP {
        app.update();
        bare.step();
    }
    if let Some(steps) = env_count("FLEET_PROFILE_STEPS") {
        profile_app(&mut app, steps);
        profile_bare(&mut bare, steps);
    }
    let size = format!("N={robots},M={}", robots / 10);
    group.bench_function(format!("app/{size}"), |b| b.iter(|| app.update()));
    group.bench_function(format!("bare/{size}"), |b| b.iter(|| bare.step()));
    group.finish();
}

/// A count from the environment variable `name`, if it is set to one.
fn env_count(name: &str) -> Option<usize> {
    std::env::var(name).ok()?.parse().ok()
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

/// The same pair with the scene's learner (N = 100, M = 10): inference only, and with its online
/// training. Checked equal over the first 600 steps (humans start helping after C.U.R.'s warmup
/// of 500), then timed from there.
fn bench_learned(c: &mut Criterion) {
    if env_count("FLEET_PROFILE_STEPS").is_some() {
        return; // counting the expert pair's instructions: no learner to pretrain under valgrind
    }
    let mut group = c.benchmark_group("overhead-learned");
    group.sample_size(20);
    for (name, training) in [("inference", false), ("training", true)] {
        let resolved = learned_scene(training);
        let mut app = app(&resolved);
        let mut bare = BareFleet::new(&resolved);
        step_side_by_side(&mut app, &mut bare, 600, false);
        group.bench_function(format!("app/{name}"), |b| b.iter(|| app.update()));
        group.bench_function(format!("bare/{name}"), |b| b.iter(|| bare.step()));
    }
    group.finish();
}

criterion_group!(benches, bench_overhead, bench_learned);
criterion_main!(benches);
