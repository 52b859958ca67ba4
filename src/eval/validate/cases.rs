//! The validation cases: each reference problem, the solver that runs on it, the
//! published value it is judged against and how, and the effort of a full and a quick run.

use crate::planners::Budget;
use crate::pomdp::rocksample::RockSample;
use serde::Serialize;
use std::time::Duration;

/// The reference problems.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Problem {
    /// Tiger, γ = 0.95, 90-step episodes.
    Tiger,
    /// RockSample(7, 8), fixed layout.
    RockSample7x8,
    /// RockSample(11, 11), fixed layout.
    RockSample11x11,
    /// RockSample(15, 15), random layout from a fixed seed.
    RockSample15x15,
}

impl Problem {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Problem::Tiger => "tiger",
            Problem::RockSample7x8 => "rocksample-7-8",
            Problem::RockSample11x11 => "rocksample-11-11",
            Problem::RockSample15x15 => "rocksample-15-15",
        }
    }

    /// The RockSample instance of this problem (not for Tiger).
    pub(super) fn rocksample(self) -> RockSample {
        let (n, k) = match self {
            Problem::RockSample7x8 => (7, 8),
            Problem::RockSample11x11 => (11, 11),
            _ => (15, 15),
        };
        RockSample::new(n, k).expect("reference sizes are valid")
    }
}

/// Which solver, in which configuration, a case runs (the reference problems have no
/// FSM, and POMCP is judged both with the problem's rollout policy and without).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Solver {
    /// QMDP.
    Qmdp,
    /// POMCP with the problem's rollout policy and priors.
    Pomcp,
    /// POMCP with uniformly random rollouts and no priors.
    PomcpUniform,
    /// DESPOT.
    Despot,
}

impl Solver {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Solver::Qmdp => "qmdp",
            Solver::Pomcp => "pomcp",
            Solver::PomcpUniform => "pomcp-uniform",
            Solver::Despot => "despot",
        }
    }
}

/// How a result is judged against its reference.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "why")]
pub enum Check {
    /// Within two combined standard errors (plus slack) on either side.
    TwoSided,
    /// Not below the reference by more than two combined standard errors (plus slack).
    AtLeast,
    /// Reported, not judged; the string says why.
    Informational(&'static str),
}

/// A published value to compare with.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reference {
    /// Mean discounted return.
    pub value: f64,
    /// Its standard error, where published.
    pub std_error: Option<f64>,
    /// Where the value comes from.
    pub source: &'static str,
}

/// Budgets of one case in a full and in a quick run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Effort {
    /// Episodes.
    pub episodes: usize,
    /// Simulations (POMCP) or trials (DESPOT) per decision; `None` under a wall-clock
    /// budget alone.
    pub simulations: Option<u64>,
    /// Wall-clock time per decision (`--time-per-move`; seconds in the report); `None`
    /// in the cases' own budgets, which are counted so that a run is the same under a
    /// seed.
    #[serde(rename = "time_per_move_s", serialize_with = "as_seconds")]
    pub time_per_move: Option<Duration>,
    /// Search depth of POMCP and DESPOT (`--depth`); `None`: the problem's (40 on Tiger,
    /// 90 on RockSample).
    pub depth: Option<usize>,
    /// POMCP's exploration constant (`--pomcp-exploration`); `None`: the problem's (110
    /// on Tiger, 5 on RockSample).
    pub exploration: Option<f64>,
    /// POMCP's prior value for preferred actions (`--pomcp-prior-value`); `None`: the
    /// problem's (0 on Tiger, 10 on RockSample).
    pub prior_value: Option<f64>,
    /// Extra allowance below (and above, for two-sided checks) the reference.
    pub slack: f64,
}

impl Effort {
    /// The search budget of one decision.
    pub fn budget(&self) -> Budget {
        Budget {
            simulations: self.simulations,
            deadline: self.time_per_move,
        }
    }
}

fn as_seconds<S: serde::Serializer>(d: &Option<Duration>, s: S) -> Result<S::Ok, S::Error> {
    d.map(|d| d.as_secs_f64()).serialize(s)
}

