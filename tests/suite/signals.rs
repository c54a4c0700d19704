//! Signals on record: `fleet run --signals` writes every robot's estimates, rank and outcome into
//! `signals.bin` without moving a byte of what the run writes otherwise, resumes to the same
//! file, agrees with the trace, and `fleet signals` reads it (and refuses a run without it).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use fleet_framework::signals::{HEADER_BYTES, RECORD_BYTES, SAMPLE_EVERY};
use fleet_studies::signals::SignalsFile;

use crate::common;

fn fleet(args: &[&str], cwd: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_fleet")).args(args).current_dir(cwd).output().expect("fleet runs")
}

fn ok(o: &Output) -> String {
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron")
}

/// A small learning C.U.R. run on navigation: 16 robots, 3 humans, 120 steps, a state every 40.
fn learning<'a>(path: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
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
        "--quiet",
    ];
    a.extend_from_slice(extra);
    a
}

#[test]
fn signals_are_recorded_without_moving_a_byte_agree_with_the_trace_and_resume_to_the_same_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = scene();
    let path = path.to_str().expect("utf-8");
    ok(&fleet(&learning(path, &["--out", "plain"]), dir.path()));
    ok(&fleet(&learning(path, &["--out", "signals", "--signals"]), dir.path()));
    let (plain, signals) = (dir.path().join("plain"), dir.path().join("signals"));
    assert!(!plain.join("signals.bin").exists());
    for file in [
        "metrics.csv",
        "trace.jsonl",
        "checkpoints/final/policy.safetensors",
        "checkpoints/final/critics.safetensors",
    ] {
        assert!(
            std::fs::read(plain.join(file)).ok() == std::fs::read(signals.join(file)).ok(),
            "{file} moved"
        );
    }
    let bytes = std::fs::metadata(signals.join("signals.bin")).expect("signals.bin").len() as usize;
    assert_eq!(bytes, HEADER_BYTES + 120 * 16 * RECORD_BYTES);

    let file = SignalsFile::read(&signals.join("signals.bin")).expect("reads");
    assert_eq!((file.header.robots, file.header.min_teleop, file.steps), (16, 5, 120));
    assert_eq!(file.header.risk_threshold, 0.5, "C.U.R.'s r̂ from the scene");
    assert!(file.header.horizon > 0);
    let trace = common::read_trace(&signals.join("trace.jsonl"));
    let (mut asked, mut could_be_asked, mut risky) = (0, 0, 0);
    for (t, step) in trace.iter().enumerate() {
        for i in 0..16 {
            let r = file.records[t * 16 + i];
            assert_eq!(
                r.rank.map(|p| step.rank[p as usize]),
                r.rank.map(|_| i),
                "t = {t}, robot {i}: its place"
            );
            assert_eq!(step.rank.contains(&i), r.rank.is_some(), "t = {t}, robot {i}");
            assert_eq!(r.mode.as_str(), step.mode[i], "t = {t}, robot {i}");
            assert_eq!(
                (r.constraint, r.success),
                (step.constraint[i], step.success[i]),
                "t = {t}, robot {i}"
            );
            assert!((0.0..=1.0).contains(&r.risk) && r.uncertainty >= 0.0);
            if r.reasons.constraint {
                assert!(r.constraint, "ranked for C but not in a constraint state: t = {t}, robot {i}");
            }
            let sampled = (t as u64 + i as u64).is_multiple_of(SAMPLE_EVERY) && !r.constraint;
            could_be_asked += usize::from(sampled);
            asked += usize::from(r.disagreement.is_some());
            assert!(r.disagreement.is_none() || sampled, "asked out of turn: t = {t}, robot {i}");
            risky += usize::from(r.reasons.risk);
        }
    }
    assert_eq!(asked, could_be_asked, "the supervisor answers every sampled robot");
    assert!(asked > 100, "{asked}");
    assert!(risky > 0, "C.U.R. ranks some robots for risk after its warmup");

    // Resumed after a crash: the same file.
    let crash = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(learning(path, &["--out", "crashed", "--signals"]))
        .env("FLEET_FAILPOINT", "after-step:100")
        .current_dir(dir.path())
        .output()
        .expect("fleet runs");
    assert!(!crash.status.success());
    ok(&fleet(&learning(path, &["--resume", "crashed"]), dir.path()));
    assert!(
        std::fs::read(signals.join("signals.bin")).ok()
            == std::fs::read(dir.path().join("crashed/signals.bin")).ok(),
        "signals.bin differs after a resume"
    );

    // `fleet signals` reads it; a run without it is refused, naming the flag.
    let out = ok(&fleet(&["signals", "signals"], dir.path()));
    assert!(out.contains("| risk | a violation within 5 steps |"), "{out}");
    for file in ["signals.json", "signals.svg", "signals.png"] {
        assert!(signals.join(file).is_file(), "{file}");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(signals.join("signals.json")).expect("json"))
            .expect("JSON");
    assert_eq!(report["groups"][0]["signals"][0]["signal"], "risk");
    assert!(report["groups"][0]["signals"][0]["samples"].as_u64().is_some_and(|n| n > 1000));
    let refused = fleet(&["signals", "plain"], dir.path());
    assert!(!refused.status.success());
    let stderr = String::from_utf8_lossy(&refused.stderr);
    assert!(stderr.contains("signals.bin") && stderr.contains("--signals"), "{stderr}");
    assert!(!plain.join("signals.json").exists(), "nothing written");
}
