//! Remote robots against the same robots in the fleet's process: the time of one fleet step
//! (`app.update()`, all nine sets) of `scenes/remote_navigation.ron` with the fixed agent, its
//! robots hosted by `fleet robots` in another process over loopback zenoh (`hosting: Network`),
//! and through the same messages in the fleet's own process (`hosting: InProcess`), side by side,
//! at N = 100 and N = 1,000. Prints the median and 95th percentile of both and their ratio, and
//! the host's CPU time per robot-step (from `/proc/<pid>/stat`) as robots one core hosts at a
//! control rate of 10 steps a second.
//!
//!     cargo bench --bench remote

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Instant;

const WARM_UP: usize = 100;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// The overrides of a run of `robots` robots listening at `endpoint`, with keys from `keys`.
fn overrides(robots: usize, endpoint: &str, keys: &Path, hosting: &str) -> Vec<String> {
    vec![
        format!("fleet.robots={robots}"),
        format!("fleet.humans={}", robots / 10),
        "fleet.steps=1000000".into(),
        "agent=Expert((noise: 0.5))".into(),
        "allocation=Random((threshold: 0.2))".into(),
        format!("environment.keys=File(\"{}\")", keys.display()),
        format!("environment.listen=\"{endpoint}\""),
        "environment.deadline_ms=5000".into(),
        "environment.join_wait_s=120".into(),
        format!("environment.hosting={hosting}"),
    ]
}

fn scene_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/remote_navigation.ron")
}

/// Milliseconds of each of `steps` fleet steps after the warm-up.
fn time_steps(app: &mut bevy_app::App, steps: usize) -> Vec<f64> {
    for _ in 0..WARM_UP {
        app.update();
    }
    let mut times: Vec<f64> = (0..steps)
        .map(|_| {
            let started = Instant::now();
            app.update();
            started.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    times.sort_by(f64::total_cmp);
    times
}

/// User plus system CPU seconds of process `pid` so far (Linux's clock ticks of 1/100 s).
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).expect("the host's /proc stat");
    let fields: Vec<&str> = stat.rsplit_once(')').expect("(comm)").1.split_whitespace().collect();
    let ticks: u64 = fields[11].parse::<u64>().expect("utime") + fields[12].parse::<u64>().expect("stime");
    ticks as f64 / 100.0
}

fn main() {
    let dir = tempfile::tempdir().expect("temp dir");
    println!(
        "| N | in-process p50 / p95 | remote p50 / p95 | ratio p50 / p95 | host CPU per robot-step | robots per host core at 10 Hz |"
    );
    println!("| --- | --- | --- | --- | --- | --- |");
    for (robots, steps) in [(100, 2_000), (1_000, 400)] {
        let keys = dir.path().join(format!("robots-{robots}.keys"));
        let lines: String = (0..robots).map(|i| format!("{i} bench-key-{i:06}\n")).collect();
        std::fs::write(&keys, lines).expect("write keys");
        let port =
            std::net::TcpListener::bind("127.0.0.1:0").expect("bind").local_addr().expect("address").port();
        let endpoint = format!("tcp/127.0.0.1:{port}");

        let local =
            fleet_driver::scene::load(&scene_path(), &overrides(robots, &endpoint, &keys, "InProcess"))
                .expect("scene");
        let mut app = fleet_driver::build_app(&local, fleet_driver::AppOptions::default());
        let in_process = time_steps(&mut app, steps);
        drop(app);

        let set = overrides(robots, &endpoint, &keys, "Network");
        let remote = fleet_driver::scene::load(&scene_path(), &set).expect("scene");
        let mut host: Child = Command::new(env!("CARGO_BIN_EXE_fleet"))
            .arg("robots")
            .arg(scene_path())
            .args(set.iter().flat_map(|s| ["--set".to_owned(), s.clone()]))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("fleet robots starts");
        let mut app = fleet_driver::build_app(&remote, fleet_driver::AppOptions::default());
        for _ in 0..WARM_UP {
            app.update();
        }
        let cpu_before = cpu_seconds(host.id());
        let networked = time_steps(&mut app, steps);
        let host_cpu = cpu_seconds(host.id()) - cpu_before;
        drop(app);
        let _ = host.wait();

        let per_robot_step = host_cpu / ((WARM_UP + steps) * robots) as f64;
        let [lp50, lp95] = [percentile(&in_process, 0.5), percentile(&in_process, 0.95)];
        let [rp50, rp95] = [percentile(&networked, 0.5), percentile(&networked, 0.95)];
        println!(
            "| {robots} | {lp50:.3} / {lp95:.3} ms | {rp50:.3} / {rp95:.3} ms | {:.1} / {:.1} | {:.1} µs | {:.0} |",
            rp50 / lp50,
            rp95 / lp95,
            per_robot_step * 1e6,
            1.0 / (per_robot_step * 10.0)
        );
    }
}
