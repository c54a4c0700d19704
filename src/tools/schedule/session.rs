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

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use fleet_corrective::driver::ResolvedSandingScene;
use fleet_corrective::session::{Condition, SessionOutput};
use serde_json::json;

use crate::run::{RunError, check_out_dir, incomplete_dir};

/// The header of `rounds.csv`.
pub const ROUNDS_HEADER: &str = "participant,condition,position,round,time_on_task,operator_idle,paint_removed,\
corrections,overlaps,total_time,serial_time,high_confidence_fraction";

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

/// Writes a session's folder into `dir` (checked with [`check_out_dir`] by the caller), with
/// `extra` files (name, text) beside the deterministic ones.
pub fn write(
    resolved: &ResolvedSandingScene,
    output: &SessionOutput,
    operated: Operated,
    dir: &Path,
    extra: &[(&str, String)],
) -> Result<(), RunError> {
    let s = &resolved.scene;
    let dt = s.task.sample_period();
    let work = incomplete_dir(dir);
    let io = |path: &Path, r: std::io::Result<()>| r.map_err(|error| RunError::io(path, error));
    if work.exists() {
        io(&work, fs::remove_dir_all(&work))?;
    }
    io(&work, fs::create_dir_all(&work))?;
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
    let session = json!({
        "participant": output.participant,
        "order": output.order.map(Condition::name),
        "operator": match operated { Operated::Simulated => "simulated", Operated::Person => "person" },
        "seed": s.seed,
        "robots": s.study.team.robots,
        "operators": s.study.team.operators,
        "executions_per_condition": protocol.executions,
        "warmup_executions": protocol.warmup_executions,
        "learning": protocol.learning,
        "same_workpieces": protocol.same_workpieces,
        "sample_period": dt,
        "sampler": s.study.sampler,
        "conditions": conditions,
    });
    let mut rounds = format!("{ROUNDS_HEADER}\n");
    for r in &output.rounds {
        let p = &r.record;
        let _ = writeln!(
            rounds,
            "{},{},{},{},{:.2},{:.2},{:.4},{},{},{:.2},{:.2},{:.4}",
            output.participant,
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
        );
    }
    let schedules: Vec<serde_json::Value> = output
        .rounds
        .iter()
        .filter_map(|r| {
            let (schedule, conf) = r.record.schedule.as_ref()?;
            let timelines: Vec<Vec<[serde_json::Value; 3]>> = (0..schedule.offsets.len())
                .map(|i| {
                    schedule
                        .timeline(&output.model, conf, i)
                        .into_iter()
                        .map(|seg| {
                            [json!(round2(seg.start * dt)), json!(round2(seg.end * dt)), json!(seg.low)]
                        })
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
        })
        .collect();
    let mut ticks = format!("{TICKS_HEADER}\n");
    let opt = |v: Option<String>| v.unwrap_or_default();
    for (condition, t) in &output.ticks {
        let low: Vec<String> = t.low.iter().map(usize::to_string).collect();
        let steps: Vec<String> = t.steps.iter().map(|s| format!("{s:.4}")).collect();
        let _ = writeln!(
            ticks,
            "{},{},{},{},{},{},{},{},{},{},{},{}",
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
        );
    }
    let pretty =
        |v: &serde_json::Value| serde_json::to_string_pretty(v).expect("invariant: JSON serializes") + "\n";
    let files: Vec<(&str, String)> = vec![
        ("scene.ron", super::to_ron(resolved)),
        ("session.json", pretty(&session)),
        ("rounds.csv", rounds),
        ("schedules.json", pretty(&serde_json::Value::Array(schedules))),
        ("ticks.csv", ticks),
    ];
    for (name, text) in files.iter().chain(extra) {
        let path = work.join(name);
        io(&path, fs::write(&path, text))?;
    }
    if dir.exists() {
        io(dir, fs::remove_dir_all(dir))?;
    }
    fs::rename(&work, dir).map_err(|error| RunError::io(dir, error))
}

fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

/// Runs participant `participant`'s session with the simulated operator, as fast as the machine,
/// and writes its folder into `out` (default [`default_dir`]); returns the folder and the session.
pub fn run_simulated(
    resolved: &ResolvedSandingScene,
    participant: usize,
    out: Option<PathBuf>,
    force: bool,
) -> Result<(PathBuf, SessionOutput), RunError> {
    let dir = out.unwrap_or_else(|| default_dir(resolved, participant));
    check_out_dir(&dir, force)?;
    let mut app = bevy_app::App::new();
    app.insert_resource(super::samplers());
    let output = fleet_corrective::session::run_session(
        app,
        &resolved.scene,
        participant,
        fleet_corrective::Corrector::Simulated,
        &mut fleet_corrective::session::Fast,
    );
    write(resolved, &output, Operated::Simulated, &dir, &[])?;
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
