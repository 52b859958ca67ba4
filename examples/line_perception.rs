//! How the perception stage reads vehicles that stand at their stop line: over a suite's
//! scenarios, run under the FSM, every decision at which another vehicle stands with its
//! front within 1.5 m short of its line (and alone on its approach) counts the view its
//! approach got: the zone and motion the observation says, or occluded, absent, dropout.
//!
//! ```sh
//! cargo run --release --example line_perception -- 2026 300            # sensors path
//! cargo run --release --example line_perception -- 2026 300 objects    # object lists
//! ```
//!
//! docs/RESULTS.md ("Standing at the line") records its output before and after the
//! perception stage read such vehicles from their place rather than their velocity.

use anyhow::{Context, bail};
use rowguard::eval::suite::{PerceptionPath, SuiteConfig, scenario_model};
use rowguard::eval::{ClosedLoop, DecisionRecord, ego_vehicle};
use rowguard::pipeline::{PlannerKind, QmdpCache, SessionPipeline};
use rowguard::pomdp::right_of_way::VehicleView;
use rowguard::sim::scenario::{self, GeneratorConfig, SuiteSeed};
use std::collections::BTreeMap;
use std::sync::Arc;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (Some(seed), Some(count)) = (args.first(), args.get(1)) else {
        bail!("usage: line_perception SEED COUNT [sensors|objects]");
    };
    let seed: SuiteSeed = seed.parse().map_err(anyhow::Error::msg)?;
    let count: usize = count.parse().context("COUNT is a number of scenarios")?;
    let perception_path = match args.get(2).map(String::as_str) {
        None | Some("sensors") => PerceptionPath::Sensors,
        Some("objects") => PerceptionPath::Objects,
        Some(other) => bail!("perception path {other:?} is neither sensors nor objects"),
    };
    let config = SuiteConfig {
        perception_path,
        ..SuiteConfig::default()
    };
    let cache = QmdpCache::default();
    let mut views: BTreeMap<String, usize> = BTreeMap::new();
    for sc in &scenario::suite(&GeneratorConfig::default(), seed, count) {
        let mut run = ClosedLoop::new(sc, &config);
        let conflicts = Arc::new(run.world().conflicts.clone());
        let model = scenario_model(sc, &config.session.model, conflicts);
        let mut pipeline =
            SessionPipeline::new(PlannerKind::Fsm, model, sc.seed, &config.session, &cache)?
                .with_ego_vehicle(ego_vehicle());
        while run.next_decision() {
            let obs = pipeline.perceive(&run.frame());
            let step = pipeline.step(&obs, run.world().time)?;
            let world = run.world();
            for v in world.vehicles.iter().skip(1) {
                let Some(k) = pipeline.model().slot_of(v.approach) else {
                    continue;
                };
                let alone = world
                    .vehicles
                    .iter()
                    .skip(1)
                    .filter(|u| u.approach == v.approach && !u.cleared())
                    .count()
                    == 1;
                if !alone || !(-1.5..0.0).contains(&v.s) || v.v > 0.05 {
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
    Ok(())
}
