//! The `rowguard` command line: `validate` checks the planners on the reference problems;
//! `suite` runs the paper's scenario suite and writes its table, results and figures;
//! `serve` runs the decision service.

use anyhow::{Context, Result};
use clap::{Arg, ArgAction, ArgMatches, Parser, Subcommand};
use rowguard::eval::suite::{self, Column, PerceptionPath, ResearchReading, SuiteConfig};
use rowguard::eval::validate::{self, ValidateOptions};
use rowguard::eval::{figures, report};
use rowguard::intersection::Control;
use rowguard::pipeline::PlannerKind;
use rowguard::planners::Budget;
use rowguard::safety::SafetyLimits;
use rowguard::service::{self, LogFormat, ServeConfig};
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, SuiteSeed};
use std::path::PathBuf;
use std::process::ExitCode;

/// Prints a line to stdout; a closed pipe (`| head`) ends the output quietly instead of
/// panicking.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// Right-of-way decisions for unsignalised intersections.
#[derive(Parser, Debug)]
#[command(name = "rowguard", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run every planner on the reference problems (Tiger, RockSample) and compare the mean
    /// discounted return with published values; exits 1 if a judged case fails.
    Validate {
        /// CI-sized run: fewer episodes, smaller budgets, wider (stated) tolerances.
        #[arg(long)]
        quick: bool,
        /// Also write the report as JSON to this path.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
        /// Override the number of episodes of every case.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
        episodes: Option<u64>,
        /// Only run cases whose id (problem/planner) contains this text.
        #[arg(long, value_name = "TEXT")]
        only: Option<String>,
        /// Top-level seed of the run.
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024))]
        jobs: Option<u64>,
        /// Simulations (POMCP) or trials (DESPOT) per decision, for every case.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
        simulations: Option<u64>,
        /// Wall-clock seconds per decision for every case, as the C++ DESPOT's `-t`, in
        /// place of the trial budget (which `--simulations` restores as a cap). Such a run
        /// depends on the machine's speed: it is not the same twice.
        #[arg(long, value_name = "S", value_parser = seconds_per_move)]
        time_per_move: Option<std::time::Duration>,
        /// Search depth of POMCP and DESPOT, for every case (default 40 on Tiger, 90 on
        /// RockSample).
        #[arg(long, value_name = "D", value_parser = clap::value_parser!(u64).range(1..=100_000))]
        depth: Option<u64>,
        /// POMCP's UCB1 exploration constant `c`, for every POMCP case (default 110 on
        /// Tiger, 5 on RockSample).
        #[arg(long, value_name = "C", value_parser = exploration_constant)]
        pomcp_exploration: Option<f64>,
        /// The prior mean value POMCP gives the actions its rollout policy prefers, beside
        /// their 10 prior visits, for every POMCP case (default 0 on Tiger, 10 on
        /// RockSample; the C++ POMCP's `SmartTreeValue` is 1).
        #[arg(long, value_name = "V", value_parser = prior_value)]
        pomcp_prior_value: Option<f64>,
        /// Hide the progress bar.
        #[arg(long)]
        no_progress: bool,
    },
    /// Run the scenario suite (the paper's 60 by default) with every planner in closed loop
    /// and write table.md, results.json, steps.csv and the figures to the output folder.
    Suite(SuiteArgs),
    /// Serve decisions: gRPC (default :50051) and REST (default :8080) over one core.
    Serve(Box<ServeArgs>),
    /// Measure fusion (RQ1: position and velocity errors and NEES of camera-only,
    /// lidar-only and fused estimates) and interpretation (RQ2: arrival order, pedestrians,
    /// occlusion and route cues against the true state) on the synthetic sensors.
    FusionReport {
        /// `paper60` or any number.
        #[arg(long, default_value = "paper60")]
        seed: SuiteSeed,
        /// Number of scenarios (default: the suite's).
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000))]
        scenarios: Option<u64>,
        /// Also write the report as JSON to this path.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
    },
    /// Check a junction description (the `junction` of a session's context, as JSON):
    /// print each arm's geometry as the service reads it, and draw it with `--svg`.
    /// Exits 2, naming the field, if the description is refused.
    Junction {
        /// The description, a JSON file (`-`: standard input); default: the built-in
        /// junction.
        #[arg(value_name = "FILE")]
        file: Option<PathBuf>,
        /// Draw the junction (roads, box, crosswalks, stop lines, every path) to this SVG.
        #[arg(long, value_name = "PATH")]
        svg: Option<PathBuf>,
        /// The drawing's title.
        #[arg(long, default_value = "junction")]
        title: String,
    },
    /// Record one scenario of a suite as JSON lines: the session request, then one frame
    /// per decision interval (the world driven by the oracle), for clients to replay.
    Record {
        /// `paper60` or any number.
        #[arg(long, default_value = "paper60")]
        seed: SuiteSeed,
        /// Which scenario of the suite (from 0).
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u64).range(0..1_000_000))]
        scenario: u64,
        /// The planner the recorded session asks for.
        #[arg(long, default_value = "qmdp")]
        planner: PlannerKind,
        /// What the frames carry: `objects` (an upstream stack's object list) or `sensors`
        /// (camera boxes and lidar batches, for the service to fuse).
        #[arg(long, default_value = "objects", value_parser = ["objects", "sensors"])]
        perception: String,
        /// Output file.
        #[arg(long, value_name = "PATH")]
        out: PathBuf,
    },
    /// Re-run a recorded live session (`serve --record-dir`) through the same pipeline,
    /// in-process. With the recorded planner it reproduces every decision bit for bit or
    /// names the first frame that differs (exit 1); with `--planner` another planner it
    /// lists the frames where the two disagree.
    Replay {
        /// The session's recording: part 0 (`<session>-<ms>.mcap`); later parts beside
        /// it are read too.
        #[arg(value_name = "FILE.mcap")]
        file: PathBuf,
        /// Replay under this planner instead of the recorded one.
        #[arg(long)]
        planner: Option<PlannerKind>,
        /// Also write the report as JSON to this path.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
        /// Also draw the recorded scene of frames to PNG in this directory
        /// (`frame-<index>.png`).
        #[arg(long, value_name = "DIR")]
        png: Option<PathBuf>,
        /// The frames `--png` draws, by index (`3,17,40`; default every frame).
        #[arg(long, value_name = "LIST", value_delimiter = ',', requires = "png")]
        frames: Vec<u64>,
    },
    /// Decide a session's frames in-process, as a server would, without sockets: JSON
    /// lines in (the session request, then one frame per line, as `record` writes them),
    /// one decision per line out (the REST answer). Exits 2 naming the line it refused.
    Decide {
        /// The JSON lines (`-`: standard input).
        #[arg(value_name = "FILE.jsonl")]
        file: PathBuf,
        /// Write the decisions here (default: standard output).
        #[arg(long, value_name = "PATH")]
        out: Option<PathBuf>,
    },
}

