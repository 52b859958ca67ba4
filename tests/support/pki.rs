//! A throwaway PKI for TLS tests: a CA and a `localhost` certificate it signed, written
//! to a fresh folder that is removed again. Included by the test crates that need it.

use rowguard::service::TlsSettings;
use std::path::PathBuf;

/// A CA and a server certificate for `localhost`, written to a fresh folder.
pub struct TestPki {
    /// The folder.
    pub dir: PathBuf,
    /// The CA certificate, PEM.
    pub ca_pem: String,
    /// The server's certificate and key files.
    pub settings: TlsSettings,
}

impl TestPki {
    /// A new CA and certificate under a folder named after `name`.
    pub fn new(name: &str) -> Self {
        use rcgen::{BasicConstraints, CertificateParams, IsCa, Issuer, KeyPair};
        let dir = std::env::temp_dir().join(format!("rowguard-tls-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let ca_key = KeyPair::generate().unwrap();
        let mut ca_params = CertificateParams::new(Vec::<String>::new()).unwrap();
        ca_params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        let ca = ca_params.self_signed(&ca_key).unwrap();
        let issuer = Issuer::new(ca_params, ca_key);
        let key = KeyPair::generate().unwrap();
        let leaf = CertificateParams::new(vec!["localhost".to_string()])
            .unwrap()
            .signed_by(&key, &issuer)
            .unwrap();
        let settings = TlsSettings {
            cert: dir.join("server.pem"),
            key: dir.join("server.key"),
        };
        std::fs::write(&settings.cert, leaf.pem()).unwrap();
        std::fs::write(&settings.key, key.serialize_pem()).unwrap();
        TestPki {
            dir,
            ca_pem: ca.pem(),
            settings,
        }
    }
}

impl Drop for TestPki {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
