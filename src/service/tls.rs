//! TLS for both transports (rustls, ring): the certificate and key files, the gRPC
//! server's configuration, and the REST port's acceptor (each handshake runs in its
//! connection's own task, so that a slow one holds up nobody).

use rustls::ServerConfig;
use rustls_pki_types::pem::PemObject;
use rustls_pki_types::{CertificateDer, PrivateKeyDer};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use tokio_rustls::TlsAcceptor;

/// Where the server's certificate chain and private key are (PEM files).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TlsSettings {
    /// The certificate chain, leaf first.
    pub cert: PathBuf,
    /// The private key (PKCS#8, PKCS#1 or SEC1).
    pub key: PathBuf,
}

/// Why TLS could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum TlsError {
    /// A file could not be read.
    #[error("TLS {what} {path}: {reason}")]
    File {
        /// `certificate` or `key`.
        what: &'static str,
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// rustls refused the pair.
    #[error("TLS configuration: {0}")]
    Config(String),
}

/// A certificate chain and its key, read and checked.
#[derive(Debug)]
pub struct ServerIdentity {
    cert_pem: Vec<u8>,
    key_pem: Vec<u8>,
    chain: Vec<CertificateDer<'static>>,
    key: PrivateKeyDer<'static>,
}

fn read(what: &'static str, path: &Path) -> Result<Vec<u8>, TlsError> {
    std::fs::read(path).map_err(|e| TlsError::File {
        what,
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

impl ServerIdentity {
    /// Reads the PEM files of `settings`.
    pub fn load(settings: &TlsSettings) -> Result<Self, TlsError> {
        let cert_pem = read("certificate", &settings.cert)?;
        let key_pem = read("key", &settings.key)?;
        let bad = |what, path: &Path, reason: String| TlsError::File {
            what,
            path: path.display().to_string(),
            reason,
        };
        let chain = CertificateDer::pem_slice_iter(&cert_pem)
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| bad("certificate", &settings.cert, e.to_string()))?;
        if chain.is_empty() {
            return Err(bad(
                "certificate",
                &settings.cert,
                "no PEM certificate in the file".into(),
            ));
        }
        let key = PrivateKeyDer::from_pem_slice(&key_pem)
            .map_err(|e| bad("key", &settings.key, e.to_string()))?;
        let identity = ServerIdentity {
            cert_pem,
            key_pem,
            chain,
            key,
        };
        // Let rustls check that the key matches the certificate, once, at start.
        identity.rustls_config()?;
        Ok(identity)
    }

    fn rustls_config(&self) -> Result<ServerConfig, TlsError> {
        let mut config = ServerConfig::builder_with_provider(Arc::new(crypto_provider()))
            .with_safe_default_protocol_versions()
            .map_err(|e| TlsError::Config(e.to_string()))?
            .with_no_client_auth()
            .with_single_cert(self.chain.clone(), self.key.clone_key())
            .map_err(|e| TlsError::Config(e.to_string()))?;
        config.alpn_protocols = vec![b"h2".to_vec(), b"http/1.1".to_vec()];
        Ok(config)
    }

    /// The gRPC server's TLS configuration.
    pub fn grpc_config(&self) -> tonic::transport::ServerTlsConfig {
        tonic::transport::ServerTlsConfig::new()
            .identity(tonic::transport::Identity::from_pem(
                &self.cert_pem,
                &self.key_pem,
            ))
            .timeout(HANDSHAKE_TIMEOUT)
    }

    /// The REST port's TLS acceptor with this identity (HTTP/2 and HTTP/1.1 by ALPN).
    pub fn rest_acceptor(&self) -> Result<TlsAcceptor, TlsError> {
        Ok(TlsAcceptor::from(Arc::new(self.rustls_config()?)))
    }
}

/// The cryptography rustls uses here: ring's. rustls 0.23.48 deprecates it for lacking
/// post-quantum key exchange, which only aws-lc-rs offers, at the cost of a C library
/// built in every CI run; X25519 and the NIST curves remain.
#[allow(deprecated)]
pub fn crypto_provider() -> rustls::crypto::CryptoProvider {
    rustls::crypto::ring::default_provider()
}

/// Makes rustls' ring provider the process's default, for clients (reqwest, built without
/// a provider of its own) that look for one; a second call changes nothing.
pub fn install_crypto_provider() {
    let _ = crypto_provider().install_default();
}

/// How long a client has to finish the handshake.
pub const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);
