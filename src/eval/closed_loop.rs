//! One scenario's closed loop, shared by the in-process suite and the clients that drive
//! the service: the simulated world, what perception reports of it once per decision
//! interval (the ideal noise model, or the sensor or object-list frames a vehicle would
//! send), the oracle's label of each moment, and the record of every decision the driver
//! acted on.

use super::suite::{Column, PerceptionPath, ScenarioRecord, StepRecord, SuiteConfig};
use crate::intersection::{Approach, Intent};
use crate::pipeline::{PlannerKind, StepResult};
use crate::pomdp::right_of_way::{RowAction, RowModel, RowObservation};
use crate::rng::{SimRng, child_rng};
use crate::safety::{RoadUser, SafetyScene, SafetyVerdict};
use crate::sensors::{EgoReference, EgoVehicle, Frame};
use crate::service::{Backlog, CreateSession, IntersectionContext, SessionSettings};
use crate::sim::oracle::{self, Label};
use crate::sim::scenario::Scenario;
use crate::sim::sensors::{IdealPerception, SyntheticObjectStack, SyntheticSensorRig};
use crate::sim::{CAR_LENGTH, CAR_WIDTH, Simulation, World};

/// Track ids the truth scene gives pedestrians: this plus their index.
pub const PEDESTRIAN_TRACK_BASE: u64 = 1_000_000;

/// The safety check's view of `world` from its truth (see [`ClosedLoop::truth_scene`]).
pub fn truth_scene(world: &World) -> SafetyScene {
    let ((ex, ey), (dx, dy)) = world.body_centre(0);
    let ego = &world.vehicles[0];
    let mut users: Vec<RoadUser> = world
        .vehicles
        .iter()
        .skip(1)
        .filter(|v| !v.cleared() && v.s > -120.0)
        .map(|v| {
            let ((x, y), (ux, uy)) = world.body_centre(v.id);
            let stop = world.must_stop(v.approach);
            RoadUser {
                id: v.id as u64,
                class: v.class(),
                position: (x, y),
                velocity: (ux * v.v, uy * v.v),
                heading: uy.atan2(ux),
                length: v.length,
                width: v.width(),
                arrival: v.arrived_at.filter(|_| !stop || v.stopped_at_line),
                may_not_comply: v.stop_runner,
                yielding: false,
            }
        })
        .collect();
    for (p, ped) in world.pedestrians.iter().enumerate() {
        let arm = world.layout.arm(ped.road);
        let walking = world.pedestrian_on_crosswalk(p);
        let sign = if ped.from_right { -1.0 } else { 1.0 };
        let v = if walking { ped.speed * sign } else { 0.0 };
        users.push(RoadUser {
            id: PEDESTRIAN_TRACK_BASE + p as u64,
            class: crate::sensors::ObjectClass::Pedestrian,
            position: world.pedestrian_position(p),
            velocity: (arm.inbound_side.0 * v, arm.inbound_side.1 * v),
            heading: 0.0,
            length: 0.5,
            width: 0.5,
            arrival: None,
            may_not_comply: false,
            yielding: false,
        });
    }
    SafetyScene {
        time: world.time,
        ego: crate::sensors::EgoState {
            x: ex,
            y: ey,
            speed: ego.v,
            heading: dy.atan2(dx),
        },
        ego_arrival: ego
            .arrived_at
            .filter(|_| !world.must_stop(ego.approach) || ego.stopped_at_line),
        users,
        occluded: Vec::new(),
        dropout: false,
        suspects: Vec::new(),
    }
}

/// The simulator's ego as a session describes it: a car whose position is its body centre.
pub fn ego_vehicle() -> EgoVehicle {
    EgoVehicle {
        length: CAR_LENGTH,
        width: CAR_WIDTH,
        reference: EgoReference::Centre,
        ..EgoVehicle::default()
    }
}

/// What the driver was told at one decision, and how it was reached.
#[derive(Clone, Debug, PartialEq)]
pub struct DecisionRecord {
    /// The action the driver acts on.
    pub action: RowAction,
    /// Its confidence.
    pub confidence: f64,
    /// The values of STOP, YIELD and GO.
    pub action_values: Vec<Option<f64>>,
    /// Planning time, seconds (for a remote decision: the round trip).
    pub latency_s: f64,
    /// Belief-update time, seconds.
    pub belief_update_s: f64,
    /// Simulations or trials.
    pub simulations: u64,
    /// Whether the belief update needed its recovery path.
    pub belief_recovered: bool,
    /// Why the action is a fallback, if it is.
    pub fallback: Option<String>,
    /// Why the safety check turned the planner's GO down, if it did.
    pub safety_override: Option<String>,
    /// The smallest time gap of a GO the safety check let through, seconds.
    pub safety_gap_s: Option<f64>,
}

