//! A `Remote` scene's environment: where robots connect, their keys, the step's deadline, and
//! the task they perform.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use fleet_framework::{ConfigError, EnvironmentChoice, Named, NonNegative, Probability, SceneContext};
use serde::{Deserialize, Serialize};

/// Where the robots run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum Hosting {
    /// In other processes, which join over zenoh at `listen` (`fleet robots` hosts simulated
    /// ones; your own robots use the `fleet-robot` crate or the Python client).
    #[default]
    Network,
    /// Simulated in the fleet's own process through the same messages, without a network: the
    /// run a networked one is compared with.
    InProcess,
}

/// Where the robots' keys come from (`environment.keys`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum KeySource {
    /// Generated for each run: a random key for each of the N robots, written with mode 0600 to
    /// `DIR.keys` beside the run's folder `DIR` (a resumed run keeps its file), its path printed
    /// once; the robots are given that file (`fleet robots SCENE --keys DIR.keys`).
    Generated,
    /// A keys file, relative to the scene's directory; beyond loopback it must be readable by
    /// its owner alone (mode 0600).
    File(PathBuf),
    /// The text of a keys file in an environment variable (read when the scene is checked).
    Env(String),
    /// Keys written in the scene itself, `"0 k3y…\n1 …"`: anyone who can read the scene can
    /// join. Warned about on loopback, refused beyond it.
    Literal(String),
}

impl KeySource {
    /// Where the keys are, in words.
    pub fn describe(&self) -> String {
        match self {
            Self::Generated => "this run's generated keys".into(),
            Self::File(path) => path.display().to_string(),
            Self::Env(name) => format!("the environment variable {name}"),
            Self::Literal(_) => "the scene's literal keys".into(),
        }
    }
}

/// TLS for a fleet beyond loopback (`listen: "tls/HOST:PORT"`): the fleet shows its certificate,
/// and every robot must show one signed by `root_ca` (mutual authentication). PEM files,
/// relative to the scene's directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsConfig {
    /// The certificate authority the fleet trusts: a robot connects only with a certificate it
    /// signed (and checks the fleet's against it).
    pub root_ca: PathBuf,
    /// The fleet's certificate, issued for the host name or address the robots connect to.
    pub certificate: PathBuf,
    /// The certificate's private key; beyond loopback readable by its owner alone.
    pub private_key: PathBuf,
}

/// Whether the endpoint `tcp/HOST:PORT` or `tls/HOST:PORT` is on this machine alone.
pub fn is_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, a)| a);
    let host = address.rsplit_once(':').map_or(address, |(h, _)| h);
    let host = host.trim_start_matches('[').trim_end_matches(']');
    host.eq_ignore_ascii_case("localhost")
        || host.parse::<std::net::IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Whether the file at `path` can be read by others than its owner (always `false` where the
/// system has no such modes).
fn readable_by_others(path: &Path) -> Option<u32> {
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(path).ok()?.permissions().mode() & 0o777;
        (mode & 0o077 != 0).then_some(mode)
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        None
    }
}

