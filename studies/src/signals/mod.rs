//! `fleet signals`: how well each priority signal of a run predicts what it stands for, read
//! from the `signals.bin` that `fleet run --signals` writes ([`fleet_framework::signals`]).
//!
//! - **Risk** (the safety critic's probability of a violation) against *a violation within k
//!   steps* of the same episode (k = t_T unless `--within` says otherwise).
//! - **Goal risk** (the goal critic's probability of not reaching the goal) against *the episode
//!   failing*: it ends in a violation or at the horizon, not in a success.
//! - **Uncertainty** against *the supervisor disagreeing with the policy*: on the sampled
//!   robot-steps, the supervisor's action differs from the policy's by more than `--disagree`
//!   (in half-ranges of the action space, root mean square over dimensions; any difference for a
//!   discrete action).
//!
//! Every robot-step that does not start in a constraint state counts, whatever its mode (a
//! teleoperated robot can still violate), except those whose outcome the run ends before
//! deciding. Each signal gets its ROC AUC, its Brier score (risk and goal risk, which are
//! probabilities), a reliability diagram and the same by the robot's episode step, beside the
//! AUC of the episode step itself for the same outcome: a signal that only tracks the episode
//! clock has the clock's AUC overall and about ½ within each bin. The robots each signal flags
//! (at or above the priority function's threshold) and those ranked for it are counted with the
//! share of them at episode step 0.
//!
//! Per run, and pooled over the runs of each group of a sweep's output. Writes `signals.json`,
//! `signals.svg` and `signals.png`.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use fleet_framework::signals::{HEADER_BYTES, RECORD_BYTES, SignalRecord, SignalsHeader};
use serde::Serialize;

pub mod measures;
#[cfg(feature = "plot")]
mod picture;

use measures::{ReliabilityBin, auc, brier, by_quantile, reliability};

use crate::table::{Align, Table};

/// The default threshold of disagreement (in half-ranges of the action space).
pub const DISAGREE: f32 = 0.1;

/// Bins of a reliability diagram.
const BINS: usize = 10;

/// Lower edges of the episode-step bins (the last is open).
pub const EPISODE_STEP_EDGES: [u32; 10] = [0, 1, 2, 5, 10, 20, 50, 100, 200, 500];

/// One run's `signals.bin`, read.
pub struct SignalsFile {
    /// Its header.
    pub header: SignalsHeader,
    /// Steps recorded.
    pub steps: usize,
    /// `records[t * robots + i]`.
    pub records: Vec<SignalRecord>,
}

impl SignalsFile {
    /// Reads `path`, or says what is wrong with it.
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("{}: cannot read", path.display()))?;
        let header =
            SignalsHeader::from_bytes(&bytes).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let body = &bytes[HEADER_BYTES..];
        let per_step = header.robots as usize * RECORD_BYTES;
        if per_step == 0 || body.len() % per_step != 0 {
            anyhow::bail!(
                "{}: {} bytes of records, not a whole number of steps of {} robots ({per_step} bytes each): the file is cut short or damaged",
                path.display(),
                body.len(),
                header.robots
            );
        }
        let records = body
            .chunks_exact(RECORD_BYTES)
            .enumerate()
            .map(|(k, r)| {
                SignalRecord::read(r).map_err(|e| {
                    anyhow::anyhow!(
                        "{}: record {k} (step {}): {e}",
                        path.display(),
                        k / header.robots as usize
                    )
                })
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        Ok(Self { header, steps: body.len() / per_step, records })
    }

    fn at(&self, t: usize, i: usize) -> &SignalRecord {
        &self.records[t * self.header.robots as usize + i]
    }
}

/// One sample: a signal's value, whether its outcome happened, and the robot's episode step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// The signal.
    pub score: f32,
    /// The outcome.
    pub outcome: bool,
    /// The robot's episode step at the start of the step.
    pub episode_step: u32,
}

/// The samples of each signal of one run, with its flags.
#[derive(Clone, Debug, Default)]
pub struct RunSamples {
    /// Risk against a violation within k steps.
    pub risk: Vec<Sample>,
    /// The same on the robot-steps whose robot ran on its own (no human) until the outcome was
    /// decided: what the policy's own course led to, which a human's help does not change.
    pub risk_autonomous: Vec<Sample>,
    /// Goal risk against the episode failing.
    pub goal_risk: Vec<Sample>,
    /// Uncertainty against the supervisor's disagreement.
    pub uncertainty: Vec<Sample>,
    /// Per signal (risk, goal risk, uncertainty): flagged robot-steps and those at episode step 0.
    pub flagged: [(u64, u64); 3],
    /// Per signal: robot-steps ranked for it (R, –, U) and those at episode step 0.
    pub ranked_for: [(u64, u64); 3],
}

