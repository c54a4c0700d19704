//! The custom-allocation example compiles, runs its scene, and its plugin is the one ranking; a
//! user's priority function is read from the scene by its own config type, with its enums, its
//! errors' positions and `--set`.

#[path = "../../examples/custom_allocation.rs"]
#[allow(dead_code)] // the example's `main`: the tests use its plugin and registry
mod example;

use crate::common;

#[test]
fn the_example_plugin_ranks_the_fleet_longest_waiting_first() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let overrides =
        ["fleet.steps=150".to_string(), "fleet.robots=20".to_string(), "fleet.humans=3".to_string()];
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation_custom.ron");
    common::run_with(&example::registry(), &scene, &overrides, &out);

    let trace = common::read_trace(&out.join("trace.jsonl"));
    let rules = common::Rules { robots: 20, humans: 3, min_teleop: 5, hard_reset: 5 };
    common::check(rules, &trace, &common::read_metrics(&out.join("metrics.csv")));
    // Its order: waiting time since the last help, non-increasing along each ranking.
    let mut last_helped = [0u64; 20];
    let mut ranked = 0;
    for step in &trace {
        let waited: Vec<u64> = step.rank.iter().map(|&i| step.t - last_helped[i]).collect();
        assert!(
            waited.windows(2).all(|w| w[0] >= w[1]),
            "t={}: ranking not longest-waiting first: {waited:?}",
            step.t
        );
        ranked += step.rank.len();
        for (i, h) in step.human_of.iter().enumerate() {
            if *h >= 0 {
                last_helped[i] = step.t + 1;
            }
        }
    }
    assert!(ranked > 0, "the plugin ranked some robots");
}

#[test]
fn fleet_run_names_an_unregistered_plugin_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation_custom.ron");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args([
            "run",
            scene.to_str().expect("utf-8"),
            "--out",
            "out",
            "--set",
            "agent.pretraining.policy_steps=1",
            "--set",
            "agent.pretraining.critic_steps=1",
        ])
        .current_dir(dir.path())
        .output()
        .expect("fleet runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("longest_waiting") && stderr.contains("Registry::priority"),
        "{stderr}"
    );
    assert_eq!(stderr.matches("no priority function is registered").count(), 1, "said once: {stderr}");
    assert!(!stderr.contains("pretraining"), "it fails before the agent pretrains: {stderr}");
    assert!(!dir.path().join("out").exists() && !dir.path().join("out.incomplete").exists());
}

#[test]
fn fleet_check_names_an_unregistered_plugin_once_with_its_line() {
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation_custom.ron");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["check", scene.to_str().expect("utf-8")])
        .output()
        .expect("fleet runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{stderr}");
    assert!(stderr.contains("navigation_custom.ron:13:") && stderr.contains("field `allocation"), "{stderr}");
    assert_eq!(stderr.matches("no priority function is registered").count(), 1, "said once: {stderr}");
    assert!(stderr.contains("main_with"), "{stderr}");
}

fn write_scene(dir: &std::path::Path, allocation: &str) -> std::path::PathBuf {
    let path = dir.join("custom.ron");
    let text = format!(
        "Scene(\n    seed: 3,\n    fleet: (robots: 10, humans: 2, min_teleop: 5, hard_reset: 5, steps: 50),\n    \
         environment: Navigation(()),\n    agent: Expert((noise: 0.0)),\n    allocation: {allocation},\n)\n"
    );
    std::fs::write(&path, text).expect("write scene");
    path
}

#[test]
fn a_custom_config_is_read_by_its_type_with_overrides() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = write_scene(dir.path(), "Custom(name: \"longest_waiting\", config: (risk_threshold: 0.3))");
    let registry = example::registry();
    let risk = |overrides: &[String]| {
        let resolved = registry.scope(|| fleet_driver::scene::load(&path, overrides)).expect("scene");
        let choice = &resolved.scene.allocation;
        choice.config::<example::LongestWaiting>().expect("its config type").risk_threshold
    };
    assert_eq!(risk(&[]), 0.3);
    assert_eq!(risk(&["allocation.config.risk_threshold=0.75".to_string()]), 0.75);

    // A typo in a field: the scene's line and the field.
    let path = write_scene(dir.path(), "Custom(name: \"longest_waiting\", config: (risk_treshold: 0.3))");
    let error = registry.scope(|| fleet_driver::scene::load(&path, &[])).expect_err("typo").to_string();
    assert!(error.contains("custom.ron:6:") && error.contains("risk_treshold"), "{error}");
    // A value the function refuses, when the scene is checked, before anything runs.
    let path = write_scene(dir.path(), "Custom(name: \"longest_waiting\", config: (risk_threshold: 1.5))");
    let error = registry.scope(|| fleet_driver::scene::load(&path, &[])).expect_err("range").to_string();
    assert!(error.contains("allocation.config.risk_threshold") && error.contains("[0, 1]"), "{error}");
}

