//! Running a case: episodes of one solver on one problem, each from its own seed, with the
//! exact Bayes filter as the belief, summarised as the mean discounted return and its
//! standard error.

use super::cases::{Case, Check, Effort, Problem, Solver};
use super::{CaseResult, ValidateError, ValidateOptions};
use crate::belief::DiscreteBelief;
use crate::planners::{
    DespotConfig, DespotPlanner, MdpUpperBound, PlanError, Planner, PomcpConfig, PomcpPlanner,
    QmdpConfig, QmdpPlanner, ValueIteration, ValueIterationConfig,
};
use crate::pomdp::rocksample::{
    NearestGoodRockPolicy, RockSampleMdpBound, RockSamplePreferredActions,
};
use crate::pomdp::tiger::{Tiger, TigerAction, TigerCountingRollout};
use crate::pomdp::{BlindPolicy, EnumerablePomdp, TrivialUpperBound};
use crate::rng::{child_rng, derive_seed};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One episode's outcome.
#[derive(Clone, Copy, Debug, Default)]
struct Episode {
    /// `Σ γ^t r_t` with the sampled rewards.
    discounted_return: f64,
    /// `Σ γ^t Σ_s b_t(s) R(s, a_t)`: the same expectation, with each reward replaced by its
    /// mean under the exact posterior (lower variance, no bias).
    expected_return: f64,
    steps: usize,
    plan_seconds: f64,
    simulations: u64,
    /// Search-tree nodes at the end of each decision, summed over the steps.
    tree_nodes: u64,
    /// DESPOT's root bound gap at the end of each decision, summed over the steps.
    bound_gap: Option<f64>,
    /// DESPOT's root bound gap at the end of the first decision (from the initial belief).
    first_bound_gap: Option<f64>,
}

/// Runs one episode of `planner` on `model` with the exact belief.
fn run_episode<M, P>(
    model: &M,
    planner: &mut P,
    horizon: usize,
    seed: u64,
) -> Result<Episode, ValidateError>
where
    M: EnumerablePomdp,
    P: Planner<M>,
{
    let case = planner.name().to_string();
    let mut world = child_rng(seed, 0);
    let mut state = model.sample_initial_state(&mut world);
    let mut belief = DiscreteBelief::initial(model).map_err(|source| ValidateError::Belief {
        case: case.clone(),
        source,
    })?;
    planner.reset();
    let mut out = Episode::default();
    let mut discount = 1.0;
    for _ in 0..horizon {
        if model.is_terminal(&state) {
            break;
        }
        let decision = planner
            .plan(model, &belief)
            .map_err(|source| ValidateError::Plan {
                case: case.clone(),
                source,
            })?;
        let expected_reward: f64 = belief
            .entries()
            .map(|(s, p)| p * model.reward(s, decision.action))
            .sum();
        let step = model.step(&state, decision.action, &mut world);
        out.discounted_return += discount * step.reward;
        out.expected_return += discount * expected_reward;
        discount *= model.discount();
        belief.update(model, decision.action, &step.observation);
        planner.advance(model, decision.action, &step.observation);
        state = step.next;
        out.steps += 1;
        out.plan_seconds += decision.stats.elapsed.as_secs_f64();
        out.simulations += decision.stats.simulations;
        out.tree_nodes += decision.stats.tree_nodes as u64;
        if let Some(gap) = decision.stats.bound_gap {
            *out.bound_gap.get_or_insert(0.0) += gap;
            out.first_bound_gap.get_or_insert(gap);
        }
    }
    Ok(out)
}

/// How many episodes of a case to run, how long, from which seed, on how many threads.
struct EpisodeRunner<'a> {
    episodes: usize,
    horizon: usize,
    seed: u64,
    jobs: usize,
    progress: &'a indicatif::ProgressBar,
}

