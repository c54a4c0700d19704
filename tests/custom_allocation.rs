//! The custom-allocation example compiles, runs its scene, and its plugin is the one ranking.

#[path = "../examples/custom_allocation.rs"]
mod example;

mod common;

use std::sync::atomic::Ordering;

#[test]
fn the_example_plugin_ranks_the_fleet_longest_waiting_first() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    let overrides =
        ["fleet.steps=150".to_string(), "fleet.robots=20".to_string(), "fleet.humans=3".to_string()];
    example::run_example(&overrides, &out).expect("the example runs");
    assert_eq!(example::CALLS.load(Ordering::Relaxed), 150, "called once per step");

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
        !o.status.success() && stderr.contains("longest_waiting") && stderr.contains("register_priority"),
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
    assert!(
        stderr.contains("navigation_custom.ron:13:") && stderr.contains("field `allocation.name`"),
        "{stderr}"
    );
    assert_eq!(stderr.matches("no priority function is registered").count(), 1, "said once: {stderr}");
    assert!(stderr.contains("main_with"), "{stderr}");
}
