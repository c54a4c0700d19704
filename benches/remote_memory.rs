//! Resident memory of a long remote run: `fleet run scenes/remote_navigation.ron` with the fixed
//! agent (N = 10 robots hosted by `fleet robots` in another process, over loopback), for
//! T = 100,000 and T = 1,000,000 steps with the trace written, each run's peak resident set
//! (`VmHWM` of `/proc/<pid>/status`, read every 20 ms until it exits) side by side, and their
//! ratio. An unbounded run needs a ratio near 1: nothing the fleet keeps grows with T.
//!
//!     cargo bench --bench remote_memory

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const ROBOTS: usize = 10;

/// `VmHWM` of process `pid` in kB, if it is still there.
fn peak_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Peak resident kB and wall seconds of a `steps`-step remote run.
fn run(dir: &Path, steps: u64) -> (u64, f64) {
    let keys = dir.join("robots.keys");
    let lines: String = (0..ROBOTS).map(|i| format!("{i} bench-key-{i:06}\n")).collect();
    std::fs::write(&keys, lines).expect("write keys");
    let port =
        std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("address").port();
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/remote_navigation.ron");
    let set = [
        format!("fleet.robots={ROBOTS}"),
        "fleet.humans=2".into(),
        format!("fleet.steps={steps}"),
        "agent=Expert((noise: 0.5))".into(),
        "allocation=Random((threshold: 0.2))".into(),
        format!("environment.keys=\"{}\"", keys.display()),
        format!("environment.listen=\"tcp/127.0.0.1:{port}\""),
        "environment.deadline_ms=5000".into(),
    ];
    let sets: Vec<String> = set.iter().flat_map(|s| ["--set".to_owned(), s.clone()]).collect();
    let started = Instant::now();
    let mut fleet = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .arg("run")
        .arg(&scene)
        .args(["--trace", "--quiet", "--force", "--out"])
        .arg(dir.join(format!("run-{steps}")))
        .args(&sets)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("fleet run starts");
    let mut host = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .arg("robots")
        .arg(&scene)
        .args(&sets)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("fleet robots starts");
    let mut peak = 0;
    while fleet.try_wait().expect("the fleet").is_none() {
        peak = peak_kb(fleet.id()).unwrap_or(peak).max(peak);
        std::thread::sleep(Duration::from_millis(20));
    }
    let wall = started.elapsed().as_secs_f64();
    let _ = host.wait();
    (peak, wall)
}

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    println!("| T | peak RSS | wall |");
    println!("| --- | --- | --- |");
    let mut peaks = Vec::new();
    for steps in [100_000, 1_000_000] {
        let (kb, wall) = run(dir.path(), steps);
        println!("| {steps} | {:.1} MiB ({kb} kB) | {wall:.1} s |", kb as f64 / 1024.0);
        peaks.push(kb as f64);
        // The outputs of the run are not needed: the next run's disk is kept small.
        let _ = std::fs::remove_dir_all(dir.path().join(format!("run-{steps}")));
    }
    println!("ratio 1,000,000 / 100,000: {:.3}", peaks[1] / peaks[0]);
}
