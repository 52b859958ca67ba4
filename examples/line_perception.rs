//! How the perception stage reads vehicles at their stop line, over a suite's scenarios
//! run under the FSM:
//!
//! - every decision at which another vehicle stands with its front within 1.5 m short of
//!   its line (and alone on its approach) counts the view its approach got: the zone and
//!   motion the observation says, or occluded, absent, dropout;
//! - each vehicle's arrival time as perception recorded it, against the simulator's, and
//!   the arrival order against the ego's that the observation gave, against the order of
//!   the simulator's times (the first decision at which both are known).
//!
//! ```sh
//! cargo run --release --example line_perception -- 2026 300            # sensors path
//! cargo run --release --example line_perception -- 2026 300 objects    # object lists
//! cargo run --release --example line_perception -- 2026 300 sensors interpolate
//! ```
//!
//! `interpolate` turns on `PerceptionSettings::interpolate_arrivals` (docs/MODEL.md).
//!
//! docs/RESULTS.md ("Standing at the line") records its output before and after the
//! perception stage read such vehicles from their place rather than their velocity.

use anyhow::{Context, bail};
use rowguard::eval::suite::{PerceptionPath, SuiteConfig, scenario_session};
use rowguard::eval::{ClosedLoop, DecisionRecord};
use rowguard::intersection::TIE_WINDOW;
use rowguard::pipeline::{PlannerKind, QmdpCache, SessionPipeline};
use rowguard::pomdp::right_of_way::{Order, VehicleView};
use rowguard::sim::scenario::{self, GeneratorConfig, SuiteSeed};
use std::collections::BTreeMap;
use std::sync::Arc;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(seed), Some(count)) = (args.first(), args.get(1)) else {
        bail!("usage: line_perception SEED COUNT [sensors|objects] [interpolate]");
    };
    let seed: SuiteSeed = seed.parse().map_err(anyhow::Error::msg)?;
    let count: usize = count.parse().context("COUNT is a number of scenarios")?;
    let perception_path = match args.get(2).map(String::as_str) {
        None | Some("sensors") => PerceptionPath::Sensors,
        Some("objects") => PerceptionPath::Objects,
        Some(other) => bail!("perception path {other:?} is neither sensors nor objects"),
    };
    let mut config = SuiteConfig {
        perception_path,
        ..SuiteConfig::default()
    };
    config.session.perception.interpolate_arrivals = match args.get(3).map(String::as_str) {
        None => false,
        Some("interpolate") => true,
        Some(other) => bail!("{other:?}: the fourth argument is `interpolate` or nothing"),
    };
    let cache = QmdpCache::default();
    let mut views: BTreeMap<String, usize> = BTreeMap::new();
    let mut arrivals = Arrivals::default();
    for (index, sc) in scenario::suite(&GeneratorConfig::default(), seed, count)
        .iter()
        .enumerate()
    {
        let mut run = ClosedLoop::new(sc, &config);
        let conflicts = Arc::new(run.world().conflicts.clone());
        let mut pipeline =
            scenario_session(sc, PlannerKind::Fsm, &config.session, conflicts, &cache)?;
        while run.next_decision() {
            let obs = pipeline.perceive(&run.frame());
            let step = pipeline.step(&obs, run.world().time)?;
            let world = run.world();
            arrivals.record(index, &pipeline, &obs, world);
            for (k, v) in lone_vehicles(&pipeline, world) {
                if !(-1.5..0.0).contains(&v.s) || v.v > 0.05 {
                    continue;
                }
                let view = match obs.vehicles[k] {
                    _ if obs.dropout => "dropout".to_string(),
                    VehicleView::Seen { zone, moving, .. } => {
                        format!("zone {zone:2}, moving {moving}")
                    }
                    VehicleView::Occluded => "occluded".to_string(),
                    VehicleView::Absent => "absent".to_string(),
                };
                *views.entry(view).or_default() += 1;
            }
            run.apply(DecisionRecord::of_step(&step), &|_| None);
        }
    }
    let total: usize = views.values().sum();
    println!("view of a vehicle standing at its line | decisions | share");
    for (view, n) in &views {
        println!(
            "{view:38} | {n:6} | {:5.1} %",
            100.0 * *n as f64 / total.max(1) as f64
        );
    }
    arrivals.print();
    Ok(())
}

