//! What the fuzz targets share: one decision core with an open session, and `ingest`,
//! which sends a decoded frame through the whole service path (validation, the
//! timestamp check, fusion, perception, the belief, the planner) and checks what comes
//! back.

use rowguard::intersection::{Approach, Control, Route};
use rowguard::pipeline::PlannerKind;
use rowguard::sensors::Frame;
use rowguard::service::{
    CoreConfig, CreateSession, DecisionService, IntersectionContext, ServiceError, SessionSettings,
};
use std::cell::RefCell;

/// The core, the runtime that drives it, the session frames go to, and a count.
struct Harness {
    runtime: tokio::runtime::Runtime,
    core: DecisionService,
    session: Option<String>,
    frames: u64,
}

thread_local! {
    static HARNESS: RefCell<Harness> = RefCell::new(Harness::new());
}

/// A fresh session every this many inputs, so that no session's state grows for ever.
const FRAMES_PER_SESSION: u64 = 32;

impl Harness {
    fn new() -> Self {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .build()
            .expect("a runtime");
        let core = DecisionService::new(CoreConfig {
            compute_threads: 1,
            warm_up: false,
            frame_rate_hz: 0.0,
            // The deadline is for drivers; here every frame should be decided.
            deadline_ms: 10_000.0,
            ..CoreConfig::default()
        })
        .expect("a core");
        Harness {
            runtime,
            core,
            session: None,
            frames: 0,
        }
    }

    /// The session for a frame at `timestamp_s`: the current one, or a fresh one when
    /// the current one is old or has seen a later frame (so that most inputs are judged on
    /// more than their timestamp; the timestamp rule has its own tests).
    fn session(&mut self, timestamp_s: f64) -> String {
        let behind = self.session.as_ref().is_some_and(|id| {
            self.core
                .get_session(id)
                .ok()
                .and_then(|s| s.last_timestamp_s)
                .is_some_and(|last| timestamp_s <= last)
        });
        if (behind || self.frames % FRAMES_PER_SESSION == 0)
            && let Some(old) = self.session.take()
        {
            self.core.close_session(&old).expect("the session is open");
        }
        if self.session.is_none() {
            let request = CreateSession {
                planner: PlannerKind::Fsm,
                settings: SessionSettings {
                    particles: Some(64),
                    ..SessionSettings::default()
                },
                context: IntersectionContext {
                    control: Control::AllWayStop,
                    ego_approach: Approach::South,
                    ego_route: Route::Straight,
                    ego_vehicle: Default::default(),
                },
            };
            let info = self
                .runtime
                .block_on(self.core.create_session(request))
                .expect("an FSM session opens");
            self.session = Some(info.session_id);
        }
        self.frames += 1;
        self.session.clone().expect("just opened")
    }
}

/// Sends `frame` through the service path and checks the answer: a decision is
/// well-formed and never GO while degraded; a rejection is a client error that names
/// what is wrong, never an internal fault, and leaves the session's frame count as it was.
pub fn ingest(frame: Frame) {
    HARNESS.with(|h| {
        let mut h = h.borrow_mut();
        let id = h.session(frame.timestamp_s);
        let before = h.core.get_session(&id).expect("open").frames;
        let result = h.runtime.block_on(h.core.decide(&id, frame));
        let after = h.core.get_session(&id).expect("open").frames;
        if std::env::var_os("ROWGUARD_FUZZ_OUTCOMES").is_some() {
            // For replaying a corpus (`-runs=0`): how far each input got.
            let outcome = match &result {
                Ok(d) if d.degraded => "decided-degraded",
                Ok(_) => "decided",
                Err(_) => "rejected",
            };
            eprintln!("outcome: {outcome}");
        }
        match result {
            Ok(d) => {
                assert_eq!(after, before + 1);
                assert!(d.confidence.is_finite() && (0.0..=1.0).contains(&d.confidence));
                assert!(
                    !(d.degraded && d.action == rowguard::pomdp::right_of_way::RowAction::Go),
                    "GO while degraded: {}",
                    d.reason
                );
            }
            Err(e) => {
                assert_eq!(after, before, "a rejected frame changed the session: {e}");
                match e {
                    ServiceError::InvalidArgument(m) | ServiceError::TooLarge(m) => {
                        assert!(m.starts_with("frame."), "{m}")
                    }
                    other => panic!("a frame got {other:?}"),
                }
            }
        }
    })
}
