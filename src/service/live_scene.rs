//! The scene of one chosen session, live over the Foxglove WebSocket protocol
//! (`serve --foxglove-addr ADDR`), on the `foxglove` crate's server.
//!
//! It follows the session named by `--foxglove-session`, or else the newest session
//! opened. Each of that session's decisions becomes one `foxglove.SceneUpdate` on
//! `/rowguard/scene`, the message the recordings carry, with the junction in every update
//! so that a viewer that connects late sees it. An update is built only while a viewer is
//! subscribed, on the planning thread of the followed session alone.

use super::api::DecisionOut;
use super::recording::SCENE_TOPIC;
use super::scene::{SceneBuilder, SceneFrame};
use crate::sensors::Frame;
use foxglove::messages::SceneUpdate;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};

/// Where the live scene is served, and whose (`--foxglove-addr`, `--foxglove-session`).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LiveSceneConfig {
    /// `HOST:PORT` of the WebSocket server (port 0 picks a free one); none: off.
    pub addr: Option<String>,
    /// The session to follow; none: the newest session opened.
    pub session: Option<String>,
}

/// Why the live scene could not start.
#[derive(Debug, thiserror::Error)]
pub enum LiveSceneError {
    /// The address is not `HOST:PORT`.
    #[error("--foxglove-addr {0:?}: expected HOST:PORT")]
    Address(String),
    /// The server could not bind or start.
    #[error("--foxglove-addr {addr}: {message}")]
    Start {
        /// The address.
        addr: String,
        /// What failed.
        message: String,
    },
}

/// The running live scene.
pub struct LiveScene {
    channel: foxglove::Channel<SceneUpdate>,
    /// The session followed (`None` until one is opened, when none was named).
    followed: Mutex<Option<String>>,
    /// Whether the session was named (it is then followed whatever opens later).
    named: bool,
    addr: SocketAddr,
    /// Kept so that the channel and the server last as long as the scene (a channel
    /// leaves its context when the context is dropped).
    _context: Arc<foxglove::Context>,
    _server: foxglove::WebSocketServerHandle,
}

impl LiveScene {
    /// Starts the WebSocket server of `config` on the current runtime.
    pub async fn start(config: &LiveSceneConfig) -> Result<Option<Self>, LiveSceneError> {
        let Some(addr) = &config.addr else {
            return Ok(None);
        };
        let (host, port) = addr
            .rsplit_once(':')
            .and_then(|(h, p)| Some((h.trim_matches(['[', ']']), p.parse::<u16>().ok()?)))
            .ok_or_else(|| LiveSceneError::Address(addr.clone()))?;
        // A host given by name is resolved here, so that `addr` names what was bound.
        let ip = tokio::net::lookup_host((host, port))
            .await
            .ok()
            .and_then(|mut found| found.next())
            .map(|a| a.ip())
            .ok_or_else(|| LiveSceneError::Start {
                addr: addr.clone(),
                message: format!("{host} does not resolve to an address"),
            })?;
        let context = foxglove::Context::new();
        let channel = context.channel_builder(SCENE_TOPIC).build::<SceneUpdate>();
        let server = foxglove::WebSocketServer::new()
            .name(concat!("rowguard ", env!("CARGO_PKG_VERSION")))
            .context(&context)
            .bind(ip.to_string(), port)
            .start()
            .await
            .map_err(|e| LiveSceneError::Start {
                addr: addr.clone(),
                message: e.to_string(),
            })?;
        let addr = SocketAddr::new(ip, server.port());
        Ok(Some(LiveScene {
            channel,
            followed: Mutex::new(config.session.clone()),
            named: config.session.is_some(),
            addr,
            _context: context,
            _server: server,
        }))
    }

    /// The address the server listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Notes that session `id` opened: it is followed unless one was named.
    pub fn opened(&self, id: &str) {
        if !self.named {
            *self.followed.lock().unwrap_or_else(|e| e.into_inner()) = Some(id.to_string());
        }
    }

    /// Whether an update of session `id` would be seen: it is followed and a viewer is
    /// subscribed.
    pub fn wants(&self, id: &str) -> bool {
        self.channel.has_sinks()
            && self
                .followed
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .as_deref()
                == Some(id)
    }

    /// Publishes the scene of `decision` on `frame` of session `id`, if it is wanted.
    pub fn show(&self, id: &str, builder: &SceneBuilder, frame: &Frame, decision: &DecisionOut) {
        if self.wants(id) {
            self.channel
                .log(&builder.update(&SceneFrame::of(frame), decision, true));
        }
    }
}

/// What a session hands its frames' jobs to show them live.
#[derive(Clone)]
pub struct LiveView {
    /// The live scene.
    pub scene: Arc<LiveScene>,
    /// The session's scene.
    pub builder: Arc<SceneBuilder>,
    /// The session's id.
    pub session_id: Arc<str>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(addr: &str) -> LiveSceneConfig {
        LiveSceneConfig {
            addr: Some(addr.into()),
            session: None,
        }
    }

    #[tokio::test]
    async fn a_host_by_name_is_reported_as_the_address_bound() {
        let live = LiveScene::start(&config("localhost:0"))
            .await
            .unwrap()
            .expect("an address was given");
        assert!(live.addr().ip().is_loopback(), "{}", live.addr());
        assert_ne!(live.addr().port(), 0);
        // The server is there: a TCP connection to the reported address is accepted.
        tokio::net::TcpStream::connect(live.addr()).await.unwrap();
    }

    #[tokio::test]
    async fn an_address_that_is_not_one_is_refused_by_name() {
        let e = LiveScene::start(&config("8765")).await.err().unwrap();
        assert!(e.to_string().contains("expected HOST:PORT"), "{e}");
        assert!(
            LiveScene::start(&LiveSceneConfig::default())
                .await
                .unwrap()
                .is_none()
        );
    }
}
