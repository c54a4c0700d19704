//! Robots that run elsewhere as the fleet's environment.
//!
//! `environment: Remote((task: …, keys: "robots.keys"))` makes each of the N robots a peer that
//! joins over zenoh with its key (robot side: the `fleet-robot` crate, the Python client, or
//! `fleet robots`, which hosts simulated robots of `task`). Every step the fleet sends each
//! joined robot what the step order decided for it — move by the policy's action, by a person's,
//! by its own supervisor, or hold still; reset after the move when its episode or hard reset is
//! over — and waits for their reports until the step's deadline. A robot that misses it did not
//! take part in the step ([`RemoteRobots::took_part`]) and is out of reach
//! ([`Reachability`]) until it is heard from again: no
//! human is kept on it, and it keeps its own last command. The policy runs in the fleet's process,
//! one batched inference for all robots.
//!
//! With every robot answering in time the run's outputs do not depend on where the robots run:
//! hosted by `fleet robots` in other processes or in the fleet's own (`hosting: InProcess`),
//! byte for byte. Each robot simulates on streams of its own seed (sent with its welcome), not on
//! the shared stream of the task run locally, so a `Remote` run is not the task's run.
//!
//! A robot that joins again (its process restarted) or joins a resumed run begins a new
//! episode, on a new seed, and the fleet's episode clock of it starts over
//! ([`RemoteEnvironment::take_fresh`]). A saved state holds what the fleet knows of its
//! robots, not the robots' own state: a resumed `Remote` run continues the fleet, not the
//! uninterrupted run.

mod config;
pub mod link;
mod spaces;

use std::sync::Mutex;
use std::time::{Duration, Instant};

use bevy_app::{App, Update};
use bevy_ecs::prelude::*;
use fleet_framework::RobotStates;
use fleet_framework::humans::Reachability;
use fleet_framework::rng::FleetRng;
use fleet_framework::snapshot::StateError;
use fleet_framework::{
    Batch, ConfigError, Env, Environment, FleetSystems, Moved, NamedEnvironment, ObserveSystems,
    RemoteRobots, SceneContext, Spaces, StepPlan, Supervisor, Transition,
};
use fleet_framework::{Environments, Named};
use fleet_robot::{Act, Command, Down, Report, Up};
use rand::RngCore;
use serde::{Deserialize, Serialize};

pub use config::{Hosting, KeySource, Keys, KeysError, RemoteConfig, TlsConfig, is_loopback};
pub use link::LinkError;
use link::{InProcess, Incoming, Transport, ZenohLink};
pub use spaces::{ActionConfig, SpacesConfig, SpacesOnly};

/// What the fleet knows of one robot.
#[derive(Clone, Debug, Default)]
struct Robot {
    /// The session of its last welcome.
    welcomed: Option<u64>,
    /// It sent its first observation after the welcome.
    ready: bool,
    /// Out of reach this step (not ready, or silent at the last deadline).
    reachable: bool,
    /// Heard from during the last step (in time or late).
    heard: bool,
    /// Its report of this step arrived in time.
    answered: bool,
    constraint: bool,
    report: Option<Report>,
    /// It began an episode the fleet did not see begin (it joined, or its late report says it
    /// was reset): the fleet's episode clock of it starts over.
    fresh: bool,
}

/// Counts of what happened on the links, for the summary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LinkCounts {
    /// Robot-steps out of reach (joined or not).
    pub unreachable_time: u64,
    /// Reports that came after their step's deadline.
    pub late_reports: u64,
    /// Hellos refused (unknown robot, wrong key) and messages from keys that name no robot.
    pub refused: u64,
    /// Messages that could not be read (garbage, too long, another version).
    pub unreadable: u64,
    /// Robots that joined (a robot that joins again counts again).
    pub joins: u64,
}

/// N robots that run elsewhere, as one [`Environment`].
pub struct RemoteEnvironment {
    config: RemoteConfig,
    spaces: Spaces,
    horizon: u32,
    seeds: Vec<u64>,
    /// Per robot: how many times it joined (sent its first observation after a welcome).
    joins: Vec<u32>,
    robots: Vec<Robot>,
    observations: Batch,
    plan: Vec<(bool, bool, bool, bool)>,
    step: u64,
    sessions: u64,
    limit: usize,
    link: Option<Mutex<Box<dyn Transport>>>,
    /// The robots were waited for ([`RemoteEnvironment::join`]).
    joined: bool,
    last_start: Option<Instant>,
    counts: LinkCounts,
    notices: Notices,
    /// No robot joined in the join wait: the run does not start.
    none_joined: bool,
    /// Where this run's generated keys were written (`keys: Generated`).
    generated: Option<std::path::PathBuf>,
}

