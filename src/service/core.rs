//! The transport-free core: sessions and the clients they belong to, their frames in
//! order, planning on the fair planning pool, the deadline (queueing included) and its
//! fallback, retries answered from the last decision, limits and expiry. The gRPC and
//! REST layers call only this.

use super::admission::LoadGauge;
use super::api::{
    Backlog, BeliefSummary, ClosedSession, CreateSession, DecisionOut, PlannerInfo, SessionInfo,
    SessionSettings, StageTimings,
};
use super::clients::Caller;
use super::error::ServiceError;
use super::limits::FrameRateLimit;
use super::live_scene::{LiveScene, LiveView};
use super::metrics::{ClientLabels, DecisionLabels, PlannerLabels, STAGES, ServiceMetrics};
use super::recording::{Event, FORMAT, Recorder, SessionHeader, SessionRecording, StepRecord};
use super::routing;
use super::scene::SceneBuilder;
use super::scheduler::FairScheduler;
use super::settings::{self, CoreConfig};
use super::telemetry::TraceId;
use crate::intersection::{Approach, ConflictTable, Control, Layout, MapFrame, Route};
use crate::pipeline::{
    Fallback, PipelineError, PlannerKind, QmdpCache, SessionDefaults, SessionPipeline,
};
use crate::planners::Interrupt;
use crate::pomdp::right_of_way::{RowAction, RowContext, RowModel};
use crate::sensors::Frame;
use rand::RngExt;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::oneshot;
use tracing::Instrument;

/// What a session holds between frames.
struct SessionState {
    pipeline: SessionPipeline,
    frames: u64,
    last_timestamp: Option<f64>,
    /// What the last frame was answered: a retry of it (the same frame again) gets it
    /// again.
    last_answer: Option<Result<DecisionOut, ServiceError>>,
    /// The last frame's [`fingerprint`].
    last_fingerprint: u64,
}

/// A hash of everything a frame carries, to tell a retry (the same frame again) from a
/// different frame that reuses the last timestamp. Numbers enter as their shortest
/// round-trip text (`serde_json`'s), streamed into the hasher: no string is built.
fn fingerprint(frame: &Frame) -> u64 {
    use std::hash::{Hash, Hasher};
    /// Feeds written bytes to a hasher.
    struct HashWriter<'a>(&'a mut std::collections::hash_map::DefaultHasher);
    impl std::io::Write for HashWriter<'_> {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            self.0.write(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }
    let mut h = std::collections::hash_map::DefaultHasher::new();
    frame.timestamp_s.to_bits().hash(&mut h);
    // Plain data: serialising it cannot fail, and a failure would only weaken the hash.
    let _ = serde_json::to_writer(
        HashWriter(&mut h),
        &(
            &frame.ego,
            &frame.objects,
            &frame.cameras,
            &frame.road_surface,
        ),
    );
    for b in &frame.lidar {
        let _ = serde_json::to_writer(
            HashWriter(&mut h),
            &(&b.sensor_id, &b.fields, b.point_step, b.point_count),
        );
        b.data.hash(&mut h);
    }
    h.finish()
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
        let decided = decide_frame(&mut self.pipeline, frame, index, validate_ms);
        self.frames += 1;
        self.last_timestamp = Some(frame.timestamp_s);
        self.last_fingerprint = fingerprint(frame);
        decided
    }

    /// What readers of the session see until the next frame is decided.
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            frames: self.frames,
            last_timestamp: self.last_timestamp,
            belief: BeliefSummary::of(&self.pipeline),
        }
    }
}

/// Decides frame `index` on `pipeline` (perception, belief, planner, safety check): the
/// one step every session runs, live or replayed from a recording.
pub(crate) fn decide_frame(
    pipeline: &mut SessionPipeline,
    frame: &Frame,
    index: u64,
    validate_ms: f64,
) -> Result<DecisionOut, ServiceError> {
    let t0 = Instant::now();
    let obs = tracing::info_span!("perception").in_scope(|| pipeline.perceive(frame));
    let perception_ms = ms(t0.elapsed().as_secs_f64());
    let step = pipeline
        .step(&obs, frame.timestamp_s)
        .map_err(|e| ServiceError::Internal(format!("belief: {e}")))?;
    let timings = StageTimings {
        validate_ms,
        perception_ms,
        belief_ms: ms(step.update.seconds),
        plan_ms: ms(step.plan_s),
        total_ms: 0.0,
    };
    Ok(DecisionOut::from_step(index, pipeline, &step, timings))
}

/// Builds a session's pipeline: its junction's model (`builtin` holds the built-in
/// junction's shared paths; another junction's are built here), planner `kind`, the
/// session's resolved `defaults` and `seed`, and the ego's body.
pub(crate) fn session_pipeline(
    kind: PlannerKind,
    c: &super::api::IntersectionContext,
    layout: &Layout,
    defaults: &SessionDefaults,
    seed: u64,
    cache: &QmdpCache,
    builtin: Option<Arc<ConflictTable>>,
) -> Result<SessionPipeline, PipelineError> {
    let conflicts = match builtin {
        Some(shared) if layout.is_builtin() => shared,
        _ => Arc::new(ConflictTable::new(layout)),
    };
    let context = RowContext {
        control: c.control,
        ego_approach: c.ego_approach,
        ego_route: c.ego_route,
    };
    let model = RowModel::with_conflicts(context, defaults.model.clone(), conflicts);
    SessionPipeline::new(kind, model, seed, defaults, cache)
        .map(|p| p.with_ego_vehicle(c.ego_vehicle))
}

