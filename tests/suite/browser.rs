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

    /// Presses a key down and keeps it down (until [`Driver::key_up`]).
    fn key_down(&self, key: &str) {
        let actions = json!({"actions": [{"type": "key", "id": "keyboard", "actions": [{"type": "keyDown", "value": key}]}]});
        self.call("POST", "/actions", Some(&actions));
    }

    /// Releases a key pressed with [`Driver::key_down`].
    fn key_up(&self, key: &str) {
        let actions = json!({"actions": [{"type": "key", "id": "keyboard", "actions": [{"type": "keyUp", "value": key}]}]});
        self.call("POST", "/actions", Some(&actions));
    }

    /// Presses the mouse `dy` pixels from the middle of the element `selector` and keeps it
    /// pressed for `hold`, then releases it.
    fn drag_hold(&self, selector: &str, dy: i64, hold: Duration) {
        let found = self.call("POST", "/element", Some(&json!({"using": "css selector", "value": selector})));
        let element = found
            .as_object()
            .and_then(|o| o.values().next())
            .and_then(Value::as_str)
            .expect("the element")
            .to_owned();
        let origin = json!({ "element-6066-11e4-a52e-4f735466cecf": element });
        let actions = json!({"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": [
            {"type": "pointerMove", "origin": origin, "x": 0, "y": dy},
            {"type": "pointerDown", "button": 0},
            {"type": "pause", "duration": hold.as_millis() as u64},
            {"type": "pointerUp", "button": 0}]}]});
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
    let pairs = fleet_driver::run::human_log::read(&out.join("human_data.bin")).expect("log");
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
    let pairs = fleet_driver::run::human_log::read(&out.join("human_data.bin")).expect("log");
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

/// A simulated participant at the corrective operator's page: it reads what the page shows (the
/// highlighted robot, whether its tool is over paint) every 20 ms and, a reaction time later
/// (200 ms ± 50 ms), holds ArrowUp while it is, releasing it when it is not.
struct Participant {
    reaction: Duration,
    jitter: u64,
    state: u64,
    pressed: bool,
    pending: Option<(Instant, bool)>,
    presses: usize,
}

impl Participant {
    fn new(seed: u64) -> Self {
        Self {
            reaction: Duration::from_millis(150),
            jitter: 100,
            state: seed.wrapping_mul(6364136223846793005) | 1,
            pressed: false,
            pending: None,
            presses: 0,
        }
    }

    fn jitter(&mut self) -> Duration {
        self.state = self.state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        Duration::from_millis((self.state >> 33) % (self.jitter + 1))
    }

