//! The paper's experimental protocol (Hoque et al. §6 and its benchmark code): Random as its
//! baseline, C.U.R.'s warmup, and idle and waiting time by the paper's definitions, each checked
//! on a run's trace.

use crate::common;

use std::path::Path;

use fleet_driver::run::{Progress, RunOptions};

const N: usize = 30;
const M: usize = 5;
const STEPS: u64 = 600;

fn run(dir: &Path, name: &str, agent: &str, allocation: &str) -> (Vec<common::TraceStep>, serde_json::Value) {
    run_for(dir, name, STEPS, agent, allocation)
}

fn run_for(
    dir: &Path,
    name: &str,
    steps: u64,
    agent: &str,
    allocation: &str,
) -> (Vec<common::TraceStep>, serde_json::Value) {
    let path = dir.join(format!("{name}.ron"));
    let text = format!(
        "Scene(seed: 4, fleet: (robots: {N}, humans: {M}, min_teleop: 5, hard_reset: 5, steps: {steps}),
         environment: Navigation(()), agent: {agent}, allocation: {allocation})"
    );
    std::fs::write(&path, text).expect("write scene");
    let resolved = fleet_driver::scene::load(&path, &[]).expect("valid scene");
    let out = dir.join(name);
    let options =
        RunOptions { out: Some(out.clone()), trace: true, progress: Progress::Quiet, ..Default::default() };
    fleet_driver::run::run(&resolved, &options).expect("run");
    let trace = common::read_trace(&out.join("trace.jsonl"));
    common::check(rules(), &trace, &common::read_metrics(&out.join("metrics.csv")));
    let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary");
    (trace, serde_json::from_str(&summary).expect("json"))
}

fn rules() -> common::Rules {
    common::Rules { robots: N, humans: M, min_teleop: 5, hard_reset: 5 }
}

/// How often the first robot Random serves among the unheld ones is a violator, against how often
/// a uniform order would make it one: (observed, expected, binomial variance), over the steps
/// with at least one violator and one robot served.
fn first_served_violators(trace: &[common::TraceStep]) -> (f64, f64, f64) {
    let held = common::held_per_step(rules(), trace);
    let (mut observed, mut expected, mut variance) = (0.0, 0.0, 0.0);
    for (step, held) in trace.iter().zip(&held) {
        let unheld: Vec<usize> = (0..N).filter(|&i| !held[i]).collect();
        let violators = unheld.iter().filter(|&&i| step.constraint[i]).count();
        let Some(&first) = step.rank.first() else { continue };
        if violators == 0 {
            continue;
        }
        assert!(!held[first], "t={}: Random ranks a held robot", step.t);
        let p = violators as f64 / unheld.len() as f64;
        observed += f64::from(u8::from(step.constraint[first]));
        expected += p;
        variance += p * (1.0 - p);
    }
    (observed, expected, variance)
}