/// What the samples of a run are taken with.
#[derive(Clone, Copy, Debug)]
pub struct Targets {
    /// "A violation soon": within this many steps (the step itself counts as the first).
    pub within: u32,
    /// The disagreement above which the supervisor disagrees.
    pub disagree: f32,
}

/// The samples of `file`'s signals against their outcomes.
pub fn samples(file: &SignalsFile, targets: Targets) -> RunSamples {
    let (n, steps) = (file.header.robots as usize, file.steps);
    let mut out = RunSamples::default();
    let (r_hat, u_hat) = (file.header.risk_threshold, file.header.uncertainty_threshold);
    for i in 0..n {
        // Backwards over the robot's steps: the steps to its next violation within the episode
        // (None: none before the episode ends; unknown past the run's end) and the episode's fate.
        let mut to_violation: Option<Option<u32>> = None; // None: the run ends first
        let mut fails: Option<bool> = None; // None: the run ends first
        // Steps to the episode's last (None: the run ends first), and how many steps from here on
        // the robot runs on its own within the episode.
        let mut to_end: Option<u32> = None;
        let mut alone: u32 = 0;
        let mut risk = Vec::new();
        let mut risk_alone = Vec::new();
        let mut goal = Vec::new();
        let mut asked = Vec::new();
        for t in (0..steps).rev() {
            let r = file.at(t, i);
            if r.violated {
                to_violation = Some(Some(0));
            } else if r.episode_end || r.hard_reset {
                to_violation = Some(None);
            } else {
                to_violation = to_violation.map(|d| d.map(|d| d + 1));
            }
            if r.success {
                fails = Some(false);
            } else if r.violated || r.episode_end || r.hard_reset {
                fails = Some(true);
            }
            let ends = r.violated || r.episode_end || r.hard_reset;
            to_end = if ends { Some(0) } else { to_end.map(|e| e + 1) };
            alone = match (r.mode, ends) {
                (fleet_framework::Mode::Robot, true) => 1,
                (fleet_framework::Mode::Robot, false) => alone + 1,
                _ => 0,
            };
            if r.constraint {
                continue;
            }
            let soon = match to_violation {
                Some(Some(d)) => Some(d < targets.within),
                Some(None) => Some(false),
                // The run ends within the window: undecided unless it is all there.
                None => (steps - t >= targets.within as usize).then_some(false),
            };
            if let Some(outcome) = soon {
                let sample = Sample { score: r.risk, outcome, episode_step: r.episode_step };
                risk.push(sample);
                // Alone through the violation, or through the window (or the episode's end).
                let needed = match to_violation {
                    Some(Some(d)) if d < targets.within => d + 1,
                    _ => to_end.map_or(targets.within, |e| (e + 1).min(targets.within)),
                };
                if alone >= needed {
                    risk_alone.push(sample);
                }
            }
            if let Some(outcome) = fails {
                goal.push(Sample { score: r.goal_risk, outcome, episode_step: r.episode_step });
            }
            if let Some(d) = r.disagreement {
                asked.push(Sample {
                    score: r.uncertainty,
                    outcome: d > targets.disagree,
                    episode_step: r.episode_step,
                });
            }
            let at_zero = u64::from(r.episode_step == 0);
            for (k, flagged) in [r.risk >= r_hat, false, r.uncertainty >= u_hat].into_iter().enumerate() {
                if flagged {
                    out.flagged[k].0 += 1;
                    out.flagged[k].1 += at_zero;
                }
            }
            for (k, ranked) in [r.reasons.risk, false, r.reasons.uncertainty].into_iter().enumerate() {
                if ranked {
                    out.ranked_for[k].0 += 1;
                    out.ranked_for[k].1 += at_zero;
                }
            }
        }
        out.risk.extend(risk.into_iter().rev());
        out.risk_autonomous.extend(risk_alone.into_iter().rev());
        out.goal_risk.extend(goal.into_iter().rev());
        out.uncertainty.extend(asked.into_iter().rev());
    }
    out
}

