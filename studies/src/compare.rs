//! `fleet compare`: what a study's seeds say, with intervals, and the paper's claims read from
//! them.
//!
//! Per group and metric, at one timestep: the mean, the interquartile mean (IQM: the mean of the
//! middle half of the runs, 25% trimmed from each end, as Agarwal et al., NeurIPS 2021, report it)
//! and a 95% percentile bootstrap interval of the IQM. For every pair of groups: the difference of
//! their IQMs with its interval (each group's runs resampled on their own), and the probability
//! of improvement, P(a run of A is better than a run of B) with ties counted half, with its
//! interval. One study is one task, so the stratified bootstrap of the paper resamples the runs
//! of each group. Every resampling draws from a stream seeded by the seed, the metric and the
//! groups' labels: the same inputs give the same intervals, byte for byte.
//!
//! A claim compares one group with others on a metric ([`Claim`]): it **holds** when the interval
//! of every difference lies on the claimed side of 0, **does not hold** when some interval lies
//! wholly on the other side, and is **inconclusive** otherwise.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::aggregate::metric_index;
use crate::table::{Align, Table};

pub use bootstrap::{DRAWS, Resampling};

/// The metrics compared when none is asked for.
pub use crate::aggregate::DEFAULT_METRICS;

/// Whether more of `metric` is better: successes, reward and ROHE; the costs (violations, hard
/// resets, idle and waiting time, human actions, switches) are better lower.
pub fn higher_is_better(metric: &str) -> bool {
    matches!(metric, "successes" | "reward" | "rohe")
}

/// What the values of `metric` count, for the tables: for `successes`, what the groups'
/// environments recorded that they count (completed tasks, or block pushing's credit points in
/// its 4-robot setup).
pub fn unit(metric: &str, groups: &[Group]) -> String {
    match metric {
        "successes" => {
            let mut units: Vec<&str> = groups.iter().filter_map(|g| g.success_unit.as_deref()).collect();
            units.sort_unstable();
            units.dedup();
            let missing = groups.iter().any(|g| g.success_unit.is_none() && !g.runs.is_empty());
            match (units.as_slice(), missing) {
                ([one], false) => (*one).to_owned(),
                // Runs made before `summary.json` recorded `success_unit`.
                ([], _) => "unit not recorded".to_owned(),
                _ => format!("mixed: {}{}", units.join(" / "), if missing { " / not recorded" } else { "" }),
            }
        }
        "hard_resets" => "completed hard resets".to_owned(),
        "violations" => "constraint violations".to_owned(),
        "idle_time" => "robot-steps in a constraint state".to_owned(),
        "waiting_time" => "robot-steps waiting for a human".to_owned(),
        "human_actions" => "robot-steps with a human".to_owned(),
        "switches" => "changes of a robot's human".to_owned(),
        "reward" => "summed reward".to_owned(),
        "rohe" => "successes per 100 human steps".to_owned(),
        other => other.to_owned(),
    }
}

/// A two-sided 95% interval.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// 2.5th percentile.
    pub lo: f64,
    /// 97.5th percentile.
    pub hi: f64,
}

/// The interquartile mean of `x`: the mean after dropping ⌊n/4⌋ runs from each end of the sorted
/// values (scipy's `trim_mean(x, 0.25)`, rliable's IQM). With fewer than four runs, the mean.
pub fn iqm(x: &[f64]) -> f64 {
    let mut sorted = x.to_vec();
    sorted.sort_by(f64::total_cmp);
    let cut = sorted.len() / 4;
    let middle = &sorted[cut..sorted.len() - cut];
    middle.iter().sum::<f64>() / middle.len() as f64
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// P(a > b) + ½ P(a = b) over every pair of a run of `a` and a run of `b`; "better" is larger
/// when `higher` is true, smaller otherwise.
pub fn probability_of_improvement(a: &[f64], b: &[f64], higher: bool) -> f64 {
    let score: f64 = a
        .iter()
        .flat_map(|&x| b.iter().map(move |&y| (x, y)))
        .map(|(x, y)| {
            let (x, y) = if higher { (x, y) } else { (y, x) };
            if x > y {
                1.0
            } else if x == y {
                0.5
            } else {
                0.0
            }
        })
        .sum();
    score / (a.len() * b.len()) as f64
}

/// One group's runs: the metric's final values of each seed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GroupStats {
    /// The group's label.
    pub group: String,
    /// Its runs' values at the timestep, in the order of the runs.
    pub values: Vec<f64>,
    /// Their mean.
    pub mean: f64,
    /// Their interquartile mean.
    pub iqm: f64,
    /// The 95% bootstrap interval of the IQM.
    pub iqm_interval: Interval,
    /// How the interval was computed.
    pub bootstrap: Resampling,
}

