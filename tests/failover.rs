//! When a replica dies, the client re-creates its session on another replica, which starts
//! from the prior belief. This measures, over the paper's suite, how many frames the new
//! session's recommendation takes to agree again with an uninterrupted session's fed the
//! same frames, and checks it settles. The figures are in docs/DEPLOY.md.

use rowguard::eval::ClosedLoop;
use rowguard::eval::suite::{PerceptionPath, SuiteConfig, scenario_model};
use rowguard::intersection::ConflictTable;
use rowguard::pipeline::{PlannerKind, QmdpCache, SessionPipeline};
use rowguard::pomdp::right_of_way::RowAction;
use rowguard::sensors::Frame;
use rowguard::sim::scenario::{self as scenarios, GeneratorConfig, Scenario, SuiteSeed};
use std::sync::Arc;

fn actions(
    scenario: &Scenario,
    kind: PlannerKind,
    frames: &[Frame],
    config: &SuiteConfig,
    cache: &QmdpCache,
    conflicts: Arc<ConflictTable>,
    seed: u64,
) -> Vec<RowAction> {
    let model = scenario_model(scenario, &config.session.model, conflicts);
    let mut p = SessionPipeline::new(kind, model, seed, &config.session, cache).unwrap();
    frames
        .iter()
        .map(|f| {
            let obs = p.perceive(f);
            p.step(&obs, f.timestamp_s).unwrap().action
        })
        .collect()
}

/// Where a failover cuts a run of `n` frames.
type Cut = fn(usize) -> usize;

/// How a failover went over a suite: frames until the new session's recommendation
/// agrees again, per scenario.
struct Settling {
    settle: Vec<usize>,
    never: usize,
    differing: usize,
}

impl Settling {
    fn mean(&self) -> f64 {
        self.settle.iter().sum::<usize>() as f64 / self.settle.len().max(1) as f64
    }

    /// The report's row for `planner`, failed over `at`, with `history` frames replayed.
    fn row(&self, planner: &str, at: &str, history: usize) -> String {
        format!(
            "| {planner} | {at} | {history} | {} | {:.2} | {} | {} | {} | {} | {} |\n",
            self.settle.len() + self.never,
            self.mean(),
            self.quantile(0.5),
            self.quantile(0.9),
            self.quantile(1.0),
            self.never,
            self.differing
        )
    }

    fn quantile(&self, p: f64) -> usize {
        let mut s = self.settle.clone();
        s.sort();
        s.get(((s.len().max(1) - 1) as f64 * p).round() as usize)
            .copied()
            .unwrap_or(0)
    }
}

/// The replacement session is re-created with the same request (so the same seed) after
/// the frame at `cut(len)`, and first replays the `history` frames before it, as the
/// clients do (docs/DEPLOY.md "Failover"); its answers from the cut on are compared with
/// the uninterrupted session's.
fn failover(
    kind: PlannerKind,
    history: usize,
    cut: impl Fn(usize) -> usize,
    list: &[Scenario],
    config: &SuiteConfig,
    cache: &QmdpCache,
    conflicts: &Arc<ConflictTable>,
) -> Settling {
    let mut out = Settling {
        settle: Vec::new(),
        never: 0,
        differing: 0,
    };
    for scenario in list {
        let frames = ClosedLoop::oracle_frames(scenario, config);
        let cut = cut(frames.len());
        if cut < 4 || frames.len() <= cut + 3 {
            continue;
        }
        let run = |from: usize| {
            actions(
                scenario,
                kind,
                &frames[from..],
                config,
                cache,
                conflicts.clone(),
                scenario.seed,
            )
        };
        let whole = run(0);
        let from = cut.saturating_sub(history);
        let after = run(from).split_off(cut - from);
        // Settled: the first frame from which the recommendation agrees with the
        // uninterrupted session's for three frames running (or to the end).
        let n = after.len();
        let agrees = |k: usize| after[k] == whole[cut + k];
        out.differing += (0..n).filter(|&k| !agrees(k)).count();
        match (0..n).find(|&k| (k..(k + 3).min(n)).all(agrees)) {
            Some(k) => out.settle.push(k),
            None => out.never += 1,
        }
    }
    out
}

#[test]
fn a_recreated_session_settles_within_a_few_frames() {
    let config = SuiteConfig {
        perception_path: PerceptionPath::Objects,
        ..SuiteConfig::default()
    };
    let conflicts = Arc::new(ConflictTable::new(&config.sim.layout));
    let cache = QmdpCache::default();
    let list = scenarios::suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
    let mut report = String::from(
        "| planner | failover at | frames replayed | scenarios | mean frames to settle | median | p90 | max | never | differing frames |\n|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for kind in [PlannerKind::Qmdp, PlannerKind::Despot] {
        let cuts: [(&str, Cut); 2] = [("frame 4", |_| 4), ("mid-run", |n| n / 2)];
        for (at, cut) in cuts {
            for history in [0, 4, 8, 16] {
                let s = failover(kind, history, cut, &list, &config, &cache, &conflicts);
                report.push_str(&s.row(kind.name(), at, history));
                // The clients' bound (rowguard-load's and the Python client's default
                // history) must keep the bar: within 2 frames on average.
                if history == HISTORY {
                    assert!(s.mean() <= 2.0, "{kind:?} at {at}: mean {:.2}", s.mean());
                    assert!(
                        s.never * 10 <= s.settle.len() + s.never,
                        "{kind:?} at {at}: {} never re-agreed",
                        s.never
                    );
                }
            }
        }
    }
    // At 10 Hz, as a perception stack sends frames (QMDP only: DESPOT at 10 Hz over the
    // suite takes minutes).
    let mut fast = config.clone();
    fast.sim.decision_interval = 0.1;
    for history in [0, 8, HISTORY, 32, 64] {
        let s = failover(
            PlannerKind::Qmdp,
            history,
            |n| n / 2,
            &list,
            &fast,
            &cache,
            &conflicts,
        );
        report.push_str(&s.row("qmdp at 10 Hz", "mid-run", history));
        if history == HISTORY {
            assert!(s.mean() <= 2.0, "qmdp at 10 Hz: mean {:.2}", s.mean());
        }
    }
    eprintln!("{report}");
}

/// The clients' default history (rowguard-load `--history`, the Python client's
/// `ResumingSession(history=)`).
const HISTORY: usize = 16;
