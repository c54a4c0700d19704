//! `fleet schedule SCENE --serve` over its WebSocket, from a client in the test: the page and its
//! socket behind the token (as for `fleet serve`), a second page, garbage and an input outside
//! [−1, 1] refused; an input held from the socket arrives as corrections of the robot that is
//! low at those ticks with the force eq. 7 commands, and none while the input is 0; the real-time
//! clock reports a tick made late on purpose.

use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

use super::serve::{get_status, split, ws_url};

/// The study scene reduced for a test: the task at 4 Hz with two strokes of 0.25 m (one of them
/// partly painted), a warm-up of 30 executions, one round per condition.
pub(crate) const SMALL_SESSION: &[&str] = &[
    "task.sample_rate=4.0",
    "task.passes=2",
    "task.variable_passes=1",
    "task.pass_length=0.25",
    "confidence.mu_c=0.15",
    "confidence.gamma_c=0.8",
    "study.sampling_iterations=300",
    "protocol.warmup_executions=30",
    "protocol.executions=2",
];

pub(crate) fn study_scene() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/sanding_study.ron")
}

/// Starts `fleet schedule --serve` on the reduced study, ticks `time_scale` times faster than
/// real time; returns the child and the operator page's URL.
pub(crate) fn start_session(
    out: &Path,
    participant: usize,
    time_scale: f64,
    env: &[(&str, &str)],
) -> (Child, String) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_fleet"));
    command
        .args(["schedule", &study_scene().display().to_string(), "--serve", "--bind", "127.0.0.1:0"])
        .args(["--participant", &participant.to_string(), "--out", &out.display().to_string()]);
    for set in
        SMALL_SESSION.iter().map(|s| s.to_string()).chain([format!("protocol.time_scale={time_scale}")])
    {
        command.args(["--set", &set]);
    }
    let mut child = command
        .envs(env.iter().copied())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet schedule starts");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let first = lines.next().expect("a line").expect("text");
    let url =
        first.strip_prefix("operator: ").unwrap_or_else(|| panic!("not the page's URL: {first}")).to_owned();
    std::thread::spawn(move || for _ in lines {});
    (child, url)
}

/// Waits for the session to end successfully; returns its stderr.
pub(crate) fn session_finished(mut child: Child) -> String {
    let status = child.wait().expect("fleet schedule ends");
    let mut stderr = String::new();
    child.stderr.take().expect("stderr").read_to_string(&mut stderr).expect("stderr");
    assert!(status.success(), "{stderr}");
    stderr
}

/// One row of `ticks.csv`.
#[derive(Debug)]
pub(crate) struct Tick {
    pub low: Vec<usize>,
    pub attended: Option<usize>,
    pub input: f64,
    pub corrected: Option<(usize, f64, usize)>,
    pub nominal_force: Option<f64>,
    pub force: Option<f64>,
}

pub(crate) fn ticks(dir: &Path) -> Vec<Tick> {
    let mut reader = csv::Reader::from_path(dir.join("ticks.csv")).expect("ticks.csv");
    assert_eq!(
        reader.headers().expect("a header").iter().collect::<Vec<_>>().join(","),
        fleet_schedule::session::TICKS_HEADER
    );
    let number = |s: &str| (!s.is_empty()).then(|| s.parse::<f64>().expect("a number"));
    reader
        .records()
        .map(|r| {
            let r = r.expect("a row");
            let corrected = number(&r[6])
                .map(|robot| (robot as usize, number(&r[7]).expect("u"), number(&r[8]).expect("k") as usize));
            Tick {
                low: r[3].split_whitespace().map(|x| x.parse().expect("a robot")).collect(),
                attended: number(&r[4]).map(|a| a as usize),
                input: number(&r[5]).expect("a session with a person logs its input"),
                corrected,
                nominal_force: number(&r[9]),
                force: number(&r[10]),
            }
        })
        .collect()
}

