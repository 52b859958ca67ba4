//! One session's decision pipeline: frame in, fusion and perception, belief update,
//! planner, decision out.
//!
//! The suite's closed loop and the service's sessions both run exactly this code, so a
//! scenario streamed through the service gives the decisions the in-process suite gives:
//! the random streams of a session (belief filter, planner) are derived from its seed
//! alone, in the same way in both. `planners.rs` is the registry of the planners a session
//! may run ([`PlannerKind`], [`build_planner`]); [`SessionDefaults`] is what every session starts from.

mod explain;
mod planners;
mod plausibility;

pub use explain::{DecisionRule, Explanation, StepView, explain};
pub use planners::{PlannerKind, PlannerSettings, QmdpCache, build_planner};
pub use plausibility::{Implausibility, PlausibilityCheck, PlausibilityLimits};

use crate::belief::{BeliefError, ParticleFilter, ParticleFilterConfig, WeightedStates};
use crate::fusion::{SensorFusion, SensorFusionConfig};
use crate::intersection::zones::LINE;
use crate::perception::{ObjectPerception, PerceptionSettings, SeenTracks};
use crate::planners::{Decision, IntentMarginal, Interrupt, PlanError, Planner, intent_marginals};
use crate::pomdp::right_of_way::{RowAction, RowConfig, RowModel, RowObservation, RowState};
use crate::rng::{SimRng, child_rng, derive_seed};
use crate::safety::{SafetyCheck, SafetyLimits, SafetyScene, SafetyVerdict};
use crate::sensors::{EgoVehicle, Frame};
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// Errors building a pipeline or running its belief update.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The planner could not be built.
    #[error("building the {planner} planner: {source}")]
    Planner {
        /// The planner's name.
        planner: &'static str,
        /// What went wrong.
        source: PlanError,
    },
    /// The belief could not be initialised or updated.
    #[error("belief: {0}")]
    Belief(#[from] BeliefError),
}

/// What one belief update did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UpdateOutcome {
    /// Whether the filter needed its recovery path.
    pub recovered: bool,
    /// Wall-clock time, seconds.
    pub seconds: f64,
}

/// Why a decision is the conservative fallback rather than the planner's.
#[derive(Clone, Debug, PartialEq)]
pub enum Fallback {
    /// No fresh perception for longer than the staleness bound.
    Stale {
        /// Seconds since the last frame with perception data (`None`: there has been none
        /// yet).
        seconds: Option<f64>,
    },
    /// The planner failed.
    Planner(String),
    /// The planner did not answer within the deadline (decided by the service).
    DeadlineMissed {
        /// The deadline, milliseconds.
        deadline_ms: f64,
    },
    /// The frame cannot describe the session's scene.
    Implausible(Implausibility),
}

impl std::fmt::Display for Fallback {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Fallback::Stale { seconds: Some(s) } => {
                write!(f, "no fresh perception for {s:.1} s: conservative fallback")
            }
            Fallback::Stale { seconds: None } => {
                write!(f, "no perception data yet: conservative fallback")
            }
            Fallback::Planner(e) => write!(f, "planner failed ({e}): conservative fallback"),
            Fallback::DeadlineMissed { deadline_ms } => write!(
                f,
                "planner missed the {deadline_ms} ms deadline: conservative fallback"
            ),
            Fallback::Implausible(why) => {
                write!(f, "implausible frame, {why}: conservative fallback")
            }
        }
    }
}

/// The conservative action: STOP while the ego has not entered the box, YIELD (clear with
/// caution) once it has. Never GO.
pub fn fallback_action(ego_zone: i8) -> RowAction {
    if ego_zone >= LINE {
        RowAction::Stop
    } else {
        RowAction::Yield
    }
}

/// Default staleness bound: with no perception data for longer than this, seconds, the
/// pipeline falls back.
pub const DEFAULT_STALENESS_S: f64 = 2.5;

