//! One scenario of a suite, decision by decision, under one planner (the FSM unless
//! named): what the simulator's
//! vehicles did (place, speed, arrival), what the observation showed of each approach
//! (zone, motion, order, the perceived arrival of its track), what the ego was told and
//! why. For tracing a deadlock or a collision that a suite run reports.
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
use rowguard::pipeline::{PlannerKind, QmdpCache};
use rowguard::pomdp::right_of_way::VehicleView;
use rowguard::sim::DEADLOCK_TIME_CAP_S;
use rowguard::sim::scenario::{self, GeneratorConfig, SuiteSeed};
use rowguard::sim::stress::stress_suite;
use std::sync::Arc;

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
    let time = |t: Option<f64>| t.map_or("-".to_string(), |t| format!("{t:.2}"));
    while run.next_decision() {
        let obs = pipeline.perceive(&run.frame());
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
            println!(
                "        #{} {:?} {:?}: s {:6.1} v {:4.1} arrived {} | {view}",
                v.id,
                v.approach,
                v.route,
                v.s,
                v.v,
                time(v.arrived_at),
            );
        }
        run.apply(DecisionRecord::of_step(&step), &|_| None);
    }
    Ok(())
}
