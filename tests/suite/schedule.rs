//! `fleet schedule` and the corrective shared-autonomy study: the study's shape (Fig. 5 of the
//! paper) on a reduced study, the no-overlap guarantee of the margin check, and the command's
//! outputs, determinism and rejection of bad scenes.
//!
//! The study here is smaller than the scene's (one trial of 60 executions, 300 samples per
//! schedule, the task sampled at 4 Hz) so it runs in seconds in debug builds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fleet_corrective::demonstrations::{Workpiece, demonstrations};
use fleet_corrective::execution::{OperatorModel, execute_pair};
use fleet_corrective::schedule::{Execution, Schedule, ScheduleSource};
use fleet_corrective::warping::TaskModel;
use fleet_framework::rng::stream;
use fleet_schedule::{ITERATIONS_HEADER, ResolvedSandingScene, SandingScene, study};

const SMALL: &str = "SandingScene(
    seed: 3,
    task: (sample_rate: 4.0),
    confidence: (mu_c: 0.15, gamma_c: 0.8),
    study: (trials: 1, executions: 60, sampling_iterations: 300),
)
";

fn fleet(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fleet")).args(args).current_dir(cwd).output().expect("fleet runs")
}

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write scene");
    path
}

#[test]
fn the_study_shortens_the_task_and_learns_the_ground_truth() {
    let scene: SandingScene =
        fleet_framework::scene::parse(Path::new("small.ron"), SMALL).expect("the test scene parses");
    let resolved = ResolvedSandingScene { scene, path: PathBuf::from("small.ron") };
    let out = study(&resolved, |_, _| {});
    let pairs = &out.trials[0].pairs;
    let (first, last) = (pairs.first().expect("pairs"), pairs.last().expect("pairs"));
    assert!(
        last.total_time < 0.85 * first.total_time,
        "task length {} → {}",
        first.total_time,
        last.total_time
    );
    assert!(first.high_confidence_fraction < 0.2, "{}", first.high_confidence_fraction);
    assert!(
        (last.high_confidence_fraction - out.ground_truth).abs() < 0.04,
        "high confidence {} vs ground truth {}",
        last.high_confidence_fraction,
        out.ground_truth
    );
    // The kept schedules meet every constraint of eq. 20.
    for p in pairs.iter().filter(|p| p.source != ScheduleSource::Serial) {
        if let Some((schedule, conf)) = &p.schedule {
            assert!(schedule.is_feasible(&out.model, conf));
        }
    }
}

