//! The service's Prometheus metrics, one registry per service (no process globals, so
//! several servers can share a process, as the tests do). Every documented family is
//! present from the start: its label sets that can be known in advance are created at
//! zero, so a dashboard or an alert sees `0`, never "no data".

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::metrics::info::Info;
use prometheus_client::registry::Registry;

use super::error::ServiceError;
use super::recording::RecorderMetrics;
use crate::pipeline::PlannerKind;
use crate::pomdp::right_of_way::RowAction;

/// The pipeline stages timed per frame (`rowguard_stage_seconds{stage}`).
pub const STAGES: [&str; 5] = ["validate", "perception", "belief", "plan", "total"];

/// The transports, as the connection and request metrics label them.
pub const TRANSPORTS: [&str; 2] = ["grpc", "rest"];

/// Labels of the decision counter.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct DecisionLabels {
    /// fsm, qmdp, pomcp or despot.
    pub planner: String,
    /// STOP, YIELD or GO.
    pub action: String,
    /// Whether it was a fallback.
    pub degraded: String,
}

/// Labels of the stage histograms.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct StageLabels {
    /// validate, perception, belief, plan or total.
    pub stage: String,
}

/// Labels of the error counter.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ErrorLabels {
    /// The stable error code (`invalid_argument`, `not_found`, ...).
    pub code: String,
}

/// Labels of the per-client counters: the client's configured name (a bounded set).
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ClientLabels {
    /// The client.
    pub client: String,
}

/// Labels of the connection counters.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct TransportLabels {
    /// grpc or rest.
    pub transport: String,
}

/// Labels of the deadline-miss counter.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct PlannerLabels {
    /// The planner.
    pub planner: String,
}

/// Labels of the per-RPC and per-route request metrics.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RequestLabels {
    /// grpc or rest.
    pub transport: &'static str,
    /// The gRPC method (`DecisionService/Decide`) or the REST route (`POST /v1/sessions`);
    /// anything else is `other`, so that a caller cannot grow the label set.
    pub method: &'static str,
    /// The outcome: the gRPC status (`ok`, `not_found`, ...) or the HTTP status class
    /// (`2xx`, `4xx`, `5xx`).
    pub code: &'static str,
}

/// Labels of the request latency histogram.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct MethodLabels {
    /// grpc or rest.
    pub transport: &'static str,
    /// As in [`RequestLabels::method`].
    pub method: &'static str,
}

fn stage_histogram() -> Histogram {
    // 10 µs to about 5 s.
    Histogram::new(exponential_buckets(1e-5, 2.0, 20))
}

/// The metrics of one service.
pub struct ServiceMetrics {
    registry: Registry,
    /// Decisions by planner, action and degradation.
    pub decisions: Family<DecisionLabels, Counter>,
    /// Seconds per stage.
    pub stage_seconds: Family<StageLabels, Histogram, fn() -> Histogram>,
    /// Open sessions.
    pub sessions: Gauge,
    /// Sessions created since start.
    pub sessions_created: Counter,
    /// Sessions expired for idleness.
    pub sessions_expired: Counter,
    /// Frames whose planner missed the deadline.
    pub deadline_misses: Family<PlannerLabels, Counter>,
    /// Requests rejected, by code.
    pub errors: Family<ErrorLabels, Counter>,
    /// Frames answered, by client.
    pub client_frames: Family<ClientLabels, Counter>,
    /// Retries of a session's last frame, answered as it was.
    pub frames_retried: Counter,
    /// Frames skipped because a newer frame of the same session won (backlog `latest`).
    pub frames_skipped: Counter,
    /// Lidar points dropped as non-finite (NaN, ±∞) or out of range.
    pub lidar_points_dropped: Counter,
    /// Open connections, by transport.
    pub connections: Family<TransportLabels, Gauge>,
    /// Connections refused or closed at the connection limit, by transport.
    pub connections_refused: Family<TransportLabels, Counter>,
    /// Requests answered, by transport, method or route, and outcome.
    pub requests: Family<RequestLabels, Counter>,
    /// Seconds from a request's arrival to the end of its response, by method or route.
    pub request_seconds: Family<MethodLabels, Histogram, fn() -> Histogram>,
    /// The recorder's counters.
    pub recorder: RecorderMetrics,
}

/// The standard `process_*` metrics (CPU seconds, memory, file descriptors, threads,
/// start time), read at each scrape by `metrics-process`.
#[derive(Debug)]
struct ProcessMetrics;

