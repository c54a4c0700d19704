//! An independent checker of docs/DESIGN.md's Fleet-DAgger rules on a run's `trace.jsonl` and
//! `metrics.csv`, written from the rules' text rather than from the allocator's code.

#![allow(dead_code, clippy::needless_range_loop)]

use std::path::Path;

use serde::Deserialize;

/// One line of `trace.jsonl`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TraceStep {
    pub t: u64,
    pub rank: Vec<usize>,
    pub human_of: Vec<i64>,
    pub mode: Vec<String>,
    pub constraint: Vec<bool>,
    pub success: Vec<bool>,
    /// With the outage model only: whether each robot could be reached this step.
    #[serde(default)]
    pub reachable: Vec<bool>,
    /// With drawn reset lengths only: each resetting robot's t_R for this reset (0 otherwise).
    #[serde(default)]
    pub reset_length: Vec<u64>,
    /// With switching latency only: the latency of each robot's current assignment (0 without a
    /// human).
    #[serde(default)]
    pub latency: Vec<u64>,
    /// With shifts or breaks only: whether each human is on duty this step.
    #[serde(default)]
    pub available: Vec<bool>,
}

impl TraceStep {
    /// Whether robot `i` could be reached (always, without the outage model).
    pub fn reachable(&self, i: usize) -> bool {
        self.reachable.get(i).copied().unwrap_or(true)
    }

    /// Whether human `h` is on duty (always, without shifts or breaks).
    pub fn available(&self, h: i64) -> bool {
        usize::try_from(h).ok().and_then(|h| self.available.get(h).copied()).unwrap_or(true)
    }

    /// The latency of robot `i`'s assignment (0 without the latency model).
    pub fn latency(&self, i: usize) -> u64 {
        self.latency.get(i).copied().unwrap_or(0)
    }
}

/// The small filesystem of the full-disk tests (`FLEET_SMALL_DISK`, a 16 MiB tmpfs that
/// `.ci/run` mounts), one test at a time: each fills it to leave itself a few MiB of room.
/// `None` (the test skips, saying so) unless `FLEET_REQUIRE_SMALL_DISK` is set.
pub fn small_disk() -> Option<(std::path::PathBuf, std::sync::MutexGuard<'static, ()>)> {
    static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let Some(disk) = std::env::var_os("FLEET_SMALL_DISK") else {
        assert!(
            std::env::var_os("FLEET_REQUIRE_SMALL_DISK").is_none(),
            "FLEET_REQUIRE_SMALL_DISK is set, FLEET_SMALL_DISK is not"
        );
        eprintln!(
            "skipped: FLEET_SMALL_DISK names no small filesystem for the full-disk test (.ci/run mounts one)"
        );
        return None;
    };
    Some((disk.into(), ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())))
}

/// Fills the filesystem of `dir` a MiB at a time with a ballast file, then frees `room` MiB of
/// it; returns the ballast's path.
pub fn fill_leaving(dir: &std::path::Path, room: u64) -> std::path::PathBuf {
    use std::io::Write;
    let ballast = dir.join("ballast");
    let mut chunks = 0;
    let mut file = std::fs::File::create(&ballast).expect("ballast");
    let mib = vec![0u8; 1 << 20];
    while file.write_all(&mib).and_then(|()| file.sync_all()).is_ok() {
        chunks += 1;
    }
    assert!(chunks >= room, "the small disk holds {chunks} MiB");
    file.set_len((chunks - room) << 20).expect("free room");
    file.sync_all().expect("sync");
    ballast
}

/// The rules' parameters.
#[derive(Clone, Copy, Debug)]
pub struct Rules {
    pub robots: usize,
    pub humans: usize,
    pub min_teleop: u64,
    pub hard_reset: u64,
}

#[derive(Clone, Copy, Debug)]
struct Assignment {
    human: i64,
    start: u64,
    started_with_reset: bool,
    /// Steps of switching latency at its start.
    latency: u64,
}

impl Assignment {
    /// Held by the rules at `t` whatever the ranking: through the switching latency, then a
    /// teleoperation for t_T more steps (a reset is held by the constraint flag).
    fn held_at(&self, t: u64, min_teleop: u64) -> bool {
        let minimum = if self.started_with_reset { 0 } else { min_teleop };
        t - self.start < self.latency + minimum
    }
}