/// A pair of the reduced study (trial 0, pair 7) whose schedule passed a margin check that read
/// the low-confidence regions off the grid t_n, and whose execution overlapped: the schedule, the
/// confidence it was made for, the two workpieces and the position of the operator's random
/// stream, replayed. Robot 0's last reference sample is low confidence and lasts less than Δt_s
/// between two grid steps, while robot 1 is in its first low-confidence region.
#[test]
fn a_pair_that_overlapped_replays_and_its_schedule_is_rejected() {
    let fixture: serde_json::Value =
        serde_json::from_str(include_str!("../fixtures/overlapping-pair.json")).expect("fixture");
    let scene: SandingScene =
        fleet_framework::scene::parse(Path::new("small.ron"), SMALL).expect("the test scene parses");
    let demos = demonstrations(&scene.task, &mut stream(scene.seed, "demonstrations"));
    let m = &scene.model;
    let model = TaskModel::learn(&demos, &m.weights, m.smoothing, m.correction_scale);
    let floats = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
    };
    let conf: Vec<bool> =
        fixture["conf"].as_array().expect("conf").iter().map(|c| c.as_bool().expect("bool")).collect();
    assert_eq!(conf.len(), model.len());
    let schedule = Schedule {
        offsets: floats(&fixture["offsets"]),
        executions: fixture["gradients"]
            .as_array()
            .expect("gradients")
            .iter()
            .map(|g| Execution::new(floats(g)))
            .collect(),
    };
    let workpieces: Vec<Workpiece> = fixture["painted"]
        .as_array()
        .expect("painted")
        .iter()
        .map(|p| Workpiece {
            painted: serde_json::from_value(p.clone()).expect("sections"),
            variable_passes: scene.task.variable_passes,
            pass_length: scene.task.pass_length,
        })
        .collect();
    let mut rng = stream(scene.seed, "corrective-operator-0");
    rng.set_word_pos(fixture["operator_word_pos"].as_str().expect("word pos").parse().expect("u128"));
    let operator = OperatorModel { error_rate: scene.study.error_rate };
    let outcome = execute_pair(&schedule, &model, &conf, &workpieces, operator, &mut rng);

    let regions = schedule.low_confidence_regions(&model, &conf);
    println!("regions as the margin check computes them (robot, start, end):");
    for r in &regions {
        println!("  {} [{:.3}, {:.3})", r.robot, r.start, r.end);
    }
    let overlapping: Vec<(usize, f64, f64)> = outcome.low_steps[0]
        .iter()
        .filter_map(|&(n, t0)| {
            outcome.low_steps[1].iter().find(|&&(m, _)| m == n).map(|&(_, t1)| (n, t0, t1))
        })
        .collect();
    println!("overlapping steps as executed (step, t_0, t_1): {overlapping:?}");
    assert_eq!(outcome.overlaps, overlapping.len());
    assert!(!overlapping.is_empty(), "the replay overlaps");
    // Every step a robot was low lies in one of its regions: the check and the execution agree on
    // where the robots need the operator.
    for (robot, steps) in outcome.low_steps.iter().enumerate() {
        for &(n, t) in steps {
            assert!(
                regions.iter().any(|r| r.robot == robot && r.start <= t && t < r.end),
                "robot {robot} low at step {n} (t = {t}) outside its regions"
            );
        }
    }
    // Why a grid-sampled check accepted it: robot 0's region at the overlap contains no grid step,
    // so on the grid the two robots are never low together.
    for &(n, t0, _) in &overlapping {
        let region = regions.iter().find(|r| r.robot == 0 && r.start <= t0 && t0 < r.end).expect("region");
        assert_eq!(region.start.ceil(), region.end.ceil(), "step {n}: {region:?} holds a grid step");
    }
    assert!(schedule.low_confidence_timeline(&model, &conf, 1).is_ok(), "the grid sees no overlap");
    // In continuous time the regions intersect, and the margin check rejects the schedule.
    assert!(regions.windows(2).any(|w| w[0].robot != w[1].robot && w[1].start < w[0].end));
    assert!(!schedule.is_feasible(&model, &conf));
}

/// The guarantee of §II-D/E: no step at which both robots are low confidence in any execution of
/// a schedule that passed SUFFICIENT_MARGINS, whatever the operator's corrections do.
#[test]
fn schedules_that_passed_the_margin_check_never_overlap() {
    let scene: SandingScene =
        fleet_framework::scene::parse(Path::new("small.ron"), SMALL).expect("the test scene parses");
    let resolved = ResolvedSandingScene { scene, path: PathBuf::from("small.ron") };
    let out = study(&resolved, |_, _| {});
    let pairs = &out.trials[0].pairs;
    let checked: Vec<_> = pairs.iter().filter(|p| p.source != ScheduleSource::Serial).collect();
    assert!(checked.len() > pairs.len() / 2, "{} of {}", checked.len(), pairs.len());
    for (k, p) in pairs.iter().enumerate() {
        assert_eq!(p.overlaps, 0, "pair {k} ({:?}) overlapped", p.source);
    }
}

