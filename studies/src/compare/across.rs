//! `fleet compare DIR... --across`: one verdict over several studies, each a task, in the manner
//! of Agarwal et al. (NeurIPS 2021, rliable).
//!
//! **Normalization.** Raw scores of different tasks are not comparable (navigation completions,
//! block pushes, seconds of balance), so each run's value of the metric at its study's last
//! common step is mapped to `(x − zero) / (one − zero)`, with `one` the mean of the task's best
//! group and `zero` the mean of its worst: each task spans the range between the methods compared
//! on it, whatever its unit. Not Behavior Cloning as 0: it is not the floor everywhere (it
//! succeeds most in some tasks, and has no ROHE), and a supervisor's own rate is not measured for
//! every task. "Best" and "worst" follow the metric's direction, so a normalized score is always
//! higher-is-better; the scores depend on which groups a task compares, so compare studies with
//! the same groups.
//!
//! **Aggregates**, per group over every run of every task: the IQM of the normalized scores, with
//! a 95% stratified bootstrap interval (each task's runs resampled within the task, with
//! replacement, as many as it has); for every pair of groups the probability of improvement —
//! the mean over tasks of P(a run of A scores above a run of B), ties half — with its stratified
//! interval; and performance profiles: the share of a group's runs whose normalized score
//! exceeds τ, for τ over the range of the scores. [`DRAWS`] resamples from the stream of the seed.

use rand::Rng;
use serde::Serialize;

use super::bootstrap::percentile_interval;
use super::{DRAWS, Interval, higher_is_better, iqm, last_common_t, probability_of_improvement};
use crate::aggregate::{Group, metric_index};
use crate::table::{Align, Table};

/// One task's normalization and its groups' normalized runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TaskScores {
    /// The study (its sweep's name or directory).
    pub task: String,
    /// The step compared.
    pub t: u64,
    /// The value that maps to 0, and where it comes from.
    pub zero: f64,
    /// The group whose mean is 0: the worst.
    pub zero_group: String,
    /// The value that maps to 1: the best group's mean.
    pub one: f64,
    /// The best group.
    pub one_group: String,
    /// Each group's normalized runs.
    pub groups: Vec<(String, Vec<f64>)>,
}

/// A group over every task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AcrossGroup {
    /// The group.
    pub group: String,
    /// Tasks it has runs in.
    pub tasks: usize,
    /// Its runs over all of them.
    pub runs: usize,
    /// The IQM of its normalized scores.
    pub iqm: f64,
    /// Its 95% stratified bootstrap interval.
    pub iqm_interval: Interval,
}

/// Two groups over the tasks both have.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct AcrossPair {
    /// The first group.
    pub a: String,
    /// The second.
    pub b: String,
    /// Tasks both have runs in.
    pub tasks: usize,
    /// The mean over those tasks of P(a run of A beats one of B).
    pub probability_of_improvement: f64,
    /// Its 95% stratified bootstrap interval.
    pub probability_interval: Interval,
}

/// A performance profile: the share of a group's runs above each τ.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Profile {
    /// The group.
    pub group: String,
    /// (τ, share of runs with a normalized score above τ).
    pub points: Vec<(f64, f64)>,
}

/// The verdict across tasks on one metric.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Across {
    /// The metric.
    pub metric: String,
    /// How the scores were normalized, in words.
    pub normalization: String,
    /// Each task.
    pub tasks: Vec<TaskScores>,
    /// Each group.
    pub groups: Vec<AcrossGroup>,
    /// Each pair of groups with a task in common.
    pub pairs: Vec<AcrossPair>,
    /// Each group's performance profile.
    pub profiles: Vec<Profile>,
    /// The bootstrap: draws and seed.
    pub draws: usize,
    /// Its seed.
    pub seed: u64,
}