impl EpisodeRunner<'_> {
    /// Runs the episodes of `model`; `make` builds a planner for an episode's seed.
    fn run<M, P, F>(&self, model: &M, make: F) -> Result<Vec<Episode>, ValidateError>
    where
        M: EnumerablePomdp + Sync,
        P: Planner<M>,
        F: Fn(u64) -> Result<P, PlanError> + Sync,
    {
        let episodes = self.episodes;
        let next = AtomicUsize::new(0);
        let results = Mutex::new(vec![Episode::default(); episodes]);
        let failure: Mutex<Option<ValidateError>> = Mutex::new(None);
        std::thread::scope(|scope| {
            for _ in 0..self.jobs.clamp(1, episodes.max(1)) {
                scope.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        if i >= episodes || failure.lock().expect("no poisoning").is_some() {
                            break;
                        }
                        let episode_seed = derive_seed(self.seed, i as u64);
                        let outcome = make(derive_seed(episode_seed, 1))
                            .map_err(|source| ValidateError::Plan {
                                case: "planner".into(),
                                source,
                            })
                            .and_then(|mut p| {
                                run_episode(model, &mut p, self.horizon, episode_seed)
                            });
                        match outcome {
                            Ok(e) => results.lock().expect("no poisoning")[i] = e,
                            Err(e) => {
                                *failure.lock().expect("no poisoning") = Some(e);
                                break;
                            }
                        }
                        self.progress.inc(1);
                    }
                });
            }
        });
        if let Some(e) = failure.into_inner().expect("no poisoning") {
            return Err(e);
        }
        Ok(results.into_inner().expect("no poisoning"))
    }
}

/// Mean and standard error of the mean.
fn mean_and_error(xs: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = xs.clone().count();
    if n == 0 {
        return (0.0, 0.0);
    }
    let mean = xs.clone().sum::<f64>() / n as f64;
    if n == 1 {
        return (mean, 0.0);
    }
    let var = xs.map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    (mean, (var / n as f64).sqrt())
}

fn summarise(case: &Case, effort: Effort, episodes: &[Episode]) -> CaseResult {
    let (mean, std_error) = mean_and_error(episodes.iter().map(|e| e.expected_return));
    let (sampled_mean, sampled_std_error) =
        mean_and_error(episodes.iter().map(|e| e.discounted_return));
    let steps: usize = episodes.iter().map(|e| e.steps).sum();
    let secs: f64 = episodes.iter().map(|e| e.plan_seconds).sum();
    let sims: u64 = episodes.iter().map(|e| e.simulations).sum();
    let nodes: u64 = episodes.iter().map(|e| e.tree_nodes).sum();
    let per_step = |x: f64| if steps == 0 { 0.0 } else { x / steps as f64 };
    let gaps: Option<f64> = episodes.iter().map(|e| e.bound_gap).sum();
    let first_gaps: Option<f64> = episodes.iter().map(|e| e.first_bound_gap).sum();
    let combined =
        2.0 * (std_error.powi(2) + case.reference.std_error.unwrap_or(0.0).powi(2)).sqrt();
    let passed = match case.check {
        Check::TwoSided => Some((mean - case.reference.value).abs() <= combined + effort.slack),
        Check::AtLeast => Some(mean + combined + effort.slack >= case.reference.value),
        Check::Informational(_) => None,
    };
    CaseResult {
        id: case.id(),
        case: case.clone(),
        effort,
        episodes: episodes.len(),
        mean,
        std_error,
        sampled_mean,
        sampled_std_error,
        steps_per_episode: steps as f64 / episodes.len().max(1) as f64,
        ms_per_step: per_step(secs * 1e3),
        simulations_per_step: per_step(sims as f64),
        tree_nodes_per_step: per_step(nodes as f64),
        bound_gap_per_step: gaps.map(per_step),
        first_bound_gap: first_gaps.map(|g| g / episodes.len().max(1) as f64),
        episode_returns: episodes.iter().map(|e| e.expected_return).collect(),
        passed,
    }
}

