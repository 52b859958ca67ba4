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

use super::closed_loop::{ClosedLoop, DecisionRecord, ego_vehicle};
use crate::intersection::{Approach, ConflictTable, Intent};
use crate::pipeline::{PipelineError, PlannerKind, QmdpCache, SessionDefaults, SessionPipeline};
use crate::planners::Decision;
use crate::pomdp::right_of_way::{RowAction, RowConfig, RowContext, RowModel};
use crate::safety::SafetyCheck;
use crate::sim::scenario::Scenario;
use crate::sim::sensors::{IdealPerceptionConfig, SensorRigConfig, SyntheticStackConfig};
use crate::sim::{SimConfig, Simulation, oracle};
use serde::{Deserialize, Serialize};
use std::str::FromStr;
use std::sync::{Arc, Mutex};

/// A column of the suite's table: one of the planners, or the oracle reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Column {
    /// A planner, run as a session runs it.
    Planner(PlannerKind),
    /// Not a planner: the oracle's own labels from the true state driving the ego, the
    /// ceiling of what perfect information achieves in the same closed loop.
    Oracle,
}

impl Column {
    /// The paper's four planners, in its column order.
    pub const PLANNERS: [Column; 4] = [
        Column::Planner(PlannerKind::Fsm),
        Column::Planner(PlannerKind::Qmdp),
        Column::Planner(PlannerKind::Pomcp),
        Column::Planner(PlannerKind::Despot),
    ];

    /// The four and the oracle reference, in report order.
    pub const ALL: [Column; 5] = [
        Column::Planner(PlannerKind::Fsm),
        Column::Planner(PlannerKind::Qmdp),
        Column::Planner(PlannerKind::Pomcp),
        Column::Planner(PlannerKind::Despot),
        Column::Oracle,
    ];

    /// The planner, unless this is the oracle reference.
    pub fn planner(self) -> Option<PlannerKind> {
        match self {
            Column::Planner(kind) => Some(kind),
            Column::Oracle => None,
        }
    }

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        self.planner().map_or("oracle", PlannerKind::name)
    }

    /// Position in [`Column::ALL`] (the report's order, and each column's colour).
    pub fn index(self) -> usize {
        self.planner()
            .map_or(PlannerKind::ALL.len(), |k| k as usize)
    }

    /// The name in the paper's Table 1.
    pub fn title(self) -> &'static str {
        self.planner().map_or("Oracle", PlannerKind::title)
    }
}

impl From<PlannerKind> for Column {
    fn from(kind: PlannerKind) -> Self {
        Column::Planner(kind)
    }
}

impl FromStr for Column {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.trim().eq_ignore_ascii_case("oracle") {
            return Ok(Column::Oracle);
        }
        s.parse::<PlannerKind>().map(Column::Planner).map_err(|_| {
            format!("unknown planner {s:?}: expected fsm, qmdp, pomcp, despot or oracle")
        })
    }
}

impl Serialize for Column {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Column {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let name = String::deserialize(deserializer)?;
        name.parse().map_err(serde::de::Error::custom)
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

/// Settings of a suite run: the sessions' defaults, as the service has them, and the
/// simulated world around them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SuiteConfig {
    /// What every session starts from (model, planners, filter, fusion, deadline).
    #[serde(flatten)]
    pub session: SessionDefaults,
    /// The closed loop.
    pub sim: SimConfig,
    /// Which perception path the observations come through.
    #[serde(default)]
    pub perception_path: PerceptionPath,
    /// The noise of the `ideal` path.
    pub perception: IdealPerceptionConfig,
    /// The synthetic object-list stack of the `objects` path.
    #[serde(default)]
    pub objects: SyntheticStackConfig,
    /// The synthetic camera and lidar rig of the `sensors` path.
    #[serde(default)]
    pub sensors: SensorRigConfig,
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
    /// Set when the safety check turned the planner's GO down: why.
    #[serde(default)]
    pub safety_override: Option<String>,
    /// The smallest time gap of a GO the safety check let through, seconds.
    #[serde(default)]
    pub safety_gap_s: Option<f64>,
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
    /// The planner (or the oracle reference).
    pub planner: Column,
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

impl ScenarioRecord {
    /// When the ego cleared the junction, seconds (`None`: it never did).
    pub fn ego_clear_s(&self) -> Option<f64> {
        self.clear_times.first().copied().flatten()
    }

    /// When the ego cleared it in the oracle-driven reference run, seconds.
    pub fn reference_ego_clear_s(&self) -> Option<f64> {
        self.reference_clear_times.first().copied().flatten()
    }

