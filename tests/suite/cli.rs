//! The `fleet` binary: outputs, determinism, and the rejection of bad scenes with nothing written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn fleet(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fleet")).args(args).current_dir(cwd).output().expect("fleet runs")
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

const GOOD: &str = "Scene(
    seed: 4,
    fleet: (robots: 12, humans: 3, min_teleop: 3, hard_reset: 2, steps: 120),
    environment: Navigation((
        map: Default,
    )),
    agent: Expert((noise: 1.0)),
    allocation: Random((threshold: 0.7)),
)
";

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write scene");
    path
}

#[test]
fn run_writes_every_output_and_a_summary_table() {
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "good.ron", GOOD);
    let out = fleet(&["run", "good.ron", "--trace", "--quiet"], dir.path());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let run = dir.path().join("runs/good-4");
    for file in ["scene.ron", "metrics.csv", "summary.json", "trace.jsonl"] {
        assert!(run.join(file).is_file(), "{file} missing");
    }
    assert!(!dir.path().join("runs/good-4.incomplete").exists());
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).expect("metrics");
    assert_eq!(metrics.lines().count(), 121, "header + one row per step");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).expect("summary"))
            .expect("json");
    let last: Vec<&str> = metrics.lines().last().expect("rows").split(',').collect();
    assert_eq!(summary["successes"].to_string(), last[1]);
    assert_eq!(summary["human_actions"].to_string(), last[5]);
    assert!(summary["steps_per_second"].as_f64().expect("number") > 0.0);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("successes") && stdout.contains("ROHE"), "{stdout}");

    // What made the run: this version, the commit checked out, the kernels' instruction set on
    // this CPU, and the SHA-256 of the scene.ron it wrote.
    let p = &summary["provenance"];
    assert_eq!(p["fleet"], env!("CARGO_PKG_VERSION"));
    assert_eq!(
        p["commit"],
        serde_json::json!(
            (!fleet_driver::run::provenance::COMMIT.is_empty())
                .then_some(fleet_driver::run::provenance::COMMIT)
        )
    );
    assert_eq!(p["dirty"], serde_json::json!(fleet_driver::run::provenance::dirty()));
    let features = fleet_policies::cpu::features();
    assert_eq!(p["kernels"], fleet_policies::cpu::kernel_isa(&features));
    assert_eq!(p["cpu_features"], serde_json::json!(features));
    let scene = std::fs::read(run.join("scene.ron")).expect("scene");
    assert_eq!(p["scene_sha256"], fleet_driver::run::provenance::sha256(&scene));
    assert_ne!(
        fleet_driver::run::provenance::sha256(&scene),
        fleet_driver::run::provenance::sha256(b"Scene()")
    );

    // The resolved scene reproduces the run.
    let again = fleet(&["run", "runs/good-4/scene.ron", "--trace", "--quiet", "--out", "again"], dir.path());
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    for file in ["metrics.csv", "trace.jsonl"] {
        assert_eq!(
            std::fs::read(run.join(file)).expect("first"),
            std::fs::read(dir.path().join("again").join(file)).expect("second"),
            "{file} differs when run from the written scene.ron"
        );
    }
}

#[test]
fn same_scene_and_seed_give_byte_identical_outputs_and_another_seed_does_not() {
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "good.ron", GOOD);
    for out in ["a", "b"] {
        let o = fleet(&["run", "good.ron", "--trace", "--quiet", "--out", out], dir.path());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    let o = fleet(&["run", "good.ron", "--trace", "--quiet", "--out", "c", "--seed", "5"], dir.path());
    assert!(o.status.success());
    let read = |run: &str, file: &str| std::fs::read(dir.path().join(run).join(file)).expect("output");
    for file in ["metrics.csv", "trace.jsonl"] {
        assert_eq!(read("a", file), read("b", file), "{file} differs between identical runs");
        assert_ne!(read("a", file), read("c", file), "{file} ignores the seed");
    }
}

#[test]
fn overrides_change_the_run_and_land_in_the_resolved_scene() {
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "good.ron", GOOD);
    let o = fleet(
        &["run", "good.ron", "--quiet", "--steps", "30", "--set", "fleet.humans=0", "--out", "r"],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let metrics = std::fs::read_to_string(dir.path().join("r/metrics.csv")).expect("metrics");
    assert_eq!(metrics.lines().count(), 31);
    assert!(metrics.lines().skip(1).all(|l| l.split(',').nth(5) == Some("0")), "no human acted");
    let scene = std::fs::read_to_string(dir.path().join("r/scene.ron")).expect("scene");
    assert!(scene.contains("humans: 0") && scene.contains("steps: 30"), "{scene}");
}

#[test]
fn an_output_directory_that_holds_something_is_refused_unless_forced() {
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "good.ron", GOOD);
    let run = |out: &str, force: bool| {
        let mut args = vec!["run", "good.ron", "--quiet", "--steps", "30", "--out", out];
        args.extend(force.then_some("--force"));
        fleet(&args, dir.path())
    };
    // Someone's files: refused, left as they were, nothing written beside them.
    std::fs::create_dir_all(dir.path().join("r")).expect("dir");
    std::fs::write(dir.path().join("r/old.txt"), "old").expect("old file");
    let o = run("r", false);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a directory with a file in it was written into");
    assert!(stderr.contains("r: a directory of 1 entry is already there; give --force"), "{stderr}");
    assert!(dir.path().join("r/old.txt").is_file() && !dir.path().join("r/summary.json").exists());
    assert!(!dir.path().join("r.incomplete").exists());
    // An earlier run: refused, its outputs untouched.
    assert!(run("a", false).status.success());
    let before = std::fs::read(dir.path().join("a/metrics.csv")).expect("metrics");
    let o = run("a", false);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("a: a finished run is already there"));
    assert_eq!(std::fs::read(dir.path().join("a/metrics.csv")).expect("metrics"), before);
    // An empty directory is fine.
    std::fs::create_dir_all(dir.path().join("empty")).expect("dir");
    assert!(run("empty", false).status.success());
    // --force replaces the older contents, once the new run is complete.
    let o = run("r", true);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(!dir.path().join("r/old.txt").exists() && dir.path().join("r/summary.json").exists());
    let mut left: Vec<_> =
        std::fs::read_dir(dir.path()).expect("list").flatten().map(|e| e.file_name()).collect();
    left.sort();
    assert_eq!(left, ["a", "empty", "good.ron", "r"], "only the scene and the runs remain");
}

