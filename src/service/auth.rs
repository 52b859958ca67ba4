//! Bearer-token authentication, the same for gRPC and REST: each client's secret, sent as
//! `authorization: Bearer <token>` and compared in constant time (`subtle`) against every
//! configured token; the one that matches names the [`Caller`], which the request carries
//! on to the core. With no token configured every call is let in as the anonymous client.
//! Health (`grpc.health.v1`, `/healthz`, `/readyz`) stays open for probes; everything
//! else answers UNAUTHENTICATED / 401 and nothing more to a call without a valid token.

use super::clients::{Caller, ClientToken};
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
    /// The client list is unusable.
    #[error(transparent)]
    Clients(#[from] super::clients::ClientsError),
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

/// The secrets callers must present (one per client), or none.
#[derive(Clone, Default)]
pub struct BearerAuth {
    tokens: Arc<[(Box<[u8]>, Caller)]>,
}

impl std::fmt::Debug for BearerAuth {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the secrets themselves.
        f.debug_struct("BearerAuth")
            .field("clients", &self.tokens.len())
            .finish()
    }
}

fn strong(t: &str) -> bool {
    (16..=4096).contains(&t.len()) && t.bytes().all(|b| b.is_ascii_graphic())
}

/// What a refused call is told.
pub const REFUSAL: &str = "missing or invalid bearer token";

impl BearerAuth {
    /// Authentication for the named `clients` and, if given, the single shared `token`
    /// (the client `default`, which may list every session); none when both are empty.
    pub fn for_clients(token: Option<&str>, clients: &[ClientToken]) -> Result<Self, AuthError> {
        super::clients::check_clients(clients)?;
        let mut tokens = Vec::new();
        if let Some(t) = token {
            tokens.push((t, Caller::named("default", true)));
        }
        for c in clients {
            tokens.push((c.token.as_str(), Caller::named(&c.name, c.admin)));
        }
        if tokens.iter().any(|(t, _)| !strong(t)) {
            return Err(AuthError::BadToken);
        }
        Ok(BearerAuth {
            tokens: tokens
                .into_iter()
                .map(|(t, c)| (t.as_bytes().into(), c))
                .collect(),
        })
    }

    /// The names of the clients that can call: the configured ones, or `anonymous`.
    pub fn client_names(&self) -> Vec<String> {
        if self.tokens.is_empty() {
            return vec![super::clients::ANONYMOUS.to_string()];
        }
        self.tokens
            .iter()
            .map(|(_, c)| c.client.to_string())
            .collect()
    }

    /// Whether a token is required.
    pub fn enabled(&self) -> bool {
        !self.tokens.is_empty()
    }

    /// The client an `authorization` header value names, if it lets the call in (the
    /// anonymous client when no token is configured). Every token is compared, each in
    /// time that does not depend on which bytes differ (a wrong length is refused at once;
    /// the length is not the secret).
    pub fn caller(&self, header: Option<&[u8]>) -> Option<Caller> {
        if self.tokens.is_empty() {
            return Some(Caller::anonymous());
        }
        let presented = header?
            .get(..7)
            .filter(|scheme| scheme.eq_ignore_ascii_case(b"bearer "))
            .and_then(|_| header.map(|v| &v[7..]))?;
        let mut found = None;
        for (token, caller) in self.tokens.iter() {
            if bool::from(presented.ct_eq(token)) {
                found = Some(caller.clone());
            }
        }
        found
    }
}

impl tonic::service::Interceptor for BearerAuth {
    fn call(&mut self, mut req: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        let header = req.metadata().get("authorization").map(|v| v.as_bytes());
        match self.caller(header) {
            Some(caller) => {
                req.extensions_mut().insert(caller);
                Ok(req)
            }
            None => {
                tracing::debug!(transport = "grpc", "request refused: {REFUSAL}");
                Err(tonic::Status::unauthenticated(REFUSAL))
            }
        }
    }
}

/// Axum middleware: 401 with `WWW-Authenticate: Bearer` and the JSON error body unless
/// the request carries a client's token; the [`Caller`] goes on in the request's
/// extensions.
pub async fn require_bearer(
    State(auth): State<BearerAuth>,
    mut req: Request,
    next: Next,
) -> Response {
    let header = req
        .headers()
        .get(header::AUTHORIZATION)
        .map(|v| v.as_bytes());
    if let Some(caller) = auth.caller(header) {
        req.extensions_mut().insert(caller);
        return next.run(req).await;
    }
    tracing::debug!(transport = "rest", "request refused: {REFUSAL}");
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
        let auth = BearerAuth::for_clients(Some("s3cret-token-0123456789"), &[]).unwrap();
        assert!(
            auth.caller(Some(b"Bearer s3cret-token-0123456789"))
                .is_some()
        );
        assert!(
            auth.caller(Some(b"bearer s3cret-token-0123456789"))
                .is_some()
        );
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
                auth.caller(Some(bad)).is_none(),
                "{:?}",
                String::from_utf8_lossy(bad)
            );
        }
        assert!(auth.caller(None).is_none());
        // No token configured: everyone is let in.
        assert!(BearerAuth::default().caller(None).is_some());
        // Weak or malformed tokens are refused at start-up.
        for weak in ["", "short", "has a space in it!!", "tab\there-0123456789"] {
            assert!(
                BearerAuth::for_clients(Some(weak), &[]).is_err(),
                "{weak:?}"
            );
        }
        assert!(!format!("{auth:?}").contains("s3cret"));
    }

    #[test]
    fn each_token_names_its_client() {
        let clients = super::super::clients::parse_clients(
            "fleet-a:aaaaaaaaaaaaaaaaaaaa\nops:bbbbbbbbbbbbbbbbbbbb admin",
        )
        .unwrap();
        let auth = BearerAuth::for_clients(None, &clients).unwrap();
        let a = auth.caller(Some(b"Bearer aaaaaaaaaaaaaaaaaaaa")).unwrap();
        assert_eq!((&*a.client, a.admin), ("fleet-a", false));
        let ops = auth.caller(Some(b"Bearer bbbbbbbbbbbbbbbbbbbb")).unwrap();
        assert_eq!((&*ops.client, ops.admin), ("ops", true));
        assert!(auth.caller(Some(b"Bearer cccccccccccccccccccc")).is_none());
        assert!(auth.caller(None).is_none());
        // A weak client token is refused at start-up like a weak shared one.
        let weak = super::super::clients::parse_clients("a:short").unwrap();
        assert!(BearerAuth::for_clients(None, &weak).is_err());
        // Without tokens every call is the anonymous client.
        let open = BearerAuth::default().caller(None).unwrap();
        assert_eq!(open, Caller::anonymous());
    }
}
