//! Robots that run elsewhere (`environment: Remote`): hosted by `fleet robots` in other
//! processes they give the run of the same robots hosted in the fleet's process byte for byte;
//! a robot that is killed or stopped is out of reach exactly while it is silent and the others go
//! on; unknown robots, wrong keys, garbage, oversize and old-version messages are refused and
//! survived; a robot may join late.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use fleet_robot::{Down, Up, protocol};
use zenoh::Wait;

use crate::common;

fn fleet() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fleet"))
}

/// A free TCP port on loopback (released before the fleet binds it).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("address").port()
}

/// Writes a Remote scene of `robots` robots into `dir` with its keys, listening on a free port;
/// returns the scene's path and the endpoint.
fn remote_scene(dir: &Path, robots: usize, task: &str, remote: &str, steps: u64) -> (PathBuf, String) {
    let keys: String = (0..robots).map(|i| format!("{i} key-of-robot-{i:04}\n")).collect();
    std::fs::write(dir.join("robots.keys"), keys).expect("write keys");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let humans = (robots / 4).max(1);
    let scene = format!(
        "Scene(\n    seed: 3,\n    fleet: (robots: {robots}, humans: {humans}, min_teleop: 3, hard_reset: 3, steps: {steps}),\n    \
         environment: Remote((task: {task}, keys: File(\"robots.keys\"), listen: \"{endpoint}\", name: \"test\", {remote})),\n    \
         agent: Expert((noise: 0.8)),\n    allocation: Random((threshold: 0.2)),\n)\n"
    );
    let path = dir.join("remote.ron");
    std::fs::write(&path, scene).expect("write scene");
    (path, endpoint)
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn host(scene: &Path, first: usize, robots: usize) -> Killed {
    let child = fleet()
        .args([
            "robots",
            scene.to_str().expect("utf-8"),
            "--first",
            &first.to_string(),
            "--robots",
            &robots.to_string(),
        ])
        .args(["--join-timeout", "120"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet robots starts");
    Killed(child)
}

fn run_fleet(scene: &Path, out: &Path, extra: &[&str]) -> Child {
    fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--trace", "--quiet", "--force", "--out"])
        .arg(out)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet run starts")
}

fn finish(child: Child) -> String {
    let out = child.wait_with_output().expect("fleet run ends");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "fleet run failed: {stderr}");
    stderr
}

fn same_bytes(a: &Path, b: &Path) {
    for file in ["metrics.csv", "trace.jsonl"] {
        let (x, y) = (std::fs::read(a.join(file)).expect("read"), std::fs::read(b.join(file)).expect("read"));
        if x != y {
            let line = x.split(|&c| c == b'\n').zip(y.split(|&c| c == b'\n')).position(|(p, q)| p != q);
            panic!("{file} differs between {} and {} (first at line {line:?})", a.display(), b.display());
        }
    }
}

fn rules(scene: &Path) -> common::Rules {
    let resolved = fleet_driver::scene::load(scene, &[]).expect("the scene loads");
    let f = &resolved.scene.fleet;
    common::Rules {
        robots: f.robots,
        humans: f.humans,
        min_teleop: u64::from(f.min_teleop),
        hard_reset: u64::from(f.hard_reset),
    }
}

/// The in-process run of the scene, and the same scene with its robots in `hosts` processes.
fn remote_equals_in_process(task: &str, credit: common::Credit, robots: usize, steps: u64, hosts: usize) {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, endpoint) =
        remote_scene(dir.path(), robots, task, "deadline_ms: 20000, join_wait_s: 120", steps);
    let local = dir.path().join("local");
    finish(run_fleet(&scene, &local, &["--set", "environment.hosting=InProcess"]));

    let remote = dir.path().join("remote");
    let fleet_run = run_fleet(&scene, &remote, &[]);
    let per = robots.div_ceil(hosts);
    let _hosts: Vec<Killed> = (0..hosts).map(|k| host(&scene, k * per, per.min(robots - k * per))).collect();
    let stderr = finish(fleet_run);
    assert!(
        stderr.lines().next().is_some_and(|l| l.contains(&endpoint)),
        "the endpoint comes first: {stderr}"
    );
    same_bytes(&local, &remote);

    // Not a run in which nothing happens: teleoperation and successes, by the rules.
    let trace = common::read_trace(&remote.join("trace.jsonl"));
    let metrics = common::read_metrics(&remote.join("metrics.csv"));
    let [successes, _, _, _, human_actions, _] = common::check_with(rules(&scene), credit, &trace, &metrics);
    assert!(successes > 0 && human_actions > 0, "{successes} successes, {human_actions} human actions");
    assert!(trace.iter().all(|s| s.reachable.iter().all(|&r| r)), "every robot answered in time");
}

#[test]
fn navigation_robots_in_other_processes_give_the_in_process_run_byte_for_byte() {
    remote_equals_in_process("Navigation((horizon: 150, noise: 0.25))", common::Credit::Sparse, 12, 300, 2);
}

#[test]
fn physical_robots_in_other_processes_give_the_in_process_run_byte_for_byte() {
    remote_equals_in_process("BallBalance(())", common::Credit::Episodes, 6, 120, 2);
}

/// Steps of the trace in which robot `r` was out of reach.
fn unreachable_steps(trace: &[common::TraceStep], r: usize) -> Vec<u64> {
    trace.iter().filter(|s| !s.reachable(r)).map(|s| s.t).collect()
}

fn wait_until_stepping(out: &Path) {
    let metrics = out.with_extension("incomplete").join("metrics.csv");
    let started = Instant::now();
    while std::fs::read_to_string(&metrics).map_or(0, |t| t.lines().count()) < 20 {
        assert!(started.elapsed() < Duration::from_secs(120), "the run never started stepping");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn signal(child: &Child, signal: &str) {
    let status = Command::new("kill").args([signal, &child.id().to_string()]).status().expect("kill runs");
    assert!(status.success());
}

#[test]
fn a_killed_robot_and_a_stopped_one_are_out_of_reach_while_silent_and_the_others_go_on() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, _) = remote_scene(
        dir.path(),
        6,
        "Navigation((horizon: 60, noise: 0.25))",
        "deadline_ms: 300, period_ms: 10, join_wait_s: 120, max_unreachable: 0.05",
        500,
    );
    let out = dir.path().join("run");
    let fleet_run = fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--trace", "--force", "--out"])
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet run starts");
    let _others = host(&scene, 0, 4);
    let stopped = host(&scene, 4, 1);
    let mut killed = host(&scene, 5, 1);
    wait_until_stepping(&out);
    signal(&stopped.0, "-STOP");
    std::thread::sleep(Duration::from_millis(1000));
    signal(&stopped.0, "-CONT");
    std::thread::sleep(Duration::from_millis(300));
    killed.0.kill().expect("kill");
    let ended = fleet_run.wait_with_output().expect("fleet run ends");
    let stderr = String::from_utf8_lossy(&ended.stderr).into_owned();
    let stdout = String::from_utf8_lossy(&ended.stdout).into_owned();
    // The fleet says what happened to its robots as it happens, and in its end table.
    assert!(stderr.contains("6 of 6 robots joined"), "{stderr}");
    assert!(
        stderr.contains("robot 4 out of reach") && stderr.contains("robot 4 reachable again"),
        "{stderr}"
    );
    assert!(stderr.contains("robot 5 out of reach"), "{stderr}");
    assert!(stdout.contains("unreachable time"), "{stdout}");
    // More robot-steps out of reach than the scene allows (5%): the run fails, saying so, and
    // keeps its outputs.
    assert!(!ended.status.success(), "{stderr}");
    assert!(stderr.contains("more than environment.max_unreachable allows (5.0%)"), "{stderr}");

    let trace = common::read_trace(&out.join("trace.jsonl"));
    assert_eq!(trace.len(), 500, "the run went to its end");
    common::check(rules(&scene), &trace, &common::read_metrics(&out.join("metrics.csv")));
    for r in 0..4 {
        assert_eq!(unreachable_steps(&trace, r), Vec::<u64>::new(), "robot {r} always answered");
    }
    // The stopped robot: out of reach in one stretch, then back.
    let stretch = unreachable_steps(&trace, 4);
    assert!(stretch.len() >= 20, "robot 4 out of reach for {} steps: {stderr}", stretch.len());
    assert!(stretch.windows(2).all(|w| w[1] == w[0] + 1), "one stretch: {stretch:?}");
    assert!(*stretch.last().expect("a stretch") < 499 && stretch[0] > 0, "{stretch:?}");
    // The killed robot: out of reach from some step to the end.
    let gone = unreachable_steps(&trace, 5);
    assert!(!gone.is_empty() && *gone.last().expect("steps") == 499, "{gone:?}");
    assert!(gone.windows(2).all(|w| w[1] == w[0] + 1), "{gone:?}");
    // No human is kept on a robot out of reach.
    for s in &trace {
        for r in 4..6 {
            assert!(s.reachable(r) || s.human_of[r] == -1, "t = {}: a human on unreachable robot {r}", s.t);
        }
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    let unreachable = summary["unreachable_time"].as_u64().expect("unreachable_time");
    assert_eq!(unreachable, (stretch.len() + gone.len()) as u64, "{summary}");
}

/// A run that no robot joins does not start, and leaves nothing behind.
#[test]
fn a_fleet_that_no_robot_joins_does_not_run() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, _) =
        remote_scene(dir.path(), 3, "Navigation((horizon: 60, noise: 0.25))", "join_wait_s: 0.5", 50);
    let out = dir.path().join("run");
    let ran =
        fleet().args(["run", scene.to_str().expect("utf-8"), "--out"]).arg(&out).output().expect("runs");
    let stderr = String::from_utf8_lossy(&ran.stderr);
    assert!(!ran.status.success(), "{stderr}");
    assert!(
        stderr.contains("the run did not start: no robot joined within environment.join_wait_s"),
        "{stderr}"
    );
    assert!(!out.exists() && !out.with_extension("incomplete").exists(), "nothing is written");
}