/// One step's result.
#[derive(Clone, Debug)]
pub struct StepResult {
    /// The action the driver is told.
    pub action: RowAction,
    /// The planner's decision (absent when it failed, or when the pipeline fell back
    /// before planning).
    pub decision: Option<Decision<RowAction>>,
    /// Set when `action` is the fallback.
    pub fallback: Option<Fallback>,
    /// The belief update.
    pub update: UpdateOutcome,
    /// Wall-clock time of planning, seconds.
    pub plan_s: f64,
    /// What the safety check found: a veto of the planner's GO, or the time gap of the GO
    /// it let through.
    pub safety: SafetyVerdict,
    /// Whose tracks the observation showed, per view (the intents' track ids).
    pub seen: SeenTracks,
    /// What decided the action: the rule, the road user and the time gap.
    pub explanation: Explanation,
}

/// What every session starts from, in the suite and in the service alike: the model's
/// probabilities and rewards, the planners' settings, the belief filter, fusion, the
/// staleness bound and the real-time deadline. The junction itself comes with the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SessionDefaults {
    /// Sensor fusion and tracking.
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
    /// With no perception data for longer than this, decisions fall back, seconds.
    #[serde(default = "default_staleness")]
    pub staleness_s: f64,
    /// The bounds of the plausibility checks.
    #[serde(default)]
    pub plausibility: PlausibilityLimits,
    /// The safety check under every planner.
    #[serde(default)]
    pub safety: SafetyLimits,
    /// Perception's readings under research (off by default).
    #[serde(default)]
    pub perception: PerceptionSettings,
}

fn default_staleness() -> f64 {
    DEFAULT_STALENESS_S
}

impl Default for SessionDefaults {
    fn default() -> Self {
        SessionDefaults {
            fusion: SensorFusionConfig::default(),
            model: RowConfig::default(),
            planners: PlannerSettings::default(),
            filter: ParticleFilterConfig {
                particles: 500,
                ..ParticleFilterConfig::default()
            },
            deadline: Duration::from_millis(50),
            staleness_s: DEFAULT_STALENESS_S,
            plausibility: PlausibilityLimits::default(),
            safety: SafetyLimits::default(),
            perception: PerceptionSettings::default(),
        }
    }
}

/// The per-session state from perception to the planner.
pub struct SessionPipeline {
    kind: PlannerKind,
    model: RowModel,
    planner: Box<dyn Planner<RowModel> + Send>,
    filter: ParticleFilterConfig,
    filter_rng: SimRng,
    belief: Option<ParticleFilter<RowState>>,
    /// The model step the belief is at.
    belief_step: u64,
    plausibility: PlausibilityCheck,
    /// What the last perceived frame failed, for the step that decides on it.
    implausible: Option<Implausibility>,
    perception: ObjectPerception,
    fusion: SensorFusion,
    last_action: RowAction,
    staleness_s: f64,
    last_fresh_s: Option<f64>,
    safety: SafetyCheck,
    /// The belief's intent marginals as the last plan reported them, until the belief
    /// moves: a session's summary (`BeliefSummary`) reads them instead of working them out
    /// again on every frame.
    reported_intents: Option<Vec<IntentMarginal>>,
    /// What the safety check sees of the frame being decided.
    scene: Option<SafetyScene>,
}

impl SessionPipeline {
    /// A pipeline for `model` (whose junction it perceives) under planner `kind`, with the
    /// settings of `defaults` and every random stream derived from `seed`.
    pub fn new(
        kind: PlannerKind,
        model: RowModel,
        seed: u64,
        defaults: &SessionDefaults,
        cache: &QmdpCache,
    ) -> Result<Self, PipelineError> {
        let planner = build_planner(
            kind,
            &model,
            &defaults.planners,
            cache,
            derive_seed(seed, 10 + kind as u64),
        )
        .map_err(|source| PipelineError::Planner {
            planner: kind.name(),
            source,
        })?;
        let layout = model.layout();
        let safety = SafetyCheck::new(
            defaults.safety.clone(),
            model.conflicts(),
            model.context.control,
            (model.context.ego_approach, model.context.ego_route),
            EgoVehicle::default(),
        );
        Ok(SessionPipeline {
            safety,
            reported_intents: None,
            scene: None,
            kind,
            plausibility: PlausibilityCheck::new(
                layout,
                model.context.ego_approach,
                model.context.ego_route,
                defaults.plausibility.clone(),
            ),
            implausible: None,
            perception: ObjectPerception::new(layout, model.config.step_seconds)
                .with_settings(&defaults.perception, defaults.safety.patience_s),
            fusion: SensorFusion::new(layout, defaults.fusion.clone()),
            model,
            planner,
            filter: defaults.filter.clone(),
            filter_rng: child_rng(seed, 2),
            belief: None,
            belief_step: 0,
            last_action: RowAction::Yield,
            staleness_s: if defaults.staleness_s.is_finite() && defaults.staleness_s > 0.0 {
                defaults.staleness_s
            } else {
                DEFAULT_STALENESS_S
            },
            last_fresh_s: None,
        })
    }

