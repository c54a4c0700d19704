//! The study's picture, like Fig. 5 of the paper: the task length over iterations (mean ± std
//! over trials) against the serial time, the first and last schedules of the first trial as
//! coloured timelines, and the share of high-confidence samples against the ground truth.

use std::path::Path;

use fleet_studies::plot::PlotError;
use std::sync::Once;

use fleet_corrective::schedule::Schedule;
use fleet_corrective::warping::TaskModel;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

use fleet_corrective::driver::StudyOutput;

const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");
const SIZE: (u32, u32) = (1000, 1100);
/// Robot 1 low confidence.
const ROBOT_1: RGBColor = RGBColor(31, 90, 180);
/// Robot 2 low confidence.
const ROBOT_2: RGBColor = RGBColor(200, 40, 40);
/// The low-confidence colours of robots 1, 2, … in the timelines.
const ROBOTS: [RGBColor; 4] = [ROBOT_1, ROBOT_2, RGBColor(40, 150, 60), RGBColor(150, 80, 170)];
/// Running, high confidence.
const HIGH: RGBColor = RGBColor(170, 170, 170);

fn register_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // The font is embedded; a failure here would be a corrupt asset, caught by the tests.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Writes the picture as SVG.
pub fn svg(output: &StudyOutput, dt: f64, path: &Path) -> Result<(), PlotError> {
    register_font();
    let failed =
        |e: &dyn std::fmt::Display| PlotError::Draw { path: path.to_owned(), message: e.to_string() };
    let root = SVGBackend::new(path, SIZE).into_drawing_area();
    draw(&root, output, dt).map_err(|e| failed(&e))?;
    root.present().map_err(|e| failed(&e))
}

/// Writes the picture as PNG.
pub fn png(output: &StudyOutput, dt: f64, path: &Path) -> Result<(), PlotError> {
    register_font();
    let failed =
        |e: &dyn std::fmt::Display| PlotError::Draw { path: path.to_owned(), message: e.to_string() };
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    draw(&root, output, dt).map_err(|e| failed(&e))?;
    root.present().map_err(|e| failed(&e))
}

/// Mean and standard deviation over trials of a per-iteration value.
fn spread(output: &StudyOutput, value: impl Fn(usize, usize) -> f64) -> Vec<(f64, f64)> {
    let iterations = output.trials.iter().map(|t| t.pairs.len()).min().unwrap_or(0);
    (0..iterations)
        .map(|k| {
            let v: Vec<f64> = (0..output.trials.len()).map(|t| value(t, k)).collect();
            let m = v.iter().sum::<f64>() / v.len() as f64;
            let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64;
            (m, var.sqrt())
        })
        .collect()
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, output: &StudyOutput, dt: f64) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let (top, rest) = root.split_vertically(SIZE.1 * 2 / 5);
    let (middle, bottom) = rest.split_vertically(SIZE.1 * 3 / 10);
    let (bottom, attack) = if output.trials.iter().any(|t| t.pairs.iter().any(|p| p.adversary)) {
        let (left, right) = bottom.split_horizontally(SIZE.0 / 2);
        (left, Some(right))
    } else {
        (bottom, None)
    };
    let length = spread(output, |t, k| output.trials[t].pairs[k].total_time * dt);
    let serial = spread(output, |t, k| output.trials[t].pairs[k].serial_time * dt);
    let high = spread(output, |t, k| 100.0 * output.trials[t].pairs[k].high_confidence_fraction);
    band_chart(
        &top,
        "Task length over iterations (mean ± std over trials)",
        "T_total (s)",
        &length,
        Some(("fastest serial", &serial)),
        None,
    )?;
    timelines(&middle, output, dt)?;
    band_chart(
        &bottom,
        "High-confidence samples",
        "high confidence (%)",
        &high,
        None,
        Some(100.0 * output.ground_truth),
    )?;
    if let Some(area) = attack {
        closest_calls(&area, output, dt)?;
    }
    Ok(())
}

/// The adversary's rounds: how close more robots than operators came to being low at once.
fn closest_calls<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    output: &StudyOutput,
    dt: f64,
) -> DrawResult<DB> {
    let points: Vec<(f64, f64)> = output
        .trials
        .iter()
        .flat_map(|t| t.pairs.iter().filter(|p| p.adversary).enumerate())
        .filter_map(|(k, p)| p.closest_call.map(|c| (k as f64, c as f64 * dt)))
        .collect();
    let rounds = points.iter().map(|p| p.0).fold(1.0, f64::max);
    let hi = points.iter().map(|p| p.1).fold(1.0, f64::max);
    let lo = points.iter().map(|p| p.1).fold(-1.0, f64::min);
    let mut chart = ChartBuilder::on(area)
        .caption("Adversary: closest call per round (s; < 0 overlap)", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..rounds * 1.02, lo * 1.1..hi * 1.1)?;
    chart.configure_mesh().x_desc("adversary round").y_desc("closest call (s)").draw()?;
    chart.draw_series(DashedLineSeries::new([(0.0, 0.0), (rounds, 0.0)], 8, 6, ROBOT_2.stroke_width(2)))?;
    chart.draw_series(points.iter().map(|&p| Circle::new(p, 2, ROBOT_1.filled())))?;
    Ok(())
}