/// What happened to the robots since the last line on stderr, said in one line per kind at most
/// once a second: who went out of reach, came back, joined (again) or was refused.
#[derive(Debug, Default)]
struct Notices {
    lost: std::collections::BTreeSet<usize>,
    back: std::collections::BTreeSet<usize>,
    joined: std::collections::BTreeSet<usize>,
    rejoined: std::collections::BTreeSet<usize>,
    refused: std::collections::BTreeMap<String, std::collections::BTreeSet<usize>>,
    last: Option<Instant>,
}

impl Notices {
    fn pending(&self) -> bool {
        !(self.lost.is_empty()
            && self.back.is_empty()
            && self.joined.is_empty()
            && self.rejoined.is_empty()
            && self.refused.is_empty())
    }

    /// The lines for what is pending (and nothing pending after), `reachable` of `n` robots now
    /// reachable, at fleet step `t`.
    fn take_lines(&mut self, t: u64, reachable: usize, n: usize) -> Vec<String> {
        let mut lines = Vec::new();
        let now = format!("{reachable} of {n} reachable");
        for (set, what) in [
            (&mut self.lost, "out of reach (no report by the step's deadline)"),
            (&mut self.back, "reachable again"),
            (&mut self.joined, "joined"),
            (&mut self.rejoined, "joined again (a new episode)"),
        ] {
            if !set.is_empty() {
                lines.push(format!("t = {t}: {} {what}; {now}", robot_list(set)));
                set.clear();
            }
        }
        for (reason, set) in std::mem::take(&mut self.refused) {
            lines.push(format!("t = {t}: {} refused: {reason}", robot_list(&set)));
        }
        self.last = Some(Instant::now());
        lines
    }
}

/// `robot 7`, `robots 3, 7–9 (4)`: robot indices as ranges.
fn robot_list(set: &std::collections::BTreeSet<usize>) -> String {
    let mut ranges: Vec<(usize, usize)> = Vec::new();
    for &i in set {
        match ranges.last_mut() {
            Some((_, hi)) if *hi + 1 == i => *hi = i,
            _ => ranges.push((i, i)),
        }
    }
    let text: Vec<String> =
        ranges.iter().map(|&(a, b)| if a == b { a.to_string() } else { format!("{a}–{b}") }).collect();
    match set.len() {
        1 => format!("robot {}", text[0]),
        k => format!("robots {} ({k})", text.join(", ")),
    }
}

impl RemoteEnvironment {
    /// The fleet's side of `robots` robots of `config` (checked), their seeds drawn from `rng`.
    /// Nothing is opened until [`RemoteEnvironment::open`].
    pub fn new(config: &RemoteConfig, robots: usize, rng: &mut FleetRng) -> Self {
        let mut scratch = fleet_framework::rng::stream(0, "remote-spaces");
        let (spaces, horizon) =
            config.task.with_built(1, &mut scratch, |env, _| (env.spaces(), env.horizon()));
        let seeds = (0..robots).map(|_| rng.next_u64()).collect();
        let limit = 1024 + 4 * (3 * spaces.observation_dims + 2 * spaces.action.dims());
        Self {
            observations: Batch::zeros(robots, spaces.observation_dims),
            spaces,
            horizon,
            seeds,
            joins: vec![0; robots],
            robots: vec![Robot::default(); robots],
            plan: vec![(false, false, false, false); robots],
            step: 0,
            sessions: 0,
            limit,
            link: None,
            generated: None,
            joined: false,
            last_start: None,
            counts: LinkCounts::default(),
            notices: Notices::default(),
            none_joined: false,
            config: config.clone(),
        }
    }

    /// What happened on the links so far.
    pub fn counts(&self) -> LinkCounts {
        self.counts
    }

    /// The endpoint robots connect to.
    pub fn endpoint(&self) -> &str {
        &self.config.listen
    }