pub fn read_trace(path: &Path) -> Vec<TraceStep> {
    std::fs::read_to_string(path)
        .expect("trace.jsonl exists")
        .lines()
        .map(|l| serde_json::from_str(l).expect("each trace line is a step object"))
        .collect()
}

pub fn read_metrics(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).expect("metrics.csv exists");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("t,successes,hard_resets,violations,idle_time,human_actions,switches,reward,rohe,waiting_time")
    );
    lines.map(|l| l.split(',').map(str::to_owned).collect()).collect()
}

/// Which robots the rules hold at each step (a reset under way, or a teleoperation within t_T of
/// its first step), from the trace alone: such robots keep their human whatever the ranking.
pub fn held_per_step(rules: Rules, trace: &[TraceStep]) -> Vec<Vec<bool>> {
    let n = rules.robots;
    let mut current: Vec<Option<Assignment>> = vec![None; n];
    let mut out = Vec::with_capacity(trace.len());
    for step in trace {
        let t = step.t;
        let held: Vec<bool> = (0..n)
            .map(|i| {
                step.reachable(i)
                    && current[i].is_some_and(|a| {
                        step.available(a.human) && (step.constraint[i] || a.held_at(t, rules.min_teleop))
                    })
            })
            .collect();
        for i in 0..n {
            let h = step.human_of[i];
            if h < 0 {
                current[i] = None;
            } else if current[i].is_none_or(|a| a.human != h) {
                current[i] = Some(Assignment {
                    human: h,
                    start: t,
                    started_with_reset: step.constraint[i],
                    latency: step.latency(i),
                });
            }
        }
        out.push(held);
    }
    out
}

/// How an environment credits successes and reward.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(dead_code)]
pub enum Credit {
    /// One success per flagged step, reward 1 per success (navigation).
    Sparse,
    /// One success per flagged step, any reward (dense rewards).
    Episodes,
    /// Block pushing's 4-robot setup (`successes: Credit`): 5 per flagged step (the goal) plus 0
    /// or 1 per other moving step; reward equals the successes.
    Pushes,
    /// Block pushing at fleet scale: one success per flagged step (a goal reached), and the
    /// reward is the credit (5 per goal plus 0 or 1 per other moving step).
    Goals,
}

/// Checks every rule on the trace, and that the metrics are what the trace implies.
/// Returns the totals it derived (successes, hard resets, violations, idle, human actions, switches);
/// idle is the paper's idle time, every robot-step in a constraint state (waiting or being reset).
#[allow(dead_code)]
pub fn check(rules: Rules, trace: &[TraceStep], metrics: &[Vec<String>]) -> [u64; 6] {
    check_with(rules, Credit::Sparse, trace, metrics)
}

