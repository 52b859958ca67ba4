//! The paper's figures, drawn with plotters as SVG and PNG.
//!
//! * `radar`: the normalised metrics of each planner (min–max over the planners; for the
//!   metrics where lower is better the scale is flipped, so outward is always better);
//! * `processing_time`: mean decision time against real-time fraction, with the deadline;
//! * `heatmap`: per-scenario action accuracy, adversarial rows first, a dashed divider;
//! * `decision_timeline`: each planner's actions on one adversarial scenario against the
//!   oracle's;
//! * `trajectories`: the same scenario from above, replayed with one planner's decisions
//!   (QMDP's where it ran): every road user's path coloured by time, and the ego's position
//!   at each decision in the colour of its action;
//! * `reliability`: the reliability diagram of each planner's confidence.
//!
//! [`write_load_sweep`] draws `rowguard-load --sweep`'s figure: throughput and latency of
//! the service across concurrency, one line per planner.
//!
//! PNG text needs a TrueType font: DejaVu Sans is looked up in the usual places (or taken
//! from `ROWGUARD_FONT`); without one the PNGs are skipped and the SVGs still written.

use super::closed_loop::{ClosedLoop, DecisionRecord};
use super::metrics::{PlannerMetrics, scenario_accuracy};
use super::report::{SuiteReport, planners_in, records_of};
use super::suite::{Column, SuiteRun};
use crate::intersection::Layout;
use crate::pomdp::right_of_way::RowAction;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Errors in drawing figures.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// A backend failed.
    #[error("drawing {figure}: {message}")]
    Draw {
        /// Which figure.
        figure: &'static str,
        /// What went wrong.
        message: String,
    },
}

/// The figures written, and why any PNG was skipped.
#[derive(Clone, Debug, Default)]
pub struct Written {
    /// Paths written.
    pub files: Vec<PathBuf>,
    /// Set when the PNGs were skipped.
    pub png_skipped: Option<String>,
}

const COLORS: [RGBColor; 5] = [
    RGBColor(214, 39, 40),
    RGBColor(31, 119, 180),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(100, 100, 100),
];

fn color(p: Column) -> RGBColor {
    COLORS[p.index() % COLORS.len()]
}

