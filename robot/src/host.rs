//! One process's robots on the network: they join the fleet, answer its commands, and leave when
//! the run is over.

use std::collections::BTreeMap;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use zenoh::Wait;

use crate::body::{Body, respond};
use crate::protocol::{self, Command, Down, Up};

/// Why a host stopped.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// zenoh could not be set up or used.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The fleet's name would not make a key.
    #[error("fleet name {0:?}: use letters, digits, '-' and '_' (1 to 64)")]
    FleetName(String),
    /// The fleet refused every robot of the host (the first's reason).
    #[error("robot {robot} refused by the fleet: {reason}; no robot of this host was let in")]
    Refused {
        /// The robot.
        robot: usize,
        /// The fleet's reason.
        reason: String,
    },
    /// No fleet answered in time.
    #[error("no fleet at {endpoint} welcomed robot {robot} within {seconds} s")]
    NoFleet {
        /// Where the host looked.
        endpoint: String,
        /// A robot still waiting.
        robot: usize,
        /// How long it waited.
        seconds: f64,
    },
}

fn zenoh_error(e: impl std::fmt::Display) -> HostError {
    HostError::Zenoh(e.to_string())
}

/// The certificates a robot host shows a fleet at a `tls/` endpoint (PEM files): its own,
/// signed by the authority the fleet trusts, and that authority, against which it checks the
/// fleet's.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RobotTls {
    /// The authority that signed the fleet's certificate and the robots'.
    pub root_ca: std::path::PathBuf,
    /// The host's certificate.
    pub certificate: std::path::PathBuf,
    /// Its private key.
    pub private_key: std::path::PathBuf,
}

/// A zenoh session of a robot host: a peer that connects to the fleet's endpoint and listens on
/// nothing itself; at a `tls/` endpoint it shows `tls`'s certificate.
pub fn robot_session(endpoint: &str, tls: Option<&RobotTls>) -> Result<zenoh::Session, HostError> {
    let mut config = zenoh::Config::default();
    let set = |config: &mut zenoh::Config, key: &str, value: String| {
        config.insert_json5(key, &value).map_err(|e| HostError::Zenoh(format!("{key}: {e}")))
    };
    set(&mut config, "mode", "\"peer\"".into())?;
    set(&mut config, "connect/endpoints", format!("[\"{endpoint}\"]"))?;
    set(&mut config, "listen/endpoints", "[]".into())?;
    set(&mut config, "scouting/multicast/enabled", "false".into())?;
    set(&mut config, "scouting/gossip/enabled", "false".into())?;
    match (tls, endpoint.starts_with("tls/")) {
        (Some(tls), _) => {
            let text = |p: &std::path::Path| format!("{:?}", p.display().to_string());
            set(&mut config, "transport/link/tls/root_ca_certificate", text(&tls.root_ca))?;
            set(&mut config, "transport/link/tls/connect_certificate", text(&tls.certificate))?;
            set(&mut config, "transport/link/tls/connect_private_key", text(&tls.private_key))?;
            set(&mut config, "transport/link/tls/enable_mtls", "true".into())?;
        }
        (None, true) => {
            return Err(HostError::Zenoh(format!(
                "{endpoint} is a TLS endpoint: the robots need a certificate the fleet's authority signed (--root-ca, --certificate, --private-key)"
            )));
        }
        (None, false) => {}
    }
    zenoh::open(config).wait().map_err(zenoh_error)
}

enum State {
    Joining,
    Joined { session: u64, body: Box<dyn Body>, action_dims: usize },
    Finished,
    Refused(String),
}

/// How a host's run ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ended {
    /// The fleet said the run was over to every robot it had let in.
    Finished,
    /// The fleet went away without saying so (it stopped, or it ended while the host could not
    /// hear it): its liveliness token is gone.
    FleetGone,
}

/// What a host's robots did.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct HostReport {
    /// How it ended.
    pub ended: Ended,
    /// The robots that took part until the end.
    pub took_part: Vec<usize>,
    /// The robots the fleet refused, with its reasons.
    pub refused: Vec<(usize, String)>,
}

impl std::fmt::Display for HostReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.ended {
            Ended::Finished => write!(f, "the run is over (the fleet said so)")?,
            Ended::FleetGone => {
                write!(f, "the fleet is gone without saying the run was over (it stopped, or ended unheard)")?
            }
        }
        write!(f, ": {} robots took part", self.took_part.len())?;
        if !self.refused.is_empty() {
            let refused: Vec<String> =
                self.refused.iter().map(|(r, why)| format!("robot {r} ({why})")).collect();
            write!(f, "; refused: {}", refused.join(", "))?;
        }
        Ok(())
    }
}

