//! The messages between a fleet and its robots: typed, versioned and size-limited.
//!
//! Every message is one zenoh sample. A robot publishes on `fleet/<fleet>/up/<robot>` and
//! listens on `fleet/<fleet>/down/<robot>` ([`up_key`], [`down_key`]), `<robot>` being its index
//! in the fleet (0 to N − 1). A message is, in little-endian order:
//!
//! | bytes | what |
//! |---|---|
//! | 2 | `FL` |
//! | 1 | the protocol's version ([`VERSION`]) |
//! | 1 | the kind (below) |
//! | … | the kind's fields, in the order of the types below: `u8`/`u32`/`u64`/`f64` as such, a flag as one byte 0 or 1, a vector as a `u32` count then that many `f32`, a text as a `u16` length then UTF-8 |
//!
//! Robot → fleet: 1 [`Up::Hello`], 2 [`Up::Ready`], 3 [`Up::Report`], 4 [`Up::Bye`].
//! Fleet → robot: 16 [`Down::Welcome`], 17 [`Down::Refused`], 18 [`Down::Command`],
//! 19 [`Down::Error`], 20 [`Down::Finished`].
//!
//! A message longer than its receiver's limit is refused before it is read ([`MAX_MESSAGE`]
//! unless the receiver says less); one with another version, a wrong start, an unknown kind or a
//! field cut short is a [`DecodeError`], which the fleet answers with [`Down::Error`].

use thiserror::Error;

/// The protocol's version, the third byte of every message.
pub const VERSION: u8 = 1;

/// The most bytes a message may have unless its receiver sets a lower limit.
pub const MAX_MESSAGE: usize = 1 << 20;

const MAGIC: [u8; 2] = *b"FL";

/// The key a robot publishes on.
pub fn up_key(fleet: &str, robot: usize) -> String {
    format!("fleet/{fleet}/up/{robot}")
}

/// The key a robot listens on.
pub fn down_key(fleet: &str, robot: usize) -> String {
    format!("fleet/{fleet}/down/{robot}")
}

/// The fleet's liveliness token while it runs: a host whose fleet is gone (it ended while the
/// host could not hear it say so, or it was killed) sees the token go.
pub fn alive_key(fleet: &str) -> String {
    format!("fleet/{fleet}/alive")
}

/// Whether `name` can name a fleet in the keys: letters, digits, `-` and `_`, 1 to 64 of them.
pub fn valid_fleet_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

/// What a robot's move earned.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MoveOutcome {
    /// The robot reached its goal (its episode ends).
    pub success: bool,
    /// Successes credited in the metrics.
    pub successes: u32,
    /// The step's reward.
    pub reward: f64,
}

/// A robot's state after a reset: the first observation of its new episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Start {
    /// Its observation.
    pub observation: Vec<f32>,
    /// c(s) there.
    pub constraint: bool,
}

/// What a robot did with a [`Command`].
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// The session of the robot's welcome.
    pub session: u64,
    /// The command's step.
    pub step: u64,
    /// It moved: what the move earned (`None` when the command held it still).
    pub moved: Option<MoveOutcome>,
    /// The action its own supervisor executed, for a [`Act::Supervise`] command.
    pub executed: Option<Vec<f32>>,
    /// Its observation after the move (s′).
    pub next: Vec<f32>,
    /// c(s′).
    pub next_constraint: bool,
    /// It was reset after the move: its new episode's start.
    pub reset: Option<Start>,
}

/// Robot → fleet.
#[derive(Clone, Debug, PartialEq)]
pub enum Up {
    /// A robot asks to join with its key; repeated until it is welcomed or refused.
    Hello {
        /// The robot's key, as the fleet's keys file has it.
        token: String,
    },
    /// The welcomed robot's first observation.
    Ready {
        /// The session of the welcome.
        session: u64,
        /// Its observation.
        observation: Vec<f32>,
        /// c(s).
        constraint: bool,
    },
    /// What the robot did with a command.
    Report(Report),
    /// The robot leaves the fleet.
    Bye {
        /// The session of the welcome.
        session: u64,
    },
}