/// Each bad input: exit non-zero, name the file and position (or the override) and the field,
/// and leave no output directory behind.
#[test]
fn bad_scenes_are_rejected_with_file_line_column_and_field_and_write_nothing() {
    let dir = tempfile::tempdir().expect("temp dir");
    let cases: Vec<(&str, String, Vec<&str>, Vec<&str>)> = vec![
        ("typo.ron", GOOD.replace("seed: 4", "sead: 4"), vec![], vec!["typo.ron:2:5", "sead"]),
        (
            "type.ron",
            GOOD.replace("robots: 12", "robots: \"twelve\""),
            vec![],
            vec!["type.ron:3:", "fleet.robots"],
        ),
        (
            "humans.ron",
            GOOD.replace("humans: 3", "humans: 13"),
            vec![],
            vec!["humans.ron:3:", "fleet", "must not exceed"],
        ),
        (
            "negative.ron",
            GOOD.replace("hard_reset: 2", "hard_reset: -2"),
            vec![],
            vec!["negative.ron:3:", "hard_reset"],
        ),
        (
            "nan.ron",
            GOOD.replace("noise: 1.0", "noise: NaN"),
            vec![],
            vec!["nan.ron:7:", "agent.noise", "NaN"],
        ),
        (
            "prob.ron",
            GOOD.replace("threshold: 0.7", "threshold: 1.7"),
            vec![],
            vec!["prob.ron:8:", "allocation.threshold"],
        ),
        ("variant.ron", GOOD.replace("Random(", "Randum("), vec![], vec!["variant.ron:8:", "Randum"]),
        (
            "map.ron",
            GOOD.replace("map: Default", "map: File(\"missing.txt\")"),
            vec![],
            vec!["map.ron:5:9", "environment.map", "missing.txt"],
        ),
        (
            "ragged.ron",
            GOOD.replace("map: Default", "map: Inline(\"###\\n#S\\n#G#\")"),
            vec![],
            vec!["ragged.ron:5:", "environment.map", "line 2"],
        ),
        (
            "set-path.ron",
            GOOD.to_owned(),
            vec!["--set", "fleet.humanz=1"],
            vec!["--set fleet.humanz=1", "humanz"],
        ),
        (
            "set-value.ron",
            GOOD.to_owned(),
            vec!["--set", "fleet.humans=99"],
            vec!["--set fleet.humans=99", "fleet", "must not exceed"],
        ),
        ("set-type.ron", GOOD.to_owned(), vec!["--set", "fleet.steps=many"], vec!["fleet.steps", "many"]),
        ("set-form.ron", GOOD.to_owned(), vec!["--set", "fleet.steps"], vec!["PATH=VALUE"]),
        ("negative-steps.ron", GOOD.to_owned(), vec!["--steps", "0"], vec!["steps"]),
    ];
    for (name, text, extra, needles) in cases {
        write(dir.path(), name, &text);
        for command in ["run", "check"] {
            if command == "check" && extra.contains(&"--steps") {
                continue; // a `run` option
            }
            let mut args = vec![command, name];
            if command == "run" {
                args.extend(["--out", "out"]);
            }
            args.extend(extra.iter().copied());
            let o = fleet(&args, dir.path());
            let stderr = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{name} ({command}) was accepted");
            for needle in &needles {
                assert!(stderr.contains(needle), "{name} ({command}): `{needle}` not in: {stderr}");
            }
            assert!(!dir.path().join("out").exists() && !dir.path().join("out.incomplete").exists());
            assert!(!dir.path().join("runs").exists(), "{name}: an output directory was created");
        }
    }
    let o = fleet(&["run", "does-not-exist.ron"], dir.path());
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("does-not-exist.ron"));
}

#[test]
fn check_accepts_every_shipped_scene() {
    let mut checked = 0;
    for entry in std::fs::read_dir(scenes()).expect("scenes/").flatten() {
        let path = entry.path();
        // The scenes of a user's own environment, agent and priority function check only in
        // their own programs (their tests load them there, and check what the stock `fleet
        // check` says of them).
        let own = |n: &std::ffi::OsStr| {
            n.to_str().is_some_and(|n| n.starts_with("custom_") || n.ends_with("_custom.ron"))
        };
        if path.file_name().is_some_and(own) {
            continue;
        }
        if path.extension().is_some_and(|e| e == "ron") {
            let o =
                fleet(&["check", path.to_str().expect("utf-8 path")], Path::new(env!("CARGO_MANIFEST_DIR")));
            assert!(o.status.success(), "{}: {}", path.display(), String::from_utf8_lossy(&o.stderr));
            checked += 1;
        }
    }
    assert!(checked >= 1);
}

#[test]
fn the_shipped_app_has_no_ambiguous_systems() {
    let resolved =
        fleet_driver::scene::load(&scenes().join("navigation.ron"), &small_learner()).expect("valid");
    let mut app = fleet_driver::build_app(
        &resolved,
        fleet_driver::AppOptions { trace: true, strict_ambiguity: true, ..Default::default() },
    );
    app.update();
}

