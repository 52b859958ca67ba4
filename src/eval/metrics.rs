//! The suite's metrics, each computed from the run records (definitions in
//! `docs/METRICS.md`). Fractions are in [0, 1]; a metric with nothing to measure is `None`.

use super::suite::{ScenarioRecord, StepRecord};
use serde::{Deserialize, Serialize};
use std::time::Duration;

/// Seconds a vehicle may take beyond its clearance time in the oracle-driven run and still
/// count as flowing.
pub const FLOW_TOLERANCE_S: f64 = 1.0;

/// Number of equal-width confidence bins of the calibration metrics.
pub const CALIBRATION_BINS: usize = 10;

/// One bin of a reliability diagram.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CalibrationBin {
    /// Lower edge of the confidence bin.
    pub lower: f64,
    /// Upper edge.
    pub upper: f64,
    /// Scored steps whose confidence falls in it.
    pub count: usize,
    /// Their mean confidence.
    pub mean_confidence: f64,
    /// The fraction of them that were right.
    pub accuracy: f64,
}

/// The metrics of one planner over a set of scenario records.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerMetrics {
    /// Scored steps whose action matched the oracle's.
    pub action_accuracy: f64,
    /// Predicted intents that matched the true intents, over every vehicle at every scored
    /// step.
    pub intent_accuracy: Option<f64>,
    /// Scenarios in which the ego collided with nobody.
    pub collision_free_rate: f64,
    /// Vehicles that cleared no later than in the oracle-driven run (plus a tolerance).
    pub flow_efficiency: f64,
    /// Mean time until every vehicle had cleared (the cap if one had not), seconds.
    pub time_to_completion_s: f64,
    /// Mean wall-clock time of a decision, seconds.
    pub processing_time_s: f64,
    /// 99th percentile of the decision time, seconds.
    pub p99_processing_time_s: f64,
    /// Vehicles cleared per second of simulated time.
    pub throughput: f64,
    /// Decisions within the deadline.
    pub real_time_fraction: f64,
    /// Of the ego's dangerous encounters (near misses and collisions), the share that did
    /// not end in a collision.
    pub near_miss_recovery: Option<f64>,
    /// Expected calibration error of the confidence over the scored steps.
    pub ece: f64,
    /// The reliability diagram behind `ece`.
    pub reliability: Vec<CalibrationBin>,
    /// Scored steps.
    pub scored_steps: usize,
    /// Decisions in all.
    pub decisions: usize,
    /// Scenarios.
    pub scenarios: usize,
    /// Mean wall-clock time of a belief update, seconds.
    pub belief_update_s: f64,
    /// Decisions that fell back to YIELD because the planner failed.
    pub fallbacks: usize,
}

