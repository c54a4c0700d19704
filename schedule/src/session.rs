//! `fleet schedule` on a scene with a `protocol`: a participant's session of the pilot study
//! ([`fleet_corrective::session`]), its outputs written into `DIR.incomplete` and renamed into
//! place when complete.
//!
//! A participant's folder holds `scene.ron`; `session.json` (the participant, the order of the
//! conditions, who operated, and per condition the time on task, the operator's idle time, the
//! paint removed and the corrections); `rounds.csv` (one row per round, header
//! [`ROUNDS_HEADER`]); `schedules.json` (each round's schedule: every robot's timeline of low and
//! high confidence); `ticks.csv` (every tick: who was low, the operator's input, the correction
//! and the force it commanded, header [`TICKS_HEADER`]). A session with a person adds
//! `clock.json`, the real-time clock's report (wall time: the one file that differs between two
//! sessions of the same scene).

use std::fs;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use bevy_app::App;
use fleet_corrective::ExternalInput;
use fleet_corrective::driver::ResolvedSandingScene;
use fleet_corrective::session::{
    At, Careless, Condition, SessionOutput, SessionPace, SessionRound, SimulatedParticipant,
};
use fleet_corrective::ticks::TickRow;
use serde_json::json;

use fleet_driver::run::{RunError, check_out_dir, incomplete_dir};

/// The header of `rounds.csv`.
pub const ROUNDS_HEADER: &str = "participant,condition,position,round,time_on_task,operator_idle,paint_removed,\
corrections,overlaps,total_time,serial_time,high_confidence_fraction,force_error";

/// The header of `ticks.csv`.
pub const TICKS_HEADER: &str =
    "condition,round,tick,low,attended,input,corrected,u,sample,nominal_force,force,steps";

/// One condition's totals for a participant.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ConditionTotals {
    /// Seconds from each round's start until its last robot finished, summed over the rounds.
    pub time_on_task: f64,
    /// Seconds the operator had no low-confidence robot to correct, summed over the rounds.
    pub operator_idle: f64,
    /// The paint removed, averaged over the rounds' workpieces (the totals are rounded to four
    /// decimals; `rounds.csv` has each round's).
    pub paint_removed: f64,
    /// Ticks with a correction, summed over the rounds.
    pub corrections: usize,
    /// Ticks with a low-confidence robot nobody attended, summed over the rounds.
    pub overlaps: usize,
    /// The tool's mean deviation from the demonstrator's force (N), averaged over the rounds'
    /// workpieces (rounded to four decimals).
    pub force_error: f64,
    /// Rounds.
    pub rounds: usize,
}

/// A condition's totals in a session.
pub fn totals(output: &SessionOutput, condition: Condition, dt: f64) -> ConditionTotals {
    let rounds: Vec<_> = output.rounds.iter().filter(|r| r.condition == condition).collect();
    let n = rounds.len().max(1) as f64;
    let round4 = |x: f64| (x * 1e4).round() / 1e4;
    ConditionTotals {
        time_on_task: round4(rounds.iter().map(|r| r.record.executed_steps as f64 * dt).sum()),
        operator_idle: round4(rounds.iter().map(|r| r.record.operator_idle as f64 * dt).sum()),
        paint_removed: round4(rounds.iter().map(|r| r.record.paint_removed.unwrap_or(0.0)).sum::<f64>() / n),
        corrections: rounds.iter().map(|r| r.record.corrections).sum(),
        overlaps: rounds.iter().map(|r| r.record.overlaps).sum(),
        force_error: round4(rounds.iter().map(|r| r.record.force_error.unwrap_or(0.0)).sum::<f64>() / n),
        rounds: rounds.len(),
    }
}

/// The default folder of participant `participant`: `runs/<scene>-<seed>-p<participant>`.
pub fn default_dir(resolved: &ResolvedSandingScene, participant: usize) -> PathBuf {
    PathBuf::from("runs").join(format!("{}-{}-p{participant}", resolved.name(), resolved.scene.seed))
}

/// Who operated a session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Operated {
    /// The simulated operator.
    Simulated,
    /// A person at the operator page (`--serve`).
    Person,
}