/// A session as readers see it (describe, list, close), published after each decision so
/// that reading never waits for a search.
#[derive(Clone)]
struct Snapshot {
    frames: u64,
    last_timestamp: Option<f64>,
    belief: Option<BeliefSummary>,
}

/// A frame let in: a new one with its index and conservative answer, or a retry of the
/// last one, answered as it was.
enum Admission {
    New { index: u64, fallback: RowAction },
    Retry(Box<Result<DecisionOut, ServiceError>>),
}

/// What a frame's planning job tells its caller.
enum JobOutcome {
    /// Decided in time.
    Decided(Box<DecisionOut>),
    /// The deadline passed first: the caller answers (and the job committed) the fallback.
    Missed,
}

/// One open session.
struct Session {
    id: String,
    /// The client that opened it: the only one that can see it.
    owner: Caller,
    planner: PlannerKind,
    settings: SessionSettings,
    context: super::api::IntersectionContext,
    /// The map frame the session's positions are in, if not the junction frame.
    map_frame: Option<MapFrame>,
    state: Arc<Mutex<SessionState>>,
    snapshot: Arc<Mutex<Snapshot>>,
    /// Frames queue here, so that one session's frames run in arrival order.
    turn: Arc<tokio::sync::Mutex<()>>,
    last_active: Mutex<Instant>,
    deadline: Duration,
    rate: Mutex<FrameRateLimit>,
    /// Frames that have come for the session's turn, counted; a frame that finds a later
    /// count when its turn comes has been superseded (backlog `latest`).
    arrivals: AtomicU64,
    /// Frames skipped since the last decision, which counts them in `frames_skipped`.
    skipped: AtomicU64,
    /// The owner's load gauge, looked up once at creation rather than on every frame.
    load: Arc<LoadGauge>,
    /// Where the session is recorded, if it asked to be (set once it is open).
    recording: std::sync::OnceLock<Arc<SessionRecording>>,
    /// Its scene for the live viewer, when the server serves one.
    live: Option<LiveView>,
}

impl Session {
    /// Records `event` if the session is recorded.
    fn note(&self, event: Event) {
        if let Some(r) = self.recording.get() {
            r.event(event);
        }
    }

    fn touch(&self) {
        *self.last_active.lock().unwrap_or_else(|e| e.into_inner()) = Instant::now();
    }

    fn idle(&self) -> Duration {
        self.last_active
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .elapsed()
    }

    /// Whether any of its frames has been answered (its load is in its client's gauge).
    fn answered(&self) -> bool {
        self.snapshot
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .frames
            > 0
    }

