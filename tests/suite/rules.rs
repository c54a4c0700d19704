//! Runs of the whole program keep every Fleet-DAgger rule of docs/DESIGN.md, checked on their trace
//! by the independent checker in `common`.

use crate::common;

use std::path::Path;

use fleet_driver::run::{Progress, RunOptions};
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
    resolved: fleet_driver::scene::ResolvedScene,
    out: std::path::PathBuf,
}

fn traced_run(text: &str) -> TracedRun {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("case.ron");
    std::fs::write(&path, text).expect("write scene");
    let resolved = fleet_driver::scene::load(&path, &[]).expect("valid scene");
    let out = dir.path().join("run");
    let options =
        RunOptions { out: Some(out.clone()), trace: true, progress: Progress::Quiet, ..Default::default() };
    fleet_driver::run::run(&resolved, &options).expect("run");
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
    let resolved = fleet_driver::scene::load(&scene, &overrides).expect("valid");
    let out = dir.path().join("run");
    fleet_driver::run::run(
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
        assert_refused(rules, &trace, &metrics, &format!("a trace with {what}"));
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
        let resolved = fleet_driver::scene::load(&path, &overrides).unwrap_or_else(|e| panic!("{file}: {e}"));
        let out = dir.path().join(format!("run-{k}"));
        fleet_driver::run::run(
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
        let resolved = fleet_driver::scene::load(&path, &overrides).expect("scene");
        let out = dir.path().join(format!("budget-{budget}"));
        fleet_driver::run::run(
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
    let err = fleet_driver::scene::load(&path, &["allocation=Thrifty((alpha: 0.5))".into()])
        .expect_err("no goal critic");
    assert!(err.to_string().contains("goal critic"), "{err}");
    // The agent says so itself (its capabilities): the expert estimates no goal risk either.
    let expert = ["allocation=Thrifty((alpha: 0.5))".into(), "agent=Expert((noise: 0.1))".into()];
    let err = fleet_driver::scene::load(&path, &expert).expect_err("the expert has no goal critic");
    assert!(err.to_string().contains("allocation") && err.to_string().contains("goal risk"), "{err}");
    let critic = ["allocation=Thrifty((alpha: 0.5))".into(), "agent.goal_critic=(gamma: 0.99)".into()];
    assert!(fleet_driver::scene::load(&path, &critic).is_ok());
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
    let written = fleet_driver::scene::load(&out.join("scene.ron"), &[]).expect("scene.ron loads");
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
    assert_refused(rules, &trace, &metrics, "a human on a robot out of reach");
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
    let message = fleet_driver::scene::load(&path, &[]).expect_err("refused").to_string();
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
    let written = fleet_driver::scene::load(&out.join("scene.ron"), &[]).expect("scene.ron loads");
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
    assert_refused(rules, &trace, &metrics, "a reset longer than it lasted");
}

/// `text` with `fields` (scene fields, comma-terminated) added before its allocation.
fn with_fields(text: &str, fields: &str) -> String {
    text.replacen("allocation:", &format!("{fields} allocation:"), 1)
}

fn summary_of(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary")).expect("json")
}

/// Runs `text` and checks every rule on its trace; returns the run and its trace.
fn checked_run(text: &str, rules: common::Rules) -> (TracedRun, Vec<common::TraceStep>) {
    let run = traced_run(text);
    let trace = common::read_trace(&run.out.join("trace.jsonl"));
    common::check(rules, &trace, &common::read_metrics(&run.out.join("metrics.csv")));
    (run, trace)
}

/// Each assignment in the trace: (robot, human, first step, steps it lasted).
fn assignments(trace: &[common::TraceStep]) -> Vec<(usize, i64, u64, u64)> {
    let mut open: Vec<Option<(i64, u64)>> = vec![None; trace[0].human_of.len()];
    let mut done = Vec::new();
    for step in trace {
        for (i, (slot, &h)) in open.iter_mut().zip(&step.human_of).enumerate() {
            if let Some((g, start)) = *slot
                && g != h
            {
                done.push((i, g, start, step.t - start));
                *slot = None;
            }
            if h >= 0 && slot.is_none() {
                *slot = Some((h, step.t));
            }
        }
    }
    done
}

#[test]
fn a_switching_latency_holds_the_human_who_acts_only_after_it() {
    let c = Case { agent_noise: 1.5, steps: 400, ..case(20, 4, 3, 3, RANDOM) };
    let rules = common::Rules { robots: 20, humans: 4, min_teleop: 3, hard_reset: 3 };
    let (run, trace) = checked_run(&with_fields(&scene_text(&c), "latency: Some(Fixed(2)),"), rules);
    // Every assignment pays the latency: its first two steps the human does not act.
    let finished = assignments(&trace);
    assert!(finished.len() > 30, "{} assignments", finished.len());
    let mut switching = 0;
    for &(i, _, start, length) in &finished {
        assert!(length >= 2, "an assignment ended within its latency");
        for k in 0..2 {
            let mode = &trace[(start + k) as usize].mode[i];
            assert!(mode == "robot" || mode == "idle", "robot {i} at {}: {mode} while switching", start + k);
            assert_eq!(trace[(start + k) as usize].latency[i], 2);
        }
        // Then it acts, for t_T steps at least when it teleoperates.
        let first = &trace[(start + 2) as usize];
        if first.mode[i] == "teleop" {
            assert!(length >= 2 + 3, "a teleoperation left before t_T steps of acting");
        }
        switching += 2;
    }
    // Human time includes the switching; D holds only the acting teleop steps.
    let summary = summary_of(&run.out);
    let in_trace: u64 = trace.iter().map(|s| s.human_of.iter().filter(|h| **h >= 0).count() as u64).sum();
    assert_eq!(summary["human_actions"].as_u64(), Some(in_trace));
    let open_switching = summary["switching_time"].as_u64().expect("switching_time") - switching;
    assert!(open_switching <= 2 * 4, "switching of the assignments still open at the end: {open_switching}");
    let teleop: usize = trace.iter().map(|s| s.mode.iter().filter(|m| *m == "teleop").count()).sum();
    let pairs = fleet_driver::run::human_log::read(&run.out.join("human_data.bin")).expect("log");
    assert_eq!(pairs.len(), teleop);
}

#[test]
fn drawn_latencies_keep_the_rules_and_the_checker_refuses_a_human_acting_early() {
    let c = Case { agent_noise: 1.5, steps: 300, ..case(16, 4, 2, 3, RANDOM) };
    let rules = common::Rules { robots: 16, humans: 4, min_teleop: 2, hard_reset: 3 };
    let text = with_fields(&scene_text(&c), "latency: Some(Uniform((low: 0, high: 4))),");
    let (run, mut trace) = checked_run(&text, rules);
    let drawn: std::collections::BTreeSet<u64> =
        assignments(&trace).iter().map(|&(i, _, start, _)| trace[start as usize].latency[i]).collect();
    assert_eq!(drawn, (0..=4).collect(), "every latency of 0 ..= 4 drawn");
    // A human shown acting on the first step of a latency of 3: refused.
    let (i, _, start, _) = *assignments(&trace)
        .iter()
        .find(|&&(i, _, start, _)| {
            trace[start as usize].latency[i] == 3 && !trace[start as usize].constraint[i]
        })
        .expect("a teleoperation with latency 3");
    trace[start as usize].mode[i] = "teleop".into();
    let metrics = common::read_metrics(&run.out.join("metrics.csv"));
    assert_refused(rules, &trace, &metrics, "a human acting within the latency");
}

const TWO_GROUPS_OF_RESETTERS: &str = "team: Some((groups: [
        (humans: 2, reset_time: Some(Fixed(2))),
        (humans: 2, reset_time: Some(Uniform((low: 6, high: 9)))),
    ])),";