/// Two groups compared on a metric.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairStats {
    /// The first group.
    pub a: String,
    /// The second.
    pub b: String,
    /// IQM(a) − IQM(b).
    pub difference: f64,
    /// Its 95% bootstrap interval.
    pub difference_interval: Interval,
    /// The probability that a run of `a` is better than one of `b` (ties half).
    pub probability_of_improvement: f64,
    /// Its 95% bootstrap interval.
    pub probability_interval: Interval,
    /// How the two intervals were computed.
    pub bootstrap: Resampling,
    /// The runs of `a` and of `b`.
    pub runs: [usize; 2],
}

/// Every group and pair on one metric at one timestep.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricComparison {
    /// The metric, as `metrics.csv` names it.
    pub metric: String,
    /// Whether larger values are better.
    pub higher_is_better: bool,
    /// What its values count ([`unit()`]).
    pub unit: String,
    /// The timestep compared.
    pub t: u64,
    /// Each group with values at `t`.
    pub groups: Vec<GroupStats>,
    /// Each ordered pair (a before b in the groups' order).
    pub pairs: Vec<PairStats>,
}

impl MetricComparison {
    /// The pair of `a` and `b` in this order, with its difference and interval negated if the
    /// comparison holds them the other way round.
    pub fn pair(&self, a: &str, b: &str) -> Option<PairStats> {
        self.pairs.iter().find_map(|p| {
            if p.a == a && p.b == b {
                Some(p.clone())
            } else if p.a == b && p.b == a {
                Some(PairStats {
                    a: a.to_owned(),
                    b: b.to_owned(),
                    difference: -p.difference,
                    difference_interval: Interval {
                        lo: -p.difference_interval.hi,
                        hi: -p.difference_interval.lo,
                    },
                    probability_of_improvement: 1.0 - p.probability_of_improvement,
                    probability_interval: Interval {
                        lo: 1.0 - p.probability_interval.hi,
                        hi: 1.0 - p.probability_interval.lo,
                    },
                    bootstrap: p.bootstrap,
                    runs: [p.runs[1], p.runs[0]],
                })
            } else {
                None
            }
        })
    }
}

pub use crate::aggregate::Group;

/// What cannot be compared.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CompareError {
    /// The metric is not a column of `metrics.csv`.
    #[error("no metric `{0}` (the columns of metrics.csv: {list})", list = crate::aggregate::METRICS.join(", "))]
    Metric(String),
    /// The timestep is past the end of a group's shortest run.
    #[error("t = {t} is past the end of group `{group}`, whose shortest run ends at t = {last}")]
    Timestep {
        /// The timestep asked for.
        t: u64,
        /// The group.
        group: String,
        /// Its last timestep.
        last: u64,
    },
}

/// The last timestep every run of every group reached.
pub fn last_common_t(groups: &[Group]) -> Option<u64> {
    groups.iter().flat_map(|g| g.runs.iter()).filter_map(|r| r.t.last().copied()).min()
}