/// Robot-steps flagged by a signal, or ranked for it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Flags {
    /// How many.
    pub count: u64,
    /// The share of them at episode step 0 (`None` for none).
    pub at_episode_step_0: Option<f64>,
}

impl Flags {
    fn of((count, zero): (u64, u64)) -> Self {
        Self { count, at_episode_step_0: (count > 0).then(|| zero as f64 / count as f64) }
    }
}

/// A signal within one bin of episode steps.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeStepBin {
    /// The bin's first episode step.
    pub from: u32,
    /// Its last (`None`: open).
    pub to: Option<u32>,
    /// Samples in it.
    pub samples: u64,
    /// The share of them whose outcome happened.
    pub observed: f64,
    /// The signal's mean over them.
    pub mean_score: f64,
    /// Its AUC within the bin.
    pub auc: Option<f64>,
}

/// How well one signal predicts its outcome.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SignalReport {
    /// The signal: `risk`, `goal_risk` or `uncertainty`.
    pub signal: &'static str,
    /// Its outcome, in words.
    pub outcome: String,
    /// Samples.
    pub samples: u64,
    /// Those whose outcome happened.
    pub positives: u64,
    /// The signal's ROC AUC.
    pub auc: Option<f64>,
    /// The AUC of the robot's episode step alone, for the same outcome.
    pub clock_auc: Option<f64>,
    /// The Brier score (risk and goal risk).
    pub brier: Option<f64>,
    /// The Brier score of always predicting the base rate, to compare with.
    pub base_rate_brier: Option<f64>,
    /// Whether the signal takes a single value on every sample (no estimate: an agent without
    /// that critic).
    pub constant: bool,
    /// The reliability diagram over equal-width bins of the probability (risk and goal risk), or
    /// the outcome's rate over ten equal-count bins of the score (uncertainty, not a
    /// probability).
    pub reliability: Vec<ReliabilityBin>,
    /// The same by episode step.
    pub by_episode_step: Vec<EpisodeStepBin>,
    /// Robot-steps at or above the priority function's threshold (none where it has none).
    pub flagged: Option<Flags>,
    /// Robot-steps ranked for this signal (C.U.R.'s R or U).
    pub ranked_for: Option<Flags>,
}

fn report(
    signal: &'static str,
    outcome: String,
    samples: &[Sample],
    probability: bool,
    flags: Option<((u64, u64), (u64, u64))>,
) -> SignalReport {
    let pairs: Vec<(f32, bool)> = samples.iter().map(|s| (s.score, s.outcome)).collect();
    let clock: Vec<(f32, bool)> = samples.iter().map(|s| (s.episode_step as f32, s.outcome)).collect();
    let positives = pairs.iter().filter(|p| p.1).count() as u64;
    let rate = positives as f64 / pairs.len().max(1) as f64;
    let constant = pairs.windows(2).all(|w| w[0].0 == w[1].0);
    let mut by_episode_step = Vec::new();
    for (k, &from) in EPISODE_STEP_EDGES.iter().enumerate() {
        let to = EPISODE_STEP_EDGES.get(k + 1).map(|next| next - 1);
        let inside: Vec<(f32, bool)> = samples
            .iter()
            .filter(|s| s.episode_step >= from && to.is_none_or(|to| s.episode_step <= to))
            .map(|s| (s.score, s.outcome))
            .collect();
        if inside.is_empty() {
            continue;
        }
        let count = inside.len() as f64;
        by_episode_step.push(EpisodeStepBin {
            from,
            to,
            samples: inside.len() as u64,
            observed: inside.iter().filter(|p| p.1).count() as f64 / count,
            mean_score: inside.iter().map(|p| f64::from(p.0)).sum::<f64>() / count,
            auc: auc(&inside),
        });
    }
    SignalReport {
        signal,
        outcome,
        samples: pairs.len() as u64,
        positives,
        auc: auc(&pairs),
        clock_auc: auc(&clock),
        brier: if probability { brier(&pairs) } else { None },
        base_rate_brier: (probability && !pairs.is_empty()).then_some(rate * (1.0 - rate)),
        constant,
        reliability: if probability { reliability(&pairs, BINS) } else { by_quantile(&pairs, BINS) },
        by_episode_step,
        flagged: flags.map(|f| Flags::of(f.0)),
        ranked_for: flags.map(|f| Flags::of(f.1)),
    }
}