/// What cannot be compared across tasks.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AcrossError {
    /// The metric is not a column of `metrics.csv`.
    #[error("no metric `{0}` (the columns of metrics.csv: {list})", list = crate::aggregate::METRICS.join(", "))]
    Metric(String),
    /// A task cannot be normalized.
    #[error("task `{task}`: {message}")]
    Task {
        /// The task.
        task: String,
        /// Why.
        message: String,
    },
    /// Fewer than two tasks.
    #[error("--across needs at least two studies (tasks), got {0}")]
    Tasks(usize),
}

fn mean(x: &[f64]) -> f64 {
    x.iter().sum::<f64>() / x.len() as f64
}

/// Normalizes one task's groups on `metric` (see the module's documentation).
pub fn normalize(task: &str, groups: &[Group], metric: &str) -> Result<TaskScores, AcrossError> {
    let j = metric_index(metric).ok_or_else(|| AcrossError::Metric(metric.to_owned()))?;
    let error = |message: String| AcrossError::Task { task: task.to_owned(), message };
    let t = last_common_t(groups).ok_or_else(|| error("no run has a step".into()))?;
    let higher = higher_is_better(metric);
    let mut raw: Vec<(String, Vec<f64>, bool)> = Vec::new();
    for g in groups {
        if g.runs.is_empty() || (metric == "rohe" && g.behavior_cloning) {
            continue;
        }
        let values: Option<Vec<f64>> =
            g.runs.iter().map(|r| r.t.iter().position(|&s| s == t).and_then(|i| r.rows[i][j])).collect();
        if let Some(values) = values {
            raw.push((g.label.clone(), values, g.behavior_cloning));
        }
    }
    if raw.len() < 2 {
        return Err(error(format!("fewer than two groups with values of `{metric}` at t = {t}")));
    }
    let better = |a: f64, b: f64| if higher { a > b } else { a < b };
    let means: Vec<f64> = raw.iter().map(|(_, v, _)| mean(v)).collect();
    let best = (0..raw.len()).fold(0, |b, k| if better(means[k], means[b]) { k } else { b });
    let worst = (0..raw.len()).fold(0, |w, k| if better(means[w], means[k]) { k } else { w });
    let zero_at = worst;
    let (zero, one) = (means[zero_at], means[best]);
    if one == zero {
        return Err(error(format!(
            "the best group ({}) and the zero ({}) have the same mean {one}: nothing to normalize by",
            raw[best].0, raw[zero_at].0
        )));
    }
    let groups = raw
        .iter()
        .map(|(label, v, _)| (label.clone(), v.iter().map(|x| (x - zero) / (one - zero)).collect()))
        .collect();
    Ok(TaskScores {
        task: task.to_owned(),
        t,
        zero,
        zero_group: raw[zero_at].0.clone(),
        one,
        one_group: raw[best].0.clone(),
        groups,
    })
}

/// The runs of `group` in each task that has it.
fn runs_of<'a>(tasks: &'a [TaskScores], group: &str) -> Vec<&'a [f64]> {
    tasks.iter().filter_map(|t| t.groups.iter().find(|g| g.0 == group).map(|g| g.1.as_slice())).collect()
}

/// One stratified resample: each task's runs drawn with replacement within the task.
fn stratified(strata: &[&[f64]], rng: &mut impl Rng) -> Vec<Vec<f64>> {
    strata
        .iter()
        .map(|runs| (0..runs.len()).map(|_| runs[rng.random_range(0..runs.len())]).collect())
        .collect()
}

/// The IQM of every run of `strata` pooled, with its stratified bootstrap interval.
pub fn pooled_iqm(strata: &[&[f64]], draws: usize, rng: &mut impl Rng) -> (f64, Interval) {
    let all: Vec<f64> = strata.iter().flat_map(|s| s.iter().copied()).collect();
    let values = (0..draws).map(|_| iqm(&stratified(strata, rng).concat())).collect();
    (iqm(&all), percentile_interval(values))
}