#[test]
fn an_interrupted_run_leaves_only_a_clearly_named_partial_directory() {
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "good.ron", GOOD);
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["run", "good.ron", "--quiet", "--out", "r", "--steps", "100000000"])
        .current_dir(dir.path())
        .spawn()
        .expect("fleet starts");
    let partial = dir.path().join("r.incomplete");
    let started = std::time::Instant::now();
    while !partial.join("metrics.csv").exists() {
        assert!(started.elapsed().as_secs() < 60, "the run never started writing");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().expect("kill");
    child.wait().expect("wait");
    assert!(partial.join("scene.ron").exists());
    assert!(!dir.path().join("r").exists(), "an interrupted run must not look finished");
}

#[test]
fn eval_reports_success_rate_and_mean_return() {
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "good.ron", GOOD);
    let o = fleet(&["eval", "good.ron", "--policy", "supervisor", "--episodes", "20"], dir.path());
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success() && stdout.contains("20 episodes: success rate"), "{stdout}");
    // What it evaluated, first: the policy, the environment, the episodes and their horizon.
    let first = stdout.lines().next().unwrap_or_default();
    assert_eq!(
        first,
        "eval: the supervisor on Navigation (good.ron), 20 episodes of at most 250 steps, seed 4"
    );
    let o = fleet(&["eval", "good.ron", "--policy", "agent", "--checkpoint", "nowhere"], dir.path());
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("no weights"));
}

/// Overrides that shrink the default scene's learner so a test builds it in a moment.
fn small_learner() -> Vec<String> {
    [
        "agent.hidden=[16,16]",
        "agent.pretraining.demonstrations=100",
        "agent.pretraining.policy_steps=5",
        "agent.pretraining.critic_steps=5",
        "agent.pretraining.constraint_data=100",
    ]
    .map(String::from)
    .to_vec()
}

/// The README's quick-start commands, run as written (from a copy of `scenes/`), say what their
/// comments say.
#[test]
fn the_readme_quick_start_commands_answer_as_it_says() {
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).expect("readme");
    let section =
        readme.split("## Quick start").nth(1).expect("a quick start").split("\n## ").next().expect("its end");
    let block =
        section.split("```sh\n").nth(2).expect("its second block").split("```").next().expect("block end");
    let dir = tempfile::tempdir().expect("temp dir");
    copy_dir(&scenes(), &dir.path().join("scenes"));
    let mut ran = 0;
    for line in block.lines().filter(|l| l.starts_with("fleet ")) {
        let (command, comment) = line.split_once('#').expect("each command says what it answers");
        let args: Vec<&str> = command.split_whitespace().skip(1).collect();
        let out = fleet(&args, dir.path());
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{line}: {}", String::from_utf8_lossy(&out.stderr));
        // The figures the comment quotes are in what the command printed, or the file it names exists.
        for quoted in comment.split('"').skip(1).step_by(2) {
            for part in quoted.split('…').map(str::trim).filter(|p| !p.is_empty()) {
                assert!(stdout.contains(part), "{line}: `{part}` not in {stdout}");
            }
        }
        for word in comment.split_whitespace().filter(|w| w.contains('/') && w.contains('.')) {
            assert!(dir.path().join(word).is_file(), "{line}: {word} was not written");
        }
        if let Some(rate) = comment.split("success rate ").nth(1) {
            assert!(stdout.contains(&format!("success rate {}", rate.trim())), "{line}: {stdout}");
        }
        ran += 1;
    }
    assert_eq!(ran, 3, "{block}");
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("dir");
    for entry in std::fs::read_dir(from).expect("read dir") {
        let path = entry.expect("entry").path();
        let target = to.join(path.file_name().expect("name"));
        if path.is_dir() {
            copy_dir(&path, &target);
        } else {
            std::fs::copy(&path, &target).expect("copy");
        }
    }
}

/// A file of one kind given to the command of another says which command takes it, at the
/// file's top-level name, and writes nothing.
#[test]
fn a_file_given_to_the_wrong_command_names_the_command_that_takes_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = scenes().join("sweeps/smoke.ron");
    let sanding = scenes().join("sanding.ron");
    let scene = scenes().join("navigation.ron");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["run", sweep.to_str().expect("utf-8")],
            "this is a sweep (`Sweep(…)`), not a fleet scene: run it with `fleet sweep",
        ),
        (vec!["check", sweep.to_str().expect("utf-8")], "run it with `fleet sweep"),
        (vec!["eval", sweep.to_str().expect("utf-8"), "--policy", "supervisor"], "run it with `fleet sweep"),
        (
            vec!["run", sanding.to_str().expect("utf-8")],
            "a corrective shared-autonomy study (`SandingScene(…)`), not a fleet scene: run it with `fleet schedule",
        ),
        (
            vec!["sweep", scene.to_str().expect("utf-8")],
            "this is a fleet scene (`Scene(…)`), not a sweep: run it with `fleet run",
        ),
        (
            vec!["schedule", scene.to_str().expect("utf-8")],
            "not a corrective shared-autonomy study: run it with `fleet run",
        ),
    ];
    for (args, expected) in cases {
        let out = fleet(&args, dir.path());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(stderr.contains(expected), "{args:?}: `{expected}` missing from {stderr}");
        // At the top-level name: the first line that is not a comment.
        assert!(stderr.contains(".ron:") && !stderr.contains("Expected struct"), "{args:?}: {stderr}");
        assert!(std::fs::read_dir(dir.path()).expect("dir").next().is_none(), "{args:?} wrote output");
    }
}

