//! One scenario of a suite, decision by decision, under one planner (the FSM unless
//! named): what the simulator's
//! vehicles did (place, speed, arrival), what the observation showed of each approach
//! (zone, motion, order, the perceived arrival of its track), what the ego was told and
//! why; what fusion detected, which road users the safety check tested and with what
//! time gaps, where each pedestrian was, and every collision and near miss of the ego as
//! it happened. For tracing a deadlock or a collision that a suite run reports.
//!
//! ```sh
//! cargo run --release --example trace_scenario -- 2026 1000 501            # sensors path
//! cargo run --release --example trace_scenario -- 2026 1000 501 objects    # object lists
//! cargo run --release --example trace_scenario -- 2026 1000 501 sensors pomcp
//! cargo run --release --example trace_scenario -- 2026 1000 174 sensors fsm --standing-yields
//! cargo run --release --example trace_scenario -- 2026 1000 901 sensors fsm --stress
//! ```
//!
//! COUNT is the suite's size (`rowguard suite --scenarios`): a suite's adversarial third
//! comes first, so scenario INDEX is the same one only in a suite of the same size.

use anyhow::{Context, bail};
use rowguard::eval::suite::{PerceptionPath, ResearchReading, SuiteConfig, scenario_session};
use rowguard::eval::{ClosedLoop, DecisionRecord};
use rowguard::pipeline::{PlannerKind, QmdpCache, SessionPipeline, StepResult};
use rowguard::pomdp::right_of_way::{RowObservation, VehicleView};
use rowguard::sensors::Frame;
use rowguard::sim::scenario::{self, GeneratorConfig, SuiteSeed};
use rowguard::sim::stress::stress_suite;
use rowguard::sim::{DEADLOCK_TIME_CAP_S, Encounter, World};
use std::sync::Arc;

/// A time, or `-` for none.
fn time(t: Option<f64>) -> String {
    t.map_or("-".to_string(), |t| format!("{t:.2}"))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(seed), Some(count), Some(index)) = (args.first(), args.get(1), args.get(2)) else {
        bail!(
            "usage: trace_scenario SEED COUNT INDEX [sensors|objects] [fsm|qmdp|pomcp|despot] [--stress] [--standing-yields] [--interpolate-arrivals] [--wave-by-place]"
        );
    };
    let seed: SuiteSeed = seed.parse().map_err(anyhow::Error::msg)?;
    let count: usize = count.parse().context("COUNT is a number of scenarios")?;
    let index: usize = index.parse().context("INDEX is a scenario's number")?;
    let perception_path = match args.get(3).map(String::as_str) {
        None | Some("sensors") => PerceptionPath::Sensors,
        Some("objects") => PerceptionPath::Objects,
        Some(other) => bail!("perception path {other:?} is neither sensors nor objects"),
    };
    let planner: PlannerKind = match args.get(4) {
        Some(name) => name.parse().map_err(anyhow::Error::msg)?,
        None => PlannerKind::Fsm,
    };
    let mut config = SuiteConfig {
        perception_path,
        ..SuiteConfig::default()
    };
    // The suite's research readings, as its flags name them, and `--stress` for the
    // stress suite (`rowguard suite --suite stress`, with its time cap).
    let mut stress = false;
    for flag in args.iter().skip(5) {
        if flag == "--stress" {
            stress = true;
            config.sim.time_cap = DEADLOCK_TIME_CAP_S;
        } else if let Some(reading) = ResearchReading::ALL.iter().find(|r| r.flag() == flag) {
            reading.enable(&mut config);
        } else {
            let flags: Vec<&str> = ResearchReading::ALL.iter().map(|r| r.flag()).collect();
            bail!("{flag:?} is none of --stress, {}", flags.join(", "));
        }
    }
    let scenarios = if stress {
        stress_suite(&GeneratorConfig::default(), seed, count)
    } else {
        scenario::suite(&GeneratorConfig::default(), seed, count)
    };
    let sc = scenarios
        .get(index)
        .context("no such scenario in a suite that size")?;
    println!("scenario {index}, {}: {}", planner.name(), sc.describe());
    let cache = QmdpCache::default();
    let mut run = ClosedLoop::new(sc, &config);
    let conflicts = Arc::new(run.world().conflicts.clone());
    let mut pipeline = scenario_session(sc, planner, &config.session, conflicts, &cache)?;
    for cw in &pipeline.safety().corridor().crosswalks {
        println!(
            "crosswalk {:?} (entry {}) on the ego's path {:.1}..{:.1}",
            cw.road, cw.entry, cw.ego.0, cw.ego.1
        );
    }
    while run.next_decision() {
        let frame = run.frame();
        let mut lines = sensed(&pipeline, &frame, run.world());
        let obs = pipeline.perceive(&frame);
        lines.extend(tested(&pipeline));
        let step = pipeline.step(&obs, run.world().time)?;
        let world = run.world();
        let ego = &world.vehicles[0];
        println!(
            "t {:5.1} | ego s {:6.1} v {:4.1} arrived {} (seen {}) | {:?}{} | {}",
            world.time,
            ego.s,
            ego.v,
            time(ego.arrived_at),
            time(pipeline.perception().ego_arrival()),
            step.action,
            if step.safety.veto.is_some() {
                " (check)"
            } else {
                ""
            },
            step.explanation.text,
        );
        for line in vehicles(world, &pipeline, &obs) {
            println!("        {line}");
        }
        for line in &lines {
            println!("        {line}");
        }
        for line in judged(&step, world) {
            println!("        {line}");
        }
        let (hits, misses) = (world.collisions.len(), world.near_misses.len());
        run.apply(DecisionRecord::of_step(&step), &|_| None);
        for line in encounters(run.world(), hits, misses) {
            println!("  !! {line}");
        }
    }
    // Every collision, those after the ego's last decision (it had cleared) included; no
    // near misses.
    let world = run.world();
    for line in encounters(world, 0, world.near_misses.len()) {
        println!("in all: {line}");
    }
    Ok(())
}

