//! Messages built to slip past the edge: a gRPC message cut short at the HTTP/2 level, one
//! declaring more than the limit, one padded past the limit with an unknown field, and
//! lidar points that are NaN, infinite or absurd. Each gets the caller's error, or is
//! dropped and counted; none costs more memory than the limit.

use super::common;
use prost::Message;
use rowguard::pipeline::PlannerKind;
use rowguard::service::ServeConfig;
use rowguard::service::proto as pb;

/// A raw gRPC call to `Decide` with `body` as its HTTP/2 DATA (the 5-byte prefix
/// included): the grpc-status and grpc-message of the answer.
async fn raw_decide(server: &rowguard::service::RunningServer, body: Vec<u8>) -> (String, String) {
    let http = reqwest::Client::builder()
        .http2_prior_knowledge()
        .build()
        .unwrap();
    let r = http
        .post(format!(
            "http://{}/rowguard.v1.DecisionService/Decide",
            server.grpc_addr
        ))
        .header("content-type", "application/grpc")
        .header("te", "trailers")
        .body(body)
        .send()
        .await
        .unwrap();
    let header = |name: &str| {
        r.headers()
            .get(name)
            .map(|v| v.to_str().unwrap_or("").to_string())
            .unwrap_or_default()
    };
    (header("grpc-status"), header("grpc-message"))
}

fn prefixed(declared: u32, payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0u8];
    out.extend_from_slice(&declared.to_be_bytes());
    out.extend_from_slice(payload);
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_and_oversized_grpc_messages_are_the_callers_error() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = common::start_with(ServeConfig {
        max_message_bytes: 64 * 1024,
        ..ServeConfig::default()
    })
    .await;
    let mut c = common::grpc(&server).await;
    let id = common::open(&mut c, PlannerKind::Fsm).await;
    let request = pb::DecideRequest {
        session_id: id.clone(),
        frame: Some(common::frame(1.0)),
    }
    .encode_to_vec();
    // Cut short: the prefix declares more than the stream carries.
    let (status, message) =
        raw_decide(&server, prefixed(request.len() as u32 + 50, &request)).await;
    assert_eq!(status, "3", "INVALID_ARGUMENT: {message}");
    // Declaring more than the limit: refused before anything is read.
    let (status, message) = raw_decide(&server, prefixed(10 << 20, &request[..10])).await;
    assert_eq!(status, "8", "RESOURCE_EXHAUSTED: {message}");
    // Padded past the limit with an unknown field (prost would skip it, and the decoded
    // message's own length is small): the raw length counts.
    let mut padded = request.clone();
    prost::encoding::encode_key(
        1000,
        prost::encoding::WireType::LengthDelimited,
        &mut padded,
    );
    prost::encoding::encode_varint(100_000, &mut padded);
    padded.extend(std::iter::repeat_n(7u8, 100_000));
    let (status, message) = raw_decide(&server, prefixed(padded.len() as u32, &padded)).await;
    assert_eq!(status, "8", "RESOURCE_EXHAUSTED: {message}");
    // The session is as it was, and takes the next good frame.
    assert_eq!(common::frames_of(&mut c, &id).await.unwrap(), 0);
    let d = common::decide(&mut c, &id, common::frame(1.0))
        .await
        .unwrap();
    assert_eq!(d.frame_index, 0);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn non_finite_lidar_points_are_dropped_and_counted() {
    let _one = super::ONE_AT_A_TIME.lock().await;
    let server = common::start(Default::default()).await;
    let mut c = common::grpc(&server).await;
    let id = common::open(&mut c, PlannerKind::Fsm).await;
    let mut data = Vec::new();
    for p in [
        [f32::NAN, 0.0, 0.0],
        [f32::INFINITY, 1.0, 0.0],
        [3e38, 0.0, 0.0],
        [5.0, 1.0, 0.2],
    ] {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
    }
    let mut f = common::frame(1.0);
    f.objects = None;
    f.lidar = vec![common::lidar_batch(4, data)];
    let d = common::decide(&mut c, &id, f)
        .await
        .expect("the frame is taken");
    assert_eq!(d.frame_index, 0);
    let metrics = server.core.metrics().render();
    assert!(
        metrics.contains("rowguard_lidar_points_dropped_total 3"),
        "{metrics}"
    );
    server.shutdown().await;
}
