//! Mean and standard deviation of runs' metrics over seeds, per group and timestep.
//!
//! Pure functions over parsed `metrics.csv` files: [`RunSeries::parse`] reads one run,
//! [`aggregate`] combines a group's runs, and [`aggregate_csv`] and [`summary_markdown`] write
//! what `fleet sweep` leaves in `aggregate.csv` and `summary.md`.
//!
//! The spread is the **sample** standard deviation (divisor n − 1): the seeds of a group are a
//! sample of the runs a method could give, and the figures estimate that spread; with three seeds
//! the population formula (divisor n) would understate it by a fifth. With a single run the spread
//! is unknown and left empty, not written as 0.

use std::fmt::Write as _;

use crate::table::{Align, Table};

/// The columns of `metrics.csv`, as the run writes them (`t` first).
const COLUMNS: [&str; COUNT + 1] = fleet_framework::FleetMetrics::CSV_COLUMNS;

/// The metrics of `metrics.csv` after `t`, in column order.
pub const METRICS: [&str; COUNT] = {
    let mut out = [""; COUNT];
    let mut i = 0;
    while i < COUNT {
        out[i] = COLUMNS[i + 1];
        i += 1;
    }
    out
};

/// How many metrics a row holds.
pub const COUNT: usize = fleet_framework::FleetMetrics::CSV_COLUMNS.len() - 1;

/// The header `metrics.csv` starts with.
pub fn metrics_header() -> String {
    COLUMNS.join(",")
}

/// The index of a metric in [`METRICS`] by name.
pub fn metric_index(name: &str) -> Option<usize> {
    METRICS.iter().position(|m| *m == name)
}

/// One run's metrics over time, as read from its `metrics.csv`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunSeries {
    /// The timestep of each row.
    pub t: Vec<u64>,
    /// Each row's metrics, in [`METRICS`] order; `None` where the file has an empty cell (ROHE
    /// before any human help).
    pub rows: Vec<[Option<f64>; COUNT]>,
}

/// A group's runs for [`compare_metric`](crate::compare::compare_metric): its label, its runs, and whether its ROHE is left out
/// (Behavior Cloning's, as in the paper).
#[derive(Clone, Debug)]
pub struct Group {
    /// The label.
    pub label: String,
    /// Its runs.
    pub runs: Vec<RunSeries>,
    /// Behavior Cloning's group: no ROHE.
    pub behavior_cloning: bool,
    /// What its `successes` count (`summary.json`'s `success_unit`; `None` for runs made before
    /// it was recorded).
    pub success_unit: Option<String>,
}

/// A `metrics.csv` that does not read: the line (1-based, the header is 1) and what is wrong.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct MetricsFileError {
    /// The line.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl RunSeries {
    /// Parses the text of a `metrics.csv`.
    pub fn parse(text: &str) -> Result<Self, MetricsFileError> {
        let error = |line: usize, message: String| MetricsFileError { line, message };
        let mut reader =
            csv::ReaderBuilder::new().has_headers(false).flexible(true).from_reader(text.as_bytes());
        let mut records = reader.records();
        let read = |record: Option<csv::Result<csv::StringRecord>>, line: usize| match record {
            None => Ok(None),
            Some(Ok(record)) => Ok(Some(record)),
            Some(Err(e)) => {
                let line = e.position().map_or(line, |p| p.line() as usize);
                Err(error(line, e.to_string()))
            }
        };
        let columns = match read(records.next(), 1)? {
            Some(h) if h.iter().eq(COLUMNS) => COUNT,
            // Runs written before `waiting_time`, the last column, was added: read with it empty.
            Some(h) if h.iter().eq(COLUMNS[..COUNT].iter().copied()) => COUNT - 1,
            Some(h) => {
                let h = h.iter().collect::<Vec<_>>().join(",");
                return Err(error(1, format!("the header is `{h}`, expected `{}`", metrics_header())));
            }
            None => return Err(error(1, "the file is empty".into())),
        };
        let mut series = RunSeries::default();
        let mut row = 1;
        while let Some(record) = read(records.next(), row + 1)? {
            row = record.position().map_or(row + 1, |p| p.line() as usize);
            let mut cells = record.iter();
            let t = cells
                .next()
                .and_then(|c| c.parse::<u64>().ok())
                .ok_or_else(|| error(row, "`t` is not a timestep".into()))?;
            let mut values = [None; COUNT];
            for (j, value) in values.iter_mut().enumerate().take(columns) {
                let cell = cells.next().ok_or_else(|| error(row, format!("`{}` is missing", METRICS[j])))?;
                if !cell.is_empty() {
                    *value =
                        Some(cell.parse::<f64>().map_err(|_| {
                            error(row, format!("`{}` is not a number: `{cell}`", METRICS[j]))
                        })?);
                }
            }
            if cells.next().is_some() {
                return Err(error(row, format!("more than {} columns", columns + 1)));
            }
            series.t.push(t);
            series.rows.push(values);
        }
        Ok(series)
    }

    /// The number of rows.
    pub fn len(&self) -> usize {
        self.t.len()
    }

    /// Whether the run has no rows.
    pub fn is_empty(&self) -> bool {
        self.t.is_empty()
    }
}