/// What a command asks of the robot.
#[derive(Clone, Debug, PartialEq)]
pub enum Act {
    /// Do not move (waiting for a human in a constraint state, or being reset).
    Hold,
    /// Execute this action: the shared policy's, or a person's teleoperation.
    Move(Vec<f32>),
    /// Teleoperation by the supervisor on the robot's side, who knows its state: execute its
    /// action and report it.
    Supervise,
}

/// One step's command to one robot.
#[derive(Clone, Debug, PartialEq)]
pub struct Command {
    /// The session of the robot's welcome.
    pub session: u64,
    /// The fleet's step.
    pub step: u64,
    /// What to do.
    pub act: Act,
    /// This move is the last of the episode's horizon: reset after it unless it violated a
    /// constraint.
    pub horizon: bool,
    /// A human's hard reset finishes with this step: reset after it.
    pub hard_reset: bool,
}

/// Fleet → robot.
#[derive(Clone, Debug, PartialEq)]
pub enum Down {
    /// The robot is in: what it needs to take part.
    Welcome {
        /// Names the robot's messages from now on.
        session: u64,
        /// For robots that are simulated: the seed of the robot's own random streams.
        seed: u64,
        /// Values per observation.
        observation_dims: u32,
        /// Values per action.
        action_dims: u32,
    },
    /// The robot is not let in.
    Refused {
        /// Why.
        reason: String,
    },
    /// This step's command.
    Command(Command),
    /// A message of the robot could not be read.
    Error {
        /// What was wrong with it.
        reason: String,
    },
    /// The run is over.
    Finished,
}