    /// The conservative action for `frame` from the ego's position alone (STOP before the
    /// box, YIELD inside it), known before perception runs: what a decision that cannot
    /// wait for the planner answers.
    pub fn fallback_for(&self, frame: &Frame) -> RowAction {
        fallback_action(self.perception.ego_zone(&frame.ego))
    }

    /// The pipeline for an ego of body `ego`: its size and which point of it the frames'
    /// positions give (the default: a 4.5 m car, positions at its centre).
    pub fn with_ego_vehicle(mut self, ego: EgoVehicle) -> Self {
        self.perception = self.perception.with_ego_vehicle(ego);
        if ego == self.safety.ego_body() {
            // The check is built for this body already (most sessions keep the default).
            return self;
        }
        self.safety = SafetyCheck::new(
            self.safety.limits().clone(),
            self.model.conflicts(),
            self.model.context.control,
            (
                self.model.context.ego_approach,
                self.model.context.ego_route,
            ),
            ego,
        );
        self
    }

    /// The safety check.
    pub fn safety(&self) -> &SafetyCheck {
        &self.safety
    }

    /// The scene the safety check will judge the next step on, as perception made it from
    /// the last frame (`None` once the step has taken it).
    pub fn pending_scene(&self) -> Option<&SafetyScene> {
        self.scene.as_ref()
    }

    /// Hands the safety check the scene of the next step from elsewhere than a frame (the
    /// suite's ideal perception path gives the simulator's truth).
    pub fn set_scene(&mut self, scene: SafetyScene) {
        self.scene = Some(scene);
    }

    /// The planner.
    pub fn kind(&self) -> PlannerKind {
        self.kind
    }

    /// The session's model.
    pub fn model(&self) -> &RowModel {
        &self.model
    }

    /// The belief (`None` before the first observation).
    pub fn belief(&self) -> Option<&ParticleFilter<RowState>> {
        self.belief.as_ref()
    }

    /// The last action recommended (before the first, the driver's cautious default).
    pub fn last_action(&self) -> RowAction {
        self.last_action
    }

    /// The observation of a validated frame: camera boxes and lidar through fusion and
    /// tracking, then (with any upstream object list) the perception stage.
    ///
    /// The frame is checked for plausibility first; the next [`SessionPipeline::step`]
    /// falls back if it failed.
    pub fn perceive(&mut self, frame: &Frame) -> RowObservation {
        self.implausible = self.plausibility.check(frame);
        let list = tracing::info_span!("fusion").in_scope(|| self.fusion.observe(frame));
        let obs =
            self.perception
                .observe_list(frame.timestamp_s, &frame.ego, list.as_ref(), &self.model);
        let perception = &self.perception;
        self.scene = Some(SafetyScene::of_list(
            frame.timestamp_s,
            (frame.ego, perception.ego_arrival()),
            list.as_ref(),
            |id| (perception.arrival_of(id), perception.yielding(id)),
        ));
        obs
    }

    /// Whose tracks the last perceived frame showed, per view of its observation.
    pub fn seen_tracks(&self) -> &SeenTracks {
        self.perception.seen_tracks()
    }

    /// The session's perception stage: what it remembers of each track (arrival times).
    pub fn perception(&self) -> &ObjectPerception {
        &self.perception
    }

    /// The session's fusion and tracks.
    pub fn fusion(&self) -> &SensorFusion {
        &self.fusion
    }

    /// The model step time `time_s` falls in.
    fn model_step(&self, time_s: f64) -> u64 {
        (time_s / self.model.config.step_seconds + 1e-9)
            .floor()
            .max(0.0) as u64
    }

