//! Runs the gRPC server and the REST facade over one core: binding, health, reflection,
//! limits, idle expiry, and graceful shutdown.

use super::auth::BearerAuth;
use super::clients::ClientToken;
use super::connections::{BufferBudget, ConnectionGate, ConnectionLimits};
use super::core::DecisionService;
use super::error::ServiceError;
use super::grpc::GrpcService;
use super::live_scene::{LiveScene, LiveSceneConfig, LiveSceneError};
use super::proto::decision_service_server::DecisionServiceServer;
use super::request_metrics::{RequestMetricsLayer, Transport};
use super::rest;
use super::settings::CoreConfig;
use super::tls::{ServerIdentity, TlsError, TlsSettings};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio::task::JoinHandle;
use tonic::codec::CompressionEncoding;
use tonic::service::interceptor::InterceptedService;
use tonic_health::ServingStatus;
use tonic_health::pb::health_server::{Health, HealthServer};
use tonic_health::server::HealthReporter;

/// How logs are written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum LogFormat {
    /// Human-readable lines.
    #[default]
    Text,
    /// One JSON object per line.
    Json,
}

/// Settings of `rowguard serve`, as the TOML file holds them. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ServeConfig {
    /// gRPC address, `HOST:PORT` (port 0 picks a free one).
    pub grpc_addr: String,
    /// REST address, `HOST:PORT`.
    pub http_addr: String,
    /// Log format.
    pub log_format: LogFormat,
    /// Largest request message or body, bytes.
    pub max_message_bytes: usize,
    /// How long shutdown waits for in-flight work, seconds.
    pub drain_timeout_s: f64,
    /// Threads of the async runtime that runs both transports (0: the default rule,
    /// [`ServeConfig::runtime_threads`]).
    pub runtime_threads: usize,
    /// Bounds on each port's connections (`[connections]`).
    pub connections: ConnectionLimits,
    /// The core's limits and deadlines.
    pub core: CoreConfig,
    /// The bearer token every call but health checks must carry (none: no
    /// authentication). Best set from a file or the environment, not a config file.
    #[serde(skip_serializing)]
    pub auth_token: Option<String>,
    /// Named clients, each with its own token (`[[clients]]`, or `--clients-file`): a
    /// session belongs to the client that opened it, and no other client sees it.
    pub clients: Vec<ClientToken>,
    /// Serve both transports over TLS with this certificate and key (none: plaintext).
    pub tls: Option<TlsSettings>,
    /// Serve one session's scene live over the Foxglove WebSocket protocol
    /// (`[foxglove]`, `--foxglove-addr`; docs/RECORDING.md "The scene").
    pub foxglove: LiveSceneConfig,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            grpc_addr: "0.0.0.0:50051".into(),
            http_addr: "0.0.0.0:8080".into(),
            log_format: LogFormat::Text,
            max_message_bytes: 8 * 1024 * 1024,
            drain_timeout_s: 10.0,
            runtime_threads: 0,
            connections: ConnectionLimits::default(),
            core: CoreConfig::default(),
            auth_token: None,
            clients: Vec::new(),
            tls: None,
            foxglove: LiveSceneConfig::default(),
        }
    }
}

