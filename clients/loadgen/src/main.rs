//! The `rowguard-load` command line.

use anyhow::{Context, Result};
use clap::Parser;
use rowguard::eval::report;
use rowguard::pipeline::PlannerKind;
use rowguard::sim::scenario::SuiteSeed;
use rowguard_load::{LoadConfig, Transport, load_table, run};
use std::path::PathBuf;
use std::time::Duration;

/// Prints a line to stdout; a closed pipe (`| head`) ends the output quietly instead of
/// panicking.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// Replay a scenario suite as live sessions against a rowguard server.
#[derive(Parser, Debug)]
#[command(name = "rowguard-load", version, about)]
struct Args {
    /// The server: the gRPC address (default transport) or, with `--transport rest`, the
    /// REST one.
    #[arg(long, default_value = "http://127.0.0.1:50051")]
    target: String,
    /// gRPC streams or REST.
    #[arg(long, value_enum, default_value_t = Transport::Grpc)]
    transport: Transport,
    /// `paper60` or any number.
    #[arg(long, default_value = "paper60")]
    seed: SuiteSeed,
    /// Scenarios in the suite.
    #[arg(long, default_value_t = 60, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    scenarios: u64,
    /// Planners (repeat the flag or separate with commas).
    #[arg(long = "planner", value_delimiter = ',', default_value = "fsm")]
    planners: Vec<PlannerKind>,
    /// Sessions at once.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=100_000))]
    concurrency: u64,
    /// Most frames per second, over all sessions.
    #[arg(long)]
    rate: Option<f64>,
    /// Passes over the suite.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=1_000_000), conflicts_with = "duration")]
    repeat: u64,
    /// Run for this many seconds instead of a number of passes.
    #[arg(long)]
    duration: Option<f64>,
    /// Each session's deadline, milliseconds (default: the server's).
    #[arg(long)]
    deadline_ms: Option<f64>,
    /// Ask the server to record every session (`settings.record`; it needs
    /// `--record-dir`).
    #[arg(long)]
    record: bool,
    /// Frames per second of scenario time each session sends: 1, 2, 5 or 10 (10 is a
    /// perception stack's pace, with ten times the frames per session). Unpaced, a session
    /// may pass the server's frame-rate limit (`serve --frame-rate-hz`, 200 by default).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=10))]
    frame_rate: u32,
    /// Write the report as JSON here.
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Hide the progress bar.
    #[arg(long)]
    no_progress: bool,
    /// File whose first line is the server's bearer token (`ROWGUARD_AUTH_TOKEN` gives
    /// the token itself).
    #[arg(long, env = "ROWGUARD_AUTH_TOKEN_FILE", value_name = "PATH")]
    auth_token_file: Option<PathBuf>,
    /// PEM file of the CA to trust, for an `https://` target.
    #[arg(long, value_name = "PATH")]
    tls_ca: Option<PathBuf>,
    /// Record latency, throughput and errors every this many seconds (the report's
    /// `timeline`).
    #[arg(long, value_name = "SECONDS")]
    timeline_s: Option<f64>,
    /// The server's pid on this machine: the timeline then has its resident memory.
    #[arg(long, requires = "timeline_s")]
    server_pid: Option<u32>,
    /// Frames each session keeps to replay into a re-created session when its replica is
    /// lost (docs/DEPLOY.md "Failover").
    #[arg(long, default_value_t = rowguard_load::DEFAULT_HISTORY as u64, value_parser = clap::value_parser!(u64).range(0..=1_000))]
    history: u64,
    /// Run each planner at each of these concurrencies in turn (`1,4,16,64,256`), for
    /// `--duration` seconds each (default 8), and write `load_sweep.svg`, `.png` and
    /// `.json` to `--sweep-out`.
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u64).range(1..=100_000), conflicts_with = "json")]
    sweep: Vec<u64>,
    /// Where the sweep's figure and points go.
    #[arg(long, value_name = "DIR", default_value = "out/load-sweep")]
    sweep_out: PathBuf,
}