/// Mean and spread of one metric at one timestep over a group's runs.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stat {
    /// How many runs have a value here (ROHE is undefined in runs without human help yet).
    pub n: usize,
    /// The mean, `None` when no run has a value.
    pub mean: Option<f64>,
    /// The sample standard deviation, `None` below two values.
    pub std: Option<f64>,
}

impl Stat {
    /// The statistics of `values`, summed in the given order (so the same inputs give the same
    /// bits).
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        if n == 0 {
            return Stat::default();
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let std = (n >= 2).then(|| {
            let squares: f64 = values.iter().map(|v| (v - mean) * (v - mean)).sum();
            (squares / (n - 1) as f64).sqrt()
        });
        Stat { n, mean: Some(mean), std }
    }
}

/// A group's runs combined: one row of statistics per timestep.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupAggregate {
    /// The group's label (e.g. `C.U.R., M=5`).
    pub label: String,
    /// How many runs (seeds) it combines.
    pub runs: usize,
    /// The timesteps: those of the shortest run.
    pub t: Vec<u64>,
    /// Per timestep, the statistics of every metric in [`METRICS`] order.
    pub stats: Vec<[Stat; COUNT]>,
}

impl GroupAggregate {
    /// The group without values of `metric` (e.g. no ROHE for Behavior Cloning, as in the paper):
    /// its statistics become undefined at every timestep.
    pub fn without(mut self, metric: &str) -> Self {
        if let Some(j) = metric_index(metric) {
            for row in &mut self.stats {
                row[j] = Stat::default();
            }
        }
        self
    }

    /// The statistics of the last timestep, if any.
    pub fn last(&self) -> Option<&[Stat; COUNT]> {
        self.stats.last()
    }
}

/// Combines a group's runs. Runs are compared row by row up to the shortest run, whose timesteps
/// are used; a run's rows beyond it are left out.
pub fn aggregate(label: &str, runs: &[RunSeries]) -> GroupAggregate {
    let len = runs.iter().map(RunSeries::len).min().unwrap_or(0);
    let t = runs.first().map(|r| r.t[..len].to_vec()).unwrap_or_default();
    let mut values = Vec::with_capacity(runs.len());
    let stats = (0..len)
        .map(|k| {
            std::array::from_fn(|j| {
                values.clear();
                values.extend(runs.iter().filter_map(|r| r.rows[k][j]));
                Stat::of(&values)
            })
        })
        .collect();
    GroupAggregate { label: label.to_owned(), runs: runs.len(), t, stats }
}

