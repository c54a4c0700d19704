//! `fleet compare` over participants' sessions (folders with `session.json`): for each measure,
//! the paired t-test of the parallel condition against the serial one, the mean difference's
//! 95% interval, the effect size d_z with an approximate 95% interval, and F(1, n − 1) = t² (the
//! repeated-measures ANOVA of one two-level factor, as the paper reports paint removal).
//!
//! Each participant gives one number per condition and measure, from their `rounds.csv`: the
//! time on task and the operator's idle time summed over the condition's rounds, the paint
//! removed averaged over them, the corrections summed.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use super::Interval;
use crate::table::Table;

/// The measures compared, in this order.
pub const MEASURES: [&str; 5] =
    ["time_on_task", "operator_idle", "paint_removed", "corrections", "force_error"];

/// The measures averaged over a condition's rounds (the others are summed).
fn averaged(measure: &str) -> bool {
    matches!(measure, "paint_removed" | "force_error")
}

/// A paired t-test of `b − a` over the participants.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PairedTest {
    /// The measure.
    pub measure: String,
    /// Participants.
    pub n: usize,
    /// The mean of the serial condition.
    pub mean_serial: f64,
    /// The mean of the parallel condition.
    pub mean_parallel: f64,
    /// The mean difference, parallel − serial.
    pub mean_difference: f64,
    /// The differences' standard deviation (n − 1 in the denominator).
    pub sd_difference: f64,
    /// The 95% interval of the mean difference (Student's t, n − 1 degrees of freedom).
    pub interval: Interval,
    /// t = mean difference / (sd / √n); `None` when every difference is the same.
    pub t: Option<f64>,
    /// Degrees of freedom, n − 1.
    pub df: usize,
    /// The two-sided p-value; `None` with `t`.
    pub p: Option<f64>,
    /// F(1, n − 1) = t².
    pub f: Option<f64>,
    /// The effect size d_z = mean difference / sd.
    pub dz: Option<f64>,
    /// An approximate 95% interval of d_z (normal, standard error √(1/n + d_z²/(2n))).
    pub dz_interval: Option<Interval>,
}

/// The paired test of `parallel − serial` (one value of each per participant, in the same order).
pub fn paired(measure: &str, serial: &[f64], parallel: &[f64]) -> anyhow::Result<PairedTest> {
    anyhow::ensure!(
        serial.len() == parallel.len(),
        "{measure}: {} serial values, {} parallel",
        serial.len(),
        parallel.len()
    );
    let n = serial.len();
    anyhow::ensure!(n >= 2, "{measure}: a paired test needs at least 2 participants, found {n}");
    anyhow::ensure!(
        serial.iter().chain(parallel).all(|v| v.is_finite()),
        "{measure}: a value is not a finite number"
    );
    let d: Vec<f64> = parallel.iter().zip(serial).map(|(b, a)| b - a).collect();
    let nf = n as f64;
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let mean_difference = mean(&d);
    let sd = (d.iter().map(|x| (x - mean_difference).powi(2)).sum::<f64>() / (nf - 1.0)).sqrt();
    let df = n - 1;
    let student = StudentsT::new(0.0, 1.0, df as f64).expect("invariant: df ≥ 1");
    let q = student.inverse_cdf(0.975);
    let se = sd / nf.sqrt();
    let interval = Interval { lo: mean_difference - q * se, hi: mean_difference + q * se };
    let (t, p, f, dz, dz_interval) = if sd > 0.0 {
        let t = mean_difference / se;
        let p = (2.0 * student.sf(t.abs())).min(1.0);
        let dz = mean_difference / sd;
        let half = 1.959_963_984_540_054 * (1.0 / nf + dz * dz / (2.0 * nf)).sqrt();
        (Some(t), Some(p), Some(t * t), Some(dz), Some(Interval { lo: dz - half, hi: dz + half }))
    } else {
        (None, None, None, None, None)
    };
    Ok(PairedTest {
        measure: measure.to_owned(),
        n,
        mean_serial: mean(serial),
        mean_parallel: mean(parallel),
        mean_difference,
        sd_difference: sd,
        interval,
        t,
        df,
        p,
        f,
        dz,
        dz_interval,
    })
}

