//! C.U.R. ranking cost: the priority function alone, on random metrics of N robots.
//!
//! `cargo bench --bench ranking`.

#![allow(missing_docs)] // criterion_group! generates undocumented functions

use criterion::{Criterion, criterion_group, criterion_main};
use fleet_framework::prelude::*;
use fleet_framework::rng;
use fleet_plugins::priority::{CurConfig, CurPriority};
use rand::Rng;

fn bench_cur(c: &mut Criterion) {
    let mut group = c.benchmark_group("cur_ranking");
    for n in [100usize, 10_000] {
        let mut r = rng::stream(1, "bench");
        let metrics: Vec<RobotMetrics> = (0..n)
            .map(|_| RobotMetrics {
                constraint: r.random_bool(0.05),
                uncertainty: r.random_range(0.0..0.01),
                risk: r.random_range(0.0..1.0),
                goal_risk: 0.0,
            })
            .collect();
        let human_of = vec![None; n];
        let held = vec![false; n];
        let context = PriorityContext {
            t: 1000,
            metrics: &metrics,
            human_of: &human_of,
            held: &held,
            humans: n / 10,
            reachable: &[],
        };
        let config =
            CurConfig { uncertainty_threshold: 0.002.try_into().expect("valid"), ..CurConfig::default() };
        let mut cur = CurPriority::new(config).expect("valid");
        let mut ranking = Vec::new();
        let mut rng = rng::stream(2, "bench");
        group.bench_function(format!("N={n}"), |b| {
            b.iter(|| {
                cur.rank(&context, &mut rng, &mut ranking);
                ranking.len()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_cur);
criterion_main!(benches);
