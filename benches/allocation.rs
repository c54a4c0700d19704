//! The Fleet-DAgger allocator at fleet scale: N = 10,000 robots, M = 1,000 humans.
//!
//! `cargo bench --bench allocation`. `plan` is the pure decision; `system` is the ECS system
//! that also applies it to the robot, human and intervention entities and sets every robot's
//! mode. Rankings rotate between iterations so assignments keep changing.

#![allow(missing_docs)] // criterion_group! generates undocumented functions

use bevy_app::App;
use bevy_ecs::prelude::*;
use criterion::{Criterion, criterion_group, criterion_main};
use fleet_framework::{
    AllocationPlan, Allocator, Assignment, FleetConfig, FleetPlugin, InterventionKind, PlanInput, Ranking,
    allocate_humans, rng,
};
use rand::seq::SliceRandom;

const N: usize = 10_000;
const M: usize = 1_000;

fn rankings(count: usize, len: usize) -> Vec<Vec<usize>> {
    let mut r = rng::stream(1, "bench");
    (0..count)
        .map(|_| {
            let mut all: Vec<usize> = (0..N).collect();
            all.shuffle(&mut r);
            all.truncate(len);
            all
        })
        .collect()
}

fn bench_plan(c: &mut Criterion) {
    let rankings = rankings(16, 2 * M);
    let assignments: Vec<Assignment> = (0..M)
        .map(|h| Assignment {
            human: h,
            robot: h * 7 % N,
            started_as: if h % 3 == 0 { InterventionKind::HardReset } else { InterventionKind::Teleop },
            elapsed: (h % 9) as u32,
            robot_in_constraint: h % 5 == 0,
            latency: 0,
        })
        .collect();
    let mut allocator = Allocator::default();
    let mut plan = AllocationPlan::default();
    let mut k = 0;
    c.bench_function("allocation/plan/N=10000,M=1000", |b| {
        b.iter(|| {
            k = (k + 1) % rankings.len();
            let input = PlanInput {
                robots: N,
                humans: M,
                min_teleop: 5,
                ranking: &rankings[k],
                assignments: &assignments,
                ..PlanInput::default()
            };
            allocator.plan(&input, &mut plan);
            plan.assign.len()
        })
    });
}

fn bench_system(c: &mut Criterion) {
    let rankings = rankings(16, 2 * M);
    let config = FleetConfig { robots: N, humans: M, min_teleop: 5, hard_reset: 5, steps: 1 };
    let mut app = App::new();
    app.add_plugins(FleetPlugin::new(config, 1));
    let world = app.world_mut();
    let mut schedule = Schedule::default();
    schedule.add_systems(allocate_humans);
    // Intervention durations advance as in a run, so holds expire and humans move.
    let mut age = Schedule::default();
    age.add_systems(|mut q: Query<&mut fleet_framework::Intervention>| {
        for mut iv in &mut q {
            iv.elapsed += 1;
        }
    });
    let mut k = 0;
    c.bench_function("allocation/system/N=10000,M=1000", |b| {
        b.iter(|| {
            k = (k + 1) % rankings.len();
            world.resource_mut::<Ranking>().0.clone_from(&rankings[k]);
            schedule.run(world);
            age.run(world);
        })
    });
}

criterion_group!(benches, bench_plan, bench_system);
criterion_main!(benches);
