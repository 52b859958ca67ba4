//! The REST facade (axum) over the same core: JSON in and out, errors as JSON bodies with a
//! stable code, the OpenAPI document generated from the types, health and metrics.

use super::api::{
    ActionValueOut, BeliefSummary, ClosedSession, CreateSession, DecisionOut, IntersectionContext,
    PlannerInfo, RoadUserIntent, SessionInfo, SessionSettings, StageTimings,
};
use super::auth::{BearerAuth, require_bearer};
use super::clients::Caller;
use super::core::DecisionService;
use super::error::ServiceError;
use super::request_metrics::{RequestMetricsLayer, Transport};
use super::routing::{self, SESSION_HEADER};
use crate::pipeline::{DecisionRule, Explanation};
use crate::sensors::Frame;
use axum::extract::rejection::JsonRejection;
use axum::extract::{DefaultBodyLimit, Extension, Path, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use utoipa::{OpenApi, ToSchema};

/// The body of every error response.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ErrorBody {
    /// The error.
    pub error: ErrorDetail,
}

/// What went wrong.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ErrorDetail {
    /// A stable code: `invalid_argument`, `not_found`, `resource_exhausted`,
    /// `deadline_exceeded`, `unauthenticated`, `unavailable` or `internal`.
    pub code: String,
    /// A message that names the field or the limit.
    pub message: String,
}

/// An error as the REST layer answers it.
pub struct RestError {
    status: StatusCode,
    code: &'static str,
    message: String,
    /// Whole seconds a client should wait (the `Retry-After` header of a 429).
    retry_after_s: Option<u64>,
}

impl From<ServiceError> for RestError {
    fn from(e: ServiceError) -> Self {
        let status = match e {
            ServiceError::InvalidArgument(_) => StatusCode::BAD_REQUEST,
            ServiceError::NotFound(_) => StatusCode::NOT_FOUND,
            ServiceError::AlreadyExists(_) | ServiceError::Superseded(_) => StatusCode::CONFLICT,
            ServiceError::ResourceExhausted(_) | ServiceError::RateLimited { .. } => {
                StatusCode::TOO_MANY_REQUESTS
            }
            ServiceError::TooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            ServiceError::Timeout(_) => StatusCode::GATEWAY_TIMEOUT,
            ServiceError::Unavailable => StatusCode::SERVICE_UNAVAILABLE,
            ServiceError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        };
        // Every 429 says when to try again: the rate limit knows; a session limit frees
        // as sessions close or expire, so a second.
        let retry_after_s = match e {
            ServiceError::RateLimited { retry_after_s, .. } => {
                Some(retry_after_s.ceil().clamp(1.0, 3600.0) as u64)
            }
            ServiceError::ResourceExhausted(_) => Some(1),
            _ => None,
        };
        RestError {
            status,
            code: e.code(),
            message: e.to_string(),
            retry_after_s,
        }
    }
}

impl IntoResponse for RestError {
    fn into_response(self) -> Response {
        let body = ErrorBody {
            error: ErrorDetail {
                code: self.code.to_string(),
                message: self.message,
            },
        };
        let mut response = (self.status, Json(body)).into_response();
        if let Some(s) = self.retry_after_s {
            response
                .headers_mut()
                .insert(header::RETRY_AFTER, header::HeaderValue::from(s));
        }
        response
    }
}

struct Rejected<'a>(&'a DecisionService, JsonRejection);

impl From<Rejected<'_>> for RestError {
    fn from(Rejected(core, r): Rejected<'_>) -> Self {
        let status = r.status();
        let code = if status == StatusCode::PAYLOAD_TOO_LARGE {
            "resource_exhausted"
        } else {
            "invalid_argument"
        };
        core.metrics().error(code);
        tracing::debug!(code, error = %r.body_text(), "request refused");
        RestError {
            status: if status == StatusCode::PAYLOAD_TOO_LARGE {
                status
            } else {
                StatusCode::BAD_REQUEST
            },
            code,
            message: r.body_text(),
            retry_after_s: None,
        }
    }
}

