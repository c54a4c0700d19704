//! Crash-safe runs: a run killed at any point (between steps, in the middle of writing its state)
//! and resumed with `fleet run --resume` ends with the same outputs as one never interrupted; a
//! damaged or foreign state is refused by name, with nothing changed.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use crate::common;

fn fleet(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fleet")).args(args).current_dir(cwd).output().expect("fleet runs")
}

fn scenes() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A run of a shipped scene, small enough for a test and long enough to be killed midway; a
/// state is saved every 25 steps.
fn args<'a>(scene: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec![
        "run",
        scene,
        "--trace",
        "--steps",
        "200",
        "--set",
        "fleet.robots=60",
        "--set",
        "fleet.humans=6",
        "--set",
        "agent=Expert((noise: 0.6))",
        "--set",
        "checkpoint_every=25",
    ];
    args.extend_from_slice(extra);
    args
}

/// `summary.json` without its wall-clock fields and the learner's measured rates, which no two
/// runs share (a resumed run's `learner` also counts only the steps after the resume).
fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary");
    let mut value: serde_json::Value = serde_json::from_str(&text).expect("json");
    let object = value.as_object_mut().expect("object");
    object.remove("wall_seconds");
    object.remove("steps_per_second");
    object.remove("learner");
    value
}

fn assert_same_run(a: &Path, b: &Path) {
    for file in ["scene.ron", "metrics.csv", "trace.jsonl"] {
        let (x, y) = (std::fs::read(a.join(file)).expect("a"), std::fs::read(b.join(file)).expect("b"));
        assert!(x == y, "{file} differs between {} and {}", a.display(), b.display());
    }
    assert_eq!(summary(a), summary(b));
    let mut left: Vec<_> = std::fs::read_dir(b).expect("list").flatten().map(|e| e.file_name()).collect();
    left.sort();
    assert_eq!(
        left,
        ["human_data.bin", "metrics.csv", "scene.ron", "summary.json", "trace.jsonl"],
        "no state left behind"
    );
    assert!(std::fs::read(a.join("human_data.bin")).ok() == std::fs::read(b.join("human_data.bin")).ok());
}

/// Starts the run and kills it (SIGKILL) once its progress has passed `after` steps.
fn kill_after(args: &[&str], cwd: &Path, after: u64) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(args)
        .arg("--progress-lines")
        .current_dir(cwd)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet starts");
    let stderr = BufReader::new(child.stderr.take().expect("stderr"));
    for line in stderr.lines() {
        let line = line.expect("line");
        let done = line.strip_prefix("progress ").and_then(|r| r.split(' ').next()?.parse::<u64>().ok());
        if done.is_some_and(|d| d >= after) {
            child.kill().expect("kill");
            break;
        }
    }
    let status = child.wait().expect("wait");
    assert!(!status.success(), "the run finished before it was killed");
}

/// Runs `args` with `FLEET_FAILPOINT` set, which stops the process as a crash would.
fn crash(args: &[&str], cwd: &Path, failpoint: &str) {
    let o = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(args)
        .env("FLEET_FAILPOINT", failpoint)
        .current_dir(cwd)
        .output()
        .expect("fleet runs");
    assert!(!o.status.success(), "the run did not stop at {failpoint}");
}

