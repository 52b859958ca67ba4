//! A live session that survives a lost replica. It names its own id, so that a proxy can
//! route its creation, and sends that id in `x-rowguard-session` on every call. It keeps
//! its last frames. When the session is gone (NOT_FOUND after a re-hash or a restart,
//! UNAVAILABLE, a broken stream), it re-creates the session with the same id and replays
//! them, without the caller seeing the failure (docs/DEPLOY.md "Failover").

use rowguard::sensors::Frame;
use rowguard::service::grpc::{create_session_to, decision_from, frame_to};
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::service::{CreateSession, DecisionOut, SESSION_HEADER};
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::metadata::AsciiMetadataValue;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::Channel;

/// Frames a session keeps to replay into its replacement by default: with them the
/// re-created session agrees again within 2 frames on average, at 1 Hz and at 10 Hz
/// (tests/failover.rs; docs/DEPLOY.md "Failover").
pub const DEFAULT_HISTORY: usize = 16;

/// How long a session keeps trying to resume before the failure is the caller's.
const RESUME_LIMIT: Duration = Duration::from_secs(10);

/// A failed call.
#[derive(Clone, Debug, thiserror::Error)]
#[error("{code}: {message}")]
pub struct CallError {
    /// `grpc:<Code>`, `http:<status>`, `transport` or `protocol`.
    pub code: String,
    /// What the server or the transport said.
    pub message: String,
}

impl CallError {
    fn protocol(message: &str) -> Self {
        CallError {
            code: "protocol".into(),
            message: message.into(),
        }
    }

    /// The session is not where the call went: another replica answers for it now.
    fn not_found(&self) -> bool {
        matches!(self.code.as_str(), "grpc:NotFound" | "http:404")
    }

    /// The server is at capacity and refused a new session (`RESOURCE_EXHAUSTED` / 429
    /// saying "at capacity", docs/API.md "At capacity"; not a rate limit or a session
    /// limit, which share the code): try again after its `Retry-After`.
    pub fn at_capacity(&self) -> bool {
        matches!(self.code.as_str(), "grpc:ResourceExhausted" | "http:429")
            && self.message.contains("at capacity")
    }

    /// A session of this id is open already where the call went.
    fn already_exists(&self) -> bool {
        matches!(self.code.as_str(), "grpc:AlreadyExists" | "http:409")
    }

    /// The replica, or the way to it, failed: the proxy's 502/503/504, a server shutting
    /// down, a connection or a stream broken.
    fn unavailable(&self) -> bool {
        // tonic's name for a stream the proxy cut (an RST_STREAM mid-body).
        if self.code == "grpc:Internal" && self.message.starts_with("h2 protocol error") {
            return true;
        }
        matches!(
            self.code.as_str(),
            "grpc:Unavailable"
                | "grpc:Cancelled"
                | "grpc:Unknown"
                | "http:502"
                | "http:503"
                | "http:504"
                | "transport"
                | "protocol"
        )
    }
}

impl From<tonic::Status> for CallError {
    fn from(s: tonic::Status) -> Self {
        CallError {
            code: format!("grpc:{:?}", s.code()),
            message: s.message().to_string(),
        }
    }
}

impl From<reqwest::Error> for CallError {
    fn from(e: reqwest::Error) -> Self {
        CallError {
            code: e.status().map_or_else(
                || "transport".to_string(),
                |s| format!("http:{}", s.as_u16()),
            ),
            message: e.to_string(),
        }
    }
}

/// A gRPC client that adds the bearer token to every call.
pub(crate) type Rpc = DecisionServiceClient<InterceptedService<Channel, BearerHeader>>;

/// Adds `authorization: Bearer TOKEN` to a call (nothing without a token).
#[derive(Clone)]
pub(crate) struct BearerHeader(pub(crate) Option<AsciiMetadataValue>);

