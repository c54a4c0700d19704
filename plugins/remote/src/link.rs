//! How the fleet's messages reach its robots: a zenoh session that robots connect to, or robots
//! simulated in the fleet's own process through the very same bytes.

use std::collections::VecDeque;
use std::sync::mpsc::{self, Receiver};
use std::time::Instant;

use fleet_framework::EnvironmentChoice;
use fleet_robot::{Body, Down, MoveOutcome, Up, protocol, respond};
use zenoh::Wait;

/// A message that came in: the robot its key names (or the key, when it names none of the
/// fleet's robots) and its bytes.
pub struct Incoming {
    /// The robot index the key names, or the key as it came.
    pub robot: Result<usize, String>,
    /// The message.
    pub bytes: Vec<u8>,
}

/// The fleet's side of a link to its robots.
pub trait Transport: Send {
    /// Sends `bytes` to robot `robot`.
    fn send(&mut self, robot: usize, bytes: Vec<u8>);
    /// The next message, waiting until `until` at most.
    fn recv(&mut self, until: Instant) -> Option<Incoming>;
}

/// The fleet could not listen for its robots.
#[derive(Debug, thiserror::Error)]
#[error("{}{message}", if endpoint.is_empty() { String::new() } else { format!("cannot listen at {endpoint}: ") })]
pub struct LinkError {
    /// The endpoint of the scene's `listen` (empty when the message names it).
    pub endpoint: String,
    /// zenoh's reason.
    pub message: String,
}

/// Whether `endpoint` (`tcp/HOST:PORT`) can be listened at: a port another program holds is
/// found here, before zenoh (which would say so in its own words), and named with a free one to
/// try instead.
pub fn check_endpoint(endpoint: &str) -> Result<(), LinkError> {
    let said = |message: String| LinkError { endpoint: String::new(), message };
    check_address(endpoint).map_err(said)
}

fn check_address(endpoint: &str) -> Result<(), String> {
    use std::net::{TcpListener, ToSocketAddrs};
    let Some(address) = endpoint.strip_prefix("tcp/").or_else(|| endpoint.strip_prefix("tls/")) else {
        return Ok(());
    };
    let scheme = &endpoint[..3];
    let addrs: Vec<std::net::SocketAddr> = match address.to_socket_addrs() {
        Ok(addrs) => addrs.collect(),
        Err(e) => return Err(format!("{endpoint}: not an address here ({e})")),
    };
    let Some(first) = addrs.first().copied() else { return Err(format!("{endpoint}: not an address here")) };
    match TcpListener::bind(first) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::AddrInUse => {
            let next = (first.port().saturating_add(1)..=u16::MAX)
                .find(|&p| TcpListener::bind((first.ip(), p)).is_ok())
                .unwrap_or(0);
            let host = address.rsplit_once(':').map_or(address, |(h, _)| h);
            Err(format!(
                "{endpoint} is in use; give another, e.g. --set environment.listen={scheme}/{host}:{next}"
            ))
        }
        Err(e) => Err(format!("{endpoint}: cannot listen there: {e}")),
    }
}

/// zenoh's error text without the source locations it carries (paths inside the build
/// machine's crate registry): what a user can act on.
pub fn plain(error: &dyn std::fmt::Display) -> String {
    let text = error.to_string();
    let words: Vec<&str> = text
        .split_whitespace()
        .filter(|w| !(w.contains(".rs:") || w.contains("/.cargo/") || w.contains("/registry/src/")))
        .collect();
    let mut out = words.join(" ");
    while out.ends_with(" at") || out.ends_with(" at.") {
        out.truncate(out.rfind(" at").unwrap_or(out.len()));
    }
    out.trim_end_matches(['(', ' ']).to_owned()
}

/// A zenoh session that listens at the fleet's endpoint.
pub struct ZenohLink {
    session: zenoh::Session,
    _alive: zenoh::liveliness::LivelinessToken,
    name: String,
    publishers: Vec<Option<zenoh::pubsub::Publisher<'static>>>,
    rx: Receiver<Incoming>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl ZenohLink {
    /// Listens at `endpoint` for the robots of the fleet `name` of `robots` robots; at a `tls/`
    /// endpoint with `tls`'s certificates, and only robots with a certificate its authority
    /// signed are let connect.
    pub fn listen(
        endpoint: &str,
        name: &str,
        robots: usize,
        tls: Option<&crate::TlsConfig>,
    ) -> Result<Self, LinkError> {
        let fail = |message: String| LinkError { endpoint: endpoint.to_owned(), message };
        check_endpoint(endpoint)?;
        let mut config = zenoh::Config::default();
        for (key, value) in [
            ("mode", "\"peer\"".to_owned()),
            ("listen/endpoints", format!("[\"{endpoint}\"]")),
            ("connect/endpoints", "[]".to_owned()),
            ("scouting/multicast/enabled", "false".to_owned()),
            ("scouting/gossip/enabled", "false".to_owned()),
        ] {
            config.insert_json5(key, &value).map_err(|e| fail(format!("zenoh setting {key}: {e}")))?;
        }
        if let Some(tls) = tls {
            let text = |p: &std::path::Path| format!("{:?}", p.display().to_string());
            for (key, value) in [
                ("transport/link/tls/root_ca_certificate", text(&tls.root_ca)),
                ("transport/link/tls/listen_certificate", text(&tls.certificate)),
                ("transport/link/tls/listen_private_key", text(&tls.private_key)),
                ("transport/link/tls/enable_mtls", "true".to_owned()),
            ] {
                config.insert_json5(key, &value).map_err(|e| fail(format!("zenoh setting {key}: {e}")))?;
            }
        }
        let session = zenoh::open(config).wait().map_err(|e| fail(plain(&e)))?;
        let alive = session
            .liveliness()
            .declare_token(protocol::alive_key(name))
            .wait()
            .map_err(|e| fail(format!("zenoh liveliness: {}", plain(&e))))?;
        let (tx, rx) = mpsc::channel();
        let prefix = format!("fleet/{name}/up/");
        let subscriber = session
            .declare_subscriber(format!("fleet/{name}/up/*"))
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                let id = key.strip_prefix(&prefix).unwrap_or(key);
                let robot = match id.parse::<usize>() {
                    Ok(i) if i < robots && id == i.to_string() => Ok(i),
                    _ => Err(id.to_owned()),
                };
                let _ = tx.send(Incoming { robot, bytes: sample.payload().to_bytes().into_owned() });
            })
            .wait()
            .map_err(|e| fail(format!("zenoh subscriber: {}", plain(&e))))?;
        Ok(Self {
            session,
            _alive: alive,
            name: name.to_owned(),
            publishers: (0..robots).map(|_| None).collect(),
            rx,
            _subscriber: subscriber,
        })
    }
}