/// POMCP exploration constants per problem: about the spread of returns (Silver & Veness
/// set `c = R_hi − R_lo`; smaller works better with preferred-action priors).
fn pomcp_config(problem: Problem, effort: &Effort, seed: u64) -> PomcpConfig {
    let (max_depth, exploration, prior_value) = match problem {
        Problem::Tiger => (40, 110.0, 0.0),
        _ => (90, 5.0, 10.0),
    };
    PomcpConfig {
        budget: effort.budget(),
        max_depth: effort.depth.unwrap_or(max_depth),
        exploration: effort.exploration.unwrap_or(exploration),
        prior_value: effort.prior_value.unwrap_or(prior_value),
        reuse_tree: true,
        seed,
        ..PomcpConfig::default()
    }
}

fn despot_config(problem: Problem, effort: &Effort, seed: u64) -> DespotConfig {
    let max_depth = match problem {
        Problem::Tiger => 40,
        _ => 90,
    };
    DespotConfig {
        budget: effort.budget(),
        scenarios: 500,
        max_depth: effort.depth.unwrap_or(max_depth),
        lambda: 0.01,
        seed,
        ..DespotConfig::default()
    }
}

/// Runs one case.
pub fn run_case(
    case: &Case,
    options: &ValidateOptions,
    progress: &indicatif::ProgressBar,
) -> Result<CaseResult, ValidateError> {
    let effort = options.effort(case);
    let runner = EpisodeRunner {
        episodes: effort.episodes,
        horizon: case.horizon,
        seed: derive_seed(options.seed, case.problem as u64 * 16 + case.planner as u64),
        jobs: options.jobs,
        progress,
    };
    let wrap = |source| ValidateError::Plan {
        case: case.id(),
        source,
    };
    let episodes = match case.problem {
        Problem::Tiger => tiger_episodes(case.planner, &effort, &runner),
        p => rocksample_episodes(p, case.planner, &effort, &runner),
    }
    .map_err(|e| match e {
        ValidateError::Plan { source, .. } => wrap(source),
        other => other,
    })?;
    Ok(summarise(case, effort, &episodes))
}

/// Tiger's episodes under `solver`, with the budget and depth of `effort`.
fn tiger_episodes(
    solver: Solver,
    effort: &Effort,
    runner: &EpisodeRunner<'_>,
) -> Result<Vec<Episode>, ValidateError> {
    let t = Tiger::default();
    let config = |s| pomcp_config(Problem::Tiger, effort, s);
    match solver {
        Solver::Qmdp => {
            let qmdp = QmdpPlanner::new(&t, QmdpConfig::default()).map_err(plan_error)?;
            runner.run(&t, |_| Ok(qmdp.clone()))
        }
        Solver::Pomcp => runner.run(&t, |s| {
            PomcpPlanner::with_policy(&t, config(s), TigerCountingRollout)
        }),
        Solver::PomcpUniform => runner.run(&t, |s| PomcpPlanner::new(&t, config(s))),
        Solver::Despot => runner.run(&t, |s| {
            DespotPlanner::new(
                despot_config(Problem::Tiger, effort, s),
                BlindPolicy(TigerAction::Listen),
                TrivialUpperBound,
            )
        }),
    }
}

/// RockSample's episodes under `solver`; DESPOT's upper bound is the exact MDP value: by
/// value iteration where it fits, else by the program over rock subsets.
fn rocksample_episodes(
    problem: Problem,
    solver: Solver,
    effort: &Effort,
    runner: &EpisodeRunner<'_>,
) -> Result<Vec<Episode>, ValidateError> {
    let rs = problem.rocksample();
    let pomcp = |s| pomcp_config(problem, effort, s);
    let despot = |s| DespotConfig {
        seed: s,
        ..despot_config(problem, effort, 0)
    };
    match solver {
        Solver::Qmdp => {
            let qmdp = QmdpPlanner::new(&rs, QmdpConfig::default()).map_err(plan_error)?;
            runner.run(&rs, |_| Ok(qmdp.clone()))
        }
        Solver::PomcpUniform => runner.run(&rs, |s| PomcpPlanner::new(&rs, pomcp(s))),
        Solver::Pomcp => runner.run(&rs, |s| {
            PomcpPlanner::with_policy(&rs, pomcp(s), RockSamplePreferredActions)
        }),
        Solver::Despot if rs.num_states() <= ValueIterationConfig::default().max_states => {
            let solved =
                ValueIteration::solve(&rs, &ValueIterationConfig::default()).map_err(plan_error)?;
            let mdp = MdpUpperBound::new(solved);
            runner.run(&rs, |s| {
                DespotPlanner::new(despot(s), NearestGoodRockPolicy, &mdp)
            })
        }
        Solver::Despot => {
            let mdp = RockSampleMdpBound::new(&rs).map_err(|e| {
                plan_error(PlanError::InvalidConfig(format!(
                    "the MDP upper bound of {}: {e}",
                    problem.name()
                )))
            })?;
            runner.run(&rs, |s| {
                DespotPlanner::new(despot(s), NearestGoodRockPolicy, &mdp)
            })
        }
    }
}