/// The mean over paired tasks of P(A beats B), with its stratified bootstrap interval.
pub fn mean_improvement(pairs: &[(&[f64], &[f64])], draws: usize, rng: &mut impl Rng) -> (f64, Interval) {
    let point = mean(&pairs.iter().map(|(a, b)| probability_of_improvement(a, b, true)).collect::<Vec<_>>());
    let (a, b): (Vec<&[f64]>, Vec<&[f64]>) = pairs.iter().copied().unzip();
    let values = (0..draws)
        .map(|_| {
            let (ra, rb) = (stratified(&a, rng), stratified(&b, rng));
            mean(&ra.iter().zip(&rb).map(|(x, y)| probability_of_improvement(x, y, true)).collect::<Vec<_>>())
        })
        .collect();
    (point, percentile_interval(values))
}

/// The verdict across `tasks` (a name and its groups each) on `metric`.
pub fn across(
    tasks: &[(String, Vec<Group>)],
    metric: &str,
    seed: u64,
    draws: usize,
) -> Result<Across, AcrossError> {
    if tasks.len() < 2 {
        return Err(AcrossError::Tasks(tasks.len()));
    }
    let scores =
        tasks.iter().map(|(name, groups)| normalize(name, groups, metric)).collect::<Result<Vec<_>, _>>()?;
    let mut labels: Vec<String> = Vec::new();
    for task in &scores {
        for (label, _) in &task.groups {
            if !labels.contains(label) {
                labels.push(label.clone());
            }
        }
    }
    let groups = labels
        .iter()
        .map(|label| {
            let strata = runs_of(&scores, label);
            let mut rng = fleet_framework::rng::stream(seed, &format!("across/{metric}/{label}"));
            let (iqm, iqm_interval) = pooled_iqm(&strata, draws, &mut rng);
            AcrossGroup {
                group: label.clone(),
                tasks: strata.len(),
                runs: strata.iter().map(|s| s.len()).sum(),
                iqm,
                iqm_interval,
            }
        })
        .collect();
    let mut pairs = Vec::new();
    for (i, a) in labels.iter().enumerate() {
        for b in &labels[i + 1..] {
            let both: Vec<(&[f64], &[f64])> = scores
                .iter()
                .filter_map(|t| {
                    let find = |l: &str| t.groups.iter().find(|g| g.0 == l).map(|g| g.1.as_slice());
                    Some((find(a)?, find(b)?))
                })
                .collect();
            if both.is_empty() {
                continue;
            }
            let mut rng = fleet_framework::rng::stream(seed, &format!("across/{metric}/{a}/{b}"));
            let (p, interval) = mean_improvement(&both, draws, &mut rng);
            pairs.push(AcrossPair {
                a: a.clone(),
                b: b.clone(),
                tasks: both.len(),
                probability_of_improvement: p,
                probability_interval: interval,
            });
        }
    }
    let all: Vec<f64> =
        scores.iter().flat_map(|t| t.groups.iter().flat_map(|g| g.1.iter().copied())).collect();
    let (lo, hi) = all.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    let taus: Vec<f64> =
        (0..=50).map(|k| if k == 50 { hi } else { lo + (hi - lo) * f64::from(k) / 50.0 }).collect();
    let profiles = labels
        .iter()
        .map(|label| {
            let runs: Vec<f64> = runs_of(&scores, label).concat();
            let points = taus
                .iter()
                .map(|&tau| (tau, runs.iter().filter(|&&x| x > tau).count() as f64 / runs.len() as f64))
                .collect();
            Profile { group: label.clone(), points }
        })
        .collect();
    let normalization = format!(
        "per task, (x − zero) / (one − zero) on `{metric}` at the task's last common step: one = the mean of its best group, zero = the mean of its worst group{}",
        if higher_is_better(metric) { "" } else { "; lower raw values are better, so the score is reversed" }
    );
    Ok(Across {
        metric: metric.to_owned(),
        normalization,
        tasks: scores,
        groups,
        pairs,
        profiles,
        draws,
        seed,
    })
}