    /// Operates until the page says the session has ended; `each` is called with the page's
    /// tick whenever a robot needs the operator.
    /// Operates the page until the session ends; `each(driver, tick, pressed_before)` is called
    /// at every look at a page with a low robot, `pressed_before` saying that the key has been
    /// pressed and is up now.
    fn operate(&mut self, driver: &Driver, mut each: impl FnMut(&Driver, u64, bool)) {
        let start = Instant::now();
        loop {
            assert!(start.elapsed() < Duration::from_secs(300), "the session did not end");
            let seen = driver.script(
                "const low = document.querySelector('.robot[data-low=\"true\"]'); \
                 return [document.body.dataset.phase || '', low ? low.dataset.overPaint === 'true' : false, Number(document.body.dataset.tick || 0), !!low];",
            );
            let phase = seen[0].as_str().unwrap_or_default();
            if phase == "ended" {
                break;
            }
            let want = seen[1].as_bool().unwrap_or(false);
            if seen[3].as_bool() == Some(true) {
                each(driver, seen[2].as_u64().unwrap_or(0), self.presses > 0 && !self.pressed);
            }
            match self.pending {
                Some((_, w)) if w != want => self.pending = None,
                None if want != self.pressed => {
                    let at = Instant::now() + self.reaction + self.jitter();
                    self.pending = Some((at, want));
                }
                _ => {}
            }
            if let Some((at, w)) = self.pending
                && Instant::now() >= at
            {
                if w {
                    driver.key_down("\u{E013}"); // ArrowUp
                    self.presses += 1;
                } else {
                    driver.key_up("\u{E013}");
                }
                self.pressed = w;
                self.pending = None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if self.pressed {
            driver.key_up("\u{E013}");
        }
    }
}

#[test]
fn two_simulated_participants_run_the_pilot_study_at_the_operator_page_and_compare_reports_it() {
    use super::operator::{check_corrections, overrides, session_finished, start_session};
    if !browser("two_simulated_participants_run_the_pilot_study") {
        return;
    }
    let dir = tempfile::tempdir().expect("temp dir");
    let study = dir.path().join("study");
    // Ticks of 0.1 s: a stretch over paint outlasts the simulated person's reaction (150–250 ms)
    // on a loaded machine too.
    let time_scale = 2.5;
    for participant in 0..2usize {
        let out = study.join(format!("p{participant}"));
        let (child, url) = start_session(&out, participant, time_scale, &[]);
        let profile = tempfile::tempdir().expect("profile");
        let driver = Driver::start(profile.path());
        driver.open(&url);
        let mut shot = participant == 0;
        let mut other_inputs = participant == 1;
        let mut person = Participant::new(participant as u64 + 1);
        person.operate(&driver, |driver, tick, pressed_before| {
            // Participant 0: a picture of the page while a robot needs the operator.
            if shot && tick > 20 {
                let drawn = driver.script("return Number(document.getElementById('plan').dataset.segments || 0);");
                if drawn.as_u64().is_some_and(|n| n >= 2) {
                    driver.screenshot(&dir.path().join("operator.png"));
                    shot = false;
                }
            }
            // Participant 1 also tries a gamepad (the stick 60% up) and the mouse (the slider's
            // upper half held), once each, after its first press of a key, with the key up (so
            // that a slow machine's few low stretches over paint are not spent on them).
            if other_inputs && pressed_before {
                other_inputs = false;
                driver.script("navigator.getGamepads = () => [{ id: 'test pad', axes: [0, -0.6], buttons: [] }]; return 0;");
                wait_for_text(driver, "u", "0.60");
                std::thread::sleep(Duration::from_millis(400));
                driver.script("navigator.getGamepads = () => []; return 0;");
                wait_for_text(driver, "u", "0.00");
                driver.drag_hold("#slider", -56, Duration::from_millis(400));
            }
        });
        drop(driver);
        session_finished(child);
        assert!(person.presses > 0, "participant {participant} never pressed");
        let corrected = check_corrections(&out, &overrides(time_scale));
        assert!(corrected > 0, "participant {participant}: no correction arrived");
        let session: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("session.json")).expect("session.json"))
                .expect("JSON");
        let order = if participant == 0 { ["serial", "parallel"] } else { ["parallel", "serial"] };
        assert_eq!(session["order"], json!(order), "counterbalanced");
        assert_eq!(session["operator"], "person");
        if participant == 1 {
            let inputs: Vec<f64> = super::operator::ticks(&out).iter().map(|t| t.input).collect();
            assert!(inputs.iter().any(|&u| (u - 0.6).abs() < 1e-9), "the gamepad's input never arrived");
            assert!(
                inputs.iter().any(|&u| u > 0.3 && u < 0.7 && (u - 0.6).abs() > 1e-9),
                "the slider's input never arrived"
            );
        }
        let clock: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("clock.json")).expect("clock.json"))
                .expect("JSON");
        assert!(clock["ticks"].as_u64().is_some_and(|t| t > 100) && clock["late_ticks"].is_u64(), "{clock}");
    }
    keep(&study, &dir.path().join("operator.png"), "schedule_operator.png");

    // The report over both participants, against a computation of its own from rounds.csv.
    let output = Command::new(env!("CARGO_BIN_EXE_fleet"))
        .args(["compare", &study.display().to_string()])
        .output()
        .expect("compare");
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(study.join("study.json")).expect("study.json"))
            .expect("JSON");
    let per_participant = |p: usize, measure: &str| -> (f64, f64) {
        let text = std::fs::read_to_string(study.join(format!("p{p}/rounds.csv"))).expect("rounds.csv");
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().expect("header").split(',').collect();
        let col = header.iter().position(|h| *h == measure).expect("the column");
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        let of = |c: &str| -> Vec<f64> {
            rows.iter().filter(|r| r[1] == c).map(|r| r[col].parse().expect("a number")).collect()
        };
        let total = |v: Vec<f64>| {
            if matches!(measure, "paint_removed" | "force_error") {
                v.iter().sum::<f64>() / v.len() as f64
            } else {
                v.iter().sum()
            }
        };
        (total(of("serial")), total(of("parallel")))
    };
    assert_eq!(report["operators"][0]["operator"], "person", "{report}");
    assert_eq!(
        report["between"].as_array().map(Vec::len),
        Some(0),
        "one operator: nothing between operators"
    );
    for (m, measure) in
        ["time_on_task", "operator_idle", "paint_removed", "corrections", "force_error"].iter().enumerate()
    {
        let test = &report["operators"][0]["tests"][m];
        assert_eq!(test["measure"], *measure);
        let (a0, b0) = per_participant(0, measure);
        let (a1, b1) = per_participant(1, measure);
        let (d0, d1) = (b0 - a0, b1 - a1);
        let mean = (d0 + d1) / 2.0;
        let sd = ((d0 - mean).powi(2) + (d1 - mean).powi(2)).sqrt(); // n − 1 = 1
        let close = |key: &str, expected: f64| {
            let got = test[key].as_f64().unwrap_or_else(|| panic!("{measure}.{key}: {test}"));
            assert!(
                (got - expected).abs() <= 1e-9 * expected.abs().max(1.0),
                "{measure}.{key}: {got} vs {expected}"
            );
        };
        close("mean_serial", (a0 + a1) / 2.0);
        close("mean_parallel", (b0 + b1) / 2.0);
        close("mean_difference", mean);
        close("sd_difference", sd);
        assert_eq!(test["df"], 1);
        // With one degree of freedom Student's t is Cauchy's: t₀.₉₇₅ = tan(0.475 π), and the
        // two-sided p of t is 1 − 2 atan(|t|) / π.
        let half = (0.475 * std::f64::consts::PI).tan() * sd / 2f64.sqrt();
        let interval = &test["interval"];
        assert!(
            (interval["lo"].as_f64().expect("a value") - (mean - half)).abs() < 1e-6 * half.max(1.0),
            "{measure}: {interval}"
        );
        assert!(
            (interval["hi"].as_f64().expect("a value") - (mean + half)).abs() < 1e-6 * half.max(1.0),
            "{measure}: {interval}"
        );
        if sd > 0.0 {
            let t = mean / (sd / 2f64.sqrt());
            close("t", t);
            close("f", t * t);
            close("dz", mean / sd);
            let p = 1.0 - 2.0 * t.abs().atan() / std::f64::consts::PI;
            let got = test["p"].as_f64().expect("p");
            assert!((got - p).abs() < 1e-6, "{measure}: p {got} vs {p}");
        } else {
            assert!(test["t"].is_null(), "{measure}: equal differences have no t");
        }
    }
    let markdown = std::fs::read_to_string(study.join("study.md")).expect("study.md");
    assert!(markdown.contains("2 participants (1 serial first, 1 parallel first)"), "{markdown}");
}