/// A priority function whose config is an enum: which end of the fleet goes first.
struct ByIndex(End);

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
enum End {
    Lowest,
    Highest { skip: usize },
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ByIndexConfig {
    first: End,
}

impl fleet_framework::PriorityFunction for ByIndex {
    fn rank(
        &mut self,
        context: &fleet_framework::PriorityContext<'_>,
        _rng: &mut fleet_framework::rng::FleetRng,
        ranking: &mut Vec<usize>,
    ) {
        ranking.extend(0..context.metrics.len());
        if let End::Highest { skip } = self.0 {
            ranking.reverse();
            ranking.drain(..skip.min(ranking.len()));
        }
    }
}

impl fleet_framework::Named<fleet_framework::Priorities> for ByIndex {
    const NAME: &'static str = "ByIndex";
    type Config = ByIndexConfig;
}

impl fleet_framework::NamedPriority for ByIndex {
    fn from_config(
        config: &ByIndexConfig,
        _fleet: &fleet_framework::FleetConfig,
    ) -> Result<Self, fleet_framework::ConfigError> {
        Ok(Self(config.first.clone()))
    }
}

#[test]
fn an_enum_in_a_custom_priority_config_is_its_variant_and_the_function_ranks() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut registry = fleet::registry::builtin();
    registry.priority::<ByIndex>();
    let first = |allocation: &str| {
        let path = write_scene(dir.path(), allocation);
        let resolved = registry.scope(|| fleet_driver::scene::load(&path, &[])).expect("scene");
        let choice = &resolved.scene.allocation;
        (choice.config::<ByIndex>().expect("its type").first.clone(), resolved)
    };
    // Both spellings: `Custom(name: …, config: …)` and the registered name as the variant.
    let (end, _) = first("Custom(name: \"ByIndex\", config: (first: Lowest))");
    assert_eq!(end, End::Lowest);
    let (end, resolved) = first("ByIndex((first: Highest(skip: 2)))");
    assert_eq!(end, End::Highest { skip: 2 });

    // A variant the enum does not have: an error at the scene's line.
    let path = write_scene(dir.path(), "Custom(name: \"ByIndex\", config: (first: Middle))");
    let error = registry.scope(|| fleet_driver::scene::load(&path, &[])).expect_err("variant").to_string();
    assert!(error.contains("custom.ron:6:") && error.contains("Middle"), "{error}");

    // The run's scene.ron writes it back as the scene did, and it reads back the same.
    let out = dir.path().join("run");
    let options = fleet_driver::run::RunOptions {
        out: Some(out.clone()),
        trace: true,
        progress: fleet_driver::run::Progress::Quiet,
        ..Default::default()
    };
    let summary = registry.scope(|| fleet_driver::run::run(&resolved, &options)).expect("runs");
    // `ByIndex` does not save a state: the run says it cannot be resumed, and why.
    assert_eq!(
        summary.not_resumable.as_deref(),
        Some(
            "the priority function ByIndex cannot save its state: it does not implement PriorityFunction::save_state"
        )
    );
    let written = std::fs::read_to_string(out.join("scene.ron")).expect("scene.ron");
    assert!(written.contains("allocation: ByIndex(") && written.contains("skip: 2"), "{written}");
    let again =
        registry.scope(|| fleet_driver::scene::load(&out.join("scene.ron"), &[])).expect("reads back");
    assert_eq!(again.scene, resolved.scene);
    // And it was the one ranking: robots from the highest index down, the top two skipped.
    let trace = common::read_trace(&out.join("trace.jsonl"));
    assert!(trace.iter().all(|s| s.rank == (0..8).rev().collect::<Vec<_>>()), "{:?}", trace[0].rank);
}

/// A priority function without settings: lowest index first.
struct InOrder;

impl fleet_framework::PriorityFunction for InOrder {
    fn rank(
        &mut self,
        context: &fleet_framework::PriorityContext<'_>,
        _rng: &mut fleet_framework::rng::FleetRng,
        ranking: &mut Vec<usize>,
    ) {
        ranking.extend(0..context.metrics.len());
    }
}

impl fleet_framework::Named<fleet_framework::Priorities> for InOrder {
    const NAME: &'static str = "InOrder";
    type Config = ();
}

impl fleet_framework::NamedPriority for InOrder {
    fn from_config(
        _: &(),
        _fleet: &fleet_framework::FleetConfig,
    ) -> Result<Self, fleet_framework::ConfigError> {
        Ok(Self)
    }
}