/// Every tick of a session with a person: an input other than 0 with the operator at a low robot
/// is a correction of that robot with that input and the force eq. 7 commands (the model's mean
/// plus the correction's force along its direction, from the session's own learned model); no
/// other tick is a correction. Returns the corrected ticks.
pub(crate) fn check_corrections(dir: &Path, overrides: &[String]) -> usize {
    let resolved = fleet_schedule::load(&study_scene(), overrides).expect("the scene loads");
    let model = fleet_schedule::learn(&resolved.scene, 0);
    let mut corrected = 0;
    for (n, t) in ticks(dir).iter().enumerate() {
        let at_low = t.attended.filter(|a| t.low.contains(a));
        match (at_low, t.input != 0.0, t.corrected) {
            (Some(robot), true, Some((r, u, k))) => {
                assert_eq!((r, u), (robot, t.input), "tick {n}: {t:?}");
                let expected = model.corrections[k].correction(u)[1];
                let given = t.force.expect("a force") - t.nominal_force.expect("a nominal force");
                assert!(
                    (given - expected).abs() < 1e-5,
                    "{}: tick {n}: the force moved {given}, eq. 7 says {expected}",
                    dir.display()
                );
                corrected += 1;
            }
            (_, _, None) if at_low.is_none() || t.input == 0.0 => {}
            other => panic!("tick {n}: {other:?} in {t:?}"),
        }
    }
    corrected
}

pub(crate) fn overrides(time_scale: f64) -> Vec<String> {
    SMALL_SESSION.iter().map(|s| s.to_string()).chain([format!("protocol.time_scale={time_scale}")]).collect()
}

