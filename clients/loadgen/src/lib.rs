//! `rowguard-load`: replays a scenario suite as live sessions against a running rowguard
//! server, over gRPC streams or REST, and reports latency percentiles, decisions per
//! second, deadline misses, errors by code, and the same quality metrics table as
//! `rowguard suite`.
//!
//! Each (scenario, planner) pair is one session. The scenario is simulated here, in the
//! suite's closed loop ([`rowguard::eval::ClosedLoop`]): every decision
//! interval the world is rendered as an object-list frame, sent, and the simulated driver
//! acts on the decision that comes back. `concurrency` sessions run at once; `rate` caps
//! the frames sent per second over all of them.

use hdrhistogram::Histogram;
use indicatif::{ProgressBar, ProgressStyle};
use rowguard::eval::report::{self, SuiteReport};
use rowguard::eval::suite::{PerceptionPath, ScenarioRecord, SuiteConfig, SuiteRun, reference_run};
use rowguard::eval::{ClosedLoop, DecisionRecord};
use rowguard::intersection::Intent;
use rowguard::pipeline::PlannerKind;
use rowguard::service::DecisionOut;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::sim::SimConfig;
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, Scenario, SuiteSeed};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tonic::transport::Channel;

mod session;

pub use session::{
    Answer, CallError, Connection, DEFAULT_HISTORY, Resumes, ResumingSession, after_refusal,
    new_session_id,
};
use session::{BearerHeader, Transported};

/// How frames travel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    /// One gRPC `Drive` stream per session.
    Grpc,
    /// One REST `POST .../frames` per frame.
    Rest,
}

/// What to run.
#[derive(Clone, Debug)]
pub struct LoadConfig {
    /// The server: `http://HOST:PORT` (the gRPC or the REST address).
    pub target: String,
    /// gRPC or REST.
    pub transport: Transport,
    /// The suite's seed.
    pub seed: SuiteSeed,
    /// Scenarios in the suite.
    pub scenarios: usize,
    /// The planners; each scenario runs once under each.
    pub planners: Vec<PlannerKind>,
    /// Sessions at once.
    pub concurrency: usize,
    /// Most frames per second over all sessions (`None`: as fast as answers come).
    pub rate: Option<f64>,
    /// Passes over the suite.
    pub repeat: usize,
    /// Run for this long instead (passes repeat until it is up; a session in progress
    /// finishes).
    pub duration: Option<Duration>,
    /// Each session's deadline, milliseconds (`None`: the server's default).
    pub deadline_ms: Option<f64>,
    /// Show a progress bar.
    pub progress: bool,
    /// The bearer token to send with every call, if the server wants one.
    pub auth_token: Option<String>,
    /// A PEM file of the CA to trust for an `https://` target (TLS).
    pub tls_ca: Option<std::path::PathBuf>,
    /// Record a point of the timeline this often (latency, throughput, errors and, with
    /// `server_pid`, the server's resident memory).
    pub timeline: Option<Duration>,
    /// The server's process id, on this machine, to read its memory from `/proc`.
    pub server_pid: Option<u32>,
    /// Frames each session keeps to replay into its replacement when its replica is lost.
    pub history: usize,
    /// Ask the server to record every session (`settings.record`; the server needs
    /// `--record-dir`).
    pub record: bool,
    /// Frames per second of scenario time each session sends (1, 2, 5 or 10; the suite's
    /// `--frame-rate`): 10 gives a perception stack's pace and ten times the frames.
    pub frame_rate: u32,
}

/// What every session of a run asks for beyond its scenario's request.
#[derive(Clone, Copy, Debug)]
struct SessionOverrides {
    deadline_ms: Option<f64>,
    record: bool,
}

