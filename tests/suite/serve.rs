//! `fleet serve` over its WebSocket protocol, from a client in the test: tokens, a seat's
//! actions landing in D labelled with its human at their steps, refusals, a malformed message
//! closing only its connection, a taken seat, and time-outs that never become data.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

fn start(dir: &Path, extra: &[&str]) -> (Child, Vec<String>, String) {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let mut args = vec![
        "serve".to_owned(),
        scene.display().to_string(),
        "--bind".into(),
        "127.0.0.1:0".into(),
        "--out".into(),
        dir.join("run").display().to_string(),
    ];
    for set in [
        "fleet.robots=8",
        "fleet.humans=2",
        "fleet.steps=60",
        "agent=Expert((noise: 0.8))",
        "allocation=Random((threshold: 0.2))",
    ]
    .iter()
    .chain(extra)
    {
        args.push("--set".into());
        args.push((*set).to_owned());
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(&args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet serve starts");
    let (seats, dashboard) = urls(&mut child);
    (child, seats, dashboard)
}

/// The seats' URLs and the dashboard's, as a started `fleet serve` prints them first; the rest of
/// its stdout (the summary) is drained so the run never blocks on it.
pub(crate) fn urls(child: &mut Child) -> (Vec<String>, String) {
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let mut seats = Vec::new();
    let dashboard = loop {
        let line = lines.next().expect("fleet serve printed its URLs").expect("a line");
        if let Some(url) = line.strip_prefix("dashboard: ") {
            break url.to_owned();
        }
        if let Some((_, url)) = line.split_once(": ") {
            seats.push(url.to_owned());
        }
    };
    std::thread::spawn(move || for _ in lines {});
    (seats, dashboard)
}

/// Waits for a `fleet serve` to end, checks that it succeeded, and returns its stderr.
fn finished(mut child: Child) -> String {
    let status = child.wait().expect("fleet serve ends");
    let mut stderr = String::new();
    child.stderr.take().expect("stderr").read_to_string(&mut stderr).expect("stderr");
    assert!(status.success(), "{stderr}");
    stderr
}

/// `http://host/seat/0?token=…` → (`host`, `/seat/0?token=…`).
pub(crate) fn split(url: &str) -> (String, String) {
    let rest = url.strip_prefix("http://").expect("an http URL");
    let slash = rest.find('/').expect("a path");
    (rest[..slash].to_owned(), rest[slash..].to_owned())
}

/// The status code of a GET.
pub(crate) fn get_status(url: &str) -> u16 {
    let (host, path) = split(url);
    let mut stream = TcpStream::connect(&host).expect("connect");
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n").expect("request");
    let mut response = String::new();
    let _ = stream.read_to_string(&mut response);
    response.split_whitespace().nth(1).and_then(|c| c.parse().ok()).expect("a status line")
}

pub(crate) fn ws_url(url: &str) -> String {
    let (host, path) = split(url);
    format!("ws://{host}/ws{path}")
}

#[tokio::test(flavor = "current_thread")]
async fn a_seat_supervises_through_its_socket_and_only_its_answers_are_data() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (child, seats, dashboard) =
        start(dir.path(), &["people=(seats: 1, step_rate: Some(15.0), answer_timeout: 0.4)"]);
    assert_eq!(seats.len(), 1);
    let seat = &seats[0];

    // Tokens: the pages and sockets need them.
    assert_eq!(get_status(seat), 200);
    assert_eq!(get_status(&dashboard), 200);
    let (host, _) = split(seat);
    assert_eq!(get_status(&format!("http://{host}/seat/0?token=0000")), 401);
    assert_eq!(get_status(&format!("http://{host}/seat/0")), 401);
    assert_eq!(get_status(&format!("http://{host}/dashboard?token={}", "f".repeat(32))), 401);
    assert_eq!(get_status(&format!("http://{host}/seat/7?token=x")), 404);
    assert!(tokio_tungstenite::connect_async(format!("ws://{host}/ws/seat/0?token=nope")).await.is_err());

    let (mut socket, _) = tokio_tungstenite::connect_async(ws_url(seat)).await.expect("the seat connects");
    // A second page on the taken seat is refused.
    assert!(tokio_tungstenite::connect_async(ws_url(seat)).await.is_err(), "a second page took the seat");

    let mut given: Vec<(u64, u32, Vec<f32>)> = Vec::new();
    let mut skipped: Vec<(u64, u32)> = Vec::new();
    let (mut assigned, mut refusals, mut malformed_sent) = (0, 0, false);
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(120) {
        let Some(message) = socket.next().await else { break };
        let Ok(Message::Text(text)) = message else { break };
        let m: serde_json::Value = serde_json::from_str(text.as_str()).expect("JSON from the server");
        match m["type"].as_str() {
            Some("assign") => {
                assigned += 1;
                let (t, robot) = (m["t"].as_u64().expect("t"), m["robot"].as_u64().expect("robot") as u32);
                if m["kind"] == "reset" {
                    let confirm = serde_json::json!({"type": "confirm_reset", "t": t, "robot": robot});
                    socket.send(Message::text(confirm.to_string())).await.expect("send");
                } else if assigned % 5 == 0 {
                    skipped.push((t, robot)); // left to time out
                } else {
                    // First a refused answer (a robot the seat does not hold), then the real one.
                    if refusals == 0 {
                        let wrong = serde_json::json!({"type": "action", "t": t, "robot": robot + 100, "action": [0.0, 0.0]});
                        socket.send(Message::text(wrong.to_string())).await.expect("send");
                    }
                    let action = vec![0.5f32, -0.25];
                    let answer =
                        serde_json::json!({"type": "action", "t": t, "robot": robot, "action": action});
                    socket.send(Message::text(answer.to_string())).await.expect("send");
                    given.push((t, robot, action));
                }
            }
            Some("error") => {
                let message = m["message"].as_str().unwrap_or_default().to_owned();
                if message.starts_with("refused:") {
                    assert!(message.contains("does not hold robot"), "{message}");
                    refusals += 1;
                } else {
                    assert!(message.starts_with("malformed message"), "{message}");
                }
            }
            _ => {}
        }
        // Halfway, a malformed message: this connection closes, the run goes on, the seat reconnects.
        if given.len() == 10 && !malformed_sent {
            malformed_sent = true;
            socket.send(Message::text("{\"type\": \"jump\"}")).await.expect("send");
            loop {
                match socket.next().await {
                    Some(Ok(Message::Text(text))) if text.as_str().contains("malformed") => {}
                    Some(Ok(Message::Text(_))) => {}
                    _ => break,
                }
            }
            let mut again = None;
            for _ in 0..50 {
                if let Ok((s, _)) = tokio_tungstenite::connect_async(ws_url(seat)).await {
                    again = Some(s);
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            socket = again.expect("the seat reconnects after its connection closed");
        }
    }
    finished(child);
    assert!(
        malformed_sent && refusals >= 1 && given.len() > 10 && !skipped.is_empty(),
        "{assigned} assigned"
    );

    // D: exactly the seat's answers, labelled with its human (0) at their steps; no time-out.
    let pairs = fleet_driver::run::human_log::read(&dir.path().join("run/human_data.bin")).expect("log");
    let by_seat: Vec<(u64, u32, Vec<f32>)> =
        pairs.iter().filter(|p| p.human == 0).map(|p| (p.t, p.robot, p.action.clone())).collect();
    assert_eq!(by_seat, given);
    assert!(pairs.iter().all(|p| !skipped.contains(&(p.t, p.robot))));
    let seats_json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("run/seats.json")).expect("seats.json"),
    )
    .expect("json");
    assert_eq!(seats_json[0]["actions"].as_u64(), Some(given.len() as u64));
    assert!(seats_json[0]["unanswered"].as_u64().is_some_and(|n| n >= skipped.len() as u64));
    // How many steps ran before the page connected depends on the host's load (the run does not
    // wait for it), so only the count's presence is checked here; a seat that is away is never
    // assigned, step by step, in tests/suite/people.rs.
    assert!(seats_json[0]["away_steps"].as_u64().is_some(), "{seats_json}");
}

#[test]
fn a_scene_without_seats_is_refused() {
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let o = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["serve", &scene.display().to_string(), "--bind", "127.0.0.1:0", "--out", "/nonexistent/never"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && stderr.contains("has no seats for people"), "{stderr}");
    let o = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["check", &scene.display().to_string(), "--set", "people=(seats: 11)"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && stderr.contains("people.seats") && stderr.contains("at most M"),
        "{stderr}"
    );
}

/// A served run killed midway resumes with `fleet serve --resume` to the outputs of one never
/// interrupted (here with nobody connected, so that both runs are the same).
#[test]
fn a_served_run_resumes_from_its_saved_state() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let scene = scene.display().to_string();
    let sets = [
        "fleet.robots=8",
        "fleet.humans=2",
        "fleet.steps=120",
        "checkpoint_every=25",
        "agent=Expert((noise: 0.8))",
        "allocation=Random((threshold: 0.2))",
        "people=(seats: 1)",
    ];
    let serve = |extra: &[&str], failpoint: Option<&str>| {
        let mut command = Command::new(env!("CARGO_BIN_EXE_fleet"));
        command.args(["serve", &scene, "--bind", "127.0.0.1:0"]).args(extra).current_dir(dir.path());
        for s in sets {
            command.args(["--set", s]);
        }
        if let Some(point) = failpoint {
            command.env("FLEET_FAILPOINT", point);
        }
        command.output().expect("fleet serve runs")
    };
    assert!(serve(&["--out", "whole", "--start-after", "0"], None).status.success());
    assert!(
        !serve(&["--out", "crashed", "--start-after", "0"], Some("after-step:60")).status.success(),
        "the failpoint did not stop it"
    );
    assert!(dir.path().join("crashed.incomplete/state.bin").is_file());
    // Resumed, it waits up to two seconds for a person: a dashboard that connects meanwhile is
    // given the curves from the first step, not from the resumed one (the state was saved after 50).
    let mut command = Command::new(env!("CARGO_BIN_EXE_fleet"));
    command.args(["serve", &scene, "--bind", "127.0.0.1:0", "--resume", "crashed", "--start-after", "2"]);
    for s in sets {
        command.args(["--set", s]);
    }
    let mut child = command
        .current_dir(dir.path())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet serve starts");
    let (_, dashboard) = urls(&mut child);
    let history =
        tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime").block_on(
            async {
                let (mut socket, _) =
                    tokio_tungstenite::connect_async(ws_url(&dashboard)).await.expect("connects");
                let Some(Ok(Message::Text(text))) = socket.next().await else { panic!("no history") };
                serde_json::from_str::<serde_json::Value>(text.as_str()).expect("json")
            },
        );
    assert_eq!(history["type"], "history");
    let ts: Vec<f64> =
        history["points"].as_array().expect("points").iter().filter_map(|p| p[0].as_f64()).collect();
    assert!(ts.first() == Some(&0.0) && ts.last() == Some(&49.0), "{ts:?}");
    let stderr = finished(child);
    assert!(stderr.contains("the tokens are new"), "{stderr}");
    for file in ["metrics.csv", "scene.ron", "seats.json"] {
        assert!(
            std::fs::read(dir.path().join("whole").join(file)).expect("whole")
                == std::fs::read(dir.path().join("crashed").join(file)).expect("resumed"),
            "{file} differs"
        );
    }
}

