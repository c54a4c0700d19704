//! `fleet plot`: line plots of metrics over timesteps, one line per group with its mean and a
//! band of ± 1 sample standard deviation over seeds (the paper's Fig. 2), as SVG and PNG.
//!
//! The text is drawn with the embedded DejaVu Sans (`assets/DejaVuSans.ttf`), so the figures look
//! the same on every machine and need no system fonts.

use std::fs;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;

pub use crate::aggregate::DEFAULT_METRICS;
use crate::aggregate::{self, GroupAggregate, METRICS};
pub use crate::results::PlotError;

/// The font family name the embedded font is registered under.
pub(crate) const FONT: &str = "sans-serif";

/// A metric's panel title and y-axis label with its unit.
fn describe(metric: &str) -> (&'static str, &'static str) {
    match metric {
        "successes" => ("Cumulative successes", "successes (count)"),
        "hard_resets" => ("Cumulative completed resets", "completed resets (count)"),
        "violations" => ("Cumulative hard resets", "hard resets (constraint violations)"),
        "idle_time" => ("Cumulative idle time", "idle time (robot-timesteps in c(s) = 1)"),
        "waiting_time" => ("Cumulative waiting time", "waiting time (robot-timesteps, no human)"),
        "human_actions" => ("Cumulative human effort", "human actions (robot-timesteps)"),
        "switches" => ("Cumulative switches", "switches (count)"),
        "reward" => ("Cumulative reward", "reward (sum over robots)"),
        "rohe" => ("Return on human effort", "ROHE (successes / 100 human timesteps)"),
        _ => ("", ""),
    }
}

/// Line colours: the tab10 palette, distinguishable in print and for most colour-blind readers.
pub(crate) const COLORS: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub(crate) fn register_font() -> Result<(), String> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(
                FONT,
                FontStyle::Normal,
                include_bytes!("../../assets/DejaVuSans.ttf"),
            )
            .map_err(|_| "the embedded font assets/DejaVuSans.ttf is not a valid font".to_owned())
        })
        .clone()
}

/// The two files a plot writes for `out`: `out` with the extensions `svg` and `png`.
pub fn output_paths(out: &Path) -> [PathBuf; 2] {
    let strip = matches!(out.extension().and_then(|e| e.to_str()), Some("svg" | "png"));
    let base = if strip { out.with_extension("") } else { out.to_owned() };
    let with = |ext: &str| {
        let mut name = base.file_name().map(|n| n.to_os_string()).unwrap_or_default();
        name.push(".");
        name.push(ext);
        base.with_file_name(name)
    };
    [with("svg"), with("png")]
}

/// Draws `metrics` of `groups` (a panel each, two per row, a shared legend on top) into the SVG
/// and PNG files of [`output_paths`]`(out)`, and returns those paths.
pub fn draw(groups: &[GroupAggregate], metrics: &[String], out: &Path) -> Result<Vec<PathBuf>, PlotError> {
    let columns: Vec<usize> = metrics
        .iter()
        .map(|m| aggregate::metric_index(m).ok_or_else(|| PlotError::Metric(m.clone())))
        .collect::<Result<_, _>>()?;
    let [svg, png] = output_paths(out);
    fn draw_error(path: &Path) -> impl Fn(String) -> PlotError + '_ {
        move |message| PlotError::Draw { path: path.to_owned(), message }
    }
    register_font().map_err(draw_error(&svg))?;
    if let Some(parent) = svg.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(|e| draw_error(&svg)(e.to_string()))?;
    }
    let size = figure_size(groups, columns.len());
    figure(SVGBackend::new(&svg, size).into_drawing_area(), groups, &columns).map_err(draw_error(&svg))?;
    figure(BitMapBackend::new(&png, size).into_drawing_area(), groups, &columns).map_err(draw_error(&png))?;
    Ok(vec![svg, png])
}

const WIDTH: u32 = 1200;
const PANEL_HEIGHT: u32 = 440;
const LEGEND_ROW: u32 = 28;