/// The value of `metric` (column `j`) of each run at `t`, or why not; `None` for a run without a
/// value there (ROHE before any human help).
fn values_at(group: &Group, j: usize, t: u64) -> Result<Vec<Option<f64>>, CompareError> {
    group
        .runs
        .iter()
        .map(|run| match run.t.iter().position(|&s| s == t) {
            Some(i) => Ok(run.rows[i][j]),
            None => Err(CompareError::Timestep {
                t,
                group: group.label.clone(),
                last: group.runs.iter().filter_map(|r| r.t.last().copied()).min().unwrap_or(0),
            }),
        })
        .collect()
}

/// Compares `groups` on `metric` at `t`, with exact bootstrap intervals where the runs are few
/// enough ([`bootstrap`]), else from `draws` resamples seeded by `seed`. Groups without a value in every run (Behavior Cloning on ROHE, a run with no
/// human help) are left out of this metric.
pub fn compare_metric(
    groups: &[Group],
    metric: &str,
    t: u64,
    seed: u64,
    draws: usize,
) -> Result<MetricComparison, CompareError> {
    let j = metric_index(metric).ok_or_else(|| CompareError::Metric(metric.to_owned()))?;
    let higher = higher_is_better(metric);
    let mut kept: Vec<(&str, Vec<f64>)> = Vec::new();
    for group in groups {
        if group.runs.is_empty() || (metric == "rohe" && group.behavior_cloning) {
            continue;
        }
        let values: Option<Vec<f64>> = values_at(group, j, t)?.into_iter().collect();
        if let Some(values) = values {
            kept.push((&group.label, values));
        }
    }
    let stats = kept
        .iter()
        .map(|(label, values)| {
            let mut rng = fleet_framework::rng::stream(seed, &format!("compare/{metric}/{label}"));
            let (iqm_interval, bootstrap) =
                bootstrap::iqm_interval(values, bootstrap::Draws { seed, rng: &mut rng, resamples: draws });
            GroupStats {
                group: (*label).to_owned(),
                values: values.clone(),
                mean: mean(values),
                iqm: iqm(values),
                iqm_interval,
                bootstrap,
            }
        })
        .collect();
    let mut pairs = Vec::new();
    for (i, (a, va)) in kept.iter().enumerate() {
        for (b, vb) in &kept[i + 1..] {
            let mut rng = fleet_framework::rng::stream(seed, &format!("compare/{metric}/{a}/{b}"));
            let draws = bootstrap::Draws { seed, rng: &mut rng, resamples: draws };
            let (difference_interval, probability_interval, bootstrap) =
                bootstrap::pair_intervals(va, vb, higher, draws);
            pairs.push(PairStats {
                a: (*a).to_owned(),
                b: (*b).to_owned(),
                difference: iqm(va) - iqm(vb),
                difference_interval,
                probability_of_improvement: probability_of_improvement(va, vb, higher),
                probability_interval,
                bootstrap,
                runs: [va.len(), vb.len()],
            });
        }
    }
    let unit = unit(metric, groups);
    Ok(MetricComparison {
        metric: metric.to_owned(),
        higher_is_better: higher,
        unit,
        t,
        groups: stats,
        pairs,
    })
}

/// Which side of the others a claim puts its group.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Side {
    /// The group's values are larger.
    Higher,
    /// The group's values are smaller.
    Lower,
}

/// A claim of the paper that a study tests: `group` ends `side` of every group in `than` (every
/// other group with values, if empty) on `metric`.
///
/// ```ron
/// (text: "C.U.R. has fewer violations than every other group", group: "C.U.R.", metric: "violations", side: Lower)
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    /// The claim in words, as tables show it.
    pub text: String,
    /// The group the claim is about.
    pub group: String,
    /// The metric, as `metrics.csv` names it.
    pub metric: String,
    /// Which side of the others the group is claimed to be.
    pub side: Side,
    /// The groups it is compared with; empty: every other group with values of the metric.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub than: Vec<String>,
}

/// A claim's reading.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Every difference's interval lies on the claimed side of 0.
    Holds,
    /// Some difference's interval lies wholly on the other side.
    DoesNotHold,
    /// Neither: some interval contains 0 and none is wholly on the other side.
    Inconclusive,
}

