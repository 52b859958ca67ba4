//! Plans the Tiger problem with POMCP and DESPOT: the tiger is behind the left door, so
//! each planner listens until the growls make it sure, then opens the right one.
//! `cargo run --release --example tiger`

use rowguard::Planner;
use rowguard::belief::DiscreteBelief;
use rowguard::planners::{Budget, DespotConfig, DespotPlanner, PomcpConfig, PomcpPlanner};
use rowguard::pomdp::tiger::{Tiger, TigerAction, TigerCountingRollout, TigerObservation};
use rowguard::pomdp::{BlindPolicy, TrivialUpperBound};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let tiger = Tiger::default();
    let budget = Budget::simulations(5_000);
    let pomcp = PomcpConfig {
        budget,
        ..PomcpConfig::default()
    };
    let despot = DespotConfig {
        budget,
        ..DespotConfig::default()
    };
    let planners: Vec<Box<dyn Planner<Tiger>>> = vec![
        Box::new(PomcpPlanner::with_policy(
            &tiger,
            pomcp,
            TigerCountingRollout,
        )?),
        Box::new(DespotPlanner::new(
            despot,
            BlindPolicy(TigerAction::Listen),
            TrivialUpperBound,
        )?),
    ];
    for mut planner in planners {
        let mut belief = DiscreteBelief::initial(&tiger)?;
        let mut action = TigerAction::Listen;
        while action == TigerAction::Listen {
            action = planner.plan(&tiger, &belief)?.action;
            println!("{}: {action:?}", planner.name());
            belief.update(&tiger, action, &TigerObservation::HearLeft);
            planner.advance(&tiger, action, &TigerObservation::HearLeft);
        }
    }
    Ok(())
}
