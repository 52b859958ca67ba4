//! Helpers shared by the service tests: a real server on loopback ports, clients, frames.

use rowguard::intersection::{Approach, Control, Route};
use rowguard::pipeline::PlannerKind;
use rowguard::service::CoreConfig;
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::service::{
    self, CreateSession, IntersectionContext, RunningServer, ServeConfig, SessionSettings,
};
use tonic::transport::Channel;

/// A server on ephemeral loopback ports.
pub async fn start(core: CoreConfig) -> RunningServer {
    start_with(ServeConfig {
        core,
        ..ServeConfig::default()
    })
    .await
}

/// A server with `config`, on ephemeral loopback ports.
pub async fn start_with(mut config: ServeConfig) -> RunningServer {
    // reqwest is built without a crypto provider of its own.
    rowguard::service::install_crypto_provider();
    // Each test pays QMDP's solve only for the contexts it uses.
    config.core.warm_up = false;
    config.grpc_addr = "127.0.0.1:0".into();
    config.http_addr = "127.0.0.1:0".into();
    service::start(config).await.expect("the server starts")
}

/// The gRPC client the tests use.
pub type Grpc = DecisionServiceClient<Channel>;

/// A gRPC client of `server`.
pub async fn grpc(server: &RunningServer) -> Grpc {
    DecisionServiceClient::connect(format!("http://{}", server.grpc_addr))
        .await
        .expect("connects")
}

/// The REST base URL of `server`.
pub fn rest(server: &RunningServer) -> String {
    format!("http://{}", server.http_addr)
}

/// An all-way-stop session from the south, going straight, that decides every frame
/// (backlog `queue`: the tests send frames at once and read each answer; backlog.rs tests
/// the default, `latest`).
pub fn create(planner: PlannerKind) -> CreateSession {
    CreateSession {
        session_id: None,
        planner,
        settings: SessionSettings {
            backlog: service::Backlog::Queue,
            ..SessionSettings::default()
        },
        context: IntersectionContext {
            control: Control::AllWayStop,
            ego_approach: Approach::South,
            ego_route: Route::Straight,
            ego_vehicle: Default::default(),
            junction: Default::default(),
        },
    }
}

/// The ego approaching from the south at time `t`, with one vehicle from the east.
pub fn frame(t: f64) -> pb::Frame {
    pb::Frame {
        timestamp_s: t,
        ego: Some(pb::EgoState {
            x: 1.75,
            y: -(30.0 - 2.0 * t).max(8.0),
            speed: 4.0,
            heading: std::f64::consts::FRAC_PI_2,
        }),
        objects: Some(pb::ObjectList {
            objects: vec![pb::TrackedObject {
                id: 7,
                object_class: pb::ObjectClass::Vehicle as i32,
                x: (25.0 - 2.0 * t).max(9.0),
                y: 1.75,
                vx: -4.0,
                vy: 0.0,
                heading: std::f64::consts::PI,
                covariance: vec![1.0, 0.0, 0.0, 0.04],
                turn_signal: pb::TurnSignal::Off as i32,
                ..Default::default()
            }],
            occluded_approaches: vec![],
            occluded_crosswalks: vec![],
            road_surface: pb::RoadSurface::Dry as i32,
        }),
        cameras: vec![],
        lidar: vec![],
        road_surface: pb::RoadSurface::Unspecified as i32,
    }
}

/// Opens a session over gRPC and returns its id.
pub async fn open(client: &mut DecisionServiceClient<Channel>, planner: PlannerKind) -> String {
    open_with(
        client,
        rowguard::service::grpc::create_session_to(&create(planner)),
    )
    .await
}

/// Decides `frame` in session `id` over gRPC: the decision, or the call's status.
pub async fn decide(
    client: &mut DecisionServiceClient<Channel>,
    id: &str,
    frame: pb::Frame,
) -> Result<pb::Decision, tonic::Status> {
    Ok(client
        .decide(pb::DecideRequest {
            session_id: id.to_string(),
            frame: Some(frame),
        })
        .await?
        .into_inner()
        .decision
        .expect("a decision"))
}

/// Opens the session `request` describes over gRPC and returns its id.
pub async fn open_with(
    client: &mut DecisionServiceClient<Channel>,
    request: pb::CreateSessionRequest,
) -> String {
    client
        .create_session(request)
        .await
        .expect("created")
        .into_inner()
        .session
        .expect("a session")
        .session_id
}

/// The frame count of session `id`, over gRPC.
pub async fn frames_of(
    c: &mut DecisionServiceClient<Channel>,
    id: &str,
) -> Result<u64, tonic::Status> {
    Ok(c.get_session(pb::GetSessionRequest {
        session_id: id.to_string(),
    })
    .await?
    .into_inner()
    .session
    .expect("a session")
    .frames)
}