    /// The reference cleared and this run did not: the ego was held (a deadlock).
    pub fn deadlocked(&self) -> bool {
        self.reference_ego_clear_s().is_some() && self.ego_clear_s().is_none()
    }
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
    /// A scenario's pipeline could not be built or updated.
    #[error("scenario {scenario}: {source}")]
    Pipeline {
        /// The scenario's position in the suite.
        scenario: usize,
        /// What went wrong.
        source: PipelineError,
    },
    /// No planners or no scenarios.
    #[error("{0}")]
    Empty(&'static str),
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

fn predicted(decision: &Decision<RowAction>, slot: usize) -> Option<Intent> {
    decision
        .intents
        .iter()
        .find(|m| m.subject == slot)
        .and_then(|m| m.most_likely())
        .map(|i| Intent::ALL[i])
}

/// The session pipeline a planner column runs for `scenario`: its model, `kind`'s planner
/// seeded with the scenario's seed, and the suite's ego vehicle. The suite, the decision
/// bench and the tracing examples all decide through it.
pub fn scenario_session(
    scenario: &Scenario,
    kind: PlannerKind,
    session: &SessionDefaults,
    conflicts: Arc<ConflictTable>,
    cache: &QmdpCache,
) -> Result<SessionPipeline, PipelineError> {
    let model = scenario_model(scenario, &session.model, conflicts);
    Ok(
        SessionPipeline::new(kind, model, scenario.seed, session, cache)?
            .with_ego_vehicle(ego_vehicle()),
    )
}

/// A reading under research, off by default, that a suite run may switch on
/// (`rowguard suite --standing-yields` and the others; docs/RESULTS.md measures each).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ResearchReading {
    /// Arrival times placed between frames (`PerceptionSettings::interpolate_arrivals`).
    InterpolateArrivals,
    /// A vehicle standing through its turn read as letting the ego go
    /// (`PerceptionSettings::standing_yields`).
    StandingYields,
    /// A priority holder's standing read by its place (`SafetyLimits::wave_by_place`).
    WaveByPlace,
}

impl ResearchReading {
    /// Every reading, in the order the command line lists them.
    pub const ALL: [ResearchReading; 3] = [
        ResearchReading::InterpolateArrivals,
        ResearchReading::StandingYields,
        ResearchReading::WaveByPlace,
    ];

    /// Its flag on the command line.
    pub fn flag(self) -> &'static str {
        match self {
            ResearchReading::InterpolateArrivals => "--interpolate-arrivals",
            ResearchReading::StandingYields => "--standing-yields",
            ResearchReading::WaveByPlace => "--wave-by-place",
        }
    }

    /// Its flag's long name, without the leading dashes.
    pub fn long_name(self) -> &'static str {
        self.flag().trim_start_matches('-')
    }

    /// What the flag does, for `--help`.
    pub fn help(self) -> &'static str {
        match self {
            ResearchReading::InterpolateArrivals => {
                "Place arrivals between frames (research: docs/MODEL.md)"
            }
            ResearchReading::StandingYields => {
                "Read a vehicle that stands through its turn as letting the ego go \
                 (research: docs/MODEL.md)"
            }
            ResearchReading::WaveByPlace => {
                "Research: the safety check reads a priority holder's standing by its place \
                 and keeps its wave while the ego moves off on it (off by default; \
                 docs/RESULTS.md)"
            }
        }
    }

    /// Switches the reading on in `config`.
    pub fn enable(self, config: &mut SuiteConfig) {
        match self {
            ResearchReading::InterpolateArrivals => {
                config.session.perception.interpolate_arrivals = true
            }
            ResearchReading::StandingYields => config.session.perception.standing_yields = true,
            ResearchReading::WaveByPlace => config.session.safety.wave_by_place = true,
        }
    }
}

/// Runs one scenario in one column.
pub fn run_scenario(
    scenario: &Scenario,
    column: Column,
    config: &SuiteConfig,
    conflicts: Arc<ConflictTable>,
    cache: &QmdpCache,
    reference: &[Option<f64>],
) -> Result<ScenarioRecord, SuiteError> {
    match column.planner() {
        Some(kind) => run_planner(scenario, kind, config, conflicts, cache, reference),
        None => Ok(run_oracle(scenario, config, conflicts, reference)),
    }
}