/// How a session's folder is begun.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Begin {
    /// A new session: the folder must be empty or absent (or `force`); an interrupted session in
    /// `DIR.incomplete` is kept unless `force`.
    New {
        /// Replace what is there.
        force: bool,
    },
    /// Continue the interrupted session in `DIR.incomplete`: its finished rounds are replayed
    /// (the simulated operator again, or the person's recorded inputs) and must give the rows on
    /// record; the session goes on from there.
    Resume,
}

/// The rounds an interrupted session had finished, as its files hold them.
#[derive(Debug, Default)]
struct Recorded {
    /// Each finished round's line of `rounds.csv`.
    rounds: Vec<String>,
    /// Each finished round's rows of `ticks.csv`.
    ticks: Vec<String>,
    /// The operator's input at each tick of the finished rounds, in order (every update of a
    /// condition logs one row, the round's planning tick too).
    inputs: Vec<f64>,
}

/// A session's folder as it is written: `DIR.incomplete` from the start, each round's rows
/// appended to `ticks.csv` and `rounds.csv` and its schedule to `schedules.json` as the round
/// finishes (each file synced, `rounds.csv` last: a round is on record once its line is), renamed
/// to `DIR` with `session.json` when the session is complete. A killed session leaves every
/// finished round in `DIR.incomplete`; [`Begin::Resume`] continues it.
pub struct SessionRecord {
    dir: PathBuf,
    work: PathBuf,
    dt: f64,
    recorded: Recorded,
    rounds: String,
    ticks: String,
    schedules: Vec<serde_json::Value>,
    ticks_seen: usize,
    problem: Option<RunError>,
    talk: bool,
}

impl SessionRecord {
    /// Begins participant `participant`'s folder `dir` (new, or resumed); `talk` prints on
    /// stderr what a resumption replayed.
    pub fn begin(
        resolved: &ResolvedSandingScene,
        dir: &Path,
        participant: usize,
        begin: Begin,
        talk: bool,
    ) -> Result<Self, RunError> {
        let work = incomplete_dir(dir);
        let scene_text = crate::to_ron(resolved);
        let mut record = Self {
            dir: dir.to_owned(),
            work: work.clone(),
            dt: resolved.scene.task.sample_period(),
            recorded: Recorded::default(),
            rounds: format!("{ROUNDS_HEADER}\n"),
            ticks: format!("{TICKS_HEADER}\n"),
            schedules: Vec::new(),
            ticks_seen: 0,
            problem: None,
            talk,
        };
        match begin {
            Begin::New { force } => {
                check_out_dir(dir, force)?;
                if !force && work.join("rounds.csv").is_file() {
                    let finished = read_recorded(&work, participant, &scene_text, dir).map_or_else(
                        |_| "rounds that do not read".to_owned(),
                        |r| rounds_word(r.rounds.len()),
                    );
                    return Err(RunError::Resume {
                        path: work,
                        message: format!(
                            "an interrupted session is here ({finished} finished); continue it with the same command and `--resume {}`, or give --force to start over and discard it",
                            dir.display()
                        ),
                    });
                }
                if work.exists() {
                    io(&work, fs::remove_dir_all(&work))?;
                }
                io(&work, fs::create_dir_all(&work))?;
                write_synced(&work.join("scene.ron"), &scene_text)?;
                record.rewrite()?;
            }
            Begin::Resume => {
                record.recorded = read_recorded(&work, participant, &scene_text, dir)?;
                if record.recorded.rounds.is_empty() {
                    record.rewrite()?;
                }
            }
        }
        Ok(record)
    }

    /// Rounds replayed before the session goes on.
    pub fn replayed(&self) -> usize {
        self.recorded.rounds.len()
    }

    /// The operator's recorded input at update `n` of the replayed rounds (counted from the
    /// first); 0 past the record (the replay then differs from it, and is refused).
    pub fn input(&self, n: usize) -> f64 {
        self.recorded.inputs.get(n).copied().unwrap_or(0.0)
    }

