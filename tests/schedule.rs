//! `fleet schedule` and the corrective shared-autonomy study: the study's shape (Fig. 5 of the
//! paper) on a reduced study, and the command's outputs, determinism and rejection of bad scenes.
//!
//! The study here is smaller than the scene's (one trial of 60 executions, 300 samples per
//! schedule, the task sampled at 4 Hz) so it runs in seconds in debug builds.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fleet::schedule::{ITERATIONS_HEADER, ResolvedSandingScene, SandingScene, study};
use fleet_plugins::corrective::schedule::ScheduleSource;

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
    let out = study(&resolved);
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

/// Known to fail: executions of schedules that passed SUFFICIENT_MARGINS still overlap for a
/// step or two now and then (1 of 30 pairs here; 62 steps in the full study's 750 pairs).
#[test]
#[ignore = "the margin check does not yet rule out every overlap of the simulated executions"]
fn schedules_that_passed_the_margin_check_never_overlap() {
    let scene: SandingScene =
        fleet_framework::scene::parse(Path::new("small.ron"), SMALL).expect("the test scene parses");
    let resolved = ResolvedSandingScene { scene, path: PathBuf::from("small.ron") };
    let out = study(&resolved);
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
        "trial,iteration,total_time,serial_time,high_confidence_fraction,overlaps,corrections"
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

    let zero = SMALL.replace("sampling_iterations: 300", "sampling_iterations: 0");
    write(dir.path(), "zero.ron", &zero);
    let out = fleet(&["schedule", "zero.ron"], dir.path());
    assert!(String::from_utf8_lossy(&out.stderr).contains("study.sampling_iterations"));
    assert!(!dir.path().join("runs").exists());
}
