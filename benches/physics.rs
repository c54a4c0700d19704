//! The physics environments at N = 100: one environment step of every robot (physics alone,
//! the supervisor's actions precomputed), and one whole fleet step (all nine sets, the fixed
//! expert agent, C.U.R. allocation with a teleoperating human pool), side by side.
//!
//! `cargo bench --bench physics`; robot-steps/s = 100 / time, and the share of the fleet step
//! spent in physics = physics time / fleet-step time. Block pushing, whose fleet is split into
//! rapier worlds stepped side by side, is timed on one thread and on two in the same run.

#![allow(missing_docs)] // criterion_group! generates undocumented functions

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};
use fleet_framework::prelude::*;
use fleet_framework::{Moved, rng};
use fleet_plugins::ball_balance::{BallBalance, BallBalanceConfig, BallBalanceSupervisor};
use fleet_plugins::block_push::{BlockPush, BlockPushConfig, BlockPushSupervisor};
use fleet_plugins::cartpole::{Cartpole, CartpoleConfig, CartpoleSupervisor};

const N: usize = 100;

fn scene(file: &str) -> fleet_driver::ResolvedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(file);
    let overrides = [
        "fleet.robots=100",
        "fleet.humans=10",
        "fleet.steps=1000000",
        "agent=Expert((noise: 0.3, uncertainty: 0.0, risk: 0.0))",
        "allocation=Random((threshold: 0.9))",
    ]
    .map(String::from);
    fleet_driver::scene::load(&path, &overrides).expect("valid scene")
}

/// Steps `env` with every robot moving under `supervisor`'s actions for the current state, on
/// rayon's `threads` threads (`None`: the global pool).
fn physics<E: Environment>(
    c: &mut Criterion,
    name: &str,
    threads: Option<usize>,
    mut env: E,
    mut supervisor: impl Supervisor<E>,
) {
    let mut r = rng::stream(1, "bench");
    let n = env.robots();
    let mut actions = Batch::zeros(n, env.spaces().action.dims());
    let moving = vec![true; n];
    let mut moved = vec![Moved::default(); n];
    let pool = threads.map(|t| rayon::ThreadPoolBuilder::new().num_threads(t).build().expect("a pool"));
    let label = threads.map_or(String::new(), |t| format!("/threads={t}"));
    c.bench_function(&format!("physics/{name}/N={n}{label}"), |b| {
        let mut step = || {
            for i in 0..n {
                supervisor.act(&env, i, &mut r, actions.row_mut(i));
            }
            env.step(&actions, &moving, &mut r, &mut moved);
            for (i, m) in moved.iter().enumerate() {
                if m.success || env.constraint(i) {
                    env.reset(i, &mut r);
                }
            }
        };
        match &pool {
            Some(pool) => b.iter(|| pool.install(&mut step)),
            None => b.iter(&mut step),
        }
    });
}

fn fleet_step(c: &mut Criterion, file: &str) {
    let mut app = fleet_driver::build_app(&scene(file), fleet_driver::AppOptions::default());
    for _ in 0..20 {
        app.update();
    }
    c.bench_function(&format!("fleet_step/{}/N={N}", file.trim_end_matches(".ron")), |b| {
        b.iter(|| app.update())
    });
}

fn bench(c: &mut Criterion) {
    let mut r = rng::stream(1, "bench");
    let block = BlockPushConfig::default();
    for threads in [1, 2] {
        physics(
            c,
            "block_push",
            Some(threads),
            BlockPush::new(block.clone(), N, &mut r),
            BlockPushSupervisor::new(block.supervisor.clone()),
        );
    }
    fleet_step(c, "block_push_fleet.ron");
    let ball = BallBalanceConfig::default();
    physics(
        c,
        "ball_balance",
        None,
        BallBalance::new(ball.clone(), N, &mut r),
        BallBalanceSupervisor::new(&ball),
    );
    fleet_step(c, "ball_balance.ron");
    let cart = CartpoleConfig::default();
    physics(c, "cartpole", None, Cartpole::new(cart.clone(), N, &mut r), CartpoleSupervisor::new(&cart));
    fleet_step(c, "cartpole.ron");
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