/// A message that could not be read.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DecodeError {
    /// Longer than the receiver takes.
    #[error("a message of {len} bytes is longer than the {limit} bytes allowed")]
    TooLarge {
        /// Its length.
        len: usize,
        /// The limit.
        limit: usize,
    },
    /// It does not start with `FL`.
    #[error("not a fleet message (it does not start with \"FL\")")]
    NotFleet,
    /// Another version of the protocol.
    #[error("protocol version {got}; this side speaks version {VERSION}")]
    Version {
        /// The version it has.
        got: u8,
    },
    /// A kind this side does not know, or one sent the wrong way.
    #[error("unknown message kind {0}")]
    Kind(u8),
    /// It ends inside a field.
    #[error("the message ends inside its {0}")]
    Truncated(&'static str),
    /// A text that is not UTF-8.
    #[error("its {0} is not UTF-8")]
    Text(&'static str),
    /// A flag other than 0 or 1.
    #[error("its {0} is neither 0 nor 1")]
    Flag(&'static str),
    /// A value that is not finite where one must be.
    #[error("its {0} holds a value that is not finite")]
    NotFinite(&'static str),
    /// Bytes after the last field.
    #[error("{0} bytes follow its last field")]
    Trailing(usize),
}

struct Writer(Vec<u8>);

impl Writer {
    fn new(kind: u8) -> Self {
        let mut out = Vec::with_capacity(64);
        out.extend_from_slice(&MAGIC);
        out.push(VERSION);
        out.push(kind);
        Self(out)
    }
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn flag(&mut self, v: bool) {
        self.0.push(u8::from(v));
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn values(&mut self, v: &[f32]) {
        self.u32(u32::try_from(v.len()).expect("invariant: fewer than 2^32 values"));
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn text(&mut self, s: &str) {
        let bytes = &s.as_bytes()[..s.len().min(u16::MAX as usize)];
        self.0.extend_from_slice(&(bytes.len() as u16).to_le_bytes());
        self.0.extend_from_slice(bytes);
    }
}

struct Reader<'a>(&'a [u8]);

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize, what: &'static str) -> Result<&'a [u8], DecodeError> {
        if self.0.len() < n {
            return Err(DecodeError::Truncated(what));
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }
    fn u8(&mut self, what: &'static str) -> Result<u8, DecodeError> {
        Ok(self.take(1, what)?[0])
    }
    fn flag(&mut self, what: &'static str) -> Result<bool, DecodeError> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            _ => Err(DecodeError::Flag(what)),
        }
    }
    fn u32(&mut self, what: &'static str) -> Result<u32, DecodeError> {
        Ok(u32::from_le_bytes(self.take(4, what)?.try_into().expect("4 bytes")))
    }
    fn u64(&mut self, what: &'static str) -> Result<u64, DecodeError> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes")))
    }
    fn f64(&mut self, what: &'static str) -> Result<f64, DecodeError> {
        let v = f64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes"));
        if v.is_finite() { Ok(v) } else { Err(DecodeError::NotFinite(what)) }
    }
    fn values(&mut self, what: &'static str) -> Result<Vec<f32>, DecodeError> {
        let n = self.u32(what)? as usize;
        let bytes = self.take(n.checked_mul(4).ok_or(DecodeError::Truncated(what))?, what)?;
        let v: Vec<f32> =
            bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        if v.iter().all(|x| x.is_finite()) { Ok(v) } else { Err(DecodeError::NotFinite(what)) }
    }
    fn text(&mut self, what: &'static str) -> Result<String, DecodeError> {
        let n = u16::from_le_bytes(self.take(2, what)?.try_into().expect("2 bytes")) as usize;
        String::from_utf8(self.take(n, what)?.to_vec()).map_err(|_| DecodeError::Text(what))
    }
    fn end(self) -> Result<(), DecodeError> {
        if self.0.is_empty() { Ok(()) } else { Err(DecodeError::Trailing(self.0.len())) }
    }
}

/// Checks the length, the start and the version, and returns the kind and the fields' bytes.
fn open(bytes: &[u8], limit: usize) -> Result<(u8, Reader<'_>), DecodeError> {
    if bytes.len() > limit {
        return Err(DecodeError::TooLarge { len: bytes.len(), limit });
    }
    if bytes.len() < 2 || bytes[..2] != MAGIC {
        return Err(DecodeError::NotFleet);
    }
    let mut r = Reader(&bytes[2..]);
    let version = r.u8("version")?;
    if version != VERSION {
        return Err(DecodeError::Version { got: version });
    }
    let kind = r.u8("kind")?;
    Ok((kind, r))
}

impl Up {
    /// The message's bytes.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            Up::Hello { token } => {
                let mut w = Writer::new(1);
                w.text(token);
                w.0
            }
            Up::Ready { session, observation, constraint } => {
                let mut w = Writer::new(2);
                w.u64(*session);
                w.values(observation);
                w.flag(*constraint);
                w.0
            }
            Up::Report(r) => {
                let mut w = Writer::new(3);
                w.u64(r.session);
                w.u64(r.step);
                w.flag(r.moved.is_some());
                let m = r.moved.unwrap_or_default();
                w.flag(m.success);
                w.u32(m.successes);
                w.f64(m.reward);
                w.flag(r.executed.is_some());
                w.values(r.executed.as_deref().unwrap_or(&[]));
                w.values(&r.next);
                w.flag(r.next_constraint);
                w.flag(r.reset.is_some());
                if let Some(start) = &r.reset {
                    w.values(&start.observation);
                    w.flag(start.constraint);
                }
                w.0
            }
            Up::Bye { session } => {
                let mut w = Writer::new(4);
                w.u64(*session);
                w.0
            }
        }
    }

    /// Reads a message of at most `limit` bytes.
    pub fn decode(bytes: &[u8], limit: usize) -> Result<Self, DecodeError> {
        let (kind, mut r) = open(bytes, limit)?;
        let up = match kind {
            1 => Up::Hello { token: r.text("token")? },
            2 => Up::Ready {
                session: r.u64("session")?,
                observation: r.values("observation")?,
                constraint: r.flag("constraint")?,
            },
            3 => {
                let session = r.u64("session")?;
                let step = r.u64("step")?;
                let has_move = r.flag("moved")?;
                let m = MoveOutcome {
                    success: r.flag("success")?,
                    successes: r.u32("successes")?,
                    reward: r.f64("reward")?,
                };
                let has_executed = r.flag("executed flag")?;
                let executed = r.values("executed action")?;
                let next = r.values("next observation")?;
                let next_constraint = r.flag("next constraint")?;
                let reset = if r.flag("reset")? {
                    Some(Start {
                        observation: r.values("start observation")?,
                        constraint: r.flag("start constraint")?,
                    })
                } else {
                    None
                };
                Up::Report(Report {
                    session,
                    step,
                    moved: has_move.then_some(m),
                    executed: has_executed.then_some(executed),
                    next,
                    next_constraint,
                    reset,
                })
            }
            4 => Up::Bye { session: r.u64("session")? },
            other => return Err(DecodeError::Kind(other)),
        };
        r.end()?;
        Ok(up)
    }
}

