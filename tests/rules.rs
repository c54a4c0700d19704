//! Runs of the whole program keep every Fleet-DAgger rule of DESIGN.md, checked on their trace
//! by the independent checker in `common`.

mod common;

use std::path::Path;

use fleet::run::{Progress, RunOptions};
use proptest::prelude::*;

struct Case {
    robots: usize,
    humans: usize,
    min_teleop: u64,
    hard_reset: u64,
    steps: u64,
    seed: u64,
    agent_noise: f64,
    allocation: String,
}

fn scene_text(c: &Case) -> String {
    format!(
        "Scene(seed: {}, fleet: (robots: {}, humans: {}, min_teleop: {}, hard_reset: {}, steps: {}),
         environment: Navigation(()), agent: Expert((noise: {})), allocation: {})",
        c.seed, c.robots, c.humans, c.min_teleop, c.hard_reset, c.steps, c.agent_noise, c.allocation
    )
}

/// A traced run of the scene `text`: its temporary directory (kept alive by the caller), the
/// resolved scene and the run's output directory.
struct TracedRun {
    _dir: tempfile::TempDir,
    resolved: fleet::scene::ResolvedScene,
    out: std::path::PathBuf,
}

fn traced_run(text: &str) -> TracedRun {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("case.ron");
    std::fs::write(&path, text).expect("write scene");
    let resolved = fleet::scene::load(&path, &[]).expect("valid scene");
    let out = dir.path().join("run");
    let options =
        RunOptions { out: Some(out.clone()), trace: true, progress: Progress::Quiet, ..Default::default() };
    fleet::run::run(&resolved, &options).expect("run");
    TracedRun { _dir: dir, resolved, out }
}

fn run_and_check(c: &Case) -> [u64; 6] {
    let TracedRun { out, _dir, .. } = traced_run(&scene_text(c));
    let rules = common::Rules {
        robots: c.robots,
        humans: c.humans,
        min_teleop: c.min_teleop,
        hard_reset: c.hard_reset,
    };
    common::check(
        rules,
        &common::read_trace(&out.join("trace.jsonl")),
        &common::read_metrics(&out.join("metrics.csv")),
    )
}

fn case(robots: usize, humans: usize, min_teleop: u64, hard_reset: u64, allocation: &str) -> Case {
    Case {
        robots,
        humans,
        min_teleop,
        hard_reset,
        steps: 150,
        seed: 3,
        agent_noise: 2.0,
        allocation: allocation.into(),
    }
}

/// Overrides that shrink the shipped scenes' learner so a test runs in seconds.
const SMALL_LEARNER: [&str; 6] = [
    "agent.hidden=[32,32]",
    "agent.batch_size=32",
    "agent.pretraining.demonstrations=300",
    "agent.pretraining.policy_steps=100",
    "agent.pretraining.critic_steps=50",
    "agent.pretraining.constraint_data=1000",
];

const RANDOM: &str = "Random((threshold: 0.6))";

#[test]
fn teleop_resets_idling_and_violations_all_happen_and_keep_the_rules() {
    let c = Case { agent_noise: 0.8, steps: 300, ..case(12, 3, 4, 3, RANDOM) };
    let [successes, hard_resets, violations, idle, human_actions, switches] = run_and_check(&c);
    assert!(
        successes > 0 && hard_resets > 0 && violations > 0 && idle > 0,
        "{successes} {hard_resets} {violations} {idle}"
    );
    assert!(human_actions > 0 && switches > 0);
}

#[test]
fn minimum_times_of_one_step() {
    run_and_check(&case(10, 3, 1, 1, RANDOM));
    run_and_check(&case(10, 3, 1, 1, "BehaviorCloning"));
}

#[test]
fn minimum_times_longer_than_the_run() {
    let totals = run_and_check(&case(10, 3, 500, 3, RANDOM));
    // Every teleoperation starts and never ends: no human is ever released, at most M switches.
    assert!(totals[5] <= 3, "switches {}", totals[5]);
    let totals = run_and_check(&case(10, 3, 2, 500, "BehaviorCloning"));
    assert_eq!(totals[1], 0, "no hard reset finishes");
}

