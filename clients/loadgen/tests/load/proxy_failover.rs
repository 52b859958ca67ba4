//! Failover through a real proxy: three `rowguard serve` processes behind nginx running
//! the shipped `deploy/proxy/nginx.conf` (loopback addresses patched in), 200 sessions
//! (half gRPC `Drive` streams, half REST) driven through it by the resuming client, one
//! replica SIGKILLed mid-run and then another SIGTERMed. It measures what docs/DEPLOY.md
//! "Failover" records: frames answered, NOT_FOUND seen by the caller, the time from the
//! kill to the resumed decisions, and the frames until a resumed session agrees again with
//! an uninterrupted one fed the same frames.
//!
//! nginx comes from Debian's package (`.ci/run` installs it). Without it the test says so
//! and passes, unless `ROWGUARD_REQUIRE_PROXY=1` (CI sets it).

use rowguard::eval::ClosedLoop;
use rowguard::eval::suite::{PerceptionPath, SuiteConfig};
use rowguard::pipeline::PlannerKind;
use rowguard::pomdp::right_of_way::RowAction;
use rowguard::sensors::Frame;
use rowguard::service::{self, CoreConfig, CreateSession, ServeConfig};
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, SuiteSeed};
use rowguard_load::{Connection, LoadConfig, ResumingSession, Transport, connect};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

const SESSIONS: usize = 200;

/// The frames' own pace, 10 Hz, for the run through the proxy.
const REAL_TIME: Duration = Duration::from_millis(100);

/// As fast as the service's per-session frame rate limit (200 frames/s) lets a session
/// go, for the reference run, whose timing does not matter.
const AS_FAST: Duration = Duration::from_millis(20);

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// The `rowguard` binary: `ROWGUARD_BIN`, or the one built beside this test.
fn rowguard_bin() -> PathBuf {
    if let Some(p) = std::env::var_os("ROWGUARD_BIN") {
        return p.into();
    }
    let exe = std::env::current_exe().expect("the test's path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target/<profile>");
    let bin = dir.join("rowguard");
    assert!(
        bin.exists(),
        "{} is missing: build it (cargo build --release) or set ROWGUARD_BIN",
        bin.display()
    );
    bin
}

/// nginx: `ROWGUARD_NGINX`, or on the path, or Debian's.
fn nginx_bin() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("ROWGUARD_NGINX") {
        return Some(p.into());
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain([PathBuf::from("/usr/sbin")])
        .map(|d| d.join("nginx"))
        .find(|p| p.exists())
}

/// A child process killed when dropped (a failed assertion leaves nothing running).
struct Process(Child);

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// nginx, asked to stop when dropped (SIGTERM to the master, which stops its workers; a
/// SIGKILL would leave them running).
struct Proxy(Child);