    fn snapshot(&self) -> Snapshot {
        self.snapshot
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Lets `frame` in if its timestamp comes after the last frame's, or answers a retry
    /// of the last frame (the same timestamp) as it was answered. The caller holds the
    /// session's turn, so no job holds the state.
    fn admit(&self, frame: &Frame) -> Result<Admission, ServiceError> {
        let state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(last) = state.last_timestamp {
            if frame.timestamp_s == last
                && let Some(answer) = &state.last_answer
                && fingerprint(frame) == state.last_fingerprint
            {
                return Ok(Admission::Retry(Box::new(answer.clone())));
            }
            if frame.timestamp_s == last {
                return Err(ServiceError::InvalidArgument(format!(
                    "frame.timestamp_s: {last} is the previous frame's, with other content (a \
                     retry repeats the frame exactly)"
                )));
            }
            if frame.timestamp_s < last {
                return Err(ServiceError::InvalidArgument(format!(
                    "frame.timestamp_s: {} is not after the previous frame's {last}",
                    frame.timestamp_s
                )));
            }
        }
        Ok(Admission::New {
            index: state.frames,
            fallback: state.pipeline.fallback_for(frame),
        })
    }
}

/// The answer to frame `index` when the planner missed a deadline of `deadline` (the
/// same whether the caller or the job builds it, so that a retry gets what was told).
fn fallback_answer(
    index: u64,
    fallback: RowAction,
    deadline: Duration,
    validate_ms: f64,
) -> DecisionOut {
    let reason = Fallback::DeadlineMissed {
        deadline_ms: ms(deadline.as_secs_f64()),
    };
    let timings = StageTimings {
        validate_ms,
        ..StageTimings::default()
    };
    DecisionOut::fallback(index, fallback, reason.to_string(), timings)
}

/// What one frame's planning job needs.
struct FrameJob {
    frame: Frame,
    index: u64,
    fallback: RowAction,
    validate_ms: f64,
    deadline: Duration,
    interrupt: Interrupt,
    /// Counts the lidar points fusion dropped (non-finite or out of range).
    dropped_points: prometheus_client::metrics::counter::Counter,
    /// Where the frame and what the session kept of it are recorded.
    recording: Option<Arc<SessionRecording>>,
    /// Where the answer is shown live.
    live: Option<LiveView>,
}

impl FrameJob {
    /// Decides the frame on `state`, answers `tx`, and leaves the session as its caller
    /// told the driver: the decision if the caller took it in time, else the fallback,
    /// which the next belief update then conditions on. Either is kept for a retry.
    fn run(
        self,
        state: &mut SessionState,
        snapshot: &Mutex<Snapshot>,
        tx: oneshot::Sender<Result<JobOutcome, ServiceError>>,
    ) {
        state.pipeline.set_interrupt(self.interrupt.clone());
        let decided = state.decide(&self.frame, self.index, self.validate_ms);
        self.dropped_points
            .inc_by(state.pipeline.dropped_points() as u64);
        // Readers see the frame before its caller has the answer.
        *snapshot.lock().unwrap_or_else(|e| e.into_inner()) = state.snapshot();
        // Past the deadline the caller answers the fallback, whatever the search did.
        let missed = self.interrupt.is_raised();
        let outcome = match &decided {
            _ if missed => Ok(JobOutcome::Missed),
            Ok(d) => Ok(JobOutcome::Decided(Box::new(d.clone()))),
            Err(e) => Err(e.clone()),
        };
        let taken = tx.send(outcome).is_ok();
        let told_fallback = missed || (!taken && decided.is_ok());
        state.last_answer = Some(if told_fallback {
            state.pipeline.commit(self.fallback);
            Ok(fallback_answer(
                self.index,
                self.fallback,
                self.deadline,
                self.validate_ms,
            ))
        } else {
            decided
        });
        if let (Some(v), Some(Ok(d))) = (&self.live, &state.last_answer) {
            v.scene.show(&v.session_id, &v.builder, &self.frame, d);
        }
        if let Some(r) = self.recording {
            let step = StepRecord {
                frame_index: self.index,
                timestamp_s: self.frame.timestamp_s,
                committed_fallback: told_fallback,
                fallback: self.fallback,
                search_cut: missed,
                belief: snapshot
                    .lock()
                    .unwrap_or_else(|e| e.into_inner())
                    .belief
                    .clone(),
            };
            r.frame(self.index, self.frame, step);
        }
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
    pool: FairScheduler,
    sessions: Mutex<HashMap<String, Arc<Session>>>,
    /// Each client's frame rate over all its sessions.
    client_rates: Mutex<HashMap<Arc<str>, FrameRateLimit>>,
    metrics: ServiceMetrics,
    accepting: AtomicBool,
    /// How much of their deadline each client's recent frames took: a client's new
    /// sessions wait while its own is high, so that one client's load never closes the
    /// door on another's.
    client_load: Mutex<HashMap<Arc<str>, Arc<LoadGauge>>>,
    /// Warm-up jobs still running.
    warming: Arc<std::sync::atomic::AtomicUsize>,
    /// The recorder, when the server has a recording directory.
    recorder: Option<Recorder>,
    /// The live scene, when the server serves one (set once, at the start).
    live_scene: std::sync::OnceLock<Arc<LiveScene>>,
}

/// Sessions a client may open before any of them has been answered: its load gauge has
/// nothing to go on until then (docs/API.md "At capacity").
pub const UNMEASURED_SESSIONS: usize = 16;

/// The share of their deadline a client's frames are expected to take with one session
/// more: its gauge's `level` over its `answered` sessions, scaled by the sessions it would
/// have (as in a closed loop on a saturated core, where the wait grows with the sessions
/// queued). `None` where nothing has been answered and [`UNMEASURED_SESSIONS`] already
/// wait for their first answer.
fn expected_level(level: f64, answered: usize, unanswered: usize) -> Option<f64> {
    if answered == 0 {
        return (unanswered < UNMEASURED_SESSIONS).then_some(level);
    }
    Some(level * (answered + unanswered + 1) as f64 / answered as f64)
}

fn ms(seconds: f64) -> f64 {
    seconds * 1e3
}

impl DecisionService {
    /// A core with `config`, for one client.
    pub fn new(config: CoreConfig) -> Result<Self, ServiceError> {
        Self::for_clients(config, 1)
    }