/// The oracle column: the oracle's label drives the ego, and its true intents are the
/// predictions.
fn run_oracle(
    scenario: &Scenario,
    config: &SuiteConfig,
    conflicts: Arc<ConflictTable>,
    reference: &[Option<f64>],
) -> ScenarioRecord {
    let mut check = SafetyCheck::new(
        config.session.safety.clone(),
        &conflicts,
        scenario.control,
        (scenario.ego_approach, scenario.ego_route),
        ego_vehicle(),
    );
    let mut world = ClosedLoop::new(scenario, config);
    while world.next_decision() {
        let (action, truth): (RowAction, Vec<(Approach, Intent)>) = match world.label() {
            Some(l) => (
                l.action,
                l.intents
                    .iter()
                    .map(|(id, intent)| (world.world().vehicles[*id].approach, *intent))
                    .collect(),
            ),
            None => (RowAction::Go, Vec::new()),
        };
        let predicted = |a: Approach| truth.iter().find(|(b, _)| *b == a).map(|(_, i)| *i);
        let verdict = check.check(&world.truth_scene(), action);
        world.apply(DecisionRecord::acted(action).checked(&verdict), &predicted);
    }
    world.finish(Column::Oracle, reference)
}

/// A planner's column: the scenario's frames through the session pipeline.
fn run_planner(
    scenario: &Scenario,
    kind: PlannerKind,
    config: &SuiteConfig,
    conflicts: Arc<ConflictTable>,
    cache: &QmdpCache,
    reference: &[Option<f64>],
) -> Result<ScenarioRecord, SuiteError> {
    let failed = |source| SuiteError::Pipeline {
        scenario: scenario.index,
        source,
    };
    let mut pipeline =
        scenario_session(scenario, kind, &config.session, conflicts, cache).map_err(failed)?;
    let mut world = ClosedLoop::new(scenario, config);
    while world.next_decision() {
        let obs = match config.perception_path {
            PerceptionPath::Ideal => {
                // The truth's bodies and arrivals; compliance is the belief's to judge.
                let mut scene = world.truth_scene();
                scene
                    .users
                    .iter_mut()
                    .for_each(|u| u.may_not_comply = false);
                pipeline.set_scene(scene);
                world.ideal_observation(pipeline.model())
            }
            PerceptionPath::Objects | PerceptionPath::Sensors => {
                let frame = world.frame();
                pipeline.perceive(&frame)
            }
        };
        let result = pipeline
            .step(&obs, world.world().time)
            .map_err(|e| failed(PipelineError::Belief(e)))?;
        let model = pipeline.model();
        let predicted_of = |a: Approach| {
            let slot = model.slot_of(a)?;
            result.decision.as_ref().and_then(|d| predicted(d, slot))
        };
        world.apply(DecisionRecord::of_step(&result), &predicted_of);
    }
    Ok(world.finish(kind.into(), reference))
}

/// Runs every planner on every scenario on `jobs` threads, calling `progress` after each
/// (scenario, planner) pair.
pub fn run_suite(
    seed: &str,
    scenarios: Vec<Scenario>,
    planners: &[Column],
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
    // The simulator's junction's paths, shared; a scenario with a junction of its own
    // builds its table once, on the first thread that runs it.
    let shared = Arc::new(ConflictTable::new(&config.sim.layout));
    let tables: Vec<Mutex<Option<Arc<ConflictTable>>>> =
        scenarios.iter().map(|_| Mutex::new(None)).collect();
    let cache = QmdpCache::default();
    let work: Vec<(usize, Column)> = (0..scenarios.len())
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
                    let conflicts = match scenarios[s].junction {
                        None => shared.clone(),
                        Some(_) => tables[s]
                            .lock()
                            .expect("no poisoning")
                            .get_or_insert_with(|| {
                                Arc::new(ConflictTable::new(
                                    &scenarios[s].layout(&config.sim.layout),
                                ))
                            })
                            .clone(),
                    };
                    let r =
                        run_scenario(&scenarios[s], kind, config, conflicts, &cache, &reference);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Each research reading switches on its own setting and no other, under a flag of
    /// its own.
    #[test]
    fn a_research_reading_switches_on_its_own_setting() {
        let settings = |c: &SuiteConfig| {
            [
                c.session.perception.interpolate_arrivals,
                c.session.perception.standing_yields,
                c.session.safety.wave_by_place,
            ]
        };
        assert_eq!(settings(&SuiteConfig::default()), [false; 3]);
        for (i, reading) in ResearchReading::ALL.into_iter().enumerate() {
            let mut config = SuiteConfig::default();
            reading.enable(&mut config);
            let mut expected = [false; 3];
            expected[i] = true;
            assert_eq!(settings(&config), expected, "{reading:?}");
        }
        let flags: std::collections::HashSet<&str> =
            ResearchReading::ALL.iter().map(|r| r.flag()).collect();
        assert_eq!(flags.len(), ResearchReading::ALL.len());
    }
}