/// Where `rowguard replay` draws pictures: the directory, and which frames.
struct Pictures {
    dir: Option<PathBuf>,
    frames: Vec<u64>,
}

fn run_replay(
    file: &std::path::Path,
    planner: Option<PlannerKind>,
    json: Option<PathBuf>,
    pictures: Pictures,
) -> Result<ExitCode> {
    use rowguard::service::recording::{Recording, draw_frames, replay};
    let recording = Recording::read(file)?;
    if let Some(dir) = &pictures.dir {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let written = draw_frames(&recording, &pictures.frames, dir)?;
        say!("{} picture(s) in {}", written.len(), dir.display());
    }
    let report = replay(&recording, planner)?;
    let header = recording.header();
    say!(
        "session {} ({} recorded, replayed with {}): {} frames, {} answers compared, {} identical bit for bit, {} with the same action",
        report.session_id,
        report.recorded_planner.name(),
        report.planner.name(),
        report.frames,
        report.compared,
        report.identical,
        report.same_action
    );
    say!(
        "seed {}, {} part(s)",
        header.settings.seed,
        recording.parts.len()
    );
    if report.truncated_parts > 0 {
        say!(
            "{} part(s) without their summary (still being written, or the server was killed): read up to their last whole chunk",
            report.truncated_parts
        );
    }
    if report.dropped > 0 {
        say!(
            "incomplete: the live writer dropped {} record(s)",
            report.dropped
        );
    }
    if !report.disagreements.is_empty() {
        let mut table = comfy_table::Table::new();
        table.load_style(comfy_table::presets::ASCII_MARKDOWN);
        table.set_header([
            "frame".to_string(),
            "t (s)".to_string(),
            format!("{} (recorded)", report.recorded_planner.name()),
            format!("{} (replayed)", report.planner.name()),
            "replayed reason".to_string(),
        ]);
        let shown =
            |a: Option<rowguard::pomdp::right_of_way::RowAction>, c: Option<f64>| match (a, c) {
                (Some(a), Some(c)) => format!("{} {c:.2}", a.label()),
                _ => "none sent".to_string(),
            };
        for d in &report.disagreements {
            table.add_row([
                d.frame_index.to_string(),
                format!("{:.2}", d.timestamp_s),
                shown(d.recorded_action, d.recorded_confidence),
                shown(Some(d.replayed_action), Some(d.replayed_confidence)),
                d.replayed_reason.clone(),
            ]);
        }
        say!("{table}");
    }
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if report.planner != report.recorded_planner {
        return Ok(ExitCode::SUCCESS);
    }
    match &report.first_difference {
        None if report.reproduced() => {
            say!("reproduced: every decision is the recorded one");
            Ok(ExitCode::SUCCESS)
        }
        None => {
            say!("not reproduced in full: the recording lacks answers or records (see above)");
            Ok(ExitCode::FAILURE)
        }
        Some(d) => {
            say!(
                "first difference: frame {} (t = {:.3} s): recorded {:?}, replayed {} {:.4}{}",
                d.frame_index,
                d.timestamp_s,
                d.recorded_action.map(|a| a.label()),
                d.replayed_action.label(),
                d.replayed_confidence,
                d.cause
                    .as_ref()
                    .map_or(String::new(), |c| format!(" ({c})"))
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

fn run_fusion_report(
    seed: SuiteSeed,
    count: Option<u64>,
    json: Option<PathBuf>,
) -> Result<ExitCode> {
    use rowguard::eval::fusion_report;
    let count = count.map_or(seed.default_count(), |n| n as usize);
    let list = scenarios::suite(&GeneratorConfig::default(), seed, count);
    let name = match seed {
        SuiteSeed::Paper60 => "paper60".to_string(),
        SuiteSeed::Number(n) => n.to_string(),
    };
    let report = fusion_report::run(&name, &list, &SuiteConfig::default());
    say!("{}", fusion_report::tables_markdown(&report));
    if let Some(path) = json {
        std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn run_junction(file: Option<PathBuf>, svg: Option<PathBuf>, title: &str) -> Result<ExitCode> {
    use rowguard::intersection::{JunctionSpec, Layout, Route, junction_svg};
    use std::io::Read;
    let text = match &file {
        None => "{}".to_string(),
        Some(p) if p.as_os_str() == "-" => {
            let mut s = String::new();
            std::io::stdin().read_to_string(&mut s)?;
            s
        }
        Some(p) => {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?
        }
    };
    let spec: JunctionSpec = match serde_json::from_str(&text) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("junction: {e}");
            return Ok(ExitCode::from(2));
        }
    };
    let layout = match Layout::new(&spec) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("junction.{e}");
            return Ok(ExitCode::from(2));
        }
    };
    say!("{layout}");
    say!(
        "| arm | heading | lanes in × width | lanes out × width | box edge | crosswalk | stop line | sign | routes |"
    );
    say!("|---|---|---|---|---|---|---|---|---|");
    for arm in layout.arms() {
        let routes: Vec<String> = Route::ALL
            .iter()
            .filter(|r| layout.has_route(arm.approach, **r))
            .map(|r| format!("{r:?}").to_lowercase())
            .collect();
        say!(
            "| {:?} | {:.1}° | {} × {} m | {} × {} m | {:.2} m | {} | {:.2} m | {} | {} |",
            arm.approach,
            arm.out.1.atan2(arm.out.0).to_degrees().rem_euclid(360.0),
            arm.lanes_in,
            arm.lane_width_in,
            arm.lanes_out,
            arm.lane_width_out,
            arm.box_edge,
            arm.crosswalk
                .map_or("none".to_string(), |(a, b)| format!("{a:.2}–{b:.2} m")),
            arm.stop_line,
            arm.control
                .map_or("the rule set's".to_string(), |c| format!("{c:?}")
                    .to_lowercase()),
            routes.join(", ")
        );
    }
    if let Some(path) = svg {
        std::fs::write(&path, junction_svg(&layout, title))
            .with_context(|| format!("writing {}", path.display()))?;
        say!("drawn to {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn run_record(
    seed: SuiteSeed,
    index: usize,
    planner: PlannerKind,
    perception: &str,
    out: &std::path::Path,
) -> Result<ExitCode> {
    use rowguard::eval::ClosedLoop;
    let count = seed.default_count().max(index + 1);
    let list = scenarios::suite(&GeneratorConfig::default(), seed, count);
    let scenario = &list[index];
    let config = SuiteConfig {
        perception_path: perception.parse().map_err(anyhow::Error::msg)?,
        ..SuiteConfig::default()
    };
    let mut lines = vec![serde_json::to_string(&ClosedLoop::session_request(
        scenario, planner,
    ))?];
    for frame in ClosedLoop::oracle_frames(scenario, &config) {
        lines.push(serde_json::to_string(&frame)?);
    }
    std::fs::write(out, lines.join("\n") + "\n")
        .with_context(|| format!("writing {}", out.display()))?;
    say!(
        "{} frames of scenario {index} ({}) written to {}",
        lines.len() - 1,
        scenario.describe(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `rowguard decide`: the frames of a JSON-lines session through an in-process core (no
/// warm-up, no frame-rate limit: the frames come as fast as they are read).
fn run_decide(file: &std::path::Path, out: Option<&std::path::Path>) -> Result<ExitCode> {
    use rowguard::sensors::Frame;
    use rowguard::service::{Caller, CoreConfig, CreateSession, DecisionService};
    let text = if file == std::path::Path::new("-") {
        std::io::read_to_string(std::io::stdin()).context("reading standard input")?
    } else {
        std::fs::read_to_string(file).with_context(|| format!("reading {}", file.display()))?
    };
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, first) = lines
        .next()
        .context("the file is empty: its first line is the session request")?;
    let request: CreateSession =
        serde_json::from_str(first).context("line 1: not a session request")?;
    let core = DecisionService::new(CoreConfig {
        warm_up: false,
        frame_rate_hz: 0.0,
        ..CoreConfig::default()
    })?;
    let caller = Caller::anonymous();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let decisions = runtime.block_on(async {
        let session = core.create_session(&caller, request).await?;
        let mut decisions = Vec::new();
        for (n, line) in lines {
            let frame: Frame = serde_json::from_str(line)
                .with_context(|| format!("line {}: not a frame", n + 1))?;
            let d = core
                .decide(&caller, &session.session_id, frame)
                .await
                .with_context(|| format!("line {}: the frame was refused", n + 1))?;
            decisions.push(serde_json::to_string(&d)?);
        }
        anyhow::Ok(decisions)
    })?;
    let body = decisions.join("\n") + "\n";
    match out {
        Some(path) => {
            std::fs::write(path, body).with_context(|| format!("writing {}", path.display()))?
        }
        None => say!("{}", body.trim_end()),
    }
    Ok(ExitCode::SUCCESS)
}

/// Flags of `serve`; each also reads `ROWGUARD_<NAME>` and overrides the `--config` file.
#[derive(clap::Args, Debug)]
struct ServeArgs {
    /// TOML file with any of the settings (see docs/API.md).
    #[arg(long, env = "ROWGUARD_CONFIG", value_name = "PATH")]
    config: Option<PathBuf>,
    /// gRPC address, HOST:PORT (port 0: a free port).
    #[arg(long, env = "ROWGUARD_GRPC_ADDR", value_name = "HOST:PORT")]
    grpc_addr: Option<String>,
    /// REST address, HOST:PORT (port 0: a free port).
    #[arg(long, env = "ROWGUARD_HTTP_ADDR", value_name = "HOST:PORT")]
    http_addr: Option<String>,
    /// Log format.
    #[arg(long, env = "ROWGUARD_LOG_FORMAT", value_enum)]
    log_format: Option<LogFormat>,
    /// Most open sessions.
    #[arg(long, env = "ROWGUARD_MAX_SESSIONS", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    max_sessions: Option<u64>,
    /// Idle sessions are closed after this many seconds.
    #[arg(long, env = "ROWGUARD_IDLE_TIMEOUT_S")]
    idle_timeout_s: Option<f64>,
    /// Default time allowed per frame, milliseconds.
    #[arg(long, env = "ROWGUARD_DEADLINE_MS")]
    deadline_ms: Option<f64>,
    /// Planning threads (0: one per core).
    #[arg(long, env = "ROWGUARD_COMPUTE_THREADS", value_parser = clap::value_parser!(u64).range(0..=1024))]
    compute_threads: Option<u64>,
    /// Largest request message, bytes.
    #[arg(long, env = "ROWGUARD_MAX_MESSAGE_BYTES", value_parser = clap::value_parser!(u64).range(1024..=1_073_741_824))]
    max_message_bytes: Option<u64>,
    /// Most frames a second per session, over all its streams and calls (0: no limit).
    #[arg(long, env = "ROWGUARD_FRAME_RATE_HZ")]
    frame_rate_hz: Option<f64>,
    /// Frames a session may send at once above the rate.
    #[arg(long, env = "ROWGUARD_FRAME_BURST", value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    frame_burst: Option<u32>,
    /// Longest a request may take inside the service, seconds.
    #[arg(long, env = "ROWGUARD_REQUEST_TIMEOUT_S")]
    request_timeout_s: Option<f64>,
    /// Seconds shutdown waits for in-flight work.
    #[arg(long, env = "ROWGUARD_DRAIN_TIMEOUT_S")]
    drain_timeout_s: Option<f64>,
    /// A client's new sessions are refused while its recent frames take more than this
    /// share of their deadline (0: never).
    #[arg(long, env = "ROWGUARD_ADMIT_BELOW")]
    admit_below: Option<f64>,
    /// Threads of the async runtime serving both transports (0: one per four cores, at
    /// least one).
    #[arg(long, env = "ROWGUARD_RUNTIME_THREADS", value_parser = clap::value_parser!(u64).range(0..=1024))]
    runtime_threads: Option<u64>,
    /// Solve QMDP for every context before reporting ready (`true` or `false`).
    #[arg(long, env = "ROWGUARD_WARM_UP", value_name = "BOOL")]
    warm_up: Option<bool>,
    /// File holding the bearer token every call but health checks must carry (its first
    /// line). `ROWGUARD_AUTH_TOKEN` gives the token itself.
    #[arg(long, env = "ROWGUARD_AUTH_TOKEN_FILE", value_name = "PATH")]
    auth_token_file: Option<PathBuf>,
    /// File of named clients, one `name:token` per line (`name:token admin` for the one
    /// that may list every session): each session belongs to the client that opened it.
    #[arg(long, env = "ROWGUARD_CLIENTS_FILE", value_name = "PATH")]
    clients_file: Option<PathBuf>,
    /// Record sessions that ask for it (`settings.record`) to MCAP files in this
    /// directory (docs/RECORDING.md; limits in `[core.recording]`).
    #[arg(long, env = "ROWGUARD_RECORD_DIR", value_name = "DIR")]
    record_dir: Option<PathBuf>,
    /// Serve one session's scene live over the Foxglove WebSocket protocol at this
    /// `HOST:PORT` (open it in Foxglove: "Open connection", `ws://HOST:PORT`).
    #[arg(long, env = "ROWGUARD_FOXGLOVE_ADDR", value_name = "HOST:PORT")]
    foxglove_addr: Option<String>,
    /// The session the live scene follows (default: the newest session opened).
    #[arg(
        long,
        env = "ROWGUARD_FOXGLOVE_SESSION",
        value_name = "ID",
        requires = "foxglove_addr"
    )]
    foxglove_session: Option<String>,
    /// PEM certificate chain: serve gRPC and REST over TLS (with `--tls-key`).
    #[arg(
        long,
        env = "ROWGUARD_TLS_CERT",
        value_name = "PATH",
        requires = "tls_key"
    )]
    tls_cert: Option<PathBuf>,
    /// PEM private key of `--tls-cert`.
    #[arg(
        long,
        env = "ROWGUARD_TLS_KEY",
        value_name = "PATH",
        requires = "tls_cert"
    )]
    tls_key: Option<PathBuf>,
}

fn positive(name: &str, v: f64) -> Result<f64> {
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        anyhow::bail!("{name} must be a finite positive number, got {v}")
    }
}