#[tokio::test(flavor = "current_thread")]
async fn the_operator_page_takes_inputs_that_become_corrections_of_the_low_robot() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("p0");
    // Tick 40 sleeps three periods: the clock must report it.
    let (child, url) = start_session(&out, 0, 8.0, &[("FLEET_FAILPOINT", "slow-tick:40")]);

    // The token guards the page and its socket; nothing else is served.
    let (host, _) = split(&url);
    assert_eq!(get_status(&url), 200);
    assert_eq!(get_status(&format!("http://{host}/")), 200);
    assert_eq!(get_status(&format!("http://{host}/operator?token=0000")), 401);
    assert_eq!(get_status(&format!("http://{host}/operator")), 401);
    assert_eq!(get_status(&format!("http://{host}/seat/0?token=x")), 404);
    assert!(tokio_tungstenite::connect_async(format!("ws://{host}/ws/operator?token=nope")).await.is_err());

    // Garbage closes its connection (the session goes on); the page may then connect again.
    let (mut garbage, _) = tokio_tungstenite::connect_async(ws_url(&url)).await.expect("a page connects");
    garbage.send(Message::text("{\"type\": \"jump\"}")).await.expect("send");
    let mut told = false;
    while let Some(Ok(m)) = garbage.next().await {
        if let Message::Text(t) = m {
            told |= t.as_str().contains("malformed message");
        }
    }
    assert!(told, "no error for a malformed message");
    let mut socket = None;
    for _ in 0..100 {
        if let Ok((s, _)) = tokio_tungstenite::connect_async(ws_url(&url)).await {
            socket = Some(s);
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut socket = socket.expect("the page reconnects");
    assert!(tokio_tungstenite::connect_async(ws_url(&url)).await.is_err(), "a second page was let in");

    // An input outside [−1, 1] is refused and the socket stays open; then u = 1 is held for a
    // while, then released.
    socket.send(Message::text(r#"{"type":"input","u":5.0}"#)).await.expect("send");
    let (mut views, mut refused, mut plans, mut released) = (0, false, 0, false);
    socket.send(Message::text(r#"{"type":"input","u":1.0}"#)).await.expect("send");
    let start = Instant::now();
    while let Some(Ok(message)) = socket.next().await {
        assert!(start.elapsed() < Duration::from_secs(240), "the session did not end");
        let Message::Text(text) = message else { continue };
        let m: serde_json::Value = serde_json::from_str(text.as_str()).expect("JSON");
        match m["type"].as_str() {
            Some("error") => {
                assert!(m["message"].as_str().is_some_and(|s| s.starts_with("refused:")), "{m}");
                refused = true;
            }
            Some("plan") => {
                plans += 1;
                assert_eq!(m["timelines"].as_array().map(Vec::len), Some(2), "{m}");
            }
            Some("view") => {
                views += 1;
                assert_eq!(m["robots"].as_array().map(Vec::len), Some(2));
                if views == 150 && !released {
                    socket.send(Message::text(r#"{"type":"input","u":0.0}"#)).await.expect("send");
                    released = true;
                }
            }
            Some("status") if m["phase"] == "ended" => break,
            _ => {}
        }
    }
    let stderr = session_finished(child);
    assert!(refused, "the input of 5 was not refused");
    assert!(plans >= 2 && views > 150, "{plans} plans, {views} views");

    let corrected = check_corrections(&out, &overrides(8.0));
    assert!(corrected > 5, "only {corrected} corrections");
    let rows = ticks(&out);
    assert!(rows.iter().any(|t| t.input == 1.0) && rows.iter().any(|t| t.input == 0.0));
    let rounds = std::fs::read_to_string(out.join("rounds.csv")).expect("rounds.csv");
    let counted: usize = rounds
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(7).expect("a value").parse::<usize>().expect("a value"))
        .sum();
    assert_eq!(counted, corrected, "rounds.csv counts the corrected ticks");

    // The slow tick is reported: on stderr as a slip, and in clock.json.
    let clock: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("clock.json")).expect("clock.json"))
            .expect("JSON");
    let period = clock["period_seconds"].as_f64().expect("a period");
    assert!((period - 0.25 / 8.0).abs() < 1e-12, "{clock}");
    let late = clock["late"].as_array().expect("late ticks");
    assert!(late.iter().any(|t| t["seconds"].as_f64().is_some_and(|s| s >= 2.0 * period)), "{clock}");
    assert!(clock["slips"].as_u64().is_some_and(|s| s >= 1), "{clock}");
    assert!(stderr.contains("late tick:"), "{stderr}");
    let session: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("session.json")).expect("session.json"))
            .expect("JSON");
    assert_eq!(session["operator"], "person");
}

#[test]
fn serve_refuses_a_scene_without_a_protocol_or_with_two_operators() {
    let run = |scene: &str, sets: &[&str]| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_fleet"));
        c.args(["schedule", scene, "--serve", "--bind", "127.0.0.1:0"]);
        for s in sets {
            c.args(["--set", s]);
        }
        c.output().expect("fleet runs")
    };
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let no_protocol = run(&root.join("scenes/sanding.ron").display().to_string(), &[]);
    assert!(!no_protocol.status.success());
    assert!(String::from_utf8_lossy(&no_protocol.stderr).contains("needs a `protocol`"));
    let two = run(&study_scene().display().to_string(), &["study.team=(robots: 4, operators: 2)"]);
    assert!(!two.status.success());
    assert!(
        String::from_utf8_lossy(&two.stderr).contains("one page for one operator"),
        "{}",
        String::from_utf8_lossy(&two.stderr)
    );
}

/// A page closed during the session pauses it: the terminal and the clock say so, and the session
/// goes on when the page is open again; the terminal numbers the rounds as the page does.
#[tokio::test(flavor = "current_thread")]
async fn a_closed_page_pauses_the_session_until_it_is_open_again() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("p0");
    let (child, url) = start_session(&out, 0, 8.0, &[]);
    let connect = || async {
        for _ in 0..200 {
            if let Ok((s, _)) = tokio_tungstenite::connect_async(ws_url(&url)).await {
                return s;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        panic!("the page could not connect");
    };
    let mut socket = connect().await;
    let mut views = 0;
    while let Some(Ok(message)) = socket.next().await {
        if let Message::Text(text) = message
            && text.as_str().contains("\"type\":\"view\"")
        {
            views += 1;
            if views == 20 {
                break;
            }
        }
    }
    socket.close(None).await.expect("close");
    drop(socket);
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let mut socket = connect().await;
    let mut paused_status = false;
    while let Some(Ok(message)) = socket.next().await {
        let Message::Text(text) = message else { continue };
        let m: serde_json::Value = serde_json::from_str(text.as_str()).expect("JSON");
        paused_status |= m["phase"] == "paused";
        if m["type"] == "status" && m["phase"] == "ended" {
            break;
        }
    }
    let stderr = session_finished(child);
    assert!(stderr.contains("the operator's page is open: the session starts"), "{stderr}");
    assert!(
        stderr.contains("the operator's page closed (") && stderr.contains("the session waits"),
        "{stderr}"
    );
    assert!(stderr.contains("the operator's page is open again after"), "{stderr}");
    assert!(stderr.contains("condition (1 of 2), round 1 of 1"), "rounds as the page numbers them: {stderr}");
    assert!(paused_status, "the page was told the session had waited");
    let clock: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("clock.json")).expect("clock.json"))
            .expect("JSON");
    assert!(clock["pauses"].as_u64().is_some_and(|p| p >= 1), "{clock}");
    assert!(clock["paused_seconds"].as_f64().is_some_and(|s| s >= 1.0), "{clock}");
}

