//! `fleet serve`: the time from a person's answer to the action applied, over loopback.
//!
//! A client plays the seat's page: when the fleet assigns it a robot, it sends a refused answer
//! first (a robot it does not hold: the server answers at once, without the fleet — the round
//! trip of the socket alone), then the real one, and times each until the server's reply: the
//! refusal, and `done` (the fleet took the action, ran the step's interventions and told the
//! page). Prints the median and 95th percentile of both, side by side, and their difference.
//!
//!     cargo bench --bench serve_latency

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

use futures_util::{SinkExt, StreamExt};
use tokio_tungstenite::tungstenite::Message;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["serve", &scene.display().to_string(), "--bind", "127.0.0.1:0"])
        .args(["--out", &dir.path().join("run").display().to_string()])
        .args(["--set", "fleet.robots=100", "--set", "fleet.humans=10", "--set", "fleet.steps=2000"])
        .args(["--set", "agent=Expert((noise: 0.8))", "--set", "allocation=Random((threshold: 0.2))"])
        .args(["--set", "people=(seats: 1, step_rate: None, answer_timeout: 5.0)"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("fleet serve starts");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let seat =
        lines.next().expect("a line").expect("text").split_once(": ").expect("seat 0: URL").1.to_owned();
    std::thread::spawn(move || for _ in lines {});
    let ws = seat.replacen("http://", "ws://", 1).replacen("/seat/", "/ws/seat/", 1);

    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    let (socket_only, applied) = runtime.block_on(async move {
        let (mut socket, _) = tokio_tungstenite::connect_async(ws).await.expect("the seat connects");
        let (mut socket_only, mut applied) = (Vec::new(), Vec::new());
        let mut pending: Option<(u64, Instant)> = None;
        while let Some(Ok(message)) = socket.next().await {
            let Message::Text(text) = message else { continue };
            let m: serde_json::Value = serde_json::from_str(text.as_str()).expect("JSON");
            match m["type"].as_str() {
                Some("assign") => {
                    let (t, robot) = (m["t"].as_u64().expect("t"), m["robot"].as_u64().expect("robot"));
                    let wrong = serde_json::json!({"type": "action", "t": t, "robot": robot + 1000, "action": [0.0, 0.0]});
                    let refusal_sent = Instant::now();
                    socket.send(Message::text(wrong.to_string())).await.expect("send");
                    let answer = if m["kind"] == "reset" {
                        serde_json::json!({"type": "confirm_reset", "t": t, "robot": robot})
                    } else {
                        serde_json::json!({"type": "action", "t": t, "robot": robot, "action": [1.0, 0.0]})
                    };
                    // The real answer once the refusal is back, so that the two never queue together.
                    while let Some(Ok(Message::Text(reply))) = socket.next().await {
                        if reply.as_str().contains("\"error\"") {
                            socket_only.push(refusal_sent.elapsed().as_secs_f64() * 1e3);
                            break;
                        }
                    }
                    pending = Some((t, Instant::now()));
                    socket.send(Message::text(answer.to_string())).await.expect("send");
                }
                Some("done") => {
                    if let Some((t, sent)) = pending.take()
                        && m["t"].as_u64() == Some(t)
                        && m["answered"] == true
                    {
                        applied.push(sent.elapsed().as_secs_f64() * 1e3);
                    }
                }
                _ => {}
            }
            if applied.len() >= 1000 {
                break;
            }
        }
        (socket_only, applied)
    });
    let _ = child.wait();
    let summary = |name: &str, mut ms: Vec<f64>| {
        ms.sort_by(f64::total_cmp);
        assert!(!ms.is_empty(), "no {name} measured");
        let (p50, p95) = (percentile(&ms, 0.5), percentile(&ms, 0.95));
        println!("{name:<34} n = {:>4}   median {p50:>7.3} ms   95th percentile {p95:>7.3} ms", ms.len());
        (p50, p95)
    };
    println!("fleet serve, N = 100, M = 10, one seat, loopback");
    let (s50, s95) = summary("socket round trip (refusal)", socket_only);
    let (a50, a95) = summary("answer to action applied (done)", applied);
    println!("the fleet's part: median {:.3} ms, 95th percentile {:.3} ms", a50 - s50, a95 - s95);
}