/// `check --print` writes the resolved scene, overrides applied; checked again, it is the same
/// scene, and a run of it records the same `scene.ron`.
#[test]
fn check_print_writes_the_resolved_scene_which_checks_to_itself() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = scenes().join("navigation.ron");
    let scene = scene.to_str().expect("utf-8");
    let out = fleet(
        &["check", scene, "--print", "--set", "allocation.warmup=123", "--set", "fleet.humans=4"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed = String::from_utf8(out.stdout).expect("utf-8");
    assert!(printed.contains("warmup: 123") && printed.contains("humans: 4"), "{printed}");
    let path = write(dir.path(), "printed.ron", &printed);
    let again = fleet(&["check", path.to_str().expect("utf-8"), "--print"], dir.path());
    assert!(again.status.success(), "{}", String::from_utf8_lossy(&again.stderr));
    assert_eq!(
        String::from_utf8(again.stdout).expect("utf-8"),
        printed,
        "the printed scene is a fixed point"
    );
    let resolved = fleet_driver::scene::load(&path, &[]).expect("loads");
    let original = fleet_driver::scene::load(
        std::path::Path::new(scene),
        &["allocation.warmup=123".to_string(), "fleet.humans=4".to_string()],
    )
    .expect("loads");
    assert_eq!(resolved.scene, original.scene);
}

/// A field an environment's config leaves out (block pushing writes no `walls` when it has none)
/// can be set from the command line; a misspelt one is refused with the fields there are.
#[test]
fn overrides_reach_fields_a_plugin_config_leaves_out() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = scenes().join("block_push.ron");
    let scene = scene.to_str().expect("utf-8");
    let wall = "=[(centre: (0.0, 0.0), size: (0.6, 0.03))]";
    let out = fleet(&["check", scene, "--print", "--set", &format!("environment.walls{wall}")], dir.path());
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed = String::from_utf8(out.stdout).expect("utf-8");
    let loaded = fleet_driver::scene::load(&write(dir.path(), "walled.ron", &printed), &[]).expect("loads");
    let walls = fleet_framework::scene::value_at(&loaded.scene, "environment.walls").expect("walls");
    assert_eq!(walls.as_array().map(Vec::len), Some(1), "{printed}");
    let typo = fleet(&["check", scene, "--set", &format!("environment.wals{wall}")], dir.path());
    let stderr = String::from_utf8_lossy(&typo.stderr);
    assert_eq!(typo.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("`environment` has no field `wals`; its fields are:"), "{stderr}");
}

