//! Bounds on the connections of both ports: how many may be open, how long a client may
//! take to send its first request, its headers and its bodies, and how many bytes of
//! request bodies one connection may have buffered.
//!
//! At the connection limit the oldest connection that has not yet sent a whole request
//! header is closed to make room, so that a flood of half-open connections cannot lock
//! real clients (or a health probe) out; when every open connection has, the new one is
//! refused. Both count in `rowguard_connections_refused_total`.

use super::metrics::{ServiceMetrics, TransportLabels};
use axum::http;
use bytes::Bytes;
use http_body::{Body, Frame, SizeHint};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::gauge::Gauge;
use serde::{Deserialize, Serialize};
use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;
use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::sync::Notify;

/// The connection bounds of each port (`[connections]` in the TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ConnectionLimits {
    /// Most connections open on each port (lowered at start to fit the descriptor limit).
    pub max_connections: usize,
    /// How long a client may take to send a whole request header, from the connection's
    /// start and (HTTP/1) between requests on a kept-alive connection, seconds.
    pub header_timeout_s: f64,
    /// How long a client may take to send a request body (REST), or a whole unary call
    /// beyond the request timeout (gRPC), seconds.
    pub body_timeout_s: f64,
    /// How long a connection may stay open with no request in progress (no request body
    /// being read, no `Drive` stream open), seconds; past it the server closes it.
    pub idle_timeout_s: f64,
    /// Most HTTP/2 streams open at once on one connection.
    pub max_concurrent_streams: u32,
    /// Most bytes of request bodies one connection may have read and not yet decoded; a
    /// body that would pass it fails with RESOURCE_EXHAUSTED.
    pub max_buffered_bytes: usize,
    /// Most bytes of request bodies all connections of both ports together may have read
    /// and not yet decoded.
    pub max_buffered_bytes_total: usize,
}

impl Default for ConnectionLimits {
    fn default() -> Self {
        ConnectionLimits {
            max_connections: 1024,
            header_timeout_s: 10.0,
            body_timeout_s: 30.0,
            idle_timeout_s: 120.0,
            max_concurrent_streams: 128,
            max_buffered_bytes: 32 << 20,
            max_buffered_bytes_total: 256 << 20,
        }
    }
}

impl ConnectionLimits {
    /// Checks the numbers a config file could make unusable; the error names the field.
    pub fn check(&self) -> Result<(), String> {
        for (field, v) in [
            ("header_timeout_s", self.header_timeout_s),
            ("body_timeout_s", self.body_timeout_s),
            ("idle_timeout_s", self.idle_timeout_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 3600.0) {
                return Err(format!(
                    "connections.{field}: {v} is not a finite number in (0, 3600]"
                ));
            }
        }
        if self.max_connections == 0 || self.max_concurrent_streams == 0 {
            return Err(
                "connections.max_connections and max_concurrent_streams must be at least 1".into(),
            );
        }
        for (field, v) in [
            ("max_buffered_bytes", self.max_buffered_bytes),
            ("max_buffered_bytes_total", self.max_buffered_bytes_total),
        ] {
            if v < 1024 {
                return Err(format!("connections.{field}: {v} is below 1024"));
            }
        }
        Ok(())
    }

    /// The header timeout.
    pub fn header_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.header_timeout_s)
    }

    /// The body timeout.
    pub fn body_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.body_timeout_s)
    }
}

/// What the gate and the request layers know of one open connection.
#[derive(Debug)]
struct ConnectionState {
    id: u64,
    /// Set once a whole request header has arrived.
    proven: AtomicBool,
    /// Set when the gate closes it to make room.
    evicted: AtomicBool,
    wake: Notify,
    /// Request-body bytes read and not yet released.
    buffered: AtomicUsize,
    max_buffered: usize,
    /// What every connection of the server has buffered together.
    all: Arc<BufferBudget>,
    /// Request bodies being read (a `Drive` stream's lasts as long as the stream).
    active: AtomicUsize,
    /// When the last request body ended, as time since `opened`, milliseconds.
    idle_since_ms: AtomicU64,
    opened: std::time::Instant,
}

impl ConnectionState {
    fn request_started(&self) {
        self.active.fetch_add(1, Ordering::Relaxed);
    }

    fn request_ended(&self) {
        self.idle_since_ms
            .store(self.opened.elapsed().as_millis() as u64, Ordering::Relaxed);
        self.active.fetch_sub(1, Ordering::Relaxed);
    }