fn serve_config(args: ServeArgs) -> Result<ServeConfig> {
    let mut c = match &args.config {
        Some(path) => ServeConfig::from_file(path)?,
        None => ServeConfig::default(),
    };
    if let Some(v) = args.grpc_addr {
        c.grpc_addr = v;
    }
    if let Some(v) = args.http_addr {
        c.http_addr = v;
    }
    if let Some(v) = args.log_format {
        c.log_format = v;
    }
    if let Some(v) = args.max_sessions {
        c.core.max_sessions = v as usize;
    }
    if let Some(v) = args.idle_timeout_s {
        c.core.idle_timeout_s = positive("--idle-timeout-s", v)?;
    }
    if let Some(v) = args.deadline_ms {
        c.core.deadline_ms = positive("--deadline-ms", v)?;
    }
    if let Some(v) = args.compute_threads {
        c.core.compute_threads = v as usize;
    }
    if let Some(v) = args.max_message_bytes {
        c.max_message_bytes = v as usize;
    }
    if let Some(v) = args.warm_up {
        c.core.warm_up = v;
    }
    if let Some(v) = args.frame_rate_hz {
        c.core.frame_rate_hz = v;
    }
    if let Some(v) = args.frame_burst {
        c.core.frame_burst = v;
    }
    if let Some(v) = args.request_timeout_s {
        c.core.request_timeout_s = v;
    }
    if let Some(v) = args.drain_timeout_s {
        c.drain_timeout_s = positive("--drain-timeout-s", v)?;
    }
    if let Some(v) = args.runtime_threads {
        c.runtime_threads = v as usize;
    }
    if let Some(v) = args.admit_below {
        c.core.admit_below = v;
    }
    if let Some(dir) = args.record_dir {
        c.core.recording.dir = Some(dir);
    }
    if let Some(addr) = args.foxglove_addr {
        c.foxglove.addr = Some(addr);
    }
    if let Some(id) = args.foxglove_session {
        c.foxglove.session = Some(id);
    }
    if let (Some(cert), Some(key)) = (args.tls_cert, args.tls_key) {
        c.tls = Some(rowguard::service::TlsSettings { cert, key });
    }
    let file = args.auth_token_file.as_deref();
    if let Some(token) = rowguard::service::token_from(file).with_context(|| {
        format!(
            "reading the token file {}",
            file.unwrap_or(std::path::Path::new("")).display()
        )
    })? {
        c.auth_token = Some(token);
    }
    if let Some(path) = &args.clients_file {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the clients file {}", path.display()))?;
        let clients = rowguard::service::parse_clients(&text)
            .with_context(|| format!("the clients file {}", path.display()))?;
        c.clients.extend(clients);
    }
    positive("idle_timeout_s", c.core.idle_timeout_s)?;
    positive("deadline_ms", c.core.deadline_ms)?;
    anyhow::ensure!(
        c.core.admit_below.is_finite() && (0.0..=2.0).contains(&c.core.admit_below),
        "core.admit_below: {} is not a share in [0, 2] (0: never refuse)",
        c.core.admit_below
    );
    positive("staleness_s", c.core.staleness_s)?;
    Ok(c)
}