impl LoadConfig {
    /// One pass of paper60 with the FSM, one session at a time, unpaced, against `target`
    /// over `transport`, with the server's deadline and the default history.
    pub fn new(target: impl Into<String>, transport: Transport) -> Self {
        LoadConfig {
            target: target.into(),
            transport,
            seed: SuiteSeed::Paper60,
            scenarios: 60,
            planners: vec![PlannerKind::Fsm],
            concurrency: 1,
            rate: None,
            repeat: 1,
            duration: None,
            deadline_ms: None,
            record: false,
            frame_rate: 1,
            progress: false,
            auth_token: None,
            tls_ca: None,
            timeline: None,
            server_pid: None,
            history: DEFAULT_HISTORY,
        }
    }
}

/// One interval of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TimelinePoint {
    /// Seconds since the start, at the end of the interval.
    pub t_s: f64,
    /// Decisions in the interval.
    pub decisions: u64,
    /// Decisions per second in the interval.
    pub decisions_per_s: f64,
    /// Round-trip latency in the interval.
    pub latency_ms: Percentiles,
    /// Failed sessions so far.
    pub errors: u64,
    /// The server's resident memory (VmRSS), MiB, where its pid was given.
    pub server_rss_mib: Option<f64>,
}

/// The resident memory of process `pid`, MiB (Linux `/proc`).
pub fn resident_mib(pid: u32) -> Option<f64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Latency percentiles, milliseconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th.
    pub p90: f64,
    /// 99th.
    pub p99: f64,
    /// 99.9th.
    pub p999: f64,
    /// Largest.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

fn percentiles(h: &Histogram<u64>) -> Percentiles {
    let ms = |us: u64| us as f64 / 1e3;
    if h.is_empty() {
        return Percentiles::default();
    }
    Percentiles {
        p50: ms(h.value_at_quantile(0.5)),
        p90: ms(h.value_at_quantile(0.9)),
        p99: ms(h.value_at_quantile(0.99)),
        p999: ms(h.value_at_quantile(0.999)),
        max: ms(h.max()),
        mean: h.mean() / 1e3,
    }
}

/// The load figures of one planner.
#[derive(Clone, Debug, Serialize)]
pub struct PlannerLoad {
    /// Decisions received.
    pub decisions: u64,
    /// Decisions per second over the run's wall-clock time.
    pub decisions_per_s: f64,
    /// Round-trip latency of a frame.
    pub latency_ms: Percentiles,
    /// Decisions that were the deadline fallback.
    pub deadline_misses: u64,
    /// Decisions flagged degraded for any reason.
    pub degraded: u64,
    /// Answers whose round trip took longer than the session's deadline.
    pub late: u64,
    /// Frames the server skipped for a newer one (latest-frame-wins), summed over the
    /// decisions' `frames_skipped`.
    pub frames_skipped: u64,
}

/// Everything a run measured.
#[derive(Clone, Debug, Serialize)]
pub struct LoadReport {
    /// The transport.
    pub transport: Transport,
    /// The server.
    pub target: String,
    /// Sessions at once.
    pub concurrency: usize,
    /// The rate cap, if any.
    pub rate: Option<f64>,
    /// Sessions run to the end.
    pub sessions: u64,
    /// Wall-clock seconds.
    pub elapsed_s: f64,
    /// Decisions received.
    pub decisions: u64,
    /// Decisions per second.
    pub decisions_per_s: f64,
    /// Round-trip latency of a frame, all planners.
    pub latency_ms: Percentiles,
    /// Of each round trip, the time outside the server's core: the round trip less the
    /// core's own `timings.total_ms` (from the frame's arrival in the core, where its
    /// deadline starts, to its answer), so transport and waiting on either side.
    pub outside_core_ms: Percentiles,
    /// Per planner.
    pub planners: BTreeMap<String, PlannerLoad>,
    /// Deadline fallbacks.
    pub deadline_misses: u64,
    /// Answers whose round trip took longer than the session's deadline, all planners.
    pub late: u64,
    /// Creations the server refused at capacity (`RESOURCE_EXHAUSTED` / 429, "at
    /// capacity"): a new session's, which its worker tries again after the server's
    /// `Retry-After` (1 s, and up to half as long again), or a re-created one's, which the
    /// session tries again within its resume limit. Not counted in `errors`.
    pub refused: u64,
    /// Failed sessions by the status code of the call that failed them
    /// (`grpc:InvalidArgument`, `http:404`, `transport`), after any resume.
    pub errors: BTreeMap<String, u64>,
    /// Sessions re-created on another replica (with the same id) after theirs was lost.
    pub recreated: u64,
    /// Decisions of re-created sessions still holding replayed frames.
    pub resumed_decisions: u64,
    /// The suite's quality metrics, from the first run of every (scenario, planner).
    pub quality: SuiteReport,
    /// Latency, throughput and memory over time (with `timeline` set).
    pub timeline: Vec<TimelinePoint>,
}

