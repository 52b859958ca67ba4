//! The transport-free core: sessions, their frames in order, planning on a compute pool,
//! the deadline and its fallback, limits and expiry. The gRPC and REST layers call only
//! this.

use super::api::{
    ActionValueOut, BeliefSummary, ClosedSession, CreateSession, DecisionOut, IntersectionContext,
    PlannerInfo, RoadUserIntent, SessionInfo, SessionSettings, StageTimings,
};
use super::limits::FrameRateLimit;
use super::metrics::{DecisionLabels, PlannerLabels, ServiceMetrics};
use crate::belief::ParticleFilterConfig;
use crate::eval::suite::{PlannerKind, PlannerSettings, QmdpCache, SuiteConfig};
use crate::intersection::Control;
use crate::intersection::Intent;
use crate::intersection::IntersectionMap;
use crate::intersection::zones::FAR;
use crate::intersection::{Approach, ConflictTable, Route};
use crate::pipeline::{
    DEFAULT_STALENESS_S, Fallback, PipelineSetup, SessionPipeline, fallback_action,
};
use crate::planners::{Budget, Decision};
use crate::pomdp::right_of_way::state::RowState;
use crate::pomdp::right_of_way::{RowAction, RowContext, RowModel};
use crate::sensors::{Frame, FrameError, FrameLimits};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tracing::Instrument;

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
    /// Longest a request may take inside the service (opening a session, deciding on a
    /// frame, queueing included), seconds; past it the request fails and changes nothing.
    pub request_timeout_s: f64,
    /// Solve QMDP's components for every control and route at start (about 2 s of CPU
    /// each), reporting not ready until done, so that no session waits for them.
    pub warm_up: bool,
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
            request_timeout_s: 30.0,
            warm_up: true,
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
        if !(self.frame_rate_hz.is_finite() && self.frame_rate_hz >= 0.0) {
            return bad("frame_rate_hz", self.frame_rate_hz, "a finite number >= 0");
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

/// What a request can fail with; each maps to one gRPC status and one HTTP status.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// The request is malformed; the message names the field.
    #[error("{0}")]
    InvalidArgument(String),
    /// No such session.
    #[error("no session {0:?}")]
    NotFound(String),
    /// A limit on open work was reached (sessions).
    #[error("{0}")]
    ResourceExhausted(String),
    /// A session sent frames faster than its rate limit.
    #[error(
        "frame rate above the limit of {rate_hz} frames/s (burst {burst}); retry in {retry_after_s:.3} s"
    )]
    RateLimited {
        /// The limit, frames a second.
        rate_hz: f64,
        /// The burst allowed.
        burst: u32,
        /// Seconds until a frame would be accepted.
        retry_after_s: f64,
    },
    /// A request is larger than a limit (points, objects, bytes).
    #[error("{0}")]
    TooLarge(String),
    /// A request took longer than the request timeout.
    #[error("the request took longer than the request timeout of {0} s")]
    Timeout(f64),
    /// The service is shutting down.
    #[error("the service is shutting down")]
    Unavailable,
    /// A fault of ours.
    #[error("internal error: {0}")]
    Internal(String),
}

impl ServiceError {
    /// The stable code, as REST bodies and metrics carry it.
    pub fn code(&self) -> &'static str {
        match self {
            ServiceError::InvalidArgument(_) => "invalid_argument",
            ServiceError::NotFound(_) => "not_found",
            ServiceError::ResourceExhausted(_)
            | ServiceError::TooLarge(_)
            | ServiceError::RateLimited { .. } => "resource_exhausted",
            ServiceError::Timeout(_) => "deadline_exceeded",
            ServiceError::Unavailable => "unavailable",
            ServiceError::Internal(_) => "internal",
        }
    }
}

impl From<FrameError> for ServiceError {
    fn from(e: FrameError) -> Self {
        match e {
            FrameError::TooMany { .. } => ServiceError::TooLarge(format!("frame.{e}")),
            _ => ServiceError::InvalidArgument(format!("frame.{e}")),
        }
    }
}

/// What a session holds between frames.
struct SessionState {
    pipeline: SessionPipeline,
    frames: u64,
    last_timestamp: Option<f64>,
}

/// One open session.
struct Session {
    id: String,
    planner: PlannerKind,
    settings: SessionSettings,
    context: IntersectionContext,
    state: Arc<Mutex<SessionState>>,
    /// Frames queue here, so that one session's frames run in arrival order.
    turn: Arc<tokio::sync::Mutex<()>>,
    last_active: Mutex<Instant>,
    deadline: Duration,
    rate: Mutex<FrameRateLimit>,
}

