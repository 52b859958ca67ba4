//! The scenario suite: every planner on every scenario in closed loop, recorded step by
//! step.
//!
//! For each scenario the world is simulated at 10 Hz; once per decision interval the
//! perception path observes it, a particle filter updates the belief with the model's
//! observation likelihood, the planner recommends, the oracle labels the moment, and the
//! simulated driver acts on the recommendation after its reaction time. The first
//! `scored_steps` decisions are scored; the loop runs until everyone has cleared or the time
//! cap. A reference run per scenario with the ego driven by the oracle gives the "ideal
//! flow" each vehicle's clearance time is compared with.
//!
//! Planning uses simulation budgets, so every quality figure is a function of the seed;
//! wall-clock time is measured and compared with the deadline, not used to stop a search.

use super::closed_loop::{ClosedLoop, DecisionRecord};
use crate::belief::ParticleFilterConfig;
use crate::fusion::SensorFusionConfig;
use crate::intersection::Approach;
use crate::intersection::Control;
use crate::intersection::Intent;
use crate::intersection::{ConflictTable, Route};
use crate::pipeline::{PipelineError, PipelineSetup, SessionPipeline};
use crate::planners::despot::{DespotConfig, DespotPlanner};
use crate::planners::fsm::FsmPlanner;
use crate::planners::pomcp::{PomcpConfig, PomcpPlanner};
use crate::planners::qmdp::{FactoredQmdpPlanner, QmdpConfig};
use crate::planners::value_iteration::ValueIteration;
use crate::planners::{Budget, Decision, PlanError, Planner};
use crate::pomdp::right_of_way::components::RowDecomposition;
use crate::pomdp::right_of_way::policies::{
    ClearingUpperBound, MajorityOraclePolicy, OracleRollout,
};
use crate::pomdp::right_of_way::{RowAction, RowConfig, RowContext, RowModel};
use crate::sim::oracle;
use crate::sim::scenario::Scenario;
use crate::sim::sensors::ideal::IdealPerceptionConfig;
use crate::sim::sensors::objects::SyntheticStackConfig;
use crate::sim::sensors::rig::SensorRigConfig;
use crate::sim::simulation::{SimConfig, Simulation};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// The planners of the suite.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    utoipa::ToSchema,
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
    /// Not a planner: the oracle's own labels from the true state, as a reference for what
    /// perfect information achieves in the same closed loop.
    Oracle,
}

impl PlannerKind {
    /// The paper's four, in its column order.
    pub const ALL: [PlannerKind; 4] = [
        PlannerKind::Fsm,
        PlannerKind::Qmdp,
        PlannerKind::Pomcp,
        PlannerKind::Despot,
    ];

    /// The four and the oracle reference, in report order.
    pub const WITH_ORACLE: [PlannerKind; 5] = [
        PlannerKind::Fsm,
        PlannerKind::Qmdp,
        PlannerKind::Pomcp,
        PlannerKind::Despot,
        PlannerKind::Oracle,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Fsm => "fsm",
            PlannerKind::Qmdp => "qmdp",
            PlannerKind::Pomcp => "pomcp",
            PlannerKind::Despot => "despot",
            PlannerKind::Oracle => "oracle",
        }
    }

    /// The name in the paper's Table 1.
    pub fn title(self) -> &'static str {
        match self {
            PlannerKind::Fsm => "FSM",
            PlannerKind::Qmdp => "QMDP",
            PlannerKind::Pomcp => "POMCP",
            PlannerKind::Despot => "DESPOT",
            PlannerKind::Oracle => "Oracle",
        }
    }
}

impl FromStr for PlannerKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PlannerKind::WITH_ORACLE
            .iter()
            .copied()
            .find(|p| p.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                format!("unknown planner {s:?}: expected fsm, qmdp, pomcp, despot or oracle")
            })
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

/// Where the suite's observations come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PerceptionPath {
    /// Synthetic camera boxes and lidar batches through fusion, tracking and the
    /// perception stage, as the service runs them (`--perception sensors`, the default).
    #[default]
    Sensors,
    /// The noise model on the true state (`--perception ideal`).
    Ideal,
    /// A synthetic upstream stack's object lists through the perception stage
    /// (`--perception objects`).
    Objects,
}

impl FromStr for PerceptionPath {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "sensors" => Ok(PerceptionPath::Sensors),
            "ideal" => Ok(PerceptionPath::Ideal),
            "objects" => Ok(PerceptionPath::Objects),
            other => Err(format!(
                "unknown perception path {other:?}: expected sensors, ideal or objects"
            )),
        }
    }
}