/// A port another program holds is found before anything else (pretraining among it) and said in
/// the fleet's words, with one to try instead; nothing of the build machine is in the message.
#[test]
fn a_taken_port_is_refused_before_pretraining_in_the_fleets_words() {
    let dir = tempfile::tempdir().expect("temp dir");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    let endpoint = format!("tcp/127.0.0.1:{}", taken.local_addr().expect("address").port());
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/remote_navigation.ron");
    let ran = fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--set"])
        .arg(format!("environment.listen={endpoint}"))
        .args(["--out", "run"])
        .current_dir(dir.path())
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&ran.stderr);
    assert!(!ran.status.success());
    assert!(
        stderr.contains(&format!(
            "field `environment.listen`: {endpoint} is in use; give another, e.g. --set environment.listen=tcp/127.0.0.1:"
        )),
        "{stderr}"
    );
    assert!(
        !stderr.contains("pretrain") && !stderr.contains(".cargo") && !stderr.contains(".rs:"),
        "{stderr}"
    );
    assert!(!dir.path().join("run").exists() && !dir.path().join("run.incomplete").exists());
}

/// A robot with a wrong key is refused alone: its host goes on with its other robots to the
/// end, and says at the end who took part and who was refused (and exits non-zero).
#[test]
fn a_host_keeps_its_good_robots_when_one_is_refused() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, _) = remote_scene(
        dir.path(),
        3,
        "Navigation((horizon: 60, noise: 0.25))",
        // The fleet waits out the join time for the refused robot, then runs with the others.
        "deadline_ms: 300, join_wait_s: 20, max_unreachable: 0.5",
        100,
    );
    // The host's own copy of the scene, whose keys file has a wrong key for robot 1.
    let keys: String = (0..3)
        .map(
            |i| if i == 1 { "1 not-the-key-0001\n".to_owned() } else { format!("{i} key-of-robot-{i:04}\n") },
        )
        .collect();
    std::fs::write(dir.path().join("wrong.keys"), keys).expect("keys");
    let text = std::fs::read_to_string(&scene).expect("scene").replace("robots.keys", "wrong.keys");
    let host_scene = dir.path().join("host.ron");
    std::fs::write(&host_scene, text).expect("scene");
    let out = dir.path().join("run");
    let fleet_run = run_fleet(&scene, &out, &[]);
    let hosted = fleet()
        .args(["robots", host_scene.to_str().expect("utf-8"), "--join-timeout", "120"])
        .output()
        .expect("fleet robots runs");
    let host_stderr = String::from_utf8_lossy(&hosted.stderr);
    let fleet_stderr = finish(fleet_run);
    assert!(
        host_stderr
            .contains("robot 1 refused by the fleet: wrong key; the host goes on with its 2 other robots"),
        "{host_stderr}"
    );
    assert!(
        host_stderr.contains(
            "the run is over (the fleet said so): 2 robots took part; refused: robot 1 (wrong key)"
        ),
        "{host_stderr}"
    );
    assert!(!hosted.status.success(), "a host with a refused robot says so by its status");
    assert!(fleet_stderr.contains("robot 1 refused: wrong key"), "{fleet_stderr}");
    let trace = common::read_trace(&out.join("trace.jsonl"));
    assert_eq!(trace.len(), 100);
    assert!(trace.iter().all(|s| s.reachable(0) || s.t == 0) && trace.iter().all(|s| !s.reachable(1)));
}