impl Verdict {
    /// As tables write it.
    pub fn words(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::DoesNotHold => "does not hold",
            Verdict::Inconclusive => "inconclusive",
        }
    }
}

/// A claim read from a comparison.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ClaimReading {
    /// The claim.
    pub claim: Claim,
    /// The timestep.
    pub t: u64,
    /// What the metric's values count.
    pub unit: String,
    /// The verdict.
    pub verdict: Verdict,
    /// The group against each other group: IQM difference (group − other), its interval and the
    /// probability that the group is better.
    pub against: Vec<PairStats>,
    /// The runs of the claim's group and of each group it is compared with, in that order.
    pub runs: Vec<GroupRuns>,
    /// Whether some of these groups has [`WEAK_RUNS`] runs or fewer: a verdict from so few seeds
    /// rests on little (3 runs have 27 resamples, and one run more or less can move it).
    pub weak: bool,
}

/// A group's number of runs, as a claim reading records it.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct GroupRuns {
    /// The group.
    pub group: String,
    /// Its runs with values of the claim's metric.
    pub runs: usize,
}

/// A claim read from this many runs of some group, or fewer, is weak.
pub const WEAK_RUNS: usize = 3;

/// A claim that names what the comparison does not have.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("claim \"{claim}\": {message}")]
pub struct ClaimError {
    /// The claim's text.
    pub claim: String,
    /// What is wrong.
    pub message: String,
}

/// Reads `claim` from `comparison` (of the claim's metric).
pub fn read_claim(claim: &Claim, comparison: &MetricComparison) -> Result<ClaimReading, ClaimError> {
    let error = |message: String| ClaimError { claim: claim.text.clone(), message };
    let names: Vec<&str> = comparison.groups.iter().map(|g| g.group.as_str()).collect();
    if !names.contains(&claim.group.as_str()) {
        return Err(error(format!(
            "no group `{}` with values of `{}` (groups: {})",
            claim.group,
            claim.metric,
            names.join(", ")
        )));
    }
    let others: Vec<&str> = if claim.than.is_empty() {
        names.iter().copied().filter(|n| *n != claim.group).collect()
    } else {
        claim.than.iter().map(String::as_str).collect()
    };
    if others.is_empty() {
        return Err(error("no other group to compare with".into()));
    }
    let mut against = Vec::new();
    for other in others {
        let pair = comparison.pair(&claim.group, other).ok_or_else(|| {
            error(format!(
                "no group `{other}` with values of `{}` (groups: {})",
                claim.metric,
                names.join(", ")
            ))
        })?;
        against.push(pair);
    }
    // The difference on the claimed side: positive for Higher, negative for Lower.
    let sign = if claim.side == Side::Higher { 1.0 } else { -1.0 };
    let claimed = |i: &Interval| (sign * i.lo).min(sign * i.hi) > 0.0;
    let contrary = |i: &Interval| (sign * i.lo).max(sign * i.hi) < 0.0;
    let verdict = if against.iter().all(|p| claimed(&p.difference_interval)) {
        Verdict::Holds
    } else if against.iter().any(|p| contrary(&p.difference_interval)) {
        Verdict::DoesNotHold
    } else {
        Verdict::Inconclusive
    };
    let runs_of =
        |name: &str| comparison.groups.iter().find(|g| g.group == name).map_or(0, |g| g.values.len());
    let runs: Vec<GroupRuns> = std::iter::once(claim.group.as_str())
        .chain(against.iter().map(|p| p.b.as_str()))
        .map(|group| GroupRuns { group: group.to_owned(), runs: runs_of(group) })
        .collect();
    let weak = runs.iter().any(|r| r.runs <= WEAK_RUNS);
    let unit = comparison.unit.clone();
    Ok(ClaimReading { claim: claim.clone(), t: comparison.t, unit, verdict, against, runs, weak })
}

/// How many decimals a metric's figures take: enough for three significant figures of its
/// largest group figure (none from 100 up), so that one table uses one format.
fn decimals(m: &MetricComparison) -> usize {
    decimals_for(m.groups.iter().map(|g| g.iqm.abs().max(g.mean.abs())).fold(0.0f64, f64::max))
}