/// Reads each of `dirs` as one task (its groups as `fleet compare DIR` reads them), compares
/// them on each of `metrics` and writes `across.md`, `across.json` and (with the `plot` feature)
/// the performance profiles `across.svg` and `across.png` into `out`.
pub fn run(
    dirs: &[std::path::PathBuf],
    metrics: &[String],
    seed: u64,
    out: &std::path::Path,
) -> anyhow::Result<(Vec<Across>, String, Vec<std::path::PathBuf>)> {
    use anyhow::Context as _;
    let mut tasks = Vec::new();
    for dir in dirs {
        let groups = crate::results::load_runs(std::slice::from_ref(dir))?;
        let name = crate::results::read_manifest(dir).map_or_else(|_| dir.display().to_string(), |m| m.sweep);
        tasks.push((name, groups));
    }
    let results = metrics.iter().map(|m| across(&tasks, m, seed, DRAWS)).collect::<Result<Vec<_>, _>>()?;
    let text: String = results.iter().map(markdown).collect::<Vec<_>>().join("\n");
    std::fs::create_dir_all(out).with_context(|| format!("{}: cannot create", out.display()))?;
    let mut written = Vec::new();
    let md = out.join("across.md");
    crate::sweep::write_if_changed(&md, &text)?;
    written.push(md);
    let json = out.join("across.json");
    crate::sweep::write_if_changed(&json, &super::json_text(&serde_json::json!({ "across": results })))?;
    written.push(json);
    #[cfg(feature = "plot")]
    written.extend(profiles_picture(&results, &out.join("across"))?);
    Ok((results, text, written))
}

/// The performance profiles of `results`, a panel per metric, as SVG and PNG.
#[cfg(feature = "plot")]
fn profiles_picture(results: &[Across], out: &std::path::Path) -> anyhow::Result<Vec<std::path::PathBuf>> {
    use crate::plot::{COLORS, FONT, output_paths, register_font};
    use plotters::prelude::*;
    fn figure<DB: DrawingBackend>(
        root: DrawingArea<DB, plotters::coord::Shift>,
        results: &[Across],
    ) -> Result<(), String> {
        let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let areas = root.split_evenly((1, results.len().max(1)));
        for (area, a) in areas.iter().zip(results) {
            let (lo, hi) = a
                .profiles
                .iter()
                .flat_map(|p| p.points.iter().map(|q| q.0))
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), x| (l.min(x), h.max(x)));
            let (lo, hi) = if lo < hi { (lo, hi) } else { (lo - 0.5, lo + 0.5) };
            let mut chart = ChartBuilder::on(area)
                .margin(14)
                .caption(format!("`{}` across {} tasks", a.metric, a.tasks.len()), (FONT, 18))
                .x_label_area_size(40)
                .y_label_area_size(56)
                .build_cartesian_2d(lo..hi, 0f64..1f64)
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("normalized score τ (per task: 0 = its worst group, 1 = its best)")
                .y_desc("share of runs with score > τ")
                .label_style((FONT, 13))
                .axis_desc_style((FONT, 13))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(e)?;
            for (k, p) in a.profiles.iter().enumerate() {
                let color = COLORS[k % COLORS.len()];
                chart
                    .draw_series(LineSeries::new(p.points.clone(), color.stroke_width(2)))
                    .map_err(e)?
                    .label(p.group.clone())
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3)));
            }
            chart
                .configure_series_labels()
                .label_font((FONT, 14))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(e)?;
        }
        root.present().map_err(e)
    }
    let [svg, png] = output_paths(out);
    register_font().map_err(|e| anyhow::anyhow!("{}: {e}", svg.display()))?;
    let size = (620 * results.len().max(1) as u32, 520);
    figure(SVGBackend::new(&svg, size).into_drawing_area(), results)
        .map_err(|e| anyhow::anyhow!("{}: {e}", svg.display()))?;
    figure(BitMapBackend::new(&png, size).into_drawing_area(), results)
        .map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
    Ok(vec![svg, png])
}