/// POSTs `body` as JSON to `url` and reads the JSON answer as `T`.
pub async fn post_json<T: serde::de::DeserializeOwned>(
    http: &reqwest::Client,
    url: impl reqwest::IntoUrl,
    body: &(impl serde::Serialize + ?Sized),
) -> T {
    http.post(url)
        .json(body)
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

/// `GET url` as JSON.
pub async fn get_json(http: &reqwest::Client, url: String) -> serde_json::Value {
    http.get(url).send().await.unwrap().json().await.unwrap()
}

/// Opens a session over REST at `base` and returns its id.
pub async fn open_rest(http: &reqwest::Client, base: &str, planner: PlannerKind) -> String {
    open_rest_as(http, base, None, &create(planner)).await
}

/// Opens the session `request` describes over REST at `base`, with `token` if given, and
/// returns its id.
pub async fn open_rest_as(
    http: &reqwest::Client,
    base: &str,
    token: Option<&str>,
    request: &CreateSession,
) -> String {
    let mut post = http.post(format!("{base}/v1/sessions")).json(request);
    if let Some(t) = token {
        post = post.bearer_auth(t);
    }
    let info: serde_json::Value = post.send().await.unwrap().json().await.unwrap();
    info["session_id"]
        .as_str()
        .expect("a session id")
        .to_string()
}

/// A lidar batch of `points` points of x, y, z (12 bytes each) carrying `data`.
pub fn lidar_batch(points: u32, data: Vec<u8>) -> pb::LidarBatch {
    pb::LidarBatch {
        sensor_id: "top".into(),
        fields: ["x", "y", "z"]
            .iter()
            .enumerate()
            .map(|(k, n)| pb::PointField {
                name: n.to_string(),
                offset: 4 * k as u32,
                datatype: pb::PointFieldType::Float32 as i32,
            })
            .collect(),
        point_step: 12,
        point_count: points,
        data,
    }
}

/// A `rowguard serve` process started by a test.
pub struct Spawned {
    /// The process.
    pub child: std::process::Child,
    /// The gRPC address it logged.
    pub grpc: String,
    /// The REST address it logged.
    pub http: String,
    /// The rest of its log, collected until it exits.
    pub log: std::thread::JoinHandle<Vec<String>>,
    /// Its stdout, collected until it exits (with [`spawn_binary_capturing`]; else empty).
    pub stdout: std::thread::JoinHandle<String>,
}

/// The `serve` arguments of most tests: free loopback ports, no warm-up.
pub const FREE_PORTS: [&str; 6] = [
    "--grpc-addr",
    "127.0.0.1:0",
    "--http-addr",
    "127.0.0.1:0",
    "--warm-up",
    "false",
];

/// Starts the real binary as `rowguard serve ARGS` with `env` added (and no OTLP unless
/// `env` sets it), and reads the bound addresses from its log, text or JSON.
pub fn spawn_binary(args: &[&str], env: &[(&str, &str)]) -> Spawned {
    spawn(args, env, false)
}

/// As [`spawn_binary`], collecting what the binary prints to stdout.
pub fn spawn_binary_capturing(args: &[&str], env: &[(&str, &str)]) -> Spawned {
    spawn(args, env, true)
}

fn spawn(args: &[&str], env: &[(&str, &str)], capture_stdout: bool) -> Spawned {
    rowguard::service::install_crypto_provider();
    use std::io::{BufRead, BufReader};
    use std::process::{Command, Stdio};
    let mut command = Command::new(env!("CARGO_BIN_EXE_rowguard"));
    command
        .arg("serve")
        .args(args)
        .env_remove("OTEL_EXPORTER_OTLP_ENDPOINT")
        .stderr(Stdio::piped())
        .stdout(if capture_stdout {
            Stdio::piped()
        } else {
            Stdio::null()
        });
    for (k, v) in env {
        command.env(k, v);
    }
    let mut child = command.spawn().expect("the binary starts");
    let out = child.stdout.take();
    let stdout = std::thread::spawn(move || {
        let mut text = String::new();
        if let Some(mut out) = out {
            use std::io::Read;
            let _ = out.read_to_string(&mut text);
        }
        text
    });
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut log = Vec::new();
    let mut addresses = None;
    for line in lines.by_ref().map_while(Result::ok) {
        let serving = line.contains("rowguard serving");
        log.push(line.clone());
        if !serving {
            continue;
        }
        let field = |name: &str| match serde_json::from_str::<serde_json::Value>(&line) {
            Ok(json) => json["fields"][name].as_str().map(str::to_string),
            Err(_) => line
                .split_whitespace()
                .find_map(|w| w.strip_prefix(&format!("{name}=")).map(str::to_string)),
        };
        addresses = Some((field("grpc_addr"), field("http_addr")));
        break;
    }
    let (grpc, http) = addresses.expect("the serving line");
    let log = std::thread::spawn(move || {
        let mut log = log;
        log.extend(lines.map_while(Result::ok));
        log
    });
    Spawned {
        child,
        grpc: grpc.expect("the gRPC address is logged"),
        http: http.expect("the REST address is logged"),
        log,
        stdout,
    }
}

/// Sends SIGTERM to `child`.
pub fn terminate(child: &std::process::Child) {
    let status = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(status.success());
}

/// The series names of a `/metrics` exposition, and the value of each series.
pub struct Exposition {
    /// The text as scraped.
    pub text: String,
}

impl Exposition {
    /// Scrapes `base`/metrics.
    pub async fn scrape(base: &str) -> Self {
        let text = reqwest::get(format!("{base}/metrics"))
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        Exposition { text }
    }

    /// The series names.
    pub fn names(&self) -> std::collections::BTreeSet<String> {
        self.text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.is_empty())
            .map(|l| l.split(['{', ' ']).next().unwrap().to_string())
            .collect()
    }

    /// The value of the series whose line starts with `series` (name and labels).
    pub fn value(&self, series: &str) -> Option<f64> {
        self.text
            .lines()
            .find(|l| l.starts_with(series) && l[series.len()..].starts_with(' '))
            .and_then(|l| l.rsplit(' ').next()?.parse().ok())
    }

    /// The sum of the series named `name` that carry every one of `labels` (None: there
    /// is no such series). Families start with every known label set at zero, so a first
    /// match would often be one of those.
    pub fn sum(&self, name: &str, labels: &[&str]) -> Option<f64> {
        let values: Vec<f64> = self
            .text
            .lines()
            .filter(|l| {
                l.split(['{', ' ']).next() == Some(name) && labels.iter().all(|x| l.contains(x))
            })
            .filter_map(|l| l.rsplit(' ').next()?.parse().ok())
            .collect();
        (!values.is_empty()).then(|| values.iter().sum())
    }
}