    /// Per robot: reachable this step.
    pub fn reachable(&self) -> impl Iterator<Item = bool> + '_ {
        self.robots.iter().map(|r| r.reachable)
    }

    /// The robots that began an episode the fleet did not see begin since the last call: they
    /// joined (for the first time, again after a restart, or again after the run was resumed),
    /// or a late report of theirs says they were reset. Their episode clocks start over.
    pub fn take_fresh(&mut self) -> impl Iterator<Item = usize> + '_ {
        self.robots.iter_mut().enumerate().filter_map(|(i, r)| std::mem::take(&mut r.fresh).then_some(i))
    }

    /// The seed robot `i` simulates on in the join that follows `joins` earlier ones: its own
    /// seed the first time, a stream of it after, so that a robot that joins again does not
    /// replay its first episodes. (A robot may be welcomed more than once before it joins; each
    /// welcome carries the same seed.)
    fn session_seed(&self, i: usize, joins: u32) -> u64 {
        match joins {
            0 => self.seeds[i],
            k => fleet_framework::rng::stream(self.seeds[i], &format!("remote-join-{k}")).next_u64(),
        }
    }

    /// Says on stderr what happened to the robots since it last did (at most once a second, or
    /// at once with `now`).
    fn tell(&mut self, now: bool) {
        if self.config.hosting != Hosting::Network || !self.notices.pending() {
            return;
        }
        if !now && self.notices.last.is_some_and(|t| t.elapsed() < Duration::from_secs(1)) {
            return;
        }
        let reachable = self.robots.iter().filter(|r| r.reachable).count();
        for line in self.notices.take_lines(self.step, reachable, self.robots.len()) {
            eprintln!("{line}");
        }
    }

    /// The share of robot-steps so far that the robots were out of reach, when it is more than
    /// the scene allows: the reason the run does not count.
    pub fn unmet(&self) -> Option<String> {
        let robot_steps = self.step * self.robots.len() as u64;
        let share = self.counts.unreachable_time as f64 / robot_steps.max(1) as f64;
        let max = self.config.max_unreachable.get();
        (robot_steps > 0 && share > max).then(|| {
            format!(
                "the robots were out of reach for {:.1}% of the robot-steps ({} of {robot_steps}), more than environment.max_unreachable allows ({:.1}%)",
                100.0 * share,
                self.counts.unreachable_time,
                100.0 * max
            )
        })
    }

    /// Opens the link (listening at the endpoint, or the robots in-process) and says where
    /// robots connect on standard error. Robots may connect from now on; they are let in by
    /// [`RemoteEnvironment::join`].
    /// Generated keys (`keys: Generated`) are made here and written beside the run's `folder`.
    pub fn open(&mut self, folder: Option<&fleet_framework::RunFolder>) -> Result<(), LinkError> {
        if self.link.is_some() {
            return Ok(());
        }
        let n = self.robots.len();
        let link: Box<dyn Transport> = match self.config.hosting {
            Hosting::Network => {
                // Listening first: a taken port leaves no keys file behind.
                let link =
                    ZenohLink::listen(&self.config.listen, &self.config.name, n, self.config.tls.as_ref())?;
                if self.config.keys == KeySource::Generated && self.config.tokens.is_none() {
                    let (keys, path) = generated_keys(folder, n)?;
                    self.config.tokens = Some(std::sync::Arc::new(keys));
                    self.generated = Some(path);
                }
                eprintln!(
                    "robots connect to {} (fleet \"{}\", {n} robots, {} keys)",
                    self.config.listen,
                    self.config.name,
                    self.config.tokens.as_ref().map_or(0, |k| k.0.len())
                );
                Box::new(link)
            }
            Hosting::InProcess => {
                // Robots in the fleet's own process need no file to learn their keys from.
                if self.config.tokens.is_none() {
                    let keys = (0..n).map(|i| (i, format!("in-process-robot-{i:06}"))).collect();
                    self.config.tokens = Some(std::sync::Arc::new(Keys(keys)));
                }
                let keys = self.config.tokens.clone().unwrap_or_default();
                Box::new(InProcess::new(self.config.task.clone(), &keys, n))
            }
        };
        self.link = Some(Mutex::new(link));
        Ok(())
    }

    /// Where the robots' keys are, in words (the generated file once it is written).
    fn keys_place(&self) -> String {
        match &self.generated {
            Some(path) => path.display().to_string(),
            None => self.config.keys.describe(),
        }
    }

    /// Before the first step (once; later calls return at once): lets in the robots that ask
    /// and waits up to `join_wait_s` for all of them to join. It comes after a saved state is
    /// restored, so that a resumed run welcomes its robots as the state says.
    pub fn join(&mut self) {
        if std::mem::replace(&mut self.joined, true) {
            return;
        }
        let n = self.robots.len();
        let until = Instant::now() + Duration::from_secs_f64(self.config.join_wait_s.get());
        while self.robots.iter().any(|r| !r.ready) {
            let Some(m) = self.receive(until) else { break };
            self.handle(m);
        }
        for r in &mut self.robots {
            r.reachable = r.ready;
            r.heard = false;
        }
        let ready = self.robots.iter().filter(|r| r.ready).count();
        self.notices.joined.clear();
        self.notices.rejoined.clear();
        if self.config.hosting == Hosting::Network {
            match ready {
                0 => self.none_joined = true,
                k if k < n => {
                    eprintln!("{k} of {n} robots joined; the run starts, and the others may join later")
                }
                _ => eprintln!("{n} of {n} robots joined"),
            }
            self.tell(true);
        }
    }

    fn receive(&self, until: Instant) -> Option<Incoming> {
        let link = self.link.as_ref()?;
        link.lock().unwrap_or_else(|e| e.into_inner()).recv(until)
    }

    fn send(&self, robot: usize, message: &Down) {
        if let Some(link) = &self.link {
            link.lock().unwrap_or_else(|e| e.into_inner()).send(robot, message.encode());
        }
    }

    fn refuse(&mut self, robot: usize, reason: String) {
        self.notices.refused.entry(reason.clone()).or_default().insert(robot);
        self.counts.refused += 1;
        self.send(robot, &Down::Refused { reason });
    }

    fn unreadable(&mut self, robot: usize, reason: String) {
        eprintln!("robot {robot}: unreadable message: {reason}");
        self.counts.unreadable += 1;
        self.send(robot, &Down::Error { reason });
    }

    fn handle(&mut self, m: Incoming) {
        let i = match m.robot {
            Ok(i) => i,
            Err(key) => {
                eprintln!(
                    "a message for robot {key:?} refused: the fleet has robots 0 to {}",
                    self.robots.len() - 1
                );
                self.counts.refused += 1;
                return;
            }
        };
        let up = match Up::decode(&m.bytes, self.limit) {
            Ok(up) => up,
            Err(e) => return self.unreadable(i, e.to_string()),
        };
        let dims = self.spaces.observation_dims;
        match up {
            Up::Hello { token } => {
                let keys = self.config.tokens.clone().unwrap_or_default();
                match keys.0.get(&i) {
                    None => self.refuse(i, format!("robot {i} has no key in {}", self.keys_place())),
                    Some(k) if *k != token => self.refuse(i, "wrong key".into()),
                    Some(_) => {
                        self.sessions += 1;
                        let session = session_id(i, self.sessions);
                        let seed = self.session_seed(i, self.joins[i]);
                        let r = &mut self.robots[i];
                        r.welcomed = Some(session);
                        r.ready = false;
                        r.reachable = false;
                        self.send(
                            i,
                            &Down::Welcome {
                                session,
                                seed,
                                observation_dims: dims as u32,
                                action_dims: self.spaces.action.dims() as u32,
                            },
                        );
                    }
                }
            }
            Up::Ready { session, observation, constraint } => {
                if self.robots[i].welcomed != Some(session) {
                    return;
                }
                if observation.len() != dims {
                    return self.unreadable(
                        i,
                        format!("an observation of {} values; the task's have {dims}", observation.len()),
                    );
                }
                if self.robots[i].ready {
                    return; // a repeated first observation
                }
                self.observations.row_mut(i).copy_from_slice(&observation);
                let r = &mut self.robots[i];
                (r.ready, r.constraint, r.heard, r.fresh) = (true, constraint, true, true);
                match self.joins[i] {
                    0 => self.notices.joined.insert(i),
                    _ => self.notices.rejoined.insert(i),
                };
                self.notices.lost.remove(&i);
                self.joins[i] += 1;
                self.counts.joins += 1;
            }
            Up::Report(report) => {
                if self.robots[i].welcomed != Some(report.session) || !self.robots[i].ready {
                    return;
                }
                let sizes = [Some(report.next.len()), report.reset.as_ref().map(|s| s.observation.len())];
                if sizes.iter().flatten().any(|&n| n != dims)
                    || report.executed.as_ref().is_some_and(|a| a.len() != self.spaces.action.dims())
                {
                    return self.unreadable(i, "a report whose sizes are not the task's".into());
                }
                let r = &mut self.robots[i];
                r.heard = true;
                if report.step == self.step && !r.answered {
                    r.answered = true;
                    r.report = Some(report);
                } else if report.step < self.step {
                    // Late: the robot moved as the fleet did not see; its state is what it says now.
                    self.counts.late_reports += 1;
                    let (observation, constraint) = match &report.reset {
                        Some(start) => (&start.observation, start.constraint),
                        None => (&report.next, report.next_constraint),
                    };
                    self.observations.row_mut(i).copy_from_slice(observation);
                    r.constraint = constraint;
                    r.fresh |= report.reset.is_some();
                }
            }
            Up::Bye { session } => {
                if self.robots[i].welcomed == Some(session) {
                    self.notices.lost.insert(i);
                    self.robots[i] = Robot::default();
                }
            }
        }
    }
}

