//! rowguard: right-of-way decisions for drivers at intersections without signals.
//!
//! A session streams sensor frames in and gets STOP / YIELD / GO recommendations out, each
//! with a calibrated confidence. The code is laid out like the pipeline of one session:
//!
//! ```text
//! SensorFrame ─► fusion ─► tracking ─► perception ─► belief update ─► planner ─► Decision
//! ```
//!
//! The modules, in the order data flows through them:
//!
//! * [`sensors`]: the frame a session receives (ego odometry, an upstream object list,
//!   camera boxes, packed lidar) and its validation at the edge; a synthetic object-list
//!   stack rendered from the simulator.
//! * [`perception`]: frames to the POMDP observation ([`perception::objects`]), and the
//!   paper's noise model on the true state ([`perception::ideal`]).
//! * [`pomdp`]: the model interface every solver sees (generative, observation likelihood,
//!   enumerable) and the problems that implement it: the right-of-way POMDP and the
//!   reference problems Tiger and RockSample.
//! * [`belief`]: the weighted particle filter and the exact discrete Bayes filter.
//! * [`planners`]: FSM, QMDP, POMCP and DESPOT behind one [`planners::Planner`] trait, with
//!   the problem knowledge they accept (rollout policies, priors, bounds) as values.
//! * [`pipeline`]: one session's perception → belief → planner → decision, with the
//!   staleness guard and the conservative fallback; the suite and the service both run it.
//! * [`sim`]: the closed-loop intersection simulator, its scenario generator and oracle.
//! * [`eval`]: evaluation harnesses: [`eval::validate`] (reference problems against
//!   published values), [`eval::suite`] (the paper's scenario suite, its metrics, table and
//!   figures) and [`eval::closed_loop`] (the suite's loop driven from outside the service).
//! * [`service`]: the decision service: a transport-free core, the gRPC server and the REST
//!   facade over it, metrics, tracing and graceful shutdown (`rowguard serve`).
//! * [`rng`]: the seeded random streams all of the above draw from.
//!
//! Camera and lidar fusion into tracks arrives in a later module; until then frames carry
//! object lists from an upstream stack, which join the pipeline after fusion.

#![warn(missing_docs)]

pub mod belief;
pub mod eval;
pub mod fusion;
pub mod intersection;
pub mod perception;
pub mod pipeline;
pub mod planners;
pub mod pomdp;
pub mod rng;
pub mod sensors;
pub mod service;
pub mod sim;