fn run_serve(args: ServeArgs) -> Result<ExitCode> {
    let config = serve_config(args)?;
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(config.runtime_threads())
        .enable_all()
        .build()
        .context("starting the Tokio runtime")?;
    runtime.block_on(async move {
        let telemetry = service::init_telemetry(config.log_format)?;
        if !telemetry.sinks().is_empty() {
            tracing::info!(sinks = ?telemetry.sinks(), "exporting traces");
        }
        let server = service::start(config).await?;
        service::termination().await;
        server.shutdown().await;
        // The exporter's shutdown blocks; keep it off the reactor.
        tokio::task::spawn_blocking(move || telemetry.shutdown())
            .await
            .context("flushing traces")?;
        Ok(ExitCode::SUCCESS)
    })
}

/// Where the suite's observations come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Perception {
    /// Synthetic camera boxes and lidar through fusion, tracking and perception, as the
    /// service runs them.
    Sensors,
    /// The noise model applied to the true state (the paper's noise).
    Ideal,
    /// A synthetic upstream stack's object lists through the perception stage.
    Objects,
}

/// The research readings `rowguard suite` can switch on, one flag each, named by
/// [`ResearchReading::ALL`] so that the library's list is the only one.
#[derive(Debug, Clone, Default)]
struct ResearchFlags(Vec<ResearchReading>);