/// A misspelt field, variant, registered name, subcommand or flag gets the nearest valid name;
/// a field or a variant is said in the same words from a scene file and from `--set`.
#[test]
fn misspelt_names_get_the_nearest_valid_one_in_the_same_words_from_a_file_and_from_set() {
    let dir = tempfile::tempdir().expect("temp dir");
    let navigation = std::fs::read_to_string(scenes().join("navigation.ron")).expect("scene");
    let block_push = std::fs::read_to_string(scenes().join("block_push.ron")).expect("scene");
    let said = |out: std::process::Output| {
        assert_eq!(out.status.code(), Some(1), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let after_field =
        |stderr: &str| stderr.split_once("field `").map(|(_, m)| m.to_owned()).expect("a field");
    for (scene, text, written, set) in [
        ("navigation.ron", &navigation, ("humans: 10", "humns: 10"), "fleet.humns=10"),
        (
            "block_push.ron",
            &block_push,
            ("successes: Credit", "successes: Credt"),
            "environment.successes=Credt",
        ),
    ] {
        assert!(text.contains(written.0), "{scene} changed");
        let typo = write(dir.path(), "typo.ron", &text.replacen(written.0, written.1, 1));
        let from_file = said(fleet(&["check", typo.to_str().expect("utf-8")], dir.path()));
        let original = scenes().join(scene);
        let from_set = said(fleet(&["check", original.to_str().expect("utf-8"), "--set", set], dir.path()));
        assert!(
            from_file.contains("typo.ron:") && from_set.contains(&format!("--set {set}")),
            "{from_file}{from_set}"
        );
        assert_eq!(after_field(&from_file), after_field(&from_set), "the same words");
        assert!(
            from_set.contains("(did you mean `humans`?)") || from_set.contains("(did you mean `Credit`?)"),
            "{from_set}"
        );
    }
    let from_set = said(fleet(
        &[
            "check",
            scenes().join("navigation.ron").to_str().expect("utf-8"),
            "--set",
            "environment=Navigaton(())",
        ],
        dir.path(),
    ));
    assert!(
        from_set.contains("no environment is registered as `Navigaton` (did you mean `Navigation`?)"),
        "{from_set}"
    );
    // Nothing near: no suggestion.
    let far = said(fleet(
        &["check", scenes().join("navigation.ron").to_str().expect("utf-8"), "--set", "fleet.zebra=1"],
        dir.path(),
    ));
    assert!(far.contains("has no field `zebra`; its fields are:"), "{far}");
    let out = fleet(&["chek"], dir.path());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("'check'"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = fleet(&["run", "--sed", "1", "x.ron"], dir.path());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("'--seed'"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// `check` and `run` warn about settings that make a run say little, and not about the shipped
/// scenes.
#[test]
fn meaningless_settings_are_warned_about_and_the_shipped_scenes_are_not() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = scenes().join("navigation.ron");
    let scene = scene.to_str().expect("utf-8");
    let cases: [(&[&str], &str); 4] = [
        (&["--set", "fleet.steps=300", "--set", "allocation.warmup=500"], "lies inside C.U.R.'s warmup"),
        (&["--set", "agent.learning_rate=3"], "agent.learning_rate: 3 is far above what Adam trains with"),
        (&["--set", "fleet.humans=0"], "nobody to assign"),
        (&["--set", "allocation=BudgetRandom((budget: 40000))"], "more than the humans have (M · T = 30000)"),
    ];
    for (set, expected) in cases {
        let check = fleet(&[&["check", scene], set].concat(), dir.path());
        let stderr = String::from_utf8_lossy(&check.stderr);
        assert!(check.status.success(), "a warning is not an error: {stderr}");
        assert!(stderr.contains("warning: ") && stderr.contains(expected), "{set:?}: {stderr}");
    }
    // `run` says it too, before it starts.
    let run = fleet(
        &[
            "run",
            scene,
            "--quiet",
            "--out",
            "r",
            "--set",
            "fleet.humans=0",
            "--set",
            "fleet.steps=2",
            "--set",
            "agent=Expert((noise: 0.0))",
        ],
        dir.path(),
    );
    assert!(run.status.success() && String::from_utf8_lossy(&run.stderr).contains("nobody to assign"));
    for entry in std::fs::read_dir(scenes()).expect("scenes") {
        let path = entry.expect("entry").path();
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or_default().to_owned();
        if path.extension().is_none_or(|e| e != "ron")
            || name.starts_with("sanding")
            || name.ends_with("_custom.ron")
            || name.starts_with("custom_")
        {
            continue;
        }
        let resolved = fleet_driver::scene::load(&path, &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            fleet_driver::scene::warnings(&resolved).is_empty(),
            "{name}: {:?}",
            fleet_driver::scene::warnings(&resolved)
        );
    }
}

/// Every precision is accepted on every CPU: `Bf16` where it is emulated with a warning that
/// says how much slower, measured; an unknown one is refused with the valid ones named.
#[test]
fn every_precision_is_accepted_and_an_emulated_bf16_says_how_much_slower() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = scenes().join("navigation.ron");
    let scene = scene.to_str().expect("utf-8");
    for precision in ["F32", "Bf16", "Auto"] {
        let check = fleet(&["check", scene, "--set", &format!("agent.precision={precision}")], dir.path());
        let stderr = String::from_utf8_lossy(&check.stderr);
        assert!(check.status.success(), "{precision}: {stderr}");
        let emulated = precision == "Bf16" && !fleet_policies::bf16::instruction_agrees();
        assert_eq!(stderr.contains("Bf16 is emulated"), emulated, "{precision}: {stderr}");
    }
    let emulated = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["check", scene, "--set", "agent.precision=Bf16"])
        .env("FLEET_BF16", "emulated")
        .current_dir(dir.path())
        .output()
        .expect("fleet runs");
    let stderr = String::from_utf8_lossy(&emulated.stderr);
    assert!(emulated.status.success(), "{stderr}");
    assert!(
        stderr.contains("warning: ")
            && stderr.contains("Bf16 is emulated")
            && stderr.contains("times as slow as F32's here"),
        "{stderr}"
    );
    let typo = fleet(&["check", scene, "--set", "agent.precision=Bf17"], dir.path());
    let stderr = String::from_utf8_lossy(&typo.stderr);
    assert_eq!(typo.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("no variant `Bf17` (did you mean `Bf16`?); it is one of: F32, Bf16, Auto"),
        "{stderr}"
    );
}

/// Syntax errors say, in the scene's words, which field is wrong and what it takes.
#[test]
fn syntax_errors_name_the_field_and_what_it_takes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let base = std::fs::read_to_string(scenes().join("navigation.ron")).expect("scene");
    let line_of = |start: &str| base.lines().position(|l| l.starts_with(start)).expect("line") + 1;
    let (fleet_line, environment_line, agent_line) =
        (line_of("    fleet: ("), line_of("    environment: Navigation(("), line_of("    agent: Learned(("));
    let hidden_line = line_of("        hidden: [");
    let reset_column =
        base.lines().nth(fleet_line - 1).and_then(|l| l.find("hard_reset")).expect("hard_reset") + 1;
    let cases: [(String, Vec<String>); 9] = [
        // A struct's own check, at the field it names rather than at the struct's end.
        (
            base.replace("hard_reset: 5,", "hard_reset: -5,"),
            vec![format!(
                "bad.ron:{fleet_line}:{reset_column}: field `fleet.hard_reset`: `hard_reset` must be at least 1, got -5"
            )],
        ),
        (
            base.replace("robots: 100,", "robots: 100.5,"),
            vec!["field `fleet.robots`: `100.5` is not a whole number".into()],
        ),
        (
            base.replace("warmup: 300", "warmup: -500"),
            vec!["field `allocation.warmup`: `-500` is out of range".into()],
        ),
        (
            base.replace("members: 5,", "members: five,"),
            vec!["field `agent.members`: `five` is not a number".into()],
        ),
        (
            base.trim_end().trim_end_matches(')').to_owned(),
            vec!["the file ends before every `(` or `[` is closed".into()],
        ),
        // A `)` dropped before comments: the error is at the next field, not in the comments, and
        // names the bracket left open.
        (
            base.replace("        noise: 0.25,\n    )),", "        noise: 0.25,\n    ),"),
            vec![
                format!("bad.ron:{agent_line}:5: field `environment`: expected a closing `)` before `agent`"),
                format!("the `(` of `Navigation(` at {environment_line}:28 is still open"),
            ],
        ),
        // A value of the wrong kind: what was found, and a number in quotes told to drop them.
        (
            base.replace("robots: 100,", "robots: \"100\","),
            vec!["field `fleet.robots`: expected a whole number, found `\"100\"` (write it without quotes: `100`)".into()],
        ),
        // A `]` dropped: the next field's name is where the list's next value would be.
        (
            base.replace("hidden: [256, 256],", "hidden: [256, 256,"),
            vec![format!(
                "field `agent.hidden`: `{}` is a field where the list takes its next value: a `]` is missing before it (the `[` of `hidden: [` at {hidden_line}:17 is still open)",
                base.lines().nth(hidden_line).expect("the line after hidden").trim().split(':').next().expect("a key")
            )],
        ),
        // A `)` dropped at the end of a line: the next field is read as the struct's own, and the
        // message says the bracket may be missing — without the Rust type's name.
        (
            base.replace("steps: 3000),", "steps: 3000,"),
            vec![
                format!(
                    "bad.ron:{environment_line}:5: field `fleet.environment`: `fleet` has no field `environment`; its fields are: hard_reset, humans"
                ),
                format!("a `)` is missing before it: the `(` of `fleet: (` at {fleet_line}:12 is still open"),
            ],
        ),
    ];
    for (text, expected) in cases {
        assert_ne!(text, base, "the case changes the scene");
        let path = write(dir.path(), "bad.ron", &text);
        let out = fleet(&["check", path.to_str().expect("utf-8")], dir.path());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains("bad.ron:"), "{expected:?}: {stderr}");
        for needle in &expected {
            assert!(stderr.contains(needle.as_str()), "`{needle}` not in: {stderr}");
        }
        assert!(!stderr.contains(".?`") && !stderr.contains("`?`"), "no unknown field in {stderr}");
        assert!(!stderr.contains("Config`"), "no Rust type in {stderr}");
    }
    let scene = scenes().join("navigation.ron");
    for (set, expected) in [
        ("fleet=3", "expected a struct `(…)` (FleetConfig)"),
        ("fleet.humans=abc", "invalid type: string \"abc\", expected a whole number"),
    ] {
        let out = fleet(&["check", scene.to_str().expect("utf-8"), "--set", set], dir.path());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && stderr.contains(expected), "{set}: {stderr}");
    }
}

