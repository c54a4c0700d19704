//! `fleet sweep --engine slurm` on a real Slurm cluster: the smoke sweep as a job array collected
//! to the local engine's bytes, a task cancelled mid-cell reported failed and resubmitted to the
//! bytes of an uninterrupted cell, and the derived-budget chain as two dependent arrays.
//!
//! They need Slurm's commands and a cluster that answers: `.ci/slurm-cluster` installs Debian's
//! packages and starts a one-node one. `.ci/run` starts it and sets `FLEET_REQUIRE_SLURM=1`, so
//! there a missing cluster fails these tests; elsewhere they say on stderr that they skip.

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn fleet(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(args)
        .current_dir(cwd)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .output()
        .expect("fleet runs")
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Whether a Slurm cluster answers; without one, fails when `FLEET_REQUIRE_SLURM` is set and
/// otherwise says that the test skips (on the terminal, past the test harness's capture).
fn cluster(test: &str) -> bool {
    let up = Command::new("sinfo").args(["-h", "-o", "%T"]).output().is_ok_and(|o| {
        o.status.success() && String::from_utf8_lossy(&o.stdout).lines().any(|l| !l.starts_with("down"))
    });
    if up {
        return true;
    }
    assert!(
        std::env::var_os("FLEET_REQUIRE_SLURM").is_none(),
        "no Slurm cluster answers `sinfo`: .ci/slurm-cluster installs and starts one"
    );
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {test}: no Slurm cluster on this machine (`sudo .ci/slurm-cluster` starts a one-node one)"
    );
    false
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Waits until `fleet sweep DIR --status` has no cell running or pending; returns its report.
fn wait_for_cells(dir: &Path, cwd: &Path) -> String {
    let start = Instant::now();
    loop {
        let status = ok(&fleet(&["sweep", &dir.display().to_string(), "--status"], cwd));
        let head = status.lines().next().unwrap_or_default().to_owned();
        if !head.contains("running") && !head.contains("pending") {
            return status;
        }
        assert!(start.elapsed() < Duration::from_secs(900), "the cells did not end in 15 minutes:\n{status}");
        std::thread::sleep(Duration::from_millis(500));
    }
}

fn submissions(dir: &Path) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join("slurm/submissions.json")).expect("submissions");
    serde_json::from_str::<serde_json::Value>(&text).expect("json").as_array().expect("a list").clone()
}

fn write_sweep(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(format!("{name}.ron"));
    std::fs::write(&path, text).expect("write the sweep");
    path
}

