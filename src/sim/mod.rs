//! The closed-loop intersection simulator: geometry, world, agents, scenarios, the oracle.

pub mod geometry;