impl Drop for Proxy {
    fn drop(&mut self) {
        let _ = Command::new("kill")
            .args(["-TERM", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

fn signal(p: &Process, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &p.0.id().to_string()])
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "kill {sig}");
}

struct Replica {
    process: Process,
    grpc: u16,
    http: u16,
}

fn start_replica(dir: &Path, n: usize) -> Replica {
    let (grpc, http) = (free_port(), free_port());
    let log = std::fs::File::create(dir.join(format!("replica-{n}.log"))).expect("a log file");
    let child = Command::new(rowguard_bin())
        .args([
            "serve",
            "--grpc-addr",
            &format!("127.0.0.1:{grpc}"),
            "--http-addr",
            &format!("127.0.0.1:{http}"),
        ])
        .env("ROWGUARD_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("rowguard serve starts");
    Replica {
        process: Process(child),
        grpc,
        http,
    }
}

/// The shipped proxy configuration with this test's addresses.
fn proxy_config(replicas: &[Replica], grpc: u16, http: u16) -> String {
    let shipped = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/proxy/nginx.conf"),
    )
    .expect("deploy/proxy/nginx.conf");
    let mut c = shipped
        .replace("listen 50051", &format!("listen 127.0.0.1:{grpc}"))
        .replace("listen 8080", &format!("listen 127.0.0.1:{http}"));
    for (i, r) in replicas.iter().enumerate() {
        c = c
            .replace(
                &format!("rowguard-{}:50051", i + 1),
                &format!("127.0.0.1:{}", r.grpc),
            )
            .replace(
                &format!("rowguard-{}:8080", i + 1),
                &format!("127.0.0.1:{}", r.http),
            );
    }
    assert!(
        !(1..=9).any(|n| c.contains(&format!("rowguard-{n}:"))),
        "every replica patched:\n{c}"
    );
    c
}

/// How long a replica may take to report ready. Three replicas warm up at once (each
/// solves the QMDP tables), which took 31-33 s on a 2-core machine on 2026-12-18: the
/// bound is a guard against a replica that never comes up, not a benchmark.
const READY_WITHIN: Duration = Duration::from_secs(180);

/// Waits until `url` answers 200, failing at once if `process` (when given) has exited.
async fn wait_ready(url: &str, mut process: Option<&mut Process>) {
    service::install_crypto_provider();
    let http = reqwest::Client::new();
    let started = Instant::now();
    while started.elapsed() < READY_WITHIN {
        if let Ok(r) = http.get(url).send().await
            && r.status().is_success()
        {
            return;
        }
        if let Some(p) = process.as_mut()
            && let Ok(Some(status)) = p.0.try_wait()
        {
            panic!("{url}: the replica exited with {status} before it was ready (see its log)");
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("{url} never became ready within {READY_WITHIN:?}");
}

async fn connection(transport: Transport, target: String) -> Connection {
    let config = LoadConfig::new(target.clone(), transport);
    connect(&config, &target).await.expect("connects")
}

/// One session's run: its actions, and the frames at which it was re-created, with when.
#[derive(Default)]
struct Driven {
    actions: Vec<RowAction>,
    resumed: Vec<(usize, Instant)>,
    resumed_decisions: usize,
}

async fn drive(
    connection: Connection,
    request: CreateSession,
    frames: Arc<Vec<Frame>>,
    answered: Arc<AtomicU64>,
    every: Duration,
) -> Result<Driven, String> {
    // Two hundred sessions opened at once are more than a fresh server admits before it
    // has answered any (docs/API.md "At capacity"): as a fleet's gateway would, each
    // refused one tries again after the server's Retry-After.
    let mut s = loop {
        match ResumingSession::open(&connection, request.clone(), rowguard_load::DEFAULT_HISTORY)
            .await
        {
            Ok(s) => break s,
            Err(e) if e.at_capacity() => tokio::time::sleep(rowguard_load::after_refusal()).await,
            Err(e) => return Err(format!("open: {e}")),
        }
    };
    let mut out = Driven::default();
    let mut pace = tokio::time::interval(every);
    pace.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    for (k, f) in frames.iter().enumerate() {
        pace.tick().await;
        let before = s.resumes.recreated;
        let a = s
            .decide(f)
            .await
            .map_err(|e| format!("frame {k} of {}: {e}", s.id()))?;
        answered.fetch_add(1, Ordering::Relaxed);
        if s.resumes.recreated > before {
            out.resumed
                .push((k, *s.resumes.resumed_at.last().expect("an instant")));
        }
        out.resumed_decisions += usize::from(a.resumed);
        out.actions.push(a.decision.action);
    }
    s.close().await.map_err(|e| format!("close: {e}"))?;
    Ok(out)
}

/// Frames from the resume at `k` until the session agrees with the uninterrupted one for
/// three frames running (as tests/failover.rs counts).
fn settle(got: &[RowAction], whole: &[RowAction], k: usize) -> usize {
    let n = got.len() - k;
    let agrees = |j: usize| got[k + j] == whole[k + j];
    (0..n)
        .find(|&j| (j..(j + 3).min(n)).all(agrees))
        .unwrap_or(n)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sessions_survive_a_killed_and_a_drained_replica_behind_nginx() {
    let _alone = crate::ALONE.write().await;
    let Some(nginx) = nginx_bin() else {
        assert!(
            std::env::var("ROWGUARD_REQUIRE_PROXY").is_err(),
            "nginx is required (ROWGUARD_REQUIRE_PROXY) and was not found"
        );
        eprintln!("nginx not found: the proxy failover test did not run");
        return;
    };
    let dir = std::env::temp_dir().join(format!("rowguard-proxy-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary directory");

    // The sessions: the suite of seed 2026, one session per scenario at 10 Hz, its frames
    // fixed in advance (the oracle's drive), so that a resumed session and an uninterrupted one see
    // the same frames.
    let mut config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    // 10 frames a second, as a perception stack sends them.
    config.sim.decision_interval = 0.1;
    let list = scenarios::suite(
        &GeneratorConfig::default(),
        SuiteSeed::Number(2026),
        SESSIONS,
    );
    let sessions: Vec<(CreateSession, Arc<Vec<Frame>>)> = list
        .iter()
        .map(|s| {
            let mut r = ClosedLoop::session_request(s, PlannerKind::Qmdp);
            r.settings.deadline_ms = Some(1_000.0);
            (r, Arc::new(ClosedLoop::oracle_frames(s, &config)))
        })
        .collect();
    let total: usize = sessions.iter().map(|(_, f)| f.len()).sum();

    // The uninterrupted run, on a server in this process.
    let reference = service::start(ServeConfig {
        grpc_addr: "127.0.0.1:0".into(),
        http_addr: "127.0.0.1:0".into(),
        core: CoreConfig::default(),
        ..ServeConfig::default()
    })
    .await
    .expect("the reference server starts");
    // Warm, as the replicas are when they report ready: no decision waits for a solve.
    while !reference.core.is_warm() {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let reference_started = Instant::now();
    let direct = connection(Transport::Grpc, format!("http://{}", reference.grpc_addr)).await;
    let counted = Arc::new(AtomicU64::new(0));
    let runs: Vec<_> = sessions
        .iter()
        .map(|(r, f)| {
            tokio::spawn(drive(
                direct.clone(),
                r.clone(),
                f.clone(),
                counted.clone(),
                AS_FAST,
            ))
        })
        .collect();
    let mut whole = Vec::new();
    for r in runs {
        whole.push(
            r.await
                .expect("joined")
                .expect("the uninterrupted run")
                .actions,
        );
    }
    let reference_s = reference_started.elapsed().as_secs_f64();
    reference.shutdown().await;

    // Three replicas and the proxy.
    let mut replicas: Vec<Replica> = (1..=3).map(|n| start_replica(&dir, n)).collect();
    for r in &mut replicas {
        let url = format!("http://127.0.0.1:{}/readyz", r.http);
        wait_ready(&url, Some(&mut r.process)).await;
    }
    let (proxy_grpc, proxy_http) = (free_port(), free_port());
    std::fs::write(
        dir.join("nginx.conf"),
        proxy_config(&replicas, proxy_grpc, proxy_http),
    )
    .expect("the proxy's configuration");
    let proxy_log = std::fs::File::create(dir.join("nginx.log")).expect("a log file");
    let _proxy = Proxy(
        Command::new(&nginx)
            .arg("-p")
            .arg(&dir)
            .arg("-c")
            .arg(dir.join("nginx.conf"))
            .args(["-g", "daemon off;"])
            .stdout(Stdio::null())
            .stderr(proxy_log)
            .spawn()
            .expect("nginx starts"),
    );
    wait_ready(&format!("http://127.0.0.1:{proxy_http}/readyz"), None).await;
    let grpc = connection(Transport::Grpc, format!("http://127.0.0.1:{proxy_grpc}")).await;
    let rest = connection(Transport::Rest, format!("http://127.0.0.1:{proxy_http}")).await;

    let answered = Arc::new(AtomicU64::new(0));
    let started = Instant::now();
    let runs: Vec<_> = sessions
        .iter()
        .enumerate()
        .map(|(i, (r, f))| {
            let c = if i % 2 == 0 {
                grpc.clone()
            } else {
                rest.clone()
            };
            tokio::spawn(drive(c, r.clone(), f.clone(), answered.clone(), REAL_TIME))
        })
        .collect();
    // SIGKILL replica 1 at a third of the frames, SIGTERM replica 2 at two thirds.
    let at = |fraction: f64| (total as f64 * fraction) as u64;
    // Until that many frames are answered, or every session has ended (failed).
    let until = |n: u64| {
        let (answered, runs) = (answered.clone(), &runs);
        async move {
            while answered.load(Ordering::Relaxed) < n && !runs.iter().all(|r| r.is_finished()) {
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
        }
    };
    until(at(1.0 / 3.0)).await;
    signal(&replicas[0].process, "-KILL");
    let killed = Instant::now();
    let answered_at_kill = answered.load(Ordering::Relaxed);
    until(at(2.0 / 3.0)).await;
    signal(&replicas[1].process, "-TERM");
    let drained = Instant::now();
    let answered_at_drain = answered.load(Ordering::Relaxed);

    let mut results = Vec::new();
    let mut failures = Vec::new();
    for r in runs {
        match r.await.expect("joined") {
            Ok(d) => results.push(d),
            Err(e) => failures.push(e),
        }
    }
    let elapsed = started.elapsed();
    // A lost session the client could not resume would reach the caller as NOT_FOUND.
    let not_found = failures
        .iter()
        .filter(|e| e.contains("grpc:NotFound") || e.contains("http:404"))
        .count();
    assert_eq!(not_found, 0, "NOT_FOUND reached the caller: {failures:?}");
    assert!(
        failures.is_empty(),
        "{} sessions failed: {:?}",
        failures.len(),
        &failures[..failures.len().min(5)]
    );
    let answered = answered.load(Ordering::Relaxed) as usize;
    assert_eq!(answered, total, "every frame answered");

    // Resumes after each event: when, and how soon the sessions agreed again.
    let mut report = format!(
        "{SESSIONS} sessions (half gRPC Drive, half REST), {total} frames at 10 Hz, in real time, through nginx \
         in {:.1} s; SIGKILL after {answered_at_kill} frames, SIGTERM after {answered_at_drain} \
         (uninterrupted, on one in-process server: {reference_s:.1} s)\n",
        elapsed.as_secs_f64()
    );
    let mut checks = Vec::new();
    for (event, from, to) in [
        ("SIGKILL", killed, Some(drained)),
        ("SIGTERM", drained, None),
    ] {
        let mut delays = Vec::new();
        let mut settles = Vec::new();
        for (d, whole) in results.iter().zip(&whole) {
            for &(k, t) in &d.resumed {
                if t >= from && to.is_none_or(|to| t < to) {
                    delays.push(t.duration_since(from).as_secs_f64());
                    settles.push(settle(&d.actions, whole, k));
                }
            }
        }
        delays.sort_by(f64::total_cmp);
        settles.sort();
        let mean = settles.iter().sum::<usize>() as f64 / settles.len().max(1) as f64;
        let median = settles
            .get(settles.len() / 2)
            .copied()
            .unwrap_or(usize::MAX);
        let last = delays.last().copied().unwrap_or(f64::INFINITY);
        let slow = settles.iter().filter(|&&k| k > 10).count();
        report.push_str(&format!(
            "{event}: {} sessions resumed; first resumed decision {:.0} ms after it, last {:.0} ms; \
             frames to agree again: mean {mean:.2}, median {median}, max {}, over 10 frames: {slow}\n",
            delays.len(),
            delays.first().unwrap_or(&f64::NAN) * 1e3,
            last * 1e3,
            settles.iter().max().unwrap_or(&0),
        ));
        checks.push((event, delays.len(), last, median, mean, slow));
    }
    let (mut resumed_decisions, mut control) = (0, (0, 0));
    for (d, whole) in results.iter().zip(&whole) {
        resumed_decisions += d.resumed_decisions;
        if d.resumed.is_empty() {
            control.0 += d.actions.iter().zip(whole).filter(|(a, b)| a != b).count();
            control.1 += d.actions.len();
        }
    }
    report.push_str(&format!(
        "decisions marked resumed: {resumed_decisions}; NOT_FOUND seen by the caller: {not_found}; \
         sessions never resumed: {} of {} frames differ from the uninterrupted run\n",
        control.0, control.1
    ));
    eprintln!("{report}");
    std::fs::write(dir.join("report.txt"), &report).ok();
    for (event, resumed, last, median, mean, slow) in checks {
        assert!(resumed > 0, "no session resumed after the {event}");
        // A guard against a resume that hangs, not a benchmark (docs/DEPLOY.md has the
        // figures): the last session resumed after 0.79-1.07 s on a slow 2-core CI machine
        // on 2026-12-18, against 1.0 here before.
        assert!(last < 2.0, "{event}: a session took {last:.2} s to resume");
        assert!(
            median <= 2,
            "{event}: half the resumed sessions took over {median} frames"
        );
        // The few that lose a long-held fact (tests/failover.rs, docs/DEPLOY.md) stay few
        // (up to 7 % seen; a guard against a resume that does not restore the session).
        assert!(
            slow * 5 <= resumed,
            "{event}: {slow} of {resumed} took over 10 frames"
        );
        // The bar for a replica killed: within 2 frames on average. (After a drain
        // the bar is 0 frames with snapshots, which are not built; docs/DEPLOY.md.)
        if event == "SIGKILL" {
            assert!(
                mean <= 2.0,
                "after the SIGKILL: {mean:.2} frames on average"
            );
        }
    }
    // The drained replica left cleanly.
    let mut drained_replica = replicas.into_iter().nth(1).expect("replica 2").process;
    let status = drained_replica.0.wait().expect("it exits");
    assert!(status.success(), "the drained replica exited with {status}");
    assert!(
        total >= 20_000,
        "{total} frames: fewer than the issue's 20 000"
    );
}
