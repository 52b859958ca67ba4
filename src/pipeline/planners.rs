//! The planner registry: which planners a session may run, their settings (the paper's by
//! default), the solved QMDP components every session of a context shares, and the one
//! place a planner is built for a session's model.

use crate::intersection::{Approach, Control, Route};
use crate::planners::{
    Budget, DespotConfig, DespotPlanner, FactoredQmdpPlanner, FsmPlanner, PlanError, Planner,
    PomcpConfig, PomcpPlanner, QmdpConfig, ValueIteration,
};
use crate::pomdp::right_of_way::{
    ClearingUpperBound, MajorityOraclePolicy, OracleRollout, RowDecomposition, RowModel,
};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use utoipa::ToSchema;

/// The planners a session can run.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum PlannerKind {
    /// The traffic-law state machine.
    Fsm,
    /// Factored QMDP.
    Qmdp,
    /// POMCP.
    Pomcp,
    /// DESPOT.
    Despot,
}

impl PlannerKind {
    /// The paper's four, in its column order.
    pub const ALL: [PlannerKind; 4] = [
        PlannerKind::Fsm,
        PlannerKind::Qmdp,
        PlannerKind::Pomcp,
        PlannerKind::Despot,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Fsm => "fsm",
            PlannerKind::Qmdp => "qmdp",
            PlannerKind::Pomcp => "pomcp",
            PlannerKind::Despot => "despot",
        }
    }

    /// The name in the paper's Table 1.
    pub fn title(self) -> &'static str {
        match self {
            PlannerKind::Fsm => "FSM",
            PlannerKind::Qmdp => "QMDP",
            PlannerKind::Pomcp => "POMCP",
            PlannerKind::Despot => "DESPOT",
        }
    }
}

impl FromStr for PlannerKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PlannerKind::ALL
            .iter()
            .copied()
            .find(|p| p.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| format!("unknown planner {s:?}: expected fsm, qmdp, pomcp or despot"))
    }
}

/// Planner settings; the defaults are the paper's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PlannerSettings {
    /// POMCP: 150 simulations at depth 6.
    pub pomcp: PomcpConfig,
    /// DESPOT: 32 scenarios at depth 4 (and a trial budget, for determinism).
    pub despot: DespotConfig,
    /// QMDP's value iteration and per-decision budget.
    pub qmdp: QmdpConfig,
}

impl Default for PlannerSettings {
    fn default() -> Self {
        PlannerSettings {
            pomcp: PomcpConfig {
                budget: Budget::simulations(150),
                max_depth: 6,
                exploration: 8.0,
                ..PomcpConfig::default()
            },
            despot: DespotConfig {
                budget: Budget::simulations(100),
                scenarios: 32,
                max_depth: 4,
                ..DespotConfig::default()
            },
            qmdp: QmdpConfig {
                budget: Budget::simulations(u64::MAX),
                ..QmdpConfig::default()
            },
        }
    }
}

/// The solved QMDP components, shared by every scenario with the same control and route
/// (and, on a priority road, the same ego approach: the rows differ by arm there).
#[derive(Default)]
pub struct QmdpCache {
    solved: Mutex<HashMap<QmdpKey, SolvedComponents>>,
}

/// What a QMDP solution depends on: the rule set, the ego's arm where the rows differ by
/// arm (an asymmetric rule set, or a junction that does not look like the built-in one to
/// the model), the ego's route, and what the model reads of the junction where that
/// differs from the built-in one ([`model_view`]).
type QmdpKey = (Control, Option<Approach>, Route, Option<String>);

/// What the model reads of a junction: the side traffic keeps to, which arms there are,
/// each arm's sign under the rule set, and which pairs of paths conflict (the model's
/// dynamics and rewards see nothing else of the geometry: zones are distances to the line).
fn model_view(model: &RowModel) -> String {
    let layout = model.layout();
    let control = model.context.control;
    let mut view = format!("{:?}", layout.traffic());
    for a in Approach::ALL {
        view.push_str(&format!(
            " {:?}:{}:{:?}",
            a,
            layout.has(a),
            control.sign_at(layout, a)
        ));
    }
    view.push(' ');
    let t = model.conflicts();
    for a in Approach::ALL {
        for ra in Route::ALL {
            for b in Approach::ALL {
                for rb in Route::ALL {
                    view.push(if t.conflict(a, ra, b, rb).is_some() {
                        '1'
                    } else {
                        '0'
                    });
                }
            }
        }
    }
    view
}