/// A value as text, empty where undefined; Rust's shortest round-trip formatting, so the same
/// bits give the same text.
fn number(value: Option<f64>) -> String {
    value.map_or_else(String::new, |v| v.to_string())
}

/// The header of `aggregate.csv`: `group,t,runs`, then `<metric>_mean,<metric>_std` for each
/// metric.
pub fn aggregate_header() -> String {
    let mut header = String::from("group,t,runs");
    for m in METRICS {
        write!(header, ",{m}_mean,{m}_std").expect("invariant: writing to a String succeeds");
    }
    header
}

/// `aggregate.csv`: one row per group and timestep, groups in the given order. Empty cells are
/// undefined values (ROHE before any help, the spread of one run).
pub fn aggregate_csv(groups: &[GroupAggregate]) -> String {
    let mut out = aggregate_header();
    out.push('\n');
    let mut fields: Vec<String> = Vec::with_capacity(3 + 2 * COUNT);
    for g in groups {
        for (t, stats) in g.t.iter().zip(&g.stats) {
            fields.clear();
            fields.extend([g.label.clone(), t.to_string(), g.runs.to_string()]);
            for s in stats {
                fields.push(number(s.mean));
                fields.push(number(s.std));
            }
            out.push_str(&fleet_driver::run::csv_line(&fields));
        }
    }
    out
}

/// Column titles of the final-metrics table, in [`METRICS`] order.
/// `violations` is what the paper's figures call "hard resets"; `hard_resets` counts the resets
/// completed.
const TITLES: [&str; COUNT] = [
    "successes",
    "completed resets",
    "hard resets",
    "idle time",
    "human actions",
    "switches",
    "reward",
    "ROHE",
    "waiting time",
];

fn cell(stat: &Stat, decimals: usize) -> String {
    match (stat.mean, stat.std) {
        (Some(m), Some(s)) => format!("{m:.decimals$} ± {s:.decimals$}"),
        (Some(m), None) => format!("{m:.decimals$}"),
        _ => "–".to_owned(),
    }
}

/// The metrics drawn unless others are asked for: the paper's four, by its definitions — its
/// "hard resets" are constraint violations (`violations`).
pub const DEFAULT_METRICS: [&str; 5] = ["successes", "violations", "hard_resets", "idle_time", "rohe"];

/// For each group, the first earlier group with the very same curves (every metric at every
/// timestep), if any: the plots draw such a group dashed over that one and both the plots and
/// the tables name it (`C.U. (same as C.)`), so that it is not read as a second result.
pub fn same_as(groups: &[GroupAggregate]) -> Vec<Option<usize>> {
    groups
        .iter()
        .enumerate()
        .map(|(k, g)| groups[..k].iter().position(|h| h.t == g.t && h.stats == g.stats))
        .collect()
}

/// `summary.md`: a markdown table of each group's metrics at its last timestep, mean ± sample
/// standard deviation over its runs; a group identical to an earlier one is named so.
pub fn summary_markdown(groups: &[GroupAggregate]) -> String {
    let columns: Vec<(&str, Align)> = [("group", Align::Left), ("runs", Align::Right), ("t", Align::Right)]
        .into_iter()
        .chain(TITLES.iter().map(|title| (*title, Align::Right)))
        .collect();
    let mut table = Table::new(&columns);
    for (g, same) in groups.iter().zip(same_as(groups)) {
        let t = g.t.last().map_or_else(|| "–".to_owned(), u64::to_string);
        let label = match same {
            Some(j) => format!("{} (same as {})", g.label, groups[j].label),
            None => g.label.clone(),
        };
        let empty = [Stat::default(); COUNT];
        let stats = g.last().unwrap_or(&empty).iter().enumerate().map(|(j, stat)| {
            let decimals = if METRICS[j] == "rohe" { 3 } else { 1 };
            cell(stat, decimals)
        });
        table.row([label, g.runs.to_string(), t].into_iter().chain(stats));
    }
    table.finish()
}

