//! A participant's session of the pilot study, in the library: the two conditions in a
//! counterbalanced order on the same workpieces, a held input from outside correcting the robot
//! that is low as eq. 7 says (and an input of 0 correcting nothing), and paint removal that
//! follows the corrections.

use std::path::Path;

use bevy_app::App;
use fleet_corrective::Corrector;
use fleet_corrective::ExternalInput;
use fleet_corrective::session::{At, Condition, Fast, SessionOutput, SessionPace, run_session};
use fleet_schedule::SandingScene;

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

#[test]
fn a_simulated_session_from_the_command_line_is_byte_identical_and_compare_refuses_mixed_folders() {
    let dir = tempfile::tempdir().expect("temp dir");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let run =
        |out: &Path, participant: &str| {
            let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"));
            c.args(["schedule", &root.join("scenes/sanding_study.ron").display().to_string(), "--quiet"])
                .args(["--participant", participant, "--out", &out.display().to_string()]);
            for set in super::operator::SMALL_SESSION {
                c.args(["--set", set]);
            }
            let output = c.output().expect("fleet runs");
            assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
            String::from_utf8_lossy(&output.stdout).into_owned()
        };
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    let line = run(&a, "3");
    assert!(
        line.contains("participant 3 — parallel"),
        "participant 3 starts with the parallel condition: {line}"
    );
    run(&b, "3");
    for file in ["scene.ron", "session.json", "rounds.csv", "schedules.json", "ticks.csv"] {
        let read = |d: &Path| std::fs::read(d.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(read(&a), read(&b), "{file} differs between two runs of the same session");
    }
    assert!(!a.join("clock.json").exists(), "a simulated session has no wall clock");
    let rounds = std::fs::read_to_string(a.join("rounds.csv")).expect("rounds.csv");
    assert_eq!(rounds.lines().next(), Some(fleet_schedule::session::ROUNDS_HEADER));
    assert_eq!(rounds.lines().count(), 3, "a round per condition: {rounds}");

    // A session beside a folder that is none, and one participant twice, are refused.
    let compare = |dirs: &[&Path]| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"));
        c.arg("compare").args(dirs).args(["--out", &dir.path().join("report").display().to_string()]);
        c.output().expect("fleet runs")
    };
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let mixed = compare(&[&a, &empty]);
    assert!(!mixed.status.success());
    assert!(String::from_utf8_lossy(&mixed.stderr).contains("not a participant's session"));
    let twice = compare(&[&a, &b]);
    assert!(!twice.status.success());
    assert!(String::from_utf8_lossy(&twice.stderr).contains("participant 3 appears twice"));
    // Flags that do not apply to sessions are refused by name, not ignored.
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"));
    c.arg("compare").arg(&a).args(["--metric", "successes", "--at", "3"]);
    let flags = c.output().expect("fleet runs");
    assert!(!flags.status.success());
    assert!(
        String::from_utf8_lossy(&flags.stderr).contains("--metric, --at do not apply to session folders"),
        "{}",
        String::from_utf8_lossy(&flags.stderr)
    );
    assert!(!dir.path().join("report/study.json").exists(), "nothing is written for a refused comparison");
}

/// A person whose input follows the tick (0, 0.9, −0.4, 0.6, …), noting the rounds it was asked
/// to feed (by their place in the session).
#[derive(Default)]
struct Pattern {
    fed_rounds: std::collections::BTreeSet<usize>,
}

impl SessionPace for Pattern {
    fn before_tick(&mut self, app: &mut App, at: &At) {
        self.fed_rounds.insert(at.position * at.rounds + at.round);
        let tick = app.world().resource::<fleet_corrective::Round>().tick;
        app.world_mut().resource_mut::<ExternalInput>().0 = vec![[0.0, 0.9, -0.4, 0.6][tick % 4]];
    }
}

/// [`Pattern`], and the session stops after `rounds` rounds as a killed process would.
struct StopAfter(Pattern, usize);

impl SessionPace for StopAfter {
    fn before_tick(&mut self, app: &mut App, at: &At) {
        self.0.before_tick(app, at);
    }
    fn round_finished(&mut self, output: &SessionOutput) -> std::ops::ControlFlow<()> {
        match output.rounds.len() >= self.1 {
            true => std::ops::ControlFlow::Break(()),
            false => std::ops::ControlFlow::Continue(()),
        }
    }
}

const SESSION_FILES: [&str; 5] = ["scene.ron", "session.json", "rounds.csv", "schedules.json", "ticks.csv"];