#[test]
fn no_humans_and_as_many_humans_as_robots() {
    let totals = run_and_check(&case(8, 0, 3, 3, RANDOM));
    assert_eq!(totals[4], 0, "no human actions without humans");
    assert!(totals[3] > 0, "violators idle forever");
    run_and_check(&case(6, 6, 3, 3, RANDOM));
    run_and_check(&case(6, 6, 3, 3, "BehaviorCloning"));
}

#[test]
fn rankings_longer_and_shorter_than_m() {
    // Threshold 0.1 ranks ~90% of robots (longer than M); 0.97 ranks few (shorter than M).
    run_and_check(&case(20, 4, 3, 2, "Random((threshold: 0.1))"));
    run_and_check(&case(20, 4, 3, 2, "Random((threshold: 0.97))"));
}

#[test]
fn the_default_scene_keeps_the_rules_at_a_reduced_size() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let mut overrides: Vec<String> = SMALL_LEARNER.map(String::from).to_vec();
    overrides.extend(["fleet.steps=300", "fleet.robots=30", "fleet.humans=4"].map(String::from));
    let resolved = fleet::scene::load(&scene, &overrides).expect("valid");
    let out = dir.path().join("run");
    fleet::run::run(
        &resolved,
        &RunOptions { out: Some(out.clone()), trace: true, progress: Progress::Quiet, ..Default::default() },
    )
    .expect("run");
    let rules = common::Rules { robots: 30, humans: 4, min_teleop: 5, hard_reset: 5 };
    common::check(
        rules,
        &common::read_trace(&out.join("trace.jsonl")),
        &common::read_metrics(&out.join("metrics.csv")),
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    #[test]
    fn random_fleets_keep_every_rule(
        robots in 1usize..14,
        humans_share in 0.0f64..=1.0,
        min_teleop in 1u64..8,
        hard_reset in 1u64..8,
        seed in 0u64..1000,
        agent_noise in 0.0f64..3.0,
        threshold in 0.0f64..1.0,
        constraint_only in any::<bool>(),
    ) {
        let humans = ((robots as f64) * humans_share).round() as usize;
        let allocation = if constraint_only { "BehaviorCloning".to_owned() } else { format!("Random((threshold: {threshold}))") };
        run_and_check(&Case { robots, humans, min_teleop, hard_reset, steps: 200, seed, agent_noise, allocation });
    }
}

/// The checker is only worth something if it rejects traces that break a rule.
#[test]
fn the_checker_rejects_broken_traces() {
    let c = Case { agent_noise: 0.8, steps: 200, ..case(12, 3, 4, 3, RANDOM) };
    let TracedRun { out, _dir, .. } = traced_run(&scene_text(&c));
    let rules = common::Rules { robots: 12, humans: 3, min_teleop: 4, hard_reset: 3 };
    let metrics = common::read_metrics(&out.join("metrics.csv"));
    let fresh = || common::read_trace(&out.join("trace.jsonl"));
    common::check(rules, &fresh(), &metrics);

    let rejects = |mutate: &dyn Fn(&mut Vec<common::TraceStep>) -> bool, what: &str| {
        let mut trace = fresh();
        assert!(mutate(&mut trace), "the run has no step to break for: {what}");
        let result =
            std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| common::check(rules, &trace, &metrics)));
        assert!(result.is_err(), "the checker accepted a trace with {what}");
    };
    let first_helped =
        |trace: &[common::TraceStep]| trace.iter().position(|s| s.human_of.iter().any(|h| *h >= 0));
    rejects(
        &|trace| match first_helped(trace) {
            Some(k) => {
                let i = trace[k].human_of.iter().position(|h| *h >= 0).expect("helped");
                trace[k].human_of[i] = -1;
                true
            }
            None => false,
        },
        "a human dropped",
    );
    rejects(
        &|trace| match first_helped(trace) {
            Some(k) => {
                let i = trace[k].human_of.iter().position(|h| *h >= 0).expect("helped");
                let j = (i + 1) % 12;
                trace[k].human_of[j] = trace[k].human_of[i];
                true
            }
            None => false,
        },
        "a human on two robots",
    );
    rejects(
        &|trace| {
            let k = trace.len() / 2;
            trace[k].mode[0] = if trace[k].mode[0] == "robot" { "idle".into() } else { "robot".into() };
            true
        },
        "a wrong mode",
    );
    rejects(
        &|trace| {
            // A robot leaving a constraint state one step early.
            for k in 1..trace.len() {
                if let Some(i) = (0..12).find(|&i| trace[k - 1].constraint[i] && trace[k].constraint[i]) {
                    trace[k].constraint[i] = false;
                    trace[k].mode[i] =
                        if trace[k].human_of[i] >= 0 { "teleop".into() } else { "robot".into() };
                    return true;
                }
            }
            false
        },
        "an early way out of a constraint state",
    );
}