struct Hosted {
    robot: usize,
    token: String,
    state: State,
}

/// How long robots wait for a fleet, how often they ask to join, and the certificates they show
/// at a `tls/` endpoint.
#[derive(Clone, Debug)]
pub struct HostOptions {
    /// Give up when no fleet welcomed a robot within this long (`None`: wait for ever).
    pub join_timeout: Option<Duration>,
    /// Between two hellos of a robot not welcomed yet.
    pub hello_every: Duration,
    /// The host's certificates, for a fleet at a `tls/` endpoint.
    pub tls: Option<RobotTls>,
}

impl Default for HostOptions {
    fn default() -> Self {
        Self { join_timeout: None, hello_every: Duration::from_millis(200), tls: None }
    }
}

/// Robots of one process, hosted on one zenoh session.
pub struct Host {
    session: zenoh::Session,
    endpoint: String,
    fleet: String,
    robots: Vec<Hosted>,
    options: HostOptions,
}

/// Makes a robot's body once the fleet welcomed it: from its index and the seed the welcome
/// carries (a simulation's own streams; a physical robot ignores it).
pub type MakeBody<'a> = dyn FnMut(usize, u64) -> Box<dyn Body> + 'a;

impl Host {
    /// A host on a session connected to `endpoint`, for the fleet named `fleet`.
    pub fn connect(endpoint: &str, fleet: &str, options: HostOptions) -> Result<Self, HostError> {
        if !protocol::valid_fleet_name(fleet) {
            return Err(HostError::FleetName(fleet.to_owned()));
        }
        Ok(Self {
            session: robot_session(endpoint, options.tls.as_ref())?,
            endpoint: endpoint.to_owned(),
            fleet: fleet.to_owned(),
            robots: Vec::new(),
            options,
        })
    }

    /// Adds robot `robot` of the fleet, which joins with `token`.
    pub fn robot(&mut self, robot: usize, token: impl Into<String>) -> &mut Self {
        self.robots.push(Hosted { robot, token: token.into(), state: State::Joining });
        self
    }

