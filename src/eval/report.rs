//! The suite's written outputs: the paper's Table 1 as Markdown, `results.json` and
//! `steps.csv`.

use super::metrics::{PlannerMetrics, planner_metrics, scenario_accuracy};
use super::suite::{Column, ScenarioRecord, SuiteRun};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;

/// Metrics of one planner: over the whole suite, and split by adversarial and normal
/// scenarios.
#[derive(Clone, Debug, Serialize)]
pub struct PlannerSummary {
    /// Over every scenario (the figures results.json's consumers read at the top level).
    #[serde(flatten)]
    pub all: PlannerMetrics,
    /// Over the adversarial scenarios.
    pub adversarial: PlannerMetrics,
    /// Over the others.
    pub normal: PlannerMetrics,
}

/// One scenario's line in results.json.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioSummary {
    /// Position in the suite.
    pub scenario: usize,
    /// Whether it is adversarial.
    pub adversarial: bool,
    /// What happens in it.
    pub description: String,
    /// Per planner: action accuracy, ego collisions, completion time.
    pub planners: BTreeMap<String, ScenarioOutcome>,
}

/// One planner's outcome on one scenario.
#[derive(Clone, Debug, Serialize)]
pub struct ScenarioOutcome {
    /// Fraction of scored steps right.
    pub action_accuracy: Option<f64>,
    /// Collisions of the ego.
    pub ego_collisions: usize,
    /// Near misses of the ego.
    pub ego_near_misses: usize,
    /// When everyone had cleared, seconds.
    pub completion_time_s: f64,
    /// When the ego cleared the junction, seconds (`None`: it never did).
    pub ego_clear_s: Option<f64>,
    /// When the ego cleared it driven by the oracle-driven reference, seconds.
    pub reference_clear_s: Option<f64>,
    /// The reference cleared and this planner did not: a deadlock, as the safety table
    /// counts it.
    pub deadlock: bool,
}

/// `results.json`.
#[derive(Clone, Debug, Serialize)]
pub struct SuiteReport {
    /// The suite's seed as given (`paper60` or a number).
    pub seed: String,
    /// Number of scenarios.
    pub scenarios: usize,
    /// Metrics by planner name.
    pub planners: BTreeMap<String, PlannerSummary>,
    /// Per-scenario outcomes.
    pub per_scenario: Vec<ScenarioSummary>,
    /// The settings the run used.
    pub config: super::suite::SuiteConfig,
}

/// The records of one planner.
pub fn records_of(run: &SuiteRun, planner: Column) -> Vec<&ScenarioRecord> {
    run.records
        .iter()
        .filter(|r| r.planner == planner)
        .collect()
}

/// The planners present in a run, in the paper's order.
pub fn planners_in(run: &SuiteRun) -> Vec<Column> {
    Column::ALL
        .iter()
        .copied()
        .filter(|p| run.records.iter().any(|r| r.planner == *p))
        .collect()
}

/// Computes the report of a run.
pub fn summarise(run: &SuiteRun) -> SuiteReport {
    let deadline = run.config.session.deadline;
    let mut planners = BTreeMap::new();
    for p in planners_in(run) {
        let all = records_of(run, p);
        let adversarial: Vec<&ScenarioRecord> =
            all.iter().copied().filter(|r| r.adversarial).collect();
        let normal: Vec<&ScenarioRecord> = all.iter().copied().filter(|r| !r.adversarial).collect();
        planners.insert(
            p.name().to_string(),
            PlannerSummary {
                all: planner_metrics(&all, deadline),
                adversarial: planner_metrics(&adversarial, deadline),
                normal: planner_metrics(&normal, deadline),
            },
        );
    }
    let per_scenario = run
        .scenarios
        .iter()
        .map(|s| ScenarioSummary {
            scenario: s.index,
            adversarial: s.adversarial,
            description: s.describe(),
            planners: run
                .records
                .iter()
                .filter(|r| r.scenario == s.index)
                .map(|r| {
                    (
                        r.planner.name().to_string(),
                        ScenarioOutcome {
                            action_accuracy: scenario_accuracy(r),
                            ego_collisions: r.ego_collisions,
                            ego_near_misses: r.ego_near_misses,
                            completion_time_s: r.completion_time_s,
                            ego_clear_s: r.ego_clear_s(),
                            reference_clear_s: r.reference_ego_clear_s(),
                            deadlock: r.deadlocked(),
                        },
                    )
                })
                .collect(),
        })
        .collect();
    SuiteReport {
        seed: run.seed.clone(),
        scenarios: run.scenarios.len(),
        planners,
        per_scenario,
        config: run.config.clone(),
    }
}

