//! People as some of the humans (`fleet_framework::people`): a scripted person stands in for a
//! browser seat. D holds exactly the actions the people gave, labelled with their human, and
//! none of the steps they left unanswered; a person who is away is never assigned; a person's
//! hard reset lasts t_R steps from their confirmation.

use std::collections::BTreeSet;
use std::path::Path;
use std::sync::{Arc, Mutex};

use fleet_driver::run::{Progress, RunOptions};
use fleet_framework::{InterventionKind, PeopleInput, PeoplePlugin, PersonAnswer, PersonRequest};

use crate::common;

/// An action a person gave: (t, robot, human, action).
type Given = (u64, u32, u32, Vec<f32>);

/// Two seats (humans 0 and 2 of 3). Seat 1 is away for t in 50..100; teleoperation steps with
/// t % 7 == 3 go unanswered; a reset is confirmed only at steps with t % 3 == 0; every action
/// given is recorded as (t, robot, human, action).
#[derive(Clone, Default)]
struct Script {
    given: Arc<Mutex<Vec<Given>>>,
    unanswered: Arc<Mutex<BTreeSet<(u64, u32)>>>,
}

impl PeopleInput for Script {
    fn present(&mut self, t: u64, present: &mut [bool]) {
        present[1] = !(50..100).contains(&t);
    }

    fn exchange(&mut self, t: u64, requests: &[PersonRequest<'_>], answers: &mut Vec<PersonAnswer>) {
        for r in requests {
            assert!(r.seat != 1 || !(50..100).contains(&t), "an away person was asked at t = {t}");
            let answer = match r.kind {
                InterventionKind::Teleop if t % 7 == 3 => {
                    self.unanswered.lock().expect("lock").insert((t, r.robot as u32));
                    PersonAnswer::NoAnswer
                }
                InterventionKind::Teleop => {
                    // Towards the goal as the observation says, a little off: not the supervisor.
                    let action = vec![(0.3 + 0.2 * r.seat as f32).min(1.0), -0.4];
                    self.given.lock().expect("lock").push((
                        t,
                        r.robot as u32,
                        r.human as u32,
                        action.clone(),
                    ));
                    PersonAnswer::Action(action)
                }
                InterventionKind::HardReset if t.is_multiple_of(3) => PersonAnswer::ConfirmReset,
                InterventionKind::HardReset => PersonAnswer::NoAnswer,
            };
            answers.push(answer);
        }
    }
}

#[test]
fn people_answer_for_the_robots_they_hold_and_only_their_answers_are_data() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let resolved = fleet_driver::scene::load(
        &scene,
        &[
            "fleet.robots=12".into(),
            "fleet.humans=3".into(),
            "fleet.steps=300".into(),
            "fleet.hard_reset=4".into(),
            "agent=Expert((noise: 0.8))".into(),
            "allocation=Random((threshold: 0.5))".into(),
        ],
    )
    .expect("scene");
    let script = Script::default();
    let input = script.clone();
    let out = dir.path().join("run");
    let options =
        RunOptions { out: Some(out.clone()), trace: true, progress: Progress::Quiet, ..Default::default() };
    fleet_driver::run::run_with(&resolved, &options, move |app| {
        app.add_plugins(PeoplePlugin::new(vec![0, 2], Box::new(input)));
    })
    .expect("the run");

    let pairs = fleet_driver::run::human_log::read(&out.join("human_data.bin")).expect("log");
    let given = script.given.lock().expect("lock").clone();
    let unanswered = script.unanswered.lock().expect("lock").clone();
    assert!(
        given.len() > 50 && unanswered.len() > 5,
        "{} given, {} unanswered",
        given.len(),
        unanswered.len()
    );
    // The people's pairs are exactly the actions they gave, at those steps, for those robots.
    let by_people: Vec<(u64, u32, u32, Vec<f32>)> =
        pairs.iter().filter(|p| p.human != 1).map(|p| (p.t, p.robot, p.human, p.action.clone())).collect();
    assert_eq!(by_people, given);
    // The supervisor's human gave pairs too, and no unanswered step is in D.
    assert!(pairs.iter().any(|p| p.human == 1));
    assert!(pairs.iter().all(|p| !unanswered.contains(&(p.t, p.robot))));