impl clap::FromArgMatches for ResearchFlags {
    fn from_arg_matches(matches: &ArgMatches) -> Result<Self, clap::Error> {
        Ok(ResearchFlags(
            ResearchReading::ALL
                .into_iter()
                .filter(|r| matches.get_flag(r.long_name()))
                .collect(),
        ))
    }

    fn update_from_arg_matches(&mut self, matches: &ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(matches)?;
        Ok(())
    }
}

impl clap::Args for ResearchFlags {
    fn augment_args(command: clap::Command) -> clap::Command {
        ResearchReading::ALL
            .into_iter()
            .fold(command, |command, reading| {
                command.arg(
                    Arg::new(reading.long_name())
                        .long(reading.long_name())
                        .action(ArgAction::SetTrue)
                        .help(reading.help()),
                )
            })
    }

    fn augment_args_for_update(command: clap::Command) -> clap::Command {
        Self::augment_args(command)
    }
}

#[derive(clap::Args, Debug)]
struct SuiteArgs {
    /// `paper60` for the paper's fixed suite, or any number for a fresh one.
    #[arg(long, default_value = "paper60")]
    seed: SuiteSeed,
    /// Number of scenarios (default 60); the adversarial third comes first.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    scenarios: Option<u64>,
    /// Comma-separated columns: fsm, qmdp, pomcp, despot, and oracle (the oracle's own
    /// labels driving the ego: the perfect-information reference).
    #[arg(long, value_delimiter = ',', default_value = "fsm,qmdp,pomcp,despot")]
    planners: Vec<Column>,
    /// Output folder.
    #[arg(long, default_value = "out/suite")]
    out: PathBuf,
    /// Perception path.
    #[arg(long, value_enum, default_value_t = Perception::Sensors)]
    perception: Perception,
    /// POMCP simulations per decision (paper: 150).
    #[arg(long, default_value_t = 150, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    pomcp_simulations: u64,
    /// POMCP search depth (paper: 6).
    #[arg(long, default_value_t = 6, value_parser = clap::value_parser!(u64).range(1..=200))]
    pomcp_depth: u64,
    /// POMCP UCB exploration constant (`[0, 1e6]`).
    #[arg(long, default_value_t = 8.0, value_parser = exploration_constant)]
    pomcp_exploration: f64,
    /// DESPOT scenarios K (paper: 32).
    #[arg(long, default_value_t = 32, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    despot_scenarios: u64,
    /// DESPOT search depth D (paper: 4).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..=200))]
    despot_depth: u64,
    /// DESPOT trials per decision (the paper gives none; a budget keeps runs deterministic).
    #[arg(long, default_value_t = 100, value_parser = clap::value_parser!(u64).range(1..=10_000_000))]
    despot_trials: u64,
    /// Particles of the belief filter.
    #[arg(long, default_value_t = 500, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    particles: u64,
    /// Frames (and decisions) a second: 1 (the paper's decision step), 2, 5 or 10 (the
    /// simulator's rate). The per-step scores count one decision a second at any rate.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=10))]
    frame_rate: u64,
    /// One rule set for every scenario instead of the paper's mix (40 % all-way stop, else
    /// uncontrolled): uncontrolled, all_way_stop, right_before_left, priority_north_south
    /// or priority_east_west. The scenarios are otherwise the same.
    #[arg(long, value_name = "RULE_SET", value_parser = parse_rule_set)]
    rule_set: Option<Control>,
    /// Which mix: `paper` (the paper's junction and scenario mix), `varied` (each
    /// scenario at a junction of its own: 3 or 4 arms at 60–120°, lanes 2.75–3.75 m, stop
    /// lines 5–12 m, a fifth under left-hand traffic, every rule set, 2–10 Hz frames,
    /// vehicles 4–12 m long) or `stress` (varied, with drivers and pedestrians who are not
    /// the model; 1000 scenarios by default); docs/SCENARIOS.md. Both ignore `--frame-rate`.
    #[arg(long, value_enum, default_value_t = SuiteKind::Paper)]
    suite: SuiteKind,
    /// Worker threads (default: all cores).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024))]
    jobs: Option<u64>,
    /// Hide the progress bar.
    #[arg(long)]
    no_progress: bool,
    /// Run without the safety check under the planners and the oracle (research only:
    /// what the check changes; docs/SAFETY.md).
    #[arg(long)]
    no_safety: bool,
    #[command(flatten)]
    research: ResearchFlags,
    /// Research: one number of the safety check set away from its default, as NAME=VALUE
    /// (repeatable; the names and ranges are docs/SAFETY.md's, e.g. `--safety
    /// exit_margin_s=1.5`). Recorded in results.json's config.
    #[arg(long = "safety", value_name = "NAME=VALUE", value_parser = safety_setting)]
    safety: Vec<(String, f64)>,
    /// Skip the figures.
    #[arg(long)]
    no_figures: bool,
}