/// A host whose fleet went away without a word (killed) learns it from the fleet's liveliness
/// and exits, saying so; one stopped until its fleet's run was over exits too.
#[test]
fn a_host_that_outlives_its_fleet_exits_and_says_why() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, _) = remote_scene(
        dir.path(),
        2,
        "Navigation((horizon: 60, noise: 0.25))",
        "deadline_ms: 300, period_ms: 10, join_wait_s: 60, max_unreachable: 1.0",
        100_000,
    );
    let out = dir.path().join("run");
    let mut fleet_run = run_fleet(&scene, &out, &[]);
    let robots = host(&scene, 0, 2);
    wait_until_stepping(&out);
    fleet_run.kill().expect("kill the fleet");
    let _ = fleet_run.wait();
    let started = Instant::now();
    let mut child = robots;
    let status = loop {
        if let Some(status) = child.0.try_wait().expect("wait") {
            break status;
        }
        assert!(started.elapsed() < Duration::from_secs(60), "the host outlived its fleet");
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(child.0.stderr.as_mut().expect("stderr"), &mut stderr).expect("read");
    assert!(!status.success());
    assert!(stderr.contains("the fleet is gone without saying the run was over"), "{stderr}");

    // Stopped while its fleet ends, then let go: it exits.
    let (short, _) = remote_scene(
        dir.path(),
        2,
        "Navigation((horizon: 60, noise: 0.25))",
        "deadline_ms: 300, period_ms: 10, join_wait_s: 60, max_unreachable: 1.0",
        300,
    );
    let out = dir.path().join("run-short");
    let fleet_run = run_fleet(&short, &out, &[]);
    let mut stopped = host(&short, 0, 2);
    wait_until_stepping(&out);
    signal(&stopped.0, "-STOP");
    let _ = fleet_run.wait_with_output().expect("the fleet ends");
    signal(&stopped.0, "-CONT");
    let started = Instant::now();
    while stopped.0.try_wait().expect("wait").is_none() {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "the stopped host never learnt the run was over"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A zenoh session of the test's own, as a rogue or broken robot would have.
struct Rogue {
    session: zenoh::Session,
    replies: std::sync::mpsc::Receiver<(String, Vec<u8>)>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Rogue {
    fn connect(endpoint: &str) -> Self {
        let session = fleet_robot::robot_session(endpoint, None).expect("zenoh session");
        let (tx, replies) = std::sync::mpsc::channel();
        let subscriber = session
            .declare_subscriber("fleet/test/down/*")
            .callback(move |s| {
                let _ = tx.send((s.key_expr().as_str().to_owned(), s.payload().to_bytes().into_owned()));
            })
            .wait()
            .expect("subscriber");
        Self { session, replies, _subscriber: subscriber }
    }

    fn put(&self, robot: &str, bytes: Vec<u8>) {
        self.session.put(format!("fleet/test/up/{robot}"), bytes).wait().expect("put");
    }

    /// Sends `bytes` as robot `robot` until the fleet answers on its key with a message `want`
    /// accepts (the fleet may not be listening yet).
    fn ask(&self, robot: usize, bytes: Vec<u8>, want: impl Fn(&Down) -> bool) -> Down {
        let key = protocol::down_key("test", robot);
        let started = Instant::now();
        loop {
            assert!(started.elapsed() < Duration::from_secs(60), "no answer to robot {robot}");
            self.put(&robot.to_string(), bytes.clone());
            let until = Instant::now() + Duration::from_millis(300);
            while let Ok((k, reply)) =
                self.replies.recv_timeout(until.saturating_duration_since(Instant::now()))
            {
                if k == key
                    && let Ok(down) = Down::decode(&reply, protocol::MAX_MESSAGE)
                    && want(&down)
                {
                    return down;
                }
            }
        }
    }
}

fn reason(down: &Down) -> &str {
    match down {
        Down::Refused { reason } | Down::Error { reason } => reason,
        _ => "",
    }
}

#[test]
fn unknown_robots_wrong_keys_and_unreadable_messages_are_refused_and_a_late_robot_joins() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, endpoint) = remote_scene(
        dir.path(),
        3,
        "Navigation((horizon: 60, noise: 0.25))",
        // Robots 1 and 2 are refused or late by design: the run counts however long.
        "deadline_ms: 300, period_ms: 10, join_wait_s: 120, max_unreachable: 1.0",
        400,
    );
    // Robot 2 has no line in the keys file: it cannot join.
    std::fs::write(dir.path().join("robots.keys"), "0 key-of-robot-0000\n1 key-of-robot-0001\n")
        .expect("keys");
    let out = dir.path().join("run");
    let fleet_run = run_fleet(&scene, &out, &["--set", "environment.join_wait_s=2"]);
    let rogue = Rogue::connect(&endpoint);
    let is_error = |d: &Down| matches!(d, Down::Error { .. });
    let is_refusal = |d: &Down| matches!(d, Down::Refused { .. });
    let wrong = rogue.ask(1, Up::Hello { token: "not-the-key".into() }.encode(), is_refusal);
    assert_eq!(reason(&wrong), "wrong key");
    let keyless = rogue.ask(2, Up::Hello { token: "key-of-robot-0002".into() }.encode(), is_refusal);
    assert!(reason(&keyless).contains("no key"), "{keyless:?}");
    let garbage = rogue.ask(0, b"GET / HTTP/1.1\r\n\r\n".to_vec(), is_error);
    assert!(reason(&garbage).contains("not a fleet message"), "{garbage:?}");
    let big = rogue.ask(
        0,
        Up::Ready { session: 1, observation: vec![0.0; 100_000], constraint: false }.encode(),
        is_error,
    );
    assert!(reason(&big).contains("longer than"), "{big:?}");
    let mut old = Up::Hello { token: "key-of-robot-0000".into() }.encode();
    old[2] = 0;
    let old = rogue.ask(0, old, is_error);
    assert!(reason(&old).contains("protocol version 0"), "{old:?}");
    rogue.put("7", Up::Hello { token: "key-of-robot-0007".into() }.encode());
    rogue.put("robot-x", b"junk".to_vec());

    // Robot 0 is there from the start; robot 1 joins once the run is under way.
    let _first = host(&scene, 0, 1);
    wait_until_stepping(&out);
    let _late = host(&scene, 1, 1);
    let stderr = finish(fleet_run);
    assert!(stderr.contains("robot 1 refused: wrong key"), "{stderr}");
    assert!(
        stderr.contains("a message for robot \"7\" refused") && stderr.contains("\"robot-x\""),
        "{stderr}"
    );

    let trace = common::read_trace(&out.join("trace.jsonl"));
    assert!(trace.iter().all(|s| !s.reachable(2)), "robot 2 never joins");
    assert!(trace[0].reachable(0), "robot 0 is there from the start");
    let late = unreachable_steps(&trace, 1);
    assert!(!late.is_empty() && late[0] == 0 && late.windows(2).all(|w| w[1] == w[0] + 1), "{late:?}");
    assert!(late.len() < 380, "robot 1 joined and took part: {late:?}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert!(summary["refused_messages"].as_u64() >= Some(4), "{summary}");
    assert!(summary["unreadable_messages"].as_u64() >= Some(3), "{summary}");
}

/// A robot that stays where it is and never violates a constraint.
struct Still(usize);

impl fleet_robot::Body for Still {
    fn observe(&mut self, observation: &mut Vec<f32>) {
        observation.clear();
        observation.resize(self.0, 0.0);
    }
    fn constraint(&mut self) -> bool {
        false
    }
    fn supervise(&mut self, _action: &mut [f32]) {}
    fn step(&mut self, _action: &[f32]) -> fleet_robot::MoveOutcome {
        fleet_robot::MoveOutcome::default()
    }
    fn reset(&mut self) {}
}

/// Robot 0 of the test's fleet as a host runs one, on a rogue's session: it answers every
/// welcome with its first observation (the fleet may welcome it more than once before it joins)
/// and every command by the fleet's rules, and counts its moves.
struct Robot0<'a> {
    rogue: &'a Rogue,
    session: Option<(u64, u64)>,
    dims: (usize, usize),
}

impl<'a> Robot0<'a> {
    fn new(rogue: &'a Rogue) -> Self {
        Self { rogue, session: None, dims: (0, 0) }
    }

    /// Says hello until welcomed; returns the welcome's seed.
    fn join(&mut self) -> u64 {
        let hello = Up::Hello { token: "key-of-robot-0000".into() }.encode();
        let Down::Welcome { session, seed, observation_dims, action_dims } =
            self.rogue.ask(0, hello, |d| matches!(d, Down::Welcome { .. }))
        else {
            unreachable!("a welcome")
        };
        self.welcomed(session, seed, (observation_dims as usize, action_dims as usize));
        seed
    }

    fn welcomed(&mut self, session: u64, seed: u64, dims: (usize, usize)) {
        (self.session, self.dims) = (Some((session, seed)), dims);
        let ready = Up::Ready { session, observation: vec![0.0; dims.0], constraint: false };
        self.rogue.put("0", ready.encode());
    }

    /// Answers the next command of its session; returns it (`None`: the run is over).
    fn answer(&mut self) -> Option<fleet_robot::Command> {
        let until = Instant::now() + Duration::from_secs(60);
        while let Ok((_, bytes)) =
            self.rogue.replies.recv_timeout(until.saturating_duration_since(Instant::now()))
        {
            match Down::decode(&bytes, protocol::MAX_MESSAGE) {
                Ok(Down::Welcome { session, seed, observation_dims, action_dims }) => {
                    self.welcomed(session, seed, (observation_dims as usize, action_dims as usize))
                }
                Ok(Down::Command(c)) if self.session.is_some_and(|(s, _)| s == c.session) => {
                    let report = fleet_robot::respond(&mut Still(self.dims.0), &c, self.dims.1);
                    self.rogue.put("0", Up::Report(report).encode());
                    return Some(c);
                }
                Ok(Down::Finished) => return None,
                _ => {}
            }
        }
        panic!("no command in a minute")
    }

    /// Answers commands until one that moves it; returns that one.
    fn answer_move(&mut self) -> fleet_robot::Command {
        loop {
            let c = self.answer().expect("the run goes on");
            if !matches!(c.act, fleet_robot::Act::Hold) {
                return c;
            }
        }
    }
}

/// A robot that joins again in the middle of an episode (its process restarted) begins a new
/// episode on its side, and the fleet's horizon counts that episode from its start: the
/// command that ends it by the horizon comes after exactly `horizon` moves. It simulates on
/// another seed than at its first join.
#[test]
fn a_robot_that_joins_again_begins_a_new_episode_in_the_fleets_clock_too() {
    let dir = tempfile::tempdir().expect("temp dir");
    let horizon = 20;
    let (scene, endpoint) = remote_scene(
        dir.path(),
        1,
        &format!("Navigation((horizon: {horizon}, noise: 0.25))"),
        // The robot is away while it restarts, by design.
        "deadline_ms: 1000, join_wait_s: 120, max_unreachable: 1.0",
        60,
    );
    let fleet_run = run_fleet(&scene, &dir.path().join("run"), &[]);
    let rogue = Rogue::connect(&endpoint);
    let mut robot = Robot0::new(&rogue);
    let seed = robot.join();
    for moves in 0..7 {
        assert!(!robot.answer_move().horizon, "no horizon after {moves} moves");
    }
    // The robot restarts mid-episode.
    let first = robot.session;
    let reseeded = robot.join();
    assert_ne!(robot.session, first);
    assert_ne!(reseeded, seed, "a robot that joins again simulates on another seed");
    let moves = (1..=horizon).find(|_| robot.answer_move().horizon);
    assert_eq!(moves, Some(horizon), "the episode after the new join lasts the horizon");
    while robot.answer().is_some() {}
    finish(fleet_run);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("run/summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(summary["robot_joins"].as_u64(), Some(2), "{summary}");
}

/// `fleet eval` of a Remote scene rolls the policy out on the robots' task simulated here: the
/// same episodes as the task's own scene gives, not a fleet of robots that never answer.
#[test]
fn eval_of_a_remote_scene_rolls_out_its_task() {
    let dir = tempfile::tempdir().expect("temp dir");
    let task = "Navigation((horizon: 150, noise: 0.25))";
    let (scene, _) = remote_scene(dir.path(), 4, task, "deadline_ms: 100", 10);
    let local = dir.path().join("local.ron");
    let text = std::fs::read_to_string(&scene).expect("scene");
    let line = text.lines().find(|l| l.contains("environment: Remote")).expect("the environment");
    std::fs::write(&local, text.replace(line, &format!("    environment: {task},"))).expect("write");
    let eval = |scene: &Path| {
        let o = fleet()
            .args(["eval", scene.to_str().expect("utf-8"), "--policy", "supervisor", "--episodes", "12"])
            .output()
            .expect("fleet eval");
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(o.status.success(), "{stdout}{}", String::from_utf8_lossy(&o.stderr));
        stdout
    };
    let (remote, local) = (eval(&scene), eval(&local));
    assert!(
        remote.lines().next().is_some_and(|l| l.contains("the remote robots' task simulated here")),
        "{remote}"
    );
    let result = |out: &str| out.lines().nth(1).map(str::to_owned);
    assert_eq!(result(&remote), result(&local), "{remote}{local}");
    assert!(!remote.contains("success rate 0.000"), "the supervisor reaches the goal: {remote}");
}

/// A point in the plane, as README "Your own robots" has it: it should reach (1, 0) without
/// leaving the square [-2, 2]², and its human heads straight for the goal.
struct Point {
    x: f32,
    y: f32,
}

impl fleet_robot::Body for Point {
    fn observe(&mut self, observation: &mut Vec<f32>) {
        *observation = vec![self.x, self.y];
    }
    fn constraint(&mut self) -> bool {
        self.x.abs() > 2.0 || self.y.abs() > 2.0
    }
    fn supervise(&mut self, action: &mut [f32]) {
        let (dx, dy) = (1.0 - self.x, -self.y);
        let norm = dx.hypot(dy).max(1e-6);
        action.copy_from_slice(&[dx / norm, dy / norm]);
    }
    fn step(&mut self, action: &[f32]) -> fleet_robot::MoveOutcome {
        self.x += 0.1 * action[0].clamp(-1.0, 1.0);
        self.y += 0.1 * action[1].clamp(-1.0, 1.0);
        let success = (self.x - 1.0).hypot(self.y) < 0.25;
        fleet_robot::MoveOutcome {
            success,
            successes: u32::from(success),
            reward: f64::from(u8::from(success)),
        }
    }
    fn reset(&mut self) {
        (self.x, self.y) = (-1.0, 0.0);
    }
}

/// Robots of your own that nothing here simulates (`task: Spaces`), hosted by the test through
/// the fleet-robot crate: they join and take part in every step, D starts empty and fills with
/// their humans' teleoperation (acted on the robots' side), the learner trains on it, and the
/// run keeps the rules. What would need a simulation of them here is refused, naming the field.
#[test]
fn robots_of_your_own_with_only_their_spaces_join_and_the_fleet_learns_from_their_humans() {
    let dir = tempfile::tempdir().expect("temp dir");
    let robots = 6;
    let keys: String = (0..robots).map(|i| format!("{i} key-of-robot-{i:04}\n")).collect();
    std::fs::write(dir.path().join("robots.keys"), &keys).expect("write keys");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let scene = dir.path().join("own.ron");
    std::fs::write(
        &scene,
        format!(
            "Scene(\n    seed: 5,\n    fleet: (robots: {robots}, humans: 2, min_teleop: 3, hard_reset: 3, steps: 300),\n    \
             environment: Remote((task: Spaces((observation_dims: 2, action: Continuous(low: [-1.0, -1.0], high: [1.0, 1.0]), horizon: 60)), \
             keys: File(\"robots.keys\"), listen: \"{endpoint}\", name: \"test\", deadline_ms: 20000, join_wait_s: 120)),\n    \
             agent: Learned((members: 3, hidden: [24, 24], batch_size: 32, train_after: Some(0))),\n    \
             allocation: Cur((order: \"CU\", uncertainty_threshold: 0.002)),\n)\n"
        ),
    )
    .expect("write scene");
    let out = dir.path().join("run");
    let fleet_run = run_fleet(&scene, &out, &[]);
    let host = std::thread::spawn(move || {
        let options = fleet_robot::HostOptions {
            join_timeout: Some(Duration::from_secs(120)),
            ..fleet_robot::HostOptions::default()
        };
        let mut host = fleet_robot::Host::connect(&endpoint, "test", options).expect("connect");
        for i in 0..robots {
            host.robot(i, format!("key-of-robot-{i:04}"));
        }
        host.run(&mut |_, _| Box::new(Point { x: -1.0, y: 0.0 })).expect("the robots run to the end");
    });
    finish(fleet_run);
    host.join().expect("the host thread");

    let trace = common::read_trace(&out.join("trace.jsonl"));
    let metrics = common::read_metrics(&out.join("metrics.csv"));
    assert_eq!(trace.len(), 300);
    assert!(trace.iter().all(|s| s.reachable.iter().all(|&r| r)), "every robot took part in every step");
    let [_, _, _, _, human_actions, _] =
        common::check_with(rules(&scene), common::Credit::Sparse, &trace, &metrics);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    let d = summary["dataset_size"].as_u64().expect("dataset_size");
    assert!(
        d > 0 && d <= human_actions,
        "D is the humans' pairs alone: |D| = {d}, {human_actions} human actions"
    );
    assert!(summary["policy_updates"].as_u64() > Some(0), "the learner trained: {summary}");

    // What needs the robots simulated here says it cannot.
    let refused = |args: &[&str]| {
        let o = fleet().args(args).output().expect("fleet");
        assert!(!o.status.success(), "{args:?} should fail");
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let path = scene.to_str().expect("utf-8");
    let e = refused(&["robots", path]);
    assert!(e.contains("environment.task") && e.contains("Spaces"), "{e}");
    let e = refused(&["eval", path, "--policy", "supervisor", "--episodes", "3"]);
    assert!(e.contains("environment.task") && e.contains("nothing here simulates"), "{e}");
    let e = refused(&["check", path, "--set", "environment.hosting=InProcess"]);
    assert!(e.contains("environment.hosting"), "{e}");
    let e = refused(&[
        "check",
        path,
        "--set",
        "environment=Spaces((observation_dims: 2, action: Discrete(n: 4), horizon: 10))",
    ]);
    assert!(e.contains("environment") && e.contains("no simulation"), "{e}");
    let e = refused(&["check", path, "--set", "environment.task.action=Continuous(low: [1.0], high: [0.0])"]);
    assert!(e.contains("environment.task.action"), "{e}");
}

#[test]
fn a_scene_that_cannot_be_remote_is_refused_at_its_field() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, _) = remote_scene(dir.path(), 3, "Navigation(())", "deadline_ms: 100", 10);
    let check = |set: &[&str]| {
        let o = fleet().arg("check").arg(&scene).args(set).output().expect("fleet check");
        (o.status.success(), String::from_utf8_lossy(&o.stderr).into_owned())
    };
    assert!(check(&[]).0);
    let (ok, e) = check(&["--set", "connectivity=Some((outage: 0.1, recovery: 0.5))"]);
    assert!(!ok && e.contains("connectivity") && e.contains("out of reach"), "{e}");
    let (ok, e) = check(&["--set", "environment.deadline_ms=0"]);
    assert!(!ok && e.contains("deadline_ms"), "{e}");
    let (ok, e) = check(&["--set", "environment.listen=\"udp/1.2.3.4:5\""]);
    assert!(!ok && e.contains("environment.listen"), "{e}");
    std::fs::write(dir.path().join("robots.keys"), "0 short\n").expect("keys");
    let (ok, e) = check(&[]);
    assert!(!ok && e.contains("robots.keys:1") && e.contains("environment.keys"), "{e}");
    std::fs::remove_file(dir.path().join("robots.keys")).expect("rm");
    let (ok, e) = check(&[]);
    assert!(!ok && e.contains("cannot read") && e.contains("robots.keys"), "{e}");
    // `fleet robots` of a scene that is not Remote.
    let plain = dir.path().join("plain.ron");
    std::fs::write(&plain, "Scene(seed: 1, fleet: (robots: 2, humans: 1, min_teleop: 1, hard_reset: 1, steps: 5), environment: Navigation(()), agent: Expert((noise: 0.5)), allocation: Random((threshold: 0.2)))").expect("write");
    let o = fleet().arg("robots").arg(&plain).output().expect("fleet robots");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("Remote scene"));
}