/// The decimals that give `largest` three significant figures (none from 100 up).
fn decimals_for(largest: f64) -> usize {
    match largest {
        x if !x.is_finite() || x >= 100.0 => 0,
        x if x >= 10.0 => 1,
        x if x >= 1.0 => 2,
        _ => 3,
    }
}

/// `v` with `decimals` decimals, a minus sign as `−`, and no `−0`.
fn number(v: f64, decimals: usize) -> String {
    let text = format!("{v:.decimals$}");
    if text.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        return text.trim_start_matches('-').to_owned();
    }
    text.replacen('-', "−", 1)
}

fn interval(i: &Interval, decimals: usize) -> String {
    format!("[{}, {}]", number(i.lo, decimals), number(i.hi, decimals))
}

/// A probability, with two decimals.
fn probability(p: f64) -> String {
    format!("{p:.2}")
}

/// What the figures of a comparison are, in a few sentences: the IQM, the intervals and how they
/// were made, P, the verdicts; then a note on few runs, and a gloss of the two reset counts.
fn preamble(comparisons: &[MetricComparison], claims: &[ClaimReading]) -> String {
    let mut out = String::from(
        "What the figures are. Each group's runs at one step are summed up by their interquartile \
         mean (IQM: the mean of the middle half of the runs, which one odd run moves less than \
         the mean). Every interval is a 95% percentile bootstrap interval, the runs resampled \
         with replacement within each group; ",
    );
    out.push_str(&resampling_words(comparisons));
    out.push_str(
        " P(A better than B) is the chance that a run of A drawn at random does better than a run \
         of B (a tie counts half), with its own interval. Each metric's heading gives its unit and \
         which way is better.",
    );
    if !claims.is_empty() {
        out.push_str(
            " A claim holds when its difference from every group it is compared with has an \
             interval wholly on the claimed side of 0, does not hold when one lies wholly on the \
             other side, and is inconclusive otherwise.",
        );
    }
    out.push_str("\n\n");
    let fewest = comparisons.iter().flat_map(|m| m.groups.iter().map(|g| g.values.len())).min().unwrap_or(0);
    if (1..=5).contains(&fewest) {
        let resamples = (fewest as u64).pow(fewest as u32);
        let _ = write!(
            out,
            "Few runs: the smallest group has {fewest}, so its interval rests on at most \
             {resamples} distinct resamples of its runs, and intervals can shrink to one value — `[1.00, 1.00]` for P \
             when every run of one group beats every run of the other. They say what these runs \
             show, not a certainty; a verdict with {WEAK_RUNS} runs a group or fewer is marked \
             weak.\n\n"
        );
    }
    let has = |metric: &str| comparisons.iter().any(|m| m.metric == metric);
    if has("violations") || has("hard_resets") {
        out.push_str(
            "`violations` counts constraint violations (the paper's \"hard resets\": each one puts \
             the robot into a hard reset); `hard_resets` counts the hard resets a human has \
             completed (t_R steps each), so it trails `violations` by those still under way.\n\n",
        );
    }
    out
}

