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
    NearestGoodRockPolicy, RockSample, RockSampleMdpBound, RockSamplePreferredActions,
};
use crate::pomdp::tiger::{Tiger, TigerAction, TigerCountingRollout};
use crate::pomdp::{BlindPolicy, EnumerablePomdp, TrivialUpperBound};
use crate::rng::{child_rng, derive_seed};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// One episode's outcome.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Episode {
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

/// A case made ready to run: its effort, its seed and what its solver builds once for
/// all its episodes, so that the episodes of every case can share one pool of threads.
pub(super) struct PreparedCase {
    case: Case,
    effort: Effort,
    seed: u64,
    setup: Setup,
}

/// The problem of a case and its solver's precomputed parts.
enum Setup {
    Tiger(Tiger, TigerSolver),
    RockSample(RockSample, RockSolver),
}

enum TigerSolver {
    Qmdp(QmdpPlanner),
    Pomcp,
    PomcpUniform,
    Despot,
}

enum RockSolver {
    Qmdp(QmdpPlanner),
    Pomcp,
    PomcpUniform,
    Despot(RockBound),
}

/// DESPOT's upper bound on RockSample, the exact MDP value: by value iteration where it
/// fits, else by the program over rock subsets.
enum RockBound {
    Solved(MdpUpperBound),
    Subsets(RockSampleMdpBound),
}

impl PreparedCase {
    /// Builds what `case` needs before its first episode under `options`: QMDP's Q table,
    /// DESPOT's upper bound.
    pub(super) fn new(case: &Case, options: &ValidateOptions) -> Result<Self, ValidateError> {
        let wrap = |source| ValidateError::Plan {
            case: case.id(),
            source,
        };
        let setup = match case.problem {
            Problem::Tiger => {
                let t = Tiger::default();
                let solver = match case.planner {
                    Solver::Qmdp => TigerSolver::Qmdp(
                        QmdpPlanner::new(&t, QmdpConfig::default()).map_err(wrap)?,
                    ),
                    Solver::Pomcp => TigerSolver::Pomcp,
                    Solver::PomcpUniform => TigerSolver::PomcpUniform,
                    Solver::Despot => TigerSolver::Despot,
                };
                Setup::Tiger(t, solver)
            }
            problem => {
                let rs = problem.rocksample();
                let solver = match case.planner {
                    Solver::Qmdp => RockSolver::Qmdp(
                        QmdpPlanner::new(&rs, QmdpConfig::default()).map_err(wrap)?,
                    ),
                    Solver::Pomcp => RockSolver::Pomcp,
                    Solver::PomcpUniform => RockSolver::PomcpUniform,
                    Solver::Despot
                        if rs.num_states() <= ValueIterationConfig::default().max_states =>
                    {
                        let solved = ValueIteration::solve(&rs, &ValueIterationConfig::default())
                            .map_err(wrap)?;
                        RockSolver::Despot(RockBound::Solved(MdpUpperBound::new(solved)))
                    }
                    Solver::Despot => {
                        let bound = RockSampleMdpBound::new(&rs).map_err(|e| {
                            wrap(PlanError::InvalidConfig(format!(
                                "the MDP upper bound of {}: {e}",
                                problem.name()
                            )))
                        })?;
                        RockSolver::Despot(RockBound::Subsets(bound))
                    }
                };
                Setup::RockSample(rs, solver)
            }
        };
        Ok(PreparedCase {
            case: case.clone(),
            effort: options.effort(case),
            seed: derive_seed(options.seed, case.problem as u64 * 16 + case.planner as u64),
            setup,
        })
    }

    /// The case.
    pub(super) fn case(&self) -> &Case {
        &self.case
    }

    /// How many episodes the case runs.
    pub(super) fn episodes(&self) -> usize {
        self.effort.episodes
    }

    /// Runs episode `i`: the same seeds, so the same episode, whichever thread runs it
    /// and whatever runs beside it.
    pub(super) fn episode(&self, i: usize) -> Result<Episode, ValidateError> {
        let episode_seed = derive_seed(self.seed, i as u64);
        let planner_seed = derive_seed(episode_seed, 1);
        let problem = self.case.problem;
        let pomcp = pomcp_config(problem, &self.effort, planner_seed);
        let despot = despot_config(problem, &self.effort, planner_seed);
        match &self.setup {
            Setup::Tiger(t, solver) => match solver {
                TigerSolver::Qmdp(q) => self.play(t, Ok(q.clone()), episode_seed),
                TigerSolver::Pomcp => self.play(
                    t,
                    PomcpPlanner::with_policy(t, pomcp, TigerCountingRollout),
                    episode_seed,
                ),
                TigerSolver::PomcpUniform => {
                    self.play(t, PomcpPlanner::new(t, pomcp), episode_seed)
                }
                TigerSolver::Despot => self.play(
                    t,
                    DespotPlanner::new(despot, BlindPolicy(TigerAction::Listen), TrivialUpperBound),
                    episode_seed,
                ),
            },
            Setup::RockSample(rs, solver) => match solver {
                RockSolver::Qmdp(q) => self.play(rs, Ok(q.clone()), episode_seed),
                RockSolver::Pomcp => self.play(
                    rs,
                    PomcpPlanner::with_policy(rs, pomcp, RockSamplePreferredActions),
                    episode_seed,
                ),
                RockSolver::PomcpUniform => {
                    self.play(rs, PomcpPlanner::new(rs, pomcp), episode_seed)
                }
                RockSolver::Despot(RockBound::Solved(mdp)) => self.play(
                    rs,
                    DespotPlanner::new(despot, NearestGoodRockPolicy, mdp),
                    episode_seed,
                ),
                RockSolver::Despot(RockBound::Subsets(mdp)) => self.play(
                    rs,
                    DespotPlanner::new(despot, NearestGoodRockPolicy, mdp),
                    episode_seed,
                ),
            },
        }
    }