fn action_color(a: RowAction) -> RGBColor {
    match a {
        RowAction::Stop => RGBColor(214, 39, 40),
        RowAction::Yield => RGBColor(255, 187, 60),
        RowAction::Go => RGBColor(44, 160, 44),
    }
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// A radar axis: name, value, whether higher is better, and how a value reads.
type RadarAxis = (&'static str, f64, bool, fn(f64) -> String);

/// The radar chart's axes.
fn radar_axes(m: &PlannerMetrics) -> Vec<RadarAxis> {
    fn percent(v: f64) -> String {
        format!("{:.0} %", 100.0 * v)
    }
    fn seconds(v: f64) -> String {
        format!("{v:.1} s")
    }
    fn plain(v: f64) -> String {
        format!("{v:.2}")
    }
    vec![
        ("Action acc.", m.action_accuracy, true, percent),
        (
            "Intent acc.",
            m.intent_accuracy.unwrap_or(0.0),
            true,
            percent,
        ),
        ("Collision-free", m.collision_free_rate, true, percent),
        ("Flow eff.", m.flow_efficiency, true, plain),
        ("Time to comp.", m.time_to_completion_s, false, seconds),
        ("Process. time", m.processing_time_s, false, duration_label),
        ("Throughput", m.throughput, true, plain),
        ("Real-time frac.", m.real_time_fraction, true, percent),
    ]
}

fn radar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    report: &SuiteReport,
    planners: &[Column],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let root = root.titled("Normalised metrics (outward is better)", ("sans-serif", 22))?;
    root.draw_text(
        "Each axis runs from the worst planner on it (centre) to the best (outer ring); the range is under its name.",
        &("sans-serif", 13).into_text_style(&root),
        (20, 4),
    )?;
    let mut chart = ChartBuilder::on(&root)
        .margin(40)
        .build_cartesian_2d(-1.45f64..1.45, -1.25f64..1.25)?;
    let axes: Vec<Vec<RadarAxis>> = planners
        .iter()
        .map(|p| radar_axes(&report.planners[p.name()].all))
        .collect();
    let n = axes.first().map_or(0, |a| a.len());
    let angle =
        |i: usize| std::f64::consts::FRAC_PI_2 - i as f64 * std::f64::consts::TAU / n as f64;
    // Rings at a quarter, half, three quarters and all of each axis's range (the polygons
    // start at 0.08 so that the worst planner still shows).
    for share in [0.25, 0.5, 0.75, 1.0] {
        let ring = 0.08 + 0.92 * share;
        let pts: Vec<(f64, f64)> = (0..=n)
            .map(|i| (ring * angle(i % n).cos(), ring * angle(i % n).sin()))
            .collect();
        chart.draw_series(LineSeries::new(pts, RGBColor(210, 210, 210)))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("{share:.2}"),
            (0.02, ring + 0.02),
            ("sans-serif", 11)
                .into_font()
                .color(&RGBColor(120, 120, 120)),
        )))?;
    }
    for (i, (name, _, higher_better, show)) in axes[0].iter().enumerate() {
        let (x, y) = (angle(i).cos(), angle(i).sin());
        chart.draw_series(LineSeries::new(
            vec![(0.0, 0.0), (x, y)],
            RGBColor(190, 190, 190),
        ))?;
        let values: Vec<f64> = axes.iter().map(|a| a[i].1).collect();
        let (lo, hi) = values
            .iter()
            .fold((f64::MAX, f64::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
        let (worst, best) = if *higher_better { (lo, hi) } else { (hi, lo) };
        chart.draw_series(std::iter::once(Text::new(
            name.to_string(),
            (1.12 * x - 0.18, 1.12 * y + 0.06),
            ("sans-serif", 15),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("{} → {}", show(worst), show(best)),
            (1.12 * x - 0.18, 1.12 * y - 0.02),
            ("sans-serif", 12).into_font().color(&RGBColor(90, 90, 90)),
        )))?;
    }
    for (pi, p) in planners.iter().enumerate() {
        let pts: Vec<(f64, f64)> = (0..n)
            .map(|i| {
                let values: Vec<f64> = axes.iter().map(|a| a[i].1).collect();
                let (lo, hi) = values
                    .iter()
                    .fold((f64::MAX, f64::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
                let mut r = if hi > lo {
                    (axes[pi][i].1 - lo) / (hi - lo)
                } else {
                    1.0
                };
                if !axes[pi][i].2 {
                    r = 1.0 - r;
                }
                let r = 0.08 + 0.92 * r;
                (r * angle(i).cos(), r * angle(i).sin())
            })
            .collect();
        let mut closed = pts.clone();
        closed.push(pts[0]);
        let c = color(*p);
        chart.draw_series(std::iter::once(Polygon::new(pts, c.mix(0.12).filled())))?;
        chart
            .draw_series(LineSeries::new(closed, c.stroke_width(2)))?
            .label(p.title())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.9))
        .label_font(("sans-serif", 15))
        .draw()?;
    root.present()
}

fn processing<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &SuiteRun,
    report: &SuiteReport,
    planners: &[Column],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let deadline = run.config.session.deadline.as_secs_f64();
    // A log axis: the planners' times span three orders of magnitude.
    let fastest = planners
        .iter()
        .flat_map(|p| records_of(run, *p))
        .flat_map(|r| r.steps.iter().map(|s| s.latency_s))
        .filter(|l| *l > 0.0)
        .fold(deadline, f64::min);
    let lowest = 10f64
        .powf((fastest / 2.0).log10().floor())
        .min(deadline / 10.0);
    let mut chart = ChartBuilder::on(root)
        .caption(
            "Processing time vs real-time fraction (log time axis)",
            ("sans-serif", 22),
        )
        .margin(20)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d((lowest..deadline * 3.0).log_scale(), 0.0f64..1.05)?;
    chart
        .configure_mesh()
        .x_desc("mean decision time per frame (bar: ± one standard deviation)")
        .y_desc("fraction within the deadline")
        .x_label_formatter(&|v| duration_label(*v))
        .label_style(("sans-serif", 14))
        .draw()?;
    chart.draw_series(DashedLineSeries::new(
        vec![(deadline, 0.0), (deadline, 1.05)],
        6,
        4,
        BLACK.stroke_width(1),
    ))?;
    chart.draw_series(std::iter::once(Text::new(
        format!("deadline {}", duration_label(deadline)),
        (deadline * 1.05, 0.08),
        ("sans-serif", 13),
    )))?;
    for p in planners {
        let m = &report.planners[p.name()].all;
        let lat: Vec<f64> = records_of(run, *p)
            .iter()
            .flat_map(|r| r.steps.iter().map(|s| s.latency_s))
            .collect();
        let mean = m.processing_time_s.max(lowest);
        let sd =
            (lat.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lat.len().max(1) as f64).sqrt();
        let c = color(*p);
        chart.draw_series(std::iter::once(PathElement::new(
            vec![
                ((mean - sd).max(lowest), m.real_time_fraction),
                (mean + sd, m.real_time_fraction),
            ],
            c.stroke_width(2),
        )))?;
        chart
            .draw_series(std::iter::once(Cross::new(
                (mean, m.real_time_fraction),
                7,
                c.stroke_width(3),
            )))?
            .label(format!("{} ({})", p.title(), duration_label(mean)))
            .legend(move |(x, y)| Cross::new((x + 8, y), 5, c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .border_style(BLACK)
        .background_style(WHITE)
        .label_font(("sans-serif", 15))
        .draw()?;
    root.present()
}

/// A duration in seconds as µs, ms or s.
fn duration_label(s: f64) -> String {
    if s < 1e-3 {
        format!("{:.0} µs", s * 1e6)
    } else if s < 0.01 {
        format!("{:.1} ms", s * 1e3)
    } else if s < 1.0 {
        format!("{:.0} ms", s * 1e3)
    } else {
        format!("{s:.1} s")
    }
}

/// The heatmap's colour of an accuracy: red (0 %) through yellow (50 %) to green (100 %).
fn accuracy_shade(acc: f64) -> RGBColor {
    let acc = acc.clamp(0.0, 1.0);
    if acc < 0.5 {
        RGBColor(215, (60.0 + 330.0 * acc) as u8, 40)
    } else {
        RGBColor(
            (215.0 - 350.0 * (acc - 0.5)) as u8,
            (225.0 - 60.0 * (acc - 0.5)) as u8,
            40,
        )
    }
}

fn heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &SuiteRun,
    planners: &[Column],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let n = run.scenarios.len();
    let adversarial = run.scenarios.iter().filter(|s| s.adversarial).count();
    let (width, _) = root.dim_in_pixel();
    let (main, bar) = root.split_horizontally(width.saturating_sub(110));
    let mut chart = ChartBuilder::on(&main)
        .caption(
            "Action accuracy per scenario (adversarial above the line)",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(0f64..planners.len() as f64, 0f64..n as f64)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_label_formatter(&|_| String::new())
        .y_labels(n.min(12))
        .y_label_formatter(&|y| format!("{}", n.saturating_sub(*y as usize)))
        .y_desc("scenario")
        .label_style(("sans-serif", 13))
        .draw()?;
    for (pi, p) in planners.iter().enumerate() {
        let (x, y) = chart.backend_coord(&(pi as f64 + 0.5, 0.0));
        main.draw_text(
            p.title(),
            &("sans-serif", 14).into_text_style(&main),
            (x - 22, y + 8),
        )?;
    }
    for (pi, p) in planners.iter().enumerate() {
        for r in records_of(run, *p) {
            let acc = scenario_accuracy(r).unwrap_or(0.0);
            let row = (n - 1 - r.scenario) as f64;
            chart.draw_series(std::iter::once(Rectangle::new(
                [
                    (pi as f64 + 0.03, row + 0.05),
                    (pi as f64 + 0.97, row + 0.95),
                ],
                accuracy_shade(acc).filled(),
            )))?;
        }
    }
    let divider = (n - adversarial) as f64;
    chart.draw_series(DashedLineSeries::new(
        vec![(0.0, divider), (planners.len() as f64, divider)],
        8,
        5,
        BLACK.stroke_width(2),
    ))?;
    colour_bar(&bar, "accuracy", 100.0, &|v| format!("{v:.0} %"), &|v| {
        accuracy_shade(v / 100.0)
    })?;
    root.present()
}

/// A vertical colour bar on `area` from 0 (bottom) to `top`, titled `caption`.
fn colour_bar<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    top: f64,
    label: &dyn Fn(&f64) -> String,
    shade: &dyn Fn(f64) -> RGBColor,
) -> DrawResult<DB> {
    let mut scale = ChartBuilder::on(area)
        .margin_top(60)
        .margin_bottom(50)
        .margin_left(10)
        .margin_right(40)
        .y_label_area_size(0)
        .right_y_label_area_size(45)
        .caption(caption, ("sans-serif", 14))
        .build_cartesian_2d(0f64..1.0, 0f64..top)?;
    scale
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(label)
        .label_style(("sans-serif", 13))
        .draw()?;
    scale.draw_series((0..100).map(|i| {
        let (a, b) = (top * i as f64 / 100.0, top * (i + 1) as f64 / 100.0);
        Rectangle::new([(0.0, a), (1.0, b)], shade((a + b) / 2.0).filled())
    }))?;
    Ok(())
}

/// The adversarial scenario the decision timeline and the trajectory figure show: the one
/// where the planners' accuracies differ most (ties to the first).
pub fn trajectory_scenario(run: &SuiteRun) -> Option<usize> {
    run.scenarios
        .iter()
        .filter(|s| s.adversarial)
        .map(|s| {
            let accs: Vec<f64> = run
                .records
                .iter()
                .filter(|r| r.scenario == s.index)
                .filter_map(scenario_accuracy)
                .collect();
            let spread = accs.iter().cloned().fold(f64::MIN, f64::max)
                - accs.iter().cloned().fold(f64::MAX, f64::min);
            (s.index, if accs.is_empty() { -1.0 } else { spread })
        })
        .fold(None, |best: Option<(usize, f64)>, (i, v)| match best {
            Some((_, b)) if b >= v => best,
            _ => Some((i, v)),
        })
        .map(|(i, _)| i)
}

fn decision_timeline<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &SuiteRun,
    planners: &[Column],
    scenario: usize,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let steps = run.config.sim.scored_steps;
    let rows = planners.len() + 1;
    let mut chart = ChartBuilder::on(root)
        .caption(
            format!(
                "Decision timeline of adversarial scenario {scenario} (bottom row: ground truth)"
            ),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(80)
        .build_cartesian_2d(0f64..steps as f64, 0f64..rows as f64)?;
    let labels: Vec<String> = std::iter::once("truth".to_string())
        .chain(planners.iter().map(|p| p.title().to_string()))
        .collect();
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("decision step")
        .x_labels(steps)
        .y_label_formatter(&|_| String::new())
        .label_style(("sans-serif", 14))
        .draw()?;
    for (row, label) in labels.iter().enumerate() {
        let (x, y) = chart.backend_coord(&(0.0, row as f64 + 0.5));
        root.draw_text(
            label,
            &("sans-serif", 14).into_text_style(root),
            (x - 70, y - 7),
        )?;
    }
    let truth_record = run.records.iter().find(|r| r.scenario == scenario);
    let mut cells: Vec<(usize, usize, RowAction)> = Vec::new();
    if let Some(r) = truth_record {
        for s in r.steps.iter().filter(|s| s.scored) {
            if let Some(a) = s.true_action {
                cells.push((0, s.step, a));
            }
        }
    }
    for (pi, p) in planners.iter().enumerate() {
        if let Some(r) = run
            .records
            .iter()
            .find(|r| r.scenario == scenario && r.planner == *p)
        {
            for s in r.steps.iter().filter(|s| s.scored) {
                cells.push((pi + 1, s.step, s.chosen_action));
            }
        }
    }
    for (row, step, a) in cells {
        if step >= steps {
            continue;
        }
        let (x, y) = (step as f64, row as f64);
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x + 0.05, y + 0.1), (x + 0.95, y + 0.9)],
            action_color(a).filled(),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            a.label().to_string(),
            (x + 0.12, y + 0.6),
            ("sans-serif", 11),
        )))?;
    }
    root.present()
}

