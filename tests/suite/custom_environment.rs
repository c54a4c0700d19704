//! A user's own environment and agent, registered by name beside the built-in ones and chosen by a
//! scene: the example runs, its typed config keeps its enums and its errors their positions, and
//! the built-in parts go through the same registration.

#[path = "../../examples/custom_environment.rs"]
#[allow(dead_code)] // the example's `main`: the tests use its plugins and registry
mod example;

use crate::common;

use std::path::Path;

use example::{Drift, Proportional, Wind};

/// The example's scene.
fn scene_path() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/custom_environment.ron")
}

fn write_scene(dir: &Path, environment: &str) -> std::path::PathBuf {
    let path = dir.join("drift.ron");
    let text = format!(
        "Scene(\n    seed: 3,\n    fleet: (robots: 10, humans: 2, min_teleop: 5, hard_reset: 5, steps: 50),\n    \
         environment: {environment},\n    agent: Custom(name: \"Proportional\", config: (gain: 0.05)),\n    \
         allocation: Cur((order: \"CR\")),\n)\n"
    );
    std::fs::write(&path, text).expect("write scene");
    path
}

#[test]
fn the_example_environment_and_agent_run_from_a_scene_and_repeat_byte_for_byte() {
    let dir = tempfile::tempdir().expect("temp dir");
    // One human for the forty robots: too few to catch every robot the wind takes to the edge.
    let overrides = ["fleet.steps=300".to_string(), "fleet.humans=1".to_string()];
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let summary = common::run_with(&example::registry(), &scene_path(), &overrides, &a);
    common::run_with(&example::registry(), &scene_path(), &overrides, &b);
    let read = |d: &Path| std::fs::read(d.join("metrics.csv")).expect("metrics");
    assert_eq!(read(&a), read(&b), "same scene and seed, same metrics");

    // The fleet loop ran on the user's parts: robots reached the pad, blew off and were reset,
    // and C.U.R.'s R (the agent's edge risk) sent humans to them.
    let m = &summary.metrics;
    assert!(m.successes > 50, "{m:?}");
    assert!(m.violations > 0 && m.hard_resets > 0, "{m:?}");
    let trace = common::read_trace(&a.join("trace.jsonl"));
    let rules = common::Rules { robots: 40, humans: 1, min_teleop: 5, hard_reset: 5 };
    common::check(rules, &trace, &common::read_metrics(&a.join("metrics.csv")));
    assert!(trace.iter().any(|s| !s.rank.is_empty()), "the risky robots were ranked");

    // The run's scene.ron names the user's parts, and reads back to the same scene.
    let written = std::fs::read_to_string(a.join("scene.ron")).expect("scene.ron");
    assert!(written.contains("Drift") && written.contains("Gusty"), "{written}");
    let again = example::registry()
        .scope(|| fleet_driver::scene::load(&a.join("scene.ron"), &overrides))
        .expect("the written scene reads back");
    let original =
        example::registry().scope(|| fleet_driver::scene::load(&scene_path(), &overrides)).expect("scene");
    assert_eq!(again.scene, original.scene);
}

#[test]
fn an_enum_in_a_custom_config_is_read_as_its_variant() {
    let dir = tempfile::tempdir().expect("temp dir");
    for (text, wind) in [
        ("Calm", Wind::Calm),
        ("Steady(x: 0.01, y: -0.02)", Wind::Steady { x: 0.01, y: -0.02 }),
        ("Gusty(strength: 0.01)", Wind::Gusty { strength: 0.01 }),
    ] {
        let path = write_scene(dir.path(), &format!("Custom(name: \"Drift\", config: (wind: {text}))"));
        let resolved = example::registry().scope(|| fleet_driver::scene::load(&path, &[])).expect("valid");
        let config = resolved.scene.environment.config::<Drift>().expect("a Drift scene");
        assert_eq!(config.wind, wind, "{text}");
        assert_eq!(config.pad, 0.1, "a default");
        assert!(resolved.scene.agent.config::<Proportional>().is_some());
        // Overrides reach into the custom config, variants included.
        let set = ["environment.config.wind=Steady(x: 0.0, y: 0.03)".to_string()];
        let resolved =
            example::registry().scope(|| fleet_driver::scene::load(&path, &set)).expect("valid override");
        let config = resolved.scene.environment.config::<Drift>().expect("a Drift scene");
        assert_eq!(config.wind, Wind::Steady { x: 0.0, y: 0.03 });
    }
}

#[test]
fn a_typo_in_a_custom_config_names_the_scene_line_column_and_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write_scene(dir.path(), "Custom(name: \"Drift\", config: (wind: Gusty(strenght: 0.01)))");
    let error =
        example::registry().scope(|| fleet_driver::scene::load(&path, &[])).expect_err("a typo").to_string();
    assert!(error.starts_with(&format!("{}:4:", path.display())), "{error}");
    assert!(error.contains("environment.config.wind") && error.contains("strenght"), "{error}");

    // A value the environment's own check refuses points at its field in the file.
    let path = write_scene(dir.path(), "Custom(name: \"Drift\", config: (wind: Calm, pad: 3.0))");
    let error =
        example::registry().scope(|| fleet_driver::scene::load(&path, &[])).expect_err("pad").to_string();
    assert!(
        error.contains(":4:") && error.contains("environment.config.pad") && error.contains("(0, 1)"),
        "{error}"
    );

    // A variant the enum does not have.
    let path = write_scene(dir.path(), "Drift((wind: Breezy))");
    let error =
        example::registry().scope(|| fleet_driver::scene::load(&path, &[])).expect_err("variant").to_string();
    assert!(error.contains(":4:") && error.contains("Breezy"), "{error}");
}