/// `environment: Remote((task: Navigation(()), keys: Generated))`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RemoteConfig {
    /// The task the robots perform: its spaces, horizon and offline data are the fleet's, and
    /// `fleet robots` simulates robots of it. For robots of your own that nothing here
    /// simulates, `Spaces((observation_dims: …, action: …, horizon: …))` ([`crate::SpacesConfig`]).
    pub task: EnvironmentChoice,
    /// Where the robots' keys come from ([`KeySource`]). A keys text has one line per robot, its
    /// index and its key (`7 k3y…`); `#` starts a comment. A robot without a line cannot join;
    /// lines of robots beyond N are ignored.
    pub keys: KeySource,
    /// The zenoh endpoint the fleet listens on: `tcp/HOST:PORT` on loopback, `tls/HOST:PORT`
    /// (with `tls`) anywhere.
    #[serde(default = "default_listen")]
    pub listen: String,
    /// The certificates of a `tls/` endpoint ([`TlsConfig`]); required for one, refused for a
    /// `tcp/` one.
    #[serde(default)]
    pub tls: Option<TlsConfig>,
    /// The fleet's name in the zenoh keys (`fleet/<name>/…`): letters, digits, `-`, `_`.
    #[serde(default = "default_name")]
    pub name: String,
    /// Milliseconds a step waits for the robots' reports; a robot that misses it is out of reach
    /// until it answers again.
    #[serde(default = "default_deadline")]
    pub deadline_ms: NonNegative,
    /// Least milliseconds between the starts of two steps (a control rate); 0: as fast as the
    /// robots answer.
    #[serde(default = "default_period")]
    pub period_ms: NonNegative,
    /// Seconds the run waits for all N robots to join before its first step; it starts with the
    /// robots that did, and the others may join later. A run that no robot joined in this time
    /// does not start.
    #[serde(default = "default_join_wait")]
    pub join_wait_s: NonNegative,
    /// The largest share of robot-steps (0 to 1) the robots may be out of reach — not joined, or
    /// silent at a step's deadline — for the run to count: a run beyond it ends with an error
    /// that says so, its outputs kept.
    #[serde(default = "default_max_unreachable")]
    pub max_unreachable: Probability,
    /// Where the robots run.
    #[serde(default)]
    pub hosting: Hosting,
    /// The keys read from `keys` when the scene was checked (`None` for generated keys, made
    /// when the run opens its link; never written into a run's files).
    #[serde(skip)]
    pub tokens: Option<Arc<Keys>>,
}

fn default_listen() -> String {
    "tcp/127.0.0.1:7447".into()
}
fn default_name() -> String {
    "fleet".into()
}
fn default_deadline() -> NonNegative {
    NonNegative::try_from(100.0).expect("a number")
}
fn default_period() -> NonNegative {
    NonNegative::try_from(0.0).expect("a number")
}
fn default_max_unreachable() -> Probability {
    Probability::try_from(0.1).expect("a probability")
}
fn default_join_wait() -> NonNegative {
    NonNegative::try_from(30.0).expect("a number")
}

/// A keys file that cannot be used: the file, and the line and its problem when it was read.
#[derive(Debug, thiserror::Error)]
pub enum KeysError {
    /// The file could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The keys file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A line is not `robot key`, names a robot twice, or its key is too short.
    #[error("{}{line}: {message}", path.as_ref().map(|p| format!("{}:", p.display())).unwrap_or_default())]
    Line {
        /// The keys file (`None` for text parsed on its own).
        path: Option<PathBuf>,
        /// The line, from 1.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
}

/// The robots' keys, by robot index.
#[derive(Clone, Debug, PartialEq, Eq, Default)]
pub struct Keys(pub BTreeMap<usize, String>);

impl Keys {
    /// Reads a keys file: `index key` per line, `#` comments, blank lines ignored. Errors name
    /// the file and the line.
    pub fn read(path: &Path, robots: usize) -> Result<Self, KeysError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| KeysError::Read { path: path.to_owned(), source })?;
        Self::parse(&text, robots).map_err(|e| match e {
            KeysError::Line { line, message, .. } => {
                KeysError::Line { path: Some(path.to_owned()), line, message }
            }
            other => other,
        })
    }

    /// Parses the text of a keys file for a fleet of `robots`; errors name the line.
    pub fn parse(text: &str, robots: usize) -> Result<Self, KeysError> {
        let wrong = |n: usize, message: String| KeysError::Line { path: None, line: n + 1, message };
        let mut keys = BTreeMap::new();
        for (n, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            let mut words = line.split_whitespace();
            let (Some(index), Some(key), None) = (words.next(), words.next(), words.next()) else {
                return Err(wrong(n, format!("expected `robot key`, got {line:?}")));
            };
            let index: usize =
                index.parse().map_err(|_| wrong(n, format!("robot {index:?} is not an index")))?;
            if key.len() < 8 {
                return Err(wrong(
                    n,
                    format!("the key of robot {index} has {} characters; at least 8", key.len()),
                ));
            }
            if keys.contains_key(&index) {
                return Err(wrong(n, format!("robot {index} has a key already")));
            }
            // Keys of robots beyond the fleet's N (a scene run with fewer) are not needed.
            if index < robots {
                keys.insert(index, key.to_owned());
            }
        }
        Ok(Self(keys))
    }
}