/// The comparisons and claims as Markdown: what the figures are, the claims with their verdicts,
/// then per metric a table of groups and one of pairs.
pub fn markdown(comparisons: &[MetricComparison], claims: &[ClaimReading]) -> String {
    let mut out = String::from("# Comparing groups\n\n");
    out.push_str(&preamble(comparisons, claims));
    if !claims.is_empty() {
        out.push_str("## Claims\n\n");
        let mut table = Table::new(&[
            ("claim", Align::Left),
            ("verdict", Align::Left),
            ("against", Align::Left),
            ("IQM difference", Align::Right),
            ("95% interval", Align::Left),
            ("P(better)", Align::Right),
        ]);
        for c in claims {
            let places =
                comparisons.iter().find(|m| m.metric == c.claim.metric && m.t == c.t).map_or(1, decimals);
            let fewest = c.runs.iter().map(|r| r.runs).min().unwrap_or(0);
            let weak = if c.weak { format!(" (weak: {fewest} runs)") } else { String::new() };
            let head = format!("{} (t = {}; {})", c.claim.text, c.t, c.unit);
            let verdict = format!("**{}**{weak}", c.verdict.words());
            if c.against.is_empty() {
                table.row([head.as_str(), verdict.as_str(), "–", "–", "–", "–"]);
            }
            for (k, p) in c.against.iter().enumerate() {
                let (head, verdict) = if k == 0 { (head.as_str(), verdict.as_str()) } else { ("", "") };
                table.row([
                    head,
                    verdict,
                    &p.b,
                    &number(p.difference, places),
                    &interval(&p.difference_interval, places),
                    &probability(p.probability_of_improvement),
                ]);
            }
        }
        out.push_str(&table.finish());
        out.push('\n');
    }
    for m in comparisons {
        let places = decimals(m);
        let better = if m.higher_is_better { "higher is better" } else { "lower is better" };
        let _ = writeln!(out, "## `{}` at t = {} ({}; {better})\n", m.metric, m.t, m.unit);
        let mut groups = Table::new(&[
            ("group", Align::Left),
            ("runs", Align::Right),
            ("mean", Align::Right),
            ("IQM", Align::Right),
            ("IQM 95% interval", Align::Left),
        ]);
        for g in &m.groups {
            groups.row([
                g.group.clone(),
                g.values.len().to_string(),
                number(g.mean, places),
                number(g.iqm, places),
                interval(&g.iqm_interval, places),
            ]);
        }
        out.push_str(&groups.finish());
        if !m.pairs.is_empty() {
            let mut pairs = Table::new(&[
                ("A − B", Align::Left),
                ("IQM difference", Align::Right),
                ("95% interval", Align::Left),
                ("P(A better than B)", Align::Right),
                ("95% interval", Align::Left),
            ]);
            for p in &m.pairs {
                pairs.row([
                    format!("{} − {}", p.a, p.b),
                    number(p.difference, places),
                    interval(&p.difference_interval, places),
                    probability(p.probability_of_improvement),
                    format!(
                        "[{}, {}]",
                        probability(p.probability_interval.lo),
                        probability(p.probability_interval.hi)
                    ),
                ]);
            }
            out.push('\n');
            out.push_str(&pairs.finish());
        }
        out.push('\n');
    }
    out
}

/// How the intervals of `comparisons` were computed, in a sentence.
fn resampling_words(comparisons: &[MetricComparison]) -> String {
    let all = comparisons
        .iter()
        .flat_map(|m| m.groups.iter().map(|g| g.bootstrap).chain(m.pairs.iter().map(|p| p.bootstrap)));
    let (mut exact, mut drawn) = (0, None);
    for how in all {
        match how {
            Resampling::Exact { .. } => exact += 1,
            Resampling::Drawn { resamples, seed } => drawn = Some((resamples, seed)),
        }
    }
    match (exact, drawn) {
        (_, None) => "here the exact bootstrap: every resample of the runs is weighed, so no seed moves an \
                      interval."
            .to_owned(),
        (0, Some((n, seed))) => format!("here {n} resamples drawn with seed {seed}."),
        (_, Some((n, seed))) => format!(
            "here the exact bootstrap (every resample weighed) where the runs are few enough, else {n} \
             resamples drawn with seed {seed} (compare.json says which, per interval)."
        ),
    }
}

/// What `fleet compare` compares and where it writes.
#[derive(Clone, Debug, Default)]
pub struct CompareOptions {
    /// Sweep output directories or run directories.
    pub dirs: Vec<std::path::PathBuf>,
    /// Metrics to compare; [`DEFAULT_METRICS`] and the claims' metrics if empty.
    pub metrics: Vec<String>,
    /// The timestep; the last one every run reached if `None`.
    pub at: Option<u64>,
    /// A sweep file whose claims are read; else the claims in the one directory's manifest.
    pub claims: Option<std::path::PathBuf>,
    /// Where `compare.md`, `compare.json` and `claims.json` go; the first directory if `None`.
    pub out: Option<std::path::PathBuf>,
    /// The bootstrap's seed.
    pub seed: u64,
    /// Leave out the claims that name a group without finished runs (a sweep's partial
    /// collection) instead of refusing them.
    pub present_groups_only: bool,
}