#[test]
fn each_group_of_humans_resets_in_its_own_time() {
    let c = Case { agent_noise: 2.0, steps: 400, ..case(20, 4, 2, 3, RANDOM) };
    let rules = common::Rules { robots: 20, humans: 4, min_teleop: 2, hard_reset: 3 };
    let (run, trace) = checked_run(&with_fields(&scene_text(&c), TWO_GROUPS_OF_RESETTERS), rules);
    let mut lengths = [Vec::new(), Vec::new()];
    for s in &trace {
        for i in 0..20 {
            if s.mode[i] == "reset" {
                lengths[usize::from(s.human_of[i] >= 2)].push(s.reset_length[i]);
            }
        }
    }
    assert!(lengths.iter().all(|l| l.len() > 30), "resets by both groups: {:?}", lengths.map(|l| l.len()));
    assert!(lengths[0].iter().all(|l| *l == 2), "the first group's resets last 2 steps");
    assert!(lengths[1].iter().all(|l| (6..=9).contains(l)), "the second's 6 ..= 9");
    let written = fleet_driver::scene::load(&run.out.join("scene.ron"), &[]).expect("scene.ron loads");
    assert_eq!(written.scene.team, run.resolved.scene.team);
}

#[test]
fn humans_off_shift_or_on_a_break_help_nobody() {
    let c = Case { agent_noise: 1.5, steps: 400, ..case(20, 4, 3, 3, RANDOM) };
    let rules = common::Rules { robots: 20, humans: 4, min_teleop: 3, hard_reset: 3 };
    let team = "team: Some((groups: [
            (humans: 2, shift: Some((on: 60, off: 40))),
            (humans: 2, breaks: Some((start: 0.02, end: 0.1))),
        ])),";
    let (run, mut trace) = checked_run(&with_fields(&scene_text(&c), team), rules);
    let off: Vec<u64> = (0..4).map(|h| trace.iter().filter(|s| !s.available[h]).count() as u64).collect();
    assert_eq!(&off[..2], &[160, 160], "40 of every 100 steps off shift");
    // Breaks: in the long run off start / (start + end) = 1/6 of the time.
    assert!(off[2..].iter().all(|&o| (30..120).contains(&o)), "on a break {off:?} of 400 steps");
    assert_eq!(summary_of(&run.out)["off_duty_time"].as_u64(), Some(off.iter().sum()));
    // Help under way ends when its human goes off duty.
    let left = trace
        .windows(2)
        .filter(|w| (0..20).any(|i| w[0].human_of[i] >= 0 && !w[1].available(w[0].human_of[i])))
        .count();
    assert!(left > 3, "{left} times help ended with a shift or break");
    // A human shown off duty while helping: refused.
    let (k, i) = trace
        .iter()
        .enumerate()
        .find_map(|(k, s)| s.human_of.iter().position(|h| *h >= 0).map(|i| (k, i)))
        .expect("some help");
    let h = trace[k].human_of[i] as usize;
    trace[k].available[h] = false;
    let metrics = common::read_metrics(&run.out.join("metrics.csv"));
    assert_refused(rules, &trace, &metrics, "an off-duty human helping");
}