impl RemoteConfig {
    /// Checks the config in its scene: the endpoint (a `tcp/` one on loopback only, a `tls/` one
    /// with its certificates), the name and the times, the keys read from where `keys` says
    /// (a file relative to the scene's directory, kept as an absolute path; beyond loopback a
    /// file only its owner can read, and no literal keys) and the task checked.
    pub fn resolve(&self, scene: &SceneContext<'_>) -> Result<Self, ConfigError> {
        let tls_endpoint = self.listen.starts_with("tls/");
        if !(self.listen.starts_with("tcp/") || tls_endpoint) || self.listen.len() <= 4 {
            return Err(ConfigError::new(
                "listen",
                format!(
                    "{:?}: a zenoh endpoint such as \"tcp/127.0.0.1:7447\" (loopback) or \"tls/0.0.0.0:7447\" (with `tls`)",
                    self.listen
                ),
            ));
        }
        let loopback = is_loopback(&self.listen);
        if !loopback && !tls_endpoint {
            return Err(ConfigError::new(
                "listen",
                format!(
                    "{} is beyond loopback: there robots join over TLS with certificates, so that no one joins who was not let in; listen at \"tls/{}\" with `tls: Some((root_ca: …, certificate: …, private_key: …))`",
                    self.listen,
                    &self.listen[4..]
                ),
            ));
        }
        let tls = match (&self.tls, tls_endpoint) {
            (None, true) => {
                return Err(ConfigError::new(
                    "tls",
                    format!(
                        "{} is a TLS endpoint: give the certificates, `tls: Some((root_ca: \"ca.pem\", certificate: \"fleet.pem\", private_key: \"fleet.key\"))`",
                        self.listen
                    ),
                ));
            }
            (Some(_), false) => {
                return Err(ConfigError::new(
                    "tls",
                    format!("certificates are for a `tls/` endpoint; `listen` is {}", self.listen),
                ));
            }
            (None, false) => None,
            (Some(t), true) => {
                let file = |field: &str, path: &Path| -> Result<PathBuf, ConfigError> {
                    let full = scene.scene_dir.join(path);
                    std::fs::File::open(&full).map_err(|e| {
                        ConfigError::new(
                            format!("tls.{field}"),
                            format!("cannot read {}: {e}", full.display()),
                        )
                    })?;
                    Ok(std::path::absolute(&full).unwrap_or(full))
                };
                let private_key = file("private_key", &t.private_key)?;
                if let (false, Some(mode)) = (loopback, readable_by_others(&private_key)) {
                    return Err(ConfigError::new(
                        "tls.private_key",
                        format!(
                            "{} can be read by others (mode {mode:o}): beyond loopback a private key must be its owner's alone (chmod 600)",
                            private_key.display()
                        ),
                    ));
                }
                Some(TlsConfig {
                    root_ca: file("root_ca", &t.root_ca)?,
                    certificate: file("certificate", &t.certificate)?,
                    private_key,
                })
            }
        };
        if !fleet_robot::protocol::valid_fleet_name(&self.name) {
            return Err(ConfigError::new(
                "name",
                format!("{:?}: letters, digits, '-' and '_' (1 to 64)", self.name),
            ));
        }
        if self.deadline_ms.get() <= 0.0 {
            return Err(ConfigError::new("deadline_ms", "must be more than 0"));
        }
        let robots = scene.fleet.robots;
        let keys_error = |e: KeysError| ConfigError::new("keys", e.to_string());
        let (keys, tokens) = match &self.keys {
            KeySource::Generated => (KeySource::Generated, None),
            KeySource::File(path) => {
                let full = scene.scene_dir.join(path);
                let keys = Keys::read(&full, robots).map_err(keys_error)?;
                if let (false, Some(mode)) = (loopback, readable_by_others(&full)) {
                    return Err(ConfigError::new(
                        "keys",
                        format!(
                            "{} can be read by others (mode {mode:o}): beyond loopback the robots' keys must be their owner's alone (chmod 600), or `keys: Generated`",
                            full.display()
                        ),
                    ));
                }
                (KeySource::File(std::path::absolute(&full).unwrap_or(full)), Some(keys))
            }
            KeySource::Env(name) => {
                let text = std::env::var(name).map_err(|_| {
                    ConfigError::new(
                        "keys",
                        format!("the environment variable {name} is not set (or not text)"),
                    )
                })?;
                let keys = Keys::parse(&text, robots).map_err(|e| {
                    ConfigError::new("keys", format!("the environment variable {name}, line {e}"))
                })?;
                (KeySource::Env(name.clone()), Some(keys))
            }
            KeySource::Literal(text) => {
                if !loopback {
                    return Err(ConfigError::new(
                        "keys",
                        format!(
                            "literal keys in the scene are refused beyond loopback ({}): anyone who reads the scene could join; use `keys: Generated`, `File(…)` (mode 0600) or `Env(…)`",
                            self.listen
                        ),
                    ));
                }
                let keys =
                    Keys::parse(text, robots).map_err(|e| ConfigError::new("keys", format!("line {e}")))?;
                (KeySource::Literal(text.clone()), Some(keys))
            }
        };
        // The task is checked as the Remote fleet's (a Spaces task is valid only there).
        let task = self.task.check(scene).map_err(|e| e.within("task"))?;
        if task.name() == "Remote" {
            return Err(ConfigError::new("task", "the robots' task cannot itself be Remote"));
        }
        if task.name() == crate::SpacesOnly::NAME && self.hosting == Hosting::InProcess {
            return Err(ConfigError::new(
                "hosting",
                "InProcess simulates the task's robots in the fleet's process; a Spaces task has no simulation, its robots join over the network",
            ));
        }
        Ok(Self { task, keys, tls, tokens: tokens.map(Arc::new), ..self.clone() })
    }

