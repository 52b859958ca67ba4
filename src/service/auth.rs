//! Bearer-token authentication, the same for gRPC and REST: one shared secret, sent as
//! `authorization: Bearer <token>` and compared in constant time (`subtle`). With no
//! token configured every call is let in. Health (`grpc.health.v1`, `/healthz`,
//! `/readyz`) stays open for probes; everything else answers UNAUTHENTICATED / 401 and
//! nothing more to a call without the token.

use axum::extract::{Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::sync::Arc;
use subtle::ConstantTimeEq;

/// Why a token was refused at start-up.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    /// Empty, too long, or not printable ASCII.
    #[error("the bearer token must be 16 to 4096 printable ASCII characters without spaces")]
    BadToken,
}

/// The bearer token as servers and clients take it: the first line of `file`, or else
/// `ROWGUARD_AUTH_TOKEN`, trimmed; none when neither is given.
pub fn token_from(file: Option<&std::path::Path>) -> std::io::Result<Option<String>> {
    Ok(match file {
        Some(path) => Some(
            std::fs::read_to_string(path)?
                .lines()
                .next()
                .unwrap_or("")
                .trim()
                .to_string(),
        ),
        None => std::env::var("ROWGUARD_AUTH_TOKEN")
            .ok()
            .map(|t| t.trim().to_string()),
    })
}

/// The secret callers must present, or none.
#[derive(Clone, Default)]
pub struct BearerAuth {
    token: Option<Arc<[u8]>>,
}

impl std::fmt::Debug for BearerAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the secret itself.
        f.debug_struct("BearerAuth")
            .field("enabled", &self.token.is_some())
            .finish()
    }
}

/// What a refused call is told.
pub const REFUSAL: &str = "missing or invalid bearer token";

impl BearerAuth {
    /// Authentication with `token`, or none.
    pub fn new(token: Option<&str>) -> Result<Self, AuthError> {
        let Some(t) = token else {
            return Ok(BearerAuth::default());
        };
        if !(16..=4096).contains(&t.len()) || !t.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(AuthError::BadToken);
        }
        Ok(BearerAuth {
            token: Some(t.as_bytes().into()),
        })
    }

    /// Whether a token is required.
    pub fn enabled(&self) -> bool {
        self.token.is_some()
    }

    /// Whether an `authorization` header value lets the call in. The comparison takes
    /// the same time whatever bytes differ (a wrong length is refused at once; the length
    /// is not the secret).
    pub fn accepts(&self, header: Option<&[u8]>) -> bool {
        let Some(token) = &self.token else {
            return true;
        };
        let Some(value) = header else {
            return false;
        };
        let Some(presented) = value
            .get(..7)
            .filter(|scheme| scheme.eq_ignore_ascii_case(b"bearer "))
            .map(|_| &value[7..])
        else {
            return false;
        };
        presented.ct_eq(token).into()
    }
}

impl tonic::service::Interceptor for BearerAuth {
    fn call(&mut self, req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        let header = req.metadata().get("authorization").map(|v| v.as_bytes());
        if self.accepts(header) {
            Ok(req)
        } else {
            Err(tonic::Status::unauthenticated(REFUSAL))
        }
    }
}

/// Axum middleware: 401 with `WWW-Authenticate: Bearer` and the JSON error body unless
/// the request carries the token.
pub async fn require_bearer(State(auth): State<BearerAuth>, req: Request, next: Next) -> Response {
    let header = req
        .headers()
        .get(header::AUTHORIZATION)
        .map(|v| v.as_bytes());
    if auth.accepts(header) {
        return next.run(req).await;
    }
    let body = serde_json::json!({"error": {"code": "unauthenticated", "message": REFUSAL}});
    let mut response = (StatusCode::UNAUTHORIZED, axum::Json(body)).into_response();
    response
        .headers_mut()
        .insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
    response
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_exact_token_with_the_bearer_scheme_passes() {
        let auth = BearerAuth::new(Some("s3cret-token-0123456789")).unwrap();
        assert!(auth.accepts(Some(b"Bearer s3cret-token-0123456789")));
        assert!(auth.accepts(Some(b"bearer s3cret-token-0123456789")));
        for bad in [
            &b""[..],
            b"Bearer",
            b"Bearer ",
            b"Bearer s3cret-token-012345678",
            b"Bearer s3cret-token-01234567890",
            b"Bearer S3cret-token-0123456789",
            b"Basic s3cret-token-0123456789",
            b"s3cret-token-0123456789",
        ] {
            assert!(
                !auth.accepts(Some(bad)),
                "{:?}",
                String::from_utf8_lossy(bad)
            );
        }
        assert!(!auth.accepts(None));
        // No token configured: everyone is let in.
        assert!(BearerAuth::new(None).unwrap().accepts(None));
        // Weak or malformed tokens are refused at start-up.
        for weak in ["", "short", "has a space in it!!", "tab\there-0123456789"] {
            assert!(BearerAuth::new(Some(weak)).is_err(), "{weak:?}");
        }
        assert!(!format!("{auth:?}").contains("s3cret"));
    }
}