/// Steps at which a careless human (0 or 1) got a new robot while a careful one (2 or 3) stayed
/// free.
fn careless_chosen_over_careful(trace: &[common::TraceStep]) -> usize {
    trace
        .windows(2)
        .filter(|w| {
            let new =
                |h: i64| (0..w[1].human_of.len()).any(|i| w[1].human_of[i] == h && w[0].human_of[i] != h);
            let free = |h: i64| !w[1].human_of.contains(&h);
            (new(0) || new(1)) && (free(2) || free(3))
        })
        .count()
}

#[test]
fn skilled_first_sends_careful_humans_before_careless_ones() {
    // Few robots ranked per step, so that humans are often free to choose from.
    let c = Case { agent_noise: 1.5, steps: 300, ..case(20, 4, 2, 3, "Random((threshold: 0.95))") };
    let rules = common::Rules { robots: 20, humans: 4, min_teleop: 2, hard_reset: 3 };
    let team = |matching: &str| {
        format!(
            "team: Some((groups: [(humans: 2, teleop: Mistakes(0.5)), (humans: 2)], matching: {matching})),"
        )
    };
    let (_run, skilled) = checked_run(&with_fields(&scene_text(&c), &team("SkilledFirst")), rules);
    assert_eq!(careless_chosen_over_careful(&skilled), 0);
    // The paper's order (humans by index) does send careless humans first.
    let (_run, in_order) = checked_run(&with_fields(&scene_text(&c), &team("InOrder")), rules);
    let count = careless_chosen_over_careful(&in_order);
    assert!(count > 10, "{count}");
}