fn band_chart<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_label: &str,
    values: &[(f64, f64)],
    reference: Option<(&str, &[(f64, f64)])>,
    ground_truth: Option<f64>,
) -> DrawResult<DB> {
    let n = values.len().max(2) as f64;
    let mut hi = values.iter().map(|(m, s)| m + s).fold(0.0, f64::max);
    if let Some((_, r)) = reference {
        hi = r.iter().map(|(m, _)| *m).fold(hi, f64::max);
    }
    if let Some(g) = ground_truth {
        hi = hi.max(g);
    }
    let lo =
        if ground_truth.is_some() { 0.0 } else { values.iter().map(|(m, s)| m - s).fold(hi, f64::min) * 0.9 };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..n - 1.0, lo..hi * 1.05 + 1e-9)?;
    chart.configure_mesh().x_desc("iteration (round of executions)").y_desc(y_label).draw()?;
    let mut band: Vec<(f64, f64)> = values.iter().enumerate().map(|(k, (m, s))| (k as f64, m + s)).collect();
    band.extend(values.iter().enumerate().rev().map(|(k, (m, s))| (k as f64, m - s)));
    chart.draw_series(std::iter::once(Polygon::new(band, ROBOT_1.mix(0.25).filled())))?;
    chart
        .draw_series(LineSeries::new(
            values.iter().enumerate().map(|(k, (m, _))| (k as f64, *m)),
            ROBOT_1.stroke_width(2),
        ))?
        .label("mean")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], ROBOT_1.stroke_width(2)));
    if let Some((name, r)) = reference {
        chart
            .draw_series(LineSeries::new(
                r.iter().enumerate().map(|(k, (m, _))| (k as f64, *m)),
                BLACK.stroke_width(1),
            ))?
            .label(name)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
    }
    if let Some(g) = ground_truth {
        chart
            .draw_series(DashedLineSeries::new([(0.0, g), (n - 1.0, g)], 8, 6, HIGH.stroke_width(2)))?
            .label("ground truth")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], HIGH.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// The colour runs of one robot's timeline: (start, end, colour) in global steps.
fn runs(schedule: &Schedule, model: &TaskModel, conf: &[bool], robot: usize) -> Vec<(f64, f64, RGBColor)> {
    let low = ROBOTS[robot % ROBOTS.len()];
    schedule
        .timeline(model, conf, robot)
        .into_iter()
        .map(|s| (s.start, s.end, if s.low { low } else { HIGH }))
        .collect()
}

fn timelines<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    output: &StudyOutput,
    dt: f64,
) -> DrawResult<DB> {
    let Some(trial) = output.trials.first() else { return Ok(()) };
    let kept: Vec<(usize, &(Schedule, Vec<bool>))> =
        trial.pairs.iter().enumerate().filter_map(|(k, p)| p.schedule.as_ref().map(|s| (k, s))).collect();
    let longest = kept.iter().map(|(_, (s, _))| s.total_time()).fold(1.0, f64::max) * dt;
    let robots = kept.first().map_or(2, |(_, (s, _))| s.executions.len());
    let rows = robots * kept.len();
    let mut chart = ChartBuilder::on(area)
        .caption("First and last schedules (colour: a robot low confidence, gray: high)", ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(150)
        .build_cartesian_2d(0.0..longest * 1.02, 0.0..rows as f64)?;
    let labels: Vec<String> =
        kept.iter().flat_map(|(k, _)| (1..=robots).map(move |r| format!("iter {k}: robot {r}"))).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(rows * 2 + 1)
        .y_label_formatter(&|y| {
            let row = (rows as f64 - y - 0.5).round();
            if (rows as f64 - y - 0.5 - row).abs() < 1e-6 && row >= 0.0 {
                labels.get(row as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_desc("time (s)")
        .draw()?;
    for (j, (_, (schedule, conf))) in kept.iter().enumerate() {
        for robot in 0..robots {
            let row = robots * j + robot;
            let y1 = (rows - row) as f64 - 0.1;
            let y0 = y1 - 0.8;
            chart.draw_series(
                runs(schedule, &output.model, conf, robot)
                    .into_iter()
                    .map(|(a, b, c)| Rectangle::new([(a * dt, y0), (b * dt, y1)], c.filled())),
            )?;
        }
    }
    Ok(())
}
