//! The transport-free core: sessions, their frames in order, planning on a compute pool,
//! the deadline and its fallback, limits and expiry. The gRPC and REST layers call only
//! this.

use super::api::{
    BeliefSummary, ClosedSession, CreateSession, DecisionOut, PlannerInfo, SessionInfo,
    SessionSettings, StageTimings,
};
use super::error::ServiceError;
use super::limits::FrameRateLimit;
use super::metrics::{DecisionLabels, PlannerLabels, ServiceMetrics};
use super::settings::{self, CoreConfig};
use crate::intersection::{Approach, ConflictTable, Control, Layout, MapFrame, Route};
use crate::pipeline::{Fallback, PlannerKind, QmdpCache, SessionDefaults, SessionPipeline};
use crate::pomdp::right_of_way::{RowAction, RowContext, RowModel};
use crate::sensors::Frame;
use rand::RngExt;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tracing::Instrument;

/// What a session holds between frames.
struct SessionState {
    pipeline: SessionPipeline,
    frames: u64,
    last_timestamp: Option<f64>,
}

impl SessionState {
    /// Runs frame `index` through the pipeline (fusion, perception, belief, planner) and
    /// answers it; the frame counts as decided whatever the outcome.
    fn decide(
        &mut self,
        frame: &Frame,
        index: u64,
        validate_ms: f64,
    ) -> Result<DecisionOut, ServiceError> {
        let t0 = Instant::now();
        let obs = tracing::info_span!("perception").in_scope(|| self.pipeline.perceive(frame));
        let perception_ms = ms(t0.elapsed().as_secs_f64());
        let result = self.pipeline.step(&obs, frame.timestamp_s);
        self.frames += 1;
        self.last_timestamp = Some(frame.timestamp_s);
        let step = result.map_err(|e| ServiceError::Internal(format!("belief: {e}")))?;
        let timings = StageTimings {
            validate_ms,
            perception_ms,
            belief_ms: ms(step.update.seconds),
            plan_ms: ms(step.plan_s),
            total_ms: 0.0,
        };
        Ok(DecisionOut::from_step(
            index,
            &self.pipeline,
            &step,
            timings,
        ))
    }
}

/// One open session.
struct Session {
    id: String,
    planner: PlannerKind,
    settings: SessionSettings,
    context: super::api::IntersectionContext,
    /// The map frame the session's positions are in, if not the junction frame.
    map_frame: Option<MapFrame>,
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

    fn state(&self) -> std::sync::MutexGuard<'_, SessionState> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The index `frame` will have and its conservative answer, if its timestamp comes
    /// after the last frame's (the caller holds the session's turn).
    fn admit(&self, frame: &Frame) -> Result<(u64, RowAction), ServiceError> {
        let state = self.state();
        if let Some(last) = state.last_timestamp
            && frame.timestamp_s <= last
        {
            return Err(ServiceError::InvalidArgument(format!(
                "frame.timestamp_s: {} is not after the previous frame's {last}",
                frame.timestamp_s
            )));
        }
        Ok((state.frames, state.pipeline.fallback_for(frame)))
    }
}