impl tonic::service::Interceptor for BearerHeader {
    fn call(&mut self, mut r: tonic::Request<()>) -> Result<tonic::Request<()>, tonic::Status> {
        if let Some(v) = &self.0 {
            r.metadata_mut().insert("authorization", v.clone());
        }
        Ok(r)
    }
}

/// A connection to the server, over gRPC or REST ([`crate::connect`]).
#[derive(Clone)]
pub struct Connection(pub(crate) Transported);

/// The connection, by transport.
#[derive(Clone)]
pub(crate) enum Transported {
    Grpc(Rpc),
    Rest(reqwest::Client, String),
}

async fn rest_json<T: serde::de::DeserializeOwned>(
    r: reqwest::RequestBuilder,
) -> Result<T, CallError> {
    let response = r.send().await?;
    let status = response.status();
    if !status.is_success() {
        let body = response.text().await.unwrap_or_default();
        return Err(CallError {
            code: format!("http:{}", status.as_u16()),
            message: body,
        });
    }
    Ok(response.json().await?)
}

/// A session's open `Drive` stream (gRPC only; REST sends each frame on its own).
struct Stream {
    tx: mpsc::Sender<pb::DriveRequest>,
    replies: Box<tonic::Streaming<pb::DriveResponse>>,
}

/// How long to wait after a refusal at capacity: the server's `Retry-After` (1 s) and up
/// to half as long again, at random, so that clients refused together do not all come
/// back together.
pub fn after_refusal() -> Duration {
    Duration::from_secs(1).mul_f64(1.0 + rand::random::<f64>() / 2.0)
}

/// The pauses between tries while a replica is unavailable: 10 ms doubling to 250 ms, for
/// at most [`RESUME_LIMIT`] in all.
struct Backoff {
    start: Instant,
    wait: Duration,
}

impl Backoff {
    fn new() -> Self {
        Backoff {
            start: Instant::now(),
            wait: Duration::from_millis(10),
        }
    }

    /// Whether the limit has passed.
    fn expired(&self) -> bool {
        self.start.elapsed() > RESUME_LIMIT
    }

    /// Waits before the next try after `error`, or gives `error` back once the limit
    /// has passed.
    async fn pause(&mut self, error: CallError) -> Result<(), CallError> {
        if self.expired() {
            return Err(error);
        }
        tokio::time::sleep(self.wait).await;
        self.wait = (self.wait * 2).min(Duration::from_millis(250));
        Ok(())
    }
}

/// A decision, and whether it came from a re-created session whose replayed history has
/// not yet left the window.
#[derive(Clone, Debug)]
pub struct Answer {
    /// The decision.
    pub decision: DecisionOut,
    /// Decided by a re-created session that still holds replayed frames.
    pub resumed: bool,
}

/// What resuming took, over a session's life.
#[derive(Clone, Debug, Default)]
pub struct Resumes {
    /// Times the session was re-created.
    pub recreated: u64,
    /// Calls that failed and were retried (re-created or not).
    pub retried: u64,
    /// When the decision after each re-creation came.
    pub resumed_at: Vec<Instant>,
    /// Re-creations refused at capacity, each tried again after `Retry-After`.
    pub refused: u64,
}

/// A session that re-creates itself on another replica when it is lost.
pub struct ResumingSession {
    client: Connection,
    request: CreateSession,
    id: String,
    /// The open stream (gRPC); none yet, or broken: the next frame opens one.
    stream: Option<Stream>,
    history: VecDeque<Frame>,
    bound: usize,
    /// Decisions still to be marked resumed.
    marked: usize,
    /// What resuming took so far.
    pub resumes: Resumes,
    /// The session's deadline as the server set it, milliseconds (0 where it said none).
    pub deadline_ms: f64,
}

/// A new session id: 128 random bits as 32 lowercase hex digits.
pub fn new_session_id() -> String {
    format!("{:032x}", rand::random::<u128>())
}