/// Every shipped navigation preset, shrunk (12 robots, 3 humans, 150 steps, small networks),
/// keeps every rule; Thrifty runs on the C.U.R. scene with a goal critic added.
#[test]
fn every_allocation_preset_keeps_the_rules() {
    let mut small = SMALL_LEARNER.to_vec();
    small.extend(["fleet.robots=12", "fleet.humans=3", "fleet.steps=150"]);
    let thrifty = ["agent.goal_critic=(gamma: 0.999)", "allocation=Thrifty((alpha: 0.5, threshold: 0.5))"];
    let cases: Vec<(&str, Vec<&str>)> = vec![
        ("navigation_cur.ron", vec!["allocation.warmup=30"]),
        ("navigation_cur_no_warmup.ron", vec![]),
        ("navigation_ensemble.ron", vec![]),
        ("navigation_random.ron", vec!["allocation.budget=200"]),
        ("navigation_bc.ron", vec!["agent.pretraining.demonstrations=600"]),
        ("navigation_cur.ron", thrifty.to_vec()),
        ("navigation_cur.ron", vec!["allocation.order=\"RCU\""]),
        ("navigation_cur.ron", vec!["allocation.order=\"U\"", "allocation.violator_cap=0.5"]),
    ];
    let dir = tempfile::tempdir().expect("temp dir");
    for (k, (file, extra)) in cases.iter().enumerate() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes").join(file);
        let overrides: Vec<String> = small.iter().chain(extra).map(|s| s.to_string()).collect();
        let resolved = fleet::scene::load(&path, &overrides).unwrap_or_else(|e| panic!("{file}: {e}"));
        let out = dir.path().join(format!("run-{k}"));
        fleet::run::run(
            &resolved,
            &RunOptions {
                out: Some(out.clone()),
                trace: true,
                progress: Progress::Quiet,
                ..Default::default()
            },
        )
        .unwrap_or_else(|e| panic!("{file}: {e}"));
        let rules = common::Rules { robots: 12, humans: 3, min_teleop: 5, hard_reset: 5 };
        let trace = common::read_trace(&out.join("trace.jsonl"));
        common::check(rules, &trace, &common::read_metrics(&out.join("metrics.csv")));
        if *file == "navigation_bc.ron" {
            let teleop = trace.iter().flat_map(|s| &s.mode).filter(|m| *m == "teleop").count();
            assert_eq!(teleop, 0, "Behavior Cloning only resets");
        }
    }
}