#[test]
fn a_careless_humans_mistakes_are_what_enters_the_dataset() {
    let c = Case { agent_noise: 1.5, steps: 300, ..case(20, 4, 2, 3, RANDOM) };
    let team = "team: Some((groups: [(humans: 2), (humans: 2, teleop: Mistakes(1.0))])),";
    let run = traced_run(&with_fields(&scene_text(&c), team));
    let expert = run.resolved.scene.environment.expert().expect("navigation has an expert");
    let pairs = fleet_driver::run::human_log::read(&run.out.join("human_data.bin")).expect("log");
    let mut off = [(0usize, 0usize), (0, 0)];
    for p in &pairs {
        let mut want = vec![0.0; p.action.len()];
        expert(&p.observation, &mut want);
        let group = usize::from(p.human >= 2);
        off[group].0 += 1;
        off[group].1 += usize::from(want.iter().zip(&p.action).any(|(a, b)| (a - b).abs() > 1e-4));
    }
    assert!(off[0].0 > 50 && off[1].0 > 50, "{off:?}");
    assert_eq!(off[0].1, 0, "the careful humans give the supervisor's action");
    assert_eq!(off[1].1, off[1].0, "every action of the careless ones is a random one");
}

#[test]
fn a_team_of_one_perfect_group_and_no_latency_is_the_paper_s_fleet() {
    let c = Case { agent_noise: 1.5, steps: 200, ..case(16, 4, 2, 3, RANDOM) };
    let plain = traced_run(&scene_text(&c));
    let text = with_fields(&scene_text(&c), "latency: Some(Fixed(0)), team: Some((groups: [(humans: 4)])),");
    let modelled = traced_run(&text);
    let read = |run: &TracedRun, name: &str| std::fs::read(run.out.join(name)).expect("output");
    assert_eq!(read(&plain, "metrics.csv"), read(&modelled, "metrics.csv"));
    assert_eq!(read(&plain, "human_data.bin"), read(&modelled, "human_data.bin"));
    // The traces differ only by the latency field (all zeros).
    let trace = common::read_trace(&modelled.out.join("trace.jsonl"));
    assert!(trace.iter().all(|s| s.latency.iter().all(|l| *l == 0) && s.available.is_empty()));
    let plain_trace = common::read_trace(&plain.out.join("trace.jsonl"));
    for (a, b) in plain_trace.iter().zip(&trace) {
        assert_eq!((&a.rank, &a.human_of, &a.mode), (&b.rank, &b.human_of, &b.mode));
    }
}

#[test]
fn bad_models_name_their_field_and_line() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("case.ron");
    let base = scene_text(&case(4, 2, 2, 2, RANDOM));
    for (fields, field, words) in [
        ("\nlatency: Some(Uniform((low: 5, high: 2))),", "latency.high", "got 2"),
        ("\nteam: Some((groups: [(humans: 1)])),", "team.groups", "add up to M"),
        ("\nteam: Some((groups: [(humans: 2, teleop: Noise(-1.0))])),", "team.groups[0].teleop", "-1"),
        (
            "\nteam: Some((groups: [(humans: 2, shift: Some((on: 0, off: 3)))])),",
            "team.groups[0].shift.on",
            "at least",
        ),
    ] {
        std::fs::write(&path, with_fields(&base, fields)).expect("write scene");
        let message = fleet_driver::scene::load(&path, &[]).expect_err("refused").to_string();
        assert!(message.contains("case.ron:3:"), "{message}");
        assert!(message.contains(field) && message.contains(words), "{message}");
    }
}

/// A scene without the optional models gives, byte for byte, the outputs it gave before they
/// existed (`tests/fixtures/defaults/`, written by the program as of the commit that added the
/// switching latency and the team, before their changes).
#[test]
fn without_the_optional_models_the_outputs_are_those_of_before_them() {
    let dir = tempfile::tempdir().expect("temp dir");
    common::run_matches_fixture("defaults", dir.path());
}

/// The rules' checker refuses `trace` (it panics); `what` says what was broken.
fn assert_refused(rules: common::Rules, trace: &[common::TraceStep], metrics: &[Vec<String>], what: &str) {
    let result =
        std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| common::check(rules, trace, metrics)));
    assert!(result.is_err(), "the checker accepted {what}");
}
