use fleet_framework::Mode;
use fleet_framework::signals::SignalsHeader;

use super::*;

/// Two robots over eight steps, by hand. Robot 0: risk 0.9, 0.8, then a violation at t = 2
/// (risk 0.7), in a constraint state at t = 3 and 4 (the hard reset finishes at 4), a new episode
/// at t = 5 (risk 0.1) that succeeds at t = 6 (0.2), a third from t = 7 (0.3). Robot 1: risk 0.5
/// throughout, its first episode ends at the horizon at t = 3.
fn two_robots() -> SignalsFile {
    let header = SignalsHeader {
        robots: 2,
        min_teleop: 2,
        horizon: 4,
        risk_threshold: 0.5,
        uncertainty_threshold: 0.25,
    };
    let mut records = Vec::new();
    let r0_risk = [0.9, 0.8, 0.7, 0.0, 0.0, 0.1, 0.2, 0.3];
    let r0_step = [0, 1, 2, 3, 3, 0, 1, 0];
    for t in 0..8 {
        let mut a = SignalRecord { risk: r0_risk[t], episode_step: r0_step[t], ..SignalRecord::default() };
        a.violated = t == 2;
        a.constraint = t == 3 || t == 4;
        a.mode = if a.constraint { Mode::Idle } else { Mode::Robot };
        a.hard_reset = t == 4;
        a.success = t == 6;
        a.episode_end = t == 6;
        a.reasons.risk = t == 0;
        // A human on it at t = 1.
        if t == 1 {
            a.mode = Mode::Teleop;
        }
        a.uncertainty = [0.3, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0][t];
        a.disagreement = match t {
            0 => Some(0.5),
            5 => Some(0.05),
            _ => None,
        };
        let mut b = SignalRecord { risk: 0.5, episode_step: (t % 4) as u32, ..SignalRecord::default() };
        b.episode_end = t == 3;
        if t == 0 {
            (b.uncertainty, b.disagreement) = (0.2, Some(0.2));
        }
        records.extend([a, b]);
    }
    SignalsFile { header, steps: 8, records }
}

const TARGETS: Targets = Targets { within: 2, disagree: 0.1 };

#[test]
fn each_signal_is_paired_with_its_outcome_as_the_episodes_decide_it() {
    let s = samples(&two_robots(), TARGETS);
    let risk: Vec<(f32, bool, u32)> = s.risk.iter().map(|s| (s.score, s.outcome, s.episode_step)).collect();
    // Robot 0: at t = 0 the violation is two steps away (not within 2), at 1 and 2 it is; t = 5
    // and 6 end their episode without one; t = 7 is cut off by the run's end. Robot 1: t = 0…6,
    // none (its last step is cut off).
    let mut expected =
        vec![(0.9, false, 0), (0.8, true, 1), (0.7, true, 2), (0.1, false, 0), (0.2, false, 1)];
    expected.extend((0..7).map(|t| (0.5, false, t % 4)));
    assert_eq!(risk, expected);
    // Goal: robot 0's first episode fails, its second succeeds, its third is unfinished; robot
    // 1's first ends at the horizon (a failure), its second is unfinished.
    // On its own: robot 0 at t = 0 (a human at t = 1, inside its window) and t = 1 (teleoperated)
    // are left out; robot 1 ran alone throughout.
    let alone: Vec<(f32, bool)> = s.risk_autonomous.iter().map(|s| (s.score, s.outcome)).collect();
    let mut expected = vec![(0.7, true), (0.1, false), (0.2, false)];
    expected.extend([(0.5, false); 7]);
    assert_eq!(alone, expected);
    let goal: Vec<bool> = s.goal_risk.iter().map(|s| s.outcome).collect();
    assert_eq!(goal, [true, true, true, false, false, true, true, true, true]);
    let unc: Vec<(f32, bool)> = s.uncertainty.iter().map(|s| (s.score, s.outcome)).collect();
    assert_eq!(unc, [(0.3, true), (0.1, false), (0.2, true)]);
    // Risk ≥ 0.5: robot 0 at t = 0, 1, 2; robot 1 at every step (8), two of them at step 0.
    assert_eq!(s.flagged[0], (11, 3));
    assert_eq!(s.ranked_for[0], (1, 1));
    // Uncertainty ≥ 0.25: robot 0 at t = 0.
    assert_eq!(s.flagged[2], (1, 1));
}