/// One planner on one problem.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Case {
    /// The problem.
    pub problem: Problem,
    /// The planner.
    pub planner: Solver,
    /// The published value.
    pub reference: Reference,
    /// How the result is judged.
    pub check: Check,
    /// Settings of a full run.
    pub full: Effort,
    /// Settings of a `--quick` run.
    pub quick: Effort,
    /// Steps per episode at most.
    pub horizon: usize,
}

impl Case {
    /// `problem/planner`.
    pub fn id(&self) -> String {
        format!("{}/{}", self.problem.name(), self.planner.name())
    }
}

/// Tiger's optimal policy (open after two more growls from one side than the other) is
/// worth 19.37 from b0 over an infinite horizon; over the 90-step episodes run here, exact
/// policy evaluation gives 19.157 (see `docs/VALIDATION.md`).
const TIGER_OPTIMAL: Reference = Reference {
    value: 19.157,
    std_error: None,
    source: "optimal policy, exact value over 90 steps (19.37 over an infinite horizon)",
};

/// Every validation case, in report order.
pub fn cases() -> Vec<Case> {
    let mut all = tiger_cases();
    all.extend(rocksample_cases());
    all
}

fn effort(episodes: usize, simulations: u64, slack: f64) -> Effort {
    Effort {
        episodes,
        simulations: Some(simulations),
        time_per_move: None,
        depth: None,
        exploration: None,
        prior_value: None,
        slack,
    }
}

/// Tiger under every solver.
fn tiger_cases() -> Vec<Case> {
    use Check::*;
    use Problem::*;
    use Solver::*;
    vec![
        Case {
            problem: Tiger,
            planner: Qmdp,
            reference: Reference {
                source: "QMDP's policy on Tiger is the optimal one: exact value over 90 steps",
                ..TIGER_OPTIMAL
            },
            check: TwoSided,
            full: effort(20_000, 0, 0.0),
            quick: effort(2_000, 0, 0.0),
            horizon: 90,
        },
        Case {
            problem: Tiger,
            planner: Pomcp,
            reference: TIGER_OPTIMAL,
            check: TwoSided,
            full: effort(200, 50_000, 0.0),
            quick: effort(100, 4_000, 2.0),
            horizon: 90,
        },
        Case {
            problem: Tiger,
            planner: PomcpUniform,
            reference: TIGER_OPTIMAL,
            check: Informational(
                "uniformly random rollouts value the future after an opening far below its worth, so the search postpones openings; shown to document the rollout policy's role",
            ),
            full: effort(50, 50_000, 0.0),
            quick: effort(20, 4_000, 0.0),
            horizon: 90,
        },
        Case {
            problem: Tiger,
            planner: Despot,
            reference: TIGER_OPTIMAL,
            check: TwoSided,
            full: effort(200, 500, 0.0),
            quick: effort(40, 100, 2.0),
            horizon: 90,
        },
    ]
}

