//! The closed loop from outside the service: a scenario simulated here, rendered as the
//! object-list frames a vehicle would send, with the driver acting on whatever decisions
//! come back. The equivalence tests and the load client drive the service with it.

use super::suite::SuiteConfig;
use crate::eval::suite::PlannerKind;
use crate::pomdp::right_of_way::RowAction;
use crate::rng::{SimRng, child_rng};
use crate::sensors::Frame;
use crate::sensors::synthetic::SyntheticObjectStack;
use crate::service::api::{CreateSession, IntersectionContext, SessionSettings};
use crate::sim::scenario::Scenario;
use crate::sim::simulation::Simulation;

/// One scenario's closed loop, one frame per decision interval.
pub struct ClosedLoop {
    sim: Simulation,
    stack: SyntheticObjectStack,
    rng: SimRng,
}

impl ClosedLoop {
    /// The loop of `scenario` with the suite's settings; the frames are the ones the suite's
    /// `objects` path renders for the same scenario.
    pub fn new(scenario: &Scenario, config: &SuiteConfig) -> Self {
        ClosedLoop {
            sim: Simulation::new(scenario, config.sim.clone()),
            stack: SyntheticObjectStack::new(config.objects.clone()),
            rng: child_rng(scenario.seed, 1),
        }
    }

    /// The session a client opens for `scenario` under `planner`: the scenario's context
    /// and seed, every other setting the default.
    pub fn session_request(scenario: &Scenario, planner: PlannerKind) -> CreateSession {
        CreateSession {
            planner,
            settings: SessionSettings {
                seed: scenario.seed,
                ..SessionSettings::default()
            },
            context: IntersectionContext {
                control: scenario.control,
                ego_approach: scenario.ego_approach,
                ego_route: scenario.ego_route,
            },
        }
    }

    /// The next frame to send, or `None` once the driver has cleared the intersection (the
    /// rest of the scenario runs on to its end without decisions).
    pub fn next_frame(&mut self) -> Option<Frame> {
        while !self.sim.finished() {
            if self.sim.world.vehicles[0].cleared() {
                self.sim.run_interval();
                continue;
            }
            return Some(self.stack.render(&self.sim.world, &mut self.rng));
        }
        None
    }

    /// The driver acts on `action`, and the world runs one decision interval.
    pub fn apply(&mut self, action: RowAction) {
        self.sim.recommend(action);
        self.sim.run_interval();
    }

    /// The simulation (for scoring).
    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }
}