#[test]
fn an_interrupted_session_with_a_person_resumes_from_the_recorded_inputs_to_the_same_files() {
    use fleet_schedule::session::{Begin, Operated, Recording, SessionRecord};
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("session.ron");
    std::fs::write(&path, SESSION).expect("scene written");
    let resolved = fleet_schedule::load(&path, &[]).expect("the scene loads");
    let session = |out: &Path, begin: Begin, pace: &mut dyn FnMut(&mut SessionRecord) -> SessionOutput| {
        let mut record = SessionRecord::begin(&resolved, out, 1, begin, false)?;
        let output = pace(&mut record);
        record.finish(&resolved, &output, Operated::Person, &[])
    };
    let person = |pace: &mut dyn SessionPace, record: &mut SessionRecord| {
        struct Dyn<'a>(&'a mut dyn SessionPace);
        impl SessionPace for Dyn<'_> {
            fn before_tick(&mut self, app: &mut App, at: &At) {
                self.0.before_tick(app, at)
            }
            fn round_finished(&mut self, output: &SessionOutput) -> std::ops::ControlFlow<()> {
                self.0.round_finished(output)
            }
        }
        run_session(
            App::new(),
            &resolved.scene,
            1,
            Corrector::External,
            &mut Recording::new(Dyn(pace), record),
        )
    };

    // The session never interrupted.
    let whole = dir.path().join("whole");
    session(&whole, Begin::New { force: false }, &mut |r| person(&mut Pattern::default(), r))
        .expect("written");
    let rounds = std::fs::read_to_string(whole.join("rounds.csv")).expect("rounds.csv");
    let corrections_in_first: usize = rounds
        .lines()
        .nth(1)
        .expect("a first round")
        .split(',')
        .nth(7)
        .expect("corrections")
        .parse()
        .expect("a count");
    assert!(corrections_in_first > 0, "the person's inputs corrected the first round: {rounds}");

    // The same session stopped after its first round, with a second round begun (ticks written,
    // its line in rounds.csv cut short) as a kill could leave it.
    let cut = dir.path().join("cut");
    let stopped =
        session(&cut, Begin::New { force: false }, &mut |r| person(&mut StopAfter(Pattern::default(), 1), r));
    assert!(stopped.is_ok(), "a session stopped by its pace ends without an error of its own");
    let incomplete = dir.path().join("cut.incomplete");
    // `finish` renamed it: put it back as an interrupted session (no session.json) with a torn
    // second round.
    std::fs::rename(&cut, &incomplete).expect("back to .incomplete");
    std::fs::remove_file(incomplete.join("session.json")).expect("no session.json yet");
    let mut ticks =
        std::fs::OpenOptions::new().append(true).open(incomplete.join("ticks.csv")).expect("ticks");
    std::io::Write::write_all(&mut ticks, b"serial,99,0,0,0,1,0,1,4,20.0,21.0,1.0 1.0\nserial,99,1,0,")
        .expect("torn");
    let mut rounds =
        std::fs::OpenOptions::new().append(true).open(incomplete.join("rounds.csv")).expect("rounds");
    std::io::Write::write_all(&mut rounds, b"1,serial,1,0,211.9").expect("torn");

    // Resumed with a person whose inputs differ from the recorded ones in the replayed round: the
    // replay uses the record, and the live rounds this person's.
    let mut later = Pattern::default();
    session(&cut, Begin::Resume, &mut |r| person(&mut later, r)).expect("resumed");
    assert!(!later.fed_rounds.contains(&0), "the first round was replayed, not fed: {:?}", later.fed_rounds);
    assert!(later.fed_rounds.contains(&1));
    for file in SESSION_FILES {
        let read = |d: &Path| std::fs::read(d.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(read(&whole), read(&cut), "{file}: the resumed session differs from the whole one");
    }
    assert!(!incomplete.exists());
}

