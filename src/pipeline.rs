//! One session's decision pipeline: observation in, belief update, planner, decision out.
//!
//! The suite's closed loop and the service's sessions both run exactly this code, so a
//! scenario streamed through the service gives the decisions the in-process suite gives:
//! the random streams of a session (belief filter, planner) are derived from its seed
//! alone, in the same way in both.

use crate::belief::{BeliefError, ParticleFilter, ParticleFilterConfig};
use crate::eval::suite::{PlannerKind, PlannerSettings, QmdpCache, build_planner};
use crate::perception::objects::ObjectPerception;
use crate::planners::{Decision, PlanError, Planner};
use crate::pomdp::right_of_way::observation::RowObservation;
use crate::pomdp::right_of_way::state::RowState;
use crate::pomdp::right_of_way::{RowAction, RowModel};
use crate::rng::{SimRng, child_rng, derive_seed};
use crate::sensors::Frame;
use crate::sim::geometry::Layout;
use std::time::Instant;

/// Errors building a pipeline or running its belief update.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The planner could not be built.
    #[error("building the {planner} planner: {source}")]
    Planner {
        /// Which.
        planner: &'static str,
        /// Why.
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

/// The per-session state from perception to the planner.
pub struct SessionPipeline {
    kind: PlannerKind,
    model: RowModel,
    planner: Option<Box<dyn Planner<RowModel> + Send>>,
    filter: ParticleFilterConfig,
    filter_rng: SimRng,
    belief: Option<ParticleFilter<RowState>>,
    perception: ObjectPerception,
    last_action: RowAction,
}

impl SessionPipeline {
    /// A pipeline for `model` under planner `kind`, with every random stream derived from
    /// `seed`. The oracle reference has no planner: [`SessionPipeline::plan`] returns `None`.
    pub fn new(
        kind: PlannerKind,
        model: RowModel,
        settings: &PlannerSettings,
        filter: ParticleFilterConfig,
        cache: &QmdpCache,
        seed: u64,
        layout: &Layout,
        step_seconds: f64,
    ) -> Result<Self, PipelineError> {
        let planner = build_planner(
            kind,
            &model,
            settings,
            cache,
            derive_seed(seed, 10 + kind as u64),
        )
        .map_err(|source| PipelineError::Planner {
            planner: kind.name(),
            source,
        })?;
        Ok(SessionPipeline {
            kind,
            model,
            planner,
            filter,
            filter_rng: child_rng(seed, 2),
            belief: None,
            perception: ObjectPerception::new(layout, step_seconds),
            last_action: RowAction::Yield,
        })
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

    /// The observation of a validated frame (the perception stage; it remembers tracks).
    pub fn perceive(&mut self, frame: &Frame) -> RowObservation {
        self.perception.observe(frame, &self.model)
    }

    /// Updates the belief with `obs` (initialising it on the first) and tells the planner
    /// what happened since the last decision.
    pub fn update(&mut self, obs: &RowObservation) -> Result<UpdateOutcome, BeliefError> {
        let start = Instant::now();
        let mut recovered = false;
        match self.belief.as_mut() {
            None => {
                let initial =
                    self.model
                        .initial_belief(obs, self.filter.particles, &mut self.filter_rng)?;
                self.belief = Some(ParticleFilter::from_weighted(initial, self.filter.clone())?);
            }
            Some(b) => {
                recovered = b
                    .update(&self.model, self.last_action, obs, &mut self.filter_rng)
                    .recovery
                    .is_some();
                // The ego's own state is measured: set it rather than estimate it.
                b.condition(|s| s.ego = obs.ego);
            }
        }
        if let Some(p) = self.planner.as_mut() {
            p.advance(&self.model, self.last_action, obs);
        }
        Ok(UpdateOutcome {
            recovered,
            seconds: start.elapsed().as_secs_f64(),
        })
    }

    /// The planner's decision on the current belief (`None` for the oracle reference or
    /// before the first update).
    pub fn plan(&mut self) -> Option<Result<Decision<RowAction>, PlanError>> {
        let belief = self.belief.as_ref()?;
        let planner = self.planner.as_mut()?;
        Some(planner.plan(&self.model, belief))
    }

    /// Records the action the driver was told, which the next update conditions on.
    pub fn commit(&mut self, action: RowAction) {
        self.last_action = action;
    }
}
