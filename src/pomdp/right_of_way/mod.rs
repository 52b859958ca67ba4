//! The right-of-way POMDP of the paper (`M = <S, A, T, R, Ω, O, γ, b0>`).
//!
//! * `S` ([`RowState`], `state.rs`): the ego and up to three other vehicles in coarse zones along their
//!   paths, each other vehicle's hidden route and compliance, arrival steps (the arrival
//!   order), pedestrians on the ego's two crosswalks, and the hidden road condition.
//! * `A` ([`RowAction`]): STOP, YIELD, GO.
//! * `T` and `R` (`dynamics.rs`): one-second steps; compliant drivers follow the right of way
//!   (earlier arrival first, ties by [`crate::intersection::tie_break`]), stop-runners do
//!   not; collisions and violations are penalised, clearing is rewarded, time costs.
//! * `Ω`, `O` ([`RowObservation`], `observation.rs`): noisy, partial views of each approach and crosswalk, with
//!   occlusion and dropouts.
//! * [`RowModel`] puts them together with every probability and reward as a setting.
//! * [`ComponentModel`] and [`RowDecomposition`] (`components.rs`): the enumerable
//!   one-vehicle and pedestrian restrictions QMDP solves, and the decomposition that maps a
//!   full state onto them.
//! * [`OracleRollout`], [`MajorityOraclePolicy`] and [`ClearingUpperBound`]
//!   (`policies.rs`): the problem knowledge POMCP and DESPOT are handed.
//! * [`observed_precedence`] (`precedence.rs`): who goes first by the rules, read from one
//!   observation.

mod action;
mod components;
mod dynamics;
mod model;
mod observation;
mod policies;
mod precedence;
mod state;

pub use action::RowAction;
pub use components::{ComponentKind, ComponentModel, RowDecomposition};
pub use model::{DynamicsConfig, NoiseConfig, RewardConfig, RowConfig, RowContext, RowModel};
pub use observation::{CrosswalkView, Cue, Order, RowObservation, VehicleView};
pub use policies::{ClearingUpperBound, MajorityOraclePolicy, OracleRollout};
pub use precedence::{observed_precedence, route_of};
pub use state::{Agent, Other, RowState, VEHICLE_SLOTS};