type Core = State<Arc<DecisionService>>;

/// The routing key of a request's headers ([`SESSION_HEADER`]), checked against the
/// session the request names elsewhere where `named` (field, id) gives it; a refusal is
/// counted as the core counts its own.
fn routed<'h>(
    core: &DecisionService,
    headers: &'h HeaderMap,
    named: Option<(&str, &str)>,
) -> Result<Option<&'h str>, RestError> {
    let values = headers.get_all(SESSION_HEADER);
    Ok(routing::checked(values.iter().map(|v| v.as_bytes()), named)
        .inspect_err(|e| core.metrics().error(e.code()))?)
}

/// The path's session id, as [`routed`] names it.
fn path(id: &str) -> Option<(&'static str, &str)> {
    Some(("the path's session id", id))
}

/// Lists the planners with their defaults.
#[utoipa::path(get, path = "/v1/planners", responses((status = 200, body = Vec<PlannerInfo>)))]
async fn list_planners(State(core): Core) -> Json<Vec<PlannerInfo>> {
    Json(core.planners())
}

/// Opens a session.
#[utoipa::path(post, path = "/v1/sessions", request_body = CreateSession, params(("x-rowguard-session" = Option<String>, Header, description = "the id the caller chooses for the new session (or session_id in the body), for a proxy to route by")), responses(
    (status = 201, body = SessionInfo),
    (status = 400, body = ErrorBody),
    (status = 409, body = ErrorBody, description = "a session with the chosen id is open"),
    (status = 429, body = ErrorBody, description = "session limit reached")))]
async fn create_session(
    State(core): Core,
    Extension(caller): Extension<Caller>,
    headers: HeaderMap,
    body: Result<Json<CreateSession>, JsonRejection>,
) -> Result<(StatusCode, Json<SessionInfo>), RestError> {
    let Json(mut request) = body.map_err(|r| Rejected(&core, r))?;
    let chosen = routing::body_id(request.session_id.as_deref());
    let key = routed(&core, &headers, chosen.map(|id| ("session_id", id)))?;
    request.session_id = routing::chosen_id(key, chosen);
    Ok((
        StatusCode::CREATED,
        Json(core.create_session(&caller, request).await?),
    ))
}

/// Lists the open sessions.
#[utoipa::path(get, path = "/v1/sessions", responses((status = 200, body = Vec<SessionInfo>)))]
async fn list_sessions(
    State(core): Core,
    Extension(caller): Extension<Caller>,
) -> Json<Vec<SessionInfo>> {
    Json(core.list_sessions(&caller))
}

/// Describes a session, with a summary of its belief.
#[utoipa::path(get, path = "/v1/sessions/{session_id}", params(("session_id" = String, Path),
    ("x-rowguard-session" = Option<String>, Header, description = "the session id, for a proxy to route by; must agree with the path")),
    responses((status = 200, body = SessionInfo), (status = 404, body = ErrorBody)))]
async fn get_session(
    State(core): Core,
    Extension(caller): Extension<Caller>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Json<SessionInfo>, RestError> {
    routed(&core, &headers, path(&id))?;
    Ok(Json(core.get_session(&caller, &id)?))
}

/// Closes a session.
#[utoipa::path(delete, path = "/v1/sessions/{session_id}", params(("session_id" = String, Path),
    ("x-rowguard-session" = Option<String>, Header, description = "the session id, for a proxy to route by; must agree with the path")),
    responses((status = 200, body = ClosedSession), (status = 404, body = ErrorBody)))]
