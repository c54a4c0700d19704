//! The sweep's live view of its running cells.

use std::io::IsTerminal;
use std::time::Duration;

use super::Plan;
use crate::aggregate;
use fleet_driver::run::Progress;

/// The sweep's live view: on a terminal an overall bar with the ETA and one bar per running cell
/// with its live metrics; otherwise a line per started and finished cell.
pub(super) struct SweepView {
    multi: Option<(indicatif::MultiProgress, indicatif::ProgressBar)>,
    bars: Vec<Option<indicatif::ProgressBar>>,
    plain: bool,
    steps: Vec<u64>,
    done: Vec<u64>,
    last_row: Vec<String>,
    ids: Vec<String>,
    finished: usize,
    total: usize,
}

impl SweepView {
    pub(super) fn new(plan: &Plan, pending: &[usize], progress: Progress, skipped: usize) -> Self {
        let steps: Vec<u64> = plan.cells.iter().map(|c| c.scene.scene.fleet.steps).collect();
        let terminal = std::io::stderr().is_terminal();
        let show = progress == Progress::Auto;
        if show {
            eprintln!(
                "sweep {}: {} cells in {} groups; {skipped} finished, {} to run",
                plan.name,
                plan.cells.len(),
                plan.groups.len(),
                pending.len()
            );
        }
        let multi = (show && terminal && !pending.is_empty()).then(|| {
            let multi = indicatif::MultiProgress::new();
            let total: u64 = pending.iter().map(|&i| steps[i]).sum();
            let overall = multi.add(indicatif::ProgressBar::new(total));
            overall.set_style(
                indicatif::ProgressStyle::with_template(
                    "{elapsed_precise} [{bar:30}] {percent:>3}% of {len} steps · {msg} · eta {eta}",
                )
                .expect("invariant: the template is valid")
                .progress_chars("=> "),
            );
            overall.set_message(format!("0/{} cells", pending.len()));
            overall.enable_steady_tick(Duration::from_millis(500));
            (multi, overall)
        });
        Self {
            multi,
            bars: vec![None; plan.cells.len()],
            plain: show && !terminal,
            done: vec![0; plan.cells.len()],
            last_row: vec![String::new(); plan.cells.len()],
            ids: plan.cells.iter().map(|c| c.id.clone()).collect(),
            steps,
            finished: 0,
            total: pending.len(),
        }
    }

    pub(super) fn handle(&mut self, event: &Event) {
        match event {
            Event::Started { cell, resumed } => {
                if let Some((multi, overall)) = &self.multi {
                    let bar = multi.insert_before(overall, indicatif::ProgressBar::new(self.steps[*cell]));
                    bar.set_style(
                        indicatif::ProgressStyle::with_template(
                            "  {prefix:<28} [{bar:20}] {pos:>6}/{len} {msg}",
                        )
                        .expect("invariant: the template is valid")
                        .progress_chars("=> "),
                    );
                    bar.set_prefix(self.ids[*cell].clone());
                    bar.set_message(if *resumed {
                        "resuming from its saved state …"
                    } else {
                        "starting (pretraining, if any) …"
                    });
                    self.bars[*cell] = Some(bar);
                } else if self.plain {
                    match resumed {
                        true => eprintln!("resumed  {} from its saved state", self.ids[*cell]),
                        false => eprintln!("started  {}", self.ids[*cell]),
                    }
                }
            }
            Event::Progress { cell, done, row } => {
                self.done[*cell] = *done;
                self.last_row[*cell] = row.clone();
                if let (Some((_, overall)), Some(bar)) = (&self.multi, &self.bars[*cell]) {
                    bar.set_position(*done);
                    bar.set_message(live_metrics(row));
                    overall.set_position(self.done.iter().sum());
                }
            }
            Event::Finished { cell, result } => {
                self.finished += 1;
                let outcome = match result {
                    Ok(()) => live_metrics(&self.last_row[*cell]),
                    Err(message) => format!("FAILED: {message}"),
                };
                if let Some((multi, overall)) = &self.multi {
                    if let Some(bar) = self.bars[*cell].take() {
                        bar.finish_and_clear();
                        multi.remove(&bar);
                    }
                    self.done[*cell] = self.steps[*cell];
                    overall.set_position(self.done.iter().sum());
                    overall.set_message(format!("{}/{} cells", self.finished, self.total));
                    let _ = multi.println(format!("finished {} · {outcome}", self.ids[*cell]));
                } else if self.plain {
                    eprintln!("finished {} ({}/{}) · {outcome}", self.ids[*cell], self.finished, self.total);
                }
            }
        }
    }

    pub(super) fn finish(&self) {
        if let Some((_, overall)) = &self.multi {
            overall.finish_and_clear();
        }
    }
}

/// What a cell's child process tells the sweep.
pub(super) enum Event {
    /// A cell started; `resumed` when it continues from its saved state.
    Started {
        cell: usize,
        resumed: bool,
    },
    Progress {
        cell: usize,
        done: u64,
        row: String,
    },
    Finished {
        cell: usize,
        result: Result<(), String>,
    },
}

/// A step's metrics for a progress line, from its `metrics.csv` row.
pub(super) fn live_metrics(row: &str) -> String {
    let cells = csv::ReaderBuilder::new()
        .has_headers(false)
        .from_reader(row.as_bytes())
        .records()
        .next()
        .and_then(Result::ok)
        .unwrap_or_default();
    let get =
        |name: &str| aggregate::metric_index(name).and_then(|j| cells.get(j + 1)).filter(|c| !c.is_empty());
    let rohe =
        get("rohe").and_then(|r| r.parse::<f64>().ok()).map_or_else(|| "-".into(), |r| format!("{r:.2}"));
    format!(
        "successes {} · hard resets {} · idle {} · human {} · ROHE {rohe}",
        get("successes").unwrap_or("0"),
        get("violations").unwrap_or("0"),
        get("idle_time").unwrap_or("0"),
        get("human_actions").unwrap_or("0"),
    )
}