/// A session number no robot can guess from its index alone.
fn session_id(robot: usize, count: u64) -> u64 {
    let nanos =
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
    (nanos.rotate_left(17) ^ (robot as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)).wrapping_add(count)
}

impl Drop for RemoteEnvironment {
    fn drop(&mut self) {
        self.tell(true);
        for i in 0..self.robots.len() {
            if self.robots[i].welcomed.is_some() {
                self.send(i, &Down::Finished);
            }
        }
    }
}

impl Environment for RemoteEnvironment {
    fn spaces(&self) -> Spaces {
        self.spaces.clone()
    }

    fn robots(&self) -> usize {
        self.robots.len()
    }

    fn horizon(&self) -> u32 {
        self.horizon
    }

    fn observe(&self, i: usize, observation: &mut [f32]) {
        observation.copy_from_slice(self.observations.row(i));
    }

    fn constraint(&self, i: usize) -> bool {
        self.robots[i].constraint
    }

    fn step(&mut self, actions: &Batch, _moving: &[bool], _rng: &mut FleetRng, moved: &mut [Moved]) {
        if let Some(period) = Some(self.config.period_ms.get()).filter(|&p| p > 0.0)
            && let Some(last) = self.last_start
        {
            let next = last + Duration::from_secs_f64(period / 1000.0);
            std::thread::sleep(next.saturating_duration_since(Instant::now()));
        }
        self.last_start = Some(Instant::now());
        for r in &mut self.robots {
            (r.answered, r.heard, r.report) = (false, false, None);
        }
        let mut waiting = 0;
        for i in 0..self.robots.len() {
            let Some(session) = self.robots[i].welcomed.filter(|_| self.robots[i].ready) else { continue };
            let (moving, supervised, horizon, hard_reset) = self.plan[i];
            let act = match (moving, supervised) {
                (false, _) => Act::Hold,
                (true, true) => Act::Supervise,
                (true, false) => Act::Move(actions.row(i).to_vec()),
            };
            self.send(i, &Down::Command(Command { session, step: self.step, act, horizon, hard_reset }));
            waiting += usize::from(self.robots[i].reachable);
        }
        // Wait for every reachable robot until the deadline; the others are not waited for, but
        // a report of theirs that comes in time counts.
        let deadline = Instant::now() + Duration::from_secs_f64(self.config.deadline_ms.get() / 1000.0);
        let mut answered = 0;
        while answered < waiting {
            let Some(m) = self.receive(deadline) else { break };
            let i = m.robot.as_ref().ok().copied();
            let before = i.is_some_and(|i| self.robots[i].answered);
            self.handle(m);
            if let Some(i) = i
                && !before
                && self.robots[i].answered
                && self.robots[i].reachable
            {
                answered += 1;
            }
        }
        while let Some(m) = self.receive(Instant::now()) {
            self.handle(m);
        }
        for (i, r) in self.robots.iter_mut().enumerate() {
            if let Some(report) = &r.report {
                self.observations.row_mut(i).copy_from_slice(&report.next);
                r.constraint = report.next_constraint;
                if let Some(m) = report.moved {
                    moved[i] = Moved { success: m.success, successes: m.successes, reward: m.reward };
                }
            }
            self.counts.unreachable_time += u64::from(!r.reachable);
            let was = r.reachable;
            r.reachable = r.ready && (r.answered || r.heard);
            match (was, r.reachable) {
                // Back and lost again before a line said it was back: lost, as last said.
                (true, false) if !self.notices.back.remove(&i) => {
                    self.notices.lost.insert(i);
                }
                // A robot that joins is said to have joined; one lost and back before the line
                // is said to be both, in that order.
                (false, true) if !self.notices.joined.contains(&i) && !self.notices.rejoined.contains(&i) => {
                    self.notices.back.insert(i);
                }
                _ => {}
            }
        }
        self.step += 1;
        self.tell(false);
    }