/// Budget-matched Random spends its budget: the human actions of a run come within 5% of it,
/// at a budget close to M·T (where humans freed after a teleoperation must go straight back to
/// work) and at half of it.
#[test]
fn budget_matched_random_spends_its_budget() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation_random.ron");
    let dir = tempfile::tempdir().expect("temp dir");
    for budget in [1440.0, 800.0] {
        let overrides: Vec<String> = [
            "agent=Expert((noise: 0.5))".to_string(),
            "fleet.robots=20".into(),
            "fleet.humans=4".into(),
            "fleet.steps=400".into(),
            format!("allocation.budget={budget}"),
        ]
        .to_vec();
        let resolved = fleet::scene::load(&path, &overrides).expect("scene");
        let out = dir.path().join(format!("budget-{budget}"));
        fleet::run::run(
            &resolved,
            &RunOptions {
                out: Some(out.clone()),
                trace: true,
                progress: Progress::Quiet,
                ..Default::default()
            },
        )
        .expect("run");
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
                .expect("json");
        let spent = summary["human_actions"].as_f64().expect("human actions");
        assert!((spent - budget).abs() <= 0.05 * budget, "budget {budget}: {spent} human actions");
        let rules = common::Rules { robots: 20, humans: 4, min_teleop: 5, hard_reset: 5 };
        common::check(
            rules,
            &common::read_trace(&out.join("trace.jsonl")),
            &common::read_metrics(&out.join("metrics.csv")),
        );
    }
}

#[test]
fn thrifty_without_a_goal_critic_is_rejected() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation_cur.ron");
    let err =
        fleet::scene::load(&path, &["allocation=Thrifty((alpha: 0.5))".into()]).expect_err("no goal critic");
    assert!(err.to_string().contains("goal critic"), "{err}");
}

#[test]
fn robots_out_of_reach_get_no_human_and_their_help_is_cut_off() {
    let c = Case { agent_noise: 1.5, steps: 400, ..case(20, 4, 4, 3, RANDOM) };
    // In the long run a robot is out of reach outage / (outage + recovery) = 20% of the time.
    let text = scene_text(&c).replacen(
        "allocation:",
        "connectivity: Some((outage: 0.05, recovery: 0.2)), allocation:",
        1,
    );
    let TracedRun { out, resolved, _dir } = traced_run(&text);
    let rules = common::Rules { robots: 20, humans: 4, min_teleop: 4, hard_reset: 3 };
    let trace = common::read_trace(&out.join("trace.jsonl"));
    // The rules, extended: an unreachable robot is never held or served.
    common::check(rules, &trace, &common::read_metrics(&out.join("metrics.csv")));

    let unreachable: u64 = trace.iter().map(|s| s.reachable.iter().filter(|r| !**r).count() as u64).sum();
    let share = unreachable as f64 / (20.0 * 400.0);
    assert!((0.15..0.25).contains(&share), "out of reach {share:.3} of the time, not about 0.2");
    for s in &trace {
        for i in 0..20 {
            assert!(s.reachable(i) || s.human_of[i] < 0, "t = {}: robot {i} out of reach has a human", s.t);
        }
    }
    // Help under way is cut off when the robot loses contact (held or not).
    let cut_off =
        trace.windows(2).filter(|w| (0..20).any(|i| w[0].human_of[i] >= 0 && !w[1].reachable(i))).count();
    assert!(cut_off > 0, "no help was cut off");
    // Ranked robots out of reach are passed over for lower-ranked reachable ones.
    let passed_over = trace.iter().filter(|s| s.rank.iter().any(|&r| !s.reachable(r))).count();
    assert!(passed_over > 0);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(summary["unreachable_time"].as_u64(), Some(unreachable));
    // scene.ron reproduces the model.
    let written = fleet::scene::load(&out.join("scene.ron"), &[]).expect("scene.ron loads");
    assert_eq!(written.scene.connectivity, resolved.scene.connectivity);
    assert!(written.scene.connectivity.is_some());
}

