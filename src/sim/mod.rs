//! The closed-loop intersection simulator: geometry, world, agents, scenarios, the oracle.

pub mod agents;
#[cfg(test)]
mod fixtures;
pub mod oracle;
pub mod rules;
pub mod scenario;
pub mod sensors;
pub mod simulation;
pub mod world;