/// A rule set's name on the command line, as the API spells it.
/// The scenario mix of a suite.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum SuiteKind {
    /// The paper's.
    Paper,
    /// Junctions, rule sets, frame rates and vehicles drawn per scenario.
    Varied,
    /// The varied suite with drivers and pedestrians who are not the model (1000
    /// scenarios by default; docs/SCENARIOS.md).
    Stress,
}

fn parse_rule_set(name: &str) -> Result<Control, String> {
    serde_json::from_value(serde_json::Value::String(name.to_string())).map_err(|_| {
        format!(
            "unknown rule set {name:?}: one of uncontrolled, all_way_stop, right_before_left, \
             priority_north_south, priority_east_west"
        )
    })
}

/// `--time-per-move`: a finite number of seconds in (0, 3600].
fn seconds_per_move(text: &str) -> Result<std::time::Duration, String> {
    match text.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s <= 3600.0 => {
            Ok(std::time::Duration::from_secs_f64(s))
        }
        Ok(s) => Err(format!("{s} s is not in (0, 3600]")),
        Err(e) => Err(format!("{text:?} is not a number of seconds: {e}")),
    }
}

/// A finite number in `[lo, hi]`, for the command line's real-valued settings.
fn number_in(text: &str, lo: f64, hi: f64) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(x) if x.is_finite() && (lo..=hi).contains(&x) => Ok(x),
        Ok(x) => Err(format!("{x} is not in [{lo}, {hi}]")),
        Err(e) => Err(format!("{text:?} is not a number: {e}")),
    }
}