/// How a metric row is shown in the table.
struct Row {
    label: &'static str,
    higher_is_better: bool,
    value: fn(&PlannerMetrics) -> Option<f64>,
    format: fn(f64) -> String,
}

fn percent(x: f64) -> String {
    format!("{:.1}", 100.0 * x)
}

fn rows() -> Vec<Row> {
    vec![
        Row {
            label: "Action Accuracy (%)",
            higher_is_better: true,
            value: |m| Some(m.action_accuracy),
            format: percent,
        },
        Row {
            label: "Intent Accuracy (%)",
            higher_is_better: true,
            value: |m| m.intent_accuracy,
            format: percent,
        },
        Row {
            label: "Collision-Free Rate (%)",
            higher_is_better: true,
            value: |m| Some(m.collision_free_rate),
            format: percent,
        },
        Row {
            label: "Flow Efficiency (%)",
            higher_is_better: true,
            value: |m| Some(m.flow_efficiency),
            format: percent,
        },
        Row {
            label: "Avg. Time to Comp. (s)",
            higher_is_better: false,
            value: |m| Some(m.time_to_completion_s),
            format: |x| format!("{x:.2}"),
        },
        Row {
            label: "Avg. Process. Time (s)",
            higher_is_better: false,
            value: |m| Some(m.processing_time_s),
            format: |x| format!("{x:.5}"),
        },
        Row {
            label: "Throughput (veh/s)",
            higher_is_better: true,
            value: |m| Some(m.throughput),
            format: |x| format!("{x:.3}"),
        },
        Row {
            label: "Real-Time Fraction",
            higher_is_better: true,
            value: |m| Some(m.real_time_fraction),
            format: |x| format!("{x:.3}"),
        },
        Row {
            label: "Near-Miss Recovery (%)",
            higher_is_better: true,
            value: |m| m.near_miss_recovery,
            format: percent,
        },
        Row {
            label: "ECE",
            higher_is_better: false,
            value: |m| Some(m.ece),
            format: |x| format!("{x:.3}"),
        },
        Row {
            label: "p99 Process. Time (s)",
            higher_is_better: false,
            value: |m| Some(m.p99_processing_time_s),
            format: |x| format!("{x:.5}"),
        },
    ]
}

/// The paper's Table 1 layout: metrics as rows, planners as columns, the best value of
/// each row in bold.
pub fn table_markdown(
    report: &SuiteReport,
    pick: fn(&PlannerSummary) -> &PlannerMetrics,
) -> String {
    let names: Vec<&String> = Column::ALL
        .iter()
        .map(|p| p.name().to_string())
        .filter_map(|n| report.planners.keys().find(|k| **k == n))
        .collect();
    let mut out = String::new();
    let titles: Vec<&str> = names
        .iter()
        .map(|n| n.parse::<Column>().map(|p| p.title()).unwrap_or("?"))
        .collect();
    let _ = writeln!(out, "| Metric | {} |", titles.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(names.len()));
    for row in rows() {
        let values: Vec<Option<f64>> = names
            .iter()
            .map(|n| (row.value)(pick(&report.planners[*n])))
            .collect();
        let best = values
            .iter()
            .flatten()
            .copied()
            .fold(None, |b: Option<f64>, v| match b {
                None => Some(v),
                Some(b) if (row.higher_is_better && v > b) || (!row.higher_is_better && v < b) => {
                    Some(v)
                }
                b => b,
            });
        let cells: Vec<String> = values
            .iter()
            .map(|v| match v {
                None => "n/a".to_string(),
                Some(v) if Some(*v) == best && values.iter().flatten().count() > 1 => {
                    format!("**{}**", (row.format)(*v))
                }
                Some(v) => (row.format)(*v),
            })
            .collect();
        let arrow = if row.higher_is_better { "↑" } else { "↓" };
        let _ = writeln!(out, "| {arrow} {} | {} |", row.label, cells.join(" | "));
    }
    out
}

