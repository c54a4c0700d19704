//! One whole fleet step (all nine sets) on the navigation scene with the fixed agent.
//!
//! `cargo bench --bench fleet_step`; the figure is time per step, so steps/s = 1 / time.

#![allow(missing_docs)] // criterion_group! generates undocumented functions

use std::path::Path;

use criterion::{Criterion, criterion_group, criterion_main};

fn scene(robots: usize, humans: usize, allocation: &str) -> fleet_driver::ResolvedScene {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let overrides = vec![
        format!("fleet.robots={robots}"),
        format!("fleet.humans={humans}"),
        format!("allocation={allocation}"),
        "fleet.steps=1000000".into(),
        // The fixed agent: this measures the loop, not the learner (see the policies benches).
        "agent=Expert((noise: 0.5))".into(),
    ];
    fleet_driver::scene::load(&path, &overrides).expect("valid scene")
}

fn bench_step(c: &mut Criterion) {
    let mut group = c.benchmark_group("fleet_step");
    for (name, allocation) in
        [("constraint", "BehaviorCloning"), ("random_teleop", "Random((threshold: 0.5))")]
    {
        for (robots, humans) in [(100, 10), (1000, 100)] {
            let resolved = scene(robots, humans, allocation);
            for trace in [false, true] {
                let mut app = fleet_driver::build_app(
                    &resolved,
                    fleet_driver::AppOptions { trace, ..Default::default() },
                );
                // Past the first steps, where every robot is near the start.
                for _ in 0..200 {
                    app.update();
                }
                let label = format!("{name}/N={robots},M={humans}{}", if trace { "/trace" } else { "" });
                group.bench_function(label, |b| b.iter(|| app.update()));
            }
        }
    }
    group.finish();
}

criterion_group!(benches, bench_step);
criterion_main!(benches);