/// What fusion made of `frame` before the tracks step: each detection, the crosswalks the
/// scan could not see, and the lidar returns on each pedestrian of `world`.
fn sensed(pipeline: &SessionPipeline, frame: &Frame, world: &World) -> Vec<String> {
    // One decoding of the frame serves the detections and the returns counted below.
    let scan = pipeline.fusion().scan(frame);
    let fused = pipeline.fusion().detect_scan(&scan);
    let mut lines: Vec<String> = fused
        .detections
        .iter()
        .map(|d| {
            format!(
                "detects {:?} {:?} at ({:.1}, {:.1}), {} points",
                d.source, d.class, d.position.x, d.position.y, d.points
            )
        })
        .collect();
    if !fused.occluded_crosswalks.is_empty() {
        lines.push(format!(
            "crosswalks hidden: {:?}",
            fused.occluded_crosswalks
        ));
    }
    for p in 0..world.pedestrians.len() {
        let at = scan.pose.to_vehicle(world.pedestrian_position(p));
        let on = scan
            .points
            .iter()
            .filter(|q| (q.x as f64 - at.0).hypot(q.y as f64 - at.1) < 0.6 && q.z > 0.2)
            .count();
        lines.push(format!("lidar returns on ped {p}: {on}"));
    }
    lines
}

/// Each simulated vehicle still in play in `world` (place, speed, arrival) and what the
/// observation `obs` showed of its approach.
fn vehicles(world: &World, pipeline: &SessionPipeline, obs: &RowObservation) -> Vec<String> {
    let mut lines = Vec::new();
    for v in world.vehicles.iter().skip(1).filter(|v| !v.cleared()) {
        let slot = pipeline.model().slot_of(v.approach);
        let view = match slot.map(|k| (obs.vehicles[k], pipeline.seen_tracks().vehicles[k])) {
            _ if obs.dropout => "dropout".to_string(),
            Some((
                VehicleView::Seen {
                    zone,
                    moving,
                    order,
                    ..
                },
                track,
            )) => format!(
                "zone {zone:2} moving {moving:5} {order:?} (track {}, arrived {})",
                track.map_or("-".to_string(), |id| id.to_string()),
                time(track.and_then(|id| pipeline.perception().arrival_of(id)))
            ),
            Some((view, _)) => format!("{view:?}"),
            None => "no slot".to_string(),
        };
        lines.push(format!(
            "#{} {:?} {:?}: s {:6.1} v {:4.1} arrived {} | {view}",
            v.id,
            v.approach,
            v.route,
            v.s,
            v.v,
            time(v.arrived_at),
        ));
    }
    lines
}

/// Each road user the check tested at `step` with its gap, and where each pedestrian of
/// `world` was.
fn judged(step: &StepResult, world: &World) -> Vec<String> {
    let gaps = step
        .safety
        .gaps
        .iter()
        .map(|g| format!("gap {:?} at {:?}: {:.2} s", g.threat, g.area, g.gap_s));
    let people = world.pedestrians.iter().enumerate().map(|(p, ped)| {
        let (x, y) = world.pedestrian_position(p);
        let on = if world.pedestrian_on_crosswalk(p) {
            "on the crosswalk"
        } else {
            "off it"
        };
        format!(
            "ped {p} {:?}: at ({x:6.1}, {y:6.1}) walked {:4.1} {on}",
            ped.road, ped.walked
        )
    });
    gaps.chain(people).collect()
}

/// The road users the safety check will judge the next step on.
fn tested(pipeline: &SessionPipeline) -> Vec<String> {
    let Some(scene) = pipeline.pending_scene() else {
        return Vec::new();
    };
    scene
        .users
        .iter()
        .map(|u| {
            format!(
                "sees {:?} {} at ({:.1}, {:.1}) v ({:.1}, {:.1})",
                u.class, u.id, u.position.0, u.position.1, u.velocity.0, u.velocity.1
            )
        })
        .collect()
}

/// The ego's collisions and near misses of `world` from the `hits`-th and `misses`-th on.
fn encounters(world: &World, hits: usize, misses: usize) -> Vec<String> {
    // A near miss that became a collision leaves the list, so it may be shorter now.
    fn tail(list: &[Encounter], from: usize) -> &[Encounter] {
        list.get(from..).unwrap_or(&[])
    }
    let collisions = tail(&world.collisions, hits)
        .iter()
        .map(|e| ("COLLISION", e));
    let near_misses = tail(&world.near_misses, misses)
        .iter()
        .map(|e| ("near miss", e));
    collisions
        .chain(near_misses)
        .filter(|(_, e)| e.involves_ego())
        .map(|(kind, e)| {
            let with = match (e.other_vehicle, e.pedestrian) {
                (Some(v), _) => format!("vehicle #{v}"),
                (_, Some(p)) => format!("pedestrian {p}"),
                _ => "?".to_string(),
            };
            format!(
                "{kind} at t {:.2}: vehicle #{} with {with}, {:.2} m",
                e.time, e.vehicle, e.distance
            )
        })
        .collect()
}