#[test]
fn a_crashed_run_resumes_to_the_outputs_of_an_uninterrupted_one() {
    let dir = tempfile::tempdir().expect("temp dir");
    for scene in ["navigation.ron", "navigation_random.ron"] {
        let path = scenes().join(scene);
        let path = path.to_str().expect("utf-8");
        let whole = format!("whole-{scene}");
        ok(&fleet(&args(path, &["--out", &whole, "--quiet"]), dir.path()));
        // Before the first state (after 25 steps), on a state's step, and between two.
        for after in [10, 50, 137] {
            let out = format!("crashed-{after}-{scene}");
            crash(&args(path, &["--out", &out, "--quiet"]), dir.path(), &format!("after-step:{after}"));
            let incomplete = dir.path().join(format!("{out}.incomplete"));
            assert!(incomplete.is_dir() && !dir.path().join(&out).exists(), "the crashed run left its work");
            assert_eq!(incomplete.join("state.bin").is_file(), after >= 25, "{out}");
            let resumed = fleet(&resume_args(path, &out), dir.path());
            let stdout = ok(&resumed);
            if after >= 25 {
                // The crash comes after the step's rows and before its state.
                let saved = (after - 1) / 25 * 25;
                assert!(stdout.contains(&format!("(resumed after {saved} steps)")), "{after}: {stdout}");
            } else {
                assert!(String::from_utf8_lossy(&resumed.stderr).contains("starts again from step 0"));
            }
            assert_same_run(&dir.path().join(&whole), &dir.path().join(&out));
        }
    }
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Each physical task — its whole rapier world saved, contacts and joints included — resumes to
/// the outputs of the uninterrupted run.
#[test]
fn physical_tasks_resume_to_the_same_outputs() {
    let dir = tempfile::tempdir().expect("temp dir");
    for scene in ["cartpole.ron", "ball_balance.ron", "block_push_fleet.ron", "arm.ron"] {
        let path = scenes().join(scene);
        let path = path.to_str().expect("utf-8");
        let physical = |extra: &[&str]| -> Vec<String> {
            let mut a = vec![
                "run",
                path,
                "--trace",
                "--steps",
                "150",
                "--set",
                "fleet.robots=10",
                "--set",
                "fleet.humans=2",
                "--set",
                "checkpoint_every=40",
                "--set",
                "agent=Expert((noise: 0.2))",
            ];
            a.extend_from_slice(extra);
            a.into_iter().map(str::to_owned).collect()
        };
        let (whole, crashed) = (format!("whole-{scene}"), format!("crashed-{scene}"));
        ok(&fleet(&refs(&physical(&["--out", &whole, "--quiet"])), dir.path()));
        crash(&refs(&physical(&["--out", &crashed, "--quiet"])), dir.path(), "after-step:110");
        let resumed = ok(&fleet(&refs(&physical(&["--resume", &crashed, "--quiet"])), dir.path()));
        assert!(resumed.contains("(resumed after 80 steps)"), "{scene}: {resumed}");
        assert_same_run(&dir.path().join(&whole), &dir.path().join(&crashed));
    }
}

/// A learning run — ensemble, safety critic, D growing from teleoperation, Adam's moments,
/// checkpoints on the way — resumes to the same outputs and the same checkpoints.
#[test]
fn a_learning_run_resumes_to_the_same_outputs_and_checkpoints() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = scenes().join("navigation.ron");
    let path = path.to_str().expect("utf-8");
    let learning = |extra: &[&'static str]| {
        let mut a = vec![
            "run",
            path,
            "--trace",
            "--steps",
            "120",
            "--set",
            "fleet.robots=16",
            "--set",
            "fleet.humans=3",
            "--set",
            "checkpoint_every=40",
            "--set",
            "allocation.warmup=10",
            "--set",
            "agent.hidden=[32, 32]",
            "--set",
            "agent.batch_size=32",
            "--set",
            "agent.pretraining=(demonstrations: 100, policy_steps: 20, constraint_data: 200, critic_steps: 20)",
        ];
        a.extend_from_slice(extra);
        a
    };
    ok(&fleet(&learning(&["--out", "whole", "--quiet"]), dir.path()));
    crash(&learning(&["--out", "crashed", "--quiet"]), dir.path(), "after-step:100");
    let resumed = ok(&fleet(&learning(&["--resume", "crashed", "--quiet"]), dir.path()));
    assert!(resumed.contains("(resumed after 80 steps)"), "{resumed}");
    let (whole, crashed) = (dir.path().join("whole"), dir.path().join("crashed"));
    for file in ["scene.ron", "metrics.csv", "trace.jsonl"] {
        assert!(
            std::fs::read(whole.join(file)).ok() == std::fs::read(crashed.join(file)).ok(),
            "{file} differs"
        );
    }
    assert_eq!(summary(&whole), summary(&crashed));
    assert!(summary(&whole)["dataset_size"].as_u64().is_some_and(|d| d > 0), "D grew from teleoperation");
    // The last step's checkpoint is `final`, not also `step-120`.
    assert!(!whole.join("checkpoints/step-120").exists() && whole.join("checkpoints/final").is_dir());
    for step in ["step-40", "step-80", "final"] {
        for file in ["policy.safetensors", "critics.safetensors", "agent.json"] {
            let name = format!("checkpoints/{step}/{file}");
            assert!(
                std::fs::read(whole.join(&name)).ok() == std::fs::read(crashed.join(&name)).ok(),
                "{name} differs"
            );
        }
    }
}