/// Settings of a suite run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SuiteConfig {
    /// The closed loop.
    pub sim: SimConfig,
    /// Which perception path the observations come through.
    #[serde(default)]
    pub perception_path: PerceptionPath,
    /// The noise of the `ideal` path (its step length is the decision interval for both).
    pub perception: IdealPerceptionConfig,
    /// The synthetic object-list stack of the `objects` path.
    #[serde(default)]
    pub objects: SyntheticStackConfig,
    /// The synthetic camera and lidar rig of the `sensors` path.
    #[serde(default)]
    pub sensors: SensorRigConfig,
    /// Fusion and tracking (the `sensors` path, and the service).
    #[serde(default)]
    pub fusion: SensorFusionConfig,
    /// The POMDP.
    pub model: RowConfig,
    /// The planners.
    pub planners: PlannerSettings,
    /// The belief filter.
    pub filter: ParticleFilterConfig,
    /// The real-time deadline decisions are measured against. Paper: 50 ms.
    pub deadline: Duration,
}

impl Default for SuiteConfig {
    fn default() -> Self {
        SuiteConfig {
            sim: SimConfig::default(),
            perception_path: PerceptionPath::default(),
            perception: IdealPerceptionConfig::default(),
            objects: SyntheticStackConfig::default(),
            sensors: SensorRigConfig::default(),
            fusion: SensorFusionConfig::default(),
            model: RowConfig::default(),
            planners: PlannerSettings::default(),
            filter: ParticleFilterConfig {
                particles: 500,
                ..ParticleFilterConfig::default()
            },
            deadline: Duration::from_millis(50),
        }
    }
}

/// One decision.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Decision number from 0.
    pub step: usize,
    /// Simulated time, seconds.
    pub time_s: f64,
    /// Whether it counts for the per-step scores.
    pub scored: bool,
    /// The oracle's action (`None` once the ego has cleared).
    pub true_action: Option<RowAction>,
    /// The planner's action (what the driver was told).
    pub chosen_action: RowAction,
    /// The planner's confidence.
    pub confidence: f64,
    /// The planner's value of STOP, YIELD and GO (`None` where it has none).
    pub action_values: Vec<Option<f64>>,
    /// Wall-clock time of the planner's decision, seconds.
    pub latency_s: f64,
    /// Wall-clock time of the belief update, seconds.
    pub belief_update_s: f64,
    /// Simulations (or trials) the planner ran.
    pub simulations: u64,
    /// `(slot, true intent, predicted intent)` of each other vehicle present.
    pub intents: Vec<(usize, Intent, Option<Intent>)>,
    /// Whether the belief update needed its recovery path.
    pub belief_recovered: bool,
    /// Set when the planner failed and the safe fallback (YIELD) was used.
    pub fallback: Option<String>,
}

/// One scenario under one planner.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRecord {
    /// Position in the suite.
    pub scenario: usize,
    /// Whether it is adversarial.
    pub adversarial: bool,
    /// What happens in it.
    pub description: String,
    /// The planner.
    pub planner: PlannerKind,
    /// Every decision.
    pub steps: Vec<StepRecord>,
    /// Collisions the ego was in.
    pub ego_collisions: usize,
    /// Near misses of the ego that did not become collisions.
    pub ego_near_misses: usize,
    /// When everyone had cleared (the time cap if someone had not), seconds.
    pub completion_time_s: f64,
    /// Whether everyone cleared before the cap.
    pub all_cleared: bool,
    /// Clearance time of each vehicle (the ego first), seconds.
    pub clear_times: Vec<Option<f64>>,
    /// The same in the oracle-driven reference run.
    pub reference_clear_times: Vec<Option<f64>>,
}

/// Everything a suite run recorded.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SuiteRun {
    /// The suite's seed as given.
    pub seed: String,
    /// Its scenarios.
    pub scenarios: Vec<Scenario>,
    /// The settings.
    pub config: SuiteConfig,
    /// One record per scenario and planner, scenario-major.
    pub records: Vec<ScenarioRecord>,
}