/// The three signals' reports from `samples`; `thresholds` (risk, uncertainty) say whether the
/// priority function had a threshold for each, NaN where not.
pub fn reports(samples: &RunSamples, targets: Targets, thresholds: (f32, f32)) -> Vec<SignalReport> {
    let flags = |k: usize, threshold: f32| {
        (!threshold.is_nan()).then_some((samples.flagged[k], samples.ranked_for[k]))
    };
    vec![
        report(
            "risk",
            format!("a violation within {} steps", targets.within),
            &samples.risk,
            true,
            flags(0, thresholds.0),
        ),
        report(
            "risk_autonomous",
            format!("a violation within {} steps, no human on the robot meanwhile", targets.within),
            &samples.risk_autonomous,
            true,
            None,
        ),
        report(
            "goal_risk",
            "the episode fails (a violation or the horizon)".to_owned(),
            &samples.goal_risk,
            true,
            None,
        ),
        report(
            "uncertainty",
            format!("the supervisor's action differs by more than {}", targets.disagree),
            &samples.uncertainty,
            false,
            flags(2, thresholds.1),
        ),
    ]
}

/// One run's report.
#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    /// The run's directory.
    pub run: String,
    /// Its group (the sweep's preset), if it is a sweep's cell.
    pub group: Option<String>,
    /// N.
    pub robots: u32,
    /// Steps recorded.
    pub steps: usize,
    /// Each signal.
    pub signals: Vec<SignalReport>,
}

/// A group's runs pooled.
#[derive(Clone, Debug, Serialize)]
pub struct GroupReport {
    /// The group.
    pub group: String,
    /// Its runs.
    pub runs: usize,
    /// Each signal over all their samples.
    pub signals: Vec<SignalReport>,
}

/// What `fleet signals` read and wrote.
#[derive(Clone, Debug, Serialize)]
pub struct SignalsReport {
    /// Each run.
    pub runs: Vec<RunReport>,
    /// Each group with runs, pooled.
    pub groups: Vec<GroupReport>,
    /// The files written.
    #[serde(skip)]
    pub written: Vec<PathBuf>,
}

/// Options of `fleet signals`.
#[derive(Clone, Debug)]
pub struct SignalsOptions {
    /// Run directories or sweep output directories.
    pub dirs: Vec<PathBuf>,
    /// k of "a violation within k steps" (t_T of each run when `None`).
    pub within: Option<u32>,
    /// The disagreement threshold.
    pub disagree: f32,
    /// Where `signals.json` and the picture go (the first directory when `None`).
    pub out: Option<PathBuf>,
}

/// The runs to read: (directory, group) for a run, or for each finished cell of a sweep's
/// output. A run without `signals.bin` is refused, naming the flag.
fn runs_of(dirs: &[PathBuf]) -> anyhow::Result<Vec<(PathBuf, Option<String>)>> {
    let mut runs = Vec::new();
    for dir in dirs {
        if dir.join("manifest.json").is_file() {
            let manifest = crate::results::read_manifest(dir)?;
            let before = runs.len();
            for cell in &manifest.cells {
                let cell_dir = dir.join("cells").join(&cell.id);
                if cell_dir.join("summary.json").is_file() {
                    let group = manifest.groups.get(cell.group).cloned();
                    runs.push((cell_dir, group));
                }
            }
            if runs.len() == before {
                anyhow::bail!("{}: no finished cell", dir.display());
            }
        } else if dir.join("metrics.csv").is_file() {
            runs.push((dir.clone(), None));
        } else {
            anyhow::bail!(
                "{}: neither a run (metrics.csv) nor a sweep's output (manifest.json)",
                dir.display()
            );
        }
    }
    for (dir, _) in &runs {
        if !dir.join(fleet_driver::run::SIGNALS_FILE).is_file() {
            anyhow::bail!(
                "{}: no {} — the run recorded no signals; run it with `fleet run SCENE --signals` (a sweep's cells: `signals: true` in the sweep file)",
                dir.display(),
                fleet_driver::run::SIGNALS_FILE
            );
        }
    }
    Ok(runs)
}