impl prometheus_client::collector::Collector for ProcessMetrics {
    fn encode(
        &self,
        mut encoder: prometheus_client::encoding::DescriptorEncoder,
    ) -> Result<(), std::fmt::Error> {
        use prometheus_client::encoding::EncodeMetric;
        use prometheus_client::metrics::counter::ConstCounter;
        use prometheus_client::metrics::gauge::ConstGauge;
        let m = metrics_process::collector::collect();
        if let Some(v) = m.cpu_seconds_total {
            let c = ConstCounter::new(v);
            c.encode(encoder.encode_descriptor(
                "process_cpu_seconds",
                "Total user and system CPU time spent in seconds",
                None,
                c.metric_type(),
            )?)?;
        }
        let gauges = [
            (
                "process_open_fds",
                "Number of open file descriptors",
                m.open_fds,
            ),
            (
                "process_max_fds",
                "Maximum number of open file descriptors",
                m.max_fds,
            ),
            (
                "process_virtual_memory_bytes",
                "Virtual memory size in bytes",
                m.virtual_memory_bytes,
            ),
            (
                "process_resident_memory_bytes",
                "Resident memory size in bytes",
                m.resident_memory_bytes,
            ),
            (
                "process_start_time_seconds",
                "Start time of the process since the Unix epoch in seconds",
                m.start_time_seconds,
            ),
            (
                "process_threads",
                "Number of OS threads in the process",
                m.threads,
            ),
        ];
        for (name, help, value) in gauges {
            if let Some(v) = value {
                let g = ConstGauge::new(v as f64);
                g.encode(encoder.encode_descriptor(name, help, None, g.metric_type())?)?;
            }
        }
        Ok(())
    }
}

/// The recorder's counters, registered in `registry`.
fn recorder_metrics(registry: &mut Registry) -> RecorderMetrics {
    let recorder = RecorderMetrics::default();
    registry.register(
        "recording_dropped",
        "Records of recorded sessions dropped because the recorder's queue was full",
        recorder.dropped.clone(),
    );
    registry.register(
        "recording_errors",
        "Recording files that could not be created, written or removed",
        recorder.errors.clone(),
    );
    registry.register(
        "recording_files_removed",
        "Finished recordings removed because the directory was over its cap",
        recorder.removed.clone(),
    );
    recorder
}

impl Default for ServiceMetrics {
    fn default() -> Self {
        let mut root = Registry::default();
        root.register_collector(Box::new(ProcessMetrics));
        let registry = root.sub_registry_with_prefix("rowguard");
        registry.register(
            "build",
            "The running build: its version, one series at 1",
            Info::new(vec![("version", env!("CARGO_PKG_VERSION"))]),
        );
        let requests = Family::<RequestLabels, Counter>::default();
        let request_seconds =
            Family::<MethodLabels, Histogram, fn() -> Histogram>::new_with_constructor(
                stage_histogram,
            );
        registry.register(
            "requests",
            "Requests, counted when their response ends, by transport, gRPC method or REST route, and outcome",
            requests.clone(),
        );
        registry.register(
            "request_seconds",
            "Seconds from a request's arrival to the end of its response, by method or route",
            request_seconds.clone(),
        );
        let decisions = Family::<DecisionLabels, Counter>::default();
        let stage_seconds =
            Family::<StageLabels, Histogram, fn() -> Histogram>::new_with_constructor(
                stage_histogram,
            );
        let sessions = Gauge::default();
        let sessions_created = Counter::default();
        let sessions_expired = Counter::default();
        let deadline_misses = Family::<PlannerLabels, Counter>::default();
        let errors = Family::<ErrorLabels, Counter>::default();
        let client_frames = Family::<ClientLabels, Counter>::default();
        let frames_retried = Counter::default();
        let frames_skipped = Counter::default();
        let lidar_points_dropped = Counter::default();
        registry.register(
            "lidar_points_dropped",
            "Lidar points dropped as non-finite (NaN, infinite) or out of range",
            lidar_points_dropped.clone(),
        );
        let connections = Family::<TransportLabels, Gauge>::default();
        let connections_refused = Family::<TransportLabels, Counter>::default();
        registry.register(
            "client_frames",
            "Frames answered, by client",
            client_frames.clone(),
        );
        registry.register(
            "frames_retried",
            "Retries of a session's last frame, answered as it was",
            frames_retried.clone(),
        );
        registry.register(
            "frames_skipped",
            "Frames skipped because a newer frame of the same session won (backlog latest)",
            frames_skipped.clone(),
        );
        registry.register(
            "connections",
            "Open connections, by transport",
            connections.clone(),
        );
        registry.register(
            "connections_refused",
            "Connections refused, or closed unused, at the connection limit",
            connections_refused.clone(),
        );
        registry.register(
            "decisions",
            "Decisions by planner, action and whether they were a fallback",
            decisions.clone(),
        );
        registry.register(
            "stage_seconds",
            "Wall-clock seconds per pipeline stage of a frame",
            stage_seconds.clone(),
        );
        registry.register("sessions", "Open sessions", sessions.clone());
        registry.register(
            "sessions_created",
            "Sessions created since start",
            sessions_created.clone(),
        );
        registry.register(
            "sessions_expired",
            "Sessions closed for idleness",
            sessions_expired.clone(),
        );
        registry.register(
            "deadline_misses",
            "Frames whose planner missed the deadline (answered with the fallback)",
            deadline_misses.clone(),
        );
        registry.register("errors", "Requests rejected, by code", errors.clone());
        let recorder = recorder_metrics(registry);
        let metrics = ServiceMetrics {
            recorder,
            registry: root,
            decisions,
            stage_seconds,
            sessions,
            sessions_created,
            sessions_expired,
            deadline_misses,
            errors,
            client_frames,
            frames_retried,
            frames_skipped,
            lidar_points_dropped,
            connections,
            connections_refused,
            requests,
            request_seconds,
        };
        metrics.create_known_series();
        metrics
    }
}

