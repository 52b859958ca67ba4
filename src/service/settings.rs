//! The service's settings and the limits a session's own settings must keep: the core's
//! configuration, checked at start, and each session's settings, checked at creation and
//! completed from the defaults the suite runs with.

use super::api::{Backlog, SessionSettings};
use super::error::ServiceError;
use super::recording::RecordingConfig;
use crate::pipeline::{DEFAULT_STALENESS_S, PlannerKind, SessionDefaults};
use crate::planners::Budget;
use crate::safety::SafetyLimits;
use crate::sensors::FrameLimits;
use serde::{Deserialize, Serialize};

/// Settings of the core.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoreConfig {
    /// Most open sessions.
    pub max_sessions: usize,
    /// Sessions idle for longer than this are closed, seconds.
    pub idle_timeout_s: f64,
    /// Default time allowed per frame, milliseconds.
    pub deadline_ms: f64,
    /// With no perception data for longer than this, decisions fall back, seconds.
    pub staleness_s: f64,
    /// Threads of the planning pool (0: one per core).
    pub compute_threads: usize,
    /// Bounds on a frame.
    pub frame_limits: FrameLimits,
    /// Most frames a second one session may send, over every stream and call (0: no
    /// limit); a frame above it is rejected and changes nothing.
    pub frame_rate_hz: f64,
    /// Frames a session may send at once above the rate before the limit applies.
    pub frame_burst: u32,
    /// Most sessions one client may have open.
    pub client_max_sessions: usize,
    /// Most frames a second one client may send over all its sessions (0: no limit).
    pub client_frame_rate_hz: f64,
    /// Frames a client may send at once above its rate.
    pub client_frame_burst: u32,
    /// Most planning threads one client's work may hold at once (0: all but one when
    /// there are two or more clients and threads, else all).
    pub client_threads: usize,
    /// Longest a request may take inside the service (opening a session, deciding on a
    /// frame, queueing included), seconds; past it the request fails and changes nothing.
    pub request_timeout_s: f64,
    /// Solve QMDP's components for every control and route at start (about 2 s of CPU
    /// each), reporting not ready until done, so that no session waits for them.
    pub warm_up: bool,
    /// The safety check's margins and limits, for every session that sets none of its
    /// own (`[core.safety]`; docs/SAFETY.md).
    pub safety: SafetyLimits,
    /// A client's new sessions are refused (`RESOURCE_EXHAUSTED` / 429) while its recent
    /// frames take more than this share of their deadline on average, queueing included,
    /// a missed deadline counting as 2 (0: never refused).
    pub admit_below: f64,
    /// Where and how sessions that ask for it are recorded (`[core.recording]`).
    pub recording: RecordingConfig,
}

impl Default for CoreConfig {
    fn default() -> Self {
        CoreConfig {
            max_sessions: 4096,
            idle_timeout_s: 300.0,
            deadline_ms: 50.0,
            staleness_s: DEFAULT_STALENESS_S,
            compute_threads: 0,
            frame_limits: FrameLimits::default(),
            frame_rate_hz: 200.0,
            frame_burst: 200,
            client_max_sessions: 1024,
            client_frame_rate_hz: 10_000.0,
            client_frame_burst: 10_000,
            client_threads: 0,
            request_timeout_s: 30.0,
            warm_up: true,
            safety: SafetyLimits::default(),
            admit_below: 0.5,
            recording: RecordingConfig::default(),
        }
    }
}

impl CoreConfig {
    /// Checks the numbers a config file or flag could make unusable.
    pub fn check(&self) -> Result<(), ServiceError> {
        let bad = |field: &str, v: f64, want: &str| {
            Err(ServiceError::InvalidArgument(format!(
                "core.{field}: {v} is not {want}"
            )))
        };
        self.safety
            .validate("core.safety")
            .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
        self.recording
            .check()
            .map_err(ServiceError::InvalidArgument)?;
        for (field, v) in [
            ("frame_rate_hz", self.frame_rate_hz),
            ("client_frame_rate_hz", self.client_frame_rate_hz),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, v, "a finite number >= 0");
            }
        }
        for (field, v) in [
            ("request_timeout_s", self.request_timeout_s),
            ("idle_timeout_s", self.idle_timeout_s),
            ("deadline_ms", self.deadline_ms),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 1e6) {
                return bad(field, v, "a finite number in (0, 1e6]");
            }
        }
        Ok(())
    }
}

/// The settings a session of `kind` has when it asks for none: the suite's defaults.
pub(crate) fn defaults_for(
    kind: PlannerKind,
    config: &CoreConfig,
    base: &SessionDefaults,
) -> SessionSettings {
    let p = &base.planners;
    let (simulations, max_depth) = match kind {
        PlannerKind::Pomcp => (p.pomcp.budget.simulations, p.pomcp.max_depth),
        PlannerKind::Despot => (p.despot.budget.simulations, p.despot.max_depth),
        _ => (None, 0),
    };
    SessionSettings {
        seed: 0,
        particles: Some(base.filter.particles.min(u32::MAX as usize) as u32),
        simulations: simulations.map(|s| s.min(u32::MAX as u64) as u32),
        max_depth: (max_depth > 0).then_some(max_depth as u32),
        exploration: (kind == PlannerKind::Pomcp).then_some(p.pomcp.exploration),
        scenarios: (kind == PlannerKind::Despot).then_some(p.despot.scenarios as u32),
        deadline_ms: Some(config.deadline_ms),
        safety: None,
        backlog: Backlog::Latest,
        record: false,
    }
}

