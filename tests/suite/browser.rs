//! `fleet serve` in a real headless Chromium, driven over WebDriver (Debian's chromium and
//! chromium-driver; `.ci/run` installs them): a seat's page is given robots, draws them as their
//! environment does and is answered with key presses, which land in D labelled with the seat at
//! their steps; two people in two browsers supervise the paper's four block-pushing robots; the
//! dashboard renders a tile per robot and the four metric curves, and screenshots of the pages
//! are saved beside the run's outputs (and in `$FLEET_ARTIFACTS`).
//!
//! `.ci/run` sets `FLEET_REQUIRE_BROWSER=1`: there a missing browser fails the test; elsewhere it
//! says on stderr that it skips.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// A WebDriver session over plain HTTP/1.1 to a local chromedriver.
struct Driver {
    port: u16,
    session: String,
    process: Child,
}

fn http(port: u16, method: &str, path: &str, body: Option<&Value>) -> Value {
    let mut stream = TcpStream::connect(("127.0.0.1", port)).expect("chromedriver answers");
    let body = body.map(Value::to_string).unwrap_or_default();
    write!(
        stream,
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .expect("request");
    // Headers, then exactly Content-Length bytes (chromedriver keeps the connection open).
    let mut reader = BufReader::new(stream);
    let mut length = 0;
    loop {
        let mut line = String::new();
        reader.read_line(&mut line).expect("a header line");
        let line = line.trim_end();
        if line.is_empty() {
            break;
        }
        if let Some((name, value)) = line.split_once(':')
            && name.eq_ignore_ascii_case("content-length")
        {
            length = value.trim().parse().expect("a length");
        }
    }
    let mut body = vec![0u8; length];
    reader.read_exact(&mut body).expect("the body");
    serde_json::from_slice(&body).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&body)))
}

impl Driver {
    fn start(profile: &Path) -> Self {
        let port = TcpListener::bind("127.0.0.1:0").expect("a free port").local_addr().expect("addr").port();
        let process = Command::new("chromedriver")
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let start = Instant::now();
        while TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(start.elapsed() < Duration::from_secs(20), "chromedriver did not listen");
            std::thread::sleep(Duration::from_millis(50));
        }
        let capabilities = json!({"capabilities": {"alwaysMatch": {"goog:chromeOptions": {
            "binary": "/usr/bin/chromium",
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--window-size=1280,900", format!("--user-data-dir={}", profile.display())],
        }}}});
        let created = http(port, "POST", "/session", Some(&capabilities));
        let session =
            created["value"]["sessionId"].as_str().unwrap_or_else(|| panic!("{created}")).to_owned();
        Self { port, session, process }
    }

    fn call(&self, method: &str, path: &str, body: Option<&Value>) -> Value {
        http(self.port, method, &format!("/session/{}{path}", self.session), body)["value"].clone()
    }

    fn open(&self, url: &str) {
        self.call("POST", "/url", Some(&json!({ "url": url })));
    }

    fn script(&self, script: &str) -> Value {
        self.call("POST", "/execute/sync", Some(&json!({ "script": script, "args": [] })))
    }

    /// Presses one key in the page (a WebDriver key code, e.g. "\u{E014}" for ArrowRight).
    fn press(&self, key: &str) {
        let actions = json!({"actions": [{"type": "key", "id": "keyboard", "actions": [
            {"type": "keyDown", "value": key}, {"type": "keyUp", "value": key}]}]});
        self.call("POST", "/actions", Some(&actions));
    }

    fn screenshot(&self, path: &Path) {
        let data = self.call("GET", "/screenshot", None);
        std::fs::write(path, base64_decode(data.as_str().expect("base64"))).expect("write the screenshot");
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = http(self.port, "DELETE", &format!("/session/{}", self.session), None);
        let _ = self.process.kill();
        let _ = self.process.wait();
    }
}

/// Standard base64, as WebDriver sends screenshots.
fn base64_decode(text: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let bytes: Vec<u8> = text.bytes().filter(|c| *c != b'=' && !c.is_ascii_whitespace()).collect();
    let mut out = Vec::with_capacity(bytes.len() * 3 / 4);
    for chunk in bytes.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| u32::from(value(c))).collect();
        let n = v.iter().enumerate().fold(0u32, |n, (i, x)| n | (x << (18 - 6 * i)));
        out.extend(n.to_be_bytes()[1..chunk.len()].iter());
    }
    out
}

