//! What a request to the service can fail with: one typed error, each variant mapped to one
//! gRPC status and one HTTP status by the transport layers.

use crate::sensors::FrameError;

/// What a request can fail with; each maps to one gRPC status and one HTTP status.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ServiceError {
    /// The request is malformed; the message names the field.
    #[error("{0}")]
    InvalidArgument(String),
    /// No such session.
    #[error("no session {0:?}")]
    NotFound(String),
    /// A session with the id the caller chose is open already.
    #[error("session {0:?} is open already")]
    AlreadyExists(String),
    /// A newer frame of the same session came while this one waited for its turn, and the
    /// session's backlog is `latest`: this one is skipped, never decided late.
    #[error("{0}")]
    Superseded(String),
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
    /// Every stable code [`ServiceError::code`] gives (the label set of
    /// `rowguard_errors_total`, created at zero).
    pub const CODES: [&'static str; 8] = [
        "invalid_argument",
        "not_found",
        "already_exists",
        "aborted",
        "resource_exhausted",
        "deadline_exceeded",
        "unavailable",
        "internal",
    ];

    /// The stable code, as REST bodies and metrics carry it.
    pub fn code(&self) -> &'static str {
        match self {
            ServiceError::InvalidArgument(_) => "invalid_argument",
            ServiceError::NotFound(_) => "not_found",
            ServiceError::AlreadyExists(_) => "already_exists",
            ServiceError::Superseded(_) => "aborted",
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_is_listed() {
        for e in [
            ServiceError::InvalidArgument(String::new()),
            ServiceError::NotFound(String::new()),
            ServiceError::AlreadyExists(String::new()),
            ServiceError::Superseded(String::new()),
            ServiceError::ResourceExhausted(String::new()),
            ServiceError::RateLimited {
                rate_hz: 1.0,
                burst: 1,
                retry_after_s: 1.0,
            },
            ServiceError::TooLarge(String::new()),
            ServiceError::Timeout(1.0),
            ServiceError::Unavailable,
            ServiceError::Internal(String::new()),
        ] {
            assert!(ServiceError::CODES.contains(&e.code()), "{}", e.code());
        }
    }
}