/// [`check`] for an environment that credits successes as `credit` says.
pub fn check_with(rules: Rules, credit: Credit, trace: &[TraceStep], metrics: &[Vec<String>]) -> [u64; 6] {
    let n = rules.robots;
    assert_eq!(trace.len(), metrics.len(), "one metrics row per trace step");
    let mut current: Vec<Option<Assignment>> = vec![None; n];
    let mut reset_steps = vec![0u64; n];
    // Resets cut short by a loss of contact, waiting for a human to finish them.
    let mut cut_short = vec![false; n];
    // The length of each robot's reset under way, when lengths are drawn.
    let mut length_of = vec![0u64; n];
    let mut reset_finished = vec![false; n];
    let mut previous_human = vec![-1i64; n];
    let mut previous_constraint: Option<Vec<bool>> = None;
    let mut previous_mode: Vec<String> = vec!["robot".into(); n];
    let mut moving_steps = 0u64;
    let [mut successes, mut hard_resets, mut violations, mut idle, mut human_actions, mut switches] =
        [0u64; 6];
    let mut waiting = 0u64;

    for (k, step) in trace.iter().enumerate() {
        let t = step.t;
        assert_eq!(t, k as u64, "steps are consecutive from 0");
        for v in [step.human_of.len(), step.mode.len(), step.constraint.len(), step.success.len()] {
            assert_eq!(v, n, "t={t}: one entry per robot");
        }
        let ctx = |what: &str| format!("t={t}: {what}\n  step: {step:?}");

        // Constraint transitions: only a finished hard reset leaves a constraint state; only a
        // robot that moved can enter one.
        if let Some(prev) = &previous_constraint {
            for i in 0..n {
                if prev[i] && !step.constraint[i] {
                    assert!(
                        reset_finished[i],
                        "{}",
                        ctx(&format!("robot {i} left a constraint state without a hard reset"))
                    );
                }
                if !prev[i] && step.constraint[i] {
                    assert!(
                        matches!(previous_mode[i].as_str(), "robot" | "teleop"),
                        "{}",
                        ctx(&format!("robot {i} entered a constraint state without moving"))
                    );
                    violations += 1;
                }
                if reset_finished[i] {
                    assert!(
                        !step.constraint[i],
                        "{}",
                        ctx(&format!("robot {i} is still in a constraint state after its reset"))
                    );
                }
            }
        }
        reset_finished.iter_mut().for_each(|f| *f = false);

        // One human per robot and one robot per human.
        let mut robot_of = vec![None; rules.humans];
        for (i, &h) in step.human_of.iter().enumerate() {
            if h >= 0 {
                let h = h as usize;
                assert!(h < rules.humans, "{}", ctx(&format!("human {h} does not exist")));
                assert!(robot_of[h].is_none(), "{}", ctx(&format!("human {h} helps two robots")));
                robot_of[h] = Some(i);
            } else {
                assert_eq!(h, -1, "{}", ctx("no human is written -1"));
            }
        }

        // Nobody off duty helps; a latency stays what it was drawn for the whole assignment.
        for i in 0..n {
            let h = step.human_of[i];
            assert!(h < 0 || step.available(h), "{}", ctx(&format!("human {h}, off duty, helps robot {i}")));
            if h < 0 {
                assert_eq!(step.latency(i), 0, "{}", ctx(&format!("robot {i} has no human and a latency")));
            } else if let Some(a) = current[i].filter(|a| a.human == h) {
                assert_eq!(step.latency(i), a.latency, "{}", ctx(&format!("robot {i}'s latency changed")));
            }
        }
        // The human taking over a robot: the first `latency` steps of an assignment.
        let switching = |i: usize| {
            let start = current[i].filter(|a| a.human == step.human_of[i]).map_or(t, |a| a.start);
            step.human_of[i] >= 0 && t - start < step.latency(i)
        };

        // Modes follow from the human (once it acts) and the constraint.
        for i in 0..n {
            let expected = match (step.human_of[i] >= 0 && !switching(i), step.constraint[i]) {
                (true, true) => "reset",
                (true, false) => "teleop",
                (false, true) => "idle",
                (false, false) => "robot",
            };
            assert_eq!(step.mode[i], expected, "{}", ctx(&format!("mode of robot {i}")));
        }

        // Held robots keep their human; a robot out of reach is cut off, held or not.
        let mut held = vec![false; n];
        for i in 0..n {
            if let Some(a) = current[i]
                && step.reachable(i)
                && step.available(a.human)
                && (step.constraint[i] || a.held_at(t, rules.min_teleop))
            {
                held[i] = true;
                assert_eq!(
                    step.human_of[i],
                    a.human,
                    "{}",
                    ctx(&format!("robot {i} is held and must keep human {}", a.human))
                );
            }
        }
        let held_count = held.iter().filter(|h| **h).count();

        // Free humans go to the highest-ranked robots not held, in rank order; nobody else gets one.
        let mut seen = vec![false; n];
        for &r in &step.rank {
            assert!(r < n, "{}", ctx("ranked robot exists"));
            assert!(!seen[r], "{}", ctx(&format!("robot {r} ranked twice")));
            seen[r] = true;
        }
        let on_duty = (0..rules.humans as i64).filter(|&h| step.available(h)).count();
        let free = on_duty - held_count;
        let served: Vec<usize> =
            step.rank.iter().copied().filter(|&r| !held[r] && step.reachable(r)).take(free).collect();
        let mut should_have = held.clone();
        for &r in &served {
            should_have[r] = true;
            if let Some(a) = current[r] {
                assert_eq!(
                    step.human_of[r],
                    a.human,
                    "{}",
                    ctx(&format!("robot {r} stays ranked high and keeps its human"))
                );
            }
        }
        for i in 0..n {
            assert_eq!(
                step.human_of[i] >= 0,
                should_have[i],
                "{}",
                ctx(&format!("whether robot {i} has a human"))
            );
        }

        // Update assignments, reset progress and metrics.
        for i in 0..n {
            let h = step.human_of[i];
            if h != previous_human[i] {
                switches += 1;
            }
            // A reset loses its human when the robot loses contact or the human goes off duty;
            // it keeps its progress for the next human.
            if reset_steps[i] > 0 && current[i].is_some_and(|a| a.human != h && !step.available(a.human)) {
                cut_short[i] = true;
            }
            if h < 0 {
                current[i] = None;
            } else if current[i].is_none_or(|a| a.human != h) {
                current[i] = Some(Assignment {
                    human: h,
                    start: t,
                    started_with_reset: step.constraint[i],
                    latency: step.latency(i),
                });
            }
            // Idle time counts every robot-step in a constraint state; waiting time, those with
            // no human on the robot.
            idle += u64::from(step.constraint[i]);
            match step.mode[i].as_str() {
                "reset" => {
                    // t_R: fixed, or this reset's drawn length, the same on every step of it.
                    let length = match step.reset_length.get(i) {
                        None => rules.hard_reset,
                        Some(&l) => {
                            assert!(l >= 1, "{}", ctx(&format!("robot {i} resets for {l} steps")));
                            if reset_steps[i] == 0 {
                                length_of[i] = l;
                            }
                            assert_eq!(
                                l,
                                length_of[i],
                                "{}",
                                ctx(&format!("robot {i}'s reset changed length"))
                            );
                            l
                        }
                    };
                    reset_steps[i] += 1;
                    if reset_steps[i] == length {
                        reset_finished[i] = true;
                        cut_short[i] = false;
                        reset_steps[i] = 0;
                        hard_resets += 1;
                    }
                }
                "idle" => {
                    // Only losing contact or its human cuts a reset short (or a new human still
                    // taking over); it keeps its progress, and the next human finishes it.
                    if reset_steps[i] > 0 && !step.reachable(i) {
                        cut_short[i] = true;
                    }
                    assert!(
                        reset_steps[i] == 0 || cut_short[i],
                        "{}",
                        ctx(&format!("robot {i} left mid-reset"))
                    );
                    waiting += 1;
                }
                _ => {}
            }
            if step.success[i] {
                assert!(
                    matches!(step.mode[i].as_str(), "robot" | "teleop"),
                    "{}",
                    ctx("only moving robots succeed")
                );
                successes += 1;
            }
            moving_steps += u64::from(matches!(step.mode[i].as_str(), "robot" | "teleop"));
            human_actions += u64::from(h >= 0);
        }
        previous_human.clone_from(&step.human_of);
        previous_mode.clone_from(&step.mode);
        previous_constraint = Some(step.constraint.clone());

        // The metrics row of this step. Violations during step t show in the next step's
        // constraint flags, so they are compared one row late.
        let row = &metrics[k];
        let num = |j: usize| {
            row[j].parse::<u64>().unwrap_or_else(|_| panic!("t={t}: column {j} is an integer: {row:?}"))
        };
        assert_eq!(num(0), t);
        let credited = num(1);
        match credit {
            Credit::Sparse | Credit::Episodes | Credit::Goals => {
                assert_eq!(credited, successes, "t={t}: successes")
            }
            Credit::Pushes => assert!(
                credited >= 5 * successes && credited <= 5 * successes + moving_steps,
                "t={t}: {credited} successes for {successes} goals in {moving_steps} moving robot-steps"
            ),
        }
        assert_eq!(num(2), hard_resets, "t={t}: hard_resets");
        assert_eq!(num(4), idle, "t={t}: idle_time");
        assert_eq!(num(9), waiting, "t={t}: waiting_time");
        assert_eq!(num(5), human_actions, "t={t}: human_actions");
        assert_eq!(num(6), switches, "t={t}: switches");
        if credit == Credit::Goals {
            let reward = row[7].parse::<f64>().expect("reward");
            assert!(
                reward >= 5.0 * successes as f64 && reward <= (5 * successes + moving_steps) as f64,
                "t={t}: a reward of {reward} for {successes} goals in {moving_steps} moving robot-steps"
            );
        } else if credit != Credit::Episodes {
            assert_eq!(
                row[7].parse::<f64>().expect("reward"),
                credited as f64,
                "t={t}: reward is the successes credited"
            );
        }
        if human_actions == 0 {
            assert_eq!(row[8], "", "t={t}: ROHE is empty before any help");
        } else {
            let rohe: f64 = row[8].parse().expect("rohe");
            let expected = credited as f64 / (human_actions as f64 / 100.0);
            assert!((rohe - expected).abs() <= 1e-9 * expected.max(1.0), "t={t}: rohe {rohe} vs {expected}");
        }
        if k > 0 {
            let prev_violations: u64 = metrics[k - 1][3].parse().expect("violations");
            assert_eq!(prev_violations, violations, "t={}: violations", t - 1);
        }
    }
    [successes, hard_resets, violations, idle, human_actions, switches]
}