    /// Writes down the round `output` just finished (a replayed one is compared with its
    /// record instead); `Break` when it cannot, the reason kept for [`Self::finish`].
    pub fn round_finished(&mut self, output: &SessionOutput) -> ControlFlow<()> {
        match self.take_round(output) {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                self.problem = Some(e);
                ControlFlow::Break(())
            }
        }
    }

    fn take_round(&mut self, output: &SessionOutput) -> Result<(), RunError> {
        let index = output.rounds.len() - 1;
        let round = &output.rounds[index];
        let line = round_line(output.participant, round, self.dt);
        let ticks: String = output.ticks[self.ticks_seen..].iter().map(|(c, t)| tick_line(*c, t)).collect();
        self.ticks_seen = output.ticks.len();
        let schedule = schedule_value(output, round, self.dt);
        if index < self.replayed() {
            let (want_line, want_ticks) = (&self.recorded.rounds[index], &self.recorded.ticks[index]);
            if &line != want_line || &ticks != want_ticks {
                // The first tick that differs says more than the round's totals.
                let (file, want, got) = if &ticks != want_ticks {
                    let (_, want, got) = fleet_driver::run::first_difference(want_ticks, &ticks);
                    ("ticks.csv", want, got)
                } else {
                    ("rounds.csv", want_line.as_str(), line.as_str())
                };
                return Err(RunError::Resume {
                    path: self.work.join(file),
                    message: format!(
                        "round {} replays otherwise than on record (`{}` there, `{}` here): this binary or this scene does not give the recorded session; it is left as it was",
                        index + 1,
                        want.trim(),
                        got.trim()
                    ),
                });
            }
        }
        self.rounds.push_str(&line);
        self.ticks.push_str(&ticks);
        self.schedules.extend(schedule);
        if index + 1 < self.replayed() {
            return Ok(());
        }
        if index + 1 == self.replayed() {
            // The replay gave the record: the files are written again from it, leaving out
            // what an unfinished round had begun to write.
            self.rewrite()?;
            if self.talk {
                eprintln!(
                    "resumed {}: {} replayed, the same rows as on record; the session goes on",
                    self.work.display(),
                    rounds_word(self.replayed())
                );
            }
            return Ok(());
        }
        append_synced(&self.work.join("ticks.csv"), &ticks)?;
        write_synced(
            &self.work.join("schedules.json"),
            &pretty(&serde_json::Value::Array(self.schedules.clone())),
        )?;
        append_synced(&self.work.join("rounds.csv"), &line)?;
        let done = output.rounds.len() as u64;
        if fleet_driver::run::state_file::failpoint("session-round", done) {
            std::process::abort(); // as a crash would
        }
        // For a test that interrupts a session at a known place: held here, its round on disk.
        while fleet_driver::run::state_file::failpoint("session-hold", done) {
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        Ok(())
    }

    /// The three files of the rounds, written afresh from what is kept.
    fn rewrite(&self) -> Result<(), RunError> {
        write_synced(&self.work.join("ticks.csv"), &self.ticks)?;
        write_synced(
            &self.work.join("schedules.json"),
            &pretty(&serde_json::Value::Array(self.schedules.clone())),
        )?;
        write_synced(&self.work.join("rounds.csv"), &self.rounds)
    }

    /// Ends the folder: `session.json` and the `extra` files (name, text) written, `DIR.incomplete`
    /// renamed to `DIR`. A session that stopped early (a round that could not be written or did
    /// not replay) is left in `DIR.incomplete` and its reason returned.
    pub fn finish(
        self,
        resolved: &ResolvedSandingScene,
        output: &SessionOutput,
        operated: Operated,
        extra: &[(&str, String)],
    ) -> Result<(), RunError> {
        if let Some(problem) = self.problem {
            return Err(problem);
        }
        let session = session_json(resolved, output, operated);
        for (name, text) in std::iter::once(&("session.json", pretty(&session))).chain(extra) {
            write_synced(&self.work.join(name), text)?;
        }
        if self.dir.exists() {
            io(&self.dir, fs::remove_dir_all(&self.dir))?;
        }
        fs::rename(&self.work, &self.dir).map_err(|error| RunError::io(&self.dir, error))
    }
}

fn io(path: &Path, r: std::io::Result<()>) -> Result<(), RunError> {
    r.map_err(|error| RunError::io(path, error))
}

fn rounds_word(n: usize) -> String {
    format!("{n} round{}", if n == 1 { "" } else { "s" })
}

fn pretty(v: &serde_json::Value) -> String {
    serde_json::to_string_pretty(v).expect("invariant: JSON serializes") + "\n"
}