/// With nobody at a seat the fleet does not step; it starts when a page takes one, so the seat is
/// never away; the pages are told where the run stands and that it ended; `/` says how to join.
#[tokio::test]
async fn the_fleet_waits_for_a_person_and_tells_the_pages_where_it_stands() {
    let dir = tempfile::tempdir().expect("temp dir");
    let (child, seats, dashboard) = start(dir.path(), &["people=(seats: 1, answer_timeout: 0.05)"]);
    let (host, _) = split(&seats[0]);
    let index = {
        let mut stream = TcpStream::connect(&host).expect("connect");
        write!(stream, "GET / HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n").expect("request");
        let mut response = String::new();
        let _ = stream.read_to_string(&mut response);
        response
    };
    assert!(index.starts_with("HTTP/1.1 200") && index.contains("To take a seat"), "{index}");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let metrics = std::fs::read_to_string(dir.path().join("run.incomplete/metrics.csv")).unwrap_or_default();
    assert!(metrics.lines().count() <= 1, "the fleet stepped with nobody there:\n{metrics}");

    let (mut watching, _) =
        tokio_tungstenite::connect_async(ws_url(&dashboard)).await.expect("the dashboard connects");
    let (mut socket, _) =
        tokio_tungstenite::connect_async(ws_url(&seats[0])).await.expect("the seat connects");
    let mut phases = Vec::new();
    let mut ended = String::new();
    while let Some(Ok(Message::Text(text))) = socket.next().await {
        let m: serde_json::Value = serde_json::from_str(text.as_str()).expect("json");
        if m["type"] == "status" {
            phases.push(m["phase"].as_str().unwrap_or_default().to_owned());
            if m["phase"] == "ended" {
                ended = m["text"].as_str().unwrap_or_default().to_owned();
            }
        }
    }
    assert!(phases.first().is_some_and(|p| p == "waiting" || p == "stepping"), "{phases:?}");
    let mut last = String::new();
    while let Some(Ok(Message::Text(text))) = watching.next().await {
        last = text.as_str().to_owned();
    }
    assert!(last.contains("The run has ended after 60 steps"), "the dashboard's last message: {last}");
    assert!(ended.contains("The run has ended after 60 steps"), "{phases:?} {ended}");
    let stderr = finished(child);
    assert!(stderr.contains("waiting for a person to open a seat's URL"), "{stderr}");
    let seats_json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("run/seats.json")).expect("seats.json"),
    )
    .expect("json");
    assert_eq!(seats_json[0]["away_steps"].as_u64(), Some(0), "{seats_json}");
}

