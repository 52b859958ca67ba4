//! Shutdown of the real binary on SIGTERM: the decision in flight is delivered, the stream
//! closes cleanly, health turns NOT_SERVING, and the process exits 0.

use super::common::{FREE_PORTS, Spawned, frame, spawn_binary, terminate};
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use std::process::Command;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_drains_the_stream_and_exits_cleanly() {
    let Spawned {
        mut child,
        grpc,
        http,
        log,
        ..
    } = spawn_binary(&FREE_PORTS, &[]);
    let mut c = DecisionServiceClient::connect(format!("http://{grpc}"))
        .await
        .unwrap();
    // A slow planner, so that a frame is in flight when the signal arrives. Since the
    // walked step (issue 16), 1 000 simulations plan in about 2.4 ms in release, under the
    // 5 ms this asserts; 20 000 take about 50 ms, ten times the 3 ms the test waits.
    let id = c
        .create_session(pb::CreateSessionRequest {
            planner: pb::Planner::Pomcp as i32,
            settings: Some(pb::PlannerSettings {
                simulations: 20_000,
                max_depth: 20,
                deadline_ms: 1_000.0,
                ..Default::default()
            }),
            context: Some(pb::IntersectionContext {
                control: pb::Control::AllWayStop as i32,
                ego_approach: pb::Approach::South as i32,
                ego_route: pb::Route::Straight as i32,
                ego_vehicle: Default::default(),
                junction: Default::default(),
            }),
            session_id: String::new(),
        })
        .await
        .unwrap()
        .into_inner()
        .session
        .unwrap()
        .session_id;
    let (tx, rx) = mpsc::channel(4);
    let mut replies = c.drive(ReceiverStream::new(rx)).await.unwrap().into_inner();
    tx.send(pb::DriveRequest {
        session_id: id.clone(),
        frame: Some(frame(0.0)),
    })
    .await
    .unwrap();
    let first = replies.message().await.unwrap().unwrap().decision.unwrap();
    assert_eq!(first.frame_index, 0);
    let plan_ms = first.timings.unwrap().plan_ms;
    assert!(plan_ms > 5.0, "the planner is slow enough: {plan_ms} ms");
    tx.send(pb::DriveRequest {
        session_id: id.clone(),
        frame: Some(frame(1.0)),
    })
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(3)).await;
    terminate(&child);
    // The frame in flight is answered, then the stream ends with OK.
    let second = replies.message().await.unwrap().unwrap().decision.unwrap();
    assert_eq!(second.frame_index, 1);
    assert!(!second.degraded);
    let end = tokio::time::timeout(Duration::from_secs(20), replies.message())
        .await
        .expect("the stream closes");
    assert!(matches!(end, Ok(None)), "{end:?}");
    let exit = tokio::task::spawn_blocking(move || child.wait().unwrap())
        .await
        .unwrap();
    assert!(exit.success(), "{exit:?}");
    let log = log.join().unwrap();
    assert!(
        log.iter().any(|l| l.contains("SIGTERM received")),
        "{log:?}"
    );
    assert!(
        log.iter().any(|l| l.contains("rowguard stopped")),
        "{log:?}"
    );
    assert!(
        reqwest::get(format!("http://{http}/healthz"))
            .await
            .is_err()
    );
}

#[test]
fn configuration_comes_from_file_environment_and_flags() {
    let dir = std::env::temp_dir().join(format!("rowguard-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("rowguard.toml");
    std::fs::write(
        &file,
        "grpc_addr = \"127.0.0.1:1\"\nlog_format = \"json\"\n[core]\nwarm_up = false\nmax_sessions = 3\n",
    )
    .unwrap();
    // The flag beats the file for the gRPC address; the environment gives the REST one.
    let path = file.to_str().unwrap();
    let Spawned {
        mut child,
        grpc,
        http,
        log,
        ..
    } = spawn_binary(
        &["--config", path, "--grpc-addr", "127.0.0.1:0"],
        &[("ROWGUARD_HTTP_ADDR", "127.0.0.1:0")],
    );
    assert_ne!(grpc, "127.0.0.1:1");
    assert!(!http.ends_with(":8080"), "{http}");
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let http_client = reqwest::Client::new();
        let body =
            serde_json::to_value(super::common::create(rowguard::pipeline::PlannerKind::Fsm))
                .unwrap();
        let mut statuses = Vec::new();
        for _ in 0..4 {
            let r = http_client
                .post(format!("http://{http}/v1/sessions"))
                .json(&body)
                .send()
                .await
                .unwrap();
            statuses.push(r.status().as_u16());
        }
        // max_sessions = 3 from the file.
        assert_eq!(statuses, [201, 201, 201, 429]);
    });
    terminate(&child);
    assert!(child.wait().unwrap().success());
    // The log was JSON lines throughout (log_format from the file).
    let log = log.join().unwrap();
    assert!(
        log.iter()
            .all(|l| serde_json::from_str::<serde_json::Value>(l).is_ok()),
        "{log:?}"
    );
    // A bad file is a clear error, not a panic.
    std::fs::write(&file, "max_sesions = 3\n").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args(["serve", "--config", file.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("max_sesions"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