#[test]
fn a_priority_function_without_settings_is_named_bare_as_the_built_in_behavior_cloning_is() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut registry = fleet::registry::builtin();
    registry.priority::<InOrder>();
    let load = |allocation: &str| {
        registry.scope(|| fleet_driver::scene::load(&write_scene(dir.path(), allocation), &[]))
    };
    for (written, name) in [("InOrder", "InOrder"), ("BehaviorCloning", "BehaviorCloning")] {
        let resolved = load(written).expect("scene");
        assert_eq!(resolved.scene.allocation.name(), name);
        assert!(resolved.to_ron().contains(&format!("allocation: {name},")), "{}", resolved.to_ron());
    }
    assert!(fleet_driver::scene::is_behavior_cloning(
        &load("BehaviorCloning").expect("scene").scene.allocation
    ));
    assert!(!fleet_driver::scene::is_behavior_cloning(&load("InOrder").expect("scene").scene.allocation));
    // A built-in is a registered name like any other: its config reaches it in either spelling.
    let cur = load("Custom(name: \"Cur\", config: (warmup: 7))").expect("scene");
    let config = cur.scene.allocation.config::<fleet_plugins::priority::CurPriority>().expect("C.U.R.");
    assert_eq!(config.warmup, 7);
    // Its checks are its own: CurNoWarmup refuses a warmup, at the field.
    let error = load("CurNoWarmup((warmup: 3))").expect_err("a warmup").to_string();
    assert!(error.contains("custom.ron:6:") && error.contains("allocation.warmup"), "{error}");
    // A name nobody registered lists the registered ones, built-in and the program's own.
    let error = load("Fifo").expect_err("unknown").to_string();
    assert!(
        error.contains("`Fifo`") && error.contains("BehaviorCloning") && error.contains("InOrder"),
        "{error}"
    );
}

/// The example's own program (`cargo test` builds the examples beside `fleet`).
fn example_program() -> std::path::PathBuf {
    let fleet = std::path::Path::new(env!("CARGO_BIN_EXE_fleet"));
    fleet.parent().expect("the binaries' directory").join("examples/custom_allocation")
}

#[test]
fn a_run_of_the_example_plugin_crashed_midway_resumes_to_the_uninterrupted_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation_custom.ron");
    // A noisy fleet, so that robots are stuck often and the three humans help many of them; the
    // resumed run has the plugin's own record of when each robot was last helped.
    let args = [
        "--steps",
        "300",
        "--set",
        "fleet.robots=20",
        "--set",
        "fleet.humans=3",
        "--set",
        "agent=Expert((noise: 2.0))",
    ];
    common::crash_resumes_to_the_whole_run(&example_program(), &scene, &args, "after-step:150", dir.path());
}

#[test]
fn the_example_plugin_gives_its_reasons_for_each_ranked_robot() {
    let config = example::LongestWaitingConfig { risk_threshold: 0.3 };
    let fleet: fleet_framework::FleetConfig =
        ron::from_str("(robots: 3, humans: 1, min_teleop: 1, hard_reset: 1, steps: 10)").expect("fleet");
    let function = <example::LongestWaiting as fleet_framework::NamedPriority>::from_config(&config, &fleet)
        .expect("valid");
    let metrics = [
        fleet_framework::RobotMetrics { constraint: true, ..Default::default() },
        fleet_framework::RobotMetrics { risk: 0.5, ..Default::default() },
        fleet_framework::RobotMetrics { risk: 0.1, ..Default::default() },
    ];
    let context = fleet_framework::PriorityContext {
        t: 4,
        metrics: &metrics,
        human_of: &[None; 3],
        held: &[false; 3],
        humans: 1,
        reachable: &[],
    };
    use fleet_framework::PriorityFunction as _;
    let letters: Vec<String> = (0..3).map(|i| function.reasons(&context, i).letters()).collect();
    assert_eq!(letters, ["C", "R", ""]);
}

/// The first `count` robots by index, `count` filled in from the scene when left out.
struct FirstFew(usize);

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct FirstFewConfig {
    #[serde(default)]
    count: Option<usize>,
}

impl fleet_framework::PriorityFunction for FirstFew {
    fn rank(
        &mut self,
        _context: &fleet_framework::PriorityContext<'_>,
        _rng: &mut fleet_framework::rng::FleetRng,
        ranking: &mut Vec<usize>,
    ) {
        ranking.extend(0..self.0);
    }
}