    /// Updates the belief with `obs` at time `time_s` (initialising it on the first) and
    /// tells the planner what happened since the last decision.
    ///
    /// The belief advances by elapsed time in model steps (`RowConfig::step_seconds`):
    /// a frame in the step the belief is in leaves it as it is (the model's state is the
    /// step's); a frame `k` steps later predicts `k - 1` unobserved steps, then updates
    /// with its observation and sets the ego's measured state (at most the model's episode
    /// length of steps at once). See docs/MODEL.md, "Time".
    pub fn update(
        &mut self,
        obs: &RowObservation,
        time_s: f64,
    ) -> Result<UpdateOutcome, BeliefError> {
        let start = Instant::now();
        // Whatever the update does to the belief, the last plan's report is not of it.
        self.reported_intents = None;
        let step = self.model_step(time_s);
        let mut recovered = false;
        let moved = match self.belief.as_mut() {
            None => {
                let initial = WeightedStates::uniform(self.model.initial_particles(
                    obs,
                    self.filter.particles,
                    &mut self.filter_rng,
                ))?;
                self.belief = Some(ParticleFilter::from_weighted(initial, self.filter.clone())?);
                1
            }
            Some(b) => {
                let k = step.saturating_sub(self.belief_step);
                let k = k.min(self.model.config.max_steps as u64);
                if k > 0 {
                    for _ in 1..k {
                        b.predict(&self.model, self.last_action, &mut self.filter_rng);
                    }
                    recovered = b
                        .update(&self.model, self.last_action, obs, &mut self.filter_rng)
                        .recovery
                        .is_some();
                    // The ego's own state is measured: set it rather than estimate it.
                    b.condition(|s| s.ego = obs.ego);
                }
                k
            }
        };
        self.belief_step = self.belief_step.max(step);
        match moved {
            0 => {}
            1 => self.planner.advance(&self.model, self.last_action, obs),
            // Steps no frame reported: the search tree has no branch for them.
            _ => self.planner.reset(),
        }
        Ok(UpdateOutcome {
            recovered,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// The planner's decision on the current belief (`None` before the first update).
    pub fn plan(&mut self) -> Option<Result<Decision<RowAction>, PlanError>> {
        let belief = self.belief.as_ref()?;
        let planned = self.planner.plan(&self.model, belief);
        if let Ok(d) = &planned
            && d.intents_of_belief
        {
            self.reported_intents = Some(d.intents.clone());
        }
        Some(planned)
    }

    /// The belief's intent marginals (empty before the first observation): as the last
    /// plan on this belief reported them, or worked out now.
    pub fn belief_intents(&self) -> std::borrow::Cow<'_, [IntentMarginal]> {
        match (&self.reported_intents, &self.belief) {
            (Some(reported), _) => std::borrow::Cow::Borrowed(reported),
            (None, Some(b)) => {
                std::borrow::Cow::Owned(intent_marginals(&self.model, b.particles()))
            }
            (None, None) => std::borrow::Cow::Owned(Vec::new()),
        }
    }

    /// Lidar points of the last perceived frame dropped as non-finite or out of range.
    pub fn dropped_points(&self) -> usize {
        self.fusion.last_dropped_points()
    }

    /// Makes the planner's next searches stop when `interrupt` is raised (the service
    /// raises it when it stops waiting for the answer).
    pub fn set_interrupt(&mut self, interrupt: Interrupt) {
        self.planner.set_interrupt(interrupt);
    }

    /// Records the action the driver was told, which the next update conditions on.
    pub fn commit(&mut self, action: RowAction) {
        self.last_action = action;
    }

    /// The whole step at time `time_s`: the belief update, the plausibility and staleness
    /// guards, the planner, the fallback on failure, and the commit of the action.
    pub fn step(&mut self, obs: &RowObservation, time_s: f64) -> Result<StepResult, BeliefError> {
        let update = tracing::info_span!("belief").in_scope(|| self.update(obs, time_s))?;
        if !obs.dropout {
            self.last_fresh_s = Some(time_s);
        }
        let since = self.last_fresh_s.map(|t| time_s - t);
        let start = Instant::now();
        let stale = since.is_none_or(|s| s > self.staleness_s);
        let (decision, fallback) = if let Some(why) = self.implausible.take() {
            (None, Some(Fallback::Implausible(why)))
        } else if stale {
            (None, Some(Fallback::Stale { seconds: since }))
        } else {
            match tracing::info_span!("plan").in_scope(|| self.plan()) {
                Some(Ok(d)) => (Some(d), None),
                Some(Err(e)) => (None, Some(Fallback::Planner(e.to_string()))),
                None => (None, Some(Fallback::Planner("no belief".into()))),
            }
        };
        let mut decision = decision;
        let mut action = match (&decision, &fallback) {
            (Some(d), None) => d.action,
            _ => fallback_action(obs.ego.zone),
        };
        let safety = tracing::info_span!("safety").in_scope(|| self.check_safety(action));
        if let Some(veto) = &safety.veto {
            action = veto.action;
            if let (Some(d), Some(belief)) = (decision.as_mut(), self.belief.as_ref()) {
                d.action = action;
                d.confidence = crate::planners::oracle_confidence(&self.model, belief, action)
                    .unwrap_or(d.confidence);
                d.confidence_basis = crate::planners::ConfidenceBasis::OracleMass;
            }
        }
        let seen = *self.perception.seen_tracks();
        let explanation = explain(
            &StepView {
                model: &self.model,
                obs,
                seen: &seen,
                action,
                decision: decision.as_ref(),
                safety: &safety,
            },
            fallback.as_ref().map(|f| f.to_string()),
        );
        let plan_s = start.elapsed().as_secs_f64();
        self.commit(action);
        Ok(StepResult {
            action,
            decision,
            fallback,
            update,
            plan_s,
            safety,
            seen,
            explanation,
        })
    }

    /// The safety check of `action` on the scene of the frame being decided, with the
    /// approaches whose vehicle the belief cannot rule out as ignoring the right of way.
    fn check_safety(&mut self, action: RowAction) -> SafetyVerdict {
        let Some(mut scene) = self.scene.take() else {
            return SafetyVerdict::default();
        };
        if let Some(belief) = &self.belief {
            scene.suspects = self.suspect_approaches(belief.particles());
        }
        self.safety.check(&scene, action)
    }

    /// The approaches whose vehicle, where there is one, ignores the right of way with a
    /// belief probability above the check's threshold.
    fn suspect_approaches(
        &self,
        particles: &WeightedStates<RowState>,
    ) -> Vec<crate::intersection::Approach> {
        let threshold = self.safety.limits().runner_threshold;
        (0..crate::pomdp::right_of_way::VEHICLE_SLOTS)
            .filter(|&k| {
                let (mut present, mut runner) = (0.0, 0.0);
                for (s, w) in particles.states().iter().zip(particles.weights()) {
                    if let Some(o) = &s.others[k] {
                        present += w;
                        if o.runner {
                            runner += w;
                        }
                    }
                }
                present > 0.0 && runner / present > threshold
            })
            .map(|k| self.model.slot_approach(k))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Approach, Control, Route};
    use crate::pomdp::right_of_way::RowContext;
    use crate::sensors::{EgoState, ObjectList};

    fn pipeline(kind: PlannerKind) -> SessionPipeline {
        let model = RowModel::new(
            RowContext {
                control: Control::Uncontrolled,
                ego_approach: Approach::South,
                ego_route: Route::Straight,
            },
            RowConfig::default(),
        );
        let defaults = SessionDefaults {
            filter: ParticleFilterConfig {
                particles: 200,
                ..ParticleFilterConfig::default()
            },
            ..SessionDefaults::default()
        };
        SessionPipeline::new(kind, model, 3, &defaults, &QmdpCache::default()).unwrap()
    }

    fn frame(t: f64, y: f64, seen: bool) -> Frame {
        Frame {
            timestamp_s: t,
            ego: EgoState {
                x: 1.75,
                y,
                speed: 3.0,
                heading: 0.0,
            },
            objects: seen.then(ObjectList::default),
            ..Frame::default()
        }
    }

    fn step(p: &mut SessionPipeline, f: &Frame) -> StepResult {
        let obs = p.perceive(f);
        p.step(&obs, f.timestamp_s).unwrap()
    }

    #[test]
    fn the_reported_intents_are_the_beliefs_until_it_moves() {
        use crate::sensors::{ObjectClass, TrackedObject};
        // A car on the east arm's inbound lane, coming west: its intents are uncertain.
        let car = |t: f64| TrackedObject {
            id: 7,
            class: ObjectClass::Car,
            x: 30.0 - 8.0 * t,
            y: 1.75,
            vx: -8.0,
            vy: 0.0,
            heading: std::f64::consts::PI,
            covariance: Vec::new(),
            turn_signal: Default::default(),
            length: None,
            width: None,
            existence_probability: None,
        };
        for kind in PlannerKind::ALL {
            let mut p = pipeline(kind);
            assert!(p.belief_intents().is_empty(), "{kind:?}: no belief yet");
            for t in 0..3 {
                let mut f = frame(f64::from(t), -30.0 + 3.0 * f64::from(t), true);
                f.objects.as_mut().unwrap().objects.push(car(f64::from(t)));
                step(&mut p, &f);
                let fresh = intent_marginals(p.model(), p.belief().unwrap().particles());
                assert!(fresh.iter().any(|m| m.presence > 0.0), "{kind:?}: a car");
                assert_eq!(*p.belief_intents(), fresh[..], "{kind:?} at {t}");
                // QMDP, POMCP and DESPOT report the belief's own marginals; the FSM its
                // heuristic intents, which are not the belief's.
                assert_eq!(
                    p.reported_intents.is_some(),
                    kind != PlannerKind::Fsm,
                    "{kind:?}: only a planner that reports the belief's intents is reused"
                );
                // An update drops the report: it was of the belief before.
                let obs = p.perceive(&f);
                p.update(&obs, f64::from(t) + 0.99).unwrap();
                assert!(p.reported_intents.is_none(), "{kind:?}");
            }
        }
    }

    #[test]
    fn stale_perception_falls_back_and_never_goes() {
        for kind in [PlannerKind::Fsm, PlannerKind::Pomcp] {
            let mut p = pipeline(kind);
            // No data yet: conservative from the first frame.
            let r = step(&mut p, &frame(0.0, -30.0, false));
            assert_eq!(r.fallback, Some(Fallback::Stale { seconds: None }));
            assert_eq!(r.action, RowAction::Stop);
            // Fresh data: the planner decides.
            let r = step(&mut p, &frame(1.0, -28.0, true));
            assert!(r.fallback.is_none() && r.decision.is_some(), "{kind:?}");
            // Two seconds of dropouts are within the bound ...
            for t in [2.0, 3.0] {
                let r = step(&mut p, &frame(t, -26.0, false));
                assert!(r.fallback.is_none(), "{kind:?} at {t}");
            }
            // ... three are not: STOP before the line, YIELD inside the box, never GO.
            let r = step(&mut p, &frame(4.0, -24.0, false));
            assert_eq!(r.fallback, Some(Fallback::Stale { seconds: Some(3.0) }));
            assert_eq!(r.action, RowAction::Stop);
            let r = step(&mut p, &frame(5.0, 0.0, false));
            assert_eq!(r.action, RowAction::Yield);
            assert_eq!(
                p.last_action(),
                RowAction::Yield,
                "the fallback is committed"
            );
            // Fresh data again: back to the planner.
            let r = step(&mut p, &frame(6.0, 2.0, true));
            assert!(r.fallback.is_none(), "{kind:?}");
        }
    }

    #[test]
    fn the_belief_advances_by_elapsed_time_at_any_frame_rate() {
        let mut p = pipeline(PlannerKind::Fsm);
        // Irregular frames: several in one model step, then a gap of two steps.
        for (t, model_step) in [
            (0.0, 0),
            (0.1, 0),
            (0.35, 0),
            (0.9, 0),
            (1.05, 1),
            (1.5, 1),
            (3.7, 3),
        ] {
            step(&mut p, &frame(t, -30.0 + 5.0 * t, true));
            let belief = p.belief().expect("a belief");
            let steps: Vec<u8> = belief.particles().states().iter().map(|s| s.t).collect();
            assert!(
                steps.iter().all(|k| *k == model_step),
                "at {t} s the belief is at model step {model_step}, not {:?}",
                &steps[..3]
            );
        }
    }
}
