//! `rowguard-load` against a server that wants TLS and a bearer token: with the CA and
//! the token it runs clean on both transports, with a timeline; without the token every
//! session is refused.

use crate::pki;

use rowguard::service::{self, ServeConfig};
use rowguard_load::{LoadConfig, Transport, run};
use std::time::Duration;

const TOKEN: &str = "a-load-client-token-0123456789";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_load_client_speaks_tls_and_sends_the_token() {
    let _alone = crate::ALONE.write().await;
    let pki = pki::TestPki::new("load");
    let mut serve = ServeConfig {
        grpc_addr: "127.0.0.1:0".into(),
        http_addr: "127.0.0.1:0".into(),
        auth_token: Some(TOKEN.into()),
        tls: Some(pki.settings.clone()),
        ..ServeConfig::default()
    };
    serve.core.warm_up = false;
    let server = service::start(serve).await.unwrap();
    let ca = pki.dir.join("ca.pem");
    std::fs::write(&ca, &pki.ca_pem).unwrap();
    let config = |transport, port: u16, token: Option<&str>| LoadConfig {
        scenarios: 3,
        concurrency: 2,
        deadline_ms: Some(1_000.0),
        auth_token: token.map(str::to_string),
        tls_ca: Some(ca.clone()),
        timeline: Some(Duration::from_millis(50)),
        server_pid: Some(std::process::id()),
        ..LoadConfig::new(format!("https://localhost:{port}"), transport)
    };
    for (transport, port, refused) in [
        (
            Transport::Grpc,
            server.grpc_addr.port(),
            "grpc:Unauthenticated",
        ),
        (Transport::Rest, server.http_addr.port(), "http:401"),
    ] {
        let got = run(config(transport, port, Some(TOKEN))).await.unwrap();
        assert!(got.errors.is_empty(), "{transport:?}: {:?}", got.errors);
        assert_eq!(got.sessions, 3);
        assert!(got.decisions > 0);
        assert!(!got.timeline.is_empty(), "{transport:?}: no timeline");
        let last = got.timeline.last().unwrap();
        assert!(last.server_rss_mib.is_some_and(|m| m > 1.0), "{last:?}");
        let total: u64 = got.timeline.iter().map(|p| p.decisions).sum();
        assert!(total <= got.decisions, "{total} > {}", got.decisions);

        let denied = run(config(transport, port, None)).await.unwrap();
        assert_eq!(denied.sessions, 0, "{transport:?}");
        assert_eq!(denied.errors.get(refused), Some(&3), "{:?}", denied.errors);
    }
    server.shutdown().await;
}