/// Legend entries laid out in rows: (row, x) of each group.
fn legend_layout(groups: &[GroupAggregate]) -> Vec<(u32, u32)> {
    let (mut row, mut x) = (0, 20);
    legend_labels(groups, &crate::aggregate::same_as(groups))
        .iter()
        .map(|label| {
            // About 9 px per character at 16 px DejaVu Sans, plus the line sample.
            let width = 50 + 9 * label.chars().count() as u32;
            if x > 20 && x + width > WIDTH - 20 {
                row += 1;
                x = 20;
            }
            let at = (row, x);
            x += width;
            at
        })
        .collect()
}

fn figure_size(groups: &[GroupAggregate], panels: usize) -> (u32, u32) {
    let legend_rows = legend_layout(groups).last().map_or(1, |(row, _)| row + 1);
    let rows = panels.div_ceil(2).max(1) as u32;
    (WIDTH, 16 + legend_rows * LEGEND_ROW + rows * PANEL_HEIGHT)
}

fn figure<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    groups: &[GroupAggregate],
    columns: &[usize],
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let layout = legend_layout(groups);
    let legend_rows = layout.last().map_or(1, |(row, _)| row + 1);
    let (legend, panels) = root.split_vertically(16 + legend_rows * LEGEND_ROW);
    let text = TextStyle::from((FONT, 16).into_font()).color(&BLACK);
    let same = crate::aggregate::same_as(groups);
    for (k, (label, &(row, x))) in legend_labels(groups, &same).iter().zip(&layout).enumerate() {
        let color = COLORS[k % COLORS.len()];
        let (x, y) = (x as i32, (10 + row * LEGEND_ROW) as i32);
        legend.draw(&Rectangle::new([(x, y + 2), (x + 36, y + 18)], color.mix(BAND).filled())).map_err(e)?;
        // A group drawn dashed over an identical one is dashed here too.
        let segments: &[(i32, i32)] = if same[k].is_some() { &[(0, 10), (16, 26)] } else { &[(0, 36)] };
        for &(from, to) in segments {
            legend
                .draw(&PathElement::new(vec![(x + from, y + 10), (x + to, y + 10)], color.stroke_width(3)))
                .map_err(e)?;
        }
        legend.draw(&Text::new(label.clone(), (x + 44, y + 1), text.clone())).map_err(e)?;
    }
    let cols = if columns.len() > 1 { 2 } else { 1 };
    let areas = panels.split_evenly((columns.len().div_ceil(cols).max(1), cols));
    for (area, &metric) in areas.iter().zip(columns) {
        panel(area, groups, metric)?;
    }
    root.present().map_err(e)
}

/// How strongly a group's colour tints its ± 1 std band: light, so that overlapping bands stay
/// readable.
const BAND: f64 = 0.1;

fn legend_labels(groups: &[GroupAggregate], same: &[Option<usize>]) -> Vec<String> {
    groups
        .iter()
        .zip(same)
        .map(|(g, same)| match same {
            Some(j) => format!("{} (same as {})", g.label, groups[*j].label),
            None => g.label.clone(),
        })
        .collect()
}

/// ROHE divides by the human time so far, which is a handful of steps at first: its early
/// values can be far above the rest of the run. They are left above the axis when they would
/// flatten every curve, and the axis says so.
const ROHE_SETTLED: f64 = 0.1;