/// `--start-after S` starts without people after S seconds, and says so.
#[test]
fn start_after_starts_without_people() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let out = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["serve", &scene.display().to_string(), "--bind", "127.0.0.1:0", "--start-after", "0.3"])
        .args(["--out", &dir.path().join("alone").display().to_string()])
        .args(["--set", "fleet.robots=4", "--set", "fleet.humans=1", "--set", "fleet.steps=20"])
        .args(["--set", "agent=Expert((noise: 0.8))", "--set", "people=(seats: 1)"])
        .output()
        .expect("runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.contains("nobody has taken a seat"), "{stderr}");
    let bad = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["serve", &scene.display().to_string(), "--start-after", "-1", "--set", "people=(seats: 1)"])
        .output()
        .expect("runs");
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("--start-after"));
}

/// While the agent pretrains, the terminal and the pages say so, with the phase's steps.
#[tokio::test]
async fn the_pages_and_the_terminal_show_the_pretraining() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["serve", &scene.display().to_string(), "--bind", "127.0.0.1:0", "--start-after", "0"])
        .args(["--out", &dir.path().join("run").display().to_string()])
        .args(["--set", "fleet.robots=4", "--set", "fleet.humans=1", "--set", "fleet.steps=5"])
        .args(["--set", "agent.hidden=[32, 32]", "--set", "agent.batch_size=64", "--set", "people=(seats: 1)"])
        .args(["--set", "agent.pretraining=(demonstrations: 500, policy_steps: 4000, constraint_data: 500, critic_steps: 8000)"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet serve starts");
    let (_, dashboard) = urls(&mut child);
    let (mut socket, _) = tokio_tungstenite::connect_async(ws_url(&dashboard)).await.expect("connects");
    let mut pretraining = Vec::new();
    while let Some(Ok(Message::Text(text))) = socket.next().await {
        let m: serde_json::Value = serde_json::from_str(text.as_str()).expect("json");
        if m["phase"] == "pretraining" {
            pretraining.push(m["text"].as_str().unwrap_or_default().to_owned());
        }
    }
    assert!(
        pretraining
            .iter()
            .any(|t| t.contains("The agent pretrains on offline data") && t.contains(" of 4000")),
        "{pretraining:?}"
    );
    let stderr = finished(child);
    assert!(stderr.contains("pretraining the agent on offline data"), "{stderr}");
}