/// Shared counters of a run.
struct Tally {
    latency: BTreeMap<PlannerKind, Mutex<Histogram<u64>>>,
    decisions: BTreeMap<PlannerKind, AtomicU64>,
    deadline_misses: BTreeMap<PlannerKind, AtomicU64>,
    degraded: BTreeMap<PlannerKind, AtomicU64>,
    late: BTreeMap<PlannerKind, AtomicU64>,
    frames_skipped: BTreeMap<PlannerKind, AtomicU64>,
    refused: AtomicU64,
    errors: Mutex<BTreeMap<String, u64>>,
    records: Mutex<BTreeMap<(usize, PlannerKind), ScenarioRecord>>,
    sessions: AtomicU64,
    sent: AtomicU64,
    /// Sessions re-created on another replica.
    recreated: AtomicU64,
    /// Decisions marked resumed.
    resumed_decisions: AtomicU64,
    /// Latency since the last timeline point.
    window: Mutex<Histogram<u64>>,
    /// Round trip less the core's total, every answer.
    outside_core: Mutex<Histogram<u64>>,
}

fn new_histogram() -> Histogram<u64> {
    // 1 µs to 60 s, 3 significant digits.
    Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid bounds")
}

fn predicted(d: &DecisionOut) -> impl Fn(rowguard::intersection::Approach) -> Option<Intent> + '_ {
    move |a| d.intents.iter().find(|i| i.approach == a)?.most_likely()
}

/// Paces frames to `rate` per second over all sessions.
struct Pacer {
    start: tokio::time::Instant,
    rate: Option<f64>,
}

impl Pacer {
    async fn wait(&self, n: u64) {
        if let Some(r) = self.rate.filter(|r| r.is_finite() && *r > 0.0) {
            let at = self.start + Duration::from_secs_f64(n as f64 / r);
            tokio::time::sleep_until(at).await;
        }
    }
}