    fn reset(&mut self, i: usize, _rng: &mut FleetRng) {
        let r = &mut self.robots[i];
        match r.report.as_ref().and_then(|report| report.reset.as_ref()) {
            Some(start) => {
                self.observations.row_mut(i).copy_from_slice(&start.observation);
                r.constraint = start.constraint;
            }
            None => {
                eprintln!("robot {i} was to be reset after step {} and did not say it was", self.step - 1)
            }
        }
    }

    /// What the fleet knows of its robots: the step, their seeds and welcomes, their last
    /// observations and the link's counts. The robots' own state is theirs: a resumed run
    /// starts with no robot joined, and each that joins begins a new episode (a real robot
    /// cannot be put back where it was), so a resumed `Remote` run continues the fleet — its
    /// policy, D, clocks and counts — but is not the uninterrupted run.
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        let constraint = self.robots.iter().map(|r| r.constraint).collect();
        Ok(fleet_framework::snapshot::encode(&SavedLinks {
            step: self.step,
            sessions: self.sessions,
            seeds: self.seeds.clone(),
            joins: self.joins.clone(),
            observations: self.observations.as_slice().to_vec(),
            constraint,
            counts: self.counts,
        }))
    }

    fn restore_state(&mut self, state: &[u8]) -> Result<(), StateError> {
        let saved: SavedLinks = fleet_framework::snapshot::decode(state)?;
        let n = self.robots.len();
        let sizes = [saved.seeds.len(), saved.joins.len(), saved.constraint.len()];
        if sizes.iter().any(|&s| s != n) || saved.observations.len() != self.observations.as_slice().len() {
            return Err(StateError::Mismatch(format!(
                "the links of {} robots with {} observation values for {n} robots with {}",
                saved.seeds.len(),
                saved.observations.len(),
                self.observations.as_slice().len()
            )));
        }
        self.observations.as_mut_slice().copy_from_slice(&saved.observations);
        for (r, c) in self.robots.iter_mut().zip(saved.constraint) {
            *r = Robot { constraint: c, ..Robot::default() };
        }
        (self.step, self.sessions, self.seeds, self.joins, self.counts) =
            (saved.step, saved.sessions, saved.seeds, saved.joins, saved.counts);
        Ok(())
    }

    fn remote(&mut self) -> Option<&mut dyn RemoteRobots> {
        Some(self)
    }
}