    /// A core with `config` for `clients` named clients: with two or more, no client may
    /// hold every planning thread (`core.client_threads`).
    pub fn for_clients(config: CoreConfig, clients: usize) -> Result<Self, ServiceError> {
        config.check()?;
        let threads = if config.compute_threads == 0 {
            std::thread::available_parallelism().map_or(2, |n| n.get())
        } else {
            config.compute_threads
        };
        let share = match config.client_threads {
            0 if clients >= 2 && threads >= 2 => threads - 1,
            0 => threads,
            n => n,
        };
        let pool = FairScheduler::new(threads, share)
            .map_err(|e| ServiceError::Internal(format!("planning pool: {e}")))?;
        let warm_up_client: Arc<str> = "rowguard-warm-up".into();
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
                pool.submit(&warm_up_client, move || {
                    if let Err(e) = cache.get(&model, &qmdp) {
                        tracing::error!(error = %e, "QMDP warm-up failed");
                    }
                    warming.fetch_sub(1, Ordering::SeqCst);
                });
            }
        }
        let metrics = ServiceMetrics::default();
        let recorder = match &config.recording.dir {
            Some(_) => Some(
                Recorder::start(&config.recording, metrics.recorder.clone()).map_err(|e| {
                    ServiceError::InvalidArgument(format!("core.recording.dir: {e}"))
                })?,
            ),
            None => None,
        };
        Ok(DecisionService {
            recorder,
            live_scene: std::sync::OnceLock::new(),
            warming,
            conflicts,
            defaults,
            config,
            cache,
            pool,
            sessions: Mutex::new(HashMap::new()),
            client_rates: Mutex::new(HashMap::new()),
            metrics,
            accepting: AtomicBool::new(true),
            client_load: Mutex::new(HashMap::new()),
        })
    }

    /// Serves the scene of one session live on `scene` (the server sets it at its start;
    /// a second is ignored).
    pub fn show_live(&self, scene: Arc<LiveScene>) {
        let _ = self.live_scene.set(scene);
    }