/// Reads every run of `options.dirs`, reports on each and on each group pooled, and writes
/// `signals.json` (and, with the `plot` feature, `signals.svg` and `signals.png`), each whole or
/// not at all.
pub fn run(options: &SignalsOptions) -> anyhow::Result<SignalsReport> {
    let mut report = SignalsReport { runs: Vec::new(), groups: Vec::new(), written: Vec::new() };
    // Per group: its runs, their samples together, and what they were taken with.
    struct Pooled {
        group: String,
        runs: usize,
        samples: RunSamples,
        targets: Targets,
        thresholds: (f32, f32),
    }
    let mut pooled: Vec<Pooled> = Vec::new();
    for (dir, group) in runs_of(&options.dirs)? {
        let file = SignalsFile::read(&dir.join(fleet_driver::run::SIGNALS_FILE))?;
        let targets = Targets {
            within: options.within.unwrap_or(file.header.min_teleop).max(1),
            disagree: options.disagree,
        };
        let thresholds = (file.header.risk_threshold, file.header.uncertainty_threshold);
        let samples = samples(&file, targets);
        report.runs.push(RunReport {
            run: dir.display().to_string(),
            group: group.clone(),
            robots: file.header.robots,
            steps: file.steps,
            signals: reports(&samples, targets, thresholds),
        });
        let label = group.unwrap_or_else(|| dir.display().to_string());
        match pooled.iter_mut().find(|p| p.group == label) {
            Some(Pooled { runs, samples: all, .. }) => {
                *runs += 1;
                all.risk.extend(samples.risk);
                all.risk_autonomous.extend(samples.risk_autonomous);
                all.goal_risk.extend(samples.goal_risk);
                all.uncertainty.extend(samples.uncertainty);
                for k in 0..3 {
                    all.flagged[k].0 += samples.flagged[k].0;
                    all.flagged[k].1 += samples.flagged[k].1;
                    all.ranked_for[k].0 += samples.ranked_for[k].0;
                    all.ranked_for[k].1 += samples.ranked_for[k].1;
                }
            }
            None => pooled.push(Pooled { group: label, runs: 1, samples, targets, thresholds }),
        }
    }
    report.groups = pooled
        .iter()
        .map(|p| GroupReport {
            group: p.group.clone(),
            runs: p.runs,
            signals: reports(&p.samples, p.targets, p.thresholds),
        })
        .collect();
    let out = options.out.clone().unwrap_or_else(|| options.dirs[0].clone());
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    let json_path = out.join("signals.json");
    let mut text = serde_json::to_string_pretty(&report).expect("invariant: the report serializes");
    text.push('\n');
    crate::sweep::write_if_changed(&json_path, &text)?;
    report.written.push(json_path);
    #[cfg(feature = "plot")]
    report.written.extend(picture::draw(&report.groups, &out.join("signals"))?);
    Ok(report)
}

fn number(v: Option<f64>) -> String {
    v.map_or_else(|| "–".to_owned(), |v| format!("{v:.3}"))
}

/// The pooled reports as Markdown: a row per group and signal.
pub fn markdown(report: &SignalsReport) -> String {
    let mut table = Table::new(&[
        ("group", Align::Left),
        ("runs", Align::Right),
        ("signal", Align::Left),
        ("outcome", Align::Left),
        ("samples", Align::Right),
        ("rate", Align::Right),
        ("AUC", Align::Right),
        ("clock's AUC", Align::Right),
        ("Brier (base rate's)", Align::Left),
        ("flagged (at episode step 0)", Align::Left),
        ("ranked for it (at step 0)", Align::Left),
    ]);
    let flags = |f: &Option<Flags>| match f {
        Some(f) => format!(
            "{} ({})",
            f.count,
            f.at_episode_step_0.map_or("–".to_owned(), |s| format!("{:.1}%", 100.0 * s))
        ),
        None => "–".to_owned(),
    };
    for g in &report.groups {
        for s in &g.signals {
            let rate = s.positives as f64 / s.samples.max(1) as f64;
            let brier = match (s.brier, s.base_rate_brier) {
                (Some(b), Some(base)) => format!("{b:.4} ({base:.4})"),
                _ => "–".to_owned(),
            };
            let auc = if s.constant { "constant".to_owned() } else { number(s.auc) };
            table.row([
                g.group.clone(),
                g.runs.to_string(),
                s.signal.to_owned(),
                s.outcome.clone(),
                s.samples.to_string(),
                format!("{rate:.4}"),
                auc,
                number(s.clock_auc),
                brier,
                flags(&s.flagged),
                flags(&s.ranked_for),
            ]);
        }
    }
    table.finish()
}

#[cfg(test)]
mod tests;