/// The Python interpreter with the robot client installed (`pip install ./robot/python`), from
/// `FLEET_PYTHON`; `None` (the test skips, saying so) unless `FLEET_REQUIRE_PYTHON` is set.
fn python() -> Option<PathBuf> {
    let Some(python) = std::env::var_os("FLEET_PYTHON") else {
        assert!(
            std::env::var_os("FLEET_REQUIRE_PYTHON").is_none(),
            "FLEET_REQUIRE_PYTHON is set, FLEET_PYTHON is not"
        );
        eprintln!(
            "skipped: FLEET_PYTHON names no interpreter with fleet_robot installed (.ci/run makes one)"
        );
        return None;
    };
    Some(PathBuf::from(python))
}

#[test]
fn python_robots_join_take_part_in_every_step_and_keep_the_rules() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, endpoint) =
        remote_scene(dir.path(), 4, "Navigation((horizon: 60))", "deadline_ms: 5000, join_wait_s: 120", 300);
    let out = dir.path().join("run");
    let fleet_run = run_fleet(&scene, &out, &["--set", "agent=Expert((noise: 0.3))"]);
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("robot/python/examples/point_robots.py");
    let keys = dir.path().join("robots.keys");
    let robots = Command::new(&python)
        .arg(&example)
        .args([endpoint.as_str(), "test", keys.to_str().expect("utf-8"), "0", "4"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("python runs");
    let mut robots = Killed(robots);
    finish(fleet_run);
    // The host heard the end, and says who took part.
    let status = robots.0.wait().expect("the Python host ends");
    let mut said = String::new();
    std::io::Read::read_to_string(robots.0.stderr.as_mut().expect("stderr"), &mut said).expect("read");
    assert!(status.success(), "{said}");
    assert!(said.contains("the run is over (the fleet said so): 4 robots took part"), "{said}");
    let trace = common::read_trace(&out.join("trace.jsonl"));
    let metrics = common::read_metrics(&out.join("metrics.csv"));
    let [_, _, _, _, human_actions, _] = common::check(rules(&scene), &trace, &metrics);
    assert!(trace.iter().all(|s| s.reachable.iter().all(|&r| r)), "the Python robots answered every step");
    // Their own supervisor answered teleoperation: what D holds is what it did, a unit step
    // from the observed position towards the goal (1, 0).
    assert!(human_actions > 0);
    let pairs = fleet_driver::run::human_log::read(&out.join("human_data.bin")).expect("log");
    assert!(!pairs.is_empty());
    for p in &pairs {
        let [x, y] = [p.observation[0], p.observation[1]];
        let norm = (1.0 - x).hypot(-y).max(1e-9);
        let want = [(1.0 - x) / norm, -y / norm];
        assert!(
            (0..2).all(|k| (p.action[k] - want[k]).abs() < 1e-5),
            "t = {}: {:?} at {:?}",
            p.t,
            p.action,
            p.observation
        );
    }

    // A wrong key for robot 1: the Python host keeps its three good robots to the end.
    let wrong = dir.path().join("wrong.keys");
    let text: String = (0..4)
        .map(
            |i| if i == 1 { "1 not-the-key-0001\n".to_owned() } else { format!("{i} key-of-robot-{i:04}\n") },
        )
        .collect();
    std::fs::write(&wrong, text).expect("keys");
    let (scene, endpoint) = remote_scene(
        dir.path(),
        4,
        "Navigation((horizon: 60))",
        // The fleet waits out the join time for the refused robot, then runs with the others.
        "deadline_ms: 5000, join_wait_s: 20, max_unreachable: 0.5",
        100,
    );
    let out = dir.path().join("run-wrong-key");
    let fleet_run = run_fleet(&scene, &out, &["--set", "agent=Expert((noise: 0.3))"]);
    let hosted = Command::new(&python)
        .arg(&example)
        .args([endpoint.as_str(), "test", wrong.to_str().expect("utf-8"), "0", "4"])
        .output()
        .expect("python runs");
    finish(fleet_run);
    let said = String::from_utf8_lossy(&hosted.stderr);
    assert!(
        said.contains("robot 1 refused by the fleet: wrong key; the host goes on with its 3 other robots"),
        "{said}"
    );
    assert!(said.contains("3 robots took part; refused: robot 1 (wrong key)"), "{said}");
    assert!(!hosted.status.success(), "{said}");
}

/// `fleet serve` of a Remote scene: a person's page teleoperates robots hosted in another
/// process, and what the person pressed is what those robots executed.
#[tokio::test(flavor = "current_thread")]
async fn people_in_browsers_teleoperate_robots_that_run_elsewhere() {
    use futures_util::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::Message;

    let dir = tempfile::tempdir().expect("temp dir");
    let (scene, endpoint) = remote_scene(
        dir.path(),
        4,
        "Navigation((horizon: 60, noise: 0.25))",
        "deadline_ms: 5000, join_wait_s: 120",
        80,
    );
    let mut served = fleet()
        .args(["serve", scene.to_str().expect("utf-8"), "--bind", "127.0.0.1:0", "--trace", "--out"])
        .arg(dir.path().join("run"))
        .args(["--set", "people=(seats: 1, step_rate: Some(20.0), answer_timeout: 2.0)"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet serve starts");
    let (seats, _) = crate::serve::urls(&mut served);
    let _robots = host(&scene, 0, 4);
    let (mut socket, _) =
        tokio_tungstenite::connect_async(crate::serve::ws_url(&seats[0])).await.expect("the seat connects");
    let action = [0.5f32, -0.25];
    let mut answered = 0;
    while let Some(Ok(message)) = socket.next().await {
        let Message::Text(text) = message else { break };
        let m: serde_json::Value = serde_json::from_str(text.as_str()).expect("JSON");
        if m["type"] != "assign" {
            continue;
        }
        let (t, robot) = (m["t"].as_u64().expect("t"), m["robot"].as_u64().expect("robot"));
        let answer = if m["kind"] == "reset" {
            serde_json::json!({"type": "confirm_reset", "t": t, "robot": robot})
        } else {
            answered += 1;
            serde_json::json!({"type": "action", "t": t, "robot": robot, "action": action})
        };
        socket.send(Message::text(answer.to_string())).await.expect("send");
    }
    let out = served.wait_with_output().expect("fleet serve ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains(&format!("robots connect to {endpoint}")), "{stderr}");
    assert!(answered > 10, "{answered} answers");

    // The person's pairs: one robot's consecutive steps moved by the pressed action, give or
    // take the task's noise (0.25 per axis), not by the policy's.
    let pairs = fleet_driver::run::human_log::read(&dir.path().join("run/human_data.bin")).expect("log");
    let person: Vec<_> = pairs.iter().filter(|p| p.human == 0).collect();
    assert_eq!(person.len(), answered, "every answer became a pair of D");
    let followed: Vec<bool> = person
        .windows(2)
        .filter(|w| w[0].robot == w[1].robot && w[1].t == w[0].t + 1)
        .map(|w| (0..2).all(|k| (w[1].observation[k] - w[0].observation[k] - action[k]).abs() <= 0.25 + 1e-4))
        .collect();
    assert!(followed.len() >= 5, "{} consecutive teleoperation steps", followed.len());
    let share = followed.iter().filter(|&&f| f).count() as f64 / followed.len() as f64;
    assert!(share >= 0.8, "the robots executed the person's action in {share:.2} of the steps");
    let trace = common::read_trace(&dir.path().join("run/trace.jsonl"));
    assert!(trace.iter().all(|s| s.reachable.iter().all(|&r| r)), "every robot answered in time");
}

/// A disk that fills in the middle of a remote fleet's run: the run stops with an error naming
/// the file it could not write and a non-zero exit, leaves no final directory but its last
/// saved state, and tells its robots the run is over (their host ends by itself). Resumed once
/// there is room, the fleet continues from that state with its robots joining again: the rows
/// before it are kept as they were, every robot begins a new episode, and the run keeps the
/// rules to its end.
#[test]
fn a_full_disk_stops_a_remote_run_cleanly_and_it_resumes_with_its_robots_joining_again() {
    let Some((disk, _alone)) = common::small_disk() else { return };
    let dir = tempfile::tempdir_in(&disk).expect("a directory on the small disk");
    let steps = 12_000;
    let (scene, _) = remote_scene(
        dir.path(),
        4,
        "Navigation((horizon: 150, noise: 0.25))",
        "deadline_ms: 5000, join_wait_s: 120",
        steps,
    );
    // About 250 bytes a step of trace and metrics: 2 MiB of room last some 8,000 steps.
    let ballast = common::fill_leaving(dir.path(), 2);
    let out = dir.path().join("run");
    let fleet_run = run_fleet(&scene, &out, &["--set", "checkpoint_every=1000"]);
    let mut robots = host(&scene, 0, 4);
    let output = fleet_run.wait_with_output().expect("fleet run ends");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("run.incomplete/") && stderr.contains("No space left on device"), "{stderr}");
    assert!(!out.exists(), "no final directory from a run that did not finish");
    let work = out.with_extension("incomplete");
    assert!(work.join("state.bin").is_file(), "its last saved state is kept: {stderr}");
    let started = Instant::now();
    let status = loop {
        if let Some(status) = robots.0.try_wait().expect("the host") {
            break status;
        }
        assert!(started.elapsed() < Duration::from_secs(30), "the robots were not told the run is over");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "the host ends as at a run's end");
    let before = std::fs::read_to_string(work.join("metrics.csv")).expect("the rows so far");

    std::fs::remove_file(&ballast).expect("free the disk");
    let resumed = fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--trace", "--quiet", "--resume"])
        .arg(&out)
        .args(["--set", "checkpoint_every=1000"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet run --resume starts");
    let _robots = host(&scene, 0, 4);
    let output = resumed.wait_with_output().expect("the resumed run ends");
    let (stdout, stderr) = (String::from_utf8_lossy(&output.stdout), String::from_utf8_lossy(&output.stderr));
    assert!(output.status.success(), "{stderr}");
    let at: u64 = stdout
        .split("(resumed after ")
        .nth(1)
        .and_then(|rest| rest.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("resumed from a saved state: {stdout}"));
    assert!(at >= 1000 && at.is_multiple_of(1000), "resumed after {at} steps");

    let metrics = std::fs::read_to_string(out.join("metrics.csv")).expect("metrics");
    assert_eq!(metrics.lines().count() as u64, steps + 1, "a row per step and the header");
    let kept = |text: &str| text.lines().take(at as usize + 1).map(str::to_owned).collect::<Vec<_>>();
    assert_eq!(kept(&metrics), kept(&before), "the rows before the state are the interrupted run's");
    let trace = common::read_trace(&out.join("trace.jsonl"));
    assert_eq!(trace.len() as u64, steps);
    common::check(rules(&scene), &trace, &common::read_metrics(&out.join("metrics.csv")));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(summary["robot_joins"].as_u64(), Some(8), "each robot joined twice: {summary}");
}

/// `fleet check` of `scene_text` written into `dir`, with `env`: (success, stdout + stderr).
fn check_scene(dir: &Path, scene_text: &str, env: &[(&str, &str)]) -> (bool, String) {
    let path = dir.join("secrets.ron");
    std::fs::write(&path, scene_text).expect("scene");
    let out = fleet()
        .args(["check", path.to_str().expect("utf-8")])
        .envs(env.iter().copied())
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

fn secrets_scene(listen: &str, keys: &str, tls: &str) -> String {
    format!(
        "Scene(\n    seed: 1,\n    fleet: (robots: 2, humans: 1, min_teleop: 3, hard_reset: 3, steps: 10),\n    \
         environment: Remote((task: Navigation(()), keys: {keys}, listen: \"{listen}\", name: \"test\"{tls})),\n    \
         agent: Expert((noise: 0.8)),\n    allocation: Random((threshold: 0.2)),\n)\n"
    )
}

/// Beyond loopback a fleet listens over TLS with its certificates, and takes no keys that others
/// can read: literal keys in the scene are refused there (and warned about on loopback), as is a
/// keys file or a private key readable by others.
#[test]
fn beyond_loopback_a_fleet_needs_tls_and_keys_that_only_its_owner_can_read() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    for name in ["ca.pem", "fleet.pem", "fleet.key"] {
        std::fs::write(d.join(name), "not read by the check").expect("file");
    }
    std::fs::set_permissions(d.join("fleet.key"), std::fs::Permissions::from_mode(0o600)).expect("chmod");
    let certificates =
        ", tls: Some((root_ca: \"ca.pem\", certificate: \"fleet.pem\", private_key: \"fleet.key\"))";
    let literal = "Literal(\"0 key-of-robot-0000\\n1 key-of-robot-0001\\n\")";

    // Plain TCP beyond loopback: refused, naming what to do.
    let (ok, said) = check_scene(d, &secrets_scene("tcp/192.0.2.10:7447", "Generated", ""), &[]);
    assert!(!ok && said.contains("environment.listen") && said.contains("is beyond loopback"), "{said}");
    assert!(said.contains("tls/192.0.2.10:7447"), "{said}");
    // A TLS endpoint without certificates, and certificates for a TCP endpoint: refused.
    let (ok, said) = check_scene(d, &secrets_scene("tls/127.0.0.1:7447", "Generated", ""), &[]);
    assert!(!ok && said.contains("environment.tls") && said.contains("give the certificates"), "{said}");
    let (ok, said) = check_scene(d, &secrets_scene("tcp/127.0.0.1:7447", "Generated", certificates), &[]);
    assert!(!ok && said.contains("environment.tls"), "{said}");
    // A missing certificate file is named.
    let missing = certificates.replace("ca.pem", "nowhere.pem");
    let (ok, said) = check_scene(d, &secrets_scene("tls/192.0.2.10:7447", "Generated", &missing), &[]);
    assert!(!ok && said.contains("environment.tls.root_ca") && said.contains("nowhere.pem"), "{said}");
    // TLS beyond loopback with generated keys: accepted.
    let (ok, said) = check_scene(d, &secrets_scene("tls/192.0.2.10:7447", "Generated", certificates), &[]);
    assert!(ok, "{said}");
    // Literal keys: refused beyond loopback, warned about on it.
    let (ok, said) = check_scene(d, &secrets_scene("tls/192.0.2.10:7447", literal, certificates), &[]);
    assert!(!ok && said.contains("literal keys in the scene are refused beyond loopback"), "{said}");
    let (ok, said) = check_scene(d, &secrets_scene("tcp/127.0.0.1:7447", literal, ""), &[]);
    assert!(ok && said.contains("warning:") && said.contains("literal keys in the scene"), "{said}");
    // A keys file others can read: refused beyond loopback until it is its owner's alone.
    std::fs::write(d.join("robots.keys"), "0 key-of-robot-0000\n1 key-of-robot-0001\n").expect("keys");
    std::fs::set_permissions(d.join("robots.keys"), std::fs::Permissions::from_mode(0o644)).expect("chmod");
    let file = "File(\"robots.keys\")";
    let (ok, said) = check_scene(d, &secrets_scene("tls/192.0.2.10:7447", file, certificates), &[]);
    assert!(!ok && said.contains("can be read by others (mode 644)") && said.contains("chmod 600"), "{said}");
    let (ok, said) = check_scene(d, &secrets_scene("tcp/127.0.0.1:7447", file, ""), &[]);
    assert!(ok, "on loopback a readable keys file is the user's business: {said}");
    std::fs::set_permissions(d.join("robots.keys"), std::fs::Permissions::from_mode(0o600)).expect("chmod");
    let (ok, said) = check_scene(d, &secrets_scene("tls/192.0.2.10:7447", file, certificates), &[]);
    assert!(ok, "{said}");
    // The fleet's private key readable by others: refused beyond loopback.
    std::fs::set_permissions(d.join("fleet.key"), std::fs::Permissions::from_mode(0o640)).expect("chmod");
    let (ok, said) = check_scene(d, &secrets_scene("tls/192.0.2.10:7447", "Generated", certificates), &[]);
    assert!(!ok && said.contains("environment.tls.private_key") && said.contains("mode 640"), "{said}");
    // Keys from the environment: read when the scene is checked, an unset variable named.
    let env = "Env(\"FLEET_TEST_KEYS\")";
    let (ok, said) = check_scene(d, &secrets_scene("tcp/127.0.0.1:7447", env, ""), &[]);
    assert!(!ok && said.contains("FLEET_TEST_KEYS is not set"), "{said}");
    let keys = [("FLEET_TEST_KEYS", "0 key-of-robot-0000\n1 key-of-robot-0001\n")];
    let (ok, said) = check_scene(d, &secrets_scene("tcp/127.0.0.1:7447", env, ""), &keys);
    assert!(ok, "{said}");
    let short = [("FLEET_TEST_KEYS", "0 short\n")];
    let (ok, said) = check_scene(d, &secrets_scene("tcp/127.0.0.1:7447", env, ""), &short);
    assert!(!ok && said.contains("the environment variable FLEET_TEST_KEYS, line 1"), "{said}");
}

/// Reads the fleet's stderr until it says where its generated keys are; returns the path and
/// the lines read.
fn generated_keys_path(stderr: &mut impl std::io::BufRead) -> (PathBuf, String) {
    let mut seen = String::new();
    for _ in 0..200 {
        let mut line = String::new();
        if stderr.read_line(&mut line).expect("stderr") == 0 {
            break;
        }
        seen.push_str(&line);
        if let Some(rest) = line.strip_prefix("robots' keys: ") {
            let path = rest.split(" (").next().expect("a path");
            return (PathBuf::from(path), seen);
        }
    }
    panic!("the fleet did not say where its keys are: {seen}");
}

/// A fleet with `keys: Generated` writes new keys for each run beside its folder, readable by
/// its owner alone, and says where once; robots given that file join, a host without it is told
/// to ask for it.
#[test]
fn generated_keys_are_written_beside_the_run_for_its_owner_alone_and_let_the_robots_in() {
    use std::io::BufRead as _;
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().expect("temp dir");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let scene = dir.path().join("generated.ron");
    let text = secrets_scene(&endpoint, "Generated", ", deadline_ms: 20000, join_wait_s: 120")
        .replace("steps: 10", "steps: 30");
    std::fs::write(&scene, text).expect("scene");
    // Without the run's file, a host is told where to find it.
    let refused = fleet().args(["robots", scene.to_str().expect("utf-8")]).output().expect("runs");
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(!refused.status.success() && said.contains("give the run's file with --keys"), "{said}");

    let out = dir.path().join("run");
    let mut fleet_run = fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--quiet", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet run starts");
    let mut stderr = std::io::BufReader::new(fleet_run.stderr.take().expect("stderr"));
    let (keys, seen) = generated_keys_path(&mut stderr);
    assert_eq!(keys, dir.path().join("run.keys"), "beside the run's folder: {seen}");
    let mode = std::fs::metadata(&keys).expect("the keys file").permissions().mode() & 0o777;
    assert_eq!(mode, 0o600, "readable by its owner alone");
    let text = std::fs::read_to_string(&keys).expect("keys");
    let parsed = fleet_remote::Keys::parse(&text, 2).expect("a keys file");
    assert_eq!(parsed.0.len(), 2);
    assert!(parsed.0.values().all(|k| k.len() == 32), "128 random bits a robot: {text}");
    let hosted = fleet()
        .args(["robots", scene.to_str().expect("utf-8"), "--keys", keys.to_str().expect("utf-8")])
        .args(["--join-timeout", "120"])
        .output()
        .expect("fleet robots runs");
    let rest: String = stderr.lines().map_while(Result::ok).map(|l| l + "\n").collect();
    let status = fleet_run.wait().expect("the run ends");
    assert!(status.success(), "{seen}{rest}");
    assert!(hosted.status.success(), "{}", String::from_utf8_lossy(&hosted.stderr));
    assert_eq!(format!("{seen}{rest}").matches("robots' keys:").count(), 1, "said once");
    assert!(
        !out.join("run.keys").exists()
            && std::fs::read_dir(&out)
                .expect("run")
                .all(|e| { !e.expect("entry").file_name().to_string_lossy().contains("keys") })
    );
    for file in ["scene.ron", "summary.json", "metrics.csv"] {
        let written = std::fs::read_to_string(out.join(file)).expect("an output");
        assert!(parsed.0.values().all(|k| !written.contains(k.as_str())), "{file} holds no key");
    }
    // A second run makes new keys.
    let again = fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--quiet", "--force", "--out"])
        .arg(&out)
        .args(["--set", "environment.join_wait_s=0.2"])
        .output()
        .expect("runs");
    assert!(!again.status.success(), "no robot joined");
    let second = fleet_remote::Keys::parse(&std::fs::read_to_string(&keys).expect("keys"), 2).expect("keys");
    assert_ne!(second, parsed, "each run its own keys");
}

/// Test certificates: an authority, the fleet's (for 127.0.0.1) and a robot host's, signed by
/// it, in `dir` as `NAME.pem` and `NAME.key`.
fn issue_certificates(dir: &Path, authority: &str, names: &[&str]) {
    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose,
    };
    let ca_key = KeyPair::generate().expect("a key");
    let mut ca = CertificateParams::new(Vec::<String>::new()).expect("params");
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name.push(DnType::CommonName, format!("{authority} test authority"));
    ca.key_usages =
        vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    let ca_cert = ca.self_signed(&ca_key).expect("the authority's certificate");
    std::fs::write(dir.join(format!("{authority}.pem")), ca_cert.pem()).expect("write");
    for name in names {
        let key = KeyPair::generate().expect("a key");
        let mut params =
            CertificateParams::new(vec!["127.0.0.1".to_owned(), "localhost".to_owned()]).expect("params");
        params.distinguished_name.push(DnType::CommonName, *name);
        params.extended_key_usages =
            vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        let cert = params.signed_by(&key, &ca_cert, &ca_key).expect("signed");
        std::fs::write(dir.join(format!("{name}.pem")), cert.pem()).expect("write");
        std::fs::write(dir.join(format!("{name}.key")), key.serialize_pem()).expect("write");
    }
}

/// A fleet at a `tls/` endpoint on loopback, with certificates the test makes: a host whose
/// certificate another authority signed is not let in, one with a certificate the fleet's
/// authority signed joins and its robots take part to the end.
#[test]
fn a_tls_fleet_lets_in_only_robots_whose_certificates_its_authority_signed() {
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    issue_certificates(d, "ca", &["fleet", "robots"]);
    issue_certificates(d, "other-ca", &["stranger"]);
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let scene = d.join("tls.ron");
    let tls = ", tls: Some((root_ca: \"ca.pem\", certificate: \"fleet.pem\", private_key: \"fleet.key\")), deadline_ms: 20000, join_wait_s: 120";
    let text = secrets_scene(&endpoint, "Generated", tls).replace("steps: 10", "steps: 30");
    std::fs::write(&scene, text).expect("scene");
    let out = d.join("run");
    let mut fleet_run = fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--quiet", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet run starts");
    let mut stderr = std::io::BufReader::new(fleet_run.stderr.take().expect("stderr"));
    let (keys, seen) = generated_keys_path(&mut stderr);
    // The robots' machine has the scene but not the fleet's certificate and key: the host reads
    // its own in their place.
    std::fs::create_dir(d.join("host")).expect("dir");
    let host_scene = d.join("host/tls.ron");
    std::fs::copy(&scene, &host_scene).expect("copy");
    let robots = |name: &str, authority: &str, timeout: &str| {
        let file = |f: String| d.join(f).display().to_string();
        fleet()
            .args(["robots", host_scene.to_str().expect("utf-8"), "--keys", keys.to_str().expect("utf-8")])
            .args(["--root-ca", &file(format!("{authority}.pem"))])
            .args([
                "--certificate",
                &file(format!("{name}.pem")),
                "--private-key",
                &file(format!("{name}.key")),
            ])
            .args(["--join-timeout", timeout])
            .output()
            .expect("fleet robots runs")
    };
    // The right keys, a certificate another authority signed: the host trusts the fleet's
    // certificate, but the fleet refuses its own in the handshake, and lets none of its robots
    // in. And a host that does not trust the fleet's authority does not connect either.
    for (name, trusts) in [("stranger", "ca"), ("robots", "other-ca")] {
        let refused = robots(name, trusts, "3");
        let said = String::from_utf8_lossy(&refused.stderr);
        assert!(
            !refused.status.success() && said.contains("welcomed robot"),
            "{name}, trusting {trusts}: {said}"
        );
    }
    // Certificates for a fleet that listens in plain TCP are refused, naming the flags.
    let plain = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/remote_navigation.ron");
    let file = |f: &str| d.join(f).display().to_string();
    let mistaken = fleet()
        .args(["robots", plain.to_str().expect("utf-8"), "--keys", keys.to_str().expect("utf-8")])
        .args(["--root-ca", &file("ca.pem"), "--certificate", &file("robots.pem")])
        .args(["--private-key", &file("robots.key"), "--join-timeout", "3"])
        .output()
        .expect("fleet robots runs");
    let said = String::from_utf8_lossy(&mistaken.stderr);
    assert!(
        !mistaken.status.success() && said.contains("--private-key: certificates are for a `tls/` endpoint"),
        "{said}"
    );
    // Without certificates a host does not try a TLS endpoint, and says which flags it needs
    // (not that the fleet's files are missing from the robots' machine).
    let bare = fleet()
        .args(["robots", host_scene.to_str().expect("utf-8"), "--keys", keys.to_str().expect("utf-8")])
        .args(["--join-timeout", "3"])
        .output()
        .expect("fleet robots runs");
    let said = String::from_utf8_lossy(&bare.stderr);
    assert!(
        !bare.status.success() && said.contains("is a TLS endpoint") && said.contains("--root-ca"),
        "{said}"
    );
    // The fleet's own authority: its robots join and take part to the end.
    let hosted = robots("robots", "ca", "120");
    let rest: String = std::io::BufRead::lines(stderr).map_while(Result::ok).map(|l| l + "\n").collect();
    let status = fleet_run.wait().expect("the run ends");
    assert!(status.success(), "{seen}{rest}");
    let said = String::from_utf8_lossy(&hosted.stderr);
    assert!(hosted.status.success() && said.contains("2 robots took part"), "{said}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("JSON");
    assert_eq!(summary["robot_joins"], 2, "{summary}");
}

/// The Python client at a TLS fleet: with a certificate the fleet's authority signed, and the
/// run's generated keys, its robots join and take part to the end.
#[test]
fn python_robots_join_a_tls_fleet_with_their_certificates() {
    let Some(python) = python() else { return };
    let dir = tempfile::tempdir().expect("temp dir");
    let d = dir.path();
    issue_certificates(d, "ca", &["fleet", "robots"]);
    let endpoint = format!("tls/127.0.0.1:{}", free_port());
    let scene = d.join("tls.ron");
    let tls = ", tls: Some((root_ca: \"ca.pem\", certificate: \"fleet.pem\", private_key: \"fleet.key\")), deadline_ms: 20000, join_wait_s: 120";
    let text = secrets_scene(&endpoint, "Generated", tls)
        .replace("steps: 10", "steps: 30")
        .replace("Navigation(())", "Navigation((horizon: 60))");
    std::fs::write(&scene, text).expect("scene");
    let out = d.join("run");
    let mut fleet_run = fleet()
        .args(["run", scene.to_str().expect("utf-8"), "--quiet", "--out"])
        .arg(&out)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet run starts");
    let mut stderr = std::io::BufReader::new(fleet_run.stderr.take().expect("stderr"));
    let (keys, seen) = generated_keys_path(&mut stderr);
    let example = Path::new(env!("CARGO_MANIFEST_DIR")).join("robot/python/examples/point_robots.py");
    let file = |f: &str| d.join(f).display().to_string();
    let hosted = Command::new(&python)
        .arg(&example)
        .args([endpoint.as_str(), "test", keys.to_str().expect("utf-8"), "0", "2"])
        .args([file("ca.pem"), file("robots.pem"), file("robots.key")])
        .output()
        .expect("python runs");
    let rest: String = std::io::BufRead::lines(stderr).map_while(Result::ok).map(|l| l + "\n").collect();
    let status = fleet_run.wait().expect("the run ends");
    let said = String::from_utf8_lossy(&hosted.stderr);
    assert!(status.success(), "{seen}{rest}\n{said}");
    assert!(hosted.status.success() && said.contains("2 robots took part"), "{said}");
}