/// `text` into `path` through a file beside it, synced, then renamed over it.
fn write_synced(path: &Path, text: &str) -> Result<(), RunError> {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".part");
    let part = path.with_file_name(name);
    let write = || -> std::io::Result<()> {
        let mut file = fs::File::create(&part)?;
        std::io::Write::write_all(&mut file, text.as_bytes())?;
        file.sync_all()?;
        fs::rename(&part, path)
    };
    io(path, write())
}

/// `text` at the end of `path`, synced.
fn append_synced(path: &Path, text: &str) -> Result<(), RunError> {
    let append = || -> std::io::Result<()> {
        let mut file = fs::OpenOptions::new().append(true).open(path)?;
        std::io::Write::write_all(&mut file, text.as_bytes())?;
        file.sync_data()
    };
    io(path, append())
}

/// The finished rounds of the interrupted session in `work` (of the scene `scene_text` and
/// participant `participant`; `dir` its final folder, named in the errors).
fn read_recorded(
    work: &Path,
    participant: usize,
    scene_text: &str,
    dir: &Path,
) -> Result<Recorded, RunError> {
    let error = |path: &Path, message: String| RunError::Resume { path: path.to_owned(), message };
    if !work.is_dir() {
        return Err(match dir.join("session.json").is_file() {
            true => error(dir, "the session is complete: there is nothing to resume".into()),
            false => error(
                work,
                "no interrupted session is here (a session writes into DIR.incomplete until it ends)".into(),
            ),
        });
    }
    let read = |name: &str| {
        let path = work.join(name);
        fs::read_to_string(&path).map_err(|e| error(&path, e.to_string()))
    };
    let scene_path = work.join("scene.ron");
    let written = read("scene.ron")?;
    if written != scene_text {
        let (line, there, here) = fleet_driver::run::first_difference(&written, scene_text);
        return Err(error(
            &scene_path,
            format!(
                "the interrupted session is of another scene (from line {line}: `{there}` there, `{here}` here): resume it with the scene and --set it was started with"
            ),
        ));
    }
    // Only whole lines count: a line cut short by the interruption is of an unfinished round.
    let whole = |text: &str| -> Vec<String> {
        let end = text.rfind('\n').map_or(0, |i| i + 1);
        text[..end].lines().map(|l| format!("{l}\n")).collect()
    };
    let rounds_text = read("rounds.csv")?;
    let rounds = whole(&rounds_text);
    let rounds_path = work.join("rounds.csv");
    if rounds.first().map(|h| h.trim_end()) != Some(ROUNDS_HEADER) {
        return Err(error(&rounds_path, "line 1 is not the header of rounds.csv".into()));
    }
    let rounds: Vec<String> = rounds[1..].to_vec();
    if let Some((n, line)) =
        rounds.iter().enumerate().find(|(_, l)| l.split(',').next() != Some(&participant.to_string()))
    {
        return Err(error(
            &rounds_path,
            format!(
                "line {}: the interrupted session is participant {recorded}'s, not {participant}'s: resume it with --participant {recorded}",
                n + 2,
                recorded = line.split(',').next().unwrap_or("")
            ),
        ));
    }
    let ticks_path = work.join("ticks.csv");
    let ticks_lines = whole(&read("ticks.csv")?);
    if ticks_lines.first().map(|h| h.trim_end()) != Some(TICKS_HEADER) {
        return Err(error(&ticks_path, "line 1 is not the header of ticks.csv".into()));
    }
    // The ticks of each round: consecutive rows of one (condition, round).
    let mut groups: Vec<(String, String)> = Vec::new();
    for row in &ticks_lines[1..] {
        let mut fields = row.splitn(3, ',');
        let key = format!("{},{}", fields.next().unwrap_or(""), fields.next().unwrap_or(""));
        match groups.last_mut() {
            Some((k, rows)) if *k == key => rows.push_str(row),
            _ => groups.push((key, row.clone())),
        }
    }
    if groups.len() < rounds.len() {
        return Err(error(
            &ticks_path,
            format!(
                "holds the ticks of {} rounds, rounds.csv {}: the session cannot be resumed",
                groups.len(),
                rounds.len()
            ),
        ));
    }
    let ticks: Vec<String> = groups.into_iter().take(rounds.len()).map(|(_, rows)| rows).collect();
    let mut inputs = Vec::new();
    for (n, row) in ticks.iter().flat_map(|t| t.lines()).enumerate() {
        let u = match row.split(',').nth(5).unwrap_or("") {
            "" => 0.0,
            text => text.parse::<f64>().map_err(|_| {
                error(&ticks_path, format!("line {}: field `input`: `{text}` is not a number", n + 2))
            })?,
        };
        inputs.push(u);
    }
    Ok(Recorded { rounds, ticks, inputs })
}