fn reliability<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    report: &SuiteReport,
    planners: &[Column],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let (_, height) = root.dim_in_pixel();
    let (upper, lower) = root.split_vertically(height * 7 / 10);
    let mut chart = ChartBuilder::on(&upper)
        .caption("Reliability diagram", ("sans-serif", 22))
        .margin(20)
        .margin_bottom(5)
        .x_label_area_size(30)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..1.0, 0f64..1.0)?;
    chart
        .configure_mesh()
        .y_desc("accuracy")
        .label_style(("sans-serif", 14))
        .draw()?;
    chart.draw_series(DashedLineSeries::new(
        vec![(0.0, 0.0), (1.0, 1.0)],
        6,
        4,
        BLACK.stroke_width(1),
    ))?;
    for p in planners {
        let m = &report.planners[p.name()].all;
        let pts: Vec<(f64, f64)> = m
            .reliability
            .iter()
            .filter(|b| b.count > 0)
            .map(|b| (b.mean_confidence, b.accuracy))
            .collect();
        let c = color(*p);
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))?
            .label(format!("{} (ECE {:.3})", p.title(), m.ece))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 4, c.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .border_style(BLACK)
        .background_style(WHITE)
        .label_font(("sans-serif", 15))
        .draw()?;
    // How many decisions each bin holds, per planner (log scale): a point of the diagram
    // over a handful of decisions says little.
    let most = planners
        .iter()
        .flat_map(|p| {
            report.planners[p.name()]
                .all
                .reliability
                .iter()
                .map(|b| b.count)
        })
        .max()
        .unwrap_or(1)
        .max(1);
    let mut counts = ChartBuilder::on(&lower)
        .margin(20)
        .margin_top(0)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..1.0, (0.8f64..most as f64 * 1.5).log_scale())?;
    counts
        .configure_mesh()
        .x_desc("confidence")
        .y_desc("decisions in bin")
        .y_labels(4)
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 13))
        .draw()?;
    let k = planners.len().max(1) as f64;
    for (pi, p) in planners.iter().enumerate() {
        let c = color(*p);
        counts.draw_series(
            report.planners[p.name()]
                .all
                .reliability
                .iter()
                .filter(|b| b.count > 0)
                .map(|b| {
                    let w = (b.upper - b.lower) / k;
                    let x = b.lower + pi as f64 * w;
                    Rectangle::new(
                        [(x + 0.1 * w, 0.8), (x + 0.9 * w, b.count as f64)],
                        c.mix(0.8).filled(),
                    )
                }),
        )?;
    }
    root.present()
}