/// A planner that could not be built (the caller names the case).
fn plan_error(source: PlanError) -> ValidateError {
    ValidateError::Plan {
        case: String::new(),
        source,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::validate::cases;

    /// The effort's budget and depth reach both searches' settings; without a depth
    /// each keeps its problem's.
    #[test]
    fn the_effort_sets_the_budget_and_depth_of_both_searches() {
        let effort = Effort {
            simulations: None,
            time_per_move: Some(std::time::Duration::from_millis(7)),
            depth: Some(3),
            ..cases()[0].quick
        };
        let budget = effort.budget();
        assert_eq!(budget.simulations, None);
        assert_eq!(budget.deadline, Some(std::time::Duration::from_millis(7)));
        let p = pomcp_config(Problem::Tiger, &effort, 1);
        let d = despot_config(Problem::RockSample7x8, &effort, 1);
        assert_eq!((p.budget, p.max_depth), (budget, 3));
        assert_eq!((d.budget, d.max_depth), (budget, 3));
        let own = cases()[0].full;
        assert_eq!(despot_config(Problem::RockSample7x8, &own, 1).max_depth, 90);
        assert_eq!(pomcp_config(Problem::Tiger, &own, 1).max_depth, 40);
    }

    /// An exploration constant and a prior value from the command line reach POMCP on
    /// every problem, and nothing else in its configuration moves; without them each
    /// problem keeps its own (c 110 and prior 0 on Tiger, 5 and 10 on RockSample).
    #[test]
    fn the_effort_sets_pomcps_constants() {
        let own = cases()[0].full;
        let effort = Effort {
            exploration: Some(12.5),
            prior_value: Some(1.0),
            ..own
        };
        for (p, c, v) in [
            (Problem::Tiger, 110.0, 0.0),
            (Problem::RockSample7x8, 5.0, 10.0),
            (Problem::RockSample11x11, 5.0, 10.0),
        ] {
            let before = pomcp_config(p, &own, 1);
            assert_eq!((before.exploration, before.prior_value), (c, v), "{p:?}");
            let after = pomcp_config(p, &effort, 1);
            assert_eq!((after.exploration, after.prior_value), (12.5, 1.0), "{p:?}");
            let unchanged = PomcpConfig {
                exploration: before.exploration,
                prior_value: before.prior_value,
                ..after
            };
            assert_eq!(unchanged, before, "{p:?}");
        }
    }

    #[test]
    fn judging_uses_combined_standard_errors() {
        let case = cases()
            .into_iter()
            .find(|c| c.id() == "rocksample-7-8/pomcp")
            .unwrap();
        let case = &case;
        let effort = case.full;
        let ep = |r| Episode {
            discounted_return: r,
            expected_return: r,
            steps: 1,
            plan_seconds: 0.0,
            simulations: 1,
            tree_nodes: 0,
            bound_gap: None,
            first_bound_gap: None,
        };
        // Mean 20.0, zero spread: 20.0 + 2·0.21 < 20.71, fails.
        let r = summarise(case, effort, &[ep(20.0), ep(20.0)]);
        assert_eq!(r.passed, Some(false));
        let r = summarise(case, effort, &[ep(20.4), ep(20.4)]);
        assert_eq!(r.passed, Some(true));
        // Above the reference always passes a one-sided check.
        assert_eq!(summarise(case, effort, &[ep(30.0)]).passed, Some(true));
    }
}
