//! TLS on both transports: a certificate from a test CA, clients that trust the CA get
//! through, plaintext and untrusting clients do not, and unusable files stop the start.

use super::common::{self, frame};
use rowguard::pipeline::PlannerKind;
use rowguard::service::TlsSettings;
use rowguard::service::proto as pb;
use rowguard::service::proto::decision_service_client::DecisionServiceClient;
use rowguard::service::{self, ServeConfig, ServerError};
use tonic::transport::{Certificate, Channel, ClientTlsConfig};

#[path = "../support/pki.rs"]
mod pki;
use pki::TestPki;

async fn tls_grpc(port: u16, ca_pem: &str) -> Result<DecisionServiceClient<Channel>, String> {
    let channel = Channel::from_shared(format!("https://localhost:{port}"))
        .unwrap()
        .tls_config(
            ClientTlsConfig::new()
                .ca_certificate(Certificate::from_pem(ca_pem))
                .domain_name("localhost"),
        )
        .map_err(|e| e.to_string())?
        .connect()
        .await
        .map_err(|e| format!("{e:?}"))?;
    Ok(DecisionServiceClient::new(channel))
}

fn https(ca_pem: Option<&str>) -> reqwest::Client {
    rowguard::service::install_crypto_provider();
    let builder = reqwest::Client::builder();
    let builder = match ca_pem {
        Some(pem) => {
            builder.tls_certs_only([reqwest::Certificate::from_pem(pem.as_bytes()).unwrap()])
        }
        None => builder,
    };
    builder.build().unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn both_transports_serve_tls_to_clients_that_trust_the_ca() {
    let pki = TestPki::new("serve");
    let server = common::start_with(ServeConfig {
        tls: Some(pki.settings.clone()),
        ..ServeConfig::default()
    })
    .await;

    // gRPC over TLS: a session and a decision.
    let mut c = tls_grpc(server.grpc_addr.port(), &pki.ca_pem)
        .await
        .expect("a TLS channel");
    let id = common::open(&mut c, PlannerKind::Fsm).await;
    let d = c
        .decide(pb::DecideRequest {
            session_id: id.clone(),
            frame: Some(frame(0.0)),
        })
        .await
        .expect("a decision over TLS")
        .into_inner();
    assert_eq!(d.decision.unwrap().frame_index, 0);

    // A plaintext gRPC client gets nothing.
    let plain = common::grpc(&server).await;
    let mut plain = plain;
    assert!(
        plain
            .get_session(pb::GetSessionRequest {
                session_id: id.clone()
            })
            .await
            .is_err(),
        "plaintext gRPC was answered"
    );
    // A client that does not trust the CA fails the handshake.
    let stranger = TestPki::new("stranger");
    let refused = match tls_grpc(server.grpc_addr.port(), &stranger.ca_pem).await {
        Err(_) => true,
        Ok(mut c) => c.list_planners(pb::ListPlannersRequest {}).await.is_err(),
    };
    assert!(refused, "a client with another CA got through");

    // REST over TLS: the same session is visible.
    let base = format!("https://localhost:{}", server.http_addr.port());
    let r = https(Some(&pki.ca_pem))
        .get(format!("{base}/v1/sessions/{id}"))
        .send()
        .await
        .expect("a TLS request");
    assert_eq!(r.status(), 200);
    let info: serde_json::Value = r.json().await.unwrap();
    assert_eq!(info["frames"], 1);
    // Plain HTTP to the TLS port, and HTTPS without the CA, get no answer.
    assert!(
        reqwest::get(format!("http://{}/healthz", server.http_addr))
            .await
            .is_err()
    );
    assert!(
        https(Some(&stranger.ca_pem))
            .get(format!("{base}/healthz"))
            .send()
            .await
            .is_err()
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unusable_certificate_files_stop_the_start() {
    let pki = TestPki::new("bad");
    let start = |tls: TlsSettings| {
        let mut config = ServeConfig {
            tls: Some(tls),
            ..ServeConfig::default()
        };
        config.core.warm_up = false;
        config.grpc_addr = "127.0.0.1:0".into();
        config.http_addr = "127.0.0.1:0".into();
        service::start(config)
    };
    let missing = TlsSettings {
        cert: pki.dir.join("nope.pem"),
        key: pki.settings.key.clone(),
    };
    let e = start(missing)
        .await
        .err()
        .expect("a missing file is refused");
    assert!(matches!(e, ServerError::Tls(_)), "{e}");
    assert!(e.to_string().contains("nope.pem"), "{e}");
    // The key of another certificate.
    let other = TestPki::new("other");
    let mismatched = TlsSettings {
        cert: pki.settings.cert.clone(),
        key: other.settings.key.clone(),
    };
    let e = start(mismatched)
        .await
        .err()
        .expect("a foreign key is refused");
    assert!(matches!(e, ServerError::Tls(_)), "{e}");
    // Not PEM at all.
    std::fs::write(pki.dir.join("junk.pem"), "hello").unwrap();
    let junk = TlsSettings {
        cert: pki.dir.join("junk.pem"),
        key: pki.settings.key.clone(),
    };
    let e = start(junk).await.err().expect("junk is refused");
    assert!(e.to_string().contains("junk.pem"), "{e}");
}