/// The other vehicles alone on their approach (so that the approach's view is theirs),
/// with the observation slot of the approach.
fn lone_vehicles<'a>(
    pipeline: &'a SessionPipeline,
    world: &'a rowguard::sim::World,
) -> impl Iterator<Item = (usize, &'a rowguard::sim::Vehicle)> + 'a {
    world.vehicles.iter().skip(1).filter_map(move |v| {
        let k = pipeline.model().slot_of(v.approach)?;
        let others = world.vehicles.iter().skip(1);
        let alone = others
            .filter(|u| u.approach == v.approach && !u.cleared())
            .count()
            == 1;
        alone.then_some((k, v))
    })
}

/// Perceived arrival times and orders against the simulator's, once per vehicle.
#[derive(Default)]
struct Arrivals {
    /// Perceived minus true arrival of the ego, seconds, per scenario.
    ego: BTreeMap<usize, f64>,
    /// Perceived minus true arrival of another vehicle that stopped at its line, per
    /// (scenario, vehicle id).
    stopping: BTreeMap<(usize, usize), f64>,
    /// The same for one that drove through without stopping.
    rolling: BTreeMap<(usize, usize), f64>,
    /// (true order, perceived order) per (scenario, vehicle id).
    orders: BTreeMap<(usize, usize), (Order, Order)>,
}

impl Arrivals {
    fn record(
        &mut self,
        index: usize,
        pipeline: &SessionPipeline,
        obs: &rowguard::pomdp::right_of_way::RowObservation,
        world: &rowguard::sim::World,
    ) {
        let perception = pipeline.perception();
        let ego_true = world.vehicles[0].arrived_at;
        if let (Some(p), Some(t)) = (perception.ego_arrival(), ego_true) {
            self.ego.entry(index).or_insert(p - t);
        }
        for (k, v) in lone_vehicles(pipeline, world) {
            let (Some(track), Some(t), false) = (
                pipeline.seen_tracks().vehicles[k],
                v.arrived_at,
                obs.dropout,
            ) else {
                continue;
            };
            let Some(p) = perception.arrival_of(track) else {
                continue;
            };
            let errors = if v.stopped_at_line {
                &mut self.stopping
            } else {
                &mut self.rolling
            };
            errors.entry((index, v.id)).or_insert(p - t);
            if let (VehicleView::Seen { order, .. }, Some(_)) = (obs.vehicles[k], ego_true)
                && order != Order::Unknown
            {
                let truth = Order::between_times(Some(t), ego_true, TIE_WINDOW);
                self.orders.entry((index, v.id)).or_insert((truth, order));
            }
        }
    }

    fn print(&self) {
        println!();
        println!("arrival time, perceived - true (s) | n | mean | mean abs | p10 | p50 | p90");
        let ego: Vec<f64> = self.ego.values().copied().collect();
        let stopping: Vec<f64> = self.stopping.values().copied().collect();
        let rolling: Vec<f64> = self.rolling.values().copied().collect();
        for (who, mut e) in [
            ("ego", ego),
            ("others, stopped at the line", stopping),
            ("others, drove through", rolling),
        ] {
            e.sort_by(f64::total_cmp);
            let n = e.len().max(1) as f64;
            let at = |q: f64| e.get(((e.len() as f64 - 1.0) * q).round() as usize);
            println!(
                "{who:34} | {} | {:+.2} | {:.2} | {:+.2} | {:+.2} | {:+.2}",
                e.len(),
                e.iter().sum::<f64>() / n,
                e.iter().map(|x| x.abs()).sum::<f64>() / n,
                at(0.1).copied().unwrap_or(f64::NAN),
                at(0.5).copied().unwrap_or(f64::NAN),
                at(0.9).copied().unwrap_or(f64::NAN),
            );
        }
        println!();
        println!("arrival order, true -> perceived | vehicles | share");
        let mut pairs: BTreeMap<String, usize> = BTreeMap::new();
        for (truth, seen) in self.orders.values() {
            *pairs.entry(format!("{truth:?} -> {seen:?}")).or_default() += 1;
        }
        let total = self.orders.len().max(1) as f64;
        for (pair, n) in &pairs {
            println!("{pair:32} | {n:6} | {:5.1} %", 100.0 * *n as f64 / total);
        }
        let agree = self.orders.values().filter(|(a, b)| a == b).count();
        println!(
            "{:32} | {agree:6} | {:5.1} %",
            "agree",
            100.0 * agree as f64 / total
        );
    }
}