/// A panel's y range over the groups' mean ± std: `(low, high, clipped)`, `clipped` when ROHE's
/// first tenth of the run reaches more than one and a half times the rest's highest value and so
/// lies above `high`.
fn y_range(groups: &[GroupAggregate], metric: usize) -> (f64, f64, bool) {
    let t_max = groups.iter().filter_map(|g| g.t.last()).max().copied().unwrap_or(1).max(1) as f64;
    // Counts and ROHE are never negative: their bands stop at 0 (a reward may be negative).
    let floor = if METRICS[metric] == "reward" { f64::NEG_INFINITY } else { 0.0 };
    let (mut lo, mut hi, mut hi_settled) = (0f64, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for g in groups {
        for (t, s) in g.t.iter().zip(&g.stats) {
            if let Some(m) = s[metric].mean {
                let spread = s[metric].std.unwrap_or(0.0);
                lo = lo.min((m - spread).max(floor));
                hi = hi.max(m + spread);
                if *t as f64 >= ROHE_SETTLED * t_max {
                    hi_settled = hi_settled.max(m + spread);
                }
            }
        }
    }
    let clipped = METRICS[metric] == "rohe" && hi_settled > lo && hi > 1.5 * hi_settled;
    if clipped {
        hi = hi_settled;
    }
    if !hi.is_finite() || hi <= lo {
        hi = lo + 1.0;
    }
    (lo, hi + 0.05 * (hi - lo), clipped)
}

/// At most this many points per line: enough for a 600 px wide panel.
const MAX_POINTS: usize = 800;

fn tick(v: f64) -> String {
    if v.abs() >= 100.0 || v == v.trunc() {
        format!("{v:.0}")
    } else if v.abs() >= 1.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    groups: &[GroupAggregate],
    metric: usize,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (title, unit) = describe(METRICS[metric]);
    let t_max = groups.iter().filter_map(|g| g.t.last()).max().copied().unwrap_or(1).max(1) as f64;
    let floor = if METRICS[metric] == "reward" { f64::NEG_INFINITY } else { 0.0 };
    let (lo, hi, clipped) = y_range(groups, metric);
    let unit = if clipped { format!("{unit}; early values above the axis") } else { unit.to_owned() };

    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .caption(title, (FONT, 20))
        .x_label_area_size(46)
        .y_label_area_size(72)
        .build_cartesian_2d(0f64..t_max, lo..hi)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("timestep t (fleet steps)")
        .y_desc(unit.as_str())
        .x_labels(6)
        .y_labels(6)
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;

    // Every band first, then every line over them, so that no band hides a line.
    let same = crate::aggregate::same_as(groups);
    let mut lines = Vec::with_capacity(groups.len());
    for (k, g) in groups.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        let stride = g.t.len().div_ceil(MAX_POINTS).max(1);
        let picked: Vec<usize> = (0..g.t.len()).step_by(stride).chain(g.t.len().checked_sub(1)).collect();
        let mut line = Vec::with_capacity(picked.len());
        let (mut upper, mut lower) = (Vec::new(), Vec::new());
        for &k in &picked {
            let s = g.stats[k][metric];
            let t = g.t[k] as f64;
            if let Some(m) = s.mean {
                line.push((t, m));
                if let Some(d) = s.std {
                    upper.push((t, m + d));
                    lower.push((t, (m - d).max(floor)));
                }
            }
        }
        line.dedup();
        if upper.len() > 1 && same[k].is_none() {
            let band: Vec<(f64, f64)> = upper.into_iter().chain(lower.into_iter().rev()).collect();
            chart.draw_series(std::iter::once(Polygon::new(band, color.mix(BAND).filled()))).map_err(e)?;
        }
        lines.push((color, line));
    }
    for (k, (color, line)) in lines.into_iter().enumerate() {
        if same[k].is_some() {
            chart.draw_series(DashedLineSeries::new(line, 10, 8, color.stroke_width(2))).map_err(e)?;
        } else {
            chart.draw_series(LineSeries::new(line, color.stroke_width(2))).map_err(e)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aggregate::RunSeries;

    #[test]
    fn output_paths_replace_or_add_the_extension() {
        assert_eq!(
            output_paths(Path::new("a/plot")),
            [PathBuf::from("a/plot.svg"), PathBuf::from("a/plot.png")]
        );
        assert_eq!(output_paths(Path::new("fig.png")), [PathBuf::from("fig.svg"), PathBuf::from("fig.png")]);
    }

    #[test]
    fn every_metric_has_a_title_and_a_unit() {
        for m in METRICS {
            let (title, unit) = describe(m);
            assert!(!title.is_empty() && unit.contains('('), "{m}");
        }
    }

    #[test]
    fn draws_both_files_and_rejects_unknown_metrics() {
        let text = format!("{}\n0,0,0,0,0,0,0,0,,0\n1,1,0,0,0,2,0,1,50,0\n", aggregate::metrics_header());
        let a = RunSeries::parse(&text).expect("valid");
        let groups = vec![aggregate::aggregate("g", &[a.clone(), a])];
        let dir = tempfile::tempdir().expect("temp dir");
        let out = dir.path().join("p");
        let metrics: Vec<String> = DEFAULT_METRICS.map(String::from).to_vec();
        let files = draw(&groups, &metrics, &out).expect("drawn");
        let png = fs::read(&files[1]).expect("png");
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        let svg = fs::read_to_string(&files[0]).expect("svg");
        assert!(svg.contains("<svg") && svg.contains("Cumulative successes"));
        assert!(matches!(draw(&groups, &["speed".into()], &out), Err(PlotError::Metric(_))));
    }

    fn group(label: &str, rows: &[(u64, f64)]) -> GroupAggregate {
        // One run per group is enough here: `t`, successes and ROHE in their columns.
        let mut text = format!("{}\n", aggregate::metrics_header());
        for (t, rohe) in rows {
            text.push_str(&format!("{t},{t},0,0,0,1,0,{t},{rohe},0\n"));
        }
        aggregate::aggregate(label, &[RunSeries::parse(&text).expect("valid")])
    }

    #[test]
    fn an_identical_group_is_named_and_drawn_dashed_over_the_first() {
        let rows: Vec<(u64, f64)> = (0..50).map(|t| (t, 2.0)).collect();
        let other: Vec<(u64, f64)> = (0..50).map(|t| (t, 3.0)).collect();
        let groups = vec![group("C.", &rows), group("R.", &other), group("C.U.", &rows)];
        assert_eq!(crate::aggregate::same_as(&groups), [None, None, Some(0)]);
        assert_eq!(legend_labels(&groups, &crate::aggregate::same_as(&groups))[2], "C.U. (same as C.)");
        let dir = tempfile::tempdir().expect("temp dir");
        let files = draw(&groups, &["rohe".to_string()], &dir.path().join("p")).expect("drawn");
        let svg = fs::read_to_string(&files[0]).expect("svg");
        assert!(svg.contains("C.U. (same as C.)"), "the legend names it");
        // Dashed: its line is many short pieces, where a solid line is one polyline.
        let dashed_pieces = svg
            .matches(&format!("stroke=\"#{:02X}{:02X}{:02X}\"", COLORS[2].0, COLORS[2].1, COLORS[2].2))
            .count();
        let solid_pieces = svg
            .matches(&format!("stroke=\"#{:02X}{:02X}{:02X}\"", COLORS[0].0, COLORS[0].1, COLORS[0].2))
            .count();
        assert!(
            dashed_pieces > 5 * solid_pieces.max(1),
            "dashed {dashed_pieces} against solid {solid_pieces}"
        );
    }

    #[test]
    fn rohe_clips_an_early_spike_and_says_so_but_nothing_else_is_clipped() {
        let rohe = METRICS.iter().position(|m| *m == "rohe").expect("rohe");
        let successes = METRICS.iter().position(|m| *m == "successes").expect("successes");
        let spike: Vec<(u64, f64)> =
            (0..100).map(|t| (t, if t < 3 { 1000.0 } else { 20.0 + t as f64 / 10.0 })).collect();
        let calm: Vec<(u64, f64)> = (0..100).map(|t| (t, 20.0 + t as f64 / 10.0)).collect();
        let (_, hi, clipped) = y_range(&[group("a", &spike), group("b", &calm)], rohe);
        assert!(clipped && hi < 40.0, "{hi}");
        let (_, hi, clipped) = y_range(&[group("b", &calm)], rohe);
        assert!(!clipped && hi > 29.9, "{hi}");
        let (_, hi, clipped) = y_range(&[group("a", &spike)], successes);
        assert!(!clipped && hi >= 99.0, "{hi}");
        let dir = tempfile::tempdir().expect("temp dir");
        let files = draw(&[group("a", &spike)], &["rohe".to_string()], &dir.path().join("p")).expect("drawn");
        let svg = fs::read_to_string(&files[0]).expect("svg");
        assert!(svg.contains("early values above the axis"), "the axis says so");
    }
}
