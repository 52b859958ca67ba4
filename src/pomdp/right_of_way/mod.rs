//! The right-of-way POMDP of the paper (`M = <S, A, T, R, Ω, O, γ, b0>`).
//!
//! * `S` ([`state`]): the ego and up to three other vehicles in coarse zones along their
//!   paths, each other vehicle's hidden route and compliance, arrival steps (the arrival
//!   order), pedestrians on the ego's two crosswalks, and the hidden road condition.
//! * `A` ([`RowAction`]): STOP, YIELD, GO.
//! * `T` and `R` ([`dynamics`]): one-second steps; compliant drivers follow the right of way
//!   (earlier arrival first, ties by [`crate::intersection::tie_break`]), stop-runners do
//!   not; collisions and violations are penalised, clearing is rewarded, time costs.
//! * `Ω`, `O` ([`observation`]): noisy, partial views of each approach and crosswalk, with
//!   occlusion and dropouts.
//! * [`RowModel`] puts them together with every probability and reward as a setting.
//! * [`components`]: the enumerable one-vehicle and pedestrian restrictions QMDP solves,
//!   and the decomposition that maps a full state onto them.

mod action;
pub mod components;
pub mod dynamics;
pub mod model;
pub mod observation;
pub mod policies;
pub mod state;

pub use action::RowAction;
pub use model::{RowConfig, RowContext, RowModel};
pub use observation::RowObservation;
pub use state::RowState;