#[allow(clippy::too_many_arguments)]
async fn run_session(
    client: &Connection,
    scenario: &Scenario,
    planner: PlannerKind,
    config: &SuiteConfig,
    reference: &[Option<f64>],
    overrides: SessionOverrides,
    history: usize,
    tally: &Tally,
    pacer: &Pacer,
) -> Result<(), CallError> {
    let mut request = ClosedLoop::session_request(scenario, planner);
    request.settings.deadline_ms = overrides.deadline_ms;
    request.settings.record = overrides.record;
    let mut session = ResumingSession::open(client, request, history).await?;
    let mut world = ClosedLoop::new(scenario, config);
    while world.next_decision() {
        let frame = world.frame();
        pacer.wait(tally.sent.fetch_add(1, Ordering::Relaxed)).await;
        let start = Instant::now();
        let answer = session.decide(&frame).await?;
        let latency = start.elapsed();
        if answer.resumed {
            tally.resumed_decisions.fetch_add(1, Ordering::Relaxed);
        }
        let d = answer.decision;
        let us = (latency.as_micros() as u64).clamp(1, 60_000_000);
        if let Some(h) = tally.latency.get(&planner) {
            let _ = h.lock().unwrap_or_else(|e| e.into_inner()).record(us);
        }
        let _ = tally
            .window
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .record(us);
        let count = |m: &BTreeMap<PlannerKind, AtomicU64>| {
            if let Some(c) = m.get(&planner) {
                c.fetch_add(1, Ordering::Relaxed);
            }
        };
        count(&tally.decisions);
        let outside_us = (latency.as_secs_f64() * 1e6 - d.timings.total_ms * 1e3).max(0.0);
        let _ = tally
            .outside_core
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .record((outside_us as u64).clamp(1, 60_000_000));
        if session.deadline_ms > 0.0 && latency.as_secs_f64() * 1e3 > session.deadline_ms {
            count(&tally.late);
        }
        if let Some(c) = tally.frames_skipped.get(&planner) {
            c.fetch_add(d.frames_skipped, Ordering::Relaxed);
        }
        if d.degraded {
            count(&tally.degraded);
            if d.reason.contains("deadline") {
                count(&tally.deadline_misses);
            }
        }
        let values = if d.action_values.is_empty() {
            vec![None; 3]
        } else {
            d.action_values.iter().map(|v| v.value).collect()
        };
        let record = DecisionRecord {
            action: d.action,
            confidence: d.confidence,
            action_values: values,
            latency_s: latency.as_secs_f64(),
            belief_update_s: d.timings.belief_ms / 1e3,
            simulations: d.simulations,
            belief_recovered: false,
            fallback: d.degraded.then(|| d.reason.clone()),
            safety_override: d.safety_override.then(|| d.reason.clone()),
            // The service reports the check's veto, not the gaps it accepted.
            safety_gap_s: None,
        };
        world.apply(record, &predicted(&d));
    }
    tally
        .recreated
        .fetch_add(session.resumes.recreated, Ordering::Relaxed);
    tally
        .refused
        .fetch_add(session.resumes.refused, Ordering::Relaxed);
    session.close().await?;
    tally.sessions.fetch_add(1, Ordering::Relaxed);
    tally
        .records
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .entry((scenario.index, planner))
        .or_insert_with(|| world.finish(planner.into(), reference));
    Ok(())
}

/// Errors that stop a run before it starts.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The settings make no run.
    #[error("{0}")]
    Config(String),
    /// The server could not be reached.
    #[error("connecting to {target}: {reason}")]
    Connect {
        /// The server.
        target: String,
        /// What went wrong.
        reason: String,
    },
}

/// A connection to `target` over `config`'s transport, with its token and CA.
pub async fn connect(config: &LoadConfig, target: &str) -> Result<Connection, LoadError> {
    let failed = |reason: String| LoadError::Connect {
        target: target.to_string(),
        reason,
    };
    let ca = match &config.tls_ca {
        Some(path) => Some(
            std::fs::read(path)
                .map_err(|e| LoadError::Config(format!("--tls-ca {}: {e}", path.display())))?,
        ),
        None => None,
    };
    let bearer = match &config.auth_token {
        Some(t) => Some(
            format!("Bearer {t}")
                .parse::<tonic::metadata::AsciiMetadataValue>()
                .map_err(|_| LoadError::Config("the token is not printable ASCII".into()))?,
        ),
        None => None,
    };
    match config.transport {
        Transport::Grpc => {
            let mut endpoint =
                Channel::from_shared(target.to_string()).map_err(|e| failed(e.to_string()))?;
            if let Some(pem) = &ca {
                endpoint = endpoint
                    .tls_config(
                        tonic::transport::ClientTlsConfig::new()
                            .ca_certificate(tonic::transport::Certificate::from_pem(pem)),
                    )
                    .map_err(|e| failed(e.to_string()))?;
            }
            let channel = endpoint
                .connect()
                .await
                .map_err(|e| failed(format!("{e:?}")))?;
            Ok(Connection(Transported::Grpc(
                DecisionServiceClient::with_interceptor(channel, BearerHeader(bearer)),
            )))
        }
        Transport::Rest => {
            // reqwest is built without a crypto provider of its own.
            rowguard::service::install_crypto_provider();
            let mut builder = reqwest::Client::builder();
            if let Some(pem) = &ca {
                let cert = reqwest::Certificate::from_pem(pem)
                    .map_err(|e| LoadError::Config(format!("--tls-ca: {e}")))?;
                builder = builder.tls_certs_only([cert]);
            }
            if let Some(token) = &config.auth_token {
                let mut headers = reqwest::header::HeaderMap::new();
                let value = reqwest::header::HeaderValue::from_str(&format!("Bearer {token}"))
                    .map_err(|_| LoadError::Config("the token is not printable ASCII".into()))?;
                headers.insert(reqwest::header::AUTHORIZATION, value);
                builder = builder.default_headers(headers);
            }
            let http = builder.build().map_err(|e| failed(e.to_string()))?;
            Ok(Connection(Transported::Rest(http, target.to_string())))
        }
    }
}

