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
//! * [`pomdp`]: the model interface every solver sees (generative, observation likelihood,
//!   enumerable) and the problems that implement it, including the reference problems
//!   Tiger and RockSample.
//! * [`belief`]: the weighted particle filter and the exact discrete Bayes filter.
//! * [`planners`]: QMDP, POMCP and DESPOT behind one [`planners::Planner`] trait, with the
//!   problem knowledge they accept (rollout policies, priors, bounds) as values.
//! * [`eval`]: evaluation harnesses; [`eval::validate`] checks the planners on the reference
//!   problems against published values (`rowguard validate`).
//! * [`rng`]: the seeded random streams all of the above draw from.
//!
//! Sensor fusion, perception, the intersection model and simulator, and the gRPC/REST
//! service build on these and arrive in later modules.

pub mod belief;
pub mod eval;
pub mod perception;
pub mod pipeline;
pub mod planners;
pub mod pomdp;
pub mod rng;
pub mod sensors;
pub mod service;
pub mod sim;