fn browser(test: &str) -> bool {
    let found = Command::new("chromedriver").arg("--version").output().is_ok_and(|o| o.status.success())
        && Path::new("/usr/bin/chromium").is_file();
    if found {
        return true;
    }
    assert!(
        std::env::var_os("FLEET_REQUIRE_BROWSER").is_none(),
        "chromium and chromedriver are missing: .ci/run installs Debian's chromium and chromium-driver"
    );
    let _ = writeln!(
        std::io::stderr(),
        "SKIPPED {test}: no chromium/chromedriver here (apt-get install chromium chromium-driver)"
    );
    false
}

#[test]
fn a_person_in_a_browser_supervises_with_the_keyboard_and_the_dashboard_renders() {
    if !browser("a_person_in_a_browser_supervises") {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/navigation.ron");
    let out = dir.path().join("run");
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args([
            "serve",
            &scene.display().to_string(),
            "--bind",
            "127.0.0.1:0",
            "--out",
            &out.display().to_string(),
        ])
        .args(["--set", "fleet.robots=4", "--set", "fleet.humans=1", "--set", "fleet.steps=200"])
        .args(["--set", "agent=Expert((noise: 0.8))", "--set", "allocation=Random((threshold: 0.2))"])
        // Ten steps a second, so that the browser is there before the run ends.
        .args(["--set", "people=(seats: 1, step_rate: Some(10.0), answer_timeout: 20.0)"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet serve starts");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let seat =
        lines.next().expect("a line").expect("text").split_once(": ").expect("seat 0: URL").1.to_owned();
    let dashboard =
        lines.next().expect("a line").expect("text").strip_prefix("dashboard: ").expect("URL").to_owned();
    std::thread::spawn(move || for _ in lines {});

    let profile = tempfile::tempdir().expect("profile");
    let driver = Driver::start(profile.path());
    // Before anyone takes a seat, the fleet waits, and the dashboard says so.
    driver.open(&dashboard);
    let status = wait_for_text(&driver, "status", "waits for a person to take a seat");
    std::thread::sleep(Duration::from_millis(500));
    let t = driver.script("return document.getElementById('t').textContent;");
    assert_eq!(t.as_str(), Some("–"), "the fleet stepped before a person took a seat ({status})");
    driver.open(&seat);
    let mut pressed: Vec<(u64, u32)> = Vec::new();
    let mut resets = 0;
    let start = Instant::now();
    let mut last = None;
    while pressed.len() + resets < 12 {
        if start.elapsed() > Duration::from_secs(240) {
            let state = driver.script("return document.getElementById('state').textContent;");
            panic!("the seat's page was not given 12 robots: {state}");
        }
        let current = driver.script("return (typeof current !== 'undefined' && current) ? [current.t, current.robot, current.kind] : null;");
        if let Some([t, robot, kind]) = current.as_array().map(|a| a.as_slice()) {
            let key = (t.as_u64().expect("t"), robot.as_u64().expect("robot") as u32);
            if last != Some(key) {
                last = Some(key);
                if kind == "reset" {
                    driver.press("\u{E007}"); // Enter
                    resets += 1;
                } else {
                    driver.press("\u{E014}"); // ArrowRight: action (1, 0)
                    pressed.push(key);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(30));
    }
    let done: u64 =
        driver.script("return Number(document.getElementById('done').textContent);").as_u64().unwrap_or(0);
    assert!(done >= 1, "the page counted no answered step");
    // The robot as navigation draws it (walls, goal cells, the robot), and the map's keys.
    let shapes = driver
        .script("const c = document.querySelector('canvas.view'); return c ? Number(c.dataset.shapes) : 0;");
    assert!(shapes.as_u64().is_some_and(|n| n >= 3), "no map on the seat's page: {shapes}");
    let keys = driver.script("return document.querySelectorAll('#keys li').length;");
    assert_eq!(keys.as_u64(), Some(4), "the arrow keys' legend");
    // The observation's values, as a page shows them for every environment (and alone for one
    // without a drawing): navigation's is the position (x, y).
    let observation = driver.script("return document.getElementById('observation').textContent;");
    let values: Vec<f64> =
        observation.as_str().unwrap_or_default().split(", ").filter_map(|v| v.parse().ok()).collect();
    assert_eq!(values.len(), 2, "the observation's values: {observation}");

    driver.open(&dashboard);
    let start = Instant::now();
    loop {
        let tiles = driver.script("return document.querySelectorAll('#tiles .tile').length;");
        if tiles.as_u64() == Some(4) {
            break;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "the dashboard drew no tiles: {tiles}");
        std::thread::sleep(Duration::from_millis(100));
    }
    let metrics = driver.script("return document.getElementById('metrics').textContent;");
    assert!(metrics.as_str().is_some_and(|m| m.contains("successes")), "{metrics}");
    wait_for_curves(&driver);
    driver.screenshot(&dir.path().join("dashboard.png"));

    // The run goes on without the seat (away) and ends; the dashboard says so.
    let ended = wait_for_text(&driver, "status", "The run has ended after 200 steps");
    assert!(ended.contains(&out.display().to_string()), "{ended}");
    drop(driver);
    let status = child.wait().expect("fleet serve ends");
    let mut stderr = String::new();
    child.stderr.take().expect("stderr").read_to_string(&mut stderr).expect("stderr");
    assert!(status.success(), "{stderr}");
    let screenshot = std::fs::read(dir.path().join("dashboard.png")).expect("screenshot");
    assert_eq!(&screenshot[..8], b"\x89PNG\r\n\x1a\n");
    std::fs::copy(dir.path().join("dashboard.png"), out.join("dashboard.png")).expect("keep the screenshot");
    if let Ok(artifacts) = std::env::var("FLEET_ARTIFACTS") {
        let _ = std::fs::create_dir_all(&artifacts);
        let _ = std::fs::copy(out.join("dashboard.png"), Path::new(&artifacts).join("dashboard.png"));
    }

    // D holds exactly the key presses' actions, for those robots at those steps, by the seat.
    let pairs = fleet::human_log::read(&out.join("human_data.bin")).expect("log");
    let by_seat: Vec<(u64, u32)> = pairs.iter().filter(|p| p.human == 0).map(|p| (p.t, p.robot)).collect();
    assert_eq!(by_seat, pressed);
    assert!(pairs.iter().filter(|p| p.human == 0).all(|p| p.action == vec![1.0, 0.0]));
}

/// Waits until the element `id` of the open page holds `text`; returns its whole text.
fn wait_for_text(driver: &Driver, id: &str, text: &str) -> String {
    let start = Instant::now();
    loop {
        let found = driver
            .script(&format!("const e = document.getElementById('{id}'); return e ? e.textContent : null;"));
        let found = found.as_str().unwrap_or_default().to_owned();
        if found.contains(text) {
            return found;
        }
        if start.elapsed() > Duration::from_secs(120) {
            let t = driver.script("const e = document.getElementById('t'); return e ? e.textContent : null;");
            panic!("#{id} never said {text:?}: {found:?} (step {t})");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits until the dashboard draws its four curves with more than one point each.
fn wait_for_curves(driver: &Driver) {
    let start = Instant::now();
    loop {
        let points = driver.script(
            "return Array.from(document.querySelectorAll('svg.curve')).map(s => [s.dataset.metric, Number(s.dataset.points), s.querySelector('polyline').getAttribute('points').split(' ').length]);",
        );
        let curves = points.as_array().cloned().unwrap_or_default();
        let drawn = curves.len() == 4
            && curves
                .iter()
                .all(|c| c[1].as_u64().is_some_and(|n| n >= 2) && c[2].as_u64().is_some_and(|n| n >= 2));
        if drawn {
            let names: Vec<&str> = curves.iter().filter_map(|c| c[0].as_str()).collect();
            assert_eq!(
                names,
                ["Cumulative successes", "Cumulative hard resets", "Cumulative idle time", "ROHE"]
            );
            return;
        }
        assert!(start.elapsed() < Duration::from_secs(60), "the dashboard drew no curves: {points}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn keep(out: &Path, from: &Path, name: &str) {
    std::fs::copy(from, out.join(name)).expect("keep the screenshot");
    if let Ok(artifacts) = std::env::var("FLEET_ARTIFACTS") {
        let _ = std::fs::create_dir_all(&artifacts);
        let _ = std::fs::copy(from, Path::new(&artifacts).join(name));
    }
}

#[test]
fn two_people_in_two_browsers_supervise_the_four_block_pushing_robots() {
    if !browser("two_people_in_two_browsers") {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/block_push.ron");
    let out = dir.path().join("run");
    // The paper's setup as the scene has it (4 robots, 2 seats, images, C.U.R.), with a short
    // pretraining and run, ten steps a second.
    let mut child = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["serve", &scene.display().to_string(), "--bind", "127.0.0.1:0", "--out", &out.display().to_string()])
        .args(["--set", "fleet.steps=400"])
        .args(["--set", "agent.pretraining=(demonstrations: 200, policy_steps: 20, constraint_data: 200, critic_steps: 20)"])
        .args(["--set", "people=(seats: 2, step_rate: Some(10.0), answer_timeout: 20.0)"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("fleet serve starts");
    let mut lines = BufReader::new(child.stdout.take().expect("stdout")).lines();
    let mut url =
        || lines.next().expect("a line").expect("text").split_once(": ").expect("NAME: URL").1.to_owned();
    let (seat0, seat1, dashboard) = (url(), url(), url());
    std::thread::spawn(move || for _ in lines {});

    let profiles = [
        tempfile::tempdir().expect("profile"),
        tempfile::tempdir().expect("profile"),
        tempfile::tempdir().expect("profile"),
    ];
    let people = [Driver::start(profiles[0].path()), Driver::start(profiles[1].path())];
    let viewer = Driver::start(profiles[2].path());
    people[0].open(&seat0);
    people[1].open(&seat1);
    viewer.open(&dashboard);
    // Seat 0 pushes +x (ArrowRight, action 0), seat 1 −z (ArrowUp, action 3).
    let keys = [("\u{E014}", 0.0f32), ("\u{E013}", 3.0f32)];
    let mut pressed: [Vec<(u64, u32)>; 2] = [Vec::new(), Vec::new()];
    let mut last = [None, None];
    let mut drew = [false, false];
    let start = Instant::now();
    while pressed.iter().any(|p| p.len() < 12) {
        assert!(
            start.elapsed() < Duration::from_secs(240),
            "the two seats were not given robots: {pressed:?}"
        );
        for (seat, driver) in people.iter().enumerate() {
            let current = driver.script("return (typeof current !== 'undefined' && current) ? [current.t, current.robot, current.kind] : null;");
            let Some([t, robot, kind]) = current.as_array().map(|a| a.as_slice()) else { continue };
            let key = (t.as_u64().expect("t"), robot.as_u64().expect("robot") as u32);
            if last[seat] == Some(key) {
                continue;
            }
            last[seat] = Some(key);
            if kind == "reset" {
                driver.press("\u{E007}");
                continue;
            }
            // The overhead view (table, band, goal, cube) and the image the robot sees.
            if !drew[seat] {
                let drawn = driver.script("const v = document.querySelector('canvas.view'); return [v ? Number(v.dataset.shapes) : 0, document.querySelectorAll('canvas.image').length, document.querySelectorAll('#keys li').length];");
                assert_eq!(
                    drawn,
                    json!([4, 1, 4]),
                    "seat {seat}'s page: overhead shapes, robot's image, keys"
                );
                drew[seat] = true;
            }
            if seat == 0 && pressed[0].len() == 3 {
                driver.screenshot(&dir.path().join("seat.png"));
            }
            if seat == 1 && pressed[1].len() == 10 {
                viewer.screenshot(&dir.path().join("dashboard.png"));
            }
            driver.press(keys[seat].0);
            pressed[seat].push(key);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    // The queue with its reasons, on a seat's page.
    let queue = people[0].script("return Array.from(document.querySelectorAll('#queue tbody tr')).map(r => r.children[2].textContent);");
    assert!(queue.as_array().is_some_and(|q| !q.is_empty()), "no queue on the seat's page: {queue}");

    // The people leave (their seats are away, the robots go on alone); the operator looks.
    drop(people);
    wait_for_curves(&viewer);
    // The robots go on alone at ten steps a second: the dashboard follows them.
    let start = Instant::now();
    while viewer
        .script("return Number(document.getElementById('t').textContent);")
        .as_u64()
        .is_none_or(|t| t < 100)
    {
        assert!(start.elapsed() < Duration::from_secs(120), "the dashboard did not follow the run");
        std::thread::sleep(Duration::from_millis(100));
    }
    let helpers = viewer.script("return document.getElementById('helpers').textContent;");
    assert!(helpers.as_str().is_some_and(|h| h.contains("human") || h.contains("nobody")), "{helpers}");
    drop(viewer);

    let status = child.wait().expect("fleet serve ends");
    let mut stderr = String::new();
    child.stderr.take().expect("stderr").read_to_string(&mut stderr).expect("stderr");
    assert!(status.success(), "{stderr}");
    keep(&out, &dir.path().join("seat.png"), "block_push_seat.png");
    keep(&out, &dir.path().join("dashboard.png"), "block_push_dashboard.png");

    // D: each person's pushes, for the robots they held at those steps, labelled with their seat.
    let pairs = fleet::human_log::read(&out.join("human_data.bin")).expect("log");
    for (seat, (_, action)) in keys.iter().enumerate() {
        let by_seat: Vec<(u64, u32)> =
            pairs.iter().filter(|p| p.human == seat as u32).map(|p| (p.t, p.robot)).collect();
        assert_eq!(by_seat, pressed[seat], "seat {seat}");
        assert!(pairs.iter().filter(|p| p.human == seat as u32).all(|p| p.action == vec![*action]));
    }
    let seats: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("seats.json")).expect("seats.json"))
            .expect("json");
    for seat in 0..2 {
        assert_eq!(seats[seat]["actions"].as_u64(), Some(pressed[seat].len() as u64), "{seats}");
    }
}
