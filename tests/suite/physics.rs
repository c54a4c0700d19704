//! The physics environments run from their scenes with every agent and priority plugin that
//! applies, and keep every Fleet-DAgger rule of docs/DESIGN.md on their traces.

use crate::common;

use std::path::Path;
use std::process::Command;

use common::Credit;
use fleet_driver::run::{Progress, RunOptions};

/// Overrides that shrink the shipped scenes' learner so a test runs in seconds.
const SMALL_LEARNER: [&str; 6] = [
    "agent.hidden=[32,32]",
    "agent.batch_size=32",
    "agent.pretraining.demonstrations=300",
    "agent.pretraining.policy_steps=50",
    "agent.pretraining.critic_steps=30",
    "agent.pretraining.constraint_data=300",
];

fn scene(file: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(file)
}

/// Runs `file` with `extra` overrides at a small size and checks its trace; returns metrics.csv.
fn run_checked(file: &str, extra: &[&str], credit: Credit, min_teleop: u64, hard_reset: u64) -> String {
    let mut overrides: Vec<String> = SMALL_LEARNER.iter().map(|s| s.to_string()).collect();
    overrides.extend(["fleet.robots=8", "fleet.humans=2", "fleet.steps=40"].map(String::from));
    overrides.extend(extra.iter().map(|s| s.to_string()));
    let resolved =
        fleet_driver::scene::load(&scene(file), &overrides).unwrap_or_else(|e| panic!("{file}: {e}"));
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("run");
    fleet_driver::run::run(
        &resolved,
        &RunOptions { out: Some(out.clone()), trace: true, progress: Progress::Quiet, ..Default::default() },
    )
    .unwrap_or_else(|e| panic!("{file}: {e}"));
    let rules = common::Rules { robots: 8, humans: 2, min_teleop, hard_reset };
    let trace = common::read_trace(&out.join("trace.jsonl"));
    let metrics = common::read_metrics(&out.join("metrics.csv"));
    let [successes, _, violations, _, human_actions, _] = common::check_with(rules, credit, &trace, &metrics);
    assert_eq!(trace.len(), 40, "{file}");
    // The rules were put to work: robots moved to some end or humans acted.
    assert!(successes + violations + human_actions > 0, "{file}: nothing happened in 40 steps");
    std::fs::read_to_string(out.join("metrics.csv")).expect("metrics")
}

#[test]
fn block_pushing_scenes_keep_the_rules() {
    // The paper's setup (images, t_T = 3, t_R = 5) and the fleet one (states), learned.
    run_checked("block_push.ron", &[], Credit::Pushes, 3, 5);
    run_checked("block_push_fleet.ron", &["allocation.warmup=10"], Credit::Goals, 3, 5);
    // The expert agent with noise, so robots violate and humans reset them; ensemble-style and
    // random allocation.
    let noisy = "agent=Expert((noise: 2.0, uncertainty: 0.3, risk: 0.0))";
    let metrics = run_checked(
        "block_push_fleet.ron",
        &[noisy, "allocation=Random((threshold: 0.5))"],
        Credit::Goals,
        3,
        5,
    );
    let last: Vec<u64> =
        metrics.lines().last().expect("rows").split(',').take(6).map(|v| v.parse().expect("int")).collect();
    assert!(last[2] > 0 && last[3] > 0, "violations and hard resets happen: {last:?}");
    run_checked("block_push_fleet.ron", &[noisy, "allocation=BehaviorCloning"], Credit::Goals, 3, 5);
}

#[test]
fn ball_balancing_scenes_keep_the_rules_with_every_preset() {
    run_checked("ball_balance.ron", &["allocation.warmup=10"], Credit::Episodes, 5, 5);
    run_checked(
        "ball_balance.ron",
        &["allocation=Ensemble((uncertainty_threshold: 0.002))"],
        Credit::Episodes,
        5,
        5,
    );
    // Goal-conditioned: Fleet-ThriftyDAgger applies.
    run_checked("ball_balance_thrifty.ron", &[], Credit::Episodes, 5, 5);
    let noisy = "agent=Expert((noise: 1.5, uncertainty: 0.0, risk: 0.6))";
    run_checked(
        "ball_balance.ron",
        &[noisy, "allocation=Cur((order: \"CR\", risk_threshold: 0.5))"],
        Credit::Episodes,
        5,
        5,
    );
}

#[test]
fn cartpole_scenes_keep_the_rules() {
    run_checked("cartpole.ron", &["allocation.warmup=10"], Credit::Episodes, 5, 5);
    // A noisy cart with a strict angle limit drops its pole within the run.
    let noisy = "agent=Expert((noise: 3.0, uncertainty: 0.0, risk: 0.0))";
    let strict = "environment.angle_limit=0.1";
    let metrics =
        run_checked("cartpole.ron", &[noisy, strict, "allocation=BehaviorCloning"], Credit::Episodes, 5, 5);
    let last: Vec<u64> =
        metrics.lines().last().expect("rows").split(',').take(6).map(|v| v.parse().expect("int")).collect();
    assert!(last[3] > 0, "noisy carts drop their poles: {last:?}");
}