    /// When the connection is due to close for idleness, if no request is in progress.
    fn idle_deadline(&self, idle: Duration) -> Option<std::time::Instant> {
        (self.active.load(Ordering::Relaxed) == 0).then(|| {
            self.opened + Duration::from_millis(self.idle_since_ms.load(Ordering::Relaxed)) + idle
        })
    }
}

/// One open connection, as requests carry it in their extensions.
#[derive(Clone, Debug)]
pub struct Connection(Arc<ConnectionState>);

impl Connection {
    /// Marks that a whole request header has arrived (the connection is in use, not
    /// half-open).
    pub fn proven(&self) {
        self.0.proven.store(true, Ordering::Relaxed);
    }
}

/// Request-body bytes buffered over every connection of the server, and their limit.
#[derive(Debug)]
pub struct BufferBudget {
    used: AtomicUsize,
    limit: usize,
}

impl BufferBudget {
    /// A budget of `limits.max_buffered_bytes_total`, shared by both ports' gates.
    pub fn new(limits: &ConnectionLimits) -> Arc<Self> {
        Arc::new(BufferBudget {
            used: AtomicUsize::new(0),
            limit: limits.max_buffered_bytes_total,
        })
    }

    /// Takes `n` bytes if they fit under `limit`.
    fn take(used: &AtomicUsize, limit: usize, n: usize) -> bool {
        let before = used.fetch_add(n, Ordering::Relaxed);
        if before + n > limit {
            used.fetch_sub(n, Ordering::Relaxed);
            return false;
        }
        true
    }
}

/// The connections of one port: admits, evicts and counts them.
pub struct ConnectionGate {
    limit: usize,
    max_buffered: usize,
    all: Arc<BufferBudget>,
    header_timeout: Duration,
    idle_timeout: Duration,
    open: Mutex<Vec<Arc<ConnectionState>>>,
    next_id: AtomicU64,
    gauge: Gauge,
    refused: Counter,
}

impl ConnectionGate {
    /// The gate of a port of `transport` (`grpc`, `rest`) under `limits`, at most `limit`
    /// connections, their buffers drawing on `all` too.
    pub fn new(
        transport: &str,
        limits: &ConnectionLimits,
        limit: usize,
        all: Arc<BufferBudget>,
        metrics: &ServiceMetrics,
    ) -> Arc<Self> {
        let label = TransportLabels {
            transport: transport.to_string(),
        };
        Arc::new(ConnectionGate {
            limit: limit.max(1),
            max_buffered: limits.max_buffered_bytes,
            all,
            header_timeout: limits.header_timeout(),
            idle_timeout: Duration::from_secs_f64(limits.idle_timeout_s),
            open: Mutex::new(Vec::new()),
            next_id: AtomicU64::new(0),
            gauge: metrics.connections.get_or_create(&label).clone(),
            refused: metrics.connections_refused.get_or_create(&label).clone(),
        })
    }

    /// Lets a new connection in, closing the oldest half-open one if the port is full;
    /// `None` (counted) when every open connection is in use.
    pub fn admit<T>(self: &Arc<Self>, io: T) -> Option<GuardedIo<T>> {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        if open.len() >= self.limit {
            self.refused.inc();
            let victim = open
                .iter()
                .position(|c| !c.proven.load(Ordering::Relaxed))?;
            let victim = open.remove(victim);
            victim.evicted.store(true, Ordering::Relaxed);
            victim.wake.notify_one();
        }
        let state = Arc::new(ConnectionState {
            id: self.next_id.fetch_add(1, Ordering::Relaxed),
            proven: AtomicBool::new(false),
            evicted: AtomicBool::new(false),
            wake: Notify::new(),
            buffered: AtomicUsize::new(0),
            max_buffered: self.max_buffered,
            all: self.all.clone(),
            active: AtomicUsize::new(0),
            idle_since_ms: AtomicU64::new(0),
            opened: std::time::Instant::now(),
        });
        open.push(state.clone());
        self.gauge.set(open.len() as i64);
        drop(open);
        let wait = state.clone();
        Some(GuardedIo {
            inner: io,
            connection: Connection(state),
            gate: self.clone(),
            evicted: Box::pin(async move { wait.wake.notified().await }),
            first_request_by: Some(Box::pin(tokio::time::sleep(self.header_timeout))),
            idle_timeout: self.idle_timeout,
            idle_check: Box::pin(tokio::time::sleep(self.idle_timeout)),
        })
    }