impl DecisionRecord {
    /// The driver acts on `action`; no values, timings or fallback recorded. Confidence 1.
    pub fn acted(action: RowAction) -> Self {
        DecisionRecord {
            action,
            confidence: 1.0,
            action_values: vec![None; 3],
            latency_s: 0.0,
            belief_update_s: 0.0,
            simulations: 0,
            belief_recovered: false,
            fallback: None,
            safety_override: None,
            safety_gap_s: None,
        }
    }

    /// The same record after the safety check's `verdict` on it: a veto replaces the
    /// action, and the record says why.
    pub fn checked(self, verdict: &SafetyVerdict) -> Self {
        match &verdict.veto {
            Some(veto) => DecisionRecord {
                action: veto.action,
                safety_override: Some(veto.to_string()),
                ..self
            },
            None => DecisionRecord {
                safety_gap_s: verdict.accepted_gap_s,
                ..self
            },
        }
    }

    /// What a pipeline step told the driver, with its values, timings and any fallback
    /// (confidence 0 where the planner gave no decision).
    pub fn of_step(result: &StepResult) -> Self {
        let acted = match &result.decision {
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
        };
        DecisionRecord {
            latency_s: result.plan_s,
            belief_update_s: result.update.seconds,
            belief_recovered: result.update.recovered,
            fallback: result.fallback.as_ref().map(|f| f.to_string()),
            safety_override: result.safety.veto.as_ref().map(|v| v.to_string()),
            safety_gap_s: result.safety.accepted_gap_s,
            ..acted
        }
    }
}

/// One scenario's closed loop, one decision per interval.
pub struct ClosedLoop {
    scenario: Scenario,
    sim: Simulation,
    stack: SyntheticObjectStack,
    rig: SyntheticSensorRig,
    path: PerceptionPath,
    ideal: IdealPerception,
    rng: SimRng,
    scored_steps: usize,
    /// Scored decisions so far: the first decision of each model step counts.
    scored: usize,
    step_seconds: f64,
    steps: Vec<StepRecord>,
    label: Option<Label>,
}

impl ClosedLoop {
    /// The loop of `scenario` with the suite's settings. Perception draws from the
    /// scenario's sensor stream, so the in-process suite and a client of the service see
    /// the same frames.
    pub fn new(scenario: &Scenario, config: &SuiteConfig) -> Self {
        ClosedLoop {
            scenario: scenario.clone(),
            sim: Simulation::new(scenario, config.sim.clone()),
            stack: SyntheticObjectStack::new(config.objects.clone()),
            rig: SyntheticSensorRig::new(config.sensors.clone()),
            path: config.perception_path,
            ideal: IdealPerception::new(config.perception.clone()),
            rng: child_rng(scenario.seed, 1),
            scored_steps: config.sim.scored_steps,
            scored: 0,
            step_seconds: config.session.model.step_seconds,
            steps: Vec::new(),
            label: None,
        }
    }

    /// The session a client opens for `scenario` under `planner`: the scenario's context
    /// and seed, backlog `queue` (a replay decides every frame), every other setting the
    /// default.
    pub fn session_request(scenario: &Scenario, planner: PlannerKind) -> CreateSession {
        CreateSession {
            session_id: None,
            planner,
            // A recorded scenario is replayed: every frame is decided, however fast
            // the client sends them.
            settings: SessionSettings {
                seed: scenario.seed,
                backlog: Backlog::Queue,
                ..SessionSettings::default()
            },
            context: IntersectionContext {
                control: scenario.control,
                ego_approach: scenario.ego_approach,
                ego_route: scenario.ego_route,
                ego_vehicle: ego_vehicle(),
                junction: scenario.junction.clone().unwrap_or_default(),
            },
        }
    }

    /// Runs on to the next decision; `false` once the scenario is over. After the driver
    /// has cleared there is nothing left to advise, and the world runs on to time the
    /// others.
    pub fn next_decision(&mut self) -> bool {
        while !self.sim.finished() {
            if self.sim.world.vehicles[0].cleared() {
                self.sim.run_interval();
                continue;
            }
            self.label = oracle::label(&self.sim.world);
            return true;
        }
        false
    }