/// One participant's numbers: per measure, (serial, parallel).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Participant {
    /// Their number.
    pub participant: usize,
    /// The folder.
    pub dir: PathBuf,
    /// The conditions in the order they met them.
    pub order: Vec<String>,
    /// Who operated: `person`, or the kind of simulated participant (`good`, `careless`,
    /// `absent`).
    pub operator: String,
    /// One per measure of [`MEASURES`].
    pub values: Vec<Values>,
}

/// A participant's two numbers of one measure.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Values {
    /// The measure.
    pub measure: &'static str,
    /// Under the serial condition.
    pub serial: f64,
    /// Under the parallel condition.
    pub parallel: f64,
}

/// The session folders among `dirs`: each DIR that holds a `session.json`, or the folders in it
/// that do (sorted by name). Empty when none does.
pub fn session_dirs(dirs: &[PathBuf]) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for dir in dirs {
        if dir.join("session.json").is_file() {
            out.push(dir.clone());
        } else if let Ok(entries) = std::fs::read_dir(dir) {
            let mut children: Vec<PathBuf> = entries
                .filter_map(Result::ok)
                .map(|e| e.path())
                .filter(|p| p.join("session.json").is_file())
                .collect();
            children.sort();
            out.extend(children);
        }
    }
    out
}

/// Reads a participant's folder: `session.json` for who and in which order, `rounds.csv` for the
/// numbers.
pub fn read_participant(dir: &Path) -> anyhow::Result<Participant> {
    let path = dir.join("session.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}: cannot read", path.display()))?;
    let session: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let participant = session["participant"]
        .as_u64()
        .with_context(|| format!("{}: no `participant` number", path.display()))?
        as usize;
    let order: Vec<String> = session["order"]
        .as_array()
        .map(|a| a.iter().filter_map(|c| c.as_str().map(str::to_owned)).collect())
        .unwrap_or_default();
    let operator = match (session["operator"].as_str(), session["simulated_participant"].as_str()) {
        (Some("simulated"), Some(kind)) => kind.to_owned(),
        (Some(who), _) => who.to_owned(),
        (None, _) => anyhow::bail!("{}: no `operator`", path.display()),
    };
    let path = dir.join("rounds.csv");
    let mut reader =
        csv::Reader::from_path(&path).with_context(|| format!("{}: cannot read", path.display()))?;
    let header = reader.headers().with_context(|| format!("{}: no header", path.display()))?.clone();
    let column = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .with_context(|| format!("{}: no column `{name}`", path.display()))
    };
    let condition = column("condition")?;
    let columns = MEASURES.iter().map(|m| column(m)).collect::<anyhow::Result<Vec<usize>>>()?;
    // Per condition (serial, parallel), per measure: the sum and the rounds.
    let mut sums = [[0.0f64; MEASURES.len()]; 2];
    let mut rounds = [0usize; 2];
    for (line, record) in reader.records().enumerate() {
        let record = record.with_context(|| format!("{}: line {}", path.display(), line + 2))?;
        let c = match record.get(condition) {
            Some("serial") => 0,
            Some("parallel") => 1,
            other => anyhow::bail!(
                "{}: line {}: condition {other:?}, not serial or parallel",
                path.display(),
                line + 2
            ),
        };
        for (m, &col) in columns.iter().enumerate() {
            let value: f64 = record.get(col).unwrap_or_default().parse().with_context(|| {
                format!("{}: line {}: `{}` is not a number", path.display(), line + 2, MEASURES[m])
            })?;
            sums[c][m] += value;
        }
        rounds[c] += 1;
    }
    anyhow::ensure!(
        rounds.iter().all(|&r| r > 0),
        "{}: the session has {} serial and {} parallel rounds: both conditions are needed",
        path.display(),
        rounds[0],
        rounds[1]
    );
    let value = |c: usize, m: usize| {
        if averaged(MEASURES[m]) { sums[c][m] / rounds[c] as f64 } else { sums[c][m] }
    };
    let values = (0..MEASURES.len())
        .map(|m| Values { measure: MEASURES[m], serial: value(0, m), parallel: value(1, m) })
        .collect();
    Ok(Participant { participant, dir: dir.to_owned(), order, operator, values })
}