/// The model view of the built-in junction under `control`, computed once per rule set.
fn builtin_view(control: Control) -> &'static str {
    static VIEWS: std::sync::OnceLock<Vec<(Control, String)>> = std::sync::OnceLock::new();
    let views = VIEWS.get_or_init(|| {
        Control::ALL
            .iter()
            .map(|&c| {
                let model = RowModel::new(
                    crate::pomdp::right_of_way::RowContext {
                        control: c,
                        ego_approach: Approach::South,
                        ego_route: Route::Straight,
                    },
                    Default::default(),
                );
                (c, model_view(&model))
            })
            .collect()
    });
    views
        .iter()
        .find(|(c, _)| *c == control)
        .map_or("", |(_, v)| v.as_str())
}

/// Solutions for junctions other than the built-in one kept at most; past it, one is
/// dropped (and solved again if a session needs it), so that clients describing ever new
/// junctions cannot grow the cache without bound.
const MAX_CUSTOM_JUNCTIONS: usize = 64;

/// The vehicle and pedestrian components, solved.
type SolvedComponents = Arc<Vec<ValueIteration>>;

impl QmdpCache {
    /// The solved components for `model`'s control and route, solving them on first use.
    pub fn get(
        &self,
        model: &RowModel,
        config: &QmdpConfig,
    ) -> Result<Arc<Vec<ValueIteration>>, PlanError> {
        let c = &model.context;
        let junction = (!model.layout().is_builtin())
            .then(|| model_view(model))
            .filter(|view| view != builtin_view(c.control));
        let arm = (junction.is_some() || !c.control.is_symmetric()).then_some(c.ego_approach);
        let key = (c.control, arm, c.ego_route, junction);
        if let Some(v) = self.solved.lock().expect("no poisoning").get(&key) {
            return Ok(v.clone());
        }
        let d = RowDecomposition::new(model);
        let solved = Arc::new(vec![
            FactoredQmdpPlanner::<RowDecomposition>::solve_component(&d.vehicle, config)?,
            FactoredQmdpPlanner::<RowDecomposition>::solve_component(&d.pedestrian, config)?,
        ]);
        let mut cache = self.solved.lock().expect("no poisoning");
        if key.3.is_some() {
            let custom: Vec<QmdpKey> = cache.keys().filter(|k| k.3.is_some()).cloned().collect();
            if custom.len() >= MAX_CUSTOM_JUNCTIONS
                && let Some(old) = custom.into_iter().min_by(|a, b| a.3.cmp(&b.3))
            {
                cache.remove(&old);
            }
        }
        cache.insert(key, solved.clone());
        Ok(solved)
    }
}

/// Builds planner `kind` for a session of `model`, seeded with `seed`.
pub fn build_planner(
    kind: PlannerKind,
    model: &RowModel,
    settings: &PlannerSettings,
    cache: &QmdpCache,
    seed: u64,
) -> Result<Box<dyn Planner<RowModel> + Send>, PlanError> {
    Ok(match kind {
        PlannerKind::Fsm => Box::new(FsmPlanner::default()),
        PlannerKind::Qmdp => Box::new(FactoredQmdpPlanner::new(
            cache.get(model, &settings.qmdp)?,
            RowDecomposition::new(model),
            settings.qmdp.clone(),
        )?),
        PlannerKind::Pomcp => Box::new(PomcpPlanner::with_policy(
            model,
            PomcpConfig {
                seed,
                ..settings.pomcp.clone()
            },
            OracleRollout,
        )?),
        PlannerKind::Despot => Box::new(DespotPlanner::new(
            DespotConfig {
                seed,
                ..settings.despot.clone()
            },
            MajorityOraclePolicy,
            ClearingUpperBound,
        )?),
    })
}