    let trace = common::read_trace(&out.join("trace.jsonl"));
    let (t_r, mut person_resets) = (4, 0);
    for step in &trace {
        if (50..100).contains(&step.t) {
            assert!(!step.human_of.contains(&2), "t = {}: the away person holds a robot", step.t);
        }
    }
    // A reset by a person: from its first step, it waits for a step with t % 3 == 0, then lasts
    // t_R steps.
    for robot in 0..12 {
        let mut k = 0;
        while k < trace.len() {
            let step = &trace[k];
            let human = step.human_of[robot];
            if step.mode[robot] != "reset"
                || (human != 0 && human != 2)
                || (k > 0 && trace[k - 1].mode[robot] == "reset")
            {
                k += 1;
                continue;
            }
            let start = k;
            while k < trace.len() && trace[k].mode[robot] == "reset" && trace[k].human_of[robot] == human {
                k += 1;
            }
            if k == trace.len() || trace[k].constraint[robot] {
                continue; // cut by the run's end or by a change of human
            }
            let confirm = (trace[start].t..).find(|t| t.is_multiple_of(3)).expect("a step");
            assert_eq!(
                trace[k - 1].t,
                confirm + t_r - 1,
                "robot {robot}'s reset from t = {}",
                trace[start].t
            );
            person_resets += 1;
        }
    }
    assert!(person_resets > 0, "no reset by a person completed");
}

/// Records every request and answers each: the supervisor-like action, or a confirmed reset.
#[derive(Clone, Default)]
struct Recorder {
    asked: Arc<Mutex<Vec<(u64, usize)>>>,
}

impl PeopleInput for Recorder {
    fn present(&mut self, _t: u64, _present: &mut [bool]) {}

    fn exchange(&mut self, t: u64, requests: &[PersonRequest<'_>], answers: &mut Vec<PersonAnswer>) {
        for r in requests {
            self.asked.lock().expect("lock").push((t, r.robot));
            answers.push(match r.kind {
                InterventionKind::Teleop => PersonAnswer::Action(vec![0.5, -0.5]),
                InterventionKind::HardReset => PersonAnswer::ConfirmReset,
            });
        }
    }
}

#[test]
fn a_person_is_asked_only_once_they_have_taken_over_the_robot() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let overrides = [
        "fleet.robots=12",
        "fleet.humans=2",
        "fleet.steps=200",
        "agent=Expert((noise: 1.0))",
        "allocation=Random((threshold: 0.5))",
        "latency=Some(Fixed(3))",
    ];
    let resolved = fleet_driver::scene::load(&scene, &overrides.map(String::from)).expect("scene");
    let recorder = Recorder::default();
    let input = recorder.clone();
    let out = dir.path().join("run");
    let options =
        RunOptions { out: Some(out.clone()), trace: true, progress: Progress::Quiet, ..Default::default() };
    fleet_driver::run::run_with(&resolved, &options, move |app| {
        app.add_plugins(PeoplePlugin::new(vec![0], Box::new(input)));
    })
    .expect("the run");
    let trace = common::read_trace(&out.join("trace.jsonl"));
    let asked = recorder.asked.lock().expect("lock").clone();
    assert!(asked.len() > 30, "{} requests", asked.len());
    for &(t, r) in &asked {
        let step = &trace[t as usize];
        assert_eq!(step.human_of[r], 0, "t = {t}: the person was asked about a robot they do not hold");
        assert!(
            matches!(step.mode[r].as_str(), "teleop" | "reset"),
            "t = {t}: asked while taking over robot {r}"
        );
    }
    // The person did hold robots while taking them over, and was not asked then.
    let switching =
        trace.iter().filter(|s| (0..12).any(|r| s.human_of[r] == 0 && s.mode[r] == "robot")).count();
    assert!(switching > 10, "{switching} steps of the person taking over a robot");
}