/// Errors starting the server.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The configuration file could not be read or parsed.
    #[error("config file {path}: {reason}")]
    Config {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// An address could not be bound.
    #[error("binding {addr}: {source}")]
    Bind {
        /// The address.
        addr: String,
        /// What went wrong.
        source: std::io::Error,
    },
    /// The core could not be built.
    #[error(transparent)]
    Core(#[from] ServiceError),
    /// Reflection could not be built.
    #[error("reflection: {0}")]
    Reflection(String),
    /// The bearer token is unusable.
    #[error(transparent)]
    Auth(#[from] super::auth::AuthError),
    /// The TLS certificate or key is unusable.
    #[error(transparent)]
    Tls(#[from] TlsError),
    /// The live scene's WebSocket server could not start.
    #[error(transparent)]
    LiveScene(#[from] LiveSceneError),
}

impl ServeConfig {
    /// The async runtime's thread count: the setting, or by default one thread per four
    /// cores (at least one). The transports' work is a few tens of microseconds a message
    /// against hundreds for a decision, so the cores are left to the planning threads
    /// (`core.compute_threads`, one per core): on 2 cores, 1 + 2 busy threads instead of
    /// 2 + 2 (docs/PERFORMANCE.md, "Sizing the threads").
    pub fn runtime_threads(&self) -> usize {
        if self.runtime_threads > 0 {
            self.runtime_threads
        } else {
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
            (cores / 4).max(1)
        }
    }

    /// Reads a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, ServerError> {
        let text = std::fs::read_to_string(path).map_err(|e| ServerError::Config {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        toml::from_str(&text).map_err(|e| ServerError::Config {
            path: path.display().to_string(),
            reason: e.to_string(),
        })
    }
}

async fn set_health(health: &HealthReporter, serving: bool) {
    let status = if serving {
        ServingStatus::Serving
    } else {
        ServingStatus::NotServing
    };
    health
        .set_service_status("rowguard.v1.DecisionService", status)
        .await;
    health.set_service_status("", status).await;
}

/// Serves `app` on `listener` (plain TCP, or TLS with `tls`) until `stop` turns true,
/// each connection through `gate`, then drains the open ones (the caller bounds how
/// long). HTTP/1 request headers, and the wait for the next request on a kept-alive
/// connection, are bounded by the header timeout; HTTP/2 by the stream limit.
fn serve_rest(
    listener: TcpListener,
    tls: Option<tokio_rustls::TlsAcceptor>,
    app: axum::Router,
    gate: Arc<ConnectionGate>,
    limits: &ConnectionLimits,
    stop: watch::Receiver<bool>,
) -> JoinHandle<()> {
    use hyper_util::rt::{TokioExecutor, TokioIo, TokioTimer};
    let mut builder = hyper_util::server::conn::auto::Builder::new(TokioExecutor::new());
    builder
        .http1()
        .timer(TokioTimer::new())
        .header_read_timeout(limits.header_timeout());
    builder
        .http2()
        .timer(TokioTimer::new())
        .max_concurrent_streams(limits.max_concurrent_streams)
        .keep_alive_interval(Some(Duration::from_secs(20)))
        .keep_alive_timeout(Duration::from_secs(10));
    let mut incoming = guarded_incoming(listener, gate, stop);
    tokio::spawn(async move {
        let graceful = hyper_util::server::graceful::GracefulShutdown::new();
        while let Some(Ok(io)) = tokio_stream::StreamExt::next(&mut incoming).await {
            let connection = io.connection();
            let service =
                hyper_util::service::TowerToHyperService::new(tower::ServiceExt::map_request(
                    app.clone(),
                    move |mut req: axum::http::Request<hyper::body::Incoming>| {
                        req.extensions_mut().insert(connection.clone());
                        req
                    },
                ));
            match &tls {
                None => {
                    let served = builder
                        .serve_connection_with_upgrades(TokioIo::new(io), service)
                        .into_owned();
                    let served = graceful.watch(served);
                    tokio::spawn(async move {
                        let _ = served.await;
                    });
                }
                Some(acceptor) => {
                    let (acceptor, builder) = (acceptor.clone(), builder.clone());
                    let watcher = graceful.watcher();
                    tokio::spawn(async move {
                        let handshake = acceptor.accept(io);
                        let Ok(Ok(stream)) =
                            tokio::time::timeout(super::tls::HANDSHAKE_TIMEOUT, handshake).await
                        else {
                            return;
                        };
                        let served = builder
                            .serve_connection_with_upgrades(TokioIo::new(stream), service)
                            .into_owned();
                        let _ = watcher.watch(served).await;
                    });
                }
            }
        }
        graceful.shutdown().await;
    })
}

/// Resolves when the server stops (without holding the watch's lock across an await).
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

/// The descriptors the process may open, raised to the hard limit first (as Go and nginx
/// do); `None` where the limit cannot be read.
fn descriptor_limit() -> Option<u64> {
    // SAFETY: getrlimit and setrlimit only read and write the struct passed.
    unsafe {
        let mut limit = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) != 0 {
            return None;
        }
        if limit.rlim_cur < limit.rlim_max {
            let raised = libc::rlimit {
                rlim_cur: limit.rlim_max,
                ..limit
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &raised) == 0 {
                limit = raised;
            }
        }
        #[allow(clippy::unnecessary_cast)] // rlim_t is not u64 everywhere
        Some(limit.rlim_cur as u64)
    }
}

/// Connections each port may hold: the configured limit, lowered so that both ports at
/// their limit leave descriptors for files, sockets to the collector and the like.
fn connections_per_port(limits: &ConnectionLimits) -> usize {
    const RESERVED: u64 = 256;
    match descriptor_limit() {
        Some(fds) => {
            let fit = (fds.saturating_sub(RESERVED) / 2).max(1) as usize;
            if fit < limits.max_connections {
                tracing::warn!(
                    configured = limits.max_connections,
                    used = fit,
                    descriptors = fds,
                    "connections.max_connections lowered to fit the descriptor limit"
                );
            }
            fit.min(limits.max_connections)
        }
        None => limits.max_connections,
    }
}

/// A running server.
pub struct RunningServer {
    /// The gRPC address actually bound.
    pub grpc_addr: SocketAddr,
    /// The REST address actually bound.
    pub http_addr: SocketAddr,
    /// The live scene's WebSocket address, when it is served.
    pub foxglove_addr: Option<SocketAddr>,
    /// The core both layers share.
    pub core: Arc<DecisionService>,
    shutdown: watch::Sender<bool>,
    health: HealthReporter,
    tasks: Vec<JoinHandle<()>>,
    drain: Duration,
}

async fn bind(addr: &str) -> Result<TcpListener, ServerError> {
    TcpListener::bind(addr)
        .await
        .map_err(|source| ServerError::Bind {
            addr: addr.to_string(),
            source,
        })
}

/// Binds both addresses and starts serving.
pub async fn start(config: ServeConfig) -> Result<RunningServer, ServerError> {
    let identity = config.tls.as_ref().map(ServerIdentity::load).transpose()?;
    config
        .connections
        .check()
        .map_err(|e| ServerError::Core(ServiceError::InvalidArgument(e)))?;
    let per_port = connections_per_port(&config.connections);
    // A request whose body has been read may still run for the request timeout: no
    // connection counts as idle before that.
    let mut limits = config.connections.clone();
    limits.idle_timeout_s = limits
        .idle_timeout_s
        .max(config.core.request_timeout_s + limits.body_timeout_s);
    let auth = BearerAuth::for_clients(config.auth_token.as_deref(), &config.clients)?;
    let clients = config.clients.len() + usize::from(config.auth_token.is_some());
    let core = Arc::new(DecisionService::for_clients(
        config.core.clone(),
        clients.max(1),
    )?);
    core.metrics()
        .create_client_series(auth.client_names().iter().map(String::as_str));
    let live = LiveScene::start(&config.foxglove).await?.map(Arc::new);
    let foxglove_addr = live.as_ref().map(|l| l.addr());
    if let Some(live) = live {
        tracing::info!(addr = %live.addr(), "live scene (Foxglove WebSocket) serving");
        core.show_live(live);
    }
    let grpc_listener = bind(&config.grpc_addr).await?;
    let http_listener = bind(&config.http_addr).await?;
    let local = |l: &TcpListener, addr: &str| {
        l.local_addr().map_err(|source| ServerError::Bind {
            addr: addr.to_string(),
            source,
        })
    };
    let grpc_addr = local(&grpc_listener, &config.grpc_addr)?;
    let http_addr = local(&http_listener, &config.http_addr)?;
    let (shutdown, stop) = watch::channel(false);

    let (health, health_service) = tonic_health::server::health_reporter();
    // NOT_SERVING until the warm-up is done; then SERVING until shutdown.
    let warm = core.is_warm();
    set_health(&health, warm).await;
    let warm_task = (!warm).then(|| report_warm(core.clone(), health.clone(), stop.clone()));
    if auth.enabled() {
        tracing::info!(clients, "bearer-token authentication on");
    }
    let buffers = BufferBudget::new(&limits);
    let grpc_gate = ConnectionGate::new("grpc", &limits, per_port, buffers.clone(), core.metrics());
    let grpc = serve_grpc(
        &config,
        core.clone(),
        identity.as_ref(),
        auth.clone(),
        health_service,
        (grpc_listener, grpc_gate),
        stop.clone(),
    )?;
    let app = rest::router(
        core.clone(),
        config.max_message_bytes,
        auth,
        config.connections.body_timeout(),
    );
    let tls = identity.as_ref().map(|i| i.rest_acceptor()).transpose()?;
    let rest_gate = ConnectionGate::new("rest", &limits, per_port, buffers.clone(), core.metrics());
    let http = serve_rest(
        http_listener,
        tls,
        app,
        rest_gate,
        &config.connections,
        stop.clone(),
    );
    let period = Duration::from_secs_f64((config.core.idle_timeout_s / 4.0).clamp(0.05, 30.0));
    let trim = trim_heap(stop.clone());
    let expiry = expire_idle_sessions(core.clone(), period, stop);
    tracing::info!(%grpc_addr, %http_addr, "rowguard serving");
    Ok(RunningServer {
        grpc_addr,
        http_addr,
        foxglove_addr,
        core,
        shutdown,
        health,
        tasks: [grpc, http, expiry, trim]
            .into_iter()
            .chain(warm_task)
            .collect(),
        drain: Duration::from_secs_f64(config.drain_timeout_s.clamp(0.0, 3600.0)),
    })
}

/// Turns health SERVING once the core's warm-up is done (unless the server stops first).
fn report_warm(
    core: Arc<DecisionService>,
    health: HealthReporter,
    mut stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let started = std::time::Instant::now();
        while !core.is_warm() {
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
                _ = stop.wait_for(|s| *s) => return,
            }
        }
        set_health(&health, true).await;
        tracing::info!(
            seconds = started.elapsed().as_secs_f64(),
            "warm-up done: serving"
        );
    })
}

/// Serves gRPC on `listener`: health, reflection (v1 and v1alpha) and the decision
/// service, behind the bearer token and over TLS when `identity` is given.
fn serve_grpc(
    config: &ServeConfig,
    core: Arc<DecisionService>,
    identity: Option<&ServerIdentity>,
    auth: BearerAuth,
    health_service: HealthServer<impl Health>,
    (listener, gate): (TcpListener, Arc<ConnectionGate>),
    mut stop: watch::Receiver<bool>,
) -> Result<tokio::task::JoinHandle<()>, ServerError> {
    let reflection_builder = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(super::proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let reflection = reflection_builder()
        .build_v1()
        .map_err(|e| ServerError::Reflection(e.to_string()))?;
    // v1alpha as well, for the many tools (grpcurl before 1.9) that only speak it.
    let reflection_alpha = reflection_builder()
        .build_v1alpha()
        .map_err(|e| ServerError::Reflection(e.to_string()))?;
    // tonic checks the length a message declares before reading it: unknown fields
    // count, and nothing over the limit is buffered.
    let decisions = DecisionServiceServer::new(GrpcService::new(core.clone(), stop.clone()))
        .max_decoding_message_size(config.max_message_bytes)
        .max_encoding_message_size(config.max_message_bytes)
        .accept_compressed(CompressionEncoding::Gzip)
        .send_compressed(CompressionEncoding::Gzip);
    let decisions = InterceptedService::new(decisions, auth.clone());
    let reflection = InterceptedService::new(reflection, auth.clone());
    let reflection_alpha = InterceptedService::new(reflection_alpha, auth);
    let limits = &config.connections;
    let mut builder = tonic::transport::Server::builder()
        .http2_keepalive_interval(Some(Duration::from_secs(20)))
        .http2_keepalive_timeout(Some(Duration::from_secs(10)))
        .max_concurrent_streams(limits.max_concurrent_streams)
        // A unary call, its body included, within the request timeout and the body's;
        // a stream's response starts at once, so this does not end streams.
        .timeout(Duration::from_secs_f64(config.core.request_timeout_s) + limits.body_timeout())
        .tcp_nodelay(true);
    if let Some(identity) = identity {
        builder = builder
            .tls_config(identity.grpc_config())
            .map_err(|e| TlsError::Config(e.to_string()))?;
        tracing::info!("TLS on");
    }
    let incoming = guarded_incoming(listener, gate, stop.clone());
    let mut builder = builder
        .layer(RequestMetricsLayer::new(core.clone(), Transport::Grpc))
        .layer(tower::util::MapRequestLayer::new(
            super::connections::budget_grpc_request,
        ))
        .layer(tower::util::MapResponseLayer::new(
            super::codec::caller_response::<tonic::body::Body>,
        ));
    Ok(tokio::spawn(async move {
        let result = builder
            .add_service(health_service)
            .add_service(reflection)
            .add_service(reflection_alpha)
            .add_service(decisions)
            .serve_with_incoming_shutdown(incoming, async move {
                let _ = stop.wait_for(|s| *s).await;
            })
            .await;
        if let Err(e) = result {
            tracing::error!(error = %e, "gRPC server failed");
        }
    }))
}

/// A port's connections, each let in through `gate`, until the server stops (the one
/// accept loop of both ports).
fn guarded_incoming(
    listener: TcpListener,
    gate: Arc<ConnectionGate>,
    mut stop: watch::Receiver<bool>,
) -> impl tokio_stream::Stream<
    Item = std::io::Result<super::connections::GuardedIo<tokio::net::TcpStream>>,
> {
    let (tx, rx) = tokio::sync::mpsc::channel(64);
    tokio::spawn(async move {
        loop {
            let tcp = tokio::select! {
                accepted = listener.accept() => match accepted {
                    Ok((tcp, _)) => tcp,
                    Err(e) => {
                        tracing::warn!(error = %e, "accept failed");
                        tokio::time::sleep(Duration::from_millis(50)).await;
                        continue;
                    }
                },
                () = stopped(&mut stop) => break,
            };
            let _ = tcp.set_nodelay(true);
            if let Some(io) = gate.admit(tcp)
                && tx.send(Ok(io)).await.is_err()
            {
                break;
            }
        }
    });
    tokio_stream::wrappers::ReceiverStream::new(rx)
}

/// How often freed heap memory is handed back to the system.
const TRIM_PERIOD: Duration = Duration::from_secs(10);

/// Hands the heap's free pages back to the system every [`TRIM_PERIOD`] until the server
/// stops: glibc's allocator keeps what a burst of connections or heavy sessions freed
/// (measured: RSS stayed 2.1x its idle figure after the attacks of scripts/attack.py),
/// and a trim costs milliseconds on a blocking thread. Elsewhere it does nothing.
fn trim_heap(mut stop: watch::Receiver<bool>) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(TRIM_PERIOD);
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let _ = tokio::task::spawn_blocking(release_free_memory).await;
                }
                () = stopped(&mut stop) => break,
            }
        }
    })
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn release_free_memory() {
    // SAFETY: malloc_trim only walks the allocator's own free lists.
    unsafe {
        libc::malloc_trim(0);
    }
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn release_free_memory() {}

/// Closes idle sessions every `period` until the server stops.
fn expire_idle_sessions(
    core: Arc<DecisionService>,
    period: Duration,
    mut stop: watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(period);
        loop {
            tokio::select! {
                _ = tick.tick() => {
                    let n = core.expire_idle();
                    if n > 0 {
                        tracing::info!(expired = n, "closed idle sessions");
                    }
                }
                _ = stop.wait_for(|s| *s) => break,
            }
        }
    })
}

impl RunningServer {
    /// Shuts down gracefully: health turns NOT_SERVING, streams finish the frame in flight
    /// and close, in-flight requests complete (up to the drain timeout), listeners close.
    pub async fn shutdown(self) {
        self.health
            .set_not_serving::<DecisionServiceServer<GrpcService>>()
            .await;
        self.health
            .set_service_status("", ServingStatus::NotServing)
            .await;
        let _ = self.shutdown.send(true);
        let all = futures_join(self.tasks);
        if tokio::time::timeout(self.drain, all).await.is_err() {
            tracing::warn!("drain timeout reached; closing with work in flight");
        }
        self.core.stop_accepting();
        let core = self.core.clone();
        let _ = tokio::task::spawn_blocking(move || core.finish_recordings(Duration::from_secs(5)))
            .await;
        tracing::info!("rowguard stopped");
    }
}

async fn futures_join(tasks: Vec<JoinHandle<()>>) {
    for t in tasks {
        let _ = t.await;
    }
}

/// Resolves on SIGTERM or SIGINT.
pub async fn termination() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => tracing::info!("SIGINT received"),
        _ = term => tracing::info!("SIGTERM received"),
    }
}