/// `fleet … | head -1`: a reader that goes away ends the program quietly, not with a panic.
#[test]
fn a_closed_stdout_ends_the_program_quietly() {
    let dir = tempfile::tempdir().expect("temp dir");
    write(dir.path(), "good.ron", GOOD);
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["run", "good.ron", "--quiet", "--out", "r"])
        .current_dir(dir.path())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("fleet starts");
    drop(child.stdout.take()); // the reader is gone before the summary is printed
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && !stderr.contains("panicked"), "{stderr}");
    assert!(dir.path().join("r/summary.json").is_file(), "the run's outputs are complete");
}

/// `--seed`, `--steps`, `--set` and `-q` mean the same on every subcommand that reads a fleet
/// scene; `check` and `eval` apply them as `run` does.
#[test]
fn every_scene_subcommand_takes_the_same_overrides() {
    let dir = tempfile::tempdir().expect("temp dir");
    for sub in ["run", "serve", "check", "eval"] {
        let help = fleet(&[sub, "--help"], dir.path());
        let text = String::from_utf8_lossy(&help.stdout);
        for flag in ["--seed <SEED>", "--steps <STEPS>", "--set <PATH=VALUE>", "-q, --quiet"] {
            assert!(text.contains(flag), "`fleet {sub} --help` has no `{flag}`:\n{text}");
        }
    }
    let schedule = fleet(&["schedule", "--help"], dir.path());
    let text = String::from_utf8_lossy(&schedule.stdout);
    assert!(text.contains("--set <PATH=VALUE>") && text.contains("-q, --quiet"), "{text}");

    write(dir.path(), "good.ron", GOOD);
    let check =
        fleet(&["check", "good.ron", "--steps", "77", "--seed", "3", "--set", "fleet.humans=2"], dir.path());
    let stdout = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success() && stdout.contains("2 humans") && stdout.contains("77 steps, seed 3"),
        "{stdout}"
    );
    let quiet = fleet(&["check", "good.ron", "-q"], dir.path());
    assert!(quiet.status.success() && quiet.stdout.is_empty(), "{}", String::from_utf8_lossy(&quiet.stdout));
    let eval =
        fleet(&["eval", "good.ron", "--policy", "supervisor", "--episodes", "2", "--seed", "3"], dir.path());
    let stdout = String::from_utf8_lossy(&eval.stdout);
    assert!(eval.status.success() && stdout.contains("seed 3"), "{stdout}");
    let eval = fleet(&["eval", "good.ron", "--policy", "supervisor", "--episodes", "2", "-q"], dir.path());
    let stdout = String::from_utf8_lossy(&eval.stdout);
    assert!(stdout.lines().count() == 1 && stdout.starts_with("2 episodes: success rate"), "{stdout}");
}

/// `eval --checkpoint` with a scene whose agent is not the checkpoint's says so once, naming the
/// checkpoint, and points at the run's own scene.ron.
#[test]
fn eval_with_another_scenes_checkpoint_suggests_the_runs_own_scene() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = scenes().join("navigation.ron");
    let scene = scene.to_str().expect("utf-8");
    let small = [
        "--steps",
        "20",
        "--set",
        "fleet.robots=10",
        "--set",
        "fleet.humans=2",
        "--set",
        "agent.pretraining.policy_steps=5",
        "--set",
        "agent.pretraining.critic_steps=5",
        "--set",
        "agent.hidden=[8, 8]",
    ];
    let run = fleet(&[&["run", scene, "--out", "r", "-q"], &small[..]].concat(), dir.path());
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let eval =
        fleet(&["eval", scene, "--policy", "agent", "--checkpoint", "r", "--episodes", "2"], dir.path());
    let stderr = String::from_utf8_lossy(&eval.stderr);
    assert!(!eval.status.success(), "{stderr}");
    assert!(stderr.contains("was made for another environment or network"), "{stderr}");
    assert_eq!(stderr.matches("r/checkpoints/final").count(), 1, "the checkpoint named once: {stderr}");
    assert!(stderr.contains("`fleet eval r/scene.ron --policy agent --checkpoint r`"), "{stderr}");
    let own = fleet(
        &["eval", "r/scene.ron", "--policy", "agent", "--checkpoint", "r", "--episodes", "2", "-q"],
        dir.path(),
    );
    assert!(own.status.success(), "{}", String::from_utf8_lossy(&own.stderr));
}