/// Everything the workers of one run share.
struct Run {
    client: Connection,
    scenarios: Vec<Scenario>,
    references: Vec<Vec<Option<f64>>>,
    /// Every (scenario, planner) pair of one pass over the suite.
    per_pass: Vec<(usize, PlannerKind)>,
    suite_config: SuiteConfig,
    tally: Tally,
    pacer: Pacer,
    next: AtomicUsize,
    bar: ProgressBar,
    start: Instant,
    /// Sessions to run; `None` with a duration.
    total_items: Option<usize>,
    duration: Option<Duration>,
    overrides: SessionOverrides,
    history: usize,
}

impl Tally {
    fn new(planners: &[PlannerKind]) -> Self {
        let counters = || planners.iter().map(|p| (*p, AtomicU64::new(0))).collect();
        Tally {
            latency: planners
                .iter()
                .map(|p| (*p, Mutex::new(new_histogram())))
                .collect(),
            decisions: counters(),
            deadline_misses: counters(),
            degraded: counters(),
            late: counters(),
            frames_skipped: counters(),
            refused: AtomicU64::new(0),
            errors: Mutex::new(BTreeMap::new()),
            records: Mutex::new(BTreeMap::new()),
            sessions: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            recreated: AtomicU64::new(0),
            resumed_decisions: AtomicU64::new(0),
            window: Mutex::new(new_histogram()),
            outside_core: Mutex::new(new_histogram()),
        }
    }