/// A road user's name and its (time, position) at each decision.
pub type Track = (String, Vec<(f64, (f64, f64))>);

/// One scenario of a run replayed with the actions one planner took in it, read off the
/// simulator at each decision: what the trajectory figure draws.
pub struct Replay {
    /// The scenario.
    pub scenario: usize,
    /// Whose decisions drove the ego.
    pub planner: Column,
    /// The junction.
    pub layout: Layout,
    /// Each road user (the ego first): its name and its (time, position) at each decision
    /// it was on the map.
    pub tracks: Vec<Track>,
    /// The ego's position at each decision, with the action it was told.
    pub decisions: Vec<((f64, f64), RowAction)>,
    /// Whether the replay met every recorded decision at its recorded time.
    pub faithful: bool,
}

impl Replay {
    /// `scenario` of `run` replayed with `planner`'s recorded actions (None if the run has
    /// no such record).
    pub fn of(run: &SuiteRun, scenario: usize, planner: Column) -> Option<Replay> {
        let record = run
            .records
            .iter()
            .find(|r| r.scenario == scenario && r.planner == planner)?;
        let s = run.scenarios.iter().find(|s| s.index == scenario)?;
        let mut world = ClosedLoop::new(s, &run.config);
        let layout = world.world().layout.clone();
        let mut tracks: Vec<Track> = Vec::new();
        let mut decisions = Vec::new();
        let mut faithful = true;
        for step in &record.steps {
            if !world.next_decision() || (world.world().time - step.time_s).abs() > 1e-6 {
                faithful = false;
                break;
            }
            let w = world.world();
            for (i, v) in w.vehicles.iter().enumerate() {
                let name = if i == 0 {
                    "ego".to_string()
                } else {
                    format!("{:?} {i}", v.class()).to_lowercase()
                };
                push_point(&mut tracks, name, w.time, w.vehicle_position(i));
            }
            for p in 0..w.pedestrians.len() {
                if w.pedestrians[p].walked > 0.0 || w.pedestrian_on_crosswalk(p) {
                    push_point(
                        &mut tracks,
                        format!("pedestrian {p}"),
                        w.time,
                        w.pedestrian_position(p),
                    );
                }
            }
            decisions.push((w.vehicle_position(0), step.chosen_action));
            world.apply(DecisionRecord::acted(step.chosen_action), &|_| None);
        }
        Some(Replay {
            scenario,
            planner,
            layout,
            tracks,
            decisions,
            faithful,
        })
    }
}