#[test]
fn a_replay_that_differs_from_the_record_is_refused_and_the_record_kept() {
    use fleet_schedule::session::{Begin, Operated, Recording, SessionRecord};
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("session.ron");
    std::fs::write(&path, SESSION).expect("scene written");
    let resolved = fleet_schedule::load(&path, &[]).expect("the scene loads");
    let out = dir.path().join("p");
    let mut record =
        SessionRecord::begin(&resolved, &out, 1, Begin::New { force: false }, false).expect("begun");
    let output = run_session(
        App::new(),
        &resolved.scene,
        1,
        Corrector::External,
        &mut Recording::new(StopAfter(Pattern::default(), 1), &mut record),
    );
    drop(output);
    drop(record);
    let incomplete = dir.path().join("p.incomplete");
    // One recorded input changed where it corrected: the replay corrects otherwise.
    let ticks = std::fs::read_to_string(incomplete.join("ticks.csv")).expect("ticks.csv");
    let changed: String = ticks
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            match f.get(5) {
                Some(&"0.9") if !f[6].is_empty() => {
                    format!("{},0.1,{}\n", f[..5].join(","), f[6..].join(","))
                }
                _ => format!("{l}\n"),
            }
        })
        .collect();
    assert_ne!(changed, ticks, "a correction with 0.9 is on record");
    std::fs::write(incomplete.join("ticks.csv"), &changed).expect("written");
    let before: Vec<Vec<u8>> = ["rounds.csv", "ticks.csv", "schedules.json"]
        .iter()
        .map(|f| std::fs::read(incomplete.join(f)).expect("a file of the record"))
        .collect();
    let mut record = SessionRecord::begin(&resolved, &out, 1, Begin::Resume, false).expect("begun");
    let output = run_session(
        App::new(),
        &resolved.scene,
        1,
        Corrector::External,
        &mut Recording::new(Pattern::default(), &mut record),
    );
    assert_eq!(output.rounds.len(), 1, "the session stops at the round that replays otherwise");
    let error = record.finish(&resolved, &output, Operated::Person, &[]).expect_err("refused").to_string();
    assert!(error.contains("round 1 replays otherwise than on record"), "{error}");
    assert!(error.contains("ticks.csv"), "{error}");
    let after: Vec<Vec<u8>> = ["rounds.csv", "ticks.csv", "schedules.json"]
        .iter()
        .map(|f| std::fs::read(incomplete.join(f)).expect("a file of the record"))
        .collect();
    assert_eq!(before, after, "the record is left as it was");
    assert!(!out.exists());
}

#[test]
fn a_session_killed_at_round_3_resumes_from_the_command_line_to_the_rows_of_one_never_killed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/sanding_study.ron");
    let fleet = |args: &[&str], failpoint: Option<&str>| {
        let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"));
        c.args(["schedule", &scene.display().to_string(), "--quiet", "--participant", "1"]).args(args);
        for set in ["protocol.warmup_executions=20", "protocol.executions=4", "study.sampling_iterations=300"]
        {
            c.args(["--set", set]);
        }
        if let Some(f) = failpoint {
            c.env("FLEET_FAILPOINT", f);
        }
        c.output().expect("fleet runs")
    };
    let (whole, killed) = (dir.path().join("whole"), dir.path().join("killed"));
    assert!(fleet(&["--out", &whole.display().to_string()], None).status.success());
    let crash = fleet(&["--out", &killed.display().to_string()], Some("session-round:3"));
    assert!(!crash.status.success(), "the process was killed after its third round");
    let incomplete = dir.path().join("killed.incomplete");
    let rounds =
        std::fs::read_to_string(incomplete.join("rounds.csv")).expect("the finished rounds are on disk");
    assert_eq!(rounds.lines().count(), 4, "the header and three rounds: {rounds}");
    // Started again without --resume: refused, and the record kept.
    let again = fleet(&["--out", &killed.display().to_string()], None);
    assert!(!again.status.success());
    let said = String::from_utf8_lossy(&again.stderr);
    assert!(
        said.contains("an interrupted session is here (3 rounds finished)") && said.contains("--resume"),
        "{said}"
    );
    assert_eq!(std::fs::read_to_string(incomplete.join("rounds.csv")).expect("rounds.csv"), rounds);
    let resumed = fleet(&["--resume", &incomplete.display().to_string()], None);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    for file in SESSION_FILES {
        let read = |d: &Path| std::fs::read(d.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(read(&whole), read(&killed), "{file}: the resumed session differs from the whole one");
    }
    let done = fleet(&["--resume", &killed.display().to_string()], None);
    assert!(
        String::from_utf8_lossy(&done.stderr).contains("the session is complete: there is nothing to resume")
    );
}

