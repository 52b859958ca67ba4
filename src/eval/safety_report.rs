//! What the safety check did in a suite run: how often it overrode each column and why,
//! the scenarios left uncleared where the oracle-driven reference cleared (deadlocks), and
//! the ego's time lost against that reference.

use super::report::{planners_in, records_of};
use super::suite::{Column, SuiteRun};
use serde::Serialize;

/// One column's safety figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SafetyFigures {
    /// The column.
    pub planner: Column,
    /// Decisions made.
    pub decisions: usize,
    /// Decisions the check overrode, by the kind of road user that caused it: vehicle,
    /// pedestrian, occluded approach.
    pub overrides: [usize; 3],
    /// Scenarios the reference cleared (the ego within the cap) where this column did not.
    pub deadlocks: usize,
    /// Scenarios whose ego cleared in both this column and the reference.
    pub compared: usize,
    /// Mean of the ego's clearance time less the reference's over those, seconds.
    pub mean_time_lost_s: f64,
    /// Mean of the ego's clearance time over the same scenarios, and the reference's.
    pub mean_clear_s: (f64, f64),
}

/// How a veto's reason names each kind of cause.
const CAUSES: [&str; 3] = ["vehicle", "pedestrian", "an unseen vehicle"];

impl SafetyFigures {
    /// The figures of `planner` in `run`.
    pub fn of(run: &SuiteRun, planner: Column) -> Self {
        let records = records_of(run, planner);
        let mut overrides = [0; 3];
        let mut decisions = 0;
        for r in &records {
            for s in &r.steps {
                decisions += 1;
                if let Some(why) = &s.safety_override {
                    let k = CAUSES
                        .iter()
                        .position(|c| why.contains(&format!("vetoed, {c}")))
                        .unwrap_or(0);
                    overrides[k] += 1;
                }
            }
        }
        let deadlocks = records.iter().filter(|r| r.deadlocked()).count();
        let pairs: Vec<(f64, f64)> = records
            .iter()
            .filter_map(|r| Some((r.ego_clear_s()?, r.reference_ego_clear_s()?)))
            .collect();
        let n = pairs.len().max(1) as f64;
        let mine = pairs.iter().map(|p| p.0).sum::<f64>() / n;
        let theirs = pairs.iter().map(|p| p.1).sum::<f64>() / n;
        SafetyFigures {
            planner,
            decisions,
            overrides,
            deadlocks,
            compared: pairs.len(),
            mean_time_lost_s: mine - theirs,
            mean_clear_s: (mine, theirs),
        }
    }
}

/// The safety figures of every column of `run`.
pub fn safety_figures(run: &SuiteRun) -> Vec<SafetyFigures> {
    planners_in(run)
        .into_iter()
        .map(|p| SafetyFigures::of(run, p))
        .collect()
}

/// The section of `table.md` that reports them.
pub fn safety_markdown(run: &SuiteRun) -> String {
    let check = if run.config.session.safety.enabled {
        "on"
    } else {
        "off (--no-safety)"
    };
    let mut out = format!(
        "\n## Safety check ({check})\n\n| Column | Overrides (% of decisions) | by vehicles | by pedestrians | by unseen vehicles | Deadlocks | Ego clear time / reference (s) | Time lost (s) |\n|---|---|---|---|---|---|---|---|\n"
    );
    for f in safety_figures(run) {
        let total: usize = f.overrides.iter().sum();
        out.push_str(&format!(
            "| {} | {:.1} | {} | {} | {} | {} | {:.2} / {:.2} ({:.2}x) | {:+.2} |\n",
            f.planner.title(),
            100.0 * total as f64 / f.decisions.max(1) as f64,
            f.overrides[0],
            f.overrides[1],
            f.overrides[2],
            f.deadlocks,
            f.mean_clear_s.0,
            f.mean_clear_s.1,
            f.mean_clear_s.0 / f.mean_clear_s.1.max(1e-9),
            f.mean_time_lost_s,
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Approach, Route};
    use crate::pomdp::right_of_way::RowAction;
    use crate::safety::{AreaName, Threat, Veto};

    /// The report reads a veto's cause from its reason: each kind of threat lands in its
    /// own column.
    #[test]
    fn each_kind_of_veto_is_counted_as_its_cause() {
        let threats = [
            Threat::Vehicle { track_id: 3 },
            Threat::Pedestrian { track_id: 4 },
            Threat::Phantom {
                approach: Approach::East,
            },
        ];
        for (k, threat) in threats.into_iter().enumerate() {
            let why = Veto {
                vetoed: RowAction::Go,
                action: RowAction::Yield,
                threat,
                area: AreaName::Path {
                    approach: Approach::East,
                    route: Route::Straight,
                },
                gap_s: -1.0,
            }
            .to_string();
            let found: Vec<usize> = (0..3)
                .filter(|&i| why.contains(&format!("vetoed, {}", CAUSES[i])))
                .collect();
            assert_eq!(found, vec![k], "{why}");
        }
    }
}