impl fleet_framework::Named<fleet_framework::Priorities> for FirstFew {
    const NAME: &'static str = "FirstFew";
    type Config = FirstFewConfig;
    fn check(
        config: &FirstFewConfig,
        scene: &fleet_framework::SceneContext<'_>,
    ) -> Result<FirstFewConfig, fleet_framework::ConfigError> {
        let count = config.count.unwrap_or(scene.fleet.humans);
        if count > scene.fleet.robots {
            let message =
                format!("{count} robots of the {} in {}", scene.fleet.robots, scene.environment.name());
            return Err(fleet_framework::ConfigError::new("count", message));
        }
        Ok(FirstFewConfig { count: Some(count) })
    }
    fn warnings(
        config: &FirstFewConfig,
        scene: &fleet_framework::SceneContext<'_>,
    ) -> Vec<fleet_framework::ConfigError> {
        match config.count {
            Some(count) if count == scene.fleet.robots => {
                vec![fleet_framework::ConfigError::new("count", "every robot is ranked, whatever it does")]
            }
            _ => Vec::new(),
        }
    }
}

impl fleet_framework::NamedPriority for FirstFew {
    fn from_config(
        config: &FirstFewConfig,
        fleet: &fleet_framework::FleetConfig,
    ) -> Result<Self, fleet_framework::ConfigError> {
        Ok(Self(config.count.unwrap_or(fleet.humans)))
    }
}

#[test]
fn a_parts_check_sees_the_scene_and_the_run_records_the_config_it_returns() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut registry = fleet::registry::builtin();
    registry.priority::<FirstFew>();
    let load = |allocation: &str| {
        registry.scope(|| fleet_driver::scene::load(&write_scene(dir.path(), allocation), &[]))
    };
    // Left out, the count is the scene's M, and the resolved scene (what scene.ron records) holds it.
    let resolved = load("FirstFew(())").expect("scene");
    let humans = resolved.scene.fleet.humans;
    assert_eq!(resolved.scene.allocation.config::<FirstFew>(), Some(&FirstFewConfig { count: Some(humans) }));
    assert!(resolved.to_ron().contains(&format!("count: Some({humans})")), "{}", resolved.to_ron());
    assert!(fleet_driver::scene::warnings(&resolved).is_empty());
    // A part's own warning, at its field as the scene wrote it.
    let all = load("Custom(name: \"FirstFew\", config: (count: Some(10)))").expect("scene");
    assert_eq!(
        fleet_driver::scene::warnings(&all),
        ["allocation.config.count: every robot is ranked, whatever it does"]
    );
    // Refused with the scene's own figures, at the field.
    let error = load("FirstFew((count: Some(99)))").expect_err("too many").to_string();
    assert!(
        error.contains("allocation.count") && error.contains("99 robots of the 10 in Navigation"),
        "{error}"
    );
}

/// Robots by goal risk, highest first: it needs an agent that estimates it.
struct ByGoalRisk;

impl fleet_framework::PriorityFunction for ByGoalRisk {
    fn rank(
        &mut self,
        context: &fleet_framework::PriorityContext<'_>,
        _rng: &mut fleet_framework::rng::FleetRng,
        ranking: &mut Vec<usize>,
    ) {
        ranking.extend(0..context.metrics.len());
        ranking.sort_by(|&a, &b| context.metrics[b].goal_risk.total_cmp(&context.metrics[a].goal_risk));
    }
}

impl fleet_framework::Named<fleet_framework::Priorities> for ByGoalRisk {
    const NAME: &'static str = "ByGoalRisk";
    type Config = ();
}

impl fleet_framework::NamedPriority for ByGoalRisk {
    fn from_config(
        _: &(),
        _fleet: &fleet_framework::FleetConfig,
    ) -> Result<Self, fleet_framework::ConfigError> {
        Ok(Self)
    }
    fn needs(_: &()) -> fleet_framework::PriorityNeeds {
        fleet_framework::PriorityNeeds { goal_risk: true }
    }
}

#[test]
fn what_a_priority_function_needs_of_the_agent_is_checked_against_what_the_agent_declares() {
    let dir = tempfile::tempdir().expect("temp dir");
    let mut registry = fleet::registry::builtin();
    registry.priority::<ByGoalRisk>();
    // The scene's agent is `Expert`, which estimates no goal risk.
    let error = registry
        .scope(|| fleet_driver::scene::load(&write_scene(dir.path(), "ByGoalRisk"), &[]))
        .expect_err("no goal risk to rank by")
        .to_string();
    assert!(error.contains("custom.ron") && error.contains("ByGoalRisk ranks by goal risk"), "{error}");
    // A function that needs nothing is accepted with the same agent.
    registry.priority::<InOrder>();
    assert!(registry.scope(|| fleet_driver::scene::load(&write_scene(dir.path(), "InOrder"), &[])).is_ok());
}
