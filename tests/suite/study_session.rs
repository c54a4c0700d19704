//! A participant's session of the pilot study, in the library: the two conditions in a
//! counterbalanced order on the same workpieces, a held input from outside correcting the robot
//! that is low as eq. 7 says (and an input of 0 correcting nothing), and paint removal that
//! follows the corrections.

use std::path::Path;

use bevy_app::App;
use fleet::schedule::SandingScene;
use fleet_corrective::Corrector;
use fleet_corrective::ExternalInput;
use fleet_corrective::session::{At, Condition, Fast, SessionOutput, SessionPace, run_session};

/// The reduced task of `corrective.rs` with a short session: a warm-up of 20 executions, then 4
/// per condition.
const SESSION: &str = "SandingScene(
    seed: 3,
    task: (sample_rate: 4.0),
    confidence: (mu_c: 0.15, gamma_c: 0.8),
    study: (trials: 1, executions: 60, sampling_iterations: 300),
    protocol: Some((warmup_executions: 20, executions: 4)),
)
";

fn scene() -> SandingScene {
    fleet_framework::scene::parse(Path::new("test.ron"), SESSION).expect("the test scene parses")
}

/// A person who holds the same input all session.
struct Holding(f64);

impl SessionPace for Holding {
    fn before_tick(&mut self, app: &mut App, _: &At) {
        app.world_mut().resource_mut::<ExternalInput>().0 = vec![self.0];
    }
}

fn of(output: &SessionOutput, condition: Condition) -> Vec<&fleet_corrective::session::SessionRound> {
    output.rounds.iter().filter(|r| r.condition == condition).collect()
}

#[test]
fn a_session_runs_both_conditions_on_the_same_workpieces_in_a_counterbalanced_order() {
    let s = scene();
    let first = run_session(App::new(), &s, 0, Corrector::Simulated, &mut Fast);
    let second = run_session(App::new(), &s, 1, Corrector::Simulated, &mut Fast);
    assert_eq!(first.order, [Condition::Serial, Condition::Parallel]);
    assert_eq!(second.order, [Condition::Parallel, Condition::Serial]);
    for output in [&first, &second] {
        let (serial, parallel) = (of(output, Condition::Serial), of(output, Condition::Parallel));
        assert_eq!((serial.len(), parallel.len()), (2, 2), "K = 4 executions of two robots");
        for (a, b) in serial.iter().zip(&parallel) {
            assert_eq!(a.workpieces, b.workpieces, "both conditions sand the same workpieces");
            assert_eq!(
                a.record.total_time, a.record.serial_time,
                "the serial condition runs the serial schedule"
            );
            assert!(b.record.total_time < b.record.serial_time, "the scheduler overlaps the robots");
            assert!(b.record.executed_steps < a.record.executed_steps, "{:?} vs {:?}", b.record, a.record);
            assert!(a.record.paint_removed.is_some_and(|p| (0.0..=1.0).contains(&p)));
        }
        assert!(output.ticks.iter().all(|(_, t)| t.input.is_none()), "the simulated operator has no input");
    }
    assert_ne!(first.rounds[0].workpieces, second.rounds[0].workpieces, "participants sand different pieces");
    // The same participant again: the same session.
    let again = run_session(App::new(), &s, 0, Corrector::Simulated, &mut Fast);
    let summary = |o: &SessionOutput| -> Vec<(usize, usize, usize, Option<f64>)> {
        o.rounds
            .iter()
            .map(|r| {
                (
                    r.record.executed_steps,
                    r.record.corrections,
                    r.record.operator_idle,
                    r.record.paint_removed,
                )
            })
            .collect()
    };
    assert_eq!(summary(&first), summary(&again));
}

#[test]
fn a_held_input_corrects_the_low_robot_as_eq_7_says_and_no_input_corrects_nothing() {
    let s = scene();
    let pressing = run_session(App::new(), &s, 0, Corrector::External, &mut Holding(1.0));
    let model = &pressing.model;
    let mut corrected = 0;
    for (condition, row) in &pressing.ticks {
        assert_eq!(row.input, Some(1.0));
        let low_and_attended = row.attended.filter(|a| row.low.contains(a));
        match (low_and_attended, row.corrected) {
            (Some(robot), Some((r, u, k))) => {
                assert_eq!((r, u), (robot, 1.0), "{condition:?} {row:?}");
                let expected = model.corrections[k].correction(1.0)[1];
                let given = row.force.expect("a force") - row.nominal_force.expect("a nominal force");
                assert!((given - expected).abs() < 1e-9, "force {given} vs eq. 7's {expected} at sample {k}");
                corrected += 1;
            }
            (None, None) => {}
            other => panic!("{condition:?}: {other:?} in {row:?}"),
        }
    }
    assert!(corrected > 10, "only {corrected} corrections");
    let rounds: usize = pressing.rounds.iter().map(|r| r.record.corrections).sum();
    assert_eq!(rounds, corrected, "every corrected tick is counted");

    let idle = run_session(App::new(), &s, 0, Corrector::External, &mut Holding(0.0));
    assert!(idle.ticks.iter().all(|(_, t)| t.corrected.is_none() && t.input == Some(0.0)));
    assert!(idle.rounds.iter().all(|r| r.record.corrections == 0));
    // Pressing harder over the paint removes more of it than the program alone.
    let removed = |o: &SessionOutput| {
        o.rounds.iter().map(|r| r.record.paint_removed.expect("measured")).sum::<f64>()
            / o.rounds.len() as f64
    };
    assert!(removed(&pressing) > removed(&idle), "{} vs {}", removed(&pressing), removed(&idle));
}