/// A person's session killed midway (as Ctrl-C in its terminal, or any kill, ends it: the
/// command keeps no handler) leaves every finished round in `DIR.incomplete`; the same command
/// with `--resume DIR` replays them from the record and goes on to a folder with the rows of a
/// session never interrupted (no page and `--start-after 0`: every input is 0, so the two are
/// the same session). The test kills with SIGKILL: a process started in the background of a
/// script ignores SIGINT, so Ctrl-C's signal would not reach it here.
#[test]
fn a_persons_session_killed_midway_loses_nothing_and_resume_finishes_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let served = |out: &Path, resume: bool, hold: bool| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_fleet"));
        if hold {
            // Held once its first round is on disk, so that the interruption comes there on a
            // slow machine too.
            c.env("FLEET_FAILPOINT", "session-hold:1");
        }
        c.args(["schedule", &study_scene().display().to_string(), "--serve", "--bind", "127.0.0.1:0"])
            .args(["--participant", "1", "--start-after", "0", "--quiet"])
            .args([if resume { "--resume" } else { "--out" }, &out.display().to_string()]);
        for set in overrides(10.0) {
            c.args(["--set", &set]);
        }
        c.stdout(Stdio::null()).stderr(Stdio::piped()).spawn().expect("fleet schedule starts")
    };
    let whole = dir.path().join("whole");
    let done = served(&whole, false, false).wait_with_output().expect("ends");
    assert!(done.status.success(), "{}", String::from_utf8_lossy(&done.stderr));

    let cut = dir.path().join("cut");
    let mut child = served(&cut, false, true);
    let rounds = dir.path().join("cut.incomplete/rounds.csv");
    let started = Instant::now();
    while std::fs::read_to_string(&rounds).map_or(true, |t| t.lines().count() < 2) {
        assert!(started.elapsed() < Duration::from_secs(120), "no round finished");
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().expect("killed");
    let status = child.wait().expect("ends");
    assert!(!status.success(), "interrupted");
    assert!(!cut.exists(), "an interrupted session is not renamed into place");
    let on_record = std::fs::read_to_string(&rounds).expect("the finished round is kept");
    assert_eq!(on_record.lines().count(), 2, "the header and the first round: {on_record}");

    let resumed = served(&cut, true, false).wait_with_output().expect("ends");
    let said = String::from_utf8_lossy(&resumed.stderr);
    assert!(resumed.status.success(), "{said}");
    for file in ["scene.ron", "session.json", "rounds.csv", "schedules.json", "ticks.csv"] {
        let read = |d: &Path| std::fs::read(d.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(read(&whole), read(&cut), "{file}: the resumed session differs from the whole one");
    }
    let clock: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cut.join("clock.json")).expect("clock.json"))
            .expect("JSON");
    assert_eq!(clock["replayed_rounds"], 1, "{clock}");
}