/// Runs the scene at `scene` with `overrides` within `registry` (a program's own parts beside the
/// built-in ones), writing into `out` with a trace, as `fleet run --force` would.
pub fn run_with(
    registry: &fleet_framework::Registry,
    scene: &Path,
    overrides: &[String],
    out: &Path,
) -> fleet_driver::run::RunSummary {
    let resolved = registry.scope(|| fleet_driver::scene::load(scene, overrides)).expect("the scene loads");
    let options = fleet_driver::run::RunOptions {
        out: Some(out.to_owned()),
        trace: true,
        progress: fleet_driver::run::Progress::Quiet,
        force: true,
        ..Default::default()
    };
    registry.scope(|| fleet_driver::run::run(&resolved, &options)).expect("the scene runs")
}

/// Runs the scene of the fixture `tests/fixtures/<name>/` with a trace into `dir` and checks that
/// its outputs are the committed ones byte for byte (`scene.ron` against `resolved.ron`); a
/// difference names the file and its first differing line. Returns the run's directory.
pub fn run_matches_fixture(name: &str, dir: &Path) -> std::path::PathBuf {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures").join(name);
    let resolved = fleet_driver::scene::load(&fixture.join("scene.ron"), &[]).expect("valid scene");
    let out = dir.join("run");
    let options = fleet_driver::run::RunOptions {
        out: Some(out.clone()),
        trace: true,
        progress: fleet_driver::run::Progress::Quiet,
        ..Default::default()
    };
    fleet_driver::run::run(&resolved, &options).expect("run");
    let isa = fleet_policies::cpu::kernel_isa(&fleet_policies::cpu::features());
    for (written, kept) in [
        ("metrics.csv", "metrics.csv"),
        ("trace.jsonl", "trace.jsonl"),
        ("human_data.bin", "human_data.bin"),
        ("scene.ron", "resolved.ron"),
    ] {
        let now = std::fs::read(out.join(written)).expect("output");
        let before = std::fs::read(fixture.join(kept)).expect("fixture");
        if now != before {
            let line =
                now.split(|b| *b == b'\n').zip(before.split(|b| *b == b'\n')).position(|(x, y)| x != y);
            panic!(
                "{written} differs from tests/fixtures/{name}/{kept} (first at line {:?}; kernels: {isa})",
                line.map(|l| l + 1)
            );
        }
    }
    out
}

