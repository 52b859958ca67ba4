//! Who calls the service: the named clients and their tokens, as the TOML's `[[clients]]`
//! or a clients file (`name:token` per line) gives them, and the [`Caller`] a request is
//! made by. A session belongs to the client that opened it; no other client can see it.

use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// The client a request comes from, once its token is checked.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Caller {
    /// The client's name (a metrics label: one of the configured names).
    pub client: Arc<str>,
    /// Whether it may list every client's sessions.
    pub admin: bool,
}

/// The name of the one client there is without authentication.
pub const ANONYMOUS: &str = "anonymous";

impl Caller {
    /// The caller of a service without tokens: one client, which sees all it opened.
    pub fn anonymous() -> Self {
        Caller {
            client: ANONYMOUS.into(),
            admin: true,
        }
    }

    /// A named caller.
    pub fn named(client: &str, admin: bool) -> Self {
        Caller {
            client: client.into(),
            admin,
        }
    }
}

/// One client as configured: its name, its bearer token, whether it is the operator.
#[derive(Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClientToken {
    /// 1 to 64 characters of `[A-Za-z0-9_.-]`: it labels the client's metrics.
    pub name: String,
    /// The client's bearer token (16 to 4096 printable ASCII characters).
    #[serde(skip_serializing)]
    pub token: String,
    /// May list every client's sessions.
    #[serde(default)]
    pub admin: bool,
}

impl std::fmt::Debug for ClientToken {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Never the secret itself.
        f.debug_struct("ClientToken")
            .field("name", &self.name)
            .field("admin", &self.admin)
            .finish()
    }
}

/// Why a client list was refused.
#[derive(Clone, Debug, thiserror::Error, PartialEq, Eq)]
pub enum ClientsError {
    /// A line of the clients file is not `name:token` or `name:token admin`.
    #[error("clients file line {line}: expected `name:token` or `name:token admin`")]
    BadLine {
        /// The line, from 1.
        line: usize,
    },
    /// A name is empty, too long or has characters a metrics label should not.
    #[error("client name {0:?}: 1 to 64 characters of A-Z a-z 0-9 _ . -")]
    BadName(String),
    /// Two clients share a name or a token.
    #[error("client {0:?}: its name or its token is another client's too")]
    Duplicate(String),
}

/// Whether `name` can label metrics.
fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"_.-".contains(&b))
}

/// Reads a clients file: one `name:token` per line, `name:token admin` for the operator,
/// `#` comments and blank lines ignored.
pub fn parse_clients(text: &str) -> Result<Vec<ClientToken>, ClientsError> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let bad = ClientsError::BadLine { line: i + 1 };
        let (name, rest) = line.split_once(':').ok_or(bad.clone())?;
        let mut words = rest.split_whitespace();
        let token = words.next().ok_or(bad.clone())?;
        let admin = match (words.next(), words.next()) {
            (None, _) => false,
            (Some("admin"), None) => true,
            _ => return Err(bad),
        };
        out.push(ClientToken {
            name: name.trim().to_string(),
            token: token.to_string(),
            admin,
        });
    }
    Ok(out)
}

/// Checks names (valid, distinct) and tokens (distinct); token strength is the
/// authenticator's check.
pub fn check_clients(clients: &[ClientToken]) -> Result<(), ClientsError> {
    for (i, c) in clients.iter().enumerate() {
        if !valid_name(&c.name) {
            return Err(ClientsError::BadName(c.name.clone()));
        }
        if clients[..i]
            .iter()
            .any(|o| o.name == c.name || o.token == c.token)
        {
            return Err(ClientsError::Duplicate(c.name.clone()));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clients_file_names_each_client_and_its_operator() {
        let text = "# fleet\nfleet-a:aaaaaaaaaaaaaaaaaaaa\n\n  ops:bbbbbbbbbbbbbbbbbbbb admin\n";
        let clients = parse_clients(text).unwrap();
        assert_eq!(clients.len(), 2);
        assert_eq!(
            (clients[0].name.as_str(), clients[0].admin),
            ("fleet-a", false)
        );
        assert_eq!((clients[1].name.as_str(), clients[1].admin), ("ops", true));
        assert!(check_clients(&clients).is_ok());
        assert!(!format!("{clients:?}").contains("aaaa"));
        for (bad, line) in [
            ("no-colon-here", 1),
            ("a:", 1),
            ("a:tok extra", 1),
            ("a:tok admin x", 1),
        ] {
            assert_eq!(parse_clients(bad), Err(ClientsError::BadLine { line }));
        }
        let twice = parse_clients("a:aaaaaaaaaaaaaaaaaaaa\na:cccccccccccccccccccc").unwrap();
        assert!(matches!(
            check_clients(&twice),
            Err(ClientsError::Duplicate(_))
        ));
        let shared = parse_clients("a:aaaaaaaaaaaaaaaaaaaa\nb:aaaaaaaaaaaaaaaaaaaa").unwrap();
        assert!(check_clients(&shared).is_err());
        let label = parse_clients("a b:aaaaaaaaaaaaaaaaaaaa").unwrap();
        assert!(matches!(
            check_clients(&label),
            Err(ClientsError::BadName(_))
        ));
    }
}