    /// Joins every robot, then answers the fleet's commands until the fleet says the run is
    /// over for all of them, or is gone (its liveliness token). A robot the fleet refuses is
    /// said on stderr and left out, the others go on; when it refuses every robot, the host
    /// stops with [`HostError::Refused`].
    pub fn run(&mut self, make: &mut MakeBody<'_>) -> Result<HostReport, HostError> {
        let (tx, rx) = mpsc::channel::<(usize, Vec<u8>)>();
        // The fleet's liveliness: Some(true) while it is there, Some(false) once it went.
        let alive = std::sync::Arc::new(std::sync::Mutex::new(None::<bool>));
        let seen = alive.clone();
        let _liveliness = self
            .session
            .liveliness()
            .declare_subscriber(protocol::alive_key(&self.fleet))
            .history(true)
            .callback(move |sample| {
                let there = sample.kind() == zenoh::sample::SampleKind::Put;
                *seen.lock().unwrap_or_else(|e| e.into_inner()) = Some(there);
            })
            .wait()
            .map_err(zenoh_error)?;
        let mut subscribers = Vec::new();
        let index: BTreeMap<usize, usize> =
            self.robots.iter().enumerate().map(|(k, h)| (h.robot, k)).collect();
        for h in &self.robots {
            let tx = tx.clone();
            let robot = h.robot;
            let sub = self
                .session
                .declare_subscriber(protocol::down_key(&self.fleet, robot))
                .callback(move |sample| {
                    let _ = tx.send((robot, sample.payload().to_bytes().into_owned()));
                })
                .wait()
                .map_err(zenoh_error)?;
            subscribers.push(sub);
        }
        let publishers = self
            .robots
            .iter()
            .map(|h| {
                self.session
                    .declare_publisher(protocol::up_key(&self.fleet, h.robot))
                    .wait()
                    .map_err(zenoh_error)
            })
            .collect::<Result<Vec<_>, _>>()?;
        let started = Instant::now();
        let mut last_hello = None::<Instant>;
        let report = |robots: &[Hosted], ended: Ended| HostReport {
            ended,
            took_part: robots
                .iter()
                .filter(|h| matches!(h.state, State::Finished))
                .map(|h| h.robot)
                .collect(),
            refused: robots
                .iter()
                .filter_map(|h| match &h.state {
                    State::Refused(why) => Some((h.robot, why.clone())),
                    _ => None,
                })
                .collect(),
        };
        loop {
            if self.robots.iter().all(|h| matches!(h.state, State::Refused(_))) {
                let (robot, reason) = match &self.robots[..] {
                    [first, ..] => match &first.state {
                        State::Refused(why) => (first.robot, why.clone()),
                        _ => unreachable!("every robot is refused"),
                    },
                    [] => (0, "the host has no robot".to_owned()),
                };
                return Err(HostError::Refused { robot, reason });
            }
            if self.robots.iter().all(|h| matches!(h.state, State::Finished | State::Refused(_))) {
                return Ok(report(&self.robots, Ended::Finished));
            }
            let joined =
                self.robots.iter().any(|h| matches!(h.state, State::Joined { .. } | State::Finished));
            if joined && *alive.lock().unwrap_or_else(|e| e.into_inner()) == Some(false) {
                for h in &mut self.robots {
                    if matches!(h.state, State::Joined { .. }) {
                        h.state = State::Finished;
                    }
                }
                return Ok(report(&self.robots, Ended::FleetGone));
            }
            let joining = self.robots.iter().any(|h| matches!(h.state, State::Joining));
            if joining && last_hello.is_none_or(|t| t.elapsed() >= self.options.hello_every) {
                if let Some(limit) = self.options.join_timeout
                    && started.elapsed() > limit
                {
                    let waiting =
                        self.robots.iter().find(|h| matches!(h.state, State::Joining)).map_or(0, |h| h.robot);
                    return Err(HostError::NoFleet {
                        endpoint: self.endpoint.clone(),
                        robot: waiting,
                        seconds: limit.as_secs_f64(),
                    });
                }
                for (h, p) in self.robots.iter().zip(&publishers) {
                    if matches!(h.state, State::Joining) {
                        p.put(Up::Hello { token: h.token.clone() }.encode()).wait().map_err(zenoh_error)?;
                    }
                }
                last_hello = Some(Instant::now());
            }
            // Everything that came in, and of several commands to one robot only the newest: a
            // robot that was stopped catches up with the fleet's present, not its past.
            let batch = drain(&rx, self.options.hello_every)?;
            let mut commands: BTreeMap<usize, Command> = BTreeMap::new();
            for (robot, bytes) in batch {
                let k = index[&robot];
                match Down::decode(&bytes, protocol::MAX_MESSAGE) {
                    Ok(Down::Welcome { .. }) if matches!(self.robots[k].state, State::Refused(_)) => {}
                    Ok(Down::Welcome { session, seed, action_dims, .. }) => {
                        let h = &mut self.robots[k];
                        let mut body = make(robot, seed);
                        let mut observation = Vec::new();
                        body.observe(&mut observation);
                        let constraint = body.constraint();
                        publishers[k]
                            .put(Up::Ready { session, observation, constraint }.encode())
                            .wait()
                            .map_err(zenoh_error)?;
                        h.state = State::Joined { session, body, action_dims: action_dims as usize };
                        commands.remove(&robot);
                    }
                    Ok(Down::Refused { reason }) => {
                        let others =
                            self.robots.iter().filter(|h| !matches!(h.state, State::Refused(_))).count();
                        eprintln!(
                            "robot {robot} refused by the fleet: {reason}; the host goes on with its {} other robots",
                            others.saturating_sub(1)
                        );
                        self.robots[k].state = State::Refused(reason);
                        commands.remove(&robot);
                    }
                    Ok(Down::Command(c)) => {
                        if commands.get(&robot).is_none_or(|old| old.step <= c.step) {
                            commands.insert(robot, c);
                        }
                    }
                    Ok(Down::Error { reason }) => {
                        eprintln!("robot {robot}: the fleet could not read a message: {reason}")
                    }
                    Ok(Down::Finished) => self.robots[k].state = State::Finished,
                    Err(e) => eprintln!("robot {robot}: a message from the fleet could not be read: {e}"),
                }
            }
            for (robot, command) in commands {
                let k = index[&robot];
                if let State::Joined { session, body, action_dims } = &mut self.robots[k].state
                    && *session == command.session
                {
                    let report = respond(body.as_mut(), &command, *action_dims);
                    publishers[k].put(Up::Report(report).encode()).wait().map_err(zenoh_error)?;
                }
            }
        }
    }
}

/// Waits up to `wait` for a first message, then takes whatever else has arrived.
fn drain(rx: &Receiver<(usize, Vec<u8>)>, wait: Duration) -> Result<Vec<(usize, Vec<u8>)>, HostError> {
    let mut out = Vec::new();
    match rx.recv_timeout(wait) {
        Ok(m) => out.push(m),
        Err(RecvTimeoutError::Timeout) => return Ok(out),
        Err(RecvTimeoutError::Disconnected) => return Err(HostError::Zenoh("the session closed".into())),
    }
    out.extend(rx.try_iter());
    Ok(out)
}