#[test]
fn the_checker_rejects_a_human_on_a_robot_out_of_reach() {
    let c = Case { agent_noise: 1.5, steps: 200, ..case(12, 3, 4, 3, RANDOM) };
    let TracedRun { out, _dir, .. } = traced_run(&scene_text(&c));
    let rules = common::Rules { robots: 12, humans: 3, min_teleop: 4, hard_reset: 3 };
    let metrics = common::read_metrics(&out.join("metrics.csv"));
    let mut trace = common::read_trace(&out.join("trace.jsonl"));
    common::check(rules, &trace, &metrics);
    // Mark a helped robot as out of reach at that step: the checker must refuse the trace.
    let k = trace.iter().position(|s| s.human_of.iter().any(|h| *h >= 0)).expect("some help");
    let i = trace[k].human_of.iter().position(|h| *h >= 0).expect("helped");
    for s in &mut trace {
        s.reachable = vec![true; 12];
    }
    trace[k].reachable[i] = false;
    let result =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| common::check(rules, &trace, &metrics)));
    assert!(result.is_err(), "the checker accepted a human on a robot out of reach");
}

#[test]
fn a_bad_outage_model_names_its_field_and_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("case.ron");
    let text = scene_text(&case(4, 1, 2, 2, RANDOM)).replacen(
        "allocation:",
        "\nconnectivity: Some((outage: 1.5, recovery: 0.2)),\nallocation:",
        1,
    );
    std::fs::write(&path, text).expect("write scene");
    let message = fleet::scene::load(&path, &[]).expect_err("refused").to_string();
    assert!(message.contains("case.ron") && message.contains(":3:"), "{message}");
    assert!(message.contains("connectivity.outage") && message.contains("1.5"), "{message}");
}

#[test]
fn resets_of_drawn_length_keep_the_rules_and_their_lengths() {
    let c = Case { agent_noise: 2.0, steps: 400, ..case(20, 4, 2, 3, RANDOM) };
    let text = scene_text(&c).replacen(
        "allocation:",
        "reset_time: Some(Uniform((low: 2, high: 9))), allocation:",
        1,
    );
    let TracedRun { out, resolved, _dir } = traced_run(&text);
    let rules = common::Rules { robots: 20, humans: 4, min_teleop: 2, hard_reset: 3 };
    let trace = common::read_trace(&out.join("trace.jsonl"));
    // The rules, with each reset lasting its drawn length (the checker counts it out).
    let [_, hard_resets, ..] = common::check(rules, &trace, &common::read_metrics(&out.join("metrics.csv")));
    assert!(hard_resets > 20, "{hard_resets} resets");
    let lengths: std::collections::BTreeSet<u64> =
        trace.iter().flat_map(|s| s.reset_length.iter().copied()).filter(|l| *l > 0).collect();
    assert!(lengths.iter().all(|l| (2..=9).contains(l)), "{lengths:?}");
    assert!(lengths.len() >= 5, "the lengths vary: {lengths:?}");
    let written = fleet::scene::load(&out.join("scene.ron"), &[]).expect("scene.ron loads");
    assert_eq!(written.scene.reset_time, resolved.scene.reset_time);
}

#[test]
fn the_checker_rejects_a_reset_that_changes_length() {
    let c = Case { agent_noise: 2.0, steps: 200, ..case(12, 3, 2, 3, RANDOM) };
    let text = scene_text(&c).replacen(
        "allocation:",
        "reset_time: Some(Uniform((low: 3, high: 6))), allocation:",
        1,
    );
    let TracedRun { out, _dir, .. } = traced_run(&text);
    let rules = common::Rules { robots: 12, humans: 3, min_teleop: 2, hard_reset: 3 };
    let metrics = common::read_metrics(&out.join("metrics.csv"));
    let mut trace = common::read_trace(&out.join("trace.jsonl"));
    common::check(rules, &trace, &metrics);
    // A reset shown one step longer than it lasted.
    let (k, i) = trace
        .iter()
        .enumerate()
        .find_map(|(k, s)| s.reset_length.iter().position(|l| *l > 0).map(|i| (k, i)))
        .expect("a reset");
    let length = trace[k].reset_length[i];
    for s in &mut trace[k..] {
        if s.reset_length[i] == length {
            s.reset_length[i] = length + 1;
        } else {
            break;
        }
    }
    let result =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| common::check(rules, &trace, &metrics)));
    assert!(result.is_err(), "the checker accepted a reset longer than it lasted");
}