/// Most particles a session's belief may have.
pub const MAX_PARTICLES: u32 = 20_000;
/// Most simulations (POMCP) or trials (DESPOT) a decision may ask for.
pub const MAX_SIMULATIONS: u32 = 100_000;
/// Deepest search a session may ask for.
pub const MAX_DEPTH: u32 = 100;
/// Most DESPOT scenarios: their root bounds are computed before the first trial and cannot
/// be interrupted.
pub const MAX_SCENARIOS: u32 = 500;
/// Longest deadline a session may ask for, milliseconds: a recommendation later than a
/// second is no use to a driver, and a thread is held that long.
pub const MAX_DEADLINE_MS: f64 = 1_000.0;

fn check_range<T: PartialOrd + std::fmt::Display + Copy>(
    field: &str,
    value: Option<T>,
    min: T,
    max: T,
) -> Result<(), ServiceError> {
    match value {
        Some(v) if !(v >= min && v <= max) => Err(ServiceError::InvalidArgument(format!(
            "settings.{field}: {v} is outside [{min}, {max}]"
        ))),
        _ => Ok(()),
    }
}

/// Checks `given` (each bound is a limit on what one session may cost) and fills its gaps
/// from the defaults of `kind`.
pub(crate) fn resolve(
    kind: PlannerKind,
    given: SessionSettings,
    config: &CoreConfig,
    base: &SessionDefaults,
) -> Result<SessionSettings, ServiceError> {
    // Measured (docs/PERFORMANCE.md, "The worst allowed settings"): with every bound at
    // once a frame is answered at its deadline and the next is not held up. The search
    // stops at the deadline; what cannot be stopped is the belief update (about 10 ms at
    // 20 000 particles) and DESPOT's scenarios and their root bounds (under the 50 ms
    // deadline at 500 scenarios of depth 100, mostly at 1 000; about 90 ms at 2 000, 1 s at
    // 10 000).
    check_range("particles", given.particles, 1, MAX_PARTICLES)?;
    check_range("simulations", given.simulations, 1, MAX_SIMULATIONS)?;
    check_range("max_depth", given.max_depth, 1, MAX_DEPTH)?;
    check_range("scenarios", given.scenarios, 1, MAX_SCENARIOS)?;
    if let Some(e) = given.exploration
        && !(e.is_finite() && (0.0..=1e6).contains(&e))
    {
        return Err(ServiceError::InvalidArgument(format!(
            "settings.exploration: {e} is not a finite number in [0, 1e6]"
        )));
    }
    if let Some(d) = given.deadline_ms
        && !(d.is_finite() && d > 0.0 && d <= MAX_DEADLINE_MS)
    {
        return Err(ServiceError::InvalidArgument(format!(
            "settings.deadline_ms: {d} is not a finite number in (0, {MAX_DEADLINE_MS}]"
        )));
    }
    if let Some(safety) = &given.safety {
        safety
            .apply(&config.safety)
            .validate("settings.safety")
            .map_err(|e| ServiceError::InvalidArgument(e.to_string()))?;
    }
    let d = defaults_for(kind, config, base);
    Ok(SessionSettings {
        safety: given.safety,
        seed: given.seed,
        particles: given.particles.or(d.particles),
        simulations: given.simulations.or(d.simulations),
        max_depth: given.max_depth.or(d.max_depth),
        exploration: given.exploration.or(d.exploration),
        scenarios: given.scenarios.or(d.scenarios),
        deadline_ms: given.deadline_ms.or(d.deadline_ms),
        backlog: given.backlog,
        record: given.record,
    })
}

/// What one session starts from: `base` with its resolved settings `s` applied (planner
/// budgets and depths, particles) and the core's staleness bound.
pub(crate) fn session_defaults(
    s: &SessionSettings,
    base: &SessionDefaults,
    config: &CoreConfig,
) -> SessionDefaults {
    let mut session = base.clone();
    let p = &mut session.planners;
    if let Some(n) = s.simulations {
        p.pomcp.budget = Budget::simulations(n as u64);
        p.despot.budget = Budget::simulations(n as u64);
    }
    if let Some(d) = s.max_depth {
        p.pomcp.max_depth = d as usize;
        p.despot.max_depth = d as usize;
    }
    if let Some(c) = s.exploration {
        p.pomcp.exploration = c;
    }
    if let Some(k) = s.scenarios {
        p.despot.scenarios = k as usize;
    }
    if let Some(n) = s.particles {
        session.filter.particles = n as usize;
    }
    session.safety = s
        .safety
        .map_or_else(|| config.safety.clone(), |p| p.apply(&config.safety));
    session.staleness_s = config.staleness_s;
    session
}