/// The paired report over sessions: per operator, the test of parallel − serial; with sessions of
/// more than one operator, the operators against each other.
#[derive(Clone, Debug, Serialize)]
pub struct StudyReport {
    /// Each operator's sessions and tests, in the order first met among the sorted folders
    /// (`person`, `good`, `careless`, `absent`).
    pub operators: Vec<OperatorReport>,
    /// With more than one operator: each pair's difference per measure, paired by participant.
    pub between: Vec<BetweenTest>,
}

/// One operator's sessions.
#[derive(Clone, Debug, Serialize)]
pub struct OperatorReport {
    /// Who operated.
    pub operator: String,
    /// The participants, by number.
    pub participants: Vec<Participant>,
    /// One test of parallel − serial per measure.
    pub tests: Vec<PairedTest>,
}

/// Operator `b` against operator `a` on one measure: each participant's mean over the two
/// conditions, paired by participant (the same workpieces, order and conditions), `b − a`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BetweenTest {
    /// The first operator.
    pub a: String,
    /// The second operator.
    pub b: String,
    /// The test: its `mean_serial` is `a`'s mean, its `mean_parallel` `b`'s, the difference
    /// `b − a`.
    pub test: PairedTest,
}

/// The order operators are shown in.
fn operator_rank(operator: &str) -> usize {
    ["person", "good", "careless", "absent"].iter().position(|o| *o == operator).unwrap_or(4)
}