impl Session {
    fn touch(&self) {
        *self.last_active.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
    }

    fn idle(&self) -> Duration {
        self.last_active
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .elapsed()
    }
}

/// The decision service's core.
pub struct DecisionService {
    config: CoreConfig,
    /// The suite's settings (model, belief filter, layout, planner defaults, decision
    /// interval): sessions decide exactly as the suite does.
    suite: SuiteConfig,
    map: IntersectionMap,
    conflicts: Arc<ConflictTable>,
    cache: Arc<QmdpCache>,
    pool: rayon::ThreadPool,
    sessions: Mutex<HashMap<String, Arc<Session>>>,
    metrics: ServiceMetrics,
    accepting: AtomicBool,
    /// Warm-up jobs still running.
    warming: Arc<std::sync::atomic::AtomicUsize>,
}

/// Planner defaults, as the suite runs them.
fn default_settings(
    kind: PlannerKind,
    config: &CoreConfig,
    suite: &SuiteConfig,
) -> SessionSettings {
    let p = &suite.planners;
    let (simulations, max_depth) = match kind {
        PlannerKind::Pomcp => (p.pomcp.budget.simulations, p.pomcp.max_depth),
        PlannerKind::Despot => (p.despot.budget.simulations, p.despot.max_depth),
        _ => (None, 0),
    };
    SessionSettings {
        seed: 0,
        particles: Some(suite.filter.particles.min(u32::MAX as usize) as u32),
        simulations: simulations.map(|s| s.min(u32::MAX as u64) as u32),
        max_depth: (max_depth > 0).then_some(max_depth as u32),
        exploration: (kind == PlannerKind::Pomcp).then_some(p.pomcp.exploration),
        scenarios: (kind == PlannerKind::Despot).then_some(p.despot.scenarios as u32),
        deadline_ms: Some(config.deadline_ms),
    }
}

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

/// Checks `given` and fills its gaps from the defaults of `kind`.
fn resolve_settings(
    kind: PlannerKind,
    given: SessionSettings,
    config: &CoreConfig,
    suite: &SuiteConfig,
) -> Result<SessionSettings, ServiceError> {
    check_range("particles", given.particles, 1, 20_000)?;
    check_range("simulations", given.simulations, 1, 100_000)?;
    check_range("max_depth", given.max_depth, 1, 100)?;
    check_range("scenarios", given.scenarios, 1, 10_000)?;
    if let Some(e) = given.exploration
        && !(e.is_finite() && (0.0..=1e6).contains(&e))
    {
        return Err(ServiceError::InvalidArgument(format!(
            "settings.exploration: {e} is not a finite number in [0, 1e6]"
        )));
    }
    if let Some(d) = given.deadline_ms
        && !(d.is_finite() && d > 0.0 && d <= 60_000.0)
    {
        return Err(ServiceError::InvalidArgument(format!(
            "settings.deadline_ms: {d} is not a finite number in (0, 60000]"
        )));
    }
    let d = default_settings(kind, config, suite);
    Ok(SessionSettings {
        seed: given.seed,
        particles: given.particles.or(d.particles),
        simulations: given.simulations.or(d.simulations),
        max_depth: given.max_depth.or(d.max_depth),
        exploration: given.exploration.or(d.exploration),
        scenarios: given.scenarios.or(d.scenarios),
        deadline_ms: given.deadline_ms.or(d.deadline_ms),
    })
}

fn planner_settings(s: &SessionSettings, defaults: &PlannerSettings) -> PlannerSettings {
    let mut p = defaults.clone();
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
    p
}

fn intents_of(model: &RowModel, decision: &Decision<RowAction>) -> Vec<RoadUserIntent> {
    decision
        .intents
        .iter()
        .filter(|m| m.subject < 3 && m.probabilities.len() == Intent::ALL.len())
        .map(|m| RoadUserIntent {
            approach: model.slot_approach(m.subject),
            presence: m.presence,
            yield_: m.probabilities[Intent::Yield as usize],
            proceed: m.probabilities[Intent::Proceed as usize],
            turn_across: m.probabilities[Intent::Turn as usize],
        })
        .collect()
}