/// Every teleoperated pair is in `human_data.bin` once its step is reported: a crash between two
/// saved states loses none, and the resumed run's log holds them all, in the same order, as D does.
#[test]
fn no_teleoperated_pair_is_lost_in_a_crash() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = scenes().join("navigation.ron");
    let path = path.to_str().expect("utf-8");
    // An agent that asks for help everywhere: humans teleoperate from the first step.
    let teleop = |extra: &[&'static str]| {
        let mut a = args(path, extra);
        a.extend(["--set", "agent=Expert((noise: 0.6, uncertainty: 1.0))"]);
        a
    };
    ok(&fleet(&teleop(&["--out", "whole", "--quiet"]), dir.path()));
    crash(&teleop(&["--out", "crashed", "--quiet"]), dir.path(), "after-step:137");
    let logged = fleet_driver::run::human_log::read(&dir.path().join("crashed.incomplete/human_data.bin"))
        .expect("log");
    // Pairs of the steps after the last state (after 125 steps) are there.
    assert_eq!(logged.last().map(|p| p.t), Some(136), "the crashed step's pairs were logged");
    assert!(logged.iter().filter(|p| p.t >= 125).count() > 10);
    ok(&fleet(
        &{
            let mut a = teleop(&["--quiet"]);
            a.extend(["--resume", "crashed"]);
            a
        },
        dir.path(),
    ));
    let all = fleet_driver::run::human_log::read(&dir.path().join("crashed/human_data.bin")).expect("log");
    assert_eq!(&all[..logged.len()], &logged[..], "every pair logged before the crash is in D");
    let d = summary(&dir.path().join("crashed"))["dataset_size"].as_u64().expect("size");
    assert_eq!(all.len() as u64, d, "the log holds D");
    assert_same_run(&dir.path().join("whole"), &dir.path().join("crashed"));
}

/// A real SIGKILL, wherever it lands, is no different.
#[test]
fn a_run_killed_with_sigkill_resumes_to_the_same_outputs() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = scenes().join("navigation.ron");
    let path = path.to_str().expect("utf-8");
    let long = |extra: &[&'static str]| {
        let mut a = args(path, extra);
        let steps = a.iter().position(|&x| x == "--steps").expect("steps") + 1;
        a[steps] = "3000";
        a
    };
    ok(&fleet(&long(&["--out", "whole", "--quiet"]), dir.path()));
    kill_after(&long(&["--out", "killed"]), dir.path(), 300);
    ok(&fleet(&long(&["--resume", "killed", "--quiet"]), dir.path()));
    assert_same_run(&dir.path().join("whole"), &dir.path().join("killed"));
}

#[test]
fn a_crash_while_the_state_is_written_leaves_the_previous_state_to_resume_from() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = scenes().join("navigation.ron");
    let path = path.to_str().expect("utf-8");
    ok(&fleet(&args(path, &["--out", "whole", "--quiet"]), dir.path()));
    // The third state write (after 75 steps) stops the process halfway through, as a crash would.
    let crashed = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(args(path, &["--out", "crashed", "--quiet"]))
        .env("FLEET_FAILPOINT", "state-write:3")
        .current_dir(dir.path())
        .output()
        .expect("fleet runs");
    assert!(!crashed.status.success());
    let incomplete = dir.path().join("crashed.incomplete");
    assert!(incomplete.join("state.bin.tmp").is_file(), "the crash was in the write");
    // The work directory's own name works too.
    let resumed = ok(&fleet(&resume_args(path, "crashed.incomplete"), dir.path()));
    assert!(resumed.contains("(resumed after 50 steps)"), "{resumed}");
    assert_same_run(&dir.path().join("whole"), &dir.path().join("crashed"));
}

/// `fleet run SCENE --resume DIR` with the options and overrides the run was started with.
fn resume_args<'a>(path: &'a str, dir: &'a str) -> Vec<&'a str> {
    args(path, &["--resume", dir, "--quiet"])
}

/// Everything under `dir`, with contents, to tell whether a refused resume changed anything.
fn contents(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(dir)
        .expect("list")
        .flatten()
        .map(|e| (e.path(), std::fs::read(e.path()).expect("read")))
        .collect();
    out.sort();
    out
}