fn push_point(tracks: &mut Vec<Track>, name: String, t: f64, at: (f64, f64)) {
    match tracks.iter_mut().find(|(n, _)| *n == name) {
        Some((_, points)) => points.push((t, at)),
        None => tracks.push((name, vec![(t, at)])),
    }
}

/// The junction's roads, box, crosswalks and stop lines on `chart`, roads drawn out to
/// past `half` metres.
fn draw_junction<DB: DrawingBackend>(
    chart: &mut ChartContext<
        '_,
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    layout: &Layout,
    half: f64,
) -> DrawResult<DB> {
    let road = RGBColor(228, 228, 228);
    let markings = layout.markings(half * 1.5);
    for m in &markings {
        chart.draw_series(std::iter::once(Polygon::new(
            m.road.to_vec(),
            road.filled(),
        )))?;
    }
    chart.draw_series(std::iter::once(Polygon::new(
        layout.box_polygon().to_vec(),
        RGBColor(214, 214, 214).filled(),
    )))?;
    for m in &markings {
        if let Some(outline) = m.crosswalk {
            let mut closed = outline.to_vec();
            closed.push(outline[0]);
            chart.draw_series(std::iter::once(PathElement::new(
                closed,
                RGBColor(100, 170, 100).stroke_width(1),
            )))?;
        }
        chart.draw_series(std::iter::once(PathElement::new(
            m.stop_line.to_vec(),
            RGBColor(200, 50, 50).stroke_width(3),
        )))?;
    }
    Ok(())
}