#[cfg(test)]
mod tests {
    /// The header of runs written before `waiting_time` was added.
    const OLD_HEADER: &str =
        "t,successes,hard_resets,violations,idle_time,human_actions,switches,reward,rohe";

    use super::*;

    fn run(rows: &[&str]) -> RunSeries {
        let text = format!("{}\n{}\n", metrics_header(), rows.join("\n"));
        RunSeries::parse(&text).expect("valid metrics")
    }

    #[test]
    fn parses_rows_with_empty_rohe() {
        let r = run(&["0,0,0,0,0,0,0,0,,0", "1,1,0,1,2,3,1,1,33.333333333333336,0"]);
        assert_eq!(r.t, vec![0, 1]);
        assert_eq!(r.rows[0][7], None);
        assert_eq!(r.rows[1][0], Some(1.0));
        assert_eq!(r.rows[1][4], Some(3.0));
        assert_eq!(r.rows[1][7], Some(33.333333333333336));
    }

    #[test]
    fn rejects_a_wrong_header_and_bad_cells() {
        assert!(RunSeries::parse("t,x\n0,1\n").expect_err("header").to_string().contains("header"));
        let bad = format!("{}\n0,a,0,0,0,0,0,0,,0\n", metrics_header());
        assert!(RunSeries::parse(&bad).expect_err("cell").to_string().contains("successes"));
        let short = format!("{}\n0,1,0\n", metrics_header());
        assert!(RunSeries::parse(&short).expect_err("short").to_string().contains("missing"));
    }

    #[test]
    fn reads_csv_as_csv_quoted_fields_and_crlf_line_ends() {
        // A metrics.csv saved again by a spreadsheet: CRLF line ends, numbers quoted.
        let text = format!("{}\r\n\"0\",\"2\",0,0,0,4,0,2,\"50\",0\r\n", metrics_header());
        let r = RunSeries::parse(&text).expect("valid metrics");
        assert_eq!(r.t, vec![0]);
        assert_eq!(r.rows[0][0], Some(2.0));
        assert_eq!(r.rows[0][7], Some(50.0));
        assert_eq!(r.rows[0][8], Some(0.0));
        // A bad cell is still reported at its line.
        let bad = format!("{}\n0,1,0,0,0,0,0,1,,0\n1,x,0,0,0,0,0,1,,0\n", metrics_header());
        let e = RunSeries::parse(&bad).expect_err("bad cell");
        assert_eq!(e.line, 3, "{e}");
    }

    #[test]
    fn aggregate_csv_reads_back_with_labels_that_need_quoting() {
        let g = aggregate("C.U.R.(-w), \"fast\"", &[run(&["0,1,0,0,0,1,0,1,100,0"])]);
        let text = aggregate_csv(&[g]);
        let mut reader = csv::Reader::from_reader(text.as_bytes());
        let header = reader.headers().expect("header").clone();
        let rows: Vec<csv::StringRecord> = reader.records().map(|r| r.expect("row")).collect();
        assert_eq!(rows.len(), 1);
        assert_eq!(rows[0].len(), header.len());
        assert_eq!(&rows[0][0], "C.U.R.(-w), \"fast\"");
        assert_eq!(&rows[0][3], "1");
    }

    #[test]
    fn runs_written_before_waiting_time_read_with_it_empty() {
        let text = format!("{OLD_HEADER}\n0,1,0,0,2,3,1,1,33.3\n");
        let r = RunSeries::parse(&text).expect("an older run");
        assert_eq!(r.rows[0][3], Some(2.0));
        assert_eq!(r.rows[0][8], None);
        let long = format!("{OLD_HEADER}\n0,1,0,0,2,3,1,1,33.3,4\n");
        assert!(RunSeries::parse(&long).expect_err("ten columns").to_string().contains("more than 9"));
    }

