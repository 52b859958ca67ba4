//! The closed-loop intersection simulator: the world and its kinematics, the other drivers
//! and the simulated ego driver, the simulator's right of way, scenarios and their
//! generator, the oracle, and the synthetic sensors. The junction itself comes from
//! [`crate::intersection`].

mod agents;
pub mod drivers;
#[cfg(test)]
mod fixtures;
pub mod oracle;
mod rules;
pub mod scenario;
pub mod sensors;
mod simulation;
pub mod stress;
pub mod varied;
mod world;

pub use agents::{DriverConfig, EgoDriver};
pub use simulation::{DEADLOCK_TIME_CAP_S, SimConfig, Simulation, UnsupportedFrameRate};
pub use world::{
    CAR_LENGTH, CAR_WIDTH, Encounter, Kinematics, PEDESTRIAN_COLLISION_DISTANCE, Pedestrian,
    VEHICLE_COLLISION_DISTANCE, Vehicle, World,
};
