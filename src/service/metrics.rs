//! The service's Prometheus metrics, one registry per service (no process globals, so
//! several servers can share a process, as the tests do).

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;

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
    /// Lidar points dropped as non-finite (NaN, ±∞) or out of range.
    pub lidar_points_dropped: Counter,
    /// Open connections, by transport.
    pub connections: Family<TransportLabels, Gauge>,
    /// Connections refused or closed at the connection limit, by transport.
    pub connections_refused: Family<TransportLabels, Counter>,
}

impl Default for ServiceMetrics {
    fn default() -> Self {
        let mut registry = Registry::with_prefix("rowguard");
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
        ServiceMetrics {
            registry,
            decisions,
            stage_seconds,
            sessions,
            sessions_created,
            sessions_expired,
            deadline_misses,
            errors,
            client_frames,
            frames_retried,
            lidar_points_dropped,
            connections,
            connections_refused,
        }
    }
}

impl ServiceMetrics {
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