fn belief_summary(pipeline: &SessionPipeline) -> Option<BeliefSummary> {
    let filter = pipeline.belief()?;
    let particles = filter.particles();
    let model = pipeline.model();
    let (states, weights): (&[RowState], &[f64]) = (particles.states(), particles.weights());
    let total: f64 = weights.iter().sum::<f64>().max(f64::MIN_POSITIVE);
    let slippery = states
        .iter()
        .zip(weights)
        .filter(|(s, _)| s.slippery)
        .map(|(_, w)| w)
        .sum::<f64>()
        / total;
    let road_users = (0..3)
        .map(|k| {
            let mut mass = [0.0; 3];
            let mut present = 0.0;
            for (s, w) in states.iter().zip(weights) {
                if let Some(i) = model.intent(s, k) {
                    present += w;
                    mass[i as usize] += w;
                }
            }
            let p = present.max(f64::MIN_POSITIVE);
            RoadUserIntent {
                approach: model.slot_approach(k),
                presence: present / total,
                yield_: mass[0] / p,
                proceed: mass[1] / p,
                turn_across: mass[2] / p,
            }
        })
        .collect();
    Some(BeliefSummary {
        particles: states.len() as u32,
        effective_sample_size: particles.effective_sample_size(),
        slippery,
        road_users,
        last_action: pipeline.last_action(),
    })
}

fn ms(seconds: f64) -> f64 {
    seconds * 1e3
}

impl DecisionService {
    /// A core with `config`.
    pub fn new(config: CoreConfig) -> Result<Self, ServiceError> {
        config.check()?;
        let threads = if config.compute_threads == 0 {
            std::thread::available_parallelism().map_or(2, |n| n.get())
        } else {
            config.compute_threads
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("rowguard-plan-{i}"))
            .build()
            .map_err(|e| ServiceError::Internal(format!("planning pool: {e}")))?;
        let suite = SuiteConfig::default();
        let conflicts = Arc::new(ConflictTable::new(&suite.sim.layout));
        let cache = Arc::new(QmdpCache::default());
        let warming = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        if config.warm_up {
            for control in [Control::Uncontrolled, Control::AllWayStop] {
                for route in Route::ALL {
                    let model = RowModel::with_conflicts(
                        RowContext {
                            control,
                            ego_approach: Approach::South,
                            ego_route: route,
                        },
                        suite.model.clone(),
                        conflicts.clone(),
                    );
                    let (cache, warming) = (cache.clone(), warming.clone());
                    let qmdp = suite.planners.qmdp.clone();
                    warming.fetch_add(1, Ordering::SeqCst);
                    pool.spawn(move || {
                        if let Err(e) = cache.get(&model, &qmdp) {
                            tracing::error!(error = %e, "QMDP warm-up failed");
                        }
                        warming.fetch_sub(1, Ordering::SeqCst);
                    });
                }
            }
        }
        Ok(DecisionService {
            warming,
            map: IntersectionMap::new(&suite.sim.layout),
            conflicts,
            suite,
            config,
            cache,
            pool,
            sessions: Mutex::new(HashMap::new()),
            metrics: ServiceMetrics::default(),
            accepting: AtomicBool::new(true),
        })
    }

    /// The core's settings.
    pub fn config(&self) -> &CoreConfig {
        &self.config
    }

    /// The metrics.
    pub fn metrics(&self) -> &ServiceMetrics {
        &self.metrics
    }

    /// Stops accepting new sessions and frames (frames already running finish).
    pub fn stop_accepting(&self) {
        self.accepting.store(false, Ordering::SeqCst);
    }

    /// Whether the core takes new work.
    pub fn is_accepting(&self) -> bool {
        self.accepting.load(Ordering::SeqCst)
    }

    /// Whether the warm-up has finished (always, without one).
    pub fn is_warm(&self) -> bool {
        self.warming.load(Ordering::SeqCst) == 0
    }