    fn release(&self, id: u64) {
        let mut open = self.open.lock().unwrap_or_else(|e| e.into_inner());
        open.retain(|c| c.id != id);
        self.gauge.set(open.len() as i64);
    }
}

/// A connection's byte stream, closed when the gate evicts it or when it has not sent a
/// whole request header within the header timeout of its start.
pub struct GuardedIo<T> {
    inner: T,
    connection: Connection,
    gate: Arc<ConnectionGate>,
    evicted: Pin<Box<dyn Future<Output = ()> + Send>>,
    first_request_by: Option<Pin<Box<tokio::time::Sleep>>>,
    idle_timeout: Duration,
    /// Wakes the connection when it may have been idle for the idle timeout.
    idle_check: Pin<Box<tokio::time::Sleep>>,
}

impl<T> GuardedIo<T> {
    /// The connection, for the requests it carries.
    pub fn connection(&self) -> Connection {
        self.connection.clone()
    }

    /// Why the connection must close now, if it must.
    fn closing(&mut self, cx: &mut Context<'_>) -> Option<std::io::Error> {
        let state = &self.connection.0;
        if state.evicted.load(Ordering::Relaxed) || self.evicted.as_mut().poll(cx).is_ready() {
            return Some(std::io::Error::new(
                std::io::ErrorKind::ConnectionAborted,
                "closed at the connection limit",
            ));
        }
        if state.proven.load(Ordering::Relaxed) {
            self.first_request_by = None;
        } else if let Some(by) = &mut self.first_request_by
            && by.as_mut().poll(cx).is_ready()
        {
            return Some(std::io::Error::new(
                std::io::ErrorKind::TimedOut,
                "no request within the header timeout",
            ));
        }
        // Idle: no request in progress since the idle timeout. Until then, wake up when it
        // would be due (or, while requests run, a timeout later to look again).
        while self.idle_check.as_mut().poll(cx).is_ready() {
            let now = std::time::Instant::now();
            match self.connection.0.idle_deadline(self.idle_timeout) {
                Some(due) if due <= now => {
                    return Some(std::io::Error::new(
                        std::io::ErrorKind::TimedOut,
                        "idle for longer than the idle timeout",
                    ));
                }
                Some(due) => self.idle_check.as_mut().reset(due.into()),
                None => self
                    .idle_check
                    .as_mut()
                    .reset((now + self.idle_timeout).into()),
            }
        }
        None
    }
}

impl<T> Drop for GuardedIo<T> {
    fn drop(&mut self) {
        self.gate.release(self.connection.0.id);
    }
}

impl<T: AsyncRead + Unpin> AsyncRead for GuardedIo<T> {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        if let Some(e) = self.closing(cx) {
            return Poll::Ready(Err(e));
        }
        Pin::new(&mut self.inner).poll_read(cx, buf)
    }
}

impl<T: AsyncWrite + Unpin> AsyncWrite for GuardedIo<T> {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.inner).poll_shutdown(cx)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[std::io::IoSlice<'_>],
    ) -> Poll<std::io::Result<usize>> {
        Pin::new(&mut self.inner).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.inner.is_write_vectored()
    }
}

impl<T> tonic::transport::server::Connected for GuardedIo<T> {
    type ConnectInfo = Connection;

    fn connect_info(&self) -> Connection {
        self.connection()
    }
}

/// A request body whose bytes count against its connection's buffer limit until it is
/// dropped, and which must arrive by a deadline (REST) if it has one.
pub struct BudgetedBody<B> {
    inner: B,
    connection: Connection,
    charged: usize,
    deadline: Option<(Duration, Pin<Box<tokio::time::Sleep>>)>,
}

impl<B> BudgetedBody<B> {
    /// `inner`, charged to `connection`, to arrive within `timeout` if given.
    pub fn new(inner: B, connection: Connection, timeout: Option<Duration>) -> Self {
        connection.0.request_started();
        BudgetedBody {
            inner,
            connection,
            charged: 0,
            deadline: timeout.map(|t| (t, Box::pin(tokio::time::sleep(t)))),
        }
    }
}

/// The connection a request came on (plain, or under tonic's TLS), marked as in use.
fn connection_of<B>(req: &http::Request<B>) -> Option<Connection> {
    let connection = req.extensions().get::<Connection>().cloned().or_else(|| {
        req.extensions()
            .get::<tonic::transport::server::TlsConnectInfo<Connection>>()
            .map(|info| info.get_ref().clone())
    })?;
    connection.proven();
    Some(connection)
}

