//! Counts the heap an idle session's pipeline holds, per planner and per stage, with a
//! counting allocator: what `scripts/session_memory.py` measures as resident memory from
//! outside, broken down from inside (docs/PERFORMANCE.md, "Memory per idle session").
//!
//! Usage: `cargo run --release --example session_heap [SESSIONS]` (default 200).

use rowguard::fusion::SensorFusion;
use rowguard::intersection::{Approach, ConflictTable, Control, Layout, Route};
use rowguard::perception::ObjectPerception;
use rowguard::pipeline::{PlausibilityCheck, QmdpCache};
use rowguard::pomdp::right_of_way::RowContext;
use rowguard::safety::SafetyCheck;
use rowguard::sensors::{EgoState, EgoVehicle, Frame, ObjectClass, ObjectList, TrackedObject};
use rowguard::{PlannerKind, RowModel, SessionDefaults, SessionPipeline};
use std::alloc::{GlobalAlloc, Layout as AllocLayout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicIsize, Ordering};

/// The system allocator, counting the bytes live.
struct Counting;

static LIVE: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: AllocLayout) -> *mut u8 {
        LIVE.fetch_add(layout.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: AllocLayout) {
        LIVE.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: AllocLayout, new_size: usize) -> *mut u8 {
        LIVE.fetch_add(
            new_size as isize - layout.size() as isize,
            Ordering::Relaxed,
        );
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOC: Counting = Counting;

/// KiB live per item of what `make` builds, `n` of them kept alive together.
fn kib_each<T>(n: usize, mut make: impl FnMut(usize) -> T) -> f64 {
    let before = LIVE.load(Ordering::Relaxed);
    let kept: Vec<T> = (0..n).map(&mut make).collect();
    let after = LIVE.load(Ordering::Relaxed);
    drop(kept);
    (after - before) as f64 / n as f64 / 1024.0
}

/// The frame `session_memory.py` sends at step `t`: the ego coming up from the south, one
/// car from the east.
fn frame(t: usize) -> Frame {
    let t = t as f64;
    Frame {
        timestamp_s: t,
        ego: EgoState {
            x: 1.75,
            y: -30.0 + 4.0 * t,
            speed: 4.0,
            heading: std::f64::consts::FRAC_PI_2,
        },
        objects: Some(ObjectList {
            objects: vec![TrackedObject::moving(
                1,
                ObjectClass::Car,
                (25.0 - 4.0 * t, 1.75),
                (-4.0, 0.0),
            )],
            ..ObjectList::default()
        }),
        ..Frame::default()
    }
}

fn main() -> anyhow::Result<()> {
    let n: usize = match std::env::args().nth(1) {
        Some(a) => a.parse()?,
        None => 200,
    };
    let defaults = SessionDefaults::default();
    let layout = Layout::default();
    let conflicts = Arc::new(ConflictTable::new(&layout));
    let context = RowContext {
        control: Control::AllWayStop,
        ego_approach: Approach::South,
        ego_route: Route::Straight,
    };
    let model = || RowModel::with_conflicts(context, defaults.model.clone(), conflicts.clone());
    let cache = QmdpCache::default();
    println!("stage | KiB each ({n} kept)");
    println!("---|---");
    let stages: [(&str, f64); 4] = [
        (
            "safety check",
            kib_each(n, |_| {
                SafetyCheck::new(
                    defaults.safety.clone(),
                    &conflicts,
                    context.control,
                    (context.ego_approach, context.ego_route),
                    EgoVehicle::default(),
                )
            }),
        ),
        (
            "perception",
            kib_each(n, |_| {
                ObjectPerception::new(&layout, defaults.model.step_seconds)
            }),
        ),
        (
            "fusion",
            kib_each(n, |_| SensorFusion::new(&layout, defaults.fusion.clone())),
        ),
        (
            "plausibility",
            kib_each(n, |_| {
                PlausibilityCheck::new(
                    &layout,
                    context.ego_approach,
                    context.ego_route,
                    defaults.plausibility.clone(),
                )
            }),
        ),
    ];
    for (name, kib) in stages {
        println!("{name} | {kib:.1}");
    }
    for kind in [
        PlannerKind::Fsm,
        PlannerKind::Qmdp,
        PlannerKind::Pomcp,
        PlannerKind::Despot,
    ] {
        // Solve QMDP's components once, outside the count, as the server's warm-up does.
        SessionPipeline::new(kind, model(), 0, &defaults, &cache)?;
        let fresh = kib_each(n, |i| {
            SessionPipeline::new(kind, model(), i as u64, &defaults, &cache).unwrap()
        });
        let idle = kib_each(n, |i| {
            let mut p = SessionPipeline::new(kind, model(), i as u64, &defaults, &cache).unwrap();
            for t in 0..3 {
                let f = frame(t);
                let obs = p.perceive(&f);
                p.step(&obs, f.timestamp_s).unwrap();
            }
            p
        });
        println!("{} pipeline, new | {fresh:.1}", kind.name());
        println!("{} pipeline, after 3 frames | {idle:.1}", kind.name());
    }
    Ok(())
}