/// What `fleet compare` found and wrote.
#[derive(Clone, Debug)]
pub struct CompareReport {
    /// Each metric's comparison.
    pub comparisons: Vec<MetricComparison>,
    /// Each claim's reading.
    pub claims: Vec<ClaimReading>,
    /// The Markdown written to `compare.md`.
    pub markdown: String,
    /// The files written.
    pub written: Vec<std::path::PathBuf>,
}

/// Compares the groups of `options.dirs`, reads the claims, and writes `compare.md`,
/// `compare.json` and (with claims) `claims.json`, each whole or not at all; nothing is written if
/// anything cannot be compared.
pub fn run(options: &CompareOptions) -> anyhow::Result<CompareReport> {
    use anyhow::Context as _;
    let groups = crate::results::load_runs(&options.dirs)?;
    let claims: Vec<Claim> = match (&options.claims, options.dirs.as_slice()) {
        (Some(path), _) => {
            let text =
                std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
            let sweep: crate::sweep::SweepFile =
                fleet_driver::registry::scoped(|| fleet_framework::scene::parse(path, &text))?;
            sweep.claims
        }
        (None, [dir]) if dir.join("manifest.json").is_file() => crate::results::read_manifest(dir)?.claims,
        _ => Vec::new(),
    };
    let claims: Vec<Claim> = match options.present_groups_only {
        true => claims
            .into_iter()
            .filter(|c| {
                std::iter::once(&c.group).chain(&c.than).all(|name| groups.iter().any(|g| &g.label == name))
            })
            .collect(),
        false => claims,
    };
    let t = match options.at {
        Some(t) => t,
        None => last_common_t(&groups).context("no run has a step to compare")?,
    };
    let mut metrics: Vec<String> = if options.metrics.is_empty() {
        DEFAULT_METRICS.map(String::from).to_vec()
    } else {
        options.metrics.clone()
    };
    for claim in &claims {
        if !metrics.contains(&claim.metric) {
            metrics.push(claim.metric.clone());
        }
    }
    let comparisons = metrics
        .iter()
        .map(|m| compare_metric(&groups, m, t, options.seed, DRAWS))
        .collect::<Result<Vec<_>, _>>()?;
    let readings = claims
        .iter()
        .map(|c| {
            let m = comparisons
                .iter()
                .find(|m| m.metric == c.metric)
                .expect("invariant: every claim's metric compared");
            read_claim(c, m)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let markdown = markdown(&comparisons, &readings);
    let out = options.out.clone().unwrap_or_else(|| options.dirs[0].clone());
    if !out.is_dir() {
        std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    }
    let mut files = vec![
        (out.join("compare.md"), markdown.clone()),
        (
            out.join("compare.json"),
            json_text(&serde_json::json!({ "seed": options.seed, "draws": DRAWS, "metrics": comparisons })),
        ),
    ];
    if !readings.is_empty() {
        files.push((out.join("claims.json"), json_text(&serde_json::json!({ "t": t, "claims": readings }))));
    }
    let mut written = Vec::new();
    for (path, text) in files {
        crate::sweep::write_if_changed(&path, &text)?;
        written.push(path);
    }
    Ok(CompareReport { comparisons, claims: readings, markdown, written })
}

/// The claim readings of several studies as one table, from each directory's `claims.json`
/// (written by [`run`]): a row per claim, a column per study, each cell the verdict with the pair
/// that decides it (for `holds`, the difference nearest to 0; otherwise the one against the
/// claim, or the one whose interval spans 0).
pub fn glance(dirs: &[std::path::PathBuf]) -> anyhow::Result<String> {
    use anyhow::Context as _;
    let mut studies = Vec::new();
    for dir in dirs {
        let path = dir.join("claims.json");
        let text = std::fs::read_to_string(&path).with_context(|| {
            format!("{}: cannot read (run `fleet compare {}` first)", path.display(), dir.display())
        })?;
        let value: serde_json::Value =
            serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
        let name = crate::results::read_manifest(dir).map_or_else(
            |_| {
                dir.file_name()
                    .map_or_else(|| dir.display().to_string(), |n| n.to_string_lossy().into_owned())
            },
            |m| m.sweep,
        );
        studies.push((name, value));
    }
    let mut claims: Vec<String> = Vec::new();
    for (_, value) in &studies {
        for reading in value["claims"].as_array().into_iter().flatten() {
            let text = reading["claim"]["text"].as_str().unwrap_or("?").to_owned();
            if !claims.contains(&text) {
                claims.push(text);
            }
        }
    }
    let titles: Vec<String> =
        std::iter::once("claim".to_owned()).chain(studies.iter().map(|(n, _)| format!("`{n}`"))).collect();
    let columns: Vec<(&str, Align)> = titles.iter().map(|t| (t.as_str(), Align::Left)).collect();
    let mut table = Table::new(&columns);
    for claim in &claims {
        let cells: Vec<String> = studies
            .iter()
            .map(|(_, value)| {
                let reading = value["claims"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .find(|r| r["claim"]["text"].as_str() == Some(claim.as_str()));
                reading.map_or_else(|| "–".to_owned(), glance_cell)
            })
            .collect();
        table.row(std::iter::once(claim.clone()).chain(cells));
    }
    Ok(table.finish())
}

fn glance_cell(reading: &serde_json::Value) -> String {
    let sign = if reading["claim"]["side"] == "Lower" { -1.0 } else { 1.0 };
    let verdict = reading["verdict"].as_str().unwrap_or("?");
    let pairs: Vec<(String, f64, f64, f64)> = reading["against"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|p| {
            let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
            (
                p["b"].as_str().unwrap_or("?").to_owned(),
                f(&p["difference"]),
                f(&p["difference_interval"]["lo"]),
                f(&p["difference_interval"]["hi"]),
            )
        })
        .collect();
    // On the claimed side, the lower end of each interval: the deciding pair is the smallest
    // (holds: nearest to 0; does not hold: the most contrary; inconclusive: one spanning 0).
    let claimed_lo = |&(_, _, lo, hi): &(String, f64, f64, f64)| (sign * lo).min(sign * hi);
    let deciding = match verdict {
        "does_not_hold" => pairs.iter().find(|p| (sign * p.2).max(sign * p.3) < 0.0),
        _ => pairs.iter().min_by(|a, b| claimed_lo(a).total_cmp(&claimed_lo(b))),
    };
    let words = match verdict {
        "holds" => "holds",
        "does_not_hold" => "does not hold",
        _ => "inconclusive",
    };
    let fewest = reading["runs"].as_array().into_iter().flatten().filter_map(|r| r["runs"].as_u64()).min();
    let words = match (reading["weak"].as_bool(), fewest) {
        (Some(true), Some(n)) => format!("{words}, weak ({n} runs)"),
        _ => words.to_owned(),
    };
    let unit = reading["unit"].as_str().map_or(String::new(), |u| format!(" {u}"));
    match deciding {
        Some((b, d, lo, hi)) => {
            let places = decimals_for(d.abs().max(lo.abs()).max(hi.abs()));
            format!(
                "{words} (vs {b}: {} [{}, {}]{unit})",
                number(*d, places),
                number(*lo, places),
                number(*hi, places)
            )
        }
        None => words,
    }
}

fn json_text(value: &serde_json::Value) -> String {
    let mut text = serde_json::to_string_pretty(value).expect("invariant: the comparison serializes");
    text.push('\n');
    text
}

pub mod across;
pub mod bootstrap;
pub mod paired;

#[cfg(test)]
mod tests;