#[test]
fn an_unregistered_environment_is_named_with_the_registered_ones() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write_scene(dir.path(), "Custom(name: \"Drift\", config: (wind: Calm))");
    // The stock command line knows only the built-in environments.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["check", path.to_str().expect("utf-8")])
        .output()
        .expect("fleet runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(stderr.contains("drift.ron:4:"), "{stderr}");
    assert!(stderr.contains("no environment is registered as `Drift`"), "{stderr}");
    assert!(stderr.contains("Arm, BallBalance, BlockPush, Cartpole, Navigation"), "{stderr}");
    assert_eq!(stderr.matches("no environment is registered").count(), 1, "said once: {stderr}");
}

#[test]
fn every_built_in_environment_and_agent_goes_through_the_registry() {
    let registry = fleet::registry::builtin();
    assert_eq!(
        registry.environments(),
        ["Arm", "BallBalance", "BlockPush", "Cartpole", "Navigation", "Remote", "Spaces"]
    );
    assert_eq!(registry.agents(), ["Expert", "Learned"]);
    // And each is read from a scene by its registration: every scene file names one of them (a
    // Remote scene two: its own and its robots' task's, which is how a scene names Spaces).
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes");
    let mut seen = std::collections::BTreeSet::new();
    for entry in std::fs::read_dir(&scenes).expect("scenes/") {
        let path = entry.expect("entry").path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_owned();
        // The corrective-autonomy study, and the scenes of the examples' own parts.
        if path.extension().is_none_or(|e| e != "ron")
            || name.starts_with("sanding")
            || name.starts_with("custom_")
            || name.ends_with("_custom.ron")
        {
            continue;
        }
        let resolved = fleet_driver::scene::load(&path, &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
        seen.insert(resolved.scene.environment.name());
        if let Some(remote) = resolved.scene.environment.config::<fleet_remote::RemoteEnvironment>() {
            seen.insert(remote.task.name());
        }
    }
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), registry.environments());
}

#[test]
fn an_agent_checks_the_environment_it_is_given() {
    // The Expert agent acts from the supervisor's action for an observation; block pushing on
    // images has none, and the scene is refused before anything is built.
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/block_push.ron");
    let error = fleet_driver::scene::load(&scene, &["agent=Expert((noise: 0.1))".into()])
        .expect_err("images")
        .to_string();
    assert!(
        error.contains("field `agent`") && error.contains("BlockPush") && error.contains("Learned"),
        "{error}"
    );
    assert!(
        fleet_driver::scene::load(
            &scene,
            &["agent=Expert((noise: 0.1))".into(), "environment.observation=State".into()]
        )
        .is_ok(),
        "state observations determine the supervisor's push"
    );
}

/// The example's own binary (built by `cargo test` beside the test binaries).
fn example_binary() -> std::path::PathBuf {
    let exe = std::env::current_exe().expect("the test binary");
    let profile = exe.parent().and_then(Path::parent).expect("target/<profile>/deps");
    let program =
        profile.join("examples").join(format!("custom_environment{}", std::env::consts::EXE_SUFFIX));
    assert!(
        program.is_file(),
        "{} is built by `cargo test` (all targets) or `cargo build --example custom_environment`",
        program.display()
    );
    program
}

#[test]
fn a_sweep_started_from_the_users_own_program_runs_its_cells_with_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = dir.path().join("drift_sweep.ron");
    let scene = scene_path();
    std::fs::write(
        &sweep,
        format!(
            "Sweep(\n    scene: {:?},\n    seeds: [1, 2],\n    set: [\"fleet.steps=60\"],\n    presets: [\n        \
             (name: \"C.R.\", allocation: Cur((order: \"CR\", risk_threshold: 0.5))),\n        \
             (name: \"Behavior Cloning\", allocation: BehaviorCloning),\n    ],\n)\n",
            scene.display().to_string()
        ),
    )
    .expect("write sweep");
    let out = dir.path().join("out");
    let program = example_binary();
    let o = std::process::Command::new(&program)
        .args(["sweep", sweep.to_str().expect("utf-8"), "--jobs", "2", "--out", out.to_str().expect("utf-8")])
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", program.display()));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let cells: Vec<_> =
        std::fs::read_dir(out.join("cells")).expect("cells").flatten().map(|e| e.path()).collect();
    assert_eq!(cells.len(), 4, "{cells:?}");
    for cell in &cells {
        let written = std::fs::read_to_string(cell.join("scene.ron")).expect("the cell's scene");
        assert!(written.contains("Drift"), "{written}");
        let rows = std::fs::read_to_string(cell.join("metrics.csv")).expect("metrics").lines().count();
        assert_eq!(rows, 61, "{}: a header and 60 steps", cell.display());
    }
    // The stock binary cannot read such a sweep, and says which environment it lacks.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["sweep", sweep.to_str().expect("utf-8"), "--check"])
        .output()
        .expect("fleet runs");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no environment is registered as `Drift`"));
}
