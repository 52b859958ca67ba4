//! Per-RPC and per-route request counters and latency histograms
//! (`rowguard_requests_total`, `rowguard_request_seconds`): one tower layer, put around
//! the whole gRPC server and the whole REST router, so no handler counts for itself.
//!
//! The method label is bounded: a gRPC path or a REST route the service does not serve is
//! `other`. A request is counted when its response body ends, with the time from its
//! arrival: for a `Drive` stream that is the stream's life (its frames are timed by
//! `rowguard_stage_seconds`). The gRPC outcome is the `grpc-status` of the trailers (a
//! stream's end, an OK unary answer) or of the headers (an error answered at once); a
//! response dropped before its end (the client went away) is `cancelled`.

use http_body::{Body, Frame, SizeHint};
use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};
use std::time::Instant;

use axum::extract::MatchedPath;
use axum::http::{Request, Response};

use super::core::DecisionService;

/// The gRPC methods the server serves, by path (without the leading `/`).
pub const GRPC_METHODS: [&str; 12] = [
    "rowguard.v1.DecisionService/CreateSession",
    "rowguard.v1.DecisionService/GetSession",
    "rowguard.v1.DecisionService/CloseSession",
    "rowguard.v1.DecisionService/ListSessions",
    "rowguard.v1.DecisionService/Drive",
    "rowguard.v1.DecisionService/Decide",
    "rowguard.v1.DecisionService/ListPlanners",
    "grpc.health.v1.Health/Check",
    "grpc.health.v1.Health/Watch",
    "grpc.health.v1.Health/List",
    "grpc.reflection.v1.ServerReflection/ServerReflectionInfo",
    "grpc.reflection.v1alpha.ServerReflection/ServerReflectionInfo",
];

/// The REST routes the server serves, as `METHOD /route`.
pub const REST_ROUTES: [&str; 10] = [
    "GET /v1/planners",
    "POST /v1/sessions",
    "GET /v1/sessions",
    "GET /v1/sessions/{session_id}",
    "DELETE /v1/sessions/{session_id}",
    "POST /v1/sessions/{session_id}/frames",
    "GET /metrics",
    "GET /openapi.json",
    "GET /healthz",
    "GET /readyz",
];

/// Which transport a [`RequestMetricsLayer`] counts, which says how its requests are
/// named and how their outcome is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Transport {
    /// gRPC: the method from the path, the outcome from `grpc-status`.
    Grpc,
    /// REST: the route axum matched, the outcome as the HTTP status class.
    Rest,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::Grpc => "grpc",
            Transport::Rest => "rest",
        }
    }

    fn known(self) -> &'static [&'static str] {
        match self {
            Transport::Grpc => &GRPC_METHODS,
            Transport::Rest => &REST_ROUTES,
        }
    }

    /// The request's method label: a known method or route, else `other` (found without
    /// allocating: this runs on every request).
    fn method<B>(self, req: &Request<B>) -> &'static str {
        let known = match self {
            Transport::Grpc => {
                let path = req.uri().path().trim_start_matches('/');
                self.known().iter().find(|m| **m == path)
            }
            Transport::Rest => {
                let Some(route) = req.extensions().get::<MatchedPath>() else {
                    return "other";
                };
                let wanted = (req.method().as_str(), route.as_str());
                self.known()
                    .iter()
                    .find(|m| m.split_once(' ') == Some(wanted))
            }
        };
        known.copied().unwrap_or("other")
    }

    /// The response's outcome label.
    fn outcome<B>(self, response: &Response<B>) -> &'static str {
        match self {
            Transport::Grpc => grpc_status(response.headers()).unwrap_or("ok"),
            Transport::Rest => match response.status().as_u16() {
                100..=199 => "1xx",
                200..=299 => "2xx",
                300..=399 => "3xx",
                400..=499 => "4xx",
                _ => "5xx",
            },
        }
    }
}

/// The `grpc-status` a header map carries, by name.
fn grpc_status(headers: &axum::http::HeaderMap) -> Option<&'static str> {
    let v = headers.get("grpc-status")?;
    Some(grpc_code_name(
        v.to_str().ok().and_then(|s| s.parse().ok()).unwrap_or(2),
    ))
}

/// The lower-case name of a gRPC status code, as the metrics carry it.
fn grpc_code_name(code: i32) -> &'static str {
    use tonic::Code;
    match Code::from_i32(code) {
        Code::Ok => "ok",
        Code::Cancelled => "cancelled",
        Code::Unknown => "unknown",
        Code::InvalidArgument => "invalid_argument",
        Code::DeadlineExceeded => "deadline_exceeded",
        Code::NotFound => "not_found",
        Code::AlreadyExists => "already_exists",
        Code::PermissionDenied => "permission_denied",
        Code::ResourceExhausted => "resource_exhausted",
        Code::FailedPrecondition => "failed_precondition",
        Code::Aborted => "aborted",
        Code::OutOfRange => "out_of_range",
        Code::Unimplemented => "unimplemented",
        Code::Internal => "internal",
        Code::Unavailable => "unavailable",
        Code::DataLoss => "data_loss",
        Code::Unauthenticated => "unauthenticated",
    }
}

/// A tower layer counting each request of one transport in the service's metrics.
#[derive(Clone)]
pub struct RequestMetricsLayer {
    core: Arc<DecisionService>,
    transport: Transport,
}