#[test]
fn a_damaged_or_foreign_state_is_refused_by_name_and_nothing_changes() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = scenes().join("navigation.ron");
    let path = path.to_str().expect("utf-8");
    let crash = |out: &str| {
        let o = Command::new(env!("CARGO_BIN_EXE_fleet"))
            .args(args(path, &["--out", out, "--quiet"]))
            .env("FLEET_FAILPOINT", "state-write:4")
            .current_dir(dir.path())
            .output()
            .expect("fleet runs");
        assert!(!o.status.success());
        dir.path().join(format!("{out}.incomplete"))
    };
    let refused = |args: &[&str], needles: &[&str], work: &Path| {
        let before = contents(work);
        let o = fleet(args, dir.path());
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{args:?} resumed");
        for needle in needles {
            assert!(stderr.contains(needle), "`{needle}` not in: {stderr}");
        }
        assert!(contents(work) == before, "{args:?} changed the run's directory");
    };

    // A state whose bytes changed, or cut short.
    let work = crash("flipped");
    let state = work.join("state.bin");
    let mut bytes = std::fs::read(&state).expect("state");
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x10;
    std::fs::write(&state, &bytes).expect("flip");
    refused(
        &resume_args(path, "flipped"),
        &[
            "flipped.incomplete/state.bin",
            "checksum does not match",
            "`--out DIR --force` in place of `--resume DIR`",
        ],
        &work,
    );
    std::fs::write(&state, &bytes[..100]).expect("cut");
    refused(&resume_args(path, "flipped"), &["state.bin", "checksum"], &work);

    // Another scene, or another seed, than the run's.
    let work = crash("other");
    let mut other = resume_args(path, "other");
    other.extend(["--set", "fleet.humans=5"]);
    refused(&other, &["other.incomplete/scene.ron", "another scene", "humans: 5"], &work);
    let mut seed = resume_args(path, "other");
    seed.extend(["--seed", "9"]);
    refused(&seed, &["another scene", "seed: 9"], &work);

    // An output shortened after the state was saved.
    let metrics = work.join("metrics.csv");
    std::fs::write(&metrics, "t\n").expect("shorten");
    refused(&resume_args(path, "other"), &["other.incomplete/metrics.csv", "shorter than", "--force"], &work);

    // Nothing to resume.
    let o = fleet(&resume_args(path, "nowhere"), dir.path());
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("nowhere.incomplete: no interrupted run")
    );
    ok(&fleet(&args(path, &["--out", "done", "--quiet"]), dir.path()));
    let o = fleet(&resume_args(path, "done"), dir.path());
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("the run is complete"));
}

/// A run of `navigation_random.ron` with `sets` as extra overrides, whole and crashed after step
/// 137 then resumed: asserts the two are the same run and returns the whole one's trace lines.
fn resumes_the_same_with(sets: &[&str]) -> Vec<serde_json::Value> {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = scenes().join("navigation_random.ron");
    let path = path.to_str().expect("utf-8");
    let with = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = args(path, extra).into_iter().map(str::to_owned).collect();
        for set in sets {
            a.extend(["--set".to_owned(), (*set).to_owned()]);
        }
        a
    };
    ok(&fleet(&refs(&with(&["--out", "whole", "--quiet"])), dir.path()));
    crash(&refs(&with(&["--out", "crashed", "--quiet"])), dir.path(), "after-step:137");
    ok(&fleet(&refs(&with(&["--resume", "crashed", "--quiet"])), dir.path()));
    assert_same_run(&dir.path().join("whole"), &dir.path().join("crashed"));
    let trace = std::fs::read_to_string(dir.path().join("whole/trace.jsonl")).expect("trace");
    trace.lines().map(|l| serde_json::from_str(l).expect("JSON")).collect()
}

#[test]
fn a_run_with_outages_resumes_to_the_same_outages() {
    let trace = resumes_the_same_with(&["connectivity=Some((outage: 0.05, recovery: 0.2))"]);
    let outages = trace
        .iter()
        .filter(|step| step["reachable"].as_array().is_some_and(|r| r.iter().any(|v| v == false)))
        .count();
    assert!(outages > 100, "{outages} steps with a robot out of reach");
}

#[test]
fn a_run_with_drawn_reset_lengths_resumes_to_the_same_resets() {
    // A noisier fleet than the other runs here, so that it violates and resets often.
    let trace =
        resumes_the_same_with(&["reset_time=Geometric((min: 2, mean: 6.0))", "agent=Expert((noise: 2.0))"]);
    let lengths: std::collections::BTreeSet<u64> = trace
        .iter()
        .flat_map(|step| step["reset_length"].as_array().cloned().unwrap_or_default())
        .filter_map(|v| v.as_u64())
        .filter(|l| *l > 0)
        .collect();
    assert!(lengths.len() >= 3, "drawn lengths: {lengths:?}");
}