impl Transport for ZenohLink {
    fn send(&mut self, robot: usize, bytes: Vec<u8>) {
        let slot = &mut self.publishers[robot];
        if slot.is_none() {
            *slot = self.session.declare_publisher(protocol::down_key(&self.name, robot)).wait().ok();
        }
        if let Some(p) = slot {
            // A robot that is gone loses the message; the deadline says so.
            let _ = p.put(bytes).wait();
        }
    }

    fn recv(&mut self, until: Instant) -> Option<Incoming> {
        let wait = until.saturating_duration_since(Instant::now());
        // A timeout and a closed session both mean: nothing more this step.
        self.rx.recv_timeout(wait).ok()
    }
}

impl Drop for ZenohLink {
    fn drop(&mut self) {
        // Let the last messages (the run's end) leave before the session closes.
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// A robot of the task simulated on its own, as a [`Body`].
pub struct SoloBody(Box<dyn fleet_framework::solo::SoloRobot>, usize);

impl SoloBody {
    /// The robot as a body.
    pub fn new(robot: Box<dyn fleet_framework::solo::SoloRobot>) -> Self {
        let dims = robot.spaces().observation_dims;
        Self(robot, dims)
    }
}

impl Body for SoloBody {
    fn observe(&mut self, observation: &mut Vec<f32>) {
        observation.resize(self.1, 0.0);
        self.0.observe(observation);
    }
    fn constraint(&mut self) -> bool {
        self.0.constraint()
    }
    fn supervise(&mut self, action: &mut [f32]) {
        self.0.supervise(action);
    }
    fn step(&mut self, action: &[f32]) -> MoveOutcome {
        let m = self.0.step(action);
        MoveOutcome { success: m.success, successes: m.successes, reward: m.reward }
    }
    fn reset(&mut self) {
        self.0.reset();
    }
}

struct Resident {
    token: String,
    joined: Option<(u64, SoloBody, usize)>,
}

/// The task's robots simulated in the fleet's process: each message is encoded, decoded and
/// answered as a robot host would, at once.
pub struct InProcess {
    task: EnvironmentChoice,
    robots: Vec<Resident>,
    outbox: VecDeque<Incoming>,
}

impl InProcess {
    /// Robots of `task`, one per key, each of which asks to join at once.
    pub fn new(task: EnvironmentChoice, keys: &crate::Keys, robots: usize) -> Self {
        let mut residents: Vec<Resident> =
            (0..robots).map(|_| Resident { token: String::new(), joined: None }).collect();
        let mut outbox = VecDeque::new();
        for (&i, key) in &keys.0 {
            residents[i].token = key.clone();
            outbox.push_back(Incoming { robot: Ok(i), bytes: Up::Hello { token: key.clone() }.encode() });
        }
        Self { task, robots: residents, outbox }
    }
}

impl Transport for InProcess {
    fn send(&mut self, robot: usize, bytes: Vec<u8>) {
        let r = &mut self.robots[robot];
        let reply = match Down::decode(&bytes, protocol::MAX_MESSAGE) {
            Ok(Down::Welcome { session, seed, action_dims, .. }) => {
                let mut body = SoloBody::new(self.task.solo(seed));
                let mut observation = Vec::new();
                body.observe(&mut observation);
                let constraint = body.constraint();
                r.joined = Some((session, body, action_dims as usize));
                Some(Up::Ready { session, observation, constraint })
            }
            Ok(Down::Command(c)) => match &mut r.joined {
                Some((session, body, dims)) if *session == c.session => {
                    Some(Up::Report(respond(body, &c, *dims)))
                }
                _ => None,
            },
            Ok(Down::Refused { reason } | Down::Error { reason }) => {
                panic!("invariant: the fleet refused its own robot {robot} ({reason}, key {:?})", r.token)
            }
            Ok(Down::Finished) | Err(_) => None,
        };
        if let Some(up) = reply {
            self.outbox.push_back(Incoming { robot: Ok(robot), bytes: up.encode() });
        }
    }

    fn recv(&mut self, _until: Instant) -> Option<Incoming> {
        self.outbox.pop_front()
    }
}