    #[test]
    fn mean_and_sample_std_by_hand() {
        // Successes at the last step: 2, 4, 9 → mean 5, sample variance ((9 + 1 + 16) / 2) = 13.
        let a = run(&["0,0,0,0,0,0,0,0,,0", "1,2,1,0,0,0,0,2,,0"]);
        let b = run(&["0,1,0,0,0,2,0,1,50,0", "1,4,1,0,0,4,0,4,100,0"]);
        let c = run(&["0,3,0,0,0,6,0,3,50,0", "1,9,1,0,0,6,0,9,150,0"]);
        let g = aggregate("C.U.R.", &[a, b, c]);
        assert_eq!((g.runs, g.t.clone()), (3, vec![0, 1]));
        let last = g.last().expect("rows");
        assert_eq!(last[0].mean, Some(5.0));
        assert_eq!(last[0].std, Some(13f64.sqrt()));
        // Identical values: no spread.
        assert_eq!((last[1].mean, last[1].std), (Some(1.0), Some(0.0)));
        // ROHE: only the runs where it is defined count (100 and 150).
        assert_eq!(last[7], Stat { n: 2, mean: Some(125.0), std: Some(1250f64.sqrt()) });
        // At t = 0 one run has no ROHE yet: the mean is over the other two.
        assert_eq!(g.stats[0][7].n, 2);
        assert_eq!(g.stats[0][7].mean, Some(50.0));
        assert_eq!(g.stats[0][0].mean, Some(4.0 / 3.0));
    }

    #[test]
    fn one_run_has_a_mean_and_no_spread_and_no_values_have_neither() {
        assert_eq!(Stat::of(&[3.0]), Stat { n: 1, mean: Some(3.0), std: None });
        assert_eq!(Stat::of(&[]), Stat::default());
    }

    #[test]
    fn runs_are_cut_to_the_shortest() {
        let long = run(&["0,1,0,0,0,1,0,1,100,0", "1,2,0,0,0,1,0,2,200,0"]);
        let short = run(&["0,3,0,0,0,1,0,3,300,0"]);
        let g = aggregate("g", &[long, short]);
        assert_eq!(g.t, vec![0]);
        assert_eq!(g.stats[0][0].mean, Some(2.0));
    }

    #[test]
    fn csv_and_markdown_are_written_in_group_order() {
        let a = aggregate("b, first", &[run(&["0,1,0,0,0,1,0,1,100,0"]), run(&["0,3,0,0,0,1,0,3,300,0"])]);
        let b = aggregate("a|second", &[run(&["0,0,0,0,0,0,0,0,,0"])]);
        let csv = aggregate_csv(&[a.clone(), b.clone()]);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0], aggregate_header());
        assert_eq!(lines[0].split(',').count(), 3 + 2 * METRICS.len());
        assert!(lines[1].starts_with("\"b, first\",0,2,2,1.4142135623730951,0,0,"), "{}", lines[1]);
        assert!(lines[1].ends_with(",200,141.4213562373095,0,0"), "{}", lines[1]);
        assert_eq!(lines[2], "a|second,0,1,0,,0,,0,,0,,0,,0,,0,,,,0,");
        let md = summary_markdown(&[a.clone(), b.clone(), GroupAggregate { label: "c".into(), ..b.clone() }]);
        let rows: Vec<&str> = md.lines().collect();
        assert_eq!(rows.len(), 5);
        assert!(rows[4].starts_with("| c (same as a\\|second) | 1 |"), "{}", rows[4]);
        assert!(rows[2].starts_with("| b, first | 2 | 0 | 2.0 ± 1.4 |"), "{}", rows[2]);
        assert!(rows[2].ends_with("| 200.000 ± 141.421 | 0.0 ± 0.0 |"), "{}", rows[2]);
        assert!(
            rows[3].starts_with("| a\\|second | 1 | 0 | 0.0 |") && rows[3].ends_with("| – | 0.0 |"),
            "{}",
            rows[3]
        );
    }
}
