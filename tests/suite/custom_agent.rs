//! The custom-agent example: a nearest-neighbour policy that learns from the humans alone,
//! registered by name and chosen by a scene. Its uncertainty sends the humans where it has not
//! been shown the way, it gets better as they do, and its runs resume to the same bytes.

#[path = "../../examples/custom_agent.rs"]
#[allow(dead_code)] // the example's `main`: the tests use its agent and registry
mod example;

use std::path::{Path, PathBuf};

use crate::common;

fn scene_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/custom_agent.ron")
}

/// Successes and human steps per step, over `[from, to)`.
fn rates(metrics: &[Vec<String>], from: usize, to: usize) -> (f64, f64) {
    let at = |t: usize, column: usize| metrics[t][column].parse::<f64>().expect("a number");
    let steps = (to - from) as f64;
    ((at(to - 1, 1) - at(from, 1)) / steps, (at(to - 1, 5) - at(from, 5)) / steps)
}

#[test]
fn the_example_agent_learns_from_the_humans_alone_and_keeps_the_rules() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let summary = common::run_with(&example::registry(), &scene_path(), &[], &a);
    common::run_with(&example::registry(), &scene_path(), &[], &b);
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).expect("output");
    assert_eq!(read(&a, "metrics.csv"), read(&b, "metrics.csv"), "same scene and seed, same metrics");

    let metrics = common::read_metrics(&a.join("metrics.csv"));
    let trace = common::read_trace(&a.join("trace.jsonl"));
    let rules = common::Rules { robots: 20, humans: 4, min_teleop: 5, hard_reset: 5 };
    common::check(rules, &trace, &metrics);
    // It started knowing nothing: every robot was uncertain, so the humans were all busy.
    assert_eq!(trace[0].rank.len(), 20, "all uncertain at first: {:?}", trace[0].rank);
    // The last third against the first: as many successes (the supervisor's pace, which it
    // imitates) with a fifth of the help or less, so the return on human effort rises fivefold.
    let n = metrics.len();
    let (early, late) = (rates(&metrics, 0, n / 3), rates(&metrics, 2 * n / 3, n));
    assert!(late.0 >= 0.9 * early.0 && late.0 > 0.0, "successes per step {early:?} → {late:?}");
    assert!(late.1 * 5.0 <= early.1, "human steps per step {early:?} → {late:?}");
    assert!(late.0 / late.1 > 5.0 * early.0 / early.1, "ROHE {early:?} → {late:?}");
    assert!(summary.metrics.successes > 100, "{:?}", summary.metrics);
}

#[test]
fn a_run_of_the_example_agent_crashed_midway_resumes_to_the_uninterrupted_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let program =
        Path::new(env!("CARGO_BIN_EXE_fleet")).parent().expect("binaries").join("examples/custom_agent");
    // What it learned before the crash is in the saved state: the rest of the run is the same.
    common::crash_resumes_to_the_whole_run(
        &program,
        &scene_path(),
        &["--steps", "300"],
        "after-step:150",
        dir.path(),
    );
}

#[test]
fn a_bad_radius_is_refused_at_its_field() {
    let set = ["agent.config.radius=-1.0".to_string()];
    let error = example::registry()
        .scope(|| fleet_driver::scene::load(&scene_path(), &set))
        .expect_err("a negative radius")
        .to_string();
    assert!(error.contains("agent.config.radius") && error.contains("positive distance"), "{error}");
}