/// RockSample at three sizes.
fn rocksample_cases() -> Vec<Case> {
    use Check::*;
    use Problem::*;
    use Solver::*;
    let rs_sarsop = Reference {
        value: 21.39,
        std_error: None,
        source: "SARSOP, near-optimal",
    };
    vec![
        Case {
            problem: RockSample7x8,
            planner: Qmdp,
            reference: rs_sarsop.clone(),
            check: Informational(
                "QMDP assumes the rocks become known after one step, so it never checks them; it is not expected to approach SARSOP",
            ),
            full: effort(100, 0, 0.0),
            quick: effort(20, 0, 0.0),
            horizon: 90,
        },
        Case {
            problem: RockSample7x8,
            planner: Pomcp,
            reference: Reference {
                value: 20.71,
                std_error: Some(0.21),
                source: "POMCP with preferred actions, 1 s per action (Silver & Veness 2010)",
            },
            check: AtLeast,
            full: effort(200, 65_536, 0.0),
            quick: effort(40, 8_192, 3.0),
            horizon: 90,
        },
        Case {
            problem: RockSample7x8,
            planner: Despot,
            reference: rs_sarsop.clone(),
            check: AtLeast,
            full: effort(100, 500, 0.0),
            quick: effort(20, 100, 3.0),
            horizon: 90,
        },
        Case {
            problem: RockSample11x11,
            planner: Pomcp,
            reference: Reference {
                value: 20.01,
                std_error: Some(0.23),
                source: "POMCP with preferred actions, 1 s per action (Silver & Veness 2010)",
            },
            check: AtLeast,
            full: effort(100, 65_536, 0.0),
            quick: effort(20, 8_192, 4.0),
            horizon: 90,
        },
        Case {
            problem: RockSample11x11,
            planner: Despot,
            reference: Reference {
                value: 20.01,
                std_error: Some(0.23),
                source: "POMCP's published value (Silver & Veness 2010); DESPOT should match or beat it",
            },
            check: AtLeast,
            full: effort(60, 300, 0.0),
            quick: effort(10, 100, 4.0),
            horizon: 90,
        },
        Case {
            problem: RockSample15x15,
            planner: Despot,
            reference: Reference {
                value: 18.57,
                std_error: Some(0.30),
                source: "AR-DESPOT, 1 s per action (Somani et al. 2013), on that paper's random layout",
            },
            check: AtLeast,
            full: effort(40, 300, 0.0),
            quick: effort(4, 100, 5.0),
            horizon: 90,
        },
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::DiscreteBelief;
    use crate::planners::{QmdpConfig, QmdpPlanner};
    use crate::pomdp::tiger::{Tiger, TigerAction};

    #[test]
    fn every_case_has_a_distinct_id_and_sane_efforts() {
        let all = cases();
        let ids: std::collections::HashSet<String> = all.iter().map(Case::id).collect();
        assert_eq!(ids.len(), all.len());
        for c in &all {
            assert!(c.quick.episodes <= c.full.episodes);
            assert!(c.quick.simulations <= c.full.simulations);
            assert!(c.full.slack == 0.0, "{}: full runs get no slack", c.id());
        }
    }

    /// Exact value of Tiger's "open after net ±`threshold` growls" policy over `steps` steps
    /// (`None`: to convergence), by dynamic programming on the net growl count.
    fn tiger_threshold_policy_value(threshold: i32, steps: Option<usize>) -> f64 {
        let (acc, g) = (0.85f64, 0.95f64);
        let p_left = |n: i32| 1.0 / (1.0 + ((1.0 - acc) / acc).powi(n));
        let idx = |n: i32| (n + threshold) as usize;
        let mut v = vec![0.0; (2 * threshold + 1) as usize];
        for _ in 0..steps.unwrap_or(10_000) {
            let mut next = v.clone();
            for n in -threshold..=threshold {
                next[idx(n)] = if n.abs() >= threshold {
                    let right = p_left(n.abs());
                    right * 10.0 + (1.0 - right) * -100.0 + g * v[idx(0)]
                } else {
                    let hear_left = p_left(n) * acc + (1.0 - p_left(n)) * (1.0 - acc);
                    -1.0 + g * (hear_left * v[idx(n + 1)] + (1.0 - hear_left) * v[idx(n - 1)])
                };
            }
            v = next;
        }
        v[idx(0)]
    }

    #[test]
    fn tiger_reference_is_the_exact_value_of_the_optimal_policy() {
        let infinite = tiger_threshold_policy_value(2, None);
        assert!((infinite - 19.37).abs() < 0.005, "{infinite}");
        for other in [1, 3, 4] {
            assert!(tiger_threshold_policy_value(other, None) < infinite);
        }
        let ninety = tiger_threshold_policy_value(2, Some(90));
        assert!((ninety - TIGER_OPTIMAL.value).abs() < 5e-4, "{ninety}");
    }

    #[test]
    fn qmdp_on_tiger_is_the_threshold_two_policy() {
        use crate::planners::Planner;
        use crate::pomdp::tiger::TigerObservation;
        let t = Tiger::default();
        let mut q = QmdpPlanner::new(&t, QmdpConfig::default()).unwrap();
        for net in 0..4 {
            let mut b = DiscreteBelief::initial(&t).unwrap();
            for _ in 0..net {
                b.update(&t, TigerAction::Listen, &TigerObservation::HearLeft);
            }
            let a = q.plan(&t, &b).unwrap().action;
            let expected = if net >= 2 {
                TigerAction::OpenRight
            } else {
                TigerAction::Listen
            };
            assert_eq!(a, expected, "after {net} net growls on the left");
        }
    }
}
