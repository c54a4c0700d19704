//! The custom-sampler example: its strategy is the one choosing the schedules (they are its
//! pulled-forward serial schedules, not the paper's samples), the task gets shorter as the
//! confidence grows, and nothing overlaps.

#[path = "../../examples/custom_sampler.rs"]
#[allow(dead_code)] // the example's `main`: the tests use its sampler and registry
mod example;

use bevy_app::App;
use fleet_corrective::study::{PairRecord, run_trial_in};
use fleet_schedule::{SandingScene, learn};

/// The reduced study of the tests (4 Hz, one trial) with `sampler` (as a scene writes it), read
/// within the example's registry: one record per round.
fn run_study(sampler: &str) -> Vec<PairRecord> {
    let text = format!(
        "SandingScene(
        seed: 3,
        task: (sample_rate: 4.0),
        confidence: (mu_c: 0.15, gamma_c: 0.8),
        study: (trials: 1, executions: 60, sampling_iterations: 300, sampler: {sampler}),
    )"
    );
    let scene: SandingScene = example::registry()
        .scope(|| fleet_framework::scene::parse(std::path::Path::new("example.ron"), &text))
        .expect("the scene parses");
    // As a run records it, the scene reads back the same.
    let again: SandingScene = example::registry()
        .scope(|| {
            fleet_framework::scene::parse(
                std::path::Path::new("again.ron"),
                &fleet_framework::scene::to_ron(&scene),
            )
        })
        .expect("the recorded scene parses");
    assert_eq!(again, scene);
    let model = learn(&scene, 0);
    run_trial_in(App::new(), scene.trial(&model, 0), || {}).pairs
}

#[test]
fn the_example_sampler_chooses_the_schedules() {
    let rounds = run_study("\"pull_forward\"");
    let paper = run_study("\"anytime\"");
    assert_eq!(rounds.len(), 30);
    assert!(rounds.iter().all(|r| r.overlaps == 0));
    let (first, last) = (&rounds[0], &rounds[rounds.len() - 1]);
    assert!(last.total_time < first.total_time, "{} → {}", first.total_time, last.total_time);
    // Its schedules: both robots at their fastest, the second started whole seconds (4 steps)
    // before the fastest serial schedule would start it (half the serial time).
    for record in [first, last] {
        let (schedule, _) = record.schedule.as_ref().expect("the first and last schedules are kept");
        assert_eq!(schedule.executions[0], schedule.executions[1]);
        let pulled = record.serial_time / 2.0 - schedule.offsets[1];
        assert!(pulled >= 0.0 && (pulled / 4.0 - (pulled / 4.0).round()).abs() < 1e-9, "{pulled}");
    }
    assert_ne!(
        rounds.iter().map(|r| r.total_time).collect::<Vec<_>>(),
        paper.iter().map(|r| r.total_time).collect::<Vec<_>>(),
        "not the paper's sampler"
    );
}

/// The example program is a whole `fleet`: within its registry's scope (what
/// `fleet::cli::main_with` sets up), a sanding scene names the example's sampler and `fleet
/// schedule` runs with it; without the registry the name is refused, with the known ones.
#[test]
fn a_scene_names_the_example_sampler_within_its_registry() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = dir.path().join("pull.ron");
    std::fs::write(
        &scene,
        "SandingScene(
    seed: 3,
    task: (sample_rate: 4.0),
    confidence: (mu_c: 0.15, gamma_c: 0.8),
    study: (trials: 1, executions: 60, sampling_iterations: 300, sampler: \"pull_forward\"),
)
",
    )
    .expect("scene written");

    let refused = fleet_schedule::load(&scene, &[]).expect_err("not a built-in sampler");
    let message = refused.to_string();
    for part in ["pull.ron:5:", "no sampler is registered as `pull_forward`", "anytime, sequencing"] {
        assert!(message.contains(part), "{part:?} not in {message:?}");
    }

    let out = dir.path().join("out");
    let summary = example::registry().scope(|| {
        let resolved = fleet_schedule::load(&scene, &[]).expect("the registry knows the sampler");
        fleet_schedule::run(&resolved, Some(out.clone()), false, fleet_driver::run::Progress::Quiet)
            .expect("the study runs")
    });
    assert_eq!(summary.overlaps, 0);
    let written: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(written["sampler"], "pull_forward");
    // Its schedules, round by round: the same task lengths as the example's own app (0.25 s steps;
    // the file keeps two decimals).
    let csv = std::fs::read_to_string(out.join("iterations.csv")).expect("iterations");
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let column = header.iter().position(|h| *h == "total_time").expect("total_time column");
    let lengths: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(column).expect("field").parse().expect("number"))
        .collect();
    let expected: Vec<f64> = run_study("\"pull_forward\"").iter().map(|r| r.total_time * 0.25).collect();
    assert_eq!(lengths.len(), expected.len());
    for (got, want) in lengths.iter().zip(&expected) {
        assert!((got - want).abs() <= 0.005 + 1e-9, "{got} against {want}");
    }
}

/// The example sampler's own config is read into its type from the scene: a longer stride pulls
/// the second robot forward in coarser moves (a multiple of 8 steps, not only of 4), and a stride
/// of 0 is refused at its field.
#[test]
fn the_example_samplers_config_is_its_own_and_checked() {
    let coarse = run_study("Custom(name: \"pull_forward\", config: (stride: 8))");
    let fine = run_study("\"pull_forward\"");
    assert_eq!(coarse.len(), fine.len());
    assert!(coarse.iter().all(|r| r.overlaps == 0));
    let pulled = |record: &PairRecord| {
        let (schedule, _) = record.schedule.as_ref().expect("the first and last schedules are kept");
        record.serial_time / 2.0 - schedule.offsets[1]
    };
    for record in [&coarse[0], &coarse[coarse.len() - 1]] {
        let steps = pulled(record);
        assert!(steps >= 0.0 && (steps / 8.0 - (steps / 8.0).round()).abs() < 1e-9, "{steps}");
    }
    assert_ne!(
        coarse.iter().map(|r| r.total_time).collect::<Vec<_>>(),
        fine.iter().map(|r| r.total_time).collect::<Vec<_>>(),
        "the stride is the scene's"
    );

    let dir = tempfile::tempdir().expect("temp dir");
    let scene = dir.path().join("zero.ron");
    std::fs::write(
        &scene,
        "SandingScene(
    seed: 3,
    task: (sample_rate: 4.0),
    study: (trials: 1, executions: 60, sampler: Custom(name: \"pull_forward\", config: (stride: 0))),
)
",
    )
    .expect("scene written");
    let refused =
        example::registry().scope(|| fleet_schedule::load(&scene, &[]).expect_err("no move")).to_string();
    for part in ["zero.ron:4:", "study.sampler.config.stride", "at least 1 step"] {
        assert!(refused.contains(part), "{part:?} not in {refused:?}");
    }
}