/// A round's line of `rounds.csv`.
fn round_line(participant: usize, r: &SessionRound, dt: f64) -> String {
    let p = &r.record;
    format!(
        "{},{},{},{},{:.2},{:.2},{:.4},{},{},{:.2},{:.2},{:.4},{:.4}\n",
        participant,
        r.condition.name(),
        r.position,
        r.round,
        p.executed_steps as f64 * dt,
        p.operator_idle as f64 * dt,
        p.paint_removed.unwrap_or(0.0),
        p.corrections,
        p.overlaps,
        p.total_time * dt,
        p.serial_time * dt,
        p.high_confidence_fraction,
        p.force_error.unwrap_or(0.0),
    )
}

/// A tick's row of `ticks.csv`.
fn tick_line(condition: Condition, t: &TickRow) -> String {
    let low: Vec<String> = t.low.iter().map(usize::to_string).collect();
    let steps: Vec<String> = t.steps.iter().map(|s| format!("{s:.4}")).collect();
    let opt = |v: Option<String>| v.unwrap_or_default();
    format!(
        "{},{},{},{},{},{},{},{},{},{},{},{}\n",
        condition.name(),
        t.round,
        t.tick,
        low.join(" "),
        opt(t.attended.map(|a| a.to_string())),
        opt(t.input.map(|u| u.to_string())),
        opt(t.corrected.map(|c| c.0.to_string())),
        opt(t.corrected.map(|c| c.1.to_string())),
        opt(t.corrected.map(|c| c.2.to_string())),
        opt(t.nominal_force.map(|f| format!("{f:.6}"))),
        opt(t.force.map(|f| format!("{f:.6}"))),
        steps.join(" "),
    )
}

/// A round's entry of `schedules.json` (a round without its schedule kept has none).
fn schedule_value(output: &SessionOutput, r: &SessionRound, dt: f64) -> Option<serde_json::Value> {
    let (schedule, conf) = r.record.schedule.as_ref()?;
    let timelines: Vec<Vec<[serde_json::Value; 3]>> = (0..schedule.offsets.len())
        .map(|i| {
            schedule
                .timeline(&output.model, conf, i)
                .into_iter()
                .map(|seg| [json!(round2(seg.start * dt)), json!(round2(seg.end * dt)), json!(seg.low)])
                .collect()
        })
        .collect();
    Some(json!({
        "condition": r.condition.name(),
        "round": r.round,
        "total_time": round2(schedule.total_time() * dt),
        "offsets": schedule.offsets.iter().map(|o| round2(o * dt)).collect::<Vec<_>>(),
        "workpieces": r.workpieces,
        "timelines": timelines,
    }))
}

/// `session.json`: the participant, the protocol, who operated, each condition's totals.
fn session_json(
    resolved: &ResolvedSandingScene,
    output: &SessionOutput,
    operated: Operated,
) -> serde_json::Value {
    let s = &resolved.scene;
    let dt = s.task.sample_period();
    let protocol = s.protocol.clone().unwrap_or_default();
    let conditions: serde_json::Map<String, serde_json::Value> = output
        .order
        .iter()
        .map(|&c| {
            (
                c.name().to_owned(),
                serde_json::to_value(totals(output, c, dt)).expect("invariant: totals serialize"),
            )
        })
        .collect();
    json!({
        "participant": output.participant,
        "order": output.order.map(Condition::name),
        "operator": match operated { Operated::Simulated => "simulated", Operated::Person => "person" },
        "simulated_participant": (operated == Operated::Simulated).then(|| protocol.simulated_participant.name()),
        "seed": s.seed,
        "robots": s.study.team.robots,
        "operators": s.study.team.operators,
        "executions_per_condition": protocol.executions,
        "warmup_executions": protocol.warmup_executions,
        "learning": protocol.learning,
        "same_workpieces": protocol.same_workpieces,
        "sample_period": dt,
        "sampler": s.study.sampler.name(),
        "conditions": conditions,
    })
}