#[test]
fn the_smoke_sweep_runs_as_a_job_array_and_collects_to_the_local_engines_bytes() {
    if !cluster("the_smoke_sweep_runs_as_a_job_array") {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let smoke = root().join("scenes/sweeps/smoke.ron").display().to_string();
    let out = dir.path().join("cluster");
    let out_arg = out.display().to_string();
    let submitted = ok(&fleet(
        &[
            "sweep",
            &smoke,
            "--engine",
            "slurm",
            "--out",
            &out_arg,
            "--cells-per-task",
            "3",
            "--max-running",
            "2",
        ],
        dir.path(),
    ));
    assert!(
        submitted.contains("submitted job ") && submitted.contains("8 cells in 3 array tasks"),
        "{submitted}"
    );
    let script = std::fs::read_to_string(out.join("slurm/array-1.sh")).expect("script");
    assert!(script.contains("#SBATCH --array=0-2%2"), "{script}");
    let record = submissions(&out);
    assert_eq!(record.len(), 1);
    assert_eq!(record[0]["tasks"], serde_json::json!([[0, 1, 2], [3, 4, 5], [6, 7]]));

    let status = wait_for_cells(&out, dir.path());
    assert!(status.starts_with("smoke: 8 cells — 8 done"), "{status}");
    // Each task ran its own three (or two) cells, in its own output file.
    let job = record[0]["job"].as_str().expect("job id");
    // A cell is done when its summary is written; its task says so in its log when all its
    // cells are, a moment later (longer on a loaded host).
    let log_path = out.join(format!("slurm/logs/{job}_2.out"));
    let start = Instant::now();
    let log = loop {
        let log = std::fs::read_to_string(&log_path).unwrap_or_default();
        if log.contains("cells/03-random-m-3-s2: finished") || start.elapsed() > Duration::from_secs(120) {
            break log;
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    assert!(log.contains("cells/03-random-m-3-s1: finished") && !log.contains("00-c-u-r"), "{log}");

    let collected = ok(&fleet(&["sweep", &out_arg, "--collect"], dir.path()));
    assert!(collected.contains("8 of 8 cells collected"), "{collected}");
    let local = dir.path().join("local");
    ok(&fleet(&["sweep", &smoke, "--out", &local.display().to_string(), "--jobs", "2"], dir.path()));
    for file in ["aggregate.csv", "summary.md", "plot.svg", "plot.png", "manifest.json"] {
        assert!(
            std::fs::read(out.join(file)).expect("cluster output")
                == std::fs::read(local.join(file)).expect("local"),
            "{file} differs between the Slurm and the local engine"
        );
    }
    // Submitting again finds nothing to do.
    let again = ok(&fleet(&["sweep", &smoke, "--engine", "slurm", "--out", &out_arg], dir.path()));
    assert!(again.contains("all 8 cells have finished, nothing to submit"), "{again}");
    assert_eq!(submissions(&out).len(), 1);
}

#[test]
fn a_task_cancelled_mid_cell_is_reported_failed_and_resubmitted_to_the_same_outputs() {
    if !cluster("a_task_cancelled_mid_cell") {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    // Two cells long enough to be cancelled midway, saving a state every 2,000 steps.
    let sweep = write_sweep(
        dir.path(),
        "long",
        &format!(
            r#"Sweep(
    scene: "{}",
    seeds: [1, 2],
    set: ["agent=Expert((noise: 0.8))", "fleet.robots=10", "fleet.humans=2", "fleet.steps=100000", "checkpoint_every=2000"],
    presets: [(name: "Random", allocation: Random((threshold: 0.6)))],
)
"#,
            root().join("scenes/navigation.ron").display()
        ),
    );
    let out = dir.path().join("cluster");
    let out_arg = out.display().to_string();
    ok(&fleet(&["sweep", &sweep.display().to_string(), "--engine", "slurm", "--out", &out_arg], dir.path()));
    let job = submissions(&out)[0]["job"].as_str().expect("job id").to_owned();
    let id = "00-random-s2";
    let state = out.join("cells").join(format!("{id}.incomplete/state.bin"));
    let start = Instant::now();
    while !state.is_file() {
        assert!(start.elapsed() < Duration::from_secs(600), "cell {id} saved no state in 10 minutes");
        std::thread::sleep(Duration::from_millis(100));
    }
    // Submitting again while the cells run leaves them to their tasks.
    let again = ok(&fleet(
        &["sweep", &sweep.display().to_string(), "--engine", "slurm", "--out", &out_arg],
        dir.path(),
    ));
    assert!(again.contains("left to the tasks of earlier submissions") && again.contains(id), "{again}");
    assert_eq!(submissions(&out).len(), 1, "a running cell was submitted twice");
    let cancel = Command::new("scancel").arg(format!("{job}_1")).output().expect("scancel runs");
    assert!(cancel.status.success(), "{}", String::from_utf8_lossy(&cancel.stderr));

    let status = wait_for_cells(&out, dir.path());
    assert!(status.starts_with("long: 2 cells — 1 done, 1 failed"), "{status}");
    let failed = status.lines().find(|l| l.contains(&format!("cells/{id}"))).expect("the cell's line");
    assert!(failed.contains(&format!("failed   cells/{id}  (task {job}_1: CANCELLED")), "{status}");
    assert!(failed.contains("exit code"), "{status}");
    assert!(status.contains("CANCELLED AT"), "the log's last lines are shown:\n{status}");
    assert!(state.is_file(), "the cancelled cell's state is kept");

    let resubmitted = ok(&fleet(&["sweep", &out_arg, "--resubmit-failed"], dir.path()));
    assert!(resubmitted.contains("1 cells in 1 array tasks"), "{resubmitted}");
    let status = wait_for_cells(&out, dir.path());
    assert!(status.starts_with("long: 2 cells — 2 done"), "{status}");
    let second = submissions(&out)[1]["job"].as_str().expect("job id").to_owned();
    let log = std::fs::read_to_string(out.join(format!("slurm/logs/{second}_0.out"))).expect("task log");
    assert!(log.contains(&format!("resumed  {id} from its saved state")), "{log}");

    // The same metrics as the cell run whole, here.
    let whole = dir.path().join("whole");
    let scene = out.join("cells").join(id).join("scene.ron");
    ok(&fleet(
        &["run", &scene.display().to_string(), "--out", &whole.display().to_string(), "--quiet"],
        dir.path(),
    ));
    for file in ["metrics.csv", "scene.ron"] {
        assert!(
            std::fs::read(out.join("cells").join(id).join(file)).expect("cell")
                == std::fs::read(whole.join(file)).expect("whole"),
            "{file} of the resubmitted cell differs from an uninterrupted run"
        );
    }
    let again = ok(&fleet(&["sweep", &out_arg, "--resubmit-failed"], dir.path()));
    assert!(again.contains("no failed cells to resubmit"), "{again}");
}

#[test]
fn the_derived_budget_chain_runs_as_two_dependent_arrays_with_the_local_values() {
    if !cluster("the_derived_budget_chain") {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let sweep = root().join("tests/fixtures/derived.ron");
    let sweep_arg = sweep.display().to_string();
    let out = dir.path().join("cluster");
    let out_arg = out.display().to_string();
    let submitted = ok(&fleet(&["sweep", &sweep_arg, "--engine", "slurm", "--out", &out_arg], dir.path()));
    let record = submissions(&out);
    assert_eq!(record.len(), 2, "{submitted}");
    let first = record[0]["job"].as_str().expect("job id");
    assert_eq!(record[0]["tasks"], serde_json::json!([[0], [1]]));
    assert_eq!(record[1]["tasks"], serde_json::json!([[2], [3], [4], [5]]));
    assert_eq!(record[1]["after"], serde_json::json!([first]));
    assert!(submitted.contains(&format!("4 cells in 4 array tasks, after {first}")), "{submitted}");

    let status = wait_for_cells(&out, dir.path());
    assert!(status.starts_with("derived: 6 cells — 6 done"), "{status}");
    ok(&fleet(&["sweep", &out_arg, "--collect"], dir.path()));

    let local = dir.path().join("local");
    ok(&fleet(&["sweep", &sweep_arg, "--out", &local.display().to_string(), "--jobs", "2"], dir.path()));
    let manifest = std::fs::read_to_string(out.join("manifest.json")).expect("manifest");
    assert_eq!(manifest, std::fs::read_to_string(local.join("manifest.json")).expect("local manifest"));
    let values: serde_json::Value = serde_json::from_str(&manifest).expect("json");
    assert!(values["derived"][0]["value"].as_f64().is_some_and(|v| v > 0.0), "{manifest}");
    for cell in values["cells"].as_array().expect("cells") {
        let id = cell["id"].as_str().expect("id");
        for file in ["scene.ron", "metrics.csv"] {
            assert!(
                std::fs::read(out.join("cells").join(id).join(file)).expect("cluster")
                    == std::fs::read(local.join("cells").join(id).join(file)).expect("local"),
                "cells/{id}/{file} differs between the engines"
            );
        }
    }
    for file in ["aggregate.csv", "summary.md"] {
        assert!(
            std::fs::read(out.join(file)).expect("cluster")
                == std::fs::read(local.join(file)).expect("local"),
            "{file} differs between the engines"
        );
    }
}

/// `--engine slurm --prepare` writes the array's script and submits nothing; `--check` shows the
/// script; the `sbatch` line the hint prints runs the cells; preparing again counts them finished.
#[test]
fn a_prepared_array_submitted_with_the_printed_sbatch_line_runs_its_cells() {
    if !cluster("a_prepared_array_submitted_with_the_printed_sbatch_line_runs_its_cells") {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let smoke = root().join("scenes/sweeps/smoke.ron").display().to_string();
    let out = dir.path().join("prepared");
    let out_arg = out.display().to_string();
    let args = ["sweep", &smoke, "--engine", "slurm", "--out", &out_arg, "--cells-per-task", "4"];
    let checked = ok(&fleet(&[&args[..], &["--check"]].concat(), dir.path()));
    assert!(checked.contains("#SBATCH --array=0-1") && checked.contains("slurm/prepared-1.sh"), "{checked}");
    assert!(!out.exists(), "--check wrote {}", out.display());
    let prepared = ok(&fleet(&[&args[..], &["--prepare"]].concat(), dir.path()));
    assert!(
        prepared.contains("8 cells, 0 finished, 8 to run; 1 array script written, nothing submitted"),
        "{prepared}"
    );
    let script = out.canonicalize().expect("the directory").join("slurm/prepared-1.sh");
    assert_eq!(
        std::fs::read_to_string(&script).expect("the script"),
        checked.split_once("):\n").expect("the shown script").1
    );
    assert!(!out.join("slurm/submissions.json").exists(), "--prepare submitted");
    let line = prepared.lines().find_map(|l| l.trim().strip_prefix("sbatch ")).expect("an sbatch line");
    assert_eq!(line, script.display().to_string());
    let submitted = Command::new("sbatch").arg(line).output().expect("sbatch runs");
    assert!(submitted.status.success(), "{}", String::from_utf8_lossy(&submitted.stderr));
    let start = Instant::now();
    while std::fs::read_dir(out.join("slurm/exit")).map_or(0, |d| d.count()) < 2 {
        assert!(start.elapsed() < Duration::from_secs(900), "the two tasks did not end in 15 minutes");
        std::thread::sleep(Duration::from_millis(500));
    }
    let again = ok(&fleet(&[&args[..], &["--prepare"]].concat(), dir.path()));
    assert!(again.contains("8 cells, 8 finished, 0 to run; no script written"), "{again}");
    let collected = ok(&fleet(&["sweep", &out_arg, "--collect"], dir.path()));
    assert!(collected.contains("8 of 8 cells collected"), "{collected}");
}
