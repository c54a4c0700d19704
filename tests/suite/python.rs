//! The Python package (`python/`): a Gymnasium vector environment run as the fleet from Python
//! keeps the Fleet-DAgger rules, checked by this suite's own checker on the run's trace. The
//! package's other tests are pytest's (`python/tests`).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common;

/// The Python interpreter with the package and Gymnasium installed (`pip install ./python
/// gymnasium`), from `FLEET_PYTHON`; `None` (the test skips, saying so) unless
/// `FLEET_REQUIRE_PYTHON` is set, when one that cannot import them fails the test.
fn python() -> Option<PathBuf> {
    let required = std::env::var_os("FLEET_REQUIRE_PYTHON").is_some();
    let Some(python) = std::env::var_os("FLEET_PYTHON") else {
        assert!(!required, "FLEET_REQUIRE_PYTHON is set, FLEET_PYTHON is not");
        eprintln!("skipped: FLEET_PYTHON names no interpreter with the fleet package (.ci/run makes one)");
        return None;
    };
    let imports = Command::new(&python)
        .args(["-c", "import fleet, fleet.gym, gymnasium"])
        .output()
        .expect("python runs");
    if !imports.status.success() {
        assert!(
            !required,
            "FLEET_PYTHON cannot import the fleet package: {}",
            String::from_utf8_lossy(&imports.stderr)
        );
        eprintln!("skipped: FLEET_PYTHON has no fleet package (pip install ./python gymnasium)");
        return None;
    }
    Some(PathBuf::from(python))
}

#[test]
fn a_gymnasium_fleet_run_from_python_keeps_the_rules() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/examples/gym_cartpole.py");
    let ran = Command::new(&python)
        .arg(&example)
        .args(["--steps", "400", "--trace", "--out"])
        .arg(&out)
        .output()
        .expect("python runs");
    assert!(ran.status.success(), "{}", String::from_utf8_lossy(&ran.stderr));
    // The run's own scene, read for its fleet alone (this program has no Python environment).
    #[derive(serde::Deserialize)]
    #[serde(rename = "Scene")]
    struct Head {
        fleet: Fleet,
    }
    #[derive(serde::Deserialize)]
    #[serde(rename = "FleetConfig")]
    struct Fleet {
        robots: usize,
        humans: usize,
        min_teleop: u64,
        hard_reset: u64,
    }
    let text = std::fs::read_to_string(out.join("scene.ron")).expect("scene.ron");
    let f = ron::from_str::<Head>(&text).expect("the run's scene reads").fleet;
    let rules = common::Rules {
        robots: f.robots,
        humans: f.humans,
        min_teleop: f.min_teleop,
        hard_reset: f.hard_reset,
    };
    let trace = common::read_trace(&out.join("trace.jsonl"));
    let metrics = common::read_metrics(&out.join("metrics.csv"));
    assert_eq!(trace.len(), 400);
    // CartPole rewards every step balanced: the successes are the episodes, the reward dense.
    let [_, _, violations, _, human_actions, _] =
        common::check_with(rules, common::Credit::Episodes, &trace, &metrics);
    // Falls happen and humans reset and teleoperate: the rules were exercised, not vacuous.
    assert!(violations > 0 && human_actions > 0, "violations {violations}, human actions {human_actions}");
    // The Parquet tables the example exports were written beside the CSV.
    assert!(out.join("metrics.parquet").is_file() && out.join("trace.parquet").is_file());
}
