//! The paper's figures, drawn with plotters as SVG and PNG.
//!
//! * `radar`: the normalised metrics of each planner (min–max over the planners; for the
//!   metrics where lower is better the scale is flipped, so outward is always better);
//! * `processing_time`: mean decision time against real-time fraction, with the deadline;
//! * `heatmap`: per-scenario action accuracy, adversarial rows first, a dashed divider;
//! * `trajectories`: each planner's actions on one adversarial scenario against the oracle;
//! * `reliability`: the reliability diagram of each planner's confidence.
//!
//! PNG text needs a TrueType font: DejaVu Sans is looked up in the usual places (or taken
//! from `ROWGUARD_FONT`); without one the PNGs are skipped and the SVGs still written.

use super::metrics::{PlannerMetrics, scenario_accuracy};
use super::report::{SuiteReport, planners_in, records_of};
use super::suite::{Column, SuiteRun};
use crate::pomdp::right_of_way::RowAction;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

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

const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers a font for bitmap text once; `Err` says why none could be.
fn font() -> Result<(), String> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let candidates: Vec<String> = std::env::var("ROWGUARD_FONT")
            .into_iter()
            .chain(FONT_PATHS.iter().map(|s| s.to_string()))
            .collect();
        for path in &candidates {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font found (tried ROWGUARD_FONT and {})",
            FONT_PATHS.join(", ")
        ))
    })
    .clone()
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

/// The radar chart's axes: name, value, and whether higher is better.
fn radar_axes(m: &PlannerMetrics) -> Vec<(&'static str, f64, bool)> {
    vec![
        ("Action acc.", m.action_accuracy, true),
        ("Intent acc.", m.intent_accuracy.unwrap_or(0.0), true),
        ("Collision-free", m.collision_free_rate, true),
        ("Flow eff.", m.flow_efficiency, true),
        ("Time to comp.", m.time_to_completion_s, false),
        ("Process. time", m.processing_time_s, false),
        ("Throughput", m.throughput, true),
        ("Real-time frac.", m.real_time_fraction, true),
    ]
}

fn radar<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    report: &SuiteReport,
    planners: &[Column],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let root = root.titled("Normalised metrics (outward is better)", ("sans-serif", 22))?;
    let mut chart = ChartBuilder::on(&root)
        .margin(40)
        .build_cartesian_2d(-1.45f64..1.45, -1.25f64..1.25)?;
    let axes: Vec<Vec<(&str, f64, bool)>> = planners
        .iter()
        .map(|p| radar_axes(&report.planners[p.name()].all))
        .collect();
    let n = axes.first().map_or(0, |a| a.len());
    let angle =
        |i: usize| std::f64::consts::FRAC_PI_2 - i as f64 * std::f64::consts::TAU / n as f64;
    for ring in [0.25, 0.5, 0.75, 1.0] {
        let pts: Vec<(f64, f64)> = (0..=n)
            .map(|i| (ring * angle(i % n).cos(), ring * angle(i % n).sin()))
            .collect();
        chart.draw_series(LineSeries::new(pts, RGBColor(210, 210, 210)))?;
    }
    for (i, (name, _, _)) in axes[0].iter().enumerate() {
        let (x, y) = (angle(i).cos(), angle(i).sin());
        chart.draw_series(LineSeries::new(
            vec![(0.0, 0.0), (x, y)],
            RGBColor(190, 190, 190),
        ))?;
        chart.draw_series(std::iter::once(Text::new(
            name.to_string(),
            (1.12 * x - 0.18, 1.12 * y + 0.04),
            ("sans-serif", 15),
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
    let mut chart = ChartBuilder::on(root)
        .caption("Processing time vs real-time fraction", ("sans-serif", 22))
        .margin(20)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0f64..deadline * 1.3, 0.0f64..1.05)?;
    chart
        .configure_mesh()
        .x_desc("mean decision time (s)")
        .y_desc("fraction within the deadline")
        .label_style(("sans-serif", 14))
        .draw()?;
    chart.draw_series(DashedLineSeries::new(
        vec![(deadline, 0.0), (deadline, 1.05)],
        6,
        4,
        BLACK.stroke_width(1),
    ))?;
    for p in planners {
        let m = &report.planners[p.name()].all;
        let lat: Vec<f64> = records_of(run, *p)
            .iter()
            .flat_map(|r| r.steps.iter().map(|s| s.latency_s))
            .collect();
        let mean = m.processing_time_s;
        let sd =
            (lat.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lat.len().max(1) as f64).sqrt();
        let c = color(*p);
        chart.draw_series(std::iter::once(PathElement::new(
            vec![
                ((mean - sd).max(0.0), m.real_time_fraction),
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
            .label(p.title())
            .legend(move |(x, y)| Cross::new((x + 8, y), 5, c.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .border_style(BLACK)
        .background_style(WHITE)
        .label_font(("sans-serif", 15))
        .draw()?;
    root.present()
}

fn heatmap<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    run: &SuiteRun,
    planners: &[Column],
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let n = run.scenarios.len();
    let adversarial = run.scenarios.iter().filter(|s| s.adversarial).count();
    let mut chart = ChartBuilder::on(root)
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
        root.draw_text(
            p.title(),
            &("sans-serif", 14).into_text_style(root),
            (x - 22, y + 8),
        )?;
    }
    for (pi, p) in planners.iter().enumerate() {
        for r in records_of(run, *p) {
            let acc = scenario_accuracy(r).unwrap_or(0.0);
            let row = (n - 1 - r.scenario) as f64;
            // From red (0 %) through yellow (50 %) to green (100 %).
            let shade = if acc < 0.5 {
                RGBColor(215, (60.0 + 330.0 * acc) as u8, 40)
            } else {
                RGBColor(
                    (215.0 - 350.0 * (acc - 0.5)) as u8,
                    (225.0 - 60.0 * (acc - 0.5)) as u8,
                    40,
                )
            };
            chart.draw_series(std::iter::once(Rectangle::new(
                [
                    (pi as f64 + 0.03, row + 0.05),
                    (pi as f64 + 0.97, row + 0.95),
                ],
                shade.filled(),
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
    root.present()
}

/// The adversarial scenario the trajectory figure shows: the one where the planners'
/// accuracies differ most (ties to the first).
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

fn trajectories<DB: DrawingBackend>(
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
            format!("Decisions on adversarial scenario {scenario} (bottom row: ground truth)"),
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
    let mut chart = ChartBuilder::on(root)
        .caption("Reliability diagram", ("sans-serif", 22))
        .margin(20)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(0f64..1.0, 0f64..1.0)?;
    chart
        .configure_mesh()
        .x_desc("confidence")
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
        png_skipped: font().err(),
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
        both!(written, dir, "trajectories", (1100, 420), |root| {
            trajectories(&root, run, &planners, scenario)
        });
    }
    both!(written, dir, "reliability", (760, 700), |root| reliability(
        &root, report, &planners
    ));
    Ok(written)
}