#[test]
fn three_kinds_of_simulated_participant_operate_as_named_and_compare_sets_them_against_each_other() {
    let dir = tempfile::tempdir().expect("temp dir");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let kinds = ["Good", "Careless", "Absent"];
    for kind in kinds {
        for participant in ["0", "1", "2"] {
            let out = dir.path().join(kind).join(format!("p{participant}"));
            let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"));
            c.args(["schedule", &root.join("scenes/sanding_study.ron").display().to_string(), "--quiet"])
                .args(["--participant", participant, "--out", &out.display().to_string()])
                .args(["--set", &format!("protocol.simulated_participant={kind}")]);
            for set in super::operator::SMALL_SESSION {
                c.args(["--set", set]);
            }
            let output = c.output().expect("fleet runs");
            assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
        }
    }
    let session = |kind: &str, p: usize| -> serde_json::Value {
        let path = dir.path().join(kind).join(format!("p{p}/session.json"));
        serde_json::from_str(&std::fs::read_to_string(path).expect("session.json")).expect("JSON")
    };
    let inputs = |kind: &str, p: usize| -> Vec<String> {
        let text =
            std::fs::read_to_string(dir.path().join(kind).join(format!("p{p}/ticks.csv"))).expect("ticks");
        text.lines().skip(1).map(|l| l.split(',').nth(5).unwrap_or("").to_owned()).collect()
    };
    let corrections = |kind: &str, p: usize| {
        session(kind, p)["conditions"]["serial"]["corrections"].as_u64().expect("a count")
    };
    for p in 0..3 {
        assert_eq!(session("Good", p)["simulated_participant"], "good");
        assert_eq!(session("Careless", p)["simulated_participant"], "careless");
        // The good participant is the study's simulated operator: no input of its own is logged.
        assert!(inputs("Good", p).iter().all(String::is_empty));
        assert!(corrections("Good", p) > 0);
        // The absent one holds 0 and corrects nothing.
        assert!(inputs("Absent", p).iter().all(|u| u == "0"), "absent inputs");
        assert_eq!(corrections("Absent", p), 0);
        // The careless one holds inputs of both signs, and corrects.
        let careless: Vec<f64> = inputs("Careless", p).iter().map(|u| u.parse().expect("a number")).collect();
        assert!(careless.iter().any(|u| *u > 0.1) && careless.iter().any(|u| *u < -0.1));
        assert!(corrections("Careless", p) > 0);
    }
    // Two careless sessions of the same participant are the same (its hands are seeded).
    let again = dir.path().join("again");
    let mut c = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"));
    c.args(["schedule", &root.join("scenes/sanding_study.ron").display().to_string(), "--quiet"])
        .args(["--participant", "1", "--out", &again.display().to_string()])
        .args(["--set", "protocol.simulated_participant=Careless"]);
    for set in super::operator::SMALL_SESSION {
        c.args(["--set", set]);
    }
    assert!(c.output().expect("fleet runs").status.success());
    assert_eq!(
        std::fs::read(again.join("ticks.csv")).expect("ticks"),
        std::fs::read(dir.path().join("Careless/p1/ticks.csv")).expect("ticks")
    );

    // The report: each operator's paired test, and the operators against each other, paired by
    // participant, checked against a computation of its own from session.json.
    let report_dir = dir.path().join("report");
    let output = std::process::Command::new(env!("CARGO_BIN_EXE_fleet"))
        .arg("compare")
        .args(kinds.map(|k| dir.path().join(k)))
        .args(["--out", &report_dir.display().to_string()])
        .output()
        .expect("compare");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(report_dir.join("study.json")).expect("study.json"))
            .expect("JSON");
    let operators: Vec<&str> = report["operators"]
        .as_array()
        .expect("operators")
        .iter()
        .map(|o| o["operator"].as_str().unwrap_or(""))
        .collect();
    assert_eq!(operators, ["good", "careless", "absent"]);
    let between = report["between"].as_array().expect("between");
    assert_eq!(between.len(), 3 * fleet_studies::compare::paired::MEASURES.len(), "three pairs of operators");
    let row = between
        .iter()
        .find(|b| b["a"] == "good" && b["b"] == "careless" && b["test"]["measure"] == "paint_removed")
        .expect("good against careless on paint removed");
    let mean_of = |kind: &str, p: usize| {
        let c = &session(kind, p)["conditions"];
        let v = |c: &serde_json::Value| c["paint_removed"].as_f64().expect("a share");
        (v(&c["serial"]) + v(&c["parallel"])) / 2.0
    };
    let d: Vec<f64> = (0..3).map(|p| mean_of("Careless", p) - mean_of("Good", p)).collect();
    let mean = d.iter().sum::<f64>() / 3.0;
    let got = row["test"]["mean_difference"].as_f64().expect("a difference");
    // session.json rounds its totals to four decimals; the report reads rounds.csv's rounds.
    assert!((got - mean).abs() < 1e-3, "{got} vs {mean}");
    assert_eq!(row["test"]["n"], 3);
    let md = std::fs::read_to_string(report_dir.join("study.md")).expect("study.md");
    assert!(md.starts_with("# Sessions by operator: good, careless, absent"), "{md}");
    assert!(md.contains("## Paired comparison: parallel (scheduled) − serial — operator `absent`"), "{md}");
}
