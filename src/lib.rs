//! rowguard: right-of-way decisions for drivers at intersections without signals.
//!
//! A session streams sensor frames in and gets STOP / YIELD / GO recommendations out, each
//! with a calibrated confidence. The code is laid out like the pipeline of one session,
//! on floors where each module imports only from the floors below it:
//!
//! ```text
//! SensorFrame ─► fusion ─► tracking ─► perception ─► belief update ─► planner ─► safety ─► Decision
//!
//!   service ──────────┐                sim ──┐
//!        (gRPC, REST) ▼                      ▼
//!                 pipeline ◄──────────── eval (suite, validation, reports)
//!                     ▼
//!   fusion · perception · planners · safety
//!                     ▼
//!        sensors · pomdp · belief
//!                     ▼
//!               intersection
//! ```
//!
//! * [`intersection`]: the junction's vocabulary: approaches and routes, the layout and its
//!   paths, conflicts, the map, zones, control and the tie-break rule, intents.
//! * [`sensors`]: the frame a session receives (ego odometry, an upstream object list,
//!   camera boxes, packed lidar), its validation at the edge, the rig's geometry.
//! * [`pomdp`]: the model interface every solver sees (generative, observation likelihood,
//!   enumerable) and the problem knowledge a solver may be handed (policies, bounds,
//!   decompositions, ground truth); the right-of-way POMDP and the reference problems Tiger
//!   and RockSample implement them.
//! * [`belief`]: the weighted particle filter and the exact discrete Bayes filter.
//! * [`fusion`]: frustum fusion of camera boxes and lidar, Kalman/Hungarian tracking and
//!   occlusion reasoning.
//! * [`perception`]: tracked objects to the POMDP observation.
//! * [`planners`]: FSM, QMDP, POMCP and DESPOT behind one [`Planner`] trait.
//! * [`safety`]: the physical check under every planner: a GO is vetoed when a road user
//!   can reach a conflict area of the ego's path while the ego occupies it.
//! * [`pipeline`]: one session's fusion → perception → belief → planner → decision, with
//!   the staleness guard and the conservative fallback, and the registry of planners a
//!   session may run; the suite and the service both run it.
//! * [`service`]: the decision service: a transport-free core, the gRPC server and the REST
//!   facade over it, metrics, tracing, TLS, tokens and graceful shutdown.
//! * [`sim`]: the closed-loop intersection simulator, its scenarios, oracle and synthetic
//!   sensors (never imported by the floors below `eval`).
//! * [`eval`]: evaluation harnesses: the reference validation, the scenario suite with its
//!   metrics, table and figures, and the fusion report.
//! * [`rng`]: the seeded random streams all of the above draw from.
//!
//! Inside each folder the files are private; the folder's `mod.rs` re-exports what it
//! offers. `docs/ARCHITECTURE.md` says where a new planner, sensor, rule set or transport
//! goes.

#![warn(missing_docs)]

pub mod belief;
pub mod eval;
pub mod fonts;
pub mod fusion;
pub mod intersection;
pub mod perception;
pub mod pipeline;
pub mod planners;
pub mod pomdp;
pub mod rng;
pub mod safety;
pub mod sensors;
pub mod service;
pub mod sim;

pub use intersection::{Approach, Control, Intent, Layout, Route};
pub use pipeline::{PlannerKind, SessionDefaults, SessionPipeline};
pub use planners::{Decision, Planner};
pub use pomdp::Pomdp;
pub use pomdp::right_of_way::{RowAction, RowModel};
pub use sensors::Frame;
pub use service::DecisionService;