/// Every subcommand that reads a scene takes the same overrides and `-q`, with the same words.
#[test]
fn every_subcommand_that_reads_a_scene_has_the_same_flags() {
    let dir = tempfile::tempdir().expect("temp dir");
    let help = |sub: &str| {
        let out = fleet(&[sub, "--help"], dir.path());
        assert!(out.status.success(), "{sub} --help: {}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout).expect("utf-8")
    };
    let line = |text: &str, flag: &str| -> Option<String> {
        text.lines()
            .find(|l| l.trim_start().starts_with(flag))
            .map(|l| l.split_whitespace().skip(2).collect::<Vec<_>>().join(" "))
    };
    let run = help("run");
    for sub in ["run", "check", "eval", "serve", "sweep", "schedule"] {
        let text = help(sub);
        for flag in ["--steps <STEPS>", "--set <PATH=VALUE>", "-q, --quiet"] {
            assert!(line(&text, flag).is_some(), "`fleet {sub}` has no {flag}:\n{text}");
        }
        if sub != "sweep" {
            assert_eq!(
                line(&text, "--seed <SEED>"),
                line(&run, "--seed <SEED>"),
                "`fleet {sub} --seed` differs from run's"
            );
        }
    }
    // A corrective study's seed and executions, and its resolved scene.
    let sanding = scenes().join("sanding.ron");
    let out = fleet(
        &["check", sanding.to_str().expect("utf-8"), "--print", "--seed", "9", "--steps", "12"],
        dir.path(),
    );
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed = String::from_utf8(out.stdout).expect("utf-8");
    assert!(printed.contains("seed: 9,") && printed.contains("executions: 12,"), "{printed}");
    let path = write(dir.path(), "printed.ron", &printed);
    let again = fleet(&["check", path.to_str().expect("utf-8"), "--print"], dir.path());
    assert_eq!(
        String::from_utf8(again.stdout).expect("utf-8"),
        printed,
        "the printed study is a fixed point"
    );
}

/// A program that uses the library without its tools (`default-features = false`) links neither
/// the server's crates nor the plotting one; the `fleet` binary's build has both.
#[test]
fn the_library_without_its_tools_links_neither_axum_zenoh_nor_plotters() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let tree = |features: &[&str]| -> Vec<String> {
        let out = Command::new(&cargo)
            .args(["tree", "-p", "fleet", "-e", "normal", "--prefix", "none", "--offline", "--locked"])
            .args(features)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("cargo tree runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).expect("utf-8");
        text.lines().filter_map(|l| l.split_whitespace().next()).map(str::to_owned).collect()
    };
    let bare = tree(&["--no-default-features"]);
    for tool in ["axum", "tokio", "hyper", "plotters", "zenoh"] {
        assert!(!bare.iter().any(|c| c == tool), "the library without its tools depends on {tool}");
    }
    assert!(bare.iter().any(|c| c == "fleet-framework"), "{bare:?}");
    let full = tree(&[]);
    for tool in ["axum", "plotters", "zenoh"] {
        assert!(full.iter().any(|c| c == tool), "the full library leaves out {tool}: {full:?}");
    }
}

/// The `fleet` binary's build, the Python package's and the tests' give every crate they share
/// the same features, so that none is built twice: `pip install ./python` after `cargo build
/// --release` reuses the command line's dependencies (a crate low in the graph with one feature
/// more rebuilt bevy and candle for the wheel).
#[test]
fn the_command_line_the_python_package_and_the_tests_share_their_crates_features() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let features = |args: &[&str]| -> std::collections::BTreeMap<String, String> {
        let out = Command::new(&cargo)
            .args(["tree", "-f", "{p} [{f}]", "--prefix", "none", "--offline", "--locked"])
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .expect("cargo tree runs");
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).expect("utf-8");
        text.lines()
            .filter_map(|l| {
                let (package, rest) = l.split_once(" [")?;
                let name_version: Vec<&str> = package.split_whitespace().take(2).collect();
                Some((name_version.join(" "), rest.split(']').next()?.to_owned()))
            })
            .collect()
    };
    let binary = features(&["-p", "fleet", "-e", "normal,build"]);
    let python = features(&["-p", "fleet-python", "-e", "normal,build"]);
    let tests = features(&["--workspace", "-e", "normal,build,dev"]);
    assert!(binary.len() > 100 && binary.contains_key("candle-core v0.11.1"), "{binary:?}");
    for (other, name) in [(&python, "the Python package"), (&tests, "the tests")] {
        let differ: Vec<String> = binary
            .iter()
            .filter_map(|(k, f)| {
                other.get(k).filter(|g| *g != f).map(|g| format!("{k}: [{f}] against [{g}]"))
            })
            .collect();
        assert!(differ.is_empty(), "the binary's build and {name}'s differ in:\n{}", differ.join("\n"));
    }
}