impl RemoteRobots for RemoteEnvironment {
    fn prepare(&mut self, plan: &StepPlan<'_>) {
        for (i, p) in self.plan.iter_mut().enumerate() {
            *p = (plan.moving[i], plan.supervised[i], plan.horizon[i], plan.hard_reset[i]);
        }
    }

    fn took_part(&self, i: usize) -> bool {
        self.robots[i].answered
    }

    fn executed_action(&self, i: usize, action: &mut [f32]) {
        if let Some(executed) = self.robots[i].report.as_ref().and_then(|r| r.executed.as_ref()) {
            action.copy_from_slice(executed);
        }
    }
}

/// [`RemoteEnvironment`]'s part of a saved state.
#[derive(Serialize, Deserialize)]
struct SavedLinks {
    step: u64,
    sessions: u64,
    seeds: Vec<u64>,
    joins: Vec<u32>,
    observations: Vec<f32>,
    constraint: Vec<bool>,
    counts: LinkCounts,
}

/// The supervisor of a remote fleet acts on the robots' side ([`Act::Supervise`]); the action
/// the core's supervisor writes is a placeholder the robot's report replaces.
struct RobotSideSupervisor;

impl Supervisor<RemoteEnvironment> for RobotSideSupervisor {
    fn act(&mut self, _env: &RemoteEnvironment, _i: usize, _rng: &mut FleetRng, action: &mut [f32]) {
        action.fill(0.0);
    }
    fn save_state(&self) -> Result<Vec<u8>, StateError> {
        Ok(Vec::new())
    }
    fn restore_state(&mut self, _state: &[u8]) -> Result<(), StateError> {
        Ok(())
    }
}

