//! `fleet signals`' picture: per signal, its reliability diagram (risk and goal risk) and its AUC
//! by episode step beside the clock's, one colour per group.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{EPISODE_STEP_EDGES, GroupReport};
use crate::plot::{COLORS, FONT, output_paths, register_font};

const WIDTH: u32 = 1900;
const HEIGHT: u32 = 900;

/// Draws `groups` into the SVG and PNG of [`output_paths`]`(out)` and returns their paths.
pub fn draw(groups: &[GroupReport], out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let [svg, png] = output_paths(out);
    register_font().map_err(|e| anyhow::anyhow!("{}: {e}", svg.display()))?;
    figure(SVGBackend::new(&svg, (WIDTH, HEIGHT)).into_drawing_area(), groups)
        .map_err(|e| anyhow::anyhow!("{}: {e}", svg.display()))?;
    figure(BitMapBackend::new(&png, (WIDTH, HEIGHT)).into_drawing_area(), groups)
        .map_err(|e| anyhow::anyhow!("{}: {e}", png.display()))?;
    Ok(vec![svg, png])
}

fn figure<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, groups: &[GroupReport]) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (legend, panels) = root.split_vertically(40);
    let mut x = 20;
    for (k, g) in groups.iter().enumerate() {
        let color = COLORS[k % COLORS.len()];
        legend.draw(&PathElement::new(vec![(x, 20), (x + 36, 20)], color.stroke_width(3))).map_err(e)?;
        let label = format!("{} ({} runs)", g.group, g.runs);
        legend.draw(&Text::new(label.clone(), (x + 44, 11), (FONT, 16).into_font())).map_err(e)?;
        x += 60 + 9 * label.chars().count() as i32;
    }
    let signals = ["risk", "risk_autonomous", "goal_risk", "uncertainty"];
    let areas = panels.split_evenly((2, signals.len()));
    for (column, signal) in signals.iter().enumerate() {
        reliability_panel(&areas[column], groups, signal)?;
        by_step_panel(&areas[signals.len() + column], groups, signal)?;
    }
    root.present().map_err(e)
}

fn of<'a>(g: &'a GroupReport, signal: &str) -> Option<&'a super::SignalReport> {
    g.signals.iter().find(|s| s.signal == signal)
}

fn reliability_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    groups: &[GroupReport],
    signal: &str,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let outcome = groups.iter().find_map(|g| of(g, signal)).map_or(String::new(), |s| s.outcome.clone());
    let probability = signal != "uncertainty";
    let title =
        if probability { format!("{signal}: reliability") } else { format!("{signal}: outcome by decile") };
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .caption(title, (FONT, 18))
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..1f64, 0f64..1f64)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc(if probability { "predicted probability" } else { "decile of the score, low to high" })
        .y_desc(format!("observed: {}", short(&outcome)))
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    if probability {
        chart
            .draw_series(LineSeries::new(vec![(0.0, 0.0), (1.0, 1.0)], BLACK.mix(0.4).stroke_width(1)))
            .map_err(e)?;
    }
    for (k, g) in groups.iter().enumerate() {
        let Some(s) = of(g, signal) else { continue };
        let color = COLORS[k % COLORS.len()];
        // A score that is not a probability is drawn at its decile's middle (0.05, 0.15, …).
        let bins = s.reliability.len().max(1) as f64;
        let points: Vec<(f64, f64)> = s
            .reliability
            .iter()
            .enumerate()
            .map(|(q, b)| (if probability { b.mean_score } else { (q as f64 + 0.5) / bins }, b.observed))
            .collect();
        chart.draw_series(LineSeries::new(points.clone(), color.stroke_width(2))).map_err(e)?;
        chart.draw_series(points.into_iter().map(|p| Circle::new(p, 4, color.filled()))).map_err(e)?;
    }
    Ok(())
}

fn by_step_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    groups: &[GroupReport],
    signal: &str,
) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let bins = EPISODE_STEP_EDGES.len();
    let mut chart = ChartBuilder::on(area)
        .margin(12)
        .caption(format!("{signal}: AUC by episode step (dashed: overall, dotted: the clock's)"), (FONT, 16))
        .x_label_area_size(40)
        .y_label_area_size(56)
        .build_cartesian_2d(0f64..bins as f64, 0f64..1f64)
        .map_err(e)?;
    chart
        .configure_mesh()
        .x_desc("episode step (bins)")
        .y_desc("ROC AUC")
        .x_labels(4 * bins)
        .x_label_formatter(&|v| {
            // One label per bin, at its left edge.
            if v.fract().abs() > 1e-9 {
                return String::new();
            }
            EPISODE_STEP_EDGES.get(v.round() as usize).map_or(String::new(), |from| format!("{from}+"))
        })
        .label_style((FONT, 12))
        .axis_desc_style((FONT, 13))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(e)?;
    chart
        .draw_series(LineSeries::new(vec![(0.0, 0.5), (bins as f64, 0.5)], BLACK.mix(0.3).stroke_width(1)))
        .map_err(e)?;
    for (k, g) in groups.iter().enumerate() {
        let Some(s) = of(g, signal) else { continue };
        let color = COLORS[k % COLORS.len()];
        let points: Vec<(f64, f64)> = s
            .by_episode_step
            .iter()
            .filter_map(|b| {
                let at = EPISODE_STEP_EDGES.iter().position(|&f| f == b.from)? as f64 + 0.5;
                b.auc.map(|a| (at, a))
            })
            .collect();
        chart.draw_series(LineSeries::new(points.clone(), color.stroke_width(2))).map_err(e)?;
        chart.draw_series(points.into_iter().map(|p| Circle::new(p, 4, color.filled()))).map_err(e)?;
        if let Some(a) = s.auc {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.0, a), (bins as f64, a)],
                    8,
                    6,
                    color.stroke_width(1),
                ))
                .map_err(e)?;
        }
        if let Some(c) = s.clock_auc {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(0.0, c), (bins as f64, c)],
                    2,
                    4,
                    color.stroke_width(1),
                ))
                .map_err(e)?;
        }
    }
    Ok(())
}

/// An outcome's words, short enough for an axis.
fn short(outcome: &str) -> String {
    let mut s: String = outcome.chars().take(40).collect();
    if outcome.chars().count() > 40 {
        s.push('…');
    }
    s
}