/// Reads the sessions and tests each measure.
pub fn report(dirs: &[PathBuf]) -> anyhow::Result<StudyReport> {
    let all = dirs.iter().map(|d| read_participant(d)).collect::<anyhow::Result<Vec<_>>>()?;
    let mut names: Vec<String> = Vec::new();
    for p in &all {
        if !names.contains(&p.operator) {
            names.push(p.operator.clone());
        }
    }
    names.sort_by_key(|n| (operator_rank(n), n.clone()));
    let mut operators = Vec::new();
    for name in names {
        let mut participants: Vec<Participant> = all.iter().filter(|p| p.operator == name).cloned().collect();
        participants.sort_by_key(|p| p.participant);
        for pair in participants.windows(2) {
            anyhow::ensure!(
                pair[0].participant != pair[1].participant,
                "participant {} appears twice: {} and {}",
                pair[0].participant,
                pair[0].dir.display(),
                pair[1].dir.display()
            );
        }
        let tests = MEASURES
            .iter()
            .enumerate()
            .map(|(m, measure)| {
                let serial: Vec<f64> = participants.iter().map(|p| p.values[m].serial).collect();
                let parallel: Vec<f64> = participants.iter().map(|p| p.values[m].parallel).collect();
                paired(measure, &serial, &parallel)
                    .with_context(|| format!("the sessions operated by `{name}`"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        operators.push(OperatorReport { operator: name, participants, tests });
    }
    let mut between = Vec::new();
    for (i, a) in operators.iter().enumerate() {
        for b in &operators[i + 1..] {
            let both: Vec<(&Participant, &Participant)> = a
                .participants
                .iter()
                .filter_map(|p| {
                    b.participants.iter().find(|q| q.participant == p.participant).map(|q| (p, q))
                })
                .collect();
            if both.len() < 2 {
                continue;
            }
            for (m, measure) in MEASURES.iter().enumerate() {
                let mean = |p: &Participant| (p.values[m].serial + p.values[m].parallel) / 2.0;
                let av: Vec<f64> = both.iter().map(|(p, _)| mean(p)).collect();
                let bv: Vec<f64> = both.iter().map(|(_, q)| mean(q)).collect();
                let test = paired(measure, &av, &bv)?;
                between.push(BetweenTest { a: a.operator.clone(), b: b.operator.clone(), test });
            }
        }
    }
    Ok(StudyReport { operators, between })
}

/// Which way a measure is better, in words.
fn better(measure: &str) -> &'static str {
    match measure {
        "time_on_task" | "operator_idle" => "lower is better",
        "paint_removed" => "higher is better",
        "force_error" => "lower is closer to the demonstrator",
        _ => "neither way is better by itself",
    }
}

/// The decimals that show a test's figures: three significant figures of the largest mean, and
/// more where an end of the interval would otherwise print as 0 without being 0.
fn places(t: &PairedTest) -> usize {
    let largest = t.mean_serial.abs().max(t.mean_parallel.abs()).max(t.mean_difference.abs());
    let base = super::decimals_for(largest);
    let shows = |v: f64, d: usize| {
        v == 0.0 || format!("{:.d$}", v.abs()).chars().any(|c| c.is_ascii_digit() && c != '0')
    };
    (base..=6)
        .find(|&d| shows(t.interval.lo, d) && shows(t.interval.hi, d) && shows(t.mean_difference, d))
        .unwrap_or(6)
}

/// The report as Markdown.
pub fn markdown(report: &StudyReport) -> String {
    let mut md = String::new();
    let several = report.operators.len() > 1;
    if several {
        let names: Vec<&str> = report.operators.iter().map(|o| o.operator.as_str()).collect();
        let _ = writeln!(md, "# Sessions by operator: {}\n", names.join(", "));
        let _ = writeln!(
            md,
            "The same participants' sessions under each operator (the same workpieces, conditions and order for a \
participant number). Operators compared first, then each one's paired test of parallel − serial.\n"
        );
        between_table(&mut md, &report.between);
    }
    for operator in &report.operators {
        let n = operator.participants.len();
        let serial_first =
            operator.participants.iter().filter(|p| p.order.first().is_some_and(|c| c == "serial")).count();
        let heading = if several { "##" } else { "#" };
        let by = if several { format!(" — operator `{}`", operator.operator) } else { String::new() };
        let _ = writeln!(
            md,
            "{heading} Paired comparison: parallel (scheduled) − serial{by}\n\n{n} participants ({serial_first} serial first, {} parallel first).\n",
            n - serial_first
        );
        if !several {
            let _ = writeln!(
                md,
                "Each measure's mean per condition over the participants, and the paired test of parallel − serial: \
the mean difference with its 95% t interval, the t statistic, its two-sided p, the same as an F, and the effect \
size d_z (the mean difference over the differences' standard deviation). A difference whose interval excludes \
0 is significant at 5% (then p < 0.05); figures are shown with enough decimals that an interval's ends are \
not rounded to 0.\n"
            );
        }
        condition_table(&mut md, &operator.tests);
    }
    let _ = writeln!(
        md,
        "Times in seconds, summed over a condition's rounds; paint removed (a share of the workpiece) and the force \
error (the tool's mean deviation from the demonstrator's force at the same place, in N: the paint force over \
paint, the clean force elsewhere) averaged over them; corrections counted. d_z's interval is the normal \
approximation."
    );
    md
}

fn p_text(p: Option<f64>) -> String {
    p.map_or("–".to_owned(), |p| if p < 0.001 { format!("{p:.1e}") } else { format!("{p:.3}") })
}

fn dz_text(t: &PairedTest) -> String {
    match (t.dz, t.dz_interval) {
        (Some(d), Some(i)) => format!("{d:.2} [{:.2}, {:.2}]", i.lo, i.hi),
        _ => "–".to_owned(),
    }
}

fn num(x: Option<f64>, digits: usize) -> String {
    x.map_or("–".to_owned(), |v| format!("{v:.digits$}"))
}

/// The paired tests of parallel − serial, a row per measure.
fn condition_table(md: &mut String, tests: &[PairedTest]) {
    let mut table = Table::tight(&[
        "measure",
        "which way",
        "serial",
        "parallel",
        "difference [95% CI]",
        "t(df)",
        "p",
        "F(1, df)",
        "d_z [≈95% CI]",
    ]);
    for t in tests {
        let d = places(t);
        table.row([
            t.measure.clone(),
            better(&t.measure).to_owned(),
            format!("{:.d$}", t.mean_serial),
            format!("{:.d$}", t.mean_parallel),
            format!("{:.d$} [{:.d$}, {:.d$}]", t.mean_difference, t.interval.lo, t.interval.hi),
            format!("{}({})", num(t.t, 2), t.df),
            p_text(t.p),
            num(t.f, 2),
            dz_text(t),
        ]);
    }
    md.push_str(&table.finish());
    let _ = writeln!(md);
}

/// The operators against each other, a row per measure and pair.
fn between_table(md: &mut String, between: &[BetweenTest]) {
    let _ = writeln!(
        md,
        "Each participant's value is their mean over the two conditions; each pair of operators is compared on the \
participants both have, B − A with its 95% t interval (paired by participant), t, two-sided p and d_z. An \
interval that excludes 0 separates the two operators at 5%.\n"
    );
    let mut table = Table::tight(&[
        "measure",
        "which way",
        "A",
        "B",
        "mean A",
        "mean B",
        "B − A [95% CI]",
        "t(df)",
        "p",
        "d_z [≈95% CI]",
    ]);
    for b in between {
        let t = &b.test;
        let d = places(t);
        table.row([
            t.measure.clone(),
            better(&t.measure).to_owned(),
            b.a.to_string(),
            b.b.to_string(),
            format!("{:.d$}", t.mean_serial),
            format!("{:.d$}", t.mean_parallel),
            format!("{:.d$} [{:.d$}, {:.d$}]", t.mean_difference, t.interval.lo, t.interval.hi),
            format!("{}({})", num(t.t, 2), t.df),
            p_text(t.p),
            dz_text(t),
        ]);
    }
    md.push_str(&table.finish());
    let _ = writeln!(md);
}

/// Where `study.md` and `study.json` go without `--out`: the one folder of sessions given, else
/// the folder that holds the first session.
pub fn default_out(dirs: &[PathBuf]) -> PathBuf {
    let sessions = session_dirs(dirs);
    match (dirs, sessions.first()) {
        ([one], _) if !one.join("session.json").is_file() => one.clone(),
        (_, Some(first)) => first.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf),
        _ => PathBuf::from("."),
    }
}

/// `fleet compare` over sessions: reads every session among `dirs` ([`session_dirs`]), writes
/// `study.md` and `study.json` into `out` (default: [`default_out`]), each whole or not at all; returns the files and the
/// Markdown.
pub fn run(dirs: &[PathBuf], out: Option<PathBuf>) -> anyhow::Result<(Vec<PathBuf>, String)> {
    let sessions = session_dirs(dirs);
    for dir in dirs {
        anyhow::ensure!(
            sessions.iter().any(|s| s == dir || s.parent() == Some(dir.as_path())),
            "{}: not a participant's session (no session.json in it or in its folders), while other DIRs are",
            dir.display()
        );
    }
    let report = report(&sessions)?;
    let markdown = markdown(&report);
    let out = out.unwrap_or_else(|| default_out(dirs));
    std::fs::create_dir_all(&out).with_context(|| format!("{}: cannot create", out.display()))?;
    let json = serde_json::to_string_pretty(&report).expect("invariant: the report serializes") + "\n";
    let files = [(out.join("study.md"), markdown.clone()), (out.join("study.json"), json)];
    for (path, text) in &files {
        crate::sweep::write_if_changed(path, text)?;
    }
    Ok((files.into_iter().map(|(p, _)| p).collect(), markdown))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small difference whose interval excludes 0 is not printed as `[0.000, …]`, and each
    /// measure says which way is better.
    #[test]
    fn an_interval_that_excludes_zero_does_not_print_a_zero_end_and_each_measure_has_its_direction() {
        let serial = [0.81, 0.82, 0.80, 0.83, 0.82];
        let parallel = [0.8104, 0.8212, 0.8015, 0.8302, 0.8221];
        let test = paired("paint_removed", &serial, &parallel).expect("a test");
        assert!(test.interval.lo > 0.0 && test.interval.lo < 0.0005, "{:?}", test.interval);
        let md = markdown(&StudyReport {
            operators: vec![OperatorReport {
                operator: "good".into(),
                participants: Vec::new(),
                tests: vec![test],
            }],
            between: Vec::new(),
        });
        let row = md.lines().find(|l| l.starts_with("| paint_removed |")).expect("a row");
        assert!(row.contains("| higher is better |"), "{row}");
        let interval = row.split('[').nth(1).expect("an interval");
        assert!(!interval.starts_with("0.000,") && !interval.starts_with("0.0000,"), "{row}");
        assert!(md.contains("excludes 0 is significant at 5% (then p < 0.05)"), "{md}");
        assert_eq!(better("time_on_task"), "lower is better");
    }

    #[test]
    fn the_t_quantiles_and_a_hand_computed_test() {
        let q = |df: f64| StudentsT::new(0.0, 1.0, df).expect("a value").inverse_cdf(0.975);
        assert!((q(9.0) - 2.262_157).abs() < 1e-5, "{}", q(9.0));
        assert!((q(1.0) - 12.706_205).abs() < 1e-5, "{}", q(1.0));
        // Differences 1, 2, 3, 4: mean 2.5, sd √(5/3), t = 2.5 / (√(5/3)/2) = 3.873, df 3.
        let t = paired("x", &[0.0, 0.0, 0.0, 0.0], &[1.0, 2.0, 3.0, 4.0]).expect("a value");
        let sd = (5.0f64 / 3.0).sqrt();
        assert!((t.sd_difference - sd).abs() < 1e-12);
        assert!((t.t.expect("a value") - 2.5 / (sd / 2.0)).abs() < 1e-12);
        assert!((t.f.expect("a value") - t.t.expect("a value").powi(2)).abs() < 1e-9);
        assert!((t.dz.expect("a value") - 2.5 / sd).abs() < 1e-12);
        // Two-sided p for t = 3.873 at df 3 (R: 2 * pt(-3.873, 3) = 0.03047).
        assert!((t.p.expect("a value") - 0.03047).abs() < 1e-4, "{}", t.p.expect("a value"));
        let half = q(3.0) * sd / 2.0;
        assert!((t.interval.lo - (2.5 - half)).abs() < 1e-12 && (t.interval.hi - (2.5 + half)).abs() < 1e-12);
    }

    #[test]
    fn the_papers_t_of_25_75_is_far_below_0_001_and_equal_differences_have_no_t() {
        let student = StudentsT::new(0.0, 1.0, 9.0).expect("a value");
        let p = 2.0 * student.sf(25.75);
        assert!(p > 0.0 && p < 1e-8, "{p}");
        let same = paired("x", &[1.0, 2.0, 3.0], &[2.0, 3.0, 4.0]).expect("a value");
        assert_eq!((same.mean_difference, same.t, same.p), (1.0, None, None));
        assert!(paired("x", &[1.0], &[2.0]).is_err(), "one participant");
        assert!(paired("x", &[1.0, f64::NAN], &[2.0, 3.0]).is_err());
    }
}