#[test]
fn a_run_with_latency_and_different_people_resumes_to_the_same_run() {
    let team = "team=(groups: [(humans: 3, teleop: Noise(0.3)), (humans: 3, \
                reset_time: Some(Geometric((min: 2, mean: 5.0))), shift: Some((on: 70, off: 30)), \
                breaks: Some((start: 0.01, end: 0.1)))], matching: SkilledFirst)";
    let trace =
        resumes_the_same_with(&["latency=Uniform((low: 0, high: 3))", team, "agent=Expert((noise: 2.0))"]);
    let switching = trace
        .iter()
        .filter(|step| step["latency"].as_array().is_some_and(|l| l.iter().any(|v| v.as_u64() > Some(0))))
        .count();
    let off_duty = trace
        .iter()
        .filter(|step| step["available"].as_array().is_some_and(|a| a.iter().any(|v| v == false)))
        .count();
    assert!(
        switching > 100 && off_duty > 100,
        "{switching} steps with latencies, {off_duty} with someone off duty"
    );
}

/// Running the same command again after a crash keeps the interrupted run: it is refused with
/// the way to continue it (`--resume`) or to discard it (`--force`), and nothing is removed;
/// `--resume` then finishes it as an uninterrupted run would.
#[test]
fn the_same_command_after_a_crash_keeps_the_interrupted_run_and_says_how_to_continue() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = scenes().join("navigation.ron");
    let scene = scene.to_str().expect("utf-8");
    ok(&fleet(&args(scene, &["--out", "whole"]), dir.path()));
    crash(&args(scene, &["--out", "r"]), dir.path(), "after-step:120");
    let before = contents(&dir.path().join("r.incomplete"));
    let again = fleet(&args(scene, &["--out", "r"]), dir.path());
    assert!(!again.status.success(), "the same command must not start over");
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(
        stderr.contains("r.incomplete: an interrupted run is here (its state saved after 100 steps)")
            && stderr.contains("--resume r")
            && stderr.contains("--force"),
        "{stderr}"
    );
    assert_eq!(contents(&dir.path().join("r.incomplete")), before, "nothing removed or written");
    ok(&fleet(&args(scene, &["--resume", "r"]), dir.path()));
    assert_same_run(&dir.path().join("whole"), &dir.path().join("r"));
    // --force starts over instead.
    crash(&args(scene, &["--out", "f"]), dir.path(), "after-step:60");
    ok(&fleet(&args(scene, &["--out", "f", "--force"]), dir.path()));
    assert_same_run(&dir.path().join("whole"), &dir.path().join("f"));
}

/// A disk that fills mid-run: the run stops with an error naming the file it could not write and
/// a non-zero exit, leaves no final directory, keeps its last saved state, and once there is room
/// again resumes to the uninterrupted run's bytes. It runs on a small filesystem of its own
/// (`FLEET_SMALL_DISK`, a 16 MiB tmpfs that `.ci/run` mounts), filled with a ballast file to about
/// 6 MiB of room.
#[test]
fn a_full_disk_stops_the_run_cleanly_and_it_resumes_once_there_is_room() {
    let Some((disk, _alone)) = common::small_disk() else { return };
    let dir = tempfile::tempdir_in(&disk).expect("a directory on the small disk");
    // Fill the disk, then free 6 MiB: the run's trace (about 3 KB a step here) runs out of room
    // after some 2,000 steps, past its saved states at 500, 1,000 and 1,500.
    let ballast = common::fill_leaving(dir.path(), 6);
    let scene = scenes().join("navigation.ron");
    let scene = scene.to_str().expect("utf-8");
    let run = |extra: &[&str], cwd: &Path| {
        let mut all = vec!["run", scene, "--trace", "--quiet", "--steps", "4000"];
        all.extend(["--set", "agent=Expert((noise: 0.5))", "--set", "checkpoint_every=500"]);
        all.extend(extra);
        fleet(&all, cwd)
    };
    let full = run(&["--out", "run"], dir.path());
    let stderr = String::from_utf8_lossy(&full.stderr);
    assert_eq!(full.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("run.incomplete/trace.jsonl") && stderr.contains("No space left on device"),
        "{stderr}"
    );
    assert!(!dir.path().join("run").exists(), "no final directory from a run that did not finish");
    assert!(dir.path().join("run.incomplete/state.bin").is_file(), "its last saved state is kept");

    // Room again: the run resumes from that state to the bytes of one never interrupted.
    std::fs::remove_file(&ballast).expect("free the disk");
    let resumed = run(&["--resume", "run"], dir.path());
    assert!(ok(&resumed).contains("(resumed after"), "from its saved state");
    let elsewhere = tempfile::tempdir().expect("temp dir");
    ok(&run(&["--out", "whole"], elsewhere.path()));
    for file in ["metrics.csv", "trace.jsonl", "human_data.bin"] {
        let read = |d: &Path| std::fs::read(d.join(file)).expect("output");
        assert!(read(&dir.path().join("run")) == read(&elsewhere.path().join("whole")), "{file} differs");
    }
}