    /// The live scene's scene builder for a session opened with `pipeline`, when there
    /// is a live scene; the session becomes the followed one unless one was named.
    fn live_view(
        &self,
        id: &str,
        pipeline: &SessionPipeline,
        ego: crate::sensors::EgoVehicle,
    ) -> Option<LiveView> {
        let scene = self.live_scene.get()?.clone();
        scene.opened(id);
        Some(LiveView {
            builder: Arc::new(SceneBuilder::new(pipeline.model().layout(), ego)),
            scene,
            session_id: id.into(),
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

    /// Finishes every recording (the server's last act on a clean stop), waiting at most
    /// `timeout`.
    pub fn finish_recordings(&self, timeout: Duration) {
        if let Some(r) = &self.recorder {
            r.finish(timeout);
        }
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

    /// Session `id`, if `caller` opened it: another client's session is not found, so
    /// that an id tells a stranger nothing.
    fn session(&self, caller: &Caller, id: &str) -> Result<Arc<Session>, ServiceError> {
        match self.sessions().get(id) {
            Some(s) if s.owner.client == caller.client => Ok(s.clone()),
            _ => self.fail(ServiceError::NotFound(id.to_string())),
        }
    }

    /// Refuses a session `caller` may not open beside `sessions` (locked, so that a
    /// burst of creations is judged one by one): at capacity by the client's load
    /// ([`Self::admit_by_load`]), or over the service's session limit or the client's own.
    fn may_open(
        &self,
        sessions: &HashMap<String, Arc<Session>>,
        caller: &Caller,
    ) -> Result<(), ServiceError> {
        let (mut answered, mut unanswered) = (0usize, 0usize);
        for s in sessions
            .values()
            .filter(|s| s.owner.client == caller.client)
        {
            if s.answered() {
                answered += 1;
            } else {
                unanswered += 1;
            }
        }
        self.admit_by_load(caller, answered, unanswered)?;
        if sessions.len() >= self.config.max_sessions {
            return self.fail(ServiceError::ResourceExhausted(format!(
                "session limit of {} reached",
                self.config.max_sessions
            )));
        }
        if answered + unanswered >= self.config.client_max_sessions {
            return self.fail(ServiceError::ResourceExhausted(format!(
                "client {:?} has its limit of {} sessions open",
                caller.client, self.config.client_max_sessions
            )));
        }
        Ok(())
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
        caller: &Caller,
        request: CreateSession,
    ) -> Result<SessionInfo, ServiceError> {
        let span = tracing::info_span!("create_session", client = %caller.client);
        let planner = request.planner.name();
        let result = self
            .bounded(self.open_session(caller, request))
            .instrument(span.clone())
            .await;
        let trace_id = TraceId(&span);
        match &result {
            Ok(s) => tracing::info!(
                parent: &span,
                session_id = %s.session_id,
                client = %caller.client,
                planner,
                %trace_id,
                "session opened"
            ),
            Err(e) => tracing::debug!(
                parent: &span,
                client = %caller.client,
                planner,
                %trace_id,
                code = e.code(),
                error = %e,
                "session refused"
            ),
        }
        result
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

    async fn open_session(
        &self,
        caller: &Caller,
        request: CreateSession,
    ) -> Result<SessionInfo, ServiceError> {
        if !self.is_accepting() {
            return self.fail(ServiceError::Unavailable);
        }
        self.may_open(&self.sessions(), caller)?;
        if let Some(id) = &request.session_id {
            if !routing::is_session_id(id) {
                return self.fail(ServiceError::InvalidArgument(
                    "session_id: not 32 lowercase hex digits".into(),
                ));
            }
            if self.sessions().contains_key(id) {
                return self.fail(ServiceError::AlreadyExists(id.clone()));
            }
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
        if settings.record && self.recorder.is_none() {
            return self.fail(ServiceError::InvalidArgument(RECORD_OFF.into()));
        }
        let c = request.context;
        if let Err(e) = c.ego_vehicle.validate("context.ego_vehicle") {
            return self.fail(ServiceError::InvalidArgument(e.to_string()));
        }
        let layout = match junction_of(&c) {
            Ok(layout) => layout,
            Err(e) => return self.fail(ServiceError::InvalidArgument(e)),
        };
        let map_frame = layout.map_frame().copied();
        let defaults = settings::session_defaults(&settings, &self.defaults, &self.config);
        let recorded_defaults = settings.record.then(|| defaults.clone());
        let built =
            self.build_pipeline(caller, request.planner, &c, layout, defaults, settings.seed);
        let pipeline = built.await?;
        let id = request
            .session_id
            .unwrap_or_else(|| format!("{:032x}", rand::rng().random::<u128>()));
        let live = self.live_view(&id, &pipeline, c.ego_vehicle);
        let state = SessionState {
            pipeline,
            frames: 0,
            last_timestamp: None,
            last_answer: None,
            last_fingerprint: 0,
        };
        let session = Arc::new(Session {
            id: id.clone(),
            owner: caller.clone(),
            planner: request.planner,
            settings,
            context: c,
            map_frame,
            snapshot: Arc::new(Mutex::new(state.snapshot())),
            state: Arc::new(Mutex::new(state)),
            turn: Arc::new(tokio::sync::Mutex::new(())),
            last_active: Mutex::new(Instant::now()),
            deadline: Duration::from_secs_f64(
                settings.deadline_ms.unwrap_or(self.config.deadline_ms) / 1e3,
            ),
            rate: Mutex::new(FrameRateLimit::new(
                self.config.frame_rate_hz,
                self.config.frame_burst,
            )),
            arrivals: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
            load: self.load_of(caller),
            recording: std::sync::OnceLock::new(),
            live,
        });
        {
            // The limits again, with the insertion: a burst of creations must not pass
            // them together.
            let mut sessions = self.sessions();
            self.may_open(&sessions, caller)?;
            if sessions.contains_key(&id) {
                drop(sessions);
                return self.fail(ServiceError::AlreadyExists(id));
            }
            sessions.insert(id.clone(), session.clone());
            self.metrics.sessions.set(sessions.len() as i64);
        }
        if let Some(defaults) = recorded_defaults {
            self.start_recording(&session, defaults);
        }
        self.metrics.sessions_created.inc();
        Ok(self.describe(&session))
    }

    /// Builds a session's pipeline on the planning pool. Building can take a second (QMDP
    /// solves a new context): builds queue apart from the client's frames and never hold
    /// every thread, so that its open sessions keep meeting their deadlines meanwhile.
    async fn build_pipeline(
        &self,
        caller: &Caller,
        kind: PlannerKind,
        c: &super::api::IntersectionContext,
        layout: Layout,
        defaults: SessionDefaults,
        seed: u64,
    ) -> Result<SessionPipeline, ServiceError> {
        let (builtin, cache, context) = (self.conflicts.clone(), self.cache.clone(), c.clone());
        let (tx, rx) = oneshot::channel();
        let builds: Arc<str> = format!("{}/session-builds", caller.client).into();
        let share = self.pool.threads().saturating_sub(1).max(1);
        self.pool.submit_within(&builds, share, move || {
            // The built-in junction's paths are shared; another junction's are built here,
            // on the pool (a few milliseconds).
            let built = session_pipeline(
                kind,
                &context,
                &layout,
                &defaults,
                seed,
                &cache,
                Some(builtin),
            );
            let _ = tx.send(built);
        });
        match rx.await {
            Ok(Ok(p)) => Ok(p),
            Ok(Err(e)) => self.fail(ServiceError::InvalidArgument(format!("settings: {e}"))),
            Err(_) => self.fail(ServiceError::Internal("the build job was lost".into())),
        }
    }

    /// Begins the recording of `session`, opened with `defaults`.
    fn start_recording(&self, session: &Session, defaults: SessionDefaults) {
        let Some(recorder) = &self.recorder else {
            return;
        };
        let header = SessionHeader {
            format: FORMAT.to_string(),
            part: 0,
            session_id: session.id.clone(),
            client: session.owner.client.to_string(),
            planner: session.planner,
            settings: session.settings,
            context: session.context.clone(),
            defaults,
            rowguard_version: env!("CARGO_PKG_VERSION").to_string(),
            opened_unix_ms: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_millis() as u64),
        };
        let _ = session.recording.set(Arc::new(recorder.open(header)));
    }

    /// The session as its last published snapshot shows it: never waits for a search.
    fn describe(&self, s: &Session) -> SessionInfo {
        let snapshot = s.snapshot();
        SessionInfo {
            session_id: s.id.clone(),
            planner: s.planner,
            settings: s.settings,
            context: s.context.clone(),
            frames: snapshot.frames,
            last_timestamp_s: snapshot.last_timestamp,
            idle_s: s.idle().as_secs_f64(),
            belief: snapshot.belief,
        }
    }

    /// Describes a session of `caller`'s.
    pub fn get_session(&self, caller: &Caller, id: &str) -> Result<SessionInfo, ServiceError> {
        let s = self.session(caller, id)?;
        Ok(self.describe(&s))
    }

    /// Lists `caller`'s open sessions (every client's, for an admin).
    pub fn list_sessions(&self, caller: &Caller) -> Vec<SessionInfo> {
        let sessions: Vec<Arc<Session>> = self
            .sessions()
            .values()
            .filter(|s| caller.admin || s.owner.client == caller.client)
            .cloned()
            .collect();
        let mut out: Vec<SessionInfo> = sessions.iter().map(|s| self.describe(s)).collect();
        out.sort_by(|a, b| a.session_id.cmp(&b.session_id));
        out
    }

    /// Closes a session of `caller`'s (a frame in flight finishes; its answer is still
    /// delivered).
    pub fn close_session(&self, caller: &Caller, id: &str) -> Result<ClosedSession, ServiceError> {
        let removed = {
            let mut sessions = self.sessions();
            let r = match sessions.get(id) {
                Some(s) if s.owner.client == caller.client => sessions.remove(id),
                _ => None,
            };
            self.metrics.sessions.set(sessions.len() as i64);
            r
        };
        match removed {
            Some(s) => {
                let frames = s.snapshot().frames;
                tracing::info!(session_id = %id, client = %caller.client, frames, "session closed");
                Ok(ClosedSession {
                    session_id: id.to_string(),
                    frames,
                })
            }
            None => {
                tracing::debug!(session_id = %id, client = %caller.client, "close refused: no such session");
                self.fail(ServiceError::NotFound(id.to_string()))
            }
        }
    }

    /// Closes the sessions idle for longer than the idle timeout; returns how many.
    pub fn expire_idle(&self) -> usize {
        let limit = Duration::from_secs_f64(self.config.idle_timeout_s.max(0.0));
        let mut sessions = self.sessions();
        let before = sessions.len();
        // A session with a frame in flight holds its turn: it is not idle.
        sessions.retain(|id, s| {
            let keep = s.idle() <= limit || s.turn.try_lock().is_err();
            if !keep {
                tracing::info!(session_id = %id, client = %s.owner.client, "session closed: idle");
            }
            keep
        });
        let expired = before - sessions.len();
        self.metrics.sessions.set(sessions.len() as i64);
        self.metrics.sessions_expired.inc_by(expired as u64);
        expired
    }

    /// Decides on one frame of `caller`'s session `id`. Frames of one session are decided
    /// in the order they arrive; a frame that is rejected leaves the session as it was; a
    /// retry of the last frame (its timestamp again) gets the answer that frame got.
    pub async fn decide(
        &self,
        caller: &Caller,
        id: &str,
        frame: Frame,
    ) -> Result<DecisionOut, ServiceError> {
        self.decide_newest(caller, id, frame, 0).await
    }

    /// What a session does with frames that come while one is decided (a stream reads it
    /// once, to skip what the session would skip).
    pub fn backlog(&self, caller: &Caller, id: &str) -> Result<Backlog, ServiceError> {
        Ok(self.session(caller, id)?.settings.backlog)
    }

    /// [`DecisionService::decide`] for the newest of `skipped + 1` frames a stream had
    /// waiting: the older ones were dropped unread by the planner (backlog `latest`), and
    /// the decision counts them in `frames_skipped`.
    pub async fn decide_newest(
        &self,
        caller: &Caller,
        id: &str,
        frame: Frame,
        skipped: u64,
    ) -> Result<DecisionOut, ServiceError> {
        let span = tracing::info_span!(
            "frame",
            session_id = %id,
            client = %caller.client,
            planner = tracing::field::Empty,
            frame_index = tracing::field::Empty,
            action = tracing::field::Empty,
            degraded = tracing::field::Empty,
        );
        let result = self
            .bounded(self.decide_now(caller, id, frame, skipped, &span))
            .instrument(span.clone())
            .await;
        let trace_id = TraceId(&span);
        match &result {
            Ok(d) => tracing::debug!(
                parent: &span,
                session_id = %id,
                %trace_id,
                frame_index = d.frame_index,
                action = d.action.label(),
                confidence = d.confidence,
                degraded = d.degraded,
                safety_override = d.safety_override,
                total_ms = d.timings.total_ms,
                "decision"
            ),
            Err(e) => tracing::debug!(
                parent: &span,
                session_id = %id,
                %trace_id,
                code = e.code(),
                error = %e,
                "frame rejected"
            ),
        }
        result
    }

    /// Counts `n` frames of `session` as skipped: they take frame indices (so that a
    /// decision's `frame_index` is its frame's place among those the session received)
    /// and the next decision reports them. The caller holds the session's turn.
    fn skip(&self, session: &Session, n: u64) {
        if n == 0 {
            return;
        }
        session
            .state
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .frames += n;
        session.skipped.fetch_add(n, Ordering::Relaxed);
        self.metrics.frames_skipped.inc_by(n);
    }

    /// With the session's turn: counts the `skipped` frames a stream dropped before this
    /// one (ticket `ticket`, at `timestamp_s`), and refuses this one if a newer frame
    /// waits behind it under backlog `latest` (it wins; this one is never decided).
    fn counted_skips(
        &self,
        session: &Session,
        skipped: u64,
        ticket: u64,
        timestamp_s: f64,
    ) -> Result<(), ServiceError> {
        self.skip(session, skipped);
        if skipped > 0 {
            session.note(Event::Skipped { count: skipped });
        }
        if session.settings.backlog == Backlog::Latest
            && session.arrivals.load(Ordering::Acquire) > ticket
        {
            self.skip(session, 1);
            session.note(Event::Superseded { timestamp_s });
            return self.fail(ServiceError::Superseded(format!(
                "frame.timestamp_s: {timestamp_s} was superseded by a newer frame of the session \
                 while it waited (backlog latest); the newest is decided"
            )));
        }
        Ok(())
    }

    /// The answer to a retry of the session's last frame: what that frame got.
    fn retried(
        &self,
        session: &Session,
        answer: Result<DecisionOut, ServiceError>,
        timestamp_s: f64,
    ) -> Result<DecisionOut, ServiceError> {
        self.metrics.frames_retried.inc();
        session.note(Event::Retried { timestamp_s });
        if let (Some(r), Ok(d)) = (session.recording.get(), answer.as_ref()) {
            r.decision(d);
        }
        answer.or_else(|e| self.fail(e))
    }

    /// Refuses `caller`, whose open sessions are `answered` (a frame answered) and
    /// `unanswered`, a new session while its recent frames take more than
    /// `core.admit_below` of their deadline, or would with one session more, or while
    /// too many of its sessions are still unanswered to tell (docs/API.md "At capacity").
    fn admit_by_load(
        &self,
        caller: &Caller,
        answered: usize,
        unanswered: usize,
    ) -> Result<(), ServiceError> {
        let limit = self.config.admit_below;
        if limit <= 0.0 {
            return Ok(());
        }
        let level = self.load_of(caller).level();
        let refuse = |why: String| {
            self.fail(ServiceError::ResourceExhausted(format!(
                "at capacity: {why} (new sessions are admitted below {:.0} % of their \
                 deadline, core.admit_below); retry later",
                100.0 * limit
            )))
        };
        if level > limit {
            return refuse(format!(
                "this client's recent frames took {:.0} % of their deadline",
                100.0 * level
            ));
        }
        match expected_level(level, answered, unanswered) {
            None => refuse(format!(
                "{unanswered} of this client's sessions are open and none has been answered \
                 yet ({UNMEASURED_SESSIONS} may wait for their first answer)"
            )),
            Some(expected) if expected > limit => refuse(format!(
                "this client's recent frames took {:.0} % of their deadline over {answered} \
                 answered sessions; with {unanswered} unanswered and this one, {:.0} %",
                100.0 * level,
                100.0 * expected
            )),
            Some(_) => Ok(()),
        }
    }

    /// The load gauge of `caller`'s client.
    fn load_of(&self, caller: &Caller) -> Arc<LoadGauge> {
        self.client_load
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entry(caller.client.clone())
            .or_default()
            .clone()
    }

    /// Takes a token from the session's bucket and the client's.
    fn rate_limit(&self, session: &Session) -> Result<(), ServiceError> {
        let now = Instant::now();
        let config = &self.config;
        let own = session
            .rate
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take(now);
        if let Err(retry_after_s) = own {
            return self.fail(ServiceError::RateLimited {
                rate_hz: config.frame_rate_hz,
                burst: config.frame_burst,
                retry_after_s,
            });
        }
        let client = self
            .client_rates
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .entry(session.owner.client.clone())
            .or_insert_with(|| {
                FrameRateLimit::new(config.client_frame_rate_hz, config.client_frame_burst)
            })
            .take(now);
        if let Err(retry_after_s) = client {
            return self.fail(ServiceError::RateLimited {
                rate_hz: config.client_frame_rate_hz,
                burst: config.client_frame_burst,
                retry_after_s,
            });
        }
        Ok(())
    }

    async fn decide_now(
        &self,
        caller: &Caller,
        id: &str,
        frame: Frame,
        skipped: u64,
        span: &tracing::Span,
    ) -> Result<DecisionOut, ServiceError> {
        let start = Instant::now();
        if !self.is_accepting() {
            return self.fail(ServiceError::Unavailable);
        }
        let session = self.session(caller, id)?;
        // Waiting for the session's turn and for a planning thread counts against the
        // deadline: the driver waits for both.
        let due = start + session.deadline;
        let mut frame = frame;
        if let Some(map) = &session.map_frame {
            frame.into_junction_frame(map);
        }
        if let Err(e) = frame.validate(&self.config.frame_limits) {
            let e: ServiceError = e.into();
            session.note(refused(frame.timestamp_s, &e));
            return self.fail(e);
        }
        let validate_ms = ms(start.elapsed().as_secs_f64());
        if let Err(e) = self.rate_limit(&session) {
            session.note(refused(frame.timestamp_s, &e));
            return Err(e);
        }
        session.touch();
        let ticket = session.arrivals.fetch_add(1, Ordering::AcqRel) + 1;
        let turn = session.turn.clone().lock_owned().await;
        self.counted_skips(&session, skipped, ticket, frame.timestamp_s)?;
        let (index, fallback) = match session.admit(&frame) {
            Ok(Admission::New { index, fallback }) => (index, fallback),
            Ok(Admission::Retry(answer)) => {
                return self.retried(&session, *answer, frame.timestamp_s);
            }
            Err(e) => {
                session.note(refused(frame.timestamp_s, &e));
                return self.fail(e);
            }
        };
        // The frames skipped since the last decision are this one's to report (taken
        // under the turn, so no later frame's skip can land here).
        let frames_skipped = session.skipped.swap(0, Ordering::Relaxed);
        span.record("planner", session.planner.name());
        let (tx, mut rx) = oneshot::channel::<Result<JobOutcome, ServiceError>>();
        let timestamp = frame.timestamp_s;
        let interrupt = Interrupt::at(due);
        let job = FrameJob {
            frame,
            index,
            fallback,
            validate_ms,
            deadline: session.deadline,
            interrupt: interrupt.clone(),
            dropped_points: self.metrics.lidar_points_dropped.clone(),
            recording: session.recording.get().cloned(),
            live: session.live.clone(),
        };
        let (state, snapshot, job_span) = (
            session.state.clone(),
            session.snapshot.clone(),
            span.clone(),
        );
        self.pool.submit(&session.owner.client, move || {
            let _turn = turn;
            let _enter = job_span.enter();
            let mut state = state.lock().unwrap_or_else(|e| e.into_inner());
            job.run(&mut state, &snapshot, tx);
        });
        let outcome = match tokio::time::timeout_at(due.into(), &mut rx).await {
            Ok(Ok(r)) => r,
            Ok(Err(_)) => Err(ServiceError::Internal("the planning job was lost".into())),
            Err(_) => {
                // Stop the search now: its answer is no longer wanted.
                interrupt.raise();
                rx.close();
                rx.try_recv().unwrap_or(Ok(JobOutcome::Missed))
            }
        };
        session.touch();
        // The client's load: the share of the deadline the frame took, a miss counting
        // double (how late the search would have been is not known).
        let deadline_ms = ms(session.deadline.as_secs_f64()).max(1e-3);
        let share = match &outcome {
            Ok(JobOutcome::Missed) => f64::INFINITY,
            _ => ms(start.elapsed().as_secs_f64()) / deadline_ms,
        };
        session.load.record(share);
        let outcome = outcome.map(|o| match o {
            JobOutcome::Decided(d) => *d,
            JobOutcome::Missed => {
                // Readers count the frame as answered now; its belief follows when the
                // job is done.
                let mut shown = session.snapshot.lock().unwrap_or_else(|e| e.into_inner());
                shown.frames = shown.frames.max(index + 1);
                shown.last_timestamp = Some(timestamp);
                drop(shown);
                self.missed(&session, index, fallback, validate_ms)
            }
        });
        match outcome {
            Ok(mut d) => {
                d.frames_skipped = frames_skipped;
                let d = self.delivered(&session, d, start, span);
                if let Some(r) = session.recording.get() {
                    r.decision(&d);
                }
                Ok(d)
            }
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
        fallback_answer(index, fallback, session.deadline, validate_ms)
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
        let times = [
            t.validate_ms,
            t.perception_ms,
            t.belief_ms,
            t.plan_ms,
            t.total_ms,
        ];
        for (stage, v) in STAGES.into_iter().zip(times) {
            self.metrics.stage(stage, v / 1e3);
        }
        self.metrics
            .client_frames
            .get_or_create(&ClientLabels {
                client: session.owner.client.to_string(),
            })
            .inc();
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

/// Why a session asking to be recorded is refused on a server without a directory.
const RECORD_OFF: &str =
    "settings.record: this server records nothing (start it with --record-dir)";

/// The event that records a frame refused with `e`.
fn refused(timestamp_s: f64, e: &ServiceError) -> Event {
    Event::Refused {
        timestamp_s,
        code: e.code().to_string(),
        message: e.to_string(),
    }
}

/// The session's junction, validated against its context: the description itself, its
/// signs against the rule set, and the ego's arm and route on it. The error names the
/// field.
pub(crate) fn junction_of(c: &super::api::IntersectionContext) -> Result<Layout, String> {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_session_is_expected_to_add_its_share_of_the_answered_ones() {
        // Four answered sessions at 40 %: a fifth brings 50 %, four unanswered more 90 %.
        assert_eq!(expected_level(0.4, 4, 0), Some(0.5));
        assert!((expected_level(0.4, 4, 4).unwrap() - 0.9).abs() < 1e-12);
        // Nothing answered yet: the gauge's own level, up to the unanswered bound.
        assert_eq!(expected_level(0.0, 0, 0), Some(0.0));
        assert_eq!(expected_level(0.1, 0, UNMEASURED_SESSIONS - 1), Some(0.1));
        assert_eq!(expected_level(0.0, 0, UNMEASURED_SESSIONS), None);
    }
}