/// The decision service's core.
pub struct DecisionService {
    config: CoreConfig,
    /// What every session starts from (model, belief filter, planner defaults): sessions
    /// decide exactly as the suite does.
    defaults: SessionDefaults,
    conflicts: Arc<ConflictTable>,
    cache: Arc<QmdpCache>,
    pool: rayon::ThreadPool,
    sessions: Mutex<HashMap<String, Arc<Session>>>,
    metrics: ServiceMetrics,
    accepting: AtomicBool,
    /// Warm-up jobs still running.
    warming: Arc<std::sync::atomic::AtomicUsize>,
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
        let defaults = SessionDefaults::default();
        let conflicts = Arc::new(ConflictTable::new(&Layout::default()));
        let cache = Arc::new(QmdpCache::default());
        let warming = Arc::new(std::sync::atomic::AtomicUsize::new(0));
        if config.warm_up {
            // The paper's two rule sets, which readiness waits for. The others are solved
            // when a session first needs one, in its creation job on the pool (about a
            // second, once per context): solving all 21 here would hold the pool for
            // about 16 s after readiness, in front of the first live decisions.
            let contexts = [Control::Uncontrolled, Control::AllWayStop]
                .into_iter()
                .flat_map(|control| Route::ALL.map(|route| (control, Approach::South, route)));
            for (control, ego_approach, route) in contexts {
                let model = RowModel::with_conflicts(
                    RowContext {
                        control,
                        ego_approach,
                        ego_route: route,
                    },
                    defaults.model.clone(),
                    conflicts.clone(),
                );
                let (cache, warming) = (cache.clone(), warming.clone());
                let qmdp = defaults.planners.qmdp.clone();
                warming.fetch_add(1, Ordering::SeqCst);
                pool.spawn(move || {
                    if let Err(e) = cache.get(&model, &qmdp) {
                        tracing::error!(error = %e, "QMDP warm-up failed");
                    }
                    warming.fetch_sub(1, Ordering::SeqCst);
                });
            }
        }
        Ok(DecisionService {
            warming,
            conflicts,
            defaults,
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
        };
        PlannerKind::ALL
            .iter()
            .map(|&k| PlannerInfo {
                planner: k,
                description: describe(k).to_string(),
                defaults: settings::defaults_for(k, &self.config, &self.defaults),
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
        let settings = match settings::resolve(
            request.planner,
            request.settings,
            &self.config,
            &self.defaults,
        ) {
            Ok(s) => s,
            Err(e) => return self.fail(e),
        };
        let c = request.context;
        if let Err(e) = c.ego_vehicle.validate("context.ego_vehicle") {
            return self.fail(ServiceError::InvalidArgument(e.to_string()));
        }
        let layout = match junction_of(&c) {
            Ok(layout) => layout,
            Err(e) => return self.fail(ServiceError::InvalidArgument(e)),
        };
        let map_frame = layout.map_frame().copied();
        let context = RowContext {
            control: c.control,
            ego_approach: c.ego_approach,
            ego_route: c.ego_route,
        };
        let (model_config, builtin) = (self.defaults.model.clone(), self.conflicts.clone());
        let defaults = settings::session_defaults(&settings, &self.defaults, &self.config);
        let cache = self.cache.clone();
        let (kind, seed) = (request.planner, settings.seed);
        let (tx, rx) = oneshot::channel();
        self.pool.spawn(move || {
            // The built-in junction's paths are shared; another junction's are built here,
            // on the pool (a few milliseconds).
            let conflicts = if layout.is_builtin() {
                builtin
            } else {
                Arc::new(ConflictTable::new(&layout))
            };
            let model = RowModel::with_conflicts(context, model_config, conflicts);
            let built = SessionPipeline::new(kind, model, seed, &defaults, &cache);
            let _ = tx.send(built.map(|p| p.with_ego_vehicle(c.ego_vehicle)));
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
            map_frame,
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
        let state = s.state();
        SessionInfo {
            session_id: s.id.clone(),
            planner: s.planner,
            settings: s.settings,
            context: s.context.clone(),
            frames: state.frames,
            last_timestamp_s: state.last_timestamp,
            idle_s: s.idle().as_secs_f64(),
            belief: BeliefSummary::of(&state.pipeline),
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
                let frames = s.state().frames;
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
        let session = self.session(id)?;
        let mut frame = frame;
        if let Some(map) = &session.map_frame {
            frame.into_junction_frame(map);
        }
        if let Err(e) = frame.validate(&self.config.frame_limits) {
            return self.fail(e.into());
        }
        let validate_ms = ms(start.elapsed().as_secs_f64());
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
        let (index, fallback) = match session.admit(&frame) {
            Ok(admitted) => admitted,
            Err(e) => return self.fail(e),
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
        let (state, job_span) = (session.state.clone(), span.clone());
        self.pool.spawn(move || {
            let _turn = turn;
            let _enter = job_span.enter();
            let mut state = state.lock().unwrap_or_else(|e| e.into_inner());
            if let Err(Ok(_late)) = tx.send(state.decide(&frame, index, validate_ms)) {
                // The caller gave up at the deadline and told the driver the fallback:
                // the next belief update must condition on that, not on this.
                state.pipeline.commit(fallback);
            }
        });
        let outcome = match tokio::time::timeout(session.deadline, &mut rx)
            .instrument(span.clone())
            .await
        {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => Err(ServiceError::Internal("the planning job was lost".into())),
            Err(_) => {
                rx.close();
                rx.try_recv()
                    .unwrap_or_else(|_| Ok(self.missed(&session, index, fallback, validate_ms)))
            }
        };
        session.touch();
        match outcome {
            Ok(d) => Ok(self.delivered(&session, d, start, &span)),
            Err(e) => self.fail(e),
        }
    }

    /// The answer to frame `index` when the planner missed the session's deadline.
    fn missed(
        &self,
        session: &Session,
        index: u64,
        fallback: RowAction,
        validate_ms: f64,
    ) -> DecisionOut {
        self.metrics
            .deadline_misses
            .get_or_create(&PlannerLabels {
                planner: session.planner.name().to_string(),
            })
            .inc();
        let reason = Fallback::DeadlineMissed {
            deadline_ms: ms(session.deadline.as_secs_f64()),
        };
        let timings = StageTimings {
            validate_ms,
            ..StageTimings::default()
        };
        DecisionOut::fallback(index, fallback, reason.to_string(), timings)
    }

    /// Stamps the total time on a decision and counts it in the metrics and the frame's
    /// span.
    fn delivered(
        &self,
        session: &Session,
        mut d: DecisionOut,
        start: Instant,
        span: &tracing::Span,
    ) -> DecisionOut {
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
        d
    }
}

/// The session's junction, validated against its context: the description itself, its
/// signs against the rule set, and the ego's arm and route on it. The error names the
/// field.
fn junction_of(c: &super::api::IntersectionContext) -> Result<Layout, String> {
    let layout = Layout::new(&c.junction).map_err(|e| format!("context.junction.{e}"))?;
    c.control
        .check_signs(&layout)
        .map_err(|e| format!("context.{e}"))?;
    if !layout.has(c.ego_approach) {
        return Err(format!(
            "context.ego_approach: the junction has no {:?} arm",
            c.ego_approach
        )
        .to_lowercase());
    }
    if !layout.has_route(c.ego_approach, c.ego_route) {
        return Err(format!(
            "context.ego_route: {:?} from the {:?} arm leads to the {:?} slot, which the junction lacks",
            c.ego_route,
            c.ego_approach,
            c.ego_route.exit(c.ego_approach)
        )
        .to_lowercase());
    }
    Ok(layout)
}