#[test]
fn arm_scenes_keep_the_rules_with_every_preset() {
    run_checked("arm.ron", &["allocation.warmup=10"], Credit::Episodes, 5, 5);
    // Goal-conditioned: Fleet-ThriftyDAgger applies.
    run_checked("arm.ron", &["allocation=Thrifty((alpha: 0.25, threshold: 3.25))"], Credit::Episodes, 5, 5);
    // A noisy expert runs into the wall and the table, and humans reset it.
    let noisy = "agent=Expert((noise: 1.5, uncertainty: 0.0, risk: 0.0))";
    let metrics = run_checked("arm.ron", &[noisy, "allocation=BehaviorCloning"], Credit::Episodes, 5, 5);
    let last: Vec<u64> =
        metrics.lines().last().expect("rows").split(',').take(6).map(|v| v.parse().expect("int")).collect();
    assert!(last[2] > 0 && last[3] > 0, "violations and hard resets happen: {last:?}");
}

#[test]
fn physics_runs_are_deterministic() {
    let noisy = "agent=Expert((noise: 1.0, uncertainty: 0.3, risk: 0.0))";
    for file in ["ball_balance.ron", "cartpole.ron", "block_push_fleet.ron", "arm.ron"] {
        let a = run_checked(
            file,
            &[noisy, "allocation=Random((threshold: 0.5))"],
            credit(file),
            min_teleop(file),
            5,
        );
        let b = run_checked(
            file,
            &[noisy, "allocation=Random((threshold: 0.5))"],
            credit(file),
            min_teleop(file),
            5,
        );
        assert_eq!(a, b, "{file}: same scene and seed, same metrics");
    }
}

fn credit(file: &str) -> Credit {
    match file {
        "block_push.ron" => Credit::Pushes,
        f if f.starts_with("block_push") => Credit::Goals,
        _ => Credit::Episodes,
    }
}

fn min_teleop(file: &str) -> u64 {
    if file.starts_with("block_push") { 3 } else { 5 }
}

fn eval(file: &str, policy: &str, extra: &[&str]) -> (f64, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_fleet"));
    cmd.args(["eval", scene(file).to_str().expect("utf-8"), "--policy", policy, "--episodes", "40"]);
    for s in extra {
        cmd.args(["--set", s]);
    }
    let out = cmd.output().expect("fleet runs");
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "{file}: {stdout}{}", String::from_utf8_lossy(&out.stderr));
    // "K episodes: success rate R, mean return …" with R a fraction.
    let rate = stdout
        .split("success rate ")
        .nth(1)
        .and_then(|r| r.split(',').next())
        .and_then(|r| r.trim().parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no success rate in {stdout}"));
    (rate, stdout)
}

#[test]
fn supervisors_succeed_and_random_policies_do_not() {
    // A noisy expert stands in for a random policy: noise far beyond the action range.
    let random = "agent=Expert((noise: 5.0))";
    // The supervisors' success rates measured with `fleet eval`: 100% of 200 episodes (cartpole),
    // 94% of 1,000 (ball balancing with starts and goals near the edge), 87% of 1,000 (block
    // pushing around the keep-out disc) and 98.3% of 1,000 with no violation (the arm reaching
    // over the wall); the floors leave room for the 40 episodes drawn here.
    for (file, extra, floor) in [
        ("cartpole.ron", vec![], 0.95),
        ("ball_balance.ron", vec![], 0.85),
        ("block_push_fleet.ron", vec![], 0.75),
        ("arm.ron", vec![], 0.9),
    ] {
        let (supervisor, out) = eval(file, "supervisor", &extra);
        assert!(supervisor >= floor, "{file} supervisor: {out}");
        if file == "arm.ron" {
            assert!(
                out.trim_end().ends_with("violations 0"),
                "the arm's supervisor never touches the wall: {out}"
            );
        }
        let mut with_random = extra.clone();
        with_random.push(random);
        let (agent, out) = eval(file, "agent", &with_random);
        assert!(agent <= 0.3, "{file} random: {out}");
    }
}

#[test]
fn bad_physical_layouts_are_rejected_with_their_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let text = std::fs::read_to_string(scene("cartpole.ron"))
        .expect("scene")
        .replace("pole_mass: 0.1", "pole_mass: -0.1");
    let path = dir.path().join("bad.ron");
    std::fs::write(&path, text).expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args([
            "run",
            path.to_str().expect("utf-8"),
            "--out",
            dir.path().join("out").to_str().expect("utf-8"),
        ])
        .output()
        .expect("fleet runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(stderr.contains("bad.ron:10:") && stderr.contains("environment.pole_mass"), "{stderr}");
    assert!(!dir.path().join("out").exists(), "nothing written");
}