/// A gRPC request with its body charged to its connection (no deadline: a `Drive`
/// stream's body lasts as long as the stream; unary calls are bounded by the server's
/// timeout).
pub fn budget_grpc_request(
    req: http::Request<tonic::body::Body>,
) -> http::Request<tonic::body::Body> {
    match connection_of(&req) {
        Some(c) => req.map(|b| tonic::body::Body::new(BudgetedBody::new(b, c, None))),
        None => req,
    }
}

/// A REST request with its body charged to its connection and due within `timeout`.
pub fn budget_rest_request(
    req: http::Request<axum::body::Body>,
    timeout: Duration,
) -> http::Request<axum::body::Body> {
    match connection_of(&req) {
        Some(c) => req.map(|b| axum::body::Body::new(BudgetedBody::new(b, c, Some(timeout)))),
        None => req,
    }
}

impl<B> Drop for BudgetedBody<B> {
    fn drop(&mut self) {
        let state = &self.connection.0;
        state.buffered.fetch_sub(self.charged, Ordering::Relaxed);
        state.all.used.fetch_sub(self.charged, Ordering::Relaxed);
        state.request_ended();
    }
}

impl<B> Body for BudgetedBody<B>
where
    B: Body<Data = Bytes> + Unpin,
    B::Error: Into<Box<dyn std::error::Error + Send + Sync>>,
{
    type Data = Bytes;
    type Error = Box<dyn std::error::Error + Send + Sync>;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        if let Some((limit, due)) = &mut self.deadline
            && due.as_mut().poll(cx).is_ready()
        {
            let status = tonic::Status::deadline_exceeded(format!(
                "the request body did not arrive within connections.body_timeout_s ({} s)",
                limit.as_secs_f64()
            ));
            return Poll::Ready(Some(Err(Box::new(status))));
        }
        let frame = match Pin::new(&mut self.inner).poll_frame(cx) {
            Poll::Ready(Some(Ok(frame))) => frame,
            Poll::Ready(Some(Err(e))) => return Poll::Ready(Some(Err(e.into()))),
            Poll::Ready(None) => return Poll::Ready(None),
            Poll::Pending => return Poll::Pending,
        };
        if let Some(data) = frame.data_ref() {
            let n = data.len();
            let state = &self.connection.0;
            let refused = if !BufferBudget::take(&state.buffered, state.max_buffered, n) {
                Some(("this connection", state.max_buffered, "max_buffered_bytes"))
            } else if !BufferBudget::take(&state.all.used, state.all.limit, n) {
                state.buffered.fetch_sub(n, Ordering::Relaxed);
                Some((
                    "all connections",
                    state.all.limit,
                    "max_buffered_bytes_total",
                ))
            } else {
                None
            };
            if let Some((whose, limit, setting)) = refused {
                // A status, so that tonic answers it as it is.
                let status = tonic::Status::resource_exhausted(format!(
                    "request bodies buffered on {whose} would exceed the limit of {limit} \
                     bytes (connections.{setting})"
                ));
                return Poll::Ready(Some(Err(Box::new(status))));
            }
            self.charged += n;
        }
        Poll::Ready(Some(Ok(frame)))
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate(limit: usize) -> Arc<ConnectionGate> {
        let limits = ConnectionLimits::default();
        ConnectionGate::new(
            "test",
            &limits,
            limit,
            BufferBudget::new(&limits),
            &ServiceMetrics::default(),
        )
    }

    #[tokio::test]
    async fn a_full_port_closes_the_oldest_half_open_connection() {
        let g = gate(2);
        let a = g.admit(()).unwrap();
        let b = g.admit(()).unwrap();
        b.connection().proven();
        // Full: the half-open `a` is evicted for `c`.
        let c = g.admit(()).unwrap();
        assert!(a.connection.0.evicted.load(Ordering::Relaxed));
        assert!(!b.connection.0.evicted.load(Ordering::Relaxed));
        // Full of connections in use: refused.
        c.connection().proven();
        assert!(g.admit(()).is_none());
        assert_eq!(g.refused.get(), 2);
        // Closing one makes room.
        drop(b);
        assert!(g.admit(()).is_some());
    }

    #[test]
    fn limits_are_checked() {
        assert!(ConnectionLimits::default().check().is_ok());
        let bad = ConnectionLimits {
            header_timeout_s: f64::NAN,
            ..ConnectionLimits::default()
        };
        assert!(bad.check().unwrap_err().contains("header_timeout_s"));
    }
}