fn trajectories<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    replay: &Replay,
) -> DrawResult<DB> {
    use plotters::style::colors::colormaps::{ColorMap, ViridisRGB};
    root.fill(&WHITE)?;
    let (width, _) = root.dim_in_pixel();
    let (main, bar) = root.split_horizontally(width.saturating_sub(110));
    let half = 32.0;
    let mut chart = ChartBuilder::on(&main)
        .caption(
            format!(
                "Adversarial scenario {}: paths from above ({} decisions)",
                replay.scenario,
                replay.planner.title()
            ),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d(-half..half, -half..half)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style(("sans-serif", 13))
        .draw()?;
    draw_junction(&mut chart, &replay.layout, half)?;
    let end = replay
        .tracks
        .iter()
        .flat_map(|(_, p)| p.iter().map(|(t, _)| *t))
        .fold(0.0f64, f64::max)
        .max(1e-9);
    let shade = |t: f64| ViridisRGB.get_color((t / end) as f32);
    for (name, points) in &replay.tracks {
        for pair in points.windows(2) {
            let c = shade(pair[0].0);
            chart.draw_series(std::iter::once(PathElement::new(
                vec![pair[0].1, pair[1].1],
                c.stroke_width(if name == "ego" { 3 } else { 2 }),
            )))?;
        }
        chart.draw_series(
            points
                .iter()
                .map(|(t, p)| Circle::new(*p, 2, shade(*t).filled())),
        )?;
        if let Some((_, first)) = points.first() {
            // The name beside where the road user entered, pulled in from the edge.
            let at = (
                first.0.clamp(-half + 1.0, half - 7.0),
                first.1.clamp(-half + 2.0, half - 1.0) + 1.0,
            );
            chart.draw_series(std::iter::once(Text::new(
                name.clone(),
                at,
                ("sans-serif", 13),
            )))?;
        }
    }
    // The decision points: the ego where it was told each action.
    for (at, action) in &replay.decisions {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(at.0 - 0.45, at.1 - 0.45), (at.0 + 0.45, at.1 + 0.45)],
            action_color(*action).filled(),
        )))?;
    }
    for (k, action) in [RowAction::Stop, RowAction::Yield, RowAction::Go]
        .into_iter()
        .enumerate()
    {
        let y = half - 2.0 - 2.2 * k as f64;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(-half + 1.0, y - 0.6), (-half + 2.2, y + 0.6)],
            action_color(action).filled(),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("ego told {}", action.label()),
            (-half + 3.0, y + 0.7),
            ("sans-serif", 13),
        )))?;
    }
    colour_bar(&bar, "time (s)", end, &|v| format!("{v:.0}"), &shade)?;
    root.present()
}

/// Draws `name` as `dir/name.svg` and, when a font is available, `dir/name.png`.
macro_rules! both {
    ($written:expr, $dir:expr, $name:literal, $size:expr, |$root:ident| $draw:expr) => {{
        let svg = $dir.join(concat!($name, ".svg"));
        {
            let $root = SVGBackend::new(&svg, $size).into_drawing_area();
            $draw.map_err(|e| FigureError::Draw {
                figure: $name,
                message: e.to_string(),
            })?;
        }
        $written.files.push(svg);
        if $written.png_skipped.is_none() {
            let png = $dir.join(concat!($name, ".png"));
            {
                let $root = BitMapBackend::new(&png, $size).into_drawing_area();
                $draw.map_err(|e| FigureError::Draw {
                    figure: $name,
                    message: e.to_string(),
                })?;
            }
            $written.files.push(png);
        }
    }};
}

/// Writes every figure of `run` into `dir`.
pub fn write_all(run: &SuiteRun, report: &SuiteReport, dir: &Path) -> Result<Written, FigureError> {
    let planners = planners_in(run);
    let mut written = Written {
        png_skipped: crate::fonts::register().err(),
        ..Written::default()
    };
    both!(written, dir, "radar", (900, 760), |root| radar(
        &root, report, &planners
    ));
    both!(written, dir, "processing_time", (900, 600), |root| {
        processing(&root, run, report, &planners)
    });
    let height = (24 * run.scenarios.len() as u32 + 120).clamp(400, 2400);
    both!(written, dir, "heatmap", (700, height), |root| heatmap(
        &root, run, &planners
    ));
    if let Some(scenario) = trajectory_scenario(run) {
        both!(written, dir, "decision_timeline", (1100, 420), |root| {
            decision_timeline(&root, run, &planners, scenario)
        });
        let driver = planners
            .iter()
            .copied()
            .find(|p| p.name() == "qmdp")
            .or_else(|| planners.first().copied());
        if let Some(replayed) = driver.and_then(|p| Replay::of(run, scenario, p)) {
            both!(written, dir, "trajectories", (900, 900), |root| {
                trajectories(&root, &replayed)
            });
        }
    }
    both!(written, dir, "reliability", (760, 700), |root| reliability(
        &root, report, &planners
    ));
    Ok(written)
}