async fn close_session(
    State(core): Core,
    Extension(caller): Extension<Caller>,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Json<ClosedSession>, RestError> {
    routed(&core, &headers, path(&id))?;
    Ok(Json(core.close_session(&caller, &id)?))
}

/// Decides on one frame of a session.
#[utoipa::path(post, path = "/v1/sessions/{session_id}/frames", params(("session_id" = String, Path),
    ("x-rowguard-session" = Option<String>, Header, description = "the session id, for a proxy to route by; must agree with the path")),
    request_body = Frame, responses(
    (status = 200, body = DecisionOut),
    (status = 400, body = ErrorBody, description = "invalid frame; the message names the field"),
    (status = 404, body = ErrorBody),
    (status = 413, body = ErrorBody, description = "frame larger than the limit"),
    (status = 429, body = ErrorBody, description = "frame rate above the session's limit; see Retry-After"),
    (status = 504, body = ErrorBody, description = "request timeout")))]
async fn post_frame(
    State(core): Core,
    Extension(caller): Extension<Caller>,
    Path(id): Path<String>,
    headers: HeaderMap,
    body: Result<Json<Frame>, JsonRejection>,
) -> Result<Json<DecisionOut>, RestError> {
    routed(&core, &headers, path(&id))?;
    let Json(frame) = body.map_err(|r| Rejected(&core, r))?;
    Ok(Json(core.decide(&caller, &id, frame).await?))
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", responses((status = 200, description = "alive")))]
async fn healthz() -> &'static str {
    "ok\n"
}

/// Readiness: warmed up and taking new sessions and frames.
#[utoipa::path(get, path = "/readyz", responses((status = 200), (status = 503)))]
async fn readyz(State(core): Core) -> (StatusCode, &'static str) {
    if !core.is_accepting() {
        (StatusCode::SERVICE_UNAVAILABLE, "shutting down\n")
    } else if !core.is_warm() {
        (StatusCode::SERVICE_UNAVAILABLE, "warming up\n")
    } else {
        (StatusCode::OK, "ready\n")
    }
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", responses((status = 200, description = "text exposition")))]
async fn metrics(State(core): Core) -> impl IntoResponse {
    (
        [(
            header::CONTENT_TYPE,
            "application/openmetrics-text; version=1.0.0; charset=utf-8",
        )],
        core.metrics().render(),
    )
}

/// The OpenAPI document of this API.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "rowguard",
        description = "Right-of-way decisions at intersections without signals"
    ),
    paths(
        list_planners,
        create_session,
        list_sessions,
        get_session,
        close_session,
        post_frame,
        healthz,
        readyz,
        metrics
    ),
    components(schemas(
        ErrorBody,
        ErrorDetail,
        CreateSession,
        SessionSettings,
        IntersectionContext,
        SessionInfo,
        BeliefSummary,
        RoadUserIntent,
        DecisionOut,
        Explanation,
        DecisionRule,
        ActionValueOut,
        StageTimings,
        PlannerInfo,
        ClosedSession,
        Frame
    ))
)]
pub struct ApiDoc;

async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

/// The router, with request bodies bounded to `max_body` bytes and due within
/// `body_timeout`, and every route but the health checks behind `auth`.
pub fn router(
    core: Arc<DecisionService>,
    max_body: usize,
    auth: BearerAuth,
    body_timeout: std::time::Duration,
) -> Router {
    let open = Router::new()
        .route("/healthz", get(healthz))
        .route("/readyz", get(readyz));
    Router::new()
        .route("/v1/planners", get(list_planners))
        .route("/v1/sessions", post(create_session).get(list_sessions))
        .route(
            "/v1/sessions/{session_id}",
            get(get_session).delete(close_session),
        )
        .route("/v1/sessions/{session_id}/frames", post(post_frame))
        .route("/metrics", get(metrics))
        .route("/openapi.json", get(openapi))
        .layer(axum::middleware::from_fn_with_state(auth, require_bearer))
        .merge(open)
        .layer(DefaultBodyLimit::max(max_body))
        .layer(tower::util::MapRequestLayer::new(move |req| {
            super::connections::budget_rest_request(req, body_timeout)
        }))
        .layer(RequestMetricsLayer::new(core.clone(), Transport::Rest))
        .with_state(core)
}
