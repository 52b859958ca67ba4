//! `rowguard-load` against a server at capacity: a session refused with
//! `RESOURCE_EXHAUSTED` / 429 is counted as refused, not as an error, and tried again
//! after the server's `Retry-After`, so that a pass still runs every session; answers past
//! their deadline are counted as late.

use rowguard::service::{self, ServeConfig};
use rowguard_load::{LoadConfig, Transport, run};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_refused_session_is_retried_after_the_servers_retry_after() {
    let _alone = crate::ALONE.write().await;
    let mut serve = ServeConfig {
        grpc_addr: "127.0.0.1:0".into(),
        http_addr: "127.0.0.1:0".into(),
        ..ServeConfig::default()
    };
    serve.core.warm_up = false;
    let server = service::start(serve).await.unwrap();
    for (transport, port) in [
        (Transport::Grpc, server.grpc_addr.port()),
        (Transport::Rest, server.http_addr.port()),
    ] {
        // A deadline no decision meets: every frame is the fallback, the client's load
        // stays at the top of the gauge while a session runs, and the next session is
        // refused until it has faded (it halves every second).
        let config = LoadConfig {
            scenarios: 2,
            concurrency: 1,
            deadline_ms: Some(0.001),
            ..LoadConfig::new(format!("http://127.0.0.1:{port}"), transport)
        };
        let got = run(config).await.unwrap();
        assert!(got.errors.is_empty(), "{transport:?}: {:?}", got.errors);
        assert_eq!(got.sessions, 2, "{transport:?}: every session ran");
        // From at most 2 to under the 0.5 bound takes at most 2 s: a second apart, at
        // most three refusals (a client that did not wait would be refused thousands of
        // times).
        assert!(
            (1..=4).contains(&got.refused),
            "{transport:?}: the second session waited, a second at a time: {} refusals",
            got.refused
        );
        assert_eq!(got.deadline_misses, got.decisions, "{transport:?}");
        assert_eq!(
            got.late, got.decisions,
            "{transport:?}: every answer is late"
        );
    }
    server.shutdown().await;
}