#[test]
fn the_reports_numbers_are_those_computed_by_hand() {
    let file = two_robots();
    let s = samples(&file, TARGETS);
    let reports = reports(&s, TARGETS, (0.5, 0.25));
    let risk = &reports[0];
    assert_eq!((risk.signal, risk.samples, risk.positives), ("risk", 12, 2));
    // 0.8 and 0.7 each above 9 of the 10 negatives (all but 0.9).
    assert!((risk.auc.expect("both") - 0.9).abs() < 1e-12, "{risk:?}");
    // The episode step: 1 beats four 0s and ties three 1s (5.5); 2 beats seven, ties two (8).
    assert!((risk.clock_auc.expect("both") - 13.5 / 20.0).abs() < 1e-12);
    // (0.81 + 0.04 + 0.09 + 0.01 + 0.04 + 7 × 0.25) / 12.
    assert!((risk.brier.expect("some") - 2.74 / 12.0).abs() < 1e-6);
    assert!((risk.base_rate_brier.expect("some") - (2.0 / 12.0) * (10.0 / 12.0)).abs() < 1e-12);
    assert_eq!(risk.flagged, Some(Flags { count: 11, at_episode_step_0: Some(3.0 / 11.0) }));
    assert_eq!(risk.ranked_for, Some(Flags { count: 1, at_episode_step_0: Some(1.0) }));
    // Episode step 1: 0.8 (positive) against 0.2 and two 0.5s: AUC 1.
    let step1 = risk.by_episode_step.iter().find(|b| b.from == 1).expect("bin");
    assert_eq!((step1.to, step1.samples, step1.auc), (Some(1), 4, Some(1.0)));
    assert!(!risk.constant);
    assert_eq!((reports[1].signal, reports[1].samples, reports[1].positives), ("risk_autonomous", 10, 1));
    let goal = &reports[2];
    assert!(goal.constant, "every goal risk is 0: no estimate");
    assert_eq!(goal.auc, Some(0.5));
    assert_eq!(goal.flagged, None, "no threshold for goal risk");
    let unc = &reports[3];
    assert_eq!((unc.samples, unc.positives, unc.auc, unc.brier), (3, 2, Some(1.0), None));
}

#[test]
fn a_signals_file_reads_back_and_a_cut_one_or_a_run_without_one_is_refused() {
    let file = two_robots();
    let dir = tempfile::tempdir().expect("temp dir");
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).expect("dir");
    std::fs::write(run.join("metrics.csv"), "t\n").expect("metrics");
    let options = SignalsOptions { dirs: vec![run.clone()], within: None, disagree: DISAGREE, out: None };
    let e = super::run(&options).expect_err("no signals").to_string();
    assert!(e.contains("signals.bin") && e.contains("--signals"), "{e}");

    let mut bytes = file.header.to_bytes().to_vec();
    for r in &file.records {
        r.write(&mut bytes);
    }
    std::fs::write(run.join("signals.bin"), &bytes).expect("signals");
    let read = SignalsFile::read(&run.join("signals.bin")).expect("reads");
    assert_eq!((read.steps, read.records), (8, file.records.clone()));
    let report = super::run(&options).expect("a report");
    assert_eq!(report.runs.len(), 1);
    assert_eq!(report.groups[0].signals[0].positives, 2, "t_T = 2 from the header");
    assert!(run.join("signals.json").is_file());
    assert!(
        markdown(&report).contains("| risk | a violation within 2 steps | 12 |"),
        "{}",
        markdown(&report)
    );

    std::fs::write(run.join("signals.bin"), &bytes[..bytes.len() - 5]).expect("cut");
    let e = SignalsFile::read(&run.join("signals.bin")).err().expect("cut short").to_string();
    assert!(e.contains("cut short"), "{e}");
}