/// No public signature of the crates returns `Result<_, String>`: errors are typed (a public
/// function or type alias, or a method of a public trait). Private helpers may keep strings.
/// The Rust sources of every crate of the workspace: the root's `src/` and each member's, the
/// members read from the root manifest, so that a crate added later is scanned too.
fn workspace_sources(root: &Path) -> Vec<std::path::PathBuf> {
    let manifest = std::fs::read_to_string(root.join("Cargo.toml")).expect("the root manifest");
    let members = manifest
        .lines()
        .find_map(|l| l.trim().strip_prefix("members = ["))
        .expect("the workspace's members on one line");
    let mut dirs = vec![root.join("src")];
    for member in members.trim_end_matches(']').split(',') {
        dirs.push(root.join(member.trim().trim_matches('"')).join("src"));
    }
    assert!(dirs.len() > 8, "the members are read: {dirs:?}");
    let mut files = Vec::new();
    for dir in dirs {
        sources(&dir, &mut files);
    }
    files
}

/// The Rust files under `dir`, recursively.
fn sources(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("a source folder").flatten() {
        let path = entry.path();
        if path.is_dir() {
            sources(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The human models are plugins: the core never names one (it reads the resources of
/// `fleet_framework::humans`), and no plugin orders its systems against another's by name —
/// they join the step's sets and sub-sets only.
#[test]
fn the_core_never_names_a_human_model_and_plugins_only_join_sets() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let code = |line: &str| {
        let t = line.trim_start();
        !(t.starts_with("//") || t.starts_with("///") || t.starts_with("//!"))
    };
    let models =
        ["crate::people", "crate::team", "crate::connectivity", "crate::latency", "crate::reset_time"];
    let core =
        ["core", "allocation", "metrics", "environment", "dataset", "priority", "agent", "fleet", "humans"];
    let mut found = Vec::new();
    for file in core {
        let path = root.join("framework/src").join(format!("{file}.rs"));
        let text = std::fs::read_to_string(&path).expect("a core source");
        for (n, line) in text.lines().enumerate().filter(|(_, l)| code(l)) {
            if models.iter().any(|m| line.contains(m)) {
                found.push(format!("framework/src/{file}.rs:{}: {}", n + 1, line.trim()));
            }
        }
    }
    let files = workspace_sources(root);
    for file in &files {
        let text = std::fs::read_to_string(file).expect("source");
        for (n, line) in text.lines().enumerate().filter(|(_, l)| code(l)) {
            if line.contains(".before(") || line.contains(".after(") {
                let shown = file.strip_prefix(root).unwrap_or(file).display();
                found.push(format!("{shown}:{}: {}", n + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "the core names a model, or a plugin orders itself by name:\n{}",
        found.join("\n")
    );
}

#[test]
fn no_public_signature_returns_a_string_error() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // The Python crate's functions are Python's, whose errors are exceptions.
    let files: Vec<_> =
        workspace_sources(root).into_iter().filter(|f| !f.starts_with(root.join("python"))).collect();
    assert!(files.len() > 50, "the crates' sources are read: {}", files.len());
    let returns_string = |line: &str| {
        line.split_once("->").is_some_and(|(_, ret)| ret.contains("Result<") && ret.contains(", String>"))
            || (line.contains("type ") && line.contains("Result<") && line.contains(", String>"))
    };
    let mut found = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).expect("source");
        let mut in_public_trait = false;
        let lines: Vec<&str> = text.lines().collect();
        for (n, line) in lines.iter().enumerate() {
            let code = line.trim_start();
            if line.starts_with("pub trait ") {
                in_public_trait = true;
            } else if *line == "}" {
                in_public_trait = false;
            }
            let public = code.starts_with("pub fn ") || code.starts_with("pub type ");
            let trait_method = in_public_trait && code.starts_with("fn ");
            if !(public || trait_method) {
                continue;
            }
            // The whole signature, over as many lines as it takes.
            let mut signature = String::new();
            for next in &lines[n..] {
                signature.push_str(next.trim());
                signature.push(' ');
                if next.contains('{') || next.trim_end().ends_with(';') {
                    break;
                }
            }
            if returns_string(&signature) {
                found.push(format!(
                    "{}:{}: {signature}",
                    file.strip_prefix(root).unwrap_or(file).display(),
                    n + 1
                ));
            }
        }
    }
    assert!(found.is_empty(), "public signatures with a string error:\n{}", found.join("\n"));
    // The check sees such a signature where there is one.
    assert!(returns_string("pub fn check(&self) -> Result<(), String> {"));
    assert!(!returns_string("pub fn check(&self) -> Result<(), ConfigError> {"));
    assert!(returns_string("pub fn build( &self, name: &str, ) -> Result<Box<dyn Sampler>, String> { "));
}

/// A learner with offline data says how its pretraining went; one without any (robots of one's
/// own, known by their spaces) takes no pretraining step and says nothing of it. (Neither fleet
/// has robots: each ends before its first step, after pretraining.)
#[test]
fn pretraining_is_announced_only_when_there_is_offline_data() {
    let dir = tempfile::tempdir().expect("temp dir");
    let run = |scene: &str, extra: &[&str]| {
        let port =
            std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("addr").port();
        let mut args: Vec<String> = vec!["run".into(), scenes().join(scene).display().to_string()];
        let listen = format!("environment.listen=tcp/127.0.0.1:{port}");
        for set in extra.iter().copied().chain(["environment.join_wait_s=0.2", listen.as_str()]) {
            args.extend(["--set".to_owned(), set.to_owned()]);
        }
        args.extend(["--out".into(), "run".into()]);
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let output = fleet(&refs, dir.path());
        let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
        assert!(stderr.contains("the run did not start: no robot joined"), "{stderr}");
        stderr
    };
    let learner = small_learner();
    let small: Vec<&str> = learner.iter().map(String::as_str).collect();
    let with = run("remote_navigation.ron", &small);
    assert!(with.contains("pretrained the policy: 5 steps"), "{with}");
    let without = run("own_robots.ron", &["agent.hidden=[16,16]"]);
    assert!(!without.contains("pretrain"), "{without}");
}