    /// The frame a vehicle would send now: camera boxes and lidar on the `sensors` path,
    /// an upstream object list otherwise.
    pub fn frame(&mut self) -> Frame {
        match self.path {
            PerceptionPath::Sensors => self.rig.render(&self.sim.world, &mut self.rng),
            PerceptionPath::Objects | PerceptionPath::Ideal => {
                self.stack.render(&self.sim.world, &mut self.rng)
            }
        }
    }

    /// The ideal path's observation now, for the session `model` describes.
    pub fn ideal_observation(&mut self, model: &RowModel) -> RowObservation {
        self.ideal.observe(&self.sim.world, model, &mut self.rng)
    }

    /// The frames of `scenario` with the oracle's labels driving the ego: an open-loop
    /// recording, the same whoever replays it (`rowguard record`, the failover test).
    pub fn oracle_frames(scenario: &Scenario, config: &SuiteConfig) -> Vec<Frame> {
        let mut world = ClosedLoop::new(scenario, config);
        let mut frames = Vec::new();
        while world.next_decision() {
            frames.push(world.frame());
            let action = world.label().map_or(RowAction::Go, |l| l.action);
            world.apply(DecisionRecord::acted(action), &|_| None);
        }
        frames
    }

    /// The world now.
    pub fn world(&self) -> &World {
        &self.sim.world
    }

    /// What the safety check sees of the world now, from the simulator's truth: every
    /// road user's body and velocity, arrival and compliance, nothing occluded.
    pub fn truth_scene(&self) -> SafetyScene {
        truth_scene(&self.sim.world)
    }

    /// The oracle's label of this moment.
    pub fn label(&self) -> Option<&Label> {
        self.label.as_ref()
    }

    /// Records `decision`, with `predicted(approach)` the decision's most likely intent of
    /// the road user on an approach, then lets the driver act on it for one interval.
    pub fn apply(
        &mut self,
        decision: DecisionRecord,
        predicted: &dyn Fn(Approach) -> Option<Intent>,
    ) {
        let world = &self.sim.world;
        let ego = self.scenario.ego_approach;
        let slot = |a: Approach| (a.index() + 4 - ego.index()) % 4;
        let intents = self
            .label
            .as_ref()
            .map(|l| {
                l.intents
                    .iter()
                    .filter_map(|(id, intent)| {
                        let approach = world.vehicles[*id].approach;
                        let k = slot(approach).checked_sub(1)?;
                        Some((k, *intent, predicted(approach)))
                    })
                    .collect()
            })
            .unwrap_or_default();
        let step = self.steps.len();
        // At any frame rate the per-step scores count one decision per model step (the
        // first at or after each step's start) over the paper's horizon.
        let due = self.scored as f64 * self.step_seconds;
        let scored =
            self.label.is_some() && self.scored < self.scored_steps && world.time + 1e-6 >= due;
        self.scored += scored as usize;
        self.steps.push(StepRecord {
            step,
            time_s: world.time,
            scored,
            true_action: self.label.as_ref().map(|l| l.action),
            chosen_action: decision.action,
            confidence: decision.confidence,
            action_values: decision.action_values,
            latency_s: decision.latency_s,
            belief_update_s: decision.belief_update_s,
            simulations: decision.simulations,
            intents,
            belief_recovered: decision.belief_recovered,
            fallback: decision.fallback,
            safety_override: decision.safety_override,
            safety_gap_s: decision.safety_gap_s,
        });
        self.sim.recommend(decision.action);
        self.sim.run_interval();
    }

    /// The scenario's record under `planner`, with the oracle-driven run's clearance times
    /// as the `reference`.
    pub fn finish(self, planner: Column, reference: &[Option<f64>]) -> ScenarioRecord {
        let w = &self.sim.world;
        ScenarioRecord {
            scenario: self.scenario.index,
            adversarial: self.scenario.adversarial,
            description: self.scenario.describe(),
            planner,
            ego_collisions: w.collisions.iter().filter(|e| e.involves_ego()).count(),
            ego_near_misses: w.near_misses.iter().filter(|e| e.involves_ego()).count(),
            completion_time_s: w
                .vehicles
                .iter()
                .map(|v| v.cleared_at.unwrap_or(w.time))
                .fold(0.0, f64::max),
            all_cleared: w.all_cleared(),
            clear_times: w.vehicles.iter().map(|v| v.cleared_at).collect(),
            reference_clear_times: reference.to_vec(),
            steps: self.steps,
        }
    }
}