impl ServiceMetrics {
    /// Creates at zero every series whose labels are known before the first event.
    fn create_known_series(&self) {
        for planner in PlannerKind::ALL.map(PlannerKind::name) {
            for action in RowAction::ALL.map(RowAction::label) {
                for degraded in ["false", "true"] {
                    let _ = self.decisions.get_or_create(&DecisionLabels {
                        planner: planner.into(),
                        action: action.into(),
                        degraded: degraded.into(),
                    });
                }
            }
            let _ = self.deadline_misses.get_or_create(&PlannerLabels {
                planner: planner.into(),
            });
        }
        for stage in STAGES {
            let _ = self.stage_seconds.get_or_create(&StageLabels {
                stage: stage.into(),
            });
        }
        // A refused bearer token is counted by rowguard_requests_total instead.
        for code in ServiceError::CODES {
            let _ = self
                .errors
                .get_or_create(&ErrorLabels { code: code.into() });
        }
        for transport in TRANSPORTS {
            let labels = TransportLabels {
                transport: transport.into(),
            };
            let _ = self.connections.get_or_create(&labels);
            let _ = self.connections_refused.get_or_create(&labels);
        }
    }

    /// Creates at zero the frame counter of each configured client.
    pub fn create_client_series<'a>(&self, clients: impl IntoIterator<Item = &'a str>) {
        for client in clients {
            let _ = self.client_frames.get_or_create(&ClientLabels {
                client: client.into(),
            });
        }
    }

    /// Creates at zero the request series of each method or route a transport serves,
    /// with the outcome `ok_code` (`ok` for gRPC, `2xx` for REST).
    pub fn create_request_series(
        &self,
        transport: &'static str,
        methods: &[&'static str],
        ok_code: &'static str,
    ) {
        for &method in methods {
            let _ = self
                .request_seconds
                .get_or_create(&MethodLabels { transport, method });
            let _ = self.requests.get_or_create(&RequestLabels {
                transport,
                method,
                code: ok_code,
            });
        }
    }

    /// Counts one request and its latency (labels of the bounded sets only: no
    /// allocation per request).
    pub fn request(
        &self,
        transport: &'static str,
        method: &'static str,
        code: &'static str,
        seconds: f64,
    ) {
        self.requests
            .get_or_create(&RequestLabels {
                transport,
                method,
                code,
            })
            .inc();
        self.request_seconds
            .get_or_create(&MethodLabels { transport, method })
            .observe(seconds);
    }

    /// Records `seconds` for `stage`.
    pub fn stage(&self, stage: &str, seconds: f64) {
        self.stage_seconds
            .get_or_create(&StageLabels {
                stage: stage.to_string(),
            })
            .observe(seconds);
    }

    /// Counts a rejected request.
    pub fn error(&self, code: &str) {
        self.errors
            .get_or_create(&ErrorLabels {
                code: code.to_string(),
            })
            .inc();
    }

    /// The Prometheus text exposition.
    pub fn render(&self) -> String {
        let mut out = String::new();
        // Writing to a String cannot fail.
        let _ = prometheus_client::encoding::text::encode(&mut out, &self.registry);
        out
    }
}