#[test]
fn schedule_writes_its_outputs_and_is_reproducible() {
    let dir = tempfile::tempdir().expect("temp dir");
    let tiny =
        SMALL.replace("executions: 60, sampling_iterations: 300", "executions: 6, sampling_iterations: 50");
    write(dir.path(), "tiny.ron", &tiny);
    let out = fleet(&["schedule", "tiny.ron"], dir.path());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.path().join("runs/tiny-3");
    for file in ["scene.ron", "iterations.csv", "summary.json", "study.svg", "study.png"] {
        assert!(run.join(file).is_file(), "{file} missing");
    }
    assert!(!dir.path().join("runs/tiny-3.incomplete").exists());
    let csv = std::fs::read_to_string(run.join("iterations.csv")).expect("csv");
    assert_eq!(csv.lines().next(), Some(ITERATIONS_HEADER));
    assert_eq!(
        ITERATIONS_HEADER,
        "trial,iteration,total_time,serial_time,high_confidence_fraction,overlaps,corrections,\
         wrongly_high,operator_idle,switches,task_time,adversary"
    );
    assert_eq!(csv.lines().count(), 1 + 3, "one row per pair");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).expect("summary"))
            .expect("json");
    for key in ["ground_truth_high_confidence", "sampling_iterations", "sampling_seconds"] {
        assert!(summary.get(key).is_some(), "{key} missing");
    }
    assert_eq!(summary["sampling_iterations"], 50);

    // The resolved scene and the same seed reproduce iterations.csv byte for byte.
    let again = fleet(&["schedule", "runs/tiny-3/scene.ron", "--out", "again"], dir.path());
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert_eq!(csv.as_bytes(), std::fs::read(dir.path().join("again/iterations.csv")).expect("again"));
    // Another seed gives another study.
    let other = fleet(&["schedule", "tiny.ron", "--set", "seed=4", "--out", "other"], dir.path());
    assert!(other.status.success(), "{}", String::from_utf8_lossy(&other.stderr));
    assert_ne!(csv.as_bytes(), std::fs::read(dir.path().join("other/iterations.csv")).expect("other"));
    // An earlier study is not replaced unless told to.
    let refused = fleet(&["schedule", "tiny.ron", "--set", "seed=4", "--out", "again"], dir.path());
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr)
            .contains("again: a finished run is already there; give --force")
    );
    assert_eq!(csv.as_bytes(), std::fs::read(dir.path().join("again/iterations.csv")).expect("again"));
    let forced = fleet(&["schedule", "tiny.ron", "--set", "seed=4", "--out", "again", "--force"], dir.path());
    assert!(forced.status.success(), "{}", String::from_utf8_lossy(&forced.stderr));
    assert_ne!(csv.as_bytes(), std::fs::read(dir.path().join("again/iterations.csv")).expect("again"));
    // Progress, with what is left, when stderr is not a terminal.
    let stderr = String::from_utf8_lossy(&forced.stderr);
    assert!(
        stderr.contains("round of executions 3/3 (") && stderr.contains("left") || stderr.contains("moment"),
        "{stderr}"
    );
}

#[test]
fn a_bad_scene_names_the_field_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let bad = SMALL.replace("study: (", "study: (error_rate: 1.5, ");
    write(dir.path(), "bad.ron", &bad);
    let out = fleet(&["schedule", "bad.ron", "--out", "out"], dir.path());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.ron:5:") && err.contains("study.error_rate"), "{err}");
    assert!(!dir.path().join("out").exists() && !dir.path().join("out.incomplete").exists());

    let out = fleet(
        &["schedule", "bad.ron", "--set", "study.error_rate=0.01", "--set", "task.paint_speed=-1"],
        dir.path(),
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("task.paint_speed"), "{err}");

    write(dir.path(), "typo.ron", &SMALL.replace("trials", "trails"));
    let out = fleet(&["schedule", "typo.ron"], dir.path());
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("trails"));

    // More operators than robots, an unknown sampler, executions that do not fill whole rounds,
    // the paper's paired strategy for three robots: each named, nothing written.
    for (change, field) in [
        ("study: (team: (robots: 2, operators: 3), ", "study.team.operators"),
        ("study: (sampler: \"fastest\", ", "study.sampler"),
        ("study: (team: (robots: 4), ", "study.executions"),
        ("study: (team: (robots: 3, coordination: Paired), ", "study.team.coordination"),
    ] {
        // 60 executions do not fill rounds of 4 robots once 62 are asked for.
        let text = SMALL.replace("study: (", change).replace("executions: 60", "executions: 62");
        write(dir.path(), "team.ron", &text);
        let out = fleet(&["schedule", "team.ron", "--out", "team"], dir.path());
        assert!(!out.status.success(), "{change}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains("team.ron:5:") && err.contains(field), "{change}: {err}");
        assert!(!dir.path().join("team").exists());
    }
    let unknown = SMALL.replace("study: (", "study: (sampler: \"fastest\", ");
    write(dir.path(), "unknown.ron", &unknown);
    let err = String::from_utf8_lossy(&fleet(&["schedule", "unknown.ron"], dir.path()).stderr).into_owned();
    assert!(err.contains("registered: anytime, sequencing, serial"), "{err}");

    let zero = SMALL.replace("sampling_iterations: 300", "sampling_iterations: 0");
    write(dir.path(), "zero.ron", &zero);
    let out = fleet(&["schedule", "zero.ron"], dir.path());
    assert!(String::from_utf8_lossy(&out.stderr).contains("study.sampling_iterations"));
    assert!(!dir.path().join("runs").exists());
}