    fn sessions(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<Session>>> {
        self.sessions.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn fail<T>(&self, e: ServiceError) -> Result<T, ServiceError> {
        self.metrics.error(e.code());
        Err(e)
    }

    fn session(&self, id: &str) -> Result<Arc<Session>, ServiceError> {
        match self.sessions().get(id) {
            Some(s) => Ok(s.clone()),
            None => self.fail(ServiceError::NotFound(id.to_string())),
        }
    }

    /// The planners offered, with their defaults.
    pub fn planners(&self) -> Vec<PlannerInfo> {
        let describe = |k: PlannerKind| match k {
            PlannerKind::Fsm => "traffic-law state machine on the latest observation",
            PlannerKind::Qmdp => "factored QMDP: value iteration per road user, fused",
            PlannerKind::Pomcp => "POMCP: Monte Carlo tree search over particle beliefs",
            PlannerKind::Despot => "DESPOT: search over K sampled scenarios with bounds",
            PlannerKind::Oracle => "",
        };
        PlannerKind::ALL
            .iter()
            .map(|&k| PlannerInfo {
                planner: k,
                description: describe(k).to_string(),
                defaults: default_settings(k, &self.config, &self.suite),
            })
            .collect()
    }

    /// Opens a session. Building its planner can take a while (QMDP solves its
    /// components the first time a control and route are seen), so it runs on the
    /// planning pool, not on the caller's thread.
    pub async fn create_session(
        &self,
        request: CreateSession,
    ) -> Result<SessionInfo, ServiceError> {
        self.bounded(self.open_session(request)).await
    }

    /// Runs `request` within the request timeout. A request cut off is dropped where it
    /// waits: nothing it would have changed is changed.
    async fn bounded<T>(
        &self,
        request: impl Future<Output = Result<T, ServiceError>>,
    ) -> Result<T, ServiceError> {
        let limit = self.config.request_timeout_s;
        match tokio::time::timeout(Duration::from_secs_f64(limit), request).await {
            Ok(r) => r,
            Err(_) => self.fail(ServiceError::Timeout(limit)),
        }
    }

    async fn open_session(&self, request: CreateSession) -> Result<SessionInfo, ServiceError> {
        if !self.is_accepting() {
            return self.fail(ServiceError::Unavailable);
        }
        if self.sessions().len() >= self.config.max_sessions {
            return self.fail(ServiceError::ResourceExhausted(format!(
                "session limit of {} reached",
                self.config.max_sessions
            )));
        }
        if request.planner == PlannerKind::Oracle {
            return self.fail(ServiceError::InvalidArgument(
                "planner: oracle is the suite's reference, not a planner; use fsm, qmdp, pomcp or despot".into(),
            ));
        }
        let settings =
            match resolve_settings(request.planner, request.settings, &self.config, &self.suite) {
                Ok(s) => s,
                Err(e) => return self.fail(e),
            };
        let c = request.context;
        let model = RowModel::with_conflicts(
            RowContext {
                control: c.control,
                ego_approach: c.ego_approach,
                ego_route: c.ego_route,
            },
            self.suite.model.clone(),
            self.conflicts.clone(),
        );
        let filter = ParticleFilterConfig {
            particles: settings
                .particles
                .map_or(self.suite.filter.particles, |n| n as usize),
            ..self.suite.filter.clone()
        };
        let planners = planner_settings(&settings, &self.suite.planners);
        let (cache, layout) = (self.cache.clone(), self.suite.sim.layout.clone());
        let fusion = self.suite.fusion.clone();
        let step_seconds = self.suite.perception.step_seconds;
        let (kind, seed, staleness) = (request.planner, settings.seed, self.config.staleness_s);
        let (tx, rx) = oneshot::channel();
        self.pool.spawn(move || {
            let setup = PipelineSetup {
                settings: &planners,
                filter,
                cache: &cache,
                layout: &layout,
                step_seconds,
                fusion: &fusion,
            };
            let built = SessionPipeline::new(kind, model, seed, &setup).map(|mut p| {
                p.set_staleness(staleness);
                p
            });
            let _ = tx.send(built);
        });
        let pipeline = match rx.await {
            Ok(Ok(p)) => p,
            Ok(Err(e)) => {
                return self.fail(ServiceError::InvalidArgument(format!("settings: {e}")));
            }
            Err(_) => return self.fail(ServiceError::Internal("the build job was lost".into())),
        };
        let id = format!("{:032x}", rand::rng().random::<u128>());
        let session = Arc::new(Session {
            id: id.clone(),
            planner: request.planner,
            settings,
            context: c,
            state: Arc::new(Mutex::new(SessionState {
                pipeline,
                frames: 0,
                last_timestamp: None,
            })),
            turn: Arc::new(tokio::sync::Mutex::new(())),
            last_active: Mutex::new(Instant::now()),
            deadline: Duration::from_secs_f64(
                settings.deadline_ms.unwrap_or(self.config.deadline_ms) / 1e3,
            ),
            rate: Mutex::new(FrameRateLimit::new(
                self.config.frame_rate_hz,
                self.config.frame_burst,
            )),
        });
        {
            let mut sessions = self.sessions();
            if sessions.len() >= self.config.max_sessions {
                drop(sessions);
                return self.fail(ServiceError::ResourceExhausted(format!(
                    "session limit of {} reached",
                    self.config.max_sessions
                )));
            }
            sessions.insert(id.clone(), session.clone());
            self.metrics.sessions.set(sessions.len() as i64);
        }
        self.metrics.sessions_created.inc();
        tracing::info!(session_id = %id, planner = request.planner.name(), "session created");
        Ok(self.describe(&session))
    }

    fn describe(&self, s: &Session) -> SessionInfo {
        let state = s.state.lock().unwrap_or_else(|e| e.into_inner());
        SessionInfo {
            session_id: s.id.clone(),
            planner: s.planner,
            settings: s.settings,
            context: s.context,
            frames: state.frames,
            last_timestamp_s: state.last_timestamp,
            idle_s: s.idle().as_secs_f64(),
            belief: belief_summary(&state.pipeline),
        }
    }

    /// Describes a session.
    pub fn get_session(&self, id: &str) -> Result<SessionInfo, ServiceError> {
        let s = self.session(id)?;
        Ok(self.describe(&s))
    }

    /// Lists the open sessions.
    pub fn list_sessions(&self) -> Vec<SessionInfo> {
        let sessions: Vec<Arc<Session>> = self.sessions().values().cloned().collect();
        let mut out: Vec<SessionInfo> = sessions.iter().map(|s| self.describe(s)).collect();
        out.sort_by(|a, b| a.session_id.cmp(&b.session_id));
        out
    }

    /// Closes a session.
    pub fn close_session(&self, id: &str) -> Result<ClosedSession, ServiceError> {
        let removed = {
            let mut sessions = self.sessions();
            let r = sessions.remove(id);
            self.metrics.sessions.set(sessions.len() as i64);
            r
        };
        match removed {
            Some(s) => {
                let frames = s.state.lock().unwrap_or_else(|e| e.into_inner()).frames;
                Ok(ClosedSession {
                    session_id: id.to_string(),
                    frames,
                })
            }
            None => self.fail(ServiceError::NotFound(id.to_string())),
        }
    }

    /// Closes the sessions idle for longer than the idle timeout; returns how many.
    pub fn expire_idle(&self) -> usize {
        let limit = Duration::from_secs_f64(self.config.idle_timeout_s.max(0.0));
        let mut sessions = self.sessions();
        let before = sessions.len();
        // A session with a frame in flight holds its turn: it is not idle.
        sessions.retain(|_, s| s.idle() <= limit || s.turn.try_lock().is_err());
        let expired = before - sessions.len();
        self.metrics.sessions.set(sessions.len() as i64);
        self.metrics.sessions_expired.inc_by(expired as u64);
        expired
    }

    /// Decides on one frame of session `id`. Frames of one session are decided in the
    /// order they arrive; a frame that is rejected leaves the session as it was.
    pub async fn decide(&self, id: &str, frame: Frame) -> Result<DecisionOut, ServiceError> {
        self.bounded(self.decide_now(id, frame)).await
    }

    async fn decide_now(&self, id: &str, frame: Frame) -> Result<DecisionOut, ServiceError> {
        let start = Instant::now();
        if !self.is_accepting() {
            return self.fail(ServiceError::Unavailable);
        }
        if let Err(e) = frame.validate(&self.config.frame_limits) {
            return self.fail(e.into());
        }
        let validate_s = start.elapsed().as_secs_f64();
        let session = self.session(id)?;
        let allowed = session
            .rate
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take(Instant::now());
        if let Err(retry_after_s) = allowed {
            return self.fail(ServiceError::RateLimited {
                rate_hz: self.config.frame_rate_hz,
                burst: self.config.frame_burst,
                retry_after_s,
            });
        }
        session.touch();
        let turn = session.turn.clone().lock_owned().await;
        let index = {
            let state = session.state.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(last) = state.last_timestamp
                && frame.timestamp_s <= last
            {
                drop(state);
                return self.fail(ServiceError::InvalidArgument(format!(
                    "frame.timestamp_s: {} is not after the previous frame's {last}",
                    frame.timestamp_s
                )));
            }
            state.frames
        };
        let span = tracing::info_span!(
            "frame",
            session_id = %session.id,
            planner = session.planner.name(),
            frame_index = tracing::field::Empty,
            action = tracing::field::Empty,
            degraded = tracing::field::Empty,
        );
        let (tx, mut rx) = oneshot::channel::<Result<DecisionOut, ServiceError>>();
        let state = session.state.clone();
        let ego_zone = self
            .map
            .zone(self.map.locate((frame.ego.x, frame.ego.y)))
            .unwrap_or(FAR);
        let job_span = span.clone();
        self.pool.spawn(move || {
            let _turn = turn;
            let _enter = job_span.enter();
            let mut state = state.lock().unwrap_or_else(|e| e.into_inner());
            let t0 = Instant::now();
            let obs =
                tracing::info_span!("perception").in_scope(|| state.pipeline.perceive(&frame));
            let perception_s = t0.elapsed().as_secs_f64();
            let result = state.pipeline.step(&obs, frame.timestamp_s, None);
            state.frames += 1;
            state.last_timestamp = Some(frame.timestamp_s);
            let out = match result {
                Ok(r) => {
                    let (reason, confidence, values, intents, simulations) =
                        match (&r.decision, &r.fallback) {
                            (Some(d), None) => (
                                format!(
                                    "{} recommends {} with confidence {:.2}",
                                    state.pipeline.kind().title(),
                                    d.action.label(),
                                    d.confidence
                                ),
                                d.confidence,
                                d.action_values
                                    .iter()
                                    .map(|v| ActionValueOut {
                                        action: v.action,
                                        value: v.value,
                                        visits: v.visits,
                                    })
                                    .collect(),
                                intents_of(state.pipeline.model(), d),
                                d.stats.simulations,
                            ),
                            (_, f) => (
                                f.as_ref().map_or_else(String::new, |f| f.to_string()),
                                0.0,
                                Vec::new(),
                                Vec::new(),
                                0,
                            ),
                        };
                    Ok(DecisionOut {
                        frame_index: index,
                        action: r.action,
                        confidence,
                        action_values: values,
                        intents,
                        reason,
                        degraded: r.fallback.is_some(),
                        timings: StageTimings {
                            validate_ms: ms(validate_s),
                            perception_ms: ms(perception_s),
                            belief_ms: ms(r.update.seconds),
                            plan_ms: ms(r.plan_s),
                            total_ms: 0.0,
                        },
                        simulations,
                    })
                }
                Err(e) => Err(ServiceError::Internal(format!("belief: {e}"))),
            };
            if let Err(Ok(late)) = tx.send(out) {
                // The caller gave up at the deadline and told the driver the fallback:
                // the next belief update must condition on that, not on this.
                drop(late);
                state.pipeline.commit(fallback_action(ego_zone));
            }
        });
        let waited = tokio::time::timeout(session.deadline, &mut rx)
            .instrument(span.clone())
            .await;
        let outcome = match waited {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => Err(ServiceError::Internal("the planning job was lost".into())),
            Err(_) => {
                rx.close();
                match rx.try_recv() {
                    Ok(r) => r,
                    Err(_) => {
                        self.metrics
                            .deadline_misses
                            .get_or_create(&PlannerLabels {
                                planner: session.planner.name().to_string(),
                            })
                            .inc();
                        let f = Fallback::DeadlineMissed {
                            deadline_ms: ms(session.deadline.as_secs_f64()),
                        };
                        Ok(DecisionOut {
                            frame_index: index,
                            action: fallback_action(ego_zone),
                            confidence: 0.0,
                            action_values: Vec::new(),
                            intents: Vec::new(),
                            reason: f.to_string(),
                            degraded: true,
                            timings: StageTimings {
                                validate_ms: ms(validate_s),
                                ..StageTimings::default()
                            },
                            simulations: 0,
                        })
                    }
                }
            }
        };
        session.touch();
        match outcome {
            Ok(mut d) => {
                d.timings.total_ms = ms(start.elapsed().as_secs_f64());
                let t = &d.timings;
                for (stage, v) in [
                    ("validate", t.validate_ms),
                    ("perception", t.perception_ms),
                    ("belief", t.belief_ms),
                    ("plan", t.plan_ms),
                    ("total", t.total_ms),
                ] {
                    self.metrics.stage(stage, v / 1e3);
                }
                self.metrics
                    .decisions
                    .get_or_create(&DecisionLabels {
                        planner: session.planner.name().to_string(),
                        action: d.action.label().to_string(),
                        degraded: d.degraded.to_string(),
                    })
                    .inc();
                span.record("frame_index", d.frame_index);
                span.record("action", d.action.label());
                span.record("degraded", d.degraded);
                Ok(d)
            }
            Err(e) => self.fail(e),
        }
    }
}