impl RequestMetricsLayer {
    /// Counts `transport`'s requests in `core`'s metrics; its known methods start at zero.
    pub fn new(core: Arc<DecisionService>, transport: Transport) -> Self {
        let ok = match transport {
            Transport::Grpc => "ok",
            Transport::Rest => "2xx",
        };
        core.metrics()
            .create_request_series(transport.name(), transport.known(), ok);
        RequestMetricsLayer { core, transport }
    }
}

impl<S> tower::Layer<S> for RequestMetricsLayer {
    type Service = RequestMetricsService<S>;

    fn layer(&self, inner: S) -> Self::Service {
        RequestMetricsService {
            inner,
            layer: self.clone(),
        }
    }
}

/// The service [`RequestMetricsLayer`] wraps around a transport.
#[derive(Clone)]
pub struct RequestMetricsService<S> {
    inner: S,
    layer: RequestMetricsLayer,
}

impl<S, B, RB> tower::Service<Request<B>> for RequestMetricsService<S>
where
    S: tower::Service<Request<B>, Response = Response<RB>>,
    S::Future: Send + 'static,
    RB: Body + Unpin,
{
    type Response = Response<CountedBody<RB>>;
    type Error = S::Error;
    type Future = Pin<Box<dyn Future<Output = Result<Self::Response, S::Error>> + Send>>;

    fn poll_ready(&mut self, cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        self.inner.poll_ready(cx)
    }

    fn call(&mut self, req: Request<B>) -> Self::Future {
        let transport = self.layer.transport;
        let method = transport.method(&req);
        let core = self.layer.core.clone();
        let start = Instant::now();
        let answer = self.inner.call(req);
        Box::pin(async move {
            let mut pending = Pending {
                core,
                transport,
                method,
                outcome: "error",
                start,
            };
            match answer.await {
                Ok(response) => {
                    pending.outcome = transport.outcome(&response);
                    Ok(response.map(|inner| CountedBody {
                        inner,
                        pending: Some(pending),
                    }))
                }
                Err(e) => {
                    pending.record("error");
                    Err(e)
                }
            }
        })
    }
}

/// A request not yet counted: counted once, when its response ends.
struct Pending {
    core: Arc<DecisionService>,
    transport: Transport,
    method: &'static str,
    /// The outcome so far (the headers'; the trailers' replace it).
    outcome: &'static str,
    start: Instant,
}

impl Pending {
    fn record(self, outcome: &'static str) {
        self.core.metrics().request(
            self.transport.name(),
            self.method,
            outcome,
            self.start.elapsed().as_secs_f64(),
        );
    }
}

/// A response body that counts its request when it ends.
pub struct CountedBody<B: Body> {
    inner: B,
    pending: Option<Pending>,
}

impl<B: Body + Unpin> Body for CountedBody<B> {
    type Data = B::Data;
    type Error = B::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Self::Data>, Self::Error>>> {
        let polled = Pin::new(&mut self.inner).poll_frame(cx);
        match &polled {
            Poll::Ready(Some(Ok(frame))) => {
                if let (Some(trailers), Some(p)) = (frame.trailers_ref(), self.pending.as_mut())
                    && p.transport == Transport::Grpc
                {
                    p.outcome = grpc_status(trailers).unwrap_or(p.outcome);
                }
            }
            Poll::Ready(Some(Err(_))) => {
                if let Some(p) = self.pending.take() {
                    p.record("error");
                }
            }
            Poll::Ready(None) => {
                if let Some(p) = self.pending.take() {
                    let outcome = p.outcome;
                    p.record(outcome);
                }
            }
            Poll::Pending => {}
        }
        polled
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

impl<B: Body> Drop for CountedBody<B> {
    fn drop(&mut self) {
        if let Some(p) = self.pending.take() {
            // A body the server need not poll (empty, or trailers only) ended with its
            // headers; any other was cut short by the client.
            let outcome = if self.inner.is_end_stream() {
                p.outcome
            } else {
                "cancelled"
            };
            p.record(outcome);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_paths_and_routes_are_other() {
        let grpc = Request::builder()
            .uri("/rowguard.v1.DecisionService/Decide")
            .body(())
            .unwrap();
        assert_eq!(
            Transport::Grpc.method(&grpc),
            "rowguard.v1.DecisionService/Decide"
        );
        let made_up = Request::builder()
            .uri("/rowguard.v1.DecisionService/Anything-an-attacker-likes")
            .body(())
            .unwrap();
        assert_eq!(Transport::Grpc.method(&made_up), "other");
        // No route matched (the fallback): other, whatever the path.
        let rest = Request::builder().uri("/v1/nowhere").body(()).unwrap();
        assert_eq!(Transport::Rest.method(&rest), "other");
    }

    #[test]
    fn grpc_outcomes_come_from_the_status_header() {
        let with = |status: Option<&str>| {
            let mut r = Response::builder();
            if let Some(s) = status {
                r = r.header("grpc-status", s);
            }
            Transport::Grpc.outcome(&r.body(()).unwrap())
        };
        assert_eq!(with(None), "ok");
        assert_eq!(with(Some("5")), "not_found");
        assert_eq!(with(Some("16")), "unauthenticated");
        assert_eq!(with(Some("garbage")), "unknown");
        let rest = Response::builder().status(429).body(()).unwrap();
        assert_eq!(Transport::Rest.outcome(&rest), "4xx");
    }
}
