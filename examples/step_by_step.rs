//! Builds the fleet app of a scene and steps it by hand, reading the allocation after each step.
//!
//! Run with `cargo run --release --example step_by_step`. It shows the pieces `fleet run` is made
//! of: a scene loaded with overrides, the app that composes its plugins, and one `app.update()`
//! per fleet timestep.

use std::path::Path;

use fleet_framework::{FleetMetrics, RobotStates};

fn main() -> anyhow::Result<()> {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    // A small fleet whose humans teleoperate robots drawn at random, so every mode shows up.
    let overrides = [
        "fleet.robots=8",
        "fleet.humans=2",
        "agent=Expert((noise: 1.5))",
        "allocation=Random((threshold: 0.8))",
    ]
    .map(String::from);
    let resolved = fleet_driver::scene::load(&scene, &overrides)?;
    let mut app = fleet_driver::build_app(&resolved, fleet_driver::AppOptions::default());

    for t in 0..30 {
        app.update();
        let robots = app.world().resource::<RobotStates>();
        let cells: Vec<String> = robots
            .mode
            .iter()
            .zip(&robots.human)
            .map(|(mode, human)| match human {
                Some(h) => format!("{}:{h}", mode.as_str()),
                None => mode.as_str().to_owned(),
            })
            .collect();
        println!("t={t:>2}  {}", cells.join("  "));
    }
    let m = app.world().resource::<FleetMetrics>();
    println!(
        "after 30 steps: {} successes, {} violations, {} hard resets, {} human actions",
        m.successes, m.violations, m.hard_resets, m.human_actions
    );
    Ok(())
}