/// Sends `frame` on `stream` and reads its decision.
async fn drive_one(stream: &mut Stream, id: &str, frame: &Frame) -> Result<DecisionOut, CallError> {
    let request = pb::DriveRequest {
        session_id: id.to_string(),
        frame: Some(frame_to(frame)),
    };
    if stream.tx.send(request).await.is_err() {
        return Err(CallError {
            code: "transport".into(),
            message: "the stream closed".into(),
        });
    }
    match stream.replies.message().await? {
        None => Err(CallError::protocol("the stream ended early")),
        Some(reply) => reply
            .decision
            .as_ref()
            .and_then(decision_from)
            .ok_or_else(|| CallError::protocol("a reply without a readable decision")),
    }
}

/// `message` with the routing key of session `id` in its metadata.
fn routed<T>(message: T, id: &str) -> tonic::Request<T> {
    let mut r = tonic::Request::new(message);
    if let Ok(v) = id.parse::<AsciiMetadataValue>() {
        r.metadata_mut().insert(SESSION_HEADER, v);
    }
    r
}

impl ResumingSession {
    /// Opens the session `request` describes, with an id of its own, keeping the last
    /// `history` frames for a resume (0: re-create with no history).
    pub async fn open(
        client: &Connection,
        mut request: CreateSession,
        history: usize,
    ) -> Result<Self, CallError> {
        let id = request
            .session_id
            .get_or_insert_with(new_session_id)
            .clone();
        let mut s = ResumingSession {
            client: client.clone(),
            request,
            id,
            stream: None,
            history: VecDeque::with_capacity(history + 1),
            bound: history,
            marked: 0,
            resumes: Resumes::default(),
            deadline_ms: 0.0,
        };
        // A replica lost while the session is made: try again, for as long as a resume.
        let mut backoff = Backoff::new();
        loop {
            match s.create().await {
                Ok(()) => return Ok(s),
                // An earlier try made it before its answer was lost.
                Err(e) if e.already_exists() && s.resumes.retried > 0 => return Ok(s),
                Err(e) if e.unavailable() => {
                    s.resumes.retried += 1;
                    backoff.pause(e).await?;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// The session's id, the same on every replica it lives on.
    pub fn id(&self) -> &str {
        &self.id
    }

    async fn create(&mut self) -> Result<(), CallError> {
        match &self.client.0 {
            Transported::Grpc(c) => {
                let mut c = c.clone();
                let created = c
                    .create_session(routed(create_session_to(&self.request), &self.id))
                    .await?
                    .into_inner();
                self.deadline_ms = created
                    .session
                    .and_then(|s| s.settings)
                    .map_or(0.0, |s| s.deadline_ms);
            }
            Transported::Rest(http, base) => {
                let created: serde_json::Value = rest_json(
                    http.post(format!("{base}/v1/sessions"))
                        .header(SESSION_HEADER, &self.id)
                        .json(&self.request),
                )
                .await?;
                self.deadline_ms = created["settings"]["deadline_ms"].as_f64().unwrap_or(0.0);
            }
        }
        Ok(())
    }

    /// One try at `frame`: on the session's stream (opened where none is), or by REST.
    async fn send(&mut self, frame: &Frame) -> Result<DecisionOut, CallError> {
        match &self.client.0 {
            Transported::Grpc(c) => {
                let mut stream = match self.stream.take() {
                    Some(s) => s,
                    None => {
                        let (tx, rx) = mpsc::channel(1);
                        let replies = c
                            .clone()
                            .drive(routed(ReceiverStream::new(rx), &self.id))
                            .await?;
                        Stream {
                            tx,
                            replies: Box::new(replies.into_inner()),
                        }
                    }
                };
                // A failed stream is done (dropped here); the next try opens another.
                let decided = drive_one(&mut stream, &self.id, frame).await;
                if decided.is_ok() {
                    self.stream = Some(stream);
                }
                decided
            }
            Transported::Rest(http, base) => {
                rest_json(
                    http.post(format!("{base}/v1/sessions/{}/frames", self.id))
                        .header(SESSION_HEADER, &self.id)
                        .json(frame),
                )
                .await
            }
        }
    }

    /// Decides `frame`, resuming the session elsewhere if it was lost.
    pub async fn decide(&mut self, frame: &Frame) -> Result<Answer, CallError> {
        let decision = match self.send(frame).await {
            Ok(d) => d,
            Err(e) if e.not_found() || e.unavailable() => self.resume(frame, e).await?,
            Err(e) => return Err(e),
        };
        if self.bound > 0 {
            if self.history.len() == self.bound {
                self.history.pop_front();
            }
            self.history.push_back(frame.clone());
        }
        let resumed = self.marked > 0;
        self.marked = self.marked.saturating_sub(1);
        Ok(Answer { decision, resumed })
    }

    /// Gets `frame` decided after `failure`: retries where the replica may only have
    /// blinked, re-creates the session (same id, same request) and replays its history
    /// where it is gone, for at most [`RESUME_LIMIT`].
    async fn resume(
        &mut self,
        frame: &Frame,
        failure: CallError,
    ) -> Result<DecisionOut, CallError> {
        let mut backoff = Backoff::new();
        let mut last = failure;
        loop {
            self.resumes.retried += 1;
            let outcome = if last.not_found() {
                self.recreate_and_send(frame).await
            } else {
                self.send(frame).await
            };
            match outcome {
                Ok(d) => return Ok(d),
                Err(e) if e.not_found() && !backoff.expired() => last = e,
                // The replica it routes to now has no room yet for the re-created session
                // (a failover brings many at once): again after its `Retry-After`.
                Err(e) if e.at_capacity() && !backoff.expired() => {
                    self.resumes.refused += 1;
                    tokio::time::sleep(after_refusal()).await;
                }
                Err(e) if e.unavailable() => {
                    backoff.pause(e.clone()).await?;
                    last = e;
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Re-creates the session where its id routes now, replays the kept frames and
    /// decides `frame`; where the session is open there already, only decides `frame`.
    async fn recreate_and_send(&mut self, frame: &Frame) -> Result<DecisionOut, CallError> {
        match self.create().await {
            Ok(()) => {
                self.resumes.recreated += 1;
                self.replay().await?;
                self.marked = self.history.len().max(1);
                let d = self.send(frame).await?;
                self.resumes.resumed_at.push(Instant::now());
                Ok(d)
            }
            Err(e) if e.already_exists() => self.send(frame).await,
            Err(e) => Err(e),
        }
    }

    /// Feeds the kept frames to a re-created session; their decisions are dropped.
    async fn replay(&mut self) -> Result<(), CallError> {
        let frames: Vec<Frame> = self.history.iter().cloned().collect();
        for f in &frames {
            self.send(f).await?;
        }
        Ok(())
    }

    /// Closes the session where it lives now. A session lost with its replica is closed
    /// already: NOT_FOUND, or a replica that stays unavailable, is no error here.
    pub async fn close(mut self) -> Result<(), CallError> {
        let mut backoff = Backoff::new();
        loop {
            match self.close_once().await {
                Err(e) if e.unavailable() => {
                    if backoff.pause(e).await.is_err() {
                        return Ok(());
                    }
                }
                Err(e) if e.not_found() => return Ok(()),
                other => return other,
            }
        }
    }

    async fn close_once(&mut self) -> Result<(), CallError> {
        if let Some(Stream { tx, mut replies }) = self.stream.take() {
            drop(tx);
            while replies.message().await?.is_some() {}
        }
        match &self.client.0 {
            Transported::Grpc(c) => {
                let mut c = c.clone();
                c.close_session(routed(
                    pb::CloseSessionRequest {
                        session_id: self.id.clone(),
                    },
                    &self.id,
                ))
                .await?;
            }
            Transported::Rest(http, base) => {
                let _: serde_json::Value = rest_json(
                    http.delete(format!("{base}/v1/sessions/{}", self.id))
                        .header(SESSION_HEADER, &self.id),
                )
                .await?;
            }
        }
        Ok(())
    }
}