fn main() -> Result<()> {
    let args = Args::parse();
    for (name, v) in [
        ("--rate", args.rate),
        ("--duration", args.duration),
        ("--deadline-ms", args.deadline_ms),
        ("--timeline-s", args.timeline_s),
    ] {
        if let Some(v) = v {
            anyhow::ensure!(
                v.is_finite() && v > 0.0,
                "{name} must be a finite positive number, got {v}"
            );
        }
    }
    let file = args.auth_token_file.as_deref();
    let auth_token = rowguard::service::token_from(file).with_context(|| {
        format!(
            "reading the token file {}",
            file.unwrap_or(std::path::Path::new("")).display()
        )
    })?;
    let config = LoadConfig {
        target: args.target,
        transport: args.transport,
        seed: args.seed,
        scenarios: args.scenarios as usize,
        planners: args.planners,
        concurrency: args.concurrency as usize,
        rate: args.rate,
        repeat: args.repeat as usize,
        duration: args.duration.map(Duration::from_secs_f64),
        deadline_ms: args.deadline_ms,
        record: args.record,
        frame_rate: args.frame_rate,
        progress: !args.no_progress,
        auth_token,
        tls_ca: args.tls_ca,
        timeline: args.timeline_s.map(Duration::from_secs_f64),
        server_pid: args.server_pid,
        history: args.history as usize,
    };
    let runtime = tokio::runtime::Runtime::new().context("starting the Tokio runtime")?;
    if !args.sweep.is_empty() {
        return sweep(&runtime, config, &args.sweep, &args.sweep_out);
    }
    let report = runtime.block_on(run(config))?;
    say!(
        "{} sessions, {} decisions in {:.1} s over {:?}: {:.0} decisions/s; p50 {:.2} ms, p99 {:.2} ms (outside the core: p50 {:.2} ms, p99 {:.2} ms); {} deadline misses, {} late; {} sessions refused at capacity; errors {:?}; {} sessions re-created, {} decisions resumed\n",
        report.sessions,
        report.decisions,
        report.elapsed_s,
        report.transport,
        report.decisions_per_s,
        report.latency_ms.p50,
        report.latency_ms.p99,
        report.outside_core_ms.p50,
        report.outside_core_ms.p99,
        report.deadline_misses,
        report.late,
        report.refused,
        report.errors,
        report.recreated,
        report.resumed_decisions
    );
    say!("{}", load_table(&report));
    say!("{}", report::table_document(&report.quality));
    if let Some(path) = args.json {
        std::fs::write(&path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// Runs `base` once per (planner, concurrency) and writes the sweep's points and figure.
fn sweep(
    runtime: &tokio::runtime::Runtime,
    base: LoadConfig,
    concurrencies: &[u64],
    out: &std::path::Path,
) -> Result<()> {
    use rowguard::eval::figures::{LoadPoint, write_load_sweep};
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut points = Vec::new();
    for planner in &base.planners {
        for &c in concurrencies {
            let config = LoadConfig {
                planners: vec![*planner],
                concurrency: c as usize,
                duration: base.duration.or(Some(Duration::from_secs(8))),
                ..base.clone()
            };
            let r = runtime.block_on(run(config))?;
            let point = LoadPoint {
                planner: planner.name().to_string(),
                concurrency: c as usize,
                decisions_per_s: r.decisions_per_s,
                p50_ms: r.latency_ms.p50,
                p99_ms: r.latency_ms.p99,
                fallback_share: r.deadline_misses as f64 / r.decisions.max(1) as f64,
                late_share: r.late as f64 / r.decisions.max(1) as f64,
                refused: r.refused,
                sessions: r.sessions,
            };
            say!(
                "{} x{}: {:.0} decisions/s, p50 {:.2} ms, p99 {:.2} ms, fallbacks {:.2} %, late {:.2} %, {} sessions, {} refused, errors {:?}",
                point.planner,
                c,
                point.decisions_per_s,
                point.p50_ms,
                point.p99_ms,
                100.0 * point.fallback_share,
                100.0 * point.late_share,
                point.sessions,
                point.refused,
                r.errors
            );
            points.push(point);
        }
    }
    let json = out.join("load_sweep.json");
    std::fs::write(&json, serde_json::to_string_pretty(&points)?)
        .with_context(|| format!("writing {}", json.display()))?;
    let caption = format!(
        "rowguard-load over {:?} against {}",
        base.transport, base.target
    );
    let written = write_load_sweep(&points, out, &caption)?;
    if let Some(why) = &written.png_skipped {
        say!("PNG skipped: {why}");
    }
    say!(
        "wrote {} and {}",
        json.display(),
        out.join("load_sweep.svg").display()
    );
    Ok(())
}