/// `--safety NAME=VALUE`: a safety limit by name, checked against its range.
fn safety_setting(text: &str) -> Result<(String, f64), String> {
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("{text:?} is not NAME=VALUE"))?;
    let value: f64 = value
        .parse()
        .map_err(|e| format!("{value:?} is not a number: {e}"))?;
    SafetyLimits::default()
        .set(name, value)
        .map_err(|e| e.to_string())?;
    Ok((name.to_string(), value))
}

/// `--pomcp-exploration`: UCB1's constant, in `[0, 1e6]`.
fn exploration_constant(text: &str) -> Result<f64, String> {
    number_in(text, 0.0, 1e6)
}

/// `--pomcp-prior-value`: the prior value of preferred actions, in `[-1e6, 1e6]`.
fn prior_value(text: &str) -> Result<f64, String> {
    number_in(text, -1e6, 1e6)
}

fn run_suite(args: SuiteArgs) -> Result<ExitCode> {
    let mut planners = args.planners.clone();
    planners.sort();
    planners.dedup();
    let count = args.scenarios.map_or(
        match args.suite {
            SuiteKind::Stress => 1000,
            _ => args.seed.default_count(),
        },
        |n| n as usize,
    );
    let generator = GeneratorConfig {
        rule_set: args.rule_set,
        ..GeneratorConfig::default()
    };
    let list = match args.suite {
        SuiteKind::Paper => scenarios::suite(&generator, args.seed, count),
        SuiteKind::Varied => rowguard::sim::varied::varied_suite(&generator, args.seed, count),
        SuiteKind::Stress => rowguard::sim::stress::stress_suite(&generator, args.seed, count),
    };
    let mut config = SuiteConfig {
        perception_path: match args.perception {
            Perception::Sensors => PerceptionPath::Sensors,
            Perception::Ideal => PerceptionPath::Ideal,
            Perception::Objects => PerceptionPath::Objects,
        },
        ..SuiteConfig::default()
    };
    config.session.planners.pomcp.budget = Budget::simulations(args.pomcp_simulations);
    config.session.planners.pomcp.max_depth = args.pomcp_depth as usize;
    config.session.planners.pomcp.exploration = args.pomcp_exploration;
    config.session.planners.despot.scenarios = args.despot_scenarios as usize;
    config.session.planners.despot.max_depth = args.despot_depth as usize;
    config.session.planners.despot.budget = Budget::simulations(args.despot_trials);
    config.session.filter.particles = args.particles as usize;
    config.session.safety.enabled = !args.no_safety;
    for reading in &args.research.0 {
        reading.enable(&mut config);
    }
    for (name, value) in &args.safety {
        config
            .session
            .safety
            .set(name, *value)
            .with_context(|| format!("--safety {name}={value}"))?;
    }
    config.sim = config
        .sim
        .at_frame_rate(args.frame_rate)
        .context("--frame-rate")?;
    if args.suite != SuiteKind::Paper {
        config.sim.time_cap = rowguard::sim::DEADLOCK_TIME_CAP_S;
    }
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    let bar = if args.no_progress {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new((list.len() * planners.len()) as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "suite [{bar:40}] {pos}/{len} scenario runs {elapsed} (eta {eta})",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    let started = std::time::Instant::now();
    let run = suite::run_suite(
        &args.seed.to_string(),
        list,
        &planners,
        &config,
        jobs,
        &|| bar.inc(1),
    )?;
    bar.finish_and_clear();
    let elapsed = started.elapsed();
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let summary = report::summarise(&run);
    let table =
        report::table_document(&summary) + &rowguard::eval::safety_report::safety_markdown(&run);
    let write = |name: &str, text: String| {
        let path = args.out.join(name);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))
    };
    write("table.md", table.clone())?;
    write("results.json", serde_json::to_string_pretty(&summary)?)?;
    let steps = args.out.join("steps.csv");
    report::write_steps_csv(&run, &steps)
        .with_context(|| format!("writing {}", steps.display()))?;
    say!("{table}");
    if !args.no_figures {
        let written = figures::write_all(&run, &summary, &args.out)?;
        if let Some(why) = written.png_skipped {
            eprintln!("warning: PNG figures skipped: {why}");
        }
    }
    say!(
        "{} scenarios x {} planners in {:.1} s; outputs in {}",
        run.scenarios.len(),
        planners.len(),
        elapsed.as_secs_f64(),
        args.out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Suite(args) => run_suite(args),
        Command::Serve(args) => run_serve(*args),
        Command::FusionReport {
            seed,
            scenarios,
            json,
        } => run_fusion_report(seed, scenarios, json),
        Command::Junction { file, svg, title } => run_junction(file, svg, &title),
        Command::Record {
            seed,
            scenario,
            planner,
            perception,
            out,
        } => run_record(seed, scenario as usize, planner, &perception, &out),
        Command::Replay {
            file,
            planner,
            json,
            png,
            frames,
        } => run_replay(&file, planner, json, Pictures { dir: png, frames }),
        Command::Decide { file, out } => run_decide(&file, out.as_deref()),
        Command::Validate {
            quick,
            json,
            episodes,
            only,
            seed,
            jobs,
            simulations,
            time_per_move,
            depth,
            pomcp_exploration,
            pomcp_prior_value,
            no_progress,
        } => {
            let mut options = ValidateOptions {
                quick,
                episodes: episodes.map(|n| n as usize),
                filter: only,
                seed,
                simulations,
                time_per_move,
                depth: depth.map(|d| d as usize),
                exploration: pomcp_exploration,
                prior_value: pomcp_prior_value,
                ..ValidateOptions::default()
            };
            if let Some(j) = jobs {
                options.jobs = j as usize;
            }
            let report = validate::run(&options, !no_progress)?;
            say!("{}", report.table());
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&report)?;
                std::fs::write(&path, text)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            if report.passed() {
                say!("all judged cases pass");
                Ok(ExitCode::SUCCESS)
            } else {
                let failed: Vec<&str> = report
                    .results
                    .iter()
                    .filter(|r| r.passed == Some(false))
                    .map(|r| r.id.as_str())
                    .collect();
                say!("failed: {}", failed.join(", "));
                Ok(ExitCode::FAILURE)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `--safety NAME=VALUE` sets that limit and no other; an unknown name, a value out of
    /// its range, a NaN or a missing `=` is refused at parse time, naming the problem.
    #[test]
    fn a_safety_setting_parses_to_its_limit_or_is_refused() {
        let parse = |flags: &[&str]| {
            let mut line = vec!["rowguard", "suite"];
            line.extend_from_slice(flags);
            Cli::try_parse_from(line).map(|cli| match cli.command {
                Command::Suite(args) => args.safety,
                other => panic!("not a suite command: {other:?}"),
            })
        };
        assert_eq!(
            parse(&["--safety", "exit_margin_s=1.5", "--safety", "patience_s=5"]).unwrap(),
            vec![
                ("exit_margin_s".to_string(), 1.5),
                ("patience_s".to_string(), 5.0)
            ]
        );
        assert!(parse(&[]).unwrap().is_empty());
        for (bad, says) in [
            ("exit_margin=1.5", "no safety limit is named"),
            ("exit_margin_s=11", "safety.exit_margin_s: 11"),
            ("exit_margin_s=NaN", "safety.exit_margin_s: NaN"),
            ("exit_margin_s=inf", "safety.exit_margin_s: inf"),
            ("exit_margin_s", "is not NAME=VALUE"),
            ("exit_margin_s=soon", "is not a number"),
        ] {
            let err = parse(&["--safety", bad]).expect_err(bad).to_string();
            assert!(err.contains(says), "{bad}: {err}");
        }
    }

    /// Each research flag, alone and together, parses to exactly its readings, and a
    /// suite run without one has none.
    #[test]
    fn each_research_flag_parses_to_its_reading() {
        let parse = |flags: &[&str]| {
            let mut line = vec!["rowguard", "suite"];
            line.extend_from_slice(flags);
            match Cli::try_parse_from(line).expect("the flags parse").command {
                Command::Suite(args) => args.research.0,
                other => panic!("not a suite command: {other:?}"),
            }
        };
        assert!(parse(&[]).is_empty());
        for reading in ResearchReading::ALL {
            assert_eq!(parse(&[reading.flag()]), vec![reading]);
        }
        let every: Vec<&str> = ResearchReading::ALL.iter().map(|r| r.flag()).collect();
        assert_eq!(parse(&every), ResearchReading::ALL.to_vec());
        assert!(Cli::try_parse_from(["rowguard", "suite", "--wave-by-place=yes"]).is_err());
    }
}
