//! The closed-loop intersection simulator: geometry, world, agents, scenarios, the oracle.

pub mod agents;
pub mod geometry;
pub mod oracle;
pub mod rules;
pub mod scenario;
pub mod simulation;
pub mod world;