    /// One episode of the planner just built (or its refusal), its errors naming the case.
    fn play<M: EnumerablePomdp, P: Planner<M>>(
        &self,
        model: &M,
        planner: Result<P, PlanError>,
        seed: u64,
    ) -> Result<Episode, ValidateError> {
        let plan_error = |source| ValidateError::Plan {
            case: self.case.id(),
            source,
        };
        let mut planner = planner.map_err(plan_error)?;
        run_episode(model, &mut planner, self.case.horizon, seed).map_err(|e| match e {
            ValidateError::Plan { source, .. } => plan_error(source),
            other => other,
        })
    }

    /// The case's result from its episodes, in episode order.
    pub(super) fn summarise(&self, episodes: &[Episode]) -> CaseResult {
        summarise(&self.case, self.effort, episodes)
    }
}

/// Runs every episode of `cases` on `jobs` threads, longest cases first, and returns
/// each case's episodes in episode order; `done(c)` is called as an episode of case `c`
/// ends. The first failure stops the run.
///
/// The threads take episodes from one queue across the cases: a case whose last
/// episodes run long no longer leaves a core idle while it finishes. The queue starts
/// from the end of `cases`, which [`super::cases`] lists from the cheapest problem and
/// solver to the dearest (longest-processing-time first, so the short Tiger episodes
/// fill the end of the run).
pub(super) fn run_episodes(
    cases: &[PreparedCase],
    jobs: usize,
    done: &(dyn Fn(usize) + Sync),
) -> Result<Vec<Vec<Episode>>, ValidateError> {
    let queue: Vec<(usize, usize)> = (0..cases.len())
        .rev()
        .flat_map(|c| (0..cases[c].episodes()).map(move |i| (c, i)))
        .collect();
    let next = AtomicUsize::new(0);
    let results = Mutex::new(
        cases
            .iter()
            .map(|c| vec![Episode::default(); c.episodes()])
            .collect::<Vec<_>>(),
    );
    let failure: Mutex<Option<ValidateError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, queue.len().max(1)) {
            scope.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(&(c, i)) = queue.get(k) else { break };
                    if failure.lock().expect("no poisoning").is_some() {
                        break;
                    }
                    match cases[c].episode(i) {
                        Ok(e) => results.lock().expect("no poisoning")[c][i] = e,
                        Err(e) => {
                            failure.lock().expect("no poisoning").get_or_insert(e);
                            break;
                        }
                    }
                    done(c);
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().expect("no poisoning") {
        return Err(e);
    }
    Ok(results.into_inner().expect("no poisoning"))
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

    /// Tiger's cases, each with `episodes` episodes.
    fn tiger_cases(episodes: usize, options: &ValidateOptions) -> Vec<PreparedCase> {
        cases()
            .iter()
            .filter(|c| c.problem == Problem::Tiger)
            .map(|c| {
                let mut p = PreparedCase::new(c, options).unwrap();
                p.effort.episodes = episodes;
                p.effort.simulations = p.effort.simulations.map(|n| n.min(200));
                p
            })
            .collect()
    }

    /// An episode is the same whichever thread runs it and whatever case runs beside
    /// it: the shared queue on two threads gives what each case run alone, in order, on
    /// this thread gives.
    #[test]
    fn the_shared_queue_runs_the_episodes_each_case_runs_alone() {
        let options = ValidateOptions::default();
        let prepared = tiger_cases(3, &options);
        let counted = Mutex::new(vec![0; prepared.len()]);
        let pooled = run_episodes(&prepared, 2, &|c| counted.lock().unwrap()[c] += 1).unwrap();
        assert_eq!(counted.into_inner().unwrap(), vec![3; prepared.len()]);
        for (p, got) in prepared.iter().zip(&pooled) {
            let alone: Vec<f64> = (0..3)
                .map(|i| p.episode(i).unwrap().discounted_return)
                .collect();
            let pooled: Vec<f64> = got.iter().map(|e| e.discounted_return).collect();
            assert_eq!(pooled, alone, "{}", p.case().id());
            assert!(got.iter().all(|e| e.steps > 0), "{}", p.case().id());
        }
    }

    /// A planner that refuses its settings stops the run with an error naming its case.
    #[test]
    fn a_refused_planner_names_its_case() {
        let options = ValidateOptions::default();
        let mut prepared = tiger_cases(2, &options);
        let despot = prepared
            .iter_mut()
            .find(|p| p.case().planner == Solver::Despot)
            .unwrap();
        despot.effort.simulations = Some(0);
        let e = run_episodes(&prepared, 2, &|_| {}).unwrap_err();
        assert!(
            matches!(&e, ValidateError::Plan { case, source: PlanError::InvalidConfig(_) } if case == "tiger/despot"),
            "{e}"
        );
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