/// One point of a load sweep: a planner's sessions at one concurrency.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoadPoint {
    /// The planner.
    pub planner: String,
    /// Sessions at once.
    pub concurrency: usize,
    /// Decisions per second.
    pub decisions_per_s: f64,
    /// Round-trip latency percentiles, milliseconds.
    pub p50_ms: f64,
    /// 99th percentile, milliseconds.
    pub p99_ms: f64,
    /// Share of answers that were deadline fallbacks.
    pub fallback_share: f64,
    /// Share of answers whose round trip took longer than the session's deadline.
    #[serde(default)]
    pub late_share: f64,
    /// Sessions refused at capacity, against the sessions run to the end.
    #[serde(default)]
    pub refused: u64,
    /// Sessions run to the end.
    #[serde(default)]
    pub sessions: u64,
}

/// One planner's points of a sweep, by concurrency.
fn sweep_series<'a>(points: &'a [LoadPoint], name: &str) -> Vec<&'a LoadPoint> {
    let mut v: Vec<&LoadPoint> = points.iter().filter(|p| p.planner == name).collect();
    v.sort_by_key(|p| p.concurrency);
    v
}

/// Throughput (left), p50 / p99 latency (middle, log scale) and the shares of answers
/// that were deadline fallbacks or late (right) against concurrency (log scale), one
/// colour per planner.
fn load_sweep<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    points: &[LoadPoint],
    caption: &str,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let root = root.titled(caption, ("sans-serif", 20))?;
    let third = root.dim_in_pixel().0 / 3;
    let (left, rest) = root.split_horizontally(third);
    let (right, missed) = rest.split_horizontally(third);
    let mut planners: Vec<&str> = Vec::new();
    for p in points {
        if !planners.contains(&p.planner.as_str()) {
            planners.push(&p.planner);
        }
    }
    let most = points.iter().map(|p| p.concurrency).max().unwrap_or(1) as f64;
    let x = 0.8f64..most * 1.25;
    let top = points.iter().map(|p| p.decisions_per_s).fold(1.0, f64::max) * 1.1;
    let series = |name: &str| sweep_series(points, name);
    let mut chart = ChartBuilder::on(&left)
        .caption("throughput", ("sans-serif", 17))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x.clone().log_scale(), 0.0..top)?;
    chart
        .configure_mesh()
        .x_desc("sessions at once")
        .y_desc("decisions per second")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, name) in planners.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let line: Vec<(f64, f64)> = series(name)
            .iter()
            .map(|p| (p.concurrency as f64, p.decisions_per_s))
            .collect();
        chart
            .draw_series(LineSeries::new(line.clone(), c.stroke_width(2)))?
            .label(name.to_string())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        chart.draw_series(line.iter().map(|&p| Circle::new(p, 3, c.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .border_style(BLACK)
        .background_style(WHITE)
        .label_font(("sans-serif", 14))
        .draw()?;
    let (low, high) = points.iter().fold((f64::MAX, 0.0f64), |(lo, hi), p| {
        (lo.min(p.p50_ms.max(1e-3)), hi.max(p.p99_ms))
    });
    let (low, high) = if low <= high {
        (low / 1.5, high * 1.5)
    } else {
        (0.01, 10.0)
    };
    let mut chart = ChartBuilder::on(&right)
        .caption("latency: p50 solid, p99 dashed", ("sans-serif", 17))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x.clone().log_scale(), (low..high).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("sessions at once")
        .y_desc("round trip of a frame")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| duration_label(*v / 1e3))
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, name) in planners.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let s = series(name);
        let p50: Vec<(f64, f64)> = s
            .iter()
            .map(|p| (p.concurrency as f64, p.p50_ms.max(low)))
            .collect();
        let p99: Vec<(f64, f64)> = s
            .iter()
            .map(|p| (p.concurrency as f64, p.p99_ms.max(low)))
            .collect();
        chart.draw_series(LineSeries::new(p50, c.stroke_width(2)))?;
        chart.draw_series(DashedLineSeries::new(p99, 6, 4, c.stroke_width(2)))?;
    }
    shares_panel(&missed, points, &planners, x)?;
    root.present()
}