/// The paper's Random: the busy humans each step are drawn around budget / T, and the robots they
/// go to are drawn uniformly among those the rules do not hold, violators not first.
#[test]
fn random_serves_violators_in_no_special_order_and_spends_its_budget() {
    let dir = tempfile::tempdir().expect("temp dir");
    let budget = 0.5 * (M as f64) * STEPS as f64;
    let agent = "Expert((noise: 2.0))";
    let (trace, summary) =
        run(dir.path(), "random", agent, &format!("BudgetRandom((budget: {budget}, std: 0.05))"));
    let (observed, expected, variance) = first_served_violators(&trace);
    assert!(expected > 30.0, "the run needs steps with violators to test anything: {expected}");
    assert!(
        (observed - expected).abs() <= 4.0 * variance.sqrt() + 1.0,
        "violators served first {observed} times, {expected:.1} expected of a uniform order (sd {:.1})",
        variance.sqrt()
    );
    let spent = summary["human_actions"].as_f64().expect("human actions");
    let mean_busy = spent / STEPS as f64;
    let target = budget / STEPS as f64;
    assert!((mean_busy - target).abs() <= 0.05 * target, "mean busy humans {mean_busy}, budget / T {target}");

    // A budget far below std · M (5% of M·T, a mean of 0.25 human against a std of 0.25): the
    // rounded, clipped draws would spend several times the budget without the pacing.
    let small = 0.05 * (M as f64) * STEPS as f64;
    let (_, summary) =
        run(dir.path(), "small-random", agent, &format!("BudgetRandom((budget: {small}, std: 0.05))"));
    let spent = summary["human_actions"].as_f64().expect("human actions");
    assert!((spent - small).abs() <= 0.05 * small, "budget {small}: {spent} human actions");
    // Navigation's matched budget at the paper's scale is 1.1% of M·T: a mean of 0.055 human here,
    // a human drawn once in twenty steps or so, and each draw held t_T = 5 steps.
    let steps = 6_000;
    let tiny = (M as u64 * steps) as f64 * 11.0 / 1_000.0;
    let (_, summary) = run_for(
        dir.path(),
        "tiny-random",
        steps,
        agent,
        &format!("BudgetRandom((budget: {tiny}, std: 0.1))"),
    );
    let spent = summary["human_actions"].as_f64().expect("human actions");
    assert!((spent - tiny).abs() <= 0.05 * tiny, "budget {tiny}: {spent} human actions");

    // The statistic tells the two orders apart: violators first always serves one first.
    let (trace, _) = run(
        dir.path(),
        "c-random",
        agent,
        &format!("BudgetRandom((budget: {budget}, std: 0.05, violators_first: true))"),
    );
    let (observed, expected, variance) = first_served_violators(&trace);
    assert!(
        observed > expected + 4.0 * variance.sqrt(),
        "C-prioritized Random serves violators first: {observed} against {expected:.1} of a uniform order"
    );
}

/// During C.U.R.'s warmup violators get zero priority: none gets a new human, even when its
/// uncertainty is as high as any robot's. A robot that violates while teleoperated keeps its
/// human for the reset. After the warmup, violators are served.
#[test]
fn during_the_warmup_no_violator_gets_a_new_human() {
    let dir = tempfile::tempdir().expect("temp dir");
    let warmup = 300;
    let (trace, _) = run(
        dir.path(),
        "warmup",
        "Expert((noise: 2.0, uncertainty: 0.3, risk: 0.9))",
        &format!("Cur((order: \"CUR\", uncertainty_threshold: 0.05, risk_threshold: 0.5, warmup: {warmup}))"),
    );
    let (mut waiting, mut served_after) = (0, 0);
    for pair in trace.windows(2) {
        let (before, step) = (&pair[0], &pair[1]);
        for i in 0..N {
            if !step.constraint[i] {
                continue;
            }
            let new_human = step.human_of[i] >= 0 && step.human_of[i] != before.human_of[i];
            if step.t < warmup {
                assert!(!new_human, "t={}: violator {i} got a new human during the warmup", step.t);
                waiting += usize::from(step.human_of[i] < 0);
            } else {
                served_after += usize::from(new_human);
            }
        }
    }
    assert!(waiting > 100, "violators wait during the warmup: {waiting} robot-steps");
    assert!(served_after > 0, "after the warmup violators get humans");
}

/// Idle time counts every robot-step in a constraint state (waiting or being reset), waiting time
/// only those with no human; `common::check` compares both columns with the trace's modes.
#[test]
fn idle_time_includes_resets_and_waiting_time_does_not() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (trace, summary) = run(dir.path(), "idle", "Expert((noise: 2.0))", "BehaviorCloning");
    let count = |mode: &str| trace.iter().flat_map(|s| &s.mode).filter(|m| *m == mode).count() as u64;
    let (idle, reset) = (count("idle"), count("reset"));
    assert!(idle > 0 && reset > 0, "the run has waiting ({idle}) and reset ({reset}) steps");
    assert_eq!(summary["idle_time"].as_u64(), Some(idle + reset));
    assert_eq!(summary["waiting_time"].as_u64(), Some(idle));
}