fn scored<'a>(records: &'a [&'a ScenarioRecord]) -> impl Iterator<Item = &'a StepRecord> {
    records
        .iter()
        .flat_map(|r| r.steps.iter())
        .filter(|s| s.scored)
}

/// Action accuracy over scored steps.
pub fn action_accuracy(records: &[&ScenarioRecord]) -> f64 {
    let (mut right, mut total) = (0usize, 0usize);
    for s in scored(records) {
        total += 1;
        right += (s.true_action == Some(s.chosen_action)) as usize;
    }
    ratio(right, total).unwrap_or(0.0)
}

/// Intent accuracy over every (scored step, vehicle).
pub fn intent_accuracy(records: &[&ScenarioRecord]) -> Option<f64> {
    let (mut right, mut total) = (0usize, 0usize);
    for s in scored(records) {
        for (_, truth, guess) in &s.intents {
            total += 1;
            right += (Some(*truth) == *guess) as usize;
        }
    }
    ratio(right, total)
}

fn ratio(a: usize, b: usize) -> Option<f64> {
    (b > 0).then(|| a as f64 / b as f64)
}

/// The reliability diagram and its expected calibration error: `Σ_b (n_b/N)·|acc_b − conf_b|`.
pub fn calibration(records: &[&ScenarioRecord]) -> (f64, Vec<CalibrationBin>) {
    let mut sums = vec![(0usize, 0.0f64, 0usize); CALIBRATION_BINS];
    let mut n = 0usize;
    for s in scored(records) {
        let c = s.confidence.clamp(0.0, 1.0);
        let b = ((c * CALIBRATION_BINS as f64) as usize).min(CALIBRATION_BINS - 1);
        sums[b].0 += 1;
        sums[b].1 += c;
        sums[b].2 += (s.true_action == Some(s.chosen_action)) as usize;
        n += 1;
    }
    let mut ece = 0.0;
    let bins = sums
        .iter()
        .enumerate()
        .map(|(i, &(count, conf, right))| {
            let (mean_confidence, accuracy) = if count > 0 {
                (conf / count as f64, right as f64 / count as f64)
            } else {
                (0.0, 0.0)
            };
            if n > 0 {
                ece += count as f64 / n as f64 * (accuracy - mean_confidence).abs();
            }
            CalibrationBin {
                lower: i as f64 / CALIBRATION_BINS as f64,
                upper: (i + 1) as f64 / CALIBRATION_BINS as f64,
                count,
                mean_confidence,
                accuracy,
            }
        })
        .collect();
    (ece, bins)
}

/// Vehicles that cleared within [`FLOW_TOLERANCE_S`] of their oracle-run time (vehicles
/// that never cleared in the reference run count if they cleared at all).
pub fn flow_efficiency(records: &[&ScenarioRecord]) -> f64 {
    let (mut flowing, mut total) = (0usize, 0usize);
    for r in records {
        for (actual, ideal) in r.clear_times.iter().zip(&r.reference_clear_times) {
            total += 1;
            flowing += match (actual, ideal) {
                (Some(a), Some(i)) => *a <= *i + FLOW_TOLERANCE_S,
                (Some(_), None) => true,
                (None, _) => false,
            } as usize;
        }
    }
    ratio(flowing, total).unwrap_or(0.0)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

/// Every metric of `records` (one planner's), with decisions judged against `deadline`.
pub fn planner_metrics(records: &[&ScenarioRecord], deadline: Duration) -> PlannerMetrics {
    let all_steps: Vec<&StepRecord> = records.iter().flat_map(|r| r.steps.iter()).collect();
    let mut latencies: Vec<f64> = all_steps.iter().map(|s| s.latency_s).collect();
    latencies.sort_by(f64::total_cmp);
    let decisions = all_steps.len();
    let mean = |xs: &mut dyn Iterator<Item = f64>, n: usize| {
        if n == 0 {
            0.0
        } else {
            xs.sum::<f64>() / n as f64
        }
    };
    let on_time = latencies
        .iter()
        .filter(|l| **l <= deadline.as_secs_f64())
        .count();
    let collisions_free = records.iter().filter(|r| r.ego_collisions == 0).count();
    let encounters: usize = records
        .iter()
        .map(|r| r.ego_near_misses + r.ego_collisions)
        .sum();
    let recovered: usize = records.iter().map(|r| r.ego_near_misses).sum();
    let cleared: usize = records
        .iter()
        .map(|r| r.clear_times.iter().filter(|c| c.is_some()).count())
        .sum();
    let time: f64 = records.iter().map(|r| r.completion_time_s).sum();
    let (ece, reliability) = calibration(records);
    PlannerMetrics {
        action_accuracy: action_accuracy(records),
        intent_accuracy: intent_accuracy(records),
        collision_free_rate: ratio(collisions_free, records.len()).unwrap_or(0.0),
        flow_efficiency: flow_efficiency(records),
        time_to_completion_s: mean(
            &mut records.iter().map(|r| r.completion_time_s),
            records.len(),
        ),
        processing_time_s: mean(&mut latencies.iter().copied(), decisions),
        p99_processing_time_s: percentile(&latencies, 0.99),
        throughput: if time > 0.0 {
            cleared as f64 / time
        } else {
            0.0
        },
        real_time_fraction: ratio(on_time, decisions).unwrap_or(0.0),
        near_miss_recovery: ratio(recovered, encounters),
        ece,
        reliability,
        scored_steps: scored(records).count(),
        decisions,
        scenarios: records.len(),
        belief_update_s: mean(&mut all_steps.iter().map(|s| s.belief_update_s), decisions),
        fallbacks: all_steps.iter().filter(|s| s.fallback.is_some()).count(),
    }
}

/// Action accuracy of one scenario record (for the heatmap).
pub fn scenario_accuracy(record: &ScenarioRecord) -> Option<f64> {
    let scored: Vec<&StepRecord> = record.steps.iter().filter(|s| s.scored).collect();
    ratio(
        scored
            .iter()
            .filter(|s| s.true_action == Some(s.chosen_action))
            .count(),
        scored.len(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::suite::Column;
    use crate::intersection::Intent;
    use crate::pipeline::PlannerKind;
    use crate::pomdp::right_of_way::RowAction::{Go, Stop, Yield};

    fn step(
        truth: Option<crate::pomdp::right_of_way::RowAction>,
        chosen: crate::pomdp::right_of_way::RowAction,
        conf: f64,
        latency: f64,
    ) -> StepRecord {
        StepRecord {
            step: 0,
            time_s: 0.0,
            scored: truth.is_some(),
            true_action: truth,
            chosen_action: chosen,
            confidence: conf,
            action_values: vec![None; 3],
            latency_s: latency,
            belief_update_s: 0.001,
            simulations: 1,
            intents: vec![
                (0, Intent::Yield, Some(Intent::Yield)),
                (1, Intent::Turn, Some(Intent::Proceed)),
            ],
            belief_recovered: false,
            fallback: None,
            safety_override: None,
            safety_gap_s: None,
        }
    }

    fn record(
        steps: Vec<StepRecord>,
        collisions: usize,
        near: usize,
        clear: Vec<Option<f64>>,
        reference: Vec<Option<f64>>,
        completion: f64,
    ) -> ScenarioRecord {
        ScenarioRecord {
            scenario: 0,
            adversarial: false,
            description: String::new(),
            planner: Column::Planner(PlannerKind::Pomcp),
            steps,
            ego_collisions: collisions,
            ego_near_misses: near,
            completion_time_s: completion,
            all_cleared: clear.iter().all(|c| c.is_some()),
            clear_times: clear,
            reference_clear_times: reference,
        }
    }

    #[test]
    fn metrics_on_hand_made_records() {
        let a = record(
            vec![
                step(Some(Go), Go, 0.9, 0.01),
                step(Some(Yield), Stop, 0.6, 0.07),
                step(None, Go, 0.5, 0.02),
            ],
            0,
            1,
            vec![Some(10.0), Some(8.0)],
            vec![Some(9.5), Some(6.0)],
            10.0,
        );
        let b = record(
            vec![
                step(Some(Stop), Stop, 0.95, 0.03),
                step(Some(Go), Go, 0.85, 0.04),
            ],
            1,
            0,
            vec![Some(12.0), None],
            vec![Some(12.0), Some(9.0)],
            40.0,
        );
        let m = planner_metrics(&[&a, &b], Duration::from_millis(50));
        // 3 of 4 scored steps right.
        assert!((m.action_accuracy - 0.75).abs() < 1e-12);
        // Each scored step has one right and one wrong intent.
        assert_eq!(m.intent_accuracy, Some(0.5));
        assert!((m.collision_free_rate - 0.5).abs() < 1e-12);
        // Flowing: ego in a (10 <= 10.5), not vehicle 2 in a (8 > 7), ego in b, not the
        // vehicle that never cleared.
        assert!((m.flow_efficiency - 0.5).abs() < 1e-12);
        assert!((m.time_to_completion_s - 25.0).abs() < 1e-12);
        // Three cleared vehicles in 50 s.
        assert!((m.throughput - 3.0 / 50.0).abs() < 1e-12);
        // One of five decisions is over 50 ms.
        assert!((m.real_time_fraction - 0.8).abs() < 1e-12);
        assert!((m.processing_time_s - 0.034).abs() < 1e-12);
        assert!((m.p99_processing_time_s - 0.07).abs() < 1e-12);
        // One near miss recovered, one collision: half.
        assert_eq!(m.near_miss_recovery, Some(0.5));
        assert_eq!(m.scored_steps, 4);
        assert_eq!(m.decisions, 5);
    }

    #[test]
    fn ece_of_a_perfectly_calibrated_and_of_an_overconfident_planner() {
        // Confidence 0.75 and right 3 times in 4: calibrated.
        let steps = vec![
            step(Some(Go), Go, 0.75, 0.0),
            step(Some(Go), Go, 0.75, 0.0),
            step(Some(Go), Go, 0.75, 0.0),
            step(Some(Go), Stop, 0.75, 0.0),
        ];
        let r = record(steps, 0, 0, vec![], vec![], 0.0);
        let (ece, bins) = calibration(&[&r]);
        assert!(ece.abs() < 1e-12);
        assert_eq!(bins[7].count, 4);
        // Confidence 1.0 and right half the time: ECE 0.5.
        let steps = vec![
            step(Some(Go), Go, 1.0, 0.0),
            step(Some(Go), Yield, 1.0, 0.0),
        ];
        let r = record(steps, 0, 0, vec![], vec![], 0.0);
        assert!((calibration(&[&r]).0 - 0.5).abs() < 1e-12);
    }

    #[test]
    fn no_encounters_means_no_recovery_figure() {
        let r = record(
            vec![step(Some(Go), Go, 1.0, 0.0)],
            0,
            0,
            vec![Some(1.0)],
            vec![Some(1.0)],
            1.0,
        );
        assert_eq!(
            planner_metrics(&[&r], Duration::from_millis(50)).near_miss_recovery,
            None
        );
    }
}