    fn errors(&self) -> std::sync::MutexGuard<'_, BTreeMap<String, u64>> {
        self.errors.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// The progress bar of a run: sessions done, or seconds of a timed run.
fn progress_bar(config: &LoadConfig, total_items: usize) -> ProgressBar {
    if !config.progress {
        return ProgressBar::hidden();
    }
    let bar = match config.duration {
        Some(d) => ProgressBar::new(d.as_secs().max(1)),
        None => ProgressBar::new(total_items as u64),
    };
    bar.set_style(
        ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// One worker: takes the next (scenario, planner) pair and runs its session, until the
/// suite's passes are done or the duration is up.
async fn worker(run: Arc<Run>) {
    loop {
        let i = run.next.fetch_add(1, Ordering::Relaxed);
        match (run.duration, run.total_items) {
            (Some(d), _) if run.start.elapsed() >= d => break,
            (None, Some(total)) if i >= total => break,
            _ => {}
        }
        let (s, planner) = run.per_pass[i % run.per_pass.len()];
        loop {
            let outcome = run_session(
                &run.client,
                &run.scenarios[s],
                planner,
                &run.suite_config,
                &run.references[s],
                run.overrides,
                run.history,
                &run.tally,
                &run.pacer,
            )
            .await;
            match outcome {
                Err(e) if e.at_capacity() => {
                    run.tally.refused.fetch_add(1, Ordering::Relaxed);
                    // Again after the server's `Retry-After` and up to half as long again
                    // (workers refused together do not all come back together), unless
                    // the run ends first (the outer loop then stops).
                    let wait = after_refusal();
                    let left = run.duration.map(|d| d.saturating_sub(run.start.elapsed()));
                    tokio::time::sleep(left.map_or(wait, |l| l.min(wait))).await;
                    if left.is_some_and(|left| left <= wait) {
                        break;
                    }
                    continue;
                }
                Err(e) => *run.tally.errors().entry(e.code).or_insert(0) += 1,
                Ok(()) => {}
            }
            break;
        }
        match run.duration {
            Some(_) => run.bar.set_position(run.start.elapsed().as_secs()),
            None => run.bar.inc(1),
        }
    }
}

/// Samples the run's latency window every `every`, and once more when `finished` says the
/// workers are done, with the server's resident memory when `pid` is given.
fn sample_timeline(
    run: Arc<Run>,
    every: Duration,
    pid: Option<u32>,
    mut finished: tokio::sync::watch::Receiver<bool>,
) -> tokio::task::JoinHandle<Vec<TimelinePoint>> {
    tokio::spawn(async move {
        let mut points = Vec::new();
        let mut tick = tokio::time::interval(every);
        tick.tick().await;
        let mut since = Instant::now();
        loop {
            // A point every interval, and a last, shorter one when the workers finish.
            let last = tokio::select! {
                _ = tick.tick() => false,
                _ = finished.wait_for(|d| *d) => true,
            };
            let seconds = since.elapsed().as_secs_f64().max(1e-9);
            since = Instant::now();
            let window = std::mem::replace(
                &mut *run.tally.window.lock().unwrap_or_else(|e| e.into_inner()),
                new_histogram(),
            );
            points.push(TimelinePoint {
                t_s: run.start.elapsed().as_secs_f64(),
                decisions: window.len(),
                decisions_per_s: window.len() as f64 / seconds,
                latency_ms: percentiles(&window),
                errors: run.tally.errors().values().sum(),
                server_rss_mib: pid.and_then(resident_mib),
            });
            if last {
                return points;
            }
        }
    })
}

/// Runs the load and returns its report.
pub async fn run(config: LoadConfig) -> Result<LoadReport, LoadError> {
    if config.planners.is_empty() || config.scenarios == 0 || config.concurrency == 0 {
        return Err(LoadError::Config(
            "need at least one planner, one scenario and a concurrency of 1".into(),
        ));
    }
    let sim = SimConfig::default()
        .at_frame_rate(u64::from(config.frame_rate))
        .map_err(|e| LoadError::Config(e.to_string()))?;
    let target = config.target.trim_end_matches('/').to_string();
    let client = connect(&config, &target).await?;
    let suite_config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        sim,
        ..SuiteConfig::default()
    };
    let list = scenarios::suite(&GeneratorConfig::default(), config.seed, config.scenarios);
    let references = list
        .iter()
        .map(|s| reference_run(s, &suite_config.sim))
        .collect();
    let mut planners = config.planners.clone();
    planners.sort();
    planners.dedup();
    let per_pass: Vec<(usize, PlannerKind)> = (0..list.len())
        .flat_map(|i| planners.iter().map(move |p| (i, *p)))
        .collect();
    let total_items = per_pass.len() * config.repeat.max(1);
    let run = Arc::new(Run {
        client,
        scenarios: list,
        references,
        per_pass,
        suite_config,
        tally: Tally::new(&planners),
        pacer: Pacer {
            start: tokio::time::Instant::now(),
            rate: config.rate,
        },
        next: AtomicUsize::new(0),
        bar: progress_bar(&config, total_items),
        start: Instant::now(),
        total_items: config.duration.is_none().then_some(total_items),
        duration: config.duration,
        overrides: SessionOverrides {
            deadline_ms: config.deadline_ms,
            record: config.record,
        },
        history: config.history,
    });
    let workers: Vec<_> = (0..config.concurrency)
        .map(|_| tokio::spawn(worker(run.clone())))
        .collect();
    let (done, finished) = tokio::sync::watch::channel(false);
    let sampler = config
        .timeline
        .map(|every| sample_timeline(run.clone(), every, config.server_pid, finished));
    for w in workers {
        let _ = w.await;
    }
    let elapsed = run.start.elapsed().as_secs_f64().max(1e-9);
    let _ = done.send(true);
    let timeline = match sampler {
        Some(s) => s.await.unwrap_or_default(),
        None => Vec::new(),
    };
    run.bar.finish_and_clear();
    Ok(load_report(
        &config, target, &run, &planners, elapsed, timeline,
    ))
}

/// The report of a finished run.
fn load_report(
    config: &LoadConfig,
    target: String,
    run: &Run,
    planners: &[PlannerKind],
    elapsed: f64,
    timeline: Vec<TimelinePoint>,
) -> LoadReport {
    let tally = &run.tally;
    let mut all = new_histogram();
    let mut per_planner = BTreeMap::new();
    let (mut decisions, mut misses, mut late) = (0, 0, 0);
    for p in planners {
        let h = tally.latency[p].lock().unwrap_or_else(|e| e.into_inner());
        let _ = all.add(&*h);
        let n = tally.decisions[p].load(Ordering::Relaxed);
        let m = tally.deadline_misses[p].load(Ordering::Relaxed);
        let l = tally.late[p].load(Ordering::Relaxed);
        decisions += n;
        misses += m;
        late += l;
        per_planner.insert(
            p.name().to_string(),
            PlannerLoad {
                decisions: n,
                decisions_per_s: n as f64 / elapsed,
                latency_ms: percentiles(&h),
                deadline_misses: m,
                degraded: tally.degraded[p].load(Ordering::Relaxed),
                late: l,
                frames_skipped: tally.frames_skipped[p].load(Ordering::Relaxed),
            },
        );
    }
    let records: Vec<ScenarioRecord> = tally
        .records
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .values()
        .cloned()
        .collect();
    let suite = SuiteRun {
        seed: config.seed.to_string(),
        scenarios: run.scenarios.clone(),
        config: run.suite_config.clone(),
        records,
    };
    LoadReport {
        transport: config.transport,
        target,
        concurrency: config.concurrency,
        rate: config.rate,
        sessions: tally.sessions.load(Ordering::Relaxed),
        elapsed_s: elapsed,
        decisions,
        decisions_per_s: decisions as f64 / elapsed,
        latency_ms: percentiles(&all),
        outside_core_ms: percentiles(&tally.outside_core.lock().unwrap_or_else(|e| e.into_inner())),
        planners: per_planner,
        deadline_misses: misses,
        late,
        refused: tally.refused.load(Ordering::Relaxed),
        errors: tally.errors().clone(),
        recreated: tally.recreated.load(Ordering::Relaxed),
        resumed_decisions: tally.resumed_decisions.load(Ordering::Relaxed),
        quality: report::summarise(&suite),
        timeline,
    }
}

/// The load table: one row per planner.
pub fn load_table(report: &LoadReport) -> String {
    let mut out = String::from(
        "| Planner | Concurrency | Decisions | Decisions/s | p50 (ms) | p90 (ms) | p99 (ms) | p99.9 (ms) | max (ms) | Deadline misses | Late | Frames skipped |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (name, p) in &report.planners {
        let l = &p.latency_ms;
        out.push_str(&format!(
            "| {name} | {} | {} | {:.0} | {:.2} | {:.2} | {:.2} | {:.2} | {:.2} | {} | {} | {} |\n",
            report.concurrency,
            p.decisions,
            p.decisions_per_s,
            l.p50,
            l.p90,
            l.p99,
            l.p999,
            l.max,
            p.deadline_misses,
            p.late,
            p.frames_skipped
        ));
    }
    out
}