    /// What a user should hear about before the run: literal keys, which anyone who reads the
    /// scene can use.
    pub fn warnings(&self) -> Vec<ConfigError> {
        match &self.keys {
            KeySource::Literal(_) => vec![ConfigError::new(
                "keys",
                format!(
                    "literal keys in the scene: anyone who can read it can join the fleet at {} (fine on loopback, refused beyond it); `keys: Generated` makes new ones for each run",
                    self.listen
                ),
            )],
            _ => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Keys;

    #[test]
    fn a_keys_file_gives_each_robot_its_key_and_names_the_line_of_a_mistake() {
        let keys = Keys::parse("# the fleet's keys\n0 abcdefgh\n\n2 ijklmnop # robot 2\n9 qrstuvwx\n", 3)
            .expect("keys");
        assert_eq!(keys.0.len(), 2, "robot 9 is beyond N = 3: {keys:?}");
        assert_eq!(keys.0[&0], "abcdefgh");
        assert_eq!(keys.0[&2], "ijklmnop");
        let error = |text: &str| Keys::parse(text, 3).expect_err(text).to_string();
        assert!(error("0 abcdefgh\n1 short\n").starts_with("2: the key of robot 1 has 5 characters"));
        assert!(error("0 abcdefgh\n0 ijklmnop\n").starts_with("2: robot 0 has a key already"));
        assert!(error("zero abcdefgh\n").starts_with("1: robot \"zero\" is not an index"));
        assert!(error("0 abcdefgh extra\n").starts_with("1: expected `robot key`"));
        assert!(error("0\n").starts_with("1: expected `robot key`"));
    }
}