/// Errors of a suite run.
#[derive(Debug, thiserror::Error)]
pub enum SuiteError {
    /// A planner could not be built.
    #[error("building {planner}: {source}")]
    Planner {
        /// Which.
        planner: &'static str,
        /// Why.
        source: PlanError,
    },
    /// The belief could not be built.
    #[error("scenario {scenario}: {source}")]
    Belief {
        /// Which scenario.
        scenario: usize,
        /// Why.
        source: crate::belief::BeliefError,
    },
    /// No planners or no scenarios.
    #[error("{0}")]
    Empty(&'static str),
}

/// The solved QMDP components, shared by every scenario with the same control and route.
#[derive(Default)]
pub struct QmdpCache {
    solved: Mutex<HashMap<(Control, Route), SolvedComponents>>,
}

/// The vehicle and pedestrian components, solved.
type SolvedComponents = Arc<Vec<ValueIteration>>;

impl QmdpCache {
    /// The solved components for `model`'s control and route, solving them on first use.
    pub fn get(
        &self,
        model: &RowModel,
        config: &QmdpConfig,
    ) -> Result<Arc<Vec<ValueIteration>>, PlanError> {
        let key = (model.context.control, model.context.ego_route);
        if let Some(v) = self.solved.lock().expect("no poisoning").get(&key) {
            return Ok(v.clone());
        }
        let d = RowDecomposition::new(model);
        let solved = Arc::new(vec![
            FactoredQmdpPlanner::<RowDecomposition>::solve_component(&d.vehicle, config)?,
            FactoredQmdpPlanner::<RowDecomposition>::solve_component(&d.pedestrian, config)?,
        ]);
        self.solved
            .lock()
            .expect("no poisoning")
            .insert(key, solved.clone());
        Ok(solved)
    }
}

/// Builds planner `kind` for a session of `model`, seeded with `seed` (`None` for the
/// oracle reference, which needs no planner).
pub fn build_planner(
    kind: PlannerKind,
    model: &RowModel,
    settings: &PlannerSettings,
    cache: &QmdpCache,
    seed: u64,
) -> Result<Option<Box<dyn Planner<RowModel> + Send>>, PlanError> {
    Ok(Some(match kind {
        PlannerKind::Oracle => return Ok(None),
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
    }))
}

/// The model of a scenario's session.
pub fn scenario_model(
    scenario: &Scenario,
    config: &RowConfig,
    conflicts: Arc<ConflictTable>,
) -> RowModel {
    RowModel::with_conflicts(
        RowContext {
            control: scenario.control,
            ego_approach: scenario.ego_approach,
            ego_route: scenario.ego_route,
        },
        config.clone(),
        conflicts,
    )
}

/// The clearance times of the run with the ego driven by the oracle.
pub fn reference_run(scenario: &Scenario, config: &SimConfig) -> Vec<Option<f64>> {
    let mut sim = Simulation::new(scenario, config.clone());
    while !sim.finished() {
        let action = oracle::label(&sim.world).map_or(RowAction::Go, |l| l.action);
        sim.recommend(action);
        sim.run_interval();
    }
    sim.world.vehicles.iter().map(|v| v.cleared_at).collect()
}

/// The oracle reference's "decision": the label itself, with the true intents.
fn oracle_decision(
    label: Option<&oracle::Label>,
    model: &RowModel,
    world: &crate::sim::world::World,
) -> Decision<RowAction> {
    use crate::planners::{ActionValue, ConfidenceBasis, IntentMarginal, SearchStats, StopReason};
    let action = label.map_or(RowAction::Go, |l| l.action);
    let intents = label
        .map(|l| {
            l.intents
                .iter()
                .filter_map(|(id, intent)| {
                    let mut probabilities = vec![0.0; Intent::ALL.len()];
                    probabilities[*intent as usize] = 1.0;
                    Some(IntentMarginal {
                        subject: model.slot_of(world.vehicles[*id].approach)?,
                        presence: 1.0,
                        probabilities,
                    })
                })
                .collect()
        })
        .unwrap_or_default();
    Decision {
        action,
        confidence: 1.0,
        confidence_basis: ConfidenceBasis::OracleMass,
        action_values: RowAction::ALL
            .iter()
            .map(|a| ActionValue {
                action: *a,
                value: None,
                visits: 0,
            })
            .collect(),
        intents,
        stats: SearchStats {
            simulations: 0,
            depth_reached: 0,
            tree_nodes: 0,
            elapsed: Duration::ZERO,
            stop: StopReason::Converged,
        },
    }
}

fn predicted(decision: &Decision<RowAction>, slot: usize) -> Option<Intent> {
    decision
        .intents
        .iter()
        .find(|m| m.subject == slot)
        .and_then(|m| m.most_likely())
        .map(|i| Intent::ALL[i])
}

/// Runs one scenario under one planner.
pub fn run_scenario(
    scenario: &Scenario,
    kind: PlannerKind,
    config: &SuiteConfig,
    conflicts: Arc<ConflictTable>,
    cache: &QmdpCache,
    reference: &[Option<f64>],
) -> Result<ScenarioRecord, SuiteError> {
    let model = scenario_model(scenario, &config.model, conflicts);
    let seed = scenario.seed;
    let setup = PipelineSetup {
        settings: &config.planners,
        filter: config.filter.clone(),
        cache,
        layout: &config.sim.layout,
        step_seconds: config.perception.step_seconds,
        fusion: &config.fusion,
    };
    let mut pipeline = SessionPipeline::new(kind, model, seed, &setup).map_err(|e| match e {
        PipelineError::Planner { planner, source } => SuiteError::Planner { planner, source },
        PipelineError::Belief(source) => SuiteError::Belief {
            scenario: scenario.index,
            source,
        },
    })?;
    let mut world = ClosedLoop::new(scenario, config);
    while world.next_decision() {
        let obs = match config.perception_path {
            PerceptionPath::Ideal => world.ideal_observation(pipeline.model()),
            PerceptionPath::Objects | PerceptionPath::Sensors => {
                let frame = world.frame();
                pipeline.perceive(&frame)
            }
        };
        let label = world.label().cloned();
        let result = {
            let w = world.world();
            pipeline
                .step(
                    &obs,
                    w.time,
                    Some(&|model: &RowModel| oracle_decision(label.as_ref(), model, w)),
                )
                .map_err(|source| SuiteError::Belief {
                    scenario: scenario.index,
                    source,
                })?
        };
        let model = pipeline.model();
        let predicted_of = |a: Approach| {
            let slot = model.slot_of(a)?;
            result.decision.as_ref().and_then(|d| predicted(d, slot))
        };
        let decision = DecisionRecord {
            latency_s: result.plan_s,
            belief_update_s: result.update.seconds,
            belief_recovered: result.update.recovered,
            fallback: result.fallback.as_ref().map(|f| f.to_string()),
            ..match &result.decision {
                Some(d) => DecisionRecord {
                    confidence: d.confidence,
                    action_values: d.action_values.iter().map(|v| v.value).collect(),
                    simulations: d.stats.simulations,
                    ..DecisionRecord::acted(result.action)
                },
                None => DecisionRecord {
                    confidence: 0.0,
                    ..DecisionRecord::acted(result.action)
                },
            }
        };
        world.apply(decision, &predicted_of);
    }
    Ok(world.finish(kind, reference))
}

/// Runs every planner on every scenario on `jobs` threads, calling `progress` after each
/// (scenario, planner) pair.
pub fn run_suite(
    seed: &str,
    scenarios: Vec<Scenario>,
    planners: &[PlannerKind],
    config: &SuiteConfig,
    jobs: usize,
    progress: &(dyn Fn() + Sync),
) -> Result<SuiteRun, SuiteError> {
    if planners.is_empty() {
        return Err(SuiteError::Empty("no planners to run"));
    }
    if scenarios.is_empty() {
        return Err(SuiteError::Empty("no scenarios to run"));
    }
    let conflicts = Arc::new(ConflictTable::new(&config.sim.layout));
    let cache = QmdpCache::default();
    let work: Vec<(usize, PlannerKind)> = (0..scenarios.len())
        .flat_map(|i| planners.iter().map(move |p| (i, *p)))
        .collect();
    let next = std::sync::atomic::AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Result<ScenarioRecord, SuiteError>>>> =
        Mutex::new((0..work.len()).map(|_| None).collect());
    let references: Vec<Mutex<Option<Vec<Option<f64>>>>> =
        scenarios.iter().map(|_| Mutex::new(None)).collect();
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, work.len()) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some(&(s, kind)) = work.get(i) else { break };
                    let reference = {
                        let mut slot = references[s].lock().expect("no poisoning");
                        slot.get_or_insert_with(|| reference_run(&scenarios[s], &config.sim))
                            .clone()
                    };
                    let r = run_scenario(
                        &scenarios[s],
                        kind,
                        config,
                        conflicts.clone(),
                        &cache,
                        &reference,
                    );
                    results.lock().expect("no poisoning")[i] = Some(r);
                    progress();
                }
            });
        }
    });
    let records = results
        .into_inner()
        .expect("no poisoning")
        .into_iter()
        .map(|r| r.expect("every item ran"))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(SuiteRun {
        seed: seed.to_string(),
        scenarios,
        config: config.clone(),
        records,
    })
}
