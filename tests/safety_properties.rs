//! The safety invariant, property-tested on the service core that both transports use:
//! the service never answers GO while the pipeline is degraded, and it is degraded
//! whenever no fresh data came within the staleness bound. On the same random sessions,
//! the right-of-way belief keeps its invariants (particle count, effective sample size,
//! probabilities that are probabilities).

use proptest::prelude::*;
use rowguard::intersection::{Approach, Control, Route};
use rowguard::pipeline::{DEFAULT_STALENESS_S, PlannerKind};
use rowguard::pomdp::right_of_way::RowAction;
use rowguard::sensors::{EgoState, Frame, ObjectClass, ObjectList, TrackedObject};
use rowguard::service::{
    Caller, CoreConfig, CreateSession, DecisionService, IntersectionContext, SessionSettings,
};
use std::sync::OnceLock;

/// One core for every case (QMDP solves its components once).
fn core() -> &'static (tokio::runtime::Runtime, DecisionService) {
    static CORE: OnceLock<(tokio::runtime::Runtime, DecisionService)> = OnceLock::new();
    CORE.get_or_init(|| {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_time()
            .build()
            .unwrap();
        let core = DecisionService::new(CoreConfig {
            warm_up: false,
            frame_rate_hz: 0.0,
            client_frame_rate_hz: 0.0,
            // Every case opens a session on this one core, after others' missed
            // deadlines: admission at capacity is not what is tested here.
            admit_below: 0.0,
            ..CoreConfig::default()
        })
        .unwrap();
        (runtime, core)
    })
}

/// What one frame carries.
#[derive(Clone, Debug)]
enum Data {
    /// An object list with these vehicles, (x, y, vx, vy).
    Objects(Vec<(f64, f64, f64, f64)>),
    /// Nothing: a dropout.
    Dropout,
}

fn data() -> impl Strategy<Value = Data> {
    prop_oneof![
        2 => prop::collection::vec(
            (-40.0..40.0f64, -40.0..40.0f64, -12.0..12.0f64, -12.0..12.0f64),
            0..4
        )
        .prop_map(Data::Objects),
        1 => Just(Data::Dropout),
    ]
}

fn planner() -> impl Strategy<Value = PlannerKind> {
    prop_oneof![
        Just(PlannerKind::Fsm),
        Just(PlannerKind::Qmdp),
        Just(PlannerKind::Pomcp),
        Just(PlannerKind::Despot),
    ]
}

fn frame(t: f64, y: f64, speed: f64, data: &Data) -> Frame {
    let objects = match data {
        Data::Dropout => None,
        Data::Objects(v) => Some(ObjectList {
            objects: v
                .iter()
                .enumerate()
                .map(|(k, &(x, y, vx, vy))| {
                    TrackedObject::moving(k as u64 + 1, ObjectClass::Car, (x, y), (vx, vy))
                })
                .collect(),
            ..ObjectList::default()
        }),
    };
    Frame {
        timestamp_s: t,
        ego: EgoState {
            x: 1.75,
            y,
            speed,
            heading: std::f64::consts::FRAC_PI_2,
        },
        objects,
        ..Frame::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, ..ProptestConfig::default() })]

    #[test]
    fn never_go_while_degraded(
        kind in planner(),
        tight_deadline in prop::bool::weighted(0.3),
        seed in 0u64..1000,
        particles in 32u32..800,
        steps in prop::collection::vec((0.05..3.0f64, -40.0..6.0f64, 0.0..14.0f64, data()), 1..24),
    ) {
        let (runtime, core) = core();
        let caller = Caller::anonymous();
        let session = runtime.block_on(core.create_session(&caller, CreateSession {
            session_id: None,
            planner: kind,
            settings: SessionSettings {
                seed,
                simulations: Some(200),
                particles: Some(particles),
                // A deadline few planners meet: most answers are the deadline fallback
                // (an answer ready when the timer fires is still taken).
                deadline_ms: Some(if tight_deadline { 0.001 } else { 1_000.0 }),
                ..SessionSettings::default()
            },
            context: IntersectionContext {
                control: Control::AllWayStop,
                ego_approach: Approach::South,
                ego_route: Route::Straight,
                ego_vehicle: Default::default(),
                junction: Default::default(),
            },
        })).unwrap();
        let id = session.session_id;
        let (mut t, mut fresh) = (0.0, None::<f64>);
        for (dt, y, speed, data) in &steps {
            t += dt;
            let d = runtime.block_on(core.decide(&caller, &id, frame(t, *y, *speed, data))).unwrap();
            if !matches!(data, Data::Dropout) {
                fresh = Some(t);
            }
            let stale = fresh.is_none_or(|f| t - f > DEFAULT_STALENESS_S);
            if d.degraded {
                prop_assert_ne!(d.action, RowAction::Go, "GO while degraded: {}", d.reason);
                prop_assert_eq!(d.confidence, 0.0);
            }
            if stale {
                prop_assert!(d.degraded, "stale data at {} but not degraded: {}", t, d.reason);
            }
            if d.reason.contains("deadline") {
                prop_assert!(d.degraded, "a missed deadline not flagged: {}", d.reason);
            }
            // After a missed deadline the frame's job may not have run yet.
            let Some(belief) = core.get_session(&caller, &id).unwrap().belief else {
                prop_assert!(tight_deadline, "no belief after a decided frame");
                continue;
            };
            prop_assert_eq!(belief.particles, particles);
            let ess = belief.effective_sample_size;
            prop_assert!(ess >= 1.0 - 1e-9 && ess <= f64::from(particles) + 1e-6, "ESS {}", ess);
            prop_assert!((0.0..=1.0).contains(&belief.slippery), "{}", belief.slippery);
            for u in &belief.road_users {
                prop_assert!((0.0..=1.0 + 1e-9).contains(&u.presence), "{:?}", u);
                let mass = [u.yield_, u.proceed, u.turn_across];
                prop_assert!(mass.iter().all(|p| (0.0..=1.0 + 1e-9).contains(p)), "{:?}", u);
                let total: f64 = mass.iter().sum();
                prop_assert!(total < 1e-9 || (total - 1.0).abs() < 1e-6, "{:?}", u);
            }
        }
        core.close_session(&caller, &id).unwrap();
    }
}
