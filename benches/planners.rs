//! Planner speed: simulations per second and decision latency of POMCP and DESPOT on
//! Tiger and RockSample(7, 8).
//!
//! * `sims_per_second/*`: POMCP with uniform rollouts at depth 20 (pomdp-py's reference
//!   setting), 10 000 simulations per iteration; the throughput is simulations per second.
//! * `paper_setting/*`: one decision at the paper's settings (POMCP 150 simulations at
//!   depth 6; DESPOT 32 scenarios at depth 4, 100 trials).
//! * `deadline/*`: one decision under a fixed 5 ms or 20 ms deadline; the simulations done
//!   within it are printed to stderr before the group runs.
//!
//! Run with `cargo bench --bench planners`; figures go in `docs/PERFORMANCE.md`.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rowguard::belief::DiscreteBelief;
use rowguard::planners::{
    Budget, DespotConfig, DespotPlanner, MdpUpperBound, Planner, PomcpConfig, PomcpPlanner,
    ValueIteration, ValueIterationConfig,
};
use rowguard::pomdp::rocksample::{NearestGoodRockPolicy, RockSample};
use rowguard::pomdp::tiger::{Tiger, TigerAction};
use rowguard::pomdp::{BlindPolicy, EnumerablePomdp};
use std::hint::black_box;
use std::time::Duration;

const SIMS: u64 = 10_000;

fn pomcp(sims: u64, depth: usize, c: f64) -> PomcpConfig {
    PomcpConfig {
        budget: Budget::simulations(sims),
        max_depth: depth,
        exploration: c,
        ..PomcpConfig::default()
    }
}

fn sims_per_second(c: &mut Criterion) {
    let mut g = c.benchmark_group("sims_per_second");
    g.throughput(Throughput::Elements(SIMS));
    let tiger = Tiger::default();
    let tb = DiscreteBelief::initial(&tiger).unwrap();
    let mut p = PomcpPlanner::new(&tiger, pomcp(SIMS, 20, 110.0)).unwrap();
    g.bench_function("pomcp/tiger/depth20", |b| {
        b.iter(|| black_box(p.plan(&tiger, &tb).unwrap()))
    });
    let rs = RockSample::new(7, 8).unwrap();
    let rb = DiscreteBelief::initial(&rs).unwrap();
    let mut p = PomcpPlanner::new(&rs, pomcp(SIMS, 20, 5.0)).unwrap();
    g.bench_function("pomcp/rocksample-7-8/depth20", |b| {
        b.iter(|| black_box(p.plan(&rs, &rb).unwrap()))
    });
    g.finish();
}

fn despot_config(trials: u64) -> DespotConfig {
    DespotConfig {
        budget: Budget::simulations(trials),
        ..DespotConfig::default()
    }
}

fn paper_setting(c: &mut Criterion) {
    let mut g = c.benchmark_group("paper_setting");
    let tiger = Tiger::default();
    let tb = DiscreteBelief::initial(&tiger).unwrap();
    let rs = RockSample::new(7, 8).unwrap();
    let rb = DiscreteBelief::initial(&rs).unwrap();
    let mdp =
        MdpUpperBound::new(ValueIteration::solve(&rs, &ValueIterationConfig::default()).unwrap());
    let tiger_mdp = MdpUpperBound::new(
        ValueIteration::solve(&tiger, &ValueIterationConfig::default()).unwrap(),
    );

    let mut p = PomcpPlanner::new(&tiger, pomcp(150, 6, 110.0)).unwrap();
    g.bench_function("pomcp/tiger", |b| {
        b.iter(|| black_box(p.plan(&tiger, &tb).unwrap()))
    });
    let mut p = PomcpPlanner::new(&rs, pomcp(150, 6, 5.0)).unwrap();
    g.bench_function("pomcp/rocksample-7-8", |b| {
        b.iter(|| black_box(p.plan(&rs, &rb).unwrap()))
    });
    let mut p = DespotPlanner::new(
        despot_config(100),
        BlindPolicy(TigerAction::Listen),
        &tiger_mdp,
    )
    .unwrap();
    g.bench_function("despot/tiger", |b| {
        b.iter(|| black_box(p.plan(&tiger, &tb).unwrap()))
    });
    let mut p = DespotPlanner::new(despot_config(100), NearestGoodRockPolicy, &mdp).unwrap();
    g.bench_function("despot/rocksample-7-8", |b| {
        b.iter(|| black_box(p.plan(&rs, &rb).unwrap()))
    });
    g.finish();
}

/// Simulations done in one decision under `deadline`, averaged over a few decisions.
fn report_deadline<M: EnumerablePomdp, P: Planner<M>>(
    name: &str,
    p: &mut P,
    m: &M,
    b: &DiscreteBelief<M::State>,
) {
    let runs = 20;
    let sims: u64 = (0..runs)
        .map(|_| p.plan(m, b).unwrap().stats.simulations)
        .sum();
    eprintln!(
        "deadline/{name}: {:.0} simulations per decision",
        sims as f64 / runs as f64
    );
}

fn deadline(c: &mut Criterion) {
    let mut g = c.benchmark_group("deadline");
    let tiger = Tiger::default();
    let tb = DiscreteBelief::initial(&tiger).unwrap();
    let rs = RockSample::new(7, 8).unwrap();
    let rb = DiscreteBelief::initial(&rs).unwrap();
    let mdp =
        MdpUpperBound::new(ValueIteration::solve(&rs, &ValueIterationConfig::default()).unwrap());
    for ms in [5u64, 20] {
        let budget = Budget::deadline(Duration::from_millis(ms));
        let mut p = PomcpPlanner::new(
            &tiger,
            PomcpConfig {
                budget,
                ..pomcp(1, 20, 110.0)
            },
        )
        .unwrap();
        report_deadline(&format!("pomcp/tiger/{ms}ms"), &mut p, &tiger, &tb);
        g.bench_with_input(BenchmarkId::new("pomcp/tiger", ms), &ms, |b, _| {
            b.iter(|| black_box(p.plan(&tiger, &tb).unwrap()))
        });
        let mut p = PomcpPlanner::new(
            &rs,
            PomcpConfig {
                budget,
                ..pomcp(1, 20, 5.0)
            },
        )
        .unwrap();
        report_deadline(&format!("pomcp/rocksample-7-8/{ms}ms"), &mut p, &rs, &rb);
        g.bench_with_input(BenchmarkId::new("pomcp/rocksample-7-8", ms), &ms, |b, _| {
            b.iter(|| black_box(p.plan(&rs, &rb).unwrap()))
        });
        let cfg = DespotConfig {
            budget,
            scenarios: 32,
            max_depth: 4,
            ..DespotConfig::default()
        };
        let mut p = DespotPlanner::new(cfg, NearestGoodRockPolicy, &mdp).unwrap();
        report_deadline(&format!("despot/rocksample-7-8/{ms}ms"), &mut p, &rs, &rb);
        g.bench_with_input(
            BenchmarkId::new("despot/rocksample-7-8", ms),
            &ms,
            |b, _| b.iter(|| black_box(p.plan(&rs, &rb).unwrap())),
        );
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().measurement_time(Duration::from_secs(4)).warm_up_time(Duration::from_secs(1)).sample_size(20);
    targets = sims_per_second, paper_setting, deadline
}
criterion_main!(benches);