/// Runs `program run SCENE --trace --quiet ARGS…` in `dir` whole (`--out whole`), then again
/// crashed at `failpoint` (`FLEET_FAILPOINT`, e.g. `after-step:150`) and resumed with `--resume`,
/// and checks that the resumed run's outputs are the whole run's byte for byte.
pub fn crash_resumes_to_the_whole_run(
    program: &Path,
    scene: &Path,
    args: &[&str],
    failpoint: &str,
    dir: &Path,
) {
    let run = |extra: &[&str], failpoint: Option<&str>| {
        let mut command = std::process::Command::new(program);
        command.args(["run", scene.to_str().expect("utf-8"), "--trace", "--quiet"]).args(args);
        if let Some(point) = failpoint {
            command.env("FLEET_FAILPOINT", point);
        }
        command.args(extra).current_dir(dir).output().expect("the program runs")
    };
    let whole = run(&["--out", "whole"], None);
    assert!(whole.status.success(), "{}", String::from_utf8_lossy(&whole.stderr));
    // The crash midway resumes from the last saved state.
    let crashed = run(&["--out", "crashed"], Some(failpoint));
    assert!(!crashed.status.success(), "{}", String::from_utf8_lossy(&crashed.stdout));
    let resumed = run(&["--resume", "crashed"], None);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));
    assert!(String::from_utf8_lossy(&resumed.stdout).contains("(resumed after 1"), "from a saved state");
    for file in ["metrics.csv", "trace.jsonl", "human_data.bin"] {
        let read = |run: &str| std::fs::read(dir.join(run).join(file)).expect("output");
        assert!(read("whole") == read("crashed"), "{file} differs after the resume");
    }
}