/// A pace with the session's folder written as the rounds finish; the rounds a resumption
/// replays run as fast as the machine, fed the recorded inputs, before `pace` takes over.
pub struct Recording<'a, P> {
    /// The pace of the live rounds.
    pub pace: P,
    /// The folder.
    pub record: &'a mut SessionRecord,
    /// Recorded inputs fed so far.
    fed: usize,
    /// Whether the replayed rounds are fed the recorded inputs (a person's), or run by `pace`
    /// again (a simulated participant's, which give the same inputs again).
    feed_record: bool,
}

impl<'a, P: SessionPace> Recording<'a, P> {
    /// A person's session at `pace`, written to `record`; the rounds a resumption replays are fed
    /// the recorded inputs.
    pub fn new(pace: P, record: &'a mut SessionRecord) -> Self {
        Self { pace, record, fed: 0, feed_record: true }
    }

    /// A simulated participant's session at `pace`, written to `record`; the rounds a
    /// resumption replays are run by `pace` too (it is deterministic), and compared.
    pub fn simulated(pace: P, record: &'a mut SessionRecord) -> Self {
        Self { pace, record, fed: 0, feed_record: false }
    }

    fn replaying(&self, at: &At) -> bool {
        self.feed_record && at.position * at.rounds + at.round < self.record.replayed()
    }
}

impl<P: SessionPace> SessionPace for Recording<'_, P> {
    fn before_tick(&mut self, app: &mut App, at: &At) {
        if !self.replaying(at) {
            return self.pace.before_tick(app, at);
        }
        let u = self.record.input(self.fed);
        self.fed += 1;
        let mut input = app.world_mut().resource_mut::<ExternalInput>();
        if let Some(first) = input.0.first_mut() {
            *first = u;
        }
    }

    fn after_tick(&mut self, app: &mut App, at: &At) {
        if !self.replaying(at) {
            self.pace.after_tick(app, at);
        }
    }

    fn round_finished(&mut self, output: &SessionOutput) -> ControlFlow<()> {
        self.record.round_finished(output)?;
        self.pace.round_finished(output)
    }
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

/// Runs participant `participant`'s session with the simulated operator, as fast as the machine,
/// and writes its folder into `out` (default [`default_dir`]) as it goes; returns the folder and
/// the session.
pub fn run_simulated(
    resolved: &ResolvedSandingScene,
    participant: usize,
    out: Option<PathBuf>,
    begin: Begin,
) -> Result<(PathBuf, SessionOutput), RunError> {
    let dir = out.unwrap_or_else(|| default_dir(resolved, participant));
    let mut record = SessionRecord::begin(resolved, &dir, participant, begin, false)?;
    let app = bevy_app::App::new();
    let kind = resolved.scene.protocol.clone().unwrap_or_default().simulated_participant;
    let run = |pace: &mut dyn SessionPace| {
        fleet_corrective::session::run_session(app, &resolved.scene, participant, kind.corrector(), pace)
    };
    let output = match kind {
        SimulatedParticipant::Careless => {
            let careless = Careless::new(&resolved.scene, participant);
            run(&mut Recording::simulated(careless, &mut record))
        }
        SimulatedParticipant::Good | SimulatedParticipant::Absent => {
            run(&mut Recording::simulated(fleet_corrective::session::Fast, &mut record))
        }
    };
    record.finish(resolved, &output, Operated::Simulated, &[])?;
    Ok((dir, output))
}

/// The line `fleet schedule` prints after a session.
pub fn summary_line(resolved: &ResolvedSandingScene, dir: &Path, output: &SessionOutput) -> String {
    let dt = resolved.scene.task.sample_period();
    let part = |c: Condition| {
        let t = totals(output, c, dt);
        format!(
            "{} {:.1} s on task, {:.1} s idle, {:.1}% paint removed, {} corrections",
            c.name(),
            t.time_on_task,
            t.operator_idle,
            100.0 * t.paint_removed,
            t.corrections
        )
    };
    format!(
        "{}: participant {} — {}; then {}",
        dir.display(),
        output.participant,
        part(output.order[0]),
        part(output.order[1])
    )
}