impl Down {
    /// The message's bytes.
    pub fn encode(&self) -> Vec<u8> {
        match self {
            Down::Welcome { session, seed, observation_dims, action_dims } => {
                let mut w = Writer::new(16);
                w.u64(*session);
                w.u64(*seed);
                w.u32(*observation_dims);
                w.u32(*action_dims);
                w.0
            }
            Down::Refused { reason } => {
                let mut w = Writer::new(17);
                w.text(reason);
                w.0
            }
            Down::Command(c) => {
                let mut w = Writer::new(18);
                w.u64(c.session);
                w.u64(c.step);
                let (act, action): (u8, &[f32]) = match &c.act {
                    Act::Hold => (0, &[]),
                    Act::Move(a) => (1, a),
                    Act::Supervise => (2, &[]),
                };
                w.u8(act);
                w.values(action);
                w.flag(c.horizon);
                w.flag(c.hard_reset);
                w.0
            }
            Down::Error { reason } => {
                let mut w = Writer::new(19);
                w.text(reason);
                w.0
            }
            Down::Finished => Writer::new(20).0,
        }
    }

    /// Reads a message of at most `limit` bytes.
    pub fn decode(bytes: &[u8], limit: usize) -> Result<Self, DecodeError> {
        let (kind, mut r) = open(bytes, limit)?;
        let down = match kind {
            16 => Down::Welcome {
                session: r.u64("session")?,
                seed: r.u64("seed")?,
                observation_dims: r.u32("observation dims")?,
                action_dims: r.u32("action dims")?,
            },
            17 => Down::Refused { reason: r.text("reason")? },
            18 => {
                let session = r.u64("session")?;
                let step = r.u64("step")?;
                let act = r.u8("act")?;
                let action = r.values("action")?;
                let act = match act {
                    0 => Act::Hold,
                    1 => Act::Move(action),
                    2 => Act::Supervise,
                    _ => return Err(DecodeError::Flag("act")),
                };
                Down::Command(Command {
                    session,
                    step,
                    act,
                    horizon: r.flag("horizon")?,
                    hard_reset: r.flag("hard reset")?,
                })
            }
            19 => Down::Error { reason: r.text("reason")? },
            20 => Down::Finished,
            other => return Err(DecodeError::Kind(other)),
        };
        r.end()?;
        Ok(down)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ups() -> Vec<Up> {
        vec![
            Up::Hello { token: "k-7".into() },
            Up::Ready { session: 9, observation: vec![0.5, -1.0], constraint: true },
            Up::Report(Report {
                session: 9,
                step: 41,
                moved: Some(MoveOutcome { success: true, successes: 5, reward: 1.5 }),
                executed: Some(vec![0.25]),
                next: vec![1.0, 2.0],
                next_constraint: false,
                reset: Some(Start { observation: vec![3.0, 4.0], constraint: true }),
            }),
            Up::Report(Report {
                session: 9,
                step: 42,
                moved: None,
                executed: None,
                next: vec![1.0, 2.0],
                next_constraint: true,
                reset: None,
            }),
            Up::Bye { session: 9 },
        ]
    }

    fn downs() -> Vec<Down> {
        vec![
            Down::Welcome { session: 3, seed: u64::MAX, observation_dims: 4, action_dims: 1 },
            Down::Refused { reason: "wrong key".into() },
            Down::Command(Command {
                session: 3,
                step: 7,
                act: Act::Move(vec![0.1, 0.2]),
                horizon: true,
                hard_reset: false,
            }),
            Down::Command(Command {
                session: 3,
                step: 8,
                act: Act::Supervise,
                horizon: false,
                hard_reset: true,
            }),
            Down::Command(Command { session: 3, step: 9, act: Act::Hold, horizon: false, hard_reset: false }),
            Down::Error { reason: "bad".into() },
            Down::Finished,
        ]
    }

    #[test]
    fn every_message_reads_back_as_written() {
        for m in ups() {
            assert_eq!(Up::decode(&m.encode(), MAX_MESSAGE), Ok(m));
        }
        for m in downs() {
            assert_eq!(Down::decode(&m.encode(), MAX_MESSAGE), Ok(m));
        }
    }

    #[test]
    fn every_cut_short_or_extended_message_is_an_error_and_never_a_panic() {
        for bytes in ups().iter().map(Up::encode).chain(downs().iter().map(Down::encode)) {
            for cut in 0..bytes.len() {
                assert!(
                    Up::decode(&bytes[..cut], MAX_MESSAGE).is_err()
                        && Down::decode(&bytes[..cut], MAX_MESSAGE).is_err()
                );
            }
            let mut longer = bytes.clone();
            longer.push(0);
            let (up, down) = (Up::decode(&longer, MAX_MESSAGE), Down::decode(&longer, MAX_MESSAGE));
            assert!(up.is_err() && down.is_err(), "{up:?} {down:?}");
            assert!(
                up == Err(DecodeError::Trailing(1)) || down == Err(DecodeError::Trailing(1)),
                "{up:?} {down:?}"
            );
        }
    }

    #[test]
    fn other_versions_foreign_bytes_and_oversize_messages_are_named() {
        let mut old = Up::Hello { token: "k".into() }.encode();
        old[2] = 0;
        assert_eq!(Up::decode(&old, MAX_MESSAGE), Err(DecodeError::Version { got: 0 }));
        assert_eq!(Up::decode(b"GET / HTTP/1.1", MAX_MESSAGE), Err(DecodeError::NotFleet));
        let big = Up::Ready { session: 1, observation: vec![0.0; 100], constraint: false }.encode();
        assert_eq!(Up::decode(&big, 64), Err(DecodeError::TooLarge { len: big.len(), limit: 64 }));
        // A fleet's message read as a robot's is a kind the robot side does not send.
        assert_eq!(Up::decode(&Down::Finished.encode(), MAX_MESSAGE), Err(DecodeError::Kind(20)));
        let mut nan = Up::Ready { session: 1, observation: vec![1.0], constraint: false }.encode();
        nan[4 + 8 + 4..4 + 8 + 8].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(Up::decode(&nan, MAX_MESSAGE), Err(DecodeError::NotFinite("observation")));
        // A count that claims more values than there are bytes.
        let mut huge = Up::Ready { session: 1, observation: vec![], constraint: false }.encode();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(Up::decode(&huge, MAX_MESSAGE), Err(DecodeError::Truncated("observation")));
    }

    #[test]
    fn fleet_names_that_would_break_the_keys_are_refused() {
        assert!(valid_fleet_name("nav-1_a"));
        for bad in ["", "a/b", "a*", "x y", &"a".repeat(65)] {
            assert!(!valid_fleet_name(bad), "{bad}");
        }
    }
}