/// The verdict as Markdown.
pub fn markdown(a: &Across) -> String {
    use std::fmt::Write as _;
    let mut out = format!(
        "### Across {} tasks on `{}` (normalized per task: 0 = its worst group, 1 = its best)\n\n",
        a.tasks.len(),
        a.metric
    );
    let mut tasks = Table::new(&[
        ("task", Align::Left),
        ("t", Align::Right),
        ("0 (worst group)", Align::Left),
        ("1 (best group)", Align::Left),
    ]);
    for t in &a.tasks {
        let places = super::decimals_for(t.zero.abs().max(t.one.abs()));
        tasks.row([
            t.task.clone(),
            t.t.to_string(),
            format!("{} ({})", super::number(t.zero, places), t.zero_group),
            format!("{} ({})", super::number(t.one, places), t.one_group),
        ]);
    }
    out.push_str(&tasks.finish());
    let mut groups = Table::new(&[
        ("group", Align::Left),
        ("tasks", Align::Right),
        ("runs", Align::Right),
        ("IQM", Align::Right),
        ("95% interval (stratified)", Align::Left),
    ]);
    for g in &a.groups {
        groups.row([
            g.group.clone(),
            g.tasks.to_string(),
            g.runs.to_string(),
            format!("{:.3}", g.iqm),
            format!("[{:.3}, {:.3}]", g.iqm_interval.lo, g.iqm_interval.hi),
        ]);
    }
    out.push('\n');
    out.push_str(&groups.finish());
    let mut pairs = Table::new(&[
        ("A − B", Align::Left),
        ("tasks", Align::Right),
        ("P(A better than B)", Align::Right),
        ("95% interval", Align::Left),
    ]);
    for p in &a.pairs {
        pairs.row([
            format!("{} − {}", p.a, p.b),
            p.tasks.to_string(),
            format!("{:.2}", p.probability_of_improvement),
            format!("[{:.2}, {:.2}]", p.probability_interval.lo, p.probability_interval.hi),
        ]);
    }
    out.push('\n');
    out.push_str(&pairs.finish());
    let _ = writeln!(
        out,
        "\nNormalization: {}. Intervals: {} stratified resamples drawn with seed {}.",
        a.normalization, a.draws, a.seed
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregate::{COUNT, RunSeries};

    fn group(label: &str, values: &[f64], bc: bool) -> Group {
        let j = metric_index("successes").expect("a metric");
        let runs = values
            .iter()
            .map(|&v| {
                let mut row = [Some(0.0); COUNT];
                row[j] = Some(v);
                RunSeries { t: vec![5], rows: vec![row] }
            })
            .collect();
        Group { label: label.into(), runs, behavior_cloning: bc, success_unit: None }
    }

    /// Two tasks on different scales: on the first C.U.R. is best (mean 100), Random 50, BC 0;
    /// on the second Random is best (mean 2,000), C.U.R. 1,500, BC 1,000.
    fn two_tasks() -> Vec<(String, Vec<Group>)> {
        vec![
            (
                "nav".into(),
                vec![
                    group("C.U.R.", &[90.0, 100.0, 110.0], false),
                    group("Random", &[40.0, 50.0, 60.0], false),
                    group("BC", &[0.0, 0.0, 0.0], true),
                ],
            ),
            (
                "push".into(),
                vec![
                    group("C.U.R.", &[1400.0, 1500.0, 1600.0], false),
                    group("Random", &[2000.0, 2000.0, 2000.0], false),
                    group("BC", &[900.0, 1000.0, 1100.0], true),
                ],
            ),
        ]
    }

    #[test]
    fn each_task_is_normalized_by_its_worst_and_its_best_group() {
        let tasks = two_tasks();
        let nav = normalize("nav", &tasks[0].1, "successes").expect("normalized");
        assert_eq!(
            (nav.zero, nav.one, nav.zero_group.as_str(), nav.one_group.as_str()),
            (0.0, 100.0, "BC", "C.U.R.")
        );
        assert_eq!(nav.groups[0].1, [0.9, 1.0, 1.1]);
        let push = normalize("push", &tasks[1].1, "successes").expect("normalized");
        assert_eq!(push.groups[0].1, [0.4, 0.5, 0.6]);
        assert_eq!(push.groups[2].1, [-0.1, 0.0, 0.1]);
        // Without Behavior Cloning, Random is the worst group, its mean 0; a cost is reversed.
        let no_bc = normalize("nav", &tasks[0].1[..2], "successes").expect("normalized");
        assert_eq!((no_bc.zero_group.as_str(), no_bc.groups[1].1.clone()), ("Random", vec![-0.2, 0.0, 0.2]));
        // Behavior Cloning the best: it is 1, and the worst group 0.
        let bc_best = [group("A", &[1.0, 2.0], false), group("BC", &[5.0, 5.0], true)];
        let n = normalize("t", &bc_best, "successes").expect("normalized");
        assert_eq!((n.zero_group.as_str(), n.one_group.as_str()), ("A", "BC"));
        assert_eq!(n.groups[1].1, [1.0, 1.0]);
        let costs = [group("A", &[1.0, 1.0], false), group("B", &[3.0, 3.0], false)];
        let mut costs = costs.to_vec();
        let j = metric_index("violations").expect("metric");
        let k = metric_index("successes").expect("metric");
        for g in &mut costs {
            for r in &mut g.runs {
                r.rows[0][j] = r.rows[0][k];
            }
        }
        let v = normalize("t", &costs, "violations").expect("normalized");
        assert_eq!(
            (v.one_group.as_str(), v.groups[0].1.clone(), v.groups[1].1.clone()),
            ("A", vec![1.0, 1.0], vec![0.0, 0.0])
        );
        let e = normalize("t", &[group("A", &[1.0], false), group("B", &[1.0], false)], "successes")
            .expect_err("flat");
        assert!(e.to_string().contains("nothing to normalize by"), "{e}");
    }

    #[test]
    fn the_pooled_iqm_and_its_stratified_interval_resample_within_each_task() {
        let v = across(&two_tasks(), "successes", 1, DRAWS).expect("across");
        let cur = v.groups.iter().find(|g| g.group == "C.U.R.").expect("C.U.R.");
        // C.U.R.'s six scores 0.4, 0.5, 0.6, 0.9, 1.0, 1.1: the IQM drops one from each end.
        assert!((cur.iqm - 0.75).abs() < 1e-12, "{cur:?}");
        assert_eq!((cur.tasks, cur.runs), (2, 6));
        // Every stratified resample keeps three runs from each task, so its IQM lies between
        // those of the most extreme resamples: (0.4, 0.4, 0.4, 0.9, 0.9, 0.9) → 0.65 and
        // (0.6, 0.6, 0.6, 1.1, 1.1, 1.1) → 0.85; a resample mixing the tasks' runs freely could
        // reach 0.4 or 1.1.
        assert!(0.65 - 1e-12 <= cur.iqm_interval.lo && cur.iqm_interval.hi <= 0.85 + 1e-12, "{cur:?}");
        assert!(cur.iqm_interval.lo < cur.iqm && cur.iqm < cur.iqm_interval.hi);
        // P(C.U.R. > Random): 1 on the first task, 0 on the second: ½, whatever the resample.
        let pair = v.pairs.iter().find(|p| p.a == "C.U.R." && p.b == "Random").expect("pair");
        assert_eq!(
            (pair.probability_of_improvement, pair.probability_interval),
            (0.5, Interval { lo: 0.5, hi: 0.5 })
        );
        // Profiles fall from 1 to 0 over the scores' range.
        // The scores run from −0.1 (Behavior Cloning's lowest) to 1.1 (C.U.R.'s highest).
        assert_eq!(v.profiles[0].points.first(), Some(&(-0.1, 1.0)));
        assert_eq!(v.profiles[2].points.first().map(|p| p.1), Some(5.0 / 6.0), "all but BC's −0.1 above it");
        assert_eq!(v.profiles[0].points.last(), Some(&(1.1, 0.0)));
        assert_eq!(across(&two_tasks(), "successes", 1, DRAWS), Ok(v), "seeded");
        assert_eq!(across(&two_tasks()[..1], "successes", 1, DRAWS), Err(AcrossError::Tasks(1)));
    }
}