/// The whole table.md: all scenarios, then the adversarial and normal splits.
pub fn table_document(report: &SuiteReport) -> String {
    format!(
        "# Planner performance: seed {}, {} scenarios\n\n{}\n## Adversarial scenarios\n\n{}\n## Normal scenarios\n\n{}",
        report.seed,
        report.scenarios,
        table_markdown(report, |s| &s.all),
        table_markdown(report, |s| &s.adversarial),
        table_markdown(report, |s| &s.normal),
    )
}

/// Writes `steps.csv`: one row per scenario, planner and decision.
pub fn write_steps_csv(run: &SuiteRun, path: &Path) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    writeln!(
        f,
        "scenario,adversarial,planner,step,time_s,scored,true_action,chosen_action,confidence,latency_s,simulations,intents_correct,intents_total,safety_override,safety_gap_s"
    )?;
    for r in &run.records {
        for s in &r.steps {
            let correct = s.intents.iter().filter(|(_, t, g)| Some(*t) == *g).count();
            writeln!(
                f,
                "{},{},{},{},{:.1},{},{},{},{:.4},{:.6},{},{},{},{},{}",
                r.scenario,
                r.adversarial,
                r.planner.name(),
                s.step,
                s.time_s,
                s.scored,
                s.true_action.map_or("", |a| a.label()),
                s.chosen_action.label(),
                s.confidence,
                s.latency_s,
                s.simulations,
                correct,
                s.intents.len(),
                // The reason, without the commas a CSV field cannot hold.
                s.safety_override
                    .as_deref()
                    .map_or(String::new(), |r| r.replace(',', ";")),
                s.safety_gap_s.map_or(String::new(), |g| format!("{g:.2}")),
            )?;
        }
    }
    f.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_best_value_of_each_row_is_bold() {
        let mut m = PlannerMetrics {
            action_accuracy: 0.5,
            intent_accuracy: Some(0.5),
            collision_free_rate: 1.0,
            flow_efficiency: 0.5,
            time_to_completion_s: 10.0,
            processing_time_s: 0.01,
            p99_processing_time_s: 0.02,
            throughput: 0.1,
            real_time_fraction: 1.0,
            near_miss_recovery: None,
            ece: 0.1,
            reliability: vec![],
            scored_steps: 1,
            decisions: 1,
            scenarios: 1,
            belief_update_s: 0.0,
            fallbacks: 0,
        };
        let summary = |m: &PlannerMetrics| PlannerSummary {
            all: m.clone(),
            adversarial: m.clone(),
            normal: m.clone(),
        };
        let mut planners = BTreeMap::new();
        planners.insert("fsm".to_string(), summary(&m));
        m.action_accuracy = 0.9;
        m.time_to_completion_s = 12.0;
        planners.insert("pomcp".to_string(), summary(&m));
        let report = SuiteReport {
            seed: "1".into(),
            scenarios: 1,
            planners,
            per_scenario: vec![],
            config: Default::default(),
        };
        let t = table_markdown(&report, |s| &s.all);
        assert!(t.starts_with("| Metric | FSM | POMCP |"));
        assert!(
            t.contains("| ↑ Action Accuracy (%) | 50.0 | **90.0** |"),
            "{t}"
        );
        assert!(
            t.contains("| ↓ Avg. Time to Comp. (s) | **10.00** | 12.00 |"),
            "{t}"
        );
        assert!(
            t.contains("| ↑ Near-Miss Recovery (%) | n/a | n/a |"),
            "{t}"
        );
    }
}