impl Named<Environments> for RemoteEnvironment {
    const NAME: &'static str = "Remote";
    type Config = RemoteConfig;

    fn check(config: &RemoteConfig, scene: &SceneContext<'_>) -> Result<RemoteConfig, ConfigError> {
        config.resolve(scene)
    }

    fn warnings(config: &RemoteConfig, _scene: &SceneContext<'_>) -> Vec<ConfigError> {
        config.warnings()
    }
}

impl NamedEnvironment for RemoteEnvironment {
    fn from_config(config: &RemoteConfig, robots: usize, rng: &mut FleetRng) -> Self {
        RemoteEnvironment::new(config, robots, rng)
    }

    fn supervisor(_config: &RemoteConfig, _env: &Self) -> Box<dyn Supervisor<Self>> {
        Box::new(RobotSideSupervisor)
    }

    fn expert(config: &RemoteConfig) -> Option<fleet_framework::ExpertFn> {
        config.task.expert()
    }

    fn extend(_config: &RemoteConfig, app: &mut App) {
        app.world_mut().resource_mut::<Reachability>().modelled = true;
        // The fleet listens (and says where) before anything slower, pretraining among it:
        // robots started first are let in at the first step, and a port that is taken is found
        // at once.
        let folder = app.world().get_resource::<fleet_framework::RunFolder>().cloned();
        let opened = app.world_mut().resource_mut::<Env<RemoteEnvironment>>().env.open(folder.as_ref());
        if let Err(e) = opened {
            let field = if e.endpoint.is_empty() && e.message.contains("keys") { "keys" } else { "listen" };
            app.insert_resource(fleet_framework::SetupFailure(ConfigError::new(field, e.to_string())));
        }
        app.add_systems(Update, join_robots.in_set(ObserveSystems::Gather))
            .add_systems(Update, (reach_robots, begin_fresh_episodes).in_set(ObserveSystems::Note))
            .add_systems(Update, judge_reach.in_set(FleetSystems::Record));
    }

    fn demonstrations(
        config: &RemoteConfig,
        _env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        task_offline(config, rng, |offline, rng| offline.demonstrations(transitions, rng))
    }

    fn constraint_data(
        config: &RemoteConfig,
        _env: &Self,
        transitions: usize,
        rng: &mut FleetRng,
    ) -> Vec<Transition> {
        task_offline(config, rng, |offline, rng| offline.constraint_data(transitions, rng))
    }
}

/// The offline data of the robots' task, from an environment of it built on a stream of its own
/// (drawn from `rng`), as the task run locally would give it.
fn task_offline<T>(
    config: &RemoteConfig,
    rng: &mut FleetRng,
    f: impl FnOnce(&dyn fleet_framework::OfflineData, &mut FleetRng) -> T,
) -> T {
    let mut build = fleet_framework::rng::stream(rng.next_u64(), "remote-offline");
    config.task.with_built(fleet_framework::OFFLINE_ROBOTS, &mut build, |_, offline| f(offline, rng))
}

/// Observe, at the first step: waits for the robots to join (their first observations are the
/// step's). When none did, the run does not start.
fn join_robots(mut env: ResMut<Env<RemoteEnvironment>>, mut stop: ResMut<fleet_framework::StopRequest>) {
    env.env.join();
    if std::mem::take(&mut env.env.none_joined) {
        stop.0 = Some(format!(
            "no robot joined within environment.join_wait_s ({} s) at {}: start the robots' hosts (`fleet robots SCENE`) first, or wait longer with --set environment.join_wait_s=…",
            env.env.config.join_wait_s.get(),
            env.env.config.listen
        ));
    }
}

/// Record: whether the robots have been out of reach for more robot-steps than the scene
/// allows, for whoever drives the run to say at its end.
fn judge_reach(env: Res<Env<RemoteEnvironment>>, mut unmet: ResMut<fleet_framework::UnmetRequirement>) {
    unmet.0 = env.env.unmet();
}

