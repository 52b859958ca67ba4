//! One whole decision per planner: perception, belief update, plan and safety check of a
//! session's pipeline, on recorded frames with three vehicles in view.
//!
//! The frames are `rowguard record --scenario 1` (paper60's scenario 1, the objects path,
//! the ego driven by the oracle): one frame a second. A session decides the recording
//! from its start; only the frames with exactly three vehicles in view are timed, so each
//! timed decision starts from the belief and search tree the session really had there.
//!
//! Run with `cargo bench --bench decision`; figures go in `docs/PERFORMANCE.md`.

use criterion::{Criterion, criterion_group, criterion_main};
use rowguard::eval::ClosedLoop;
use rowguard::eval::suite::{PerceptionPath, SuiteConfig, scenario_session};
use rowguard::intersection::ConflictTable;
use rowguard::pipeline::{PlannerKind, QmdpCache, SessionDefaults, SessionPipeline};
use rowguard::sensors::{Frame, ObjectClass};
use rowguard::sim::scenario::{self, GeneratorConfig, Scenario, SuiteSeed};
use std::hint::black_box;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The recorded scenario: paper60's scenario 1 (up to three vehicles in view).
const SCENARIO: usize = 1;
/// Vehicles in view on a timed frame.
const IN_VIEW: usize = 3;

fn vehicles_in_view(frame: &Frame) -> usize {
    frame.objects.as_ref().map_or(0, |list| {
        list.objects
            .iter()
            .filter(|o| o.class != ObjectClass::Pedestrian)
            .count()
    })
}

/// A session's pipeline for `scenario` under `kind`, as the suite builds it.
fn session(
    scenario: &Scenario,
    kind: PlannerKind,
    conflicts: &Arc<ConflictTable>,
    cache: &QmdpCache,
) -> SessionPipeline {
    scenario_session(
        scenario,
        kind,
        &SessionDefaults::default(),
        conflicts.clone(),
        cache,
    )
    .expect("the default pipeline builds")
}

fn decision(c: &mut Criterion) {
    let list = scenario::suite(
        &GeneratorConfig::default(),
        SuiteSeed::Paper60,
        SCENARIO + 1,
    );
    let scenario = &list[SCENARIO];
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let frames = ClosedLoop::oracle_frames(scenario, &config);
    let timed = frames
        .iter()
        .filter(|f| vehicles_in_view(f) == IN_VIEW)
        .count();
    assert!(
        timed > 0,
        "the recording has frames with {IN_VIEW} vehicles in view"
    );
    let conflicts = Arc::new(ConflictTable::new(&config.sim.layout));
    let cache = QmdpCache::default();

    let mut g = c.benchmark_group("decision");
    g.measurement_time(Duration::from_secs(5));
    for kind in [
        PlannerKind::Fsm,
        PlannerKind::Qmdp,
        PlannerKind::Pomcp,
        PlannerKind::Despot,
    ] {
        let mut pipeline = session(scenario, kind, &conflicts, &cache);
        let mut next = 0;
        g.bench_function(kind.name(), |b| {
            b.iter_custom(|iters| {
                let mut spent = Duration::ZERO;
                let mut done = 0;
                while done < iters {
                    if next == frames.len() {
                        pipeline = session(scenario, kind, &conflicts, &cache);
                        next = 0;
                    }
                    let frame = &frames[next];
                    next += 1;
                    let start = Instant::now();
                    let obs = pipeline.perceive(frame);
                    let step = pipeline.step(&obs, frame.timestamp_s).expect("a step");
                    let took = start.elapsed();
                    black_box(step);
                    if vehicles_in_view(frame) == IN_VIEW {
                        spent += took;
                        done += 1;
                    }
                }
                spent
            })
        });
    }
    g.finish();
}

criterion_group!(benches, decision);
criterion_main!(benches);