/// The load sweep's third panel: the shares of answers that were deadline fallbacks
/// (solid) and that came back after their deadline (dashed), per planner.
fn shares_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    points: &[LoadPoint],
    planners: &[&str],
    x: std::ops::Range<f64>,
) -> DrawResult<DB> {
    let series = |name: &str| sweep_series(points, name);
    let worst = points
        .iter()
        .map(|p| 100.0 * p.fallback_share.max(p.late_share))
        .fold(1.0, f64::max)
        * 1.1;
    let mut chart = ChartBuilder::on(area)
        .caption("fallbacks solid, late dashed", ("sans-serif", 17))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x.log_scale(), 0.0..worst)?;
    chart
        .configure_mesh()
        .x_desc("sessions at once")
        .y_desc("% of answers")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .label_style(("sans-serif", 13))
        .draw()?;
    for (i, name) in planners.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let s = series(name);
        let share = |f: fn(&LoadPoint) -> f64| -> Vec<(f64, f64)> {
            s.iter()
                .map(|p| (p.concurrency as f64, 100.0 * f(p)))
                .collect()
        };
        chart.draw_series(LineSeries::new(
            share(|p| p.fallback_share),
            c.stroke_width(2),
        ))?;
        chart.draw_series(DashedLineSeries::new(
            share(|p| p.late_share),
            6,
            4,
            c.stroke_width(2),
        ))?;
    }
    Ok(())
}

/// Writes `load_sweep.svg` and `load_sweep.png` of `points` into `dir`.
pub fn write_load_sweep(
    points: &[LoadPoint],
    dir: &Path,
    caption: &str,
) -> Result<Written, FigureError> {
    let mut written = Written {
        png_skipped: crate::fonts::register().err(),
        ..Written::default()
    };
    both!(written, dir, "load_sweep", (1500, 520), |root| load_sweep(
        &root, points, caption
    ));
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::suite::{PerceptionPath, SuiteConfig, run_suite};
    use crate::pipeline::PlannerKind;
    use crate::sim::scenario::{GeneratorConfig, SuiteSeed, suite};

    #[test]
    fn the_load_sweep_draws_every_planner() {
        let point = |planner: &str, concurrency, rate| LoadPoint {
            planner: planner.into(),
            concurrency,
            decisions_per_s: rate,
            p50_ms: 0.4 * concurrency as f64,
            p99_ms: concurrency as f64,
            fallback_share: 0.0,
            late_share: 0.0,
            refused: 0,
            sessions: 10,
        };
        let points = vec![
            point("fsm", 1, 1900.0),
            point("fsm", 16, 4200.0),
            point("despot", 1, 1000.0),
            point("despot", 16, 1500.0),
        ];
        let dir = std::env::temp_dir().join(format!("rowguard-sweep-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let written = write_load_sweep(&points, &dir, "a sweep").unwrap();
        let svg = std::fs::read_to_string(dir.join("load_sweep.svg")).unwrap();
        for text in [
            "fsm",
            "despot",
            "a sweep",
            "sessions at once",
            "fallbacks solid",
        ] {
            assert!(svg.contains(text), "{text}");
        }
        assert!(written.files.iter().any(|f| f.ends_with("load_sweep.svg")));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn the_trajectory_replay_meets_every_recorded_decision() {
        let scenarios = suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60)
            .into_iter()
            .filter(|s| s.adversarial)
            .take(2)
            .collect();
        let config = SuiteConfig {
            perception_path: PerceptionPath::Ideal,
            ..SuiteConfig::default()
        };
        let column = Column::Planner(PlannerKind::Fsm);
        let run = run_suite("paper60", scenarios, &[column], &config, 1, &|| {}).unwrap();
        for record in &run.records {
            let replay = Replay::of(&run, record.scenario, column).unwrap();
            assert!(replay.faithful, "scenario {}", record.scenario);
            assert_eq!(replay.decisions.len(), record.steps.len());
            let ego = &replay.tracks[0];
            assert_eq!(ego.0, "ego");
            assert_eq!(ego.1.len(), record.steps.len());
            // Positions are at the recorded decision times, and the ego moves.
            for (point, step) in ego.1.iter().zip(&record.steps) {
                assert!((point.0 - step.time_s).abs() < 1e-9);
            }
            let (first, last) = (ego.1[0].1, ego.1.last().unwrap().1);
            assert!((first.0 - last.0).hypot(first.1 - last.1) > 5.0);
            assert!(replay.tracks.len() >= 2, "the other road users are drawn");
        }
        assert!(Replay::of(&run, 999, column).is_none());
    }
}