/// Observe: who is out of reach this step, for the allocator and the trace.
fn reach_robots(env: Res<Env<RemoteEnvironment>>, mut reachability: ResMut<Reachability>) {
    for (out, r) in reachability.reachable.iter_mut().zip(env.env.reachable()) {
        *out = r;
    }
}

/// Observe: a robot that began an episode the fleet did not see begin starts its episode clock
/// (and any hard reset it was in) over, so the horizon counts its episode as the robot lives it.
fn begin_fresh_episodes(mut env: ResMut<Env<RemoteEnvironment>>, mut robots: ResMut<RobotStates>) {
    for i in env.env.take_fresh() {
        robots.episode_step[i] = 0;
        robots.reset_elapsed[i] = 0;
        robots.reset_due[i] = false;
    }
}

/// The generated keys of a run in `folder`: `DIR.keys` as a resumed run left it, or N new random
/// keys written there with mode 0600 (the path is printed once, on stderr).
fn generated_keys(
    folder: Option<&fleet_framework::RunFolder>,
    robots: usize,
) -> Result<(Keys, std::path::PathBuf), LinkError> {
    let fail = |message: String| LinkError { endpoint: String::new(), message };
    let Some(folder) = folder else {
        return Err(fail(
            "keys: Generated writes the robots' keys beside a run's folder, and this command writes none: give `keys: File(…)` or `Env(…)`".into(),
        ));
    };
    let mut name = folder.dir.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".keys");
    let path = folder.dir.with_file_name(name);
    if folder.resumed && path.is_file() {
        let keys = Keys::read(&path, robots).map_err(|e| fail(format!("keys: {e}")))?;
        eprintln!("robots' keys: {} (this run's, kept from before it was interrupted)", path.display());
        return Ok((keys, path));
    }
    let mut text =
        String::from("# The robots' keys of one run of a fleet, generated when it started: `robot key`.\n");
    let mut keys = std::collections::BTreeMap::new();
    for robot in 0..robots {
        let mut bytes = [0u8; 16];
        getrandom::fill(&mut bytes)
            .map_err(|e| fail(format!("keys: no randomness to make them from: {e}")))?;
        let key: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
        text.push_str(&format!("{robot} {key}\n"));
        keys.insert(robot, key);
    }
    write_private(&path, &text).map_err(|e| fail(format!("keys: cannot write {}: {e}", path.display())))?;
    eprintln!(
        "robots' keys: {} (generated for this run, readable by you alone; give it to the robots, e.g. `fleet robots SCENE --keys {}`)",
        path.display(),
        path.display()
    );
    Ok((Keys(keys), path))
}

/// `text` into a new file at `path` that only its owner can read and write (mode 0600 from its
/// creation: never readable by others, even for a moment).
fn write_private(path: &std::path::Path, text: &str) -> std::io::Result<()> {
    use std::io::Write as _;
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)?;
    }
    let _ = std::fs::remove_file(path);
    let mut options = std::fs::OpenOptions::new();
    options.write(true).create_new(true);
    #[cfg(unix)]
    std::os::unix::fs::OpenOptionsExt::mode(&mut options, 0o600);
    let mut file = options.open(path)?;
    file.write_all(text.as_bytes())?;
    file.sync_all()
}

#[cfg(test)]
mod tests {
    use super::{Notices, robot_list};

    /// Robots are named as ranges; what is pending comes out once, one line per kind, the
    /// refused by reason.
    #[test]
    fn notices_name_robots_as_ranges_once_per_kind() {
        let set = |v: &[usize]| v.iter().copied().collect::<std::collections::BTreeSet<usize>>();
        assert_eq!(robot_list(&set(&[7])), "robot 7");
        assert_eq!(robot_list(&set(&[3, 7, 8, 9])), "robots 3, 7–9 (4)");
        let mut notices = Notices::default();
        assert!(!notices.pending());
        notices.lost.extend(50..100);
        notices.back.insert(4);
        notices.refused.entry("wrong key".into()).or_default().insert(1);
        assert!(notices.pending());
        let lines = notices.take_lines(983, 50, 100);
        assert_eq!(
            lines,
            [
                "t = 983: robots 50–99 (50) out of reach (no report by the step's deadline); 50 of 100 reachable",
                "t = 983: robot 4 reachable again; 50 of 100 reachable",
                "t = 983: robot 1 refused: wrong key",
            ]
        );
        assert!(!notices.pending() && notices.take_lines(984, 50, 100).is_empty(), "said once");
    }
}
