//! `rowguard validate`: every planner on the reference problems, against published values.
//!
//! Each [`Case`] runs one planner on one problem for a number of episodes, each from its
//! own seed, with the exact Bayes filter as the belief, and reports the mean discounted
//! return with its standard error beside the reference value. A case passes when the two
//! agree within two combined standard errors (plus, in `--quick` runs, a stated slack for
//! the smaller budgets); one-sided cases only require not falling below the reference.
//! `docs/VALIDATION.md` lists every case, its settings and why its reference applies.

use crate::belief::{BeliefError, DiscreteBelief};
use crate::planners::{Budget, PlanError, Planner};
use crate::planners::{DespotConfig, DespotPlanner, MdpUpperBound};
use crate::planners::{PomcpConfig, PomcpPlanner};
use crate::planners::{QmdpConfig, QmdpPlanner};
use crate::planners::{ValueIteration, ValueIterationConfig};
use crate::pomdp::EnumerablePomdp;
use crate::pomdp::rocksample::{
    NearestGoodRockPolicy, RockSample, RockSamplePreferredActions, RockSampleUpperBound,
};
use crate::pomdp::tiger::{Tiger, TigerAction, TigerCountingRollout};
use crate::pomdp::{BlindPolicy, TrivialUpperBound};
use crate::rng::{child_rng, derive_seed};
use serde::Serialize;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Errors of a validation run.
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// A planner refused to plan.
    #[error("{case}: {source}")]
    Plan {
        /// The case.
        case: String,
        /// What went wrong.
        source: PlanError,
    },
    /// The initial belief could not be built.
    #[error("{case}: {source}")]
    Belief {
        /// The case.
        case: String,
        /// What went wrong.
        source: BeliefError,
    },
    /// A filter matched no case.
    #[error("no validation case matches {0:?}")]
    NoCase(String),
}

/// The reference problems.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Problem {
    /// Tiger, γ = 0.95, 90-step episodes.
    Tiger,
    /// RockSample(7, 8), fixed layout.
    RockSample7x8,
    /// RockSample(11, 11), fixed layout.
    RockSample11x11,
    /// RockSample(15, 15), random layout from a fixed seed.
    RockSample15x15,
}

impl Problem {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Problem::Tiger => "tiger",
            Problem::RockSample7x8 => "rocksample-7-8",
            Problem::RockSample11x11 => "rocksample-11-11",
            Problem::RockSample15x15 => "rocksample-15-15",
        }
    }

    fn rocksample(self) -> RockSample {
        let (n, k) = match self {
            Problem::RockSample7x8 => (7, 8),
            Problem::RockSample11x11 => (11, 11),
            _ => (15, 15),
        };
        RockSample::new(n, k).expect("reference sizes are valid")
    }
}

/// Which planner a case runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PlannerKind {
    /// QMDP.
    Qmdp,
    /// POMCP with the problem's rollout policy and priors.
    Pomcp,
    /// POMCP with uniformly random rollouts and no priors.
    PomcpUniform,
    /// DESPOT.
    Despot,
}

impl PlannerKind {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            PlannerKind::Qmdp => "qmdp",
            PlannerKind::Pomcp => "pomcp",
            PlannerKind::PomcpUniform => "pomcp-uniform",
            PlannerKind::Despot => "despot",
        }
    }
}

/// How a result is judged against its reference.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "why")]
pub enum Check {
    /// Within two combined standard errors (plus slack) on either side.
    TwoSided,
    /// Not below the reference by more than two combined standard errors (plus slack).
    AtLeast,
    /// Reported, not judged; the string says why.
    Informational(&'static str),
}

/// A published value to compare with.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Reference {
    /// Mean discounted return.
    pub value: f64,
    /// Its standard error, where published.
    pub std_error: Option<f64>,
    /// Where the value comes from.
    pub source: &'static str,
}

/// Budgets of one case in a full and in a quick run.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Effort {
    /// Episodes.
    pub episodes: usize,
    /// Simulations (POMCP) or trials (DESPOT) per decision.
    pub simulations: u64,
    /// Extra allowance below (and above, for two-sided checks) the reference.
    pub slack: f64,
}

/// One planner on one problem.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Case {
    /// The problem.
    pub problem: Problem,
    /// The planner.
    pub planner: PlannerKind,
    /// The published value.
    pub reference: Reference,
    /// How the result is judged.
    pub check: Check,
    /// Settings of a full run.
    pub full: Effort,
    /// Settings of a `--quick` run.
    pub quick: Effort,
    /// Steps per episode at most.
    pub horizon: usize,
}

impl Case {
    /// `problem/planner`.
    pub fn id(&self) -> String {
        format!("{}/{}", self.problem.name(), self.planner.name())
    }
}

/// Tiger's optimal policy (open after two more growls from one side than the other) is
/// worth 19.37 from b0 over an infinite horizon; over the 90-step episodes run here, exact
/// policy evaluation gives 19.157 (see `docs/VALIDATION.md`).
const TIGER_OPTIMAL: Reference = Reference {
    value: 19.157,
    std_error: None,
    source: "optimal policy, exact value over 90 steps (19.37 over an infinite horizon)",
};

/// Every validation case, in report order.
pub fn cases() -> Vec<Case> {
    use Check::*;
    use PlannerKind::*;
    use Problem::*;
    let effort = |episodes, simulations, slack| Effort {
        episodes,
        simulations,
        slack,
    };
    let rs_sarsop = Reference {
        value: 21.39,
        std_error: None,
        source: "SARSOP, near-optimal",
    };
    vec![
        Case {
            problem: Tiger,
            planner: Qmdp,
            reference: Reference {
                source: "QMDP's policy on Tiger is the optimal one: exact value over 90 steps",
                ..TIGER_OPTIMAL
            },
            check: TwoSided,
            full: effort(20_000, 0, 0.0),
            quick: effort(2_000, 0, 0.0),
            horizon: 90,
        },
        Case {
            problem: Tiger,
            planner: Pomcp,
            reference: TIGER_OPTIMAL,
            check: TwoSided,
            full: effort(200, 50_000, 0.0),
            quick: effort(100, 4_000, 2.0),
            horizon: 90,
        },
        Case {
            problem: Tiger,
            planner: PomcpUniform,
            reference: TIGER_OPTIMAL,
            check: Informational(
                "uniformly random rollouts value the future after an opening far below its worth, so the search postpones openings; shown to document the rollout policy's role",
            ),
            full: effort(50, 50_000, 0.0),
            quick: effort(20, 4_000, 0.0),
            horizon: 90,
        },
        Case {
            problem: Tiger,
            planner: Despot,
            reference: TIGER_OPTIMAL,
            check: TwoSided,
            full: effort(200, 500, 0.0),
            quick: effort(60, 100, 2.0),
            horizon: 90,
        },
        Case {
            problem: RockSample7x8,
            planner: Qmdp,
            reference: rs_sarsop.clone(),
            check: Informational(
                "QMDP assumes the rocks become known after one step, so it never checks them; it is not expected to approach SARSOP",
            ),
            full: effort(100, 0, 0.0),
            quick: effort(20, 0, 0.0),
            horizon: 90,
        },
        Case {
            problem: RockSample7x8,
            planner: Pomcp,
            reference: Reference {
                value: 20.71,
                std_error: Some(0.21),
                source: "POMCP with preferred actions, 1 s per action (Silver & Veness 2010)",
            },
            check: AtLeast,
            full: effort(200, 65_536, 0.0),
            quick: effort(40, 8_192, 3.0),
            horizon: 90,
        },
        Case {
            problem: RockSample7x8,
            planner: Despot,
            reference: rs_sarsop.clone(),
            check: AtLeast,
            full: effort(100, 500, 0.0),
            quick: effort(20, 100, 3.0),
            horizon: 90,
        },
        Case {
            problem: RockSample11x11,
            planner: Pomcp,
            reference: Reference {
                value: 20.01,
                std_error: Some(0.23),
                source: "POMCP with preferred actions, 1 s per action (Silver & Veness 2010)",
            },
            check: AtLeast,
            full: effort(100, 65_536, 0.0),
            quick: effort(20, 8_192, 4.0),
            horizon: 90,
        },
        Case {
            problem: RockSample11x11,
            planner: Despot,
            reference: Reference {
                value: 20.01,
                std_error: Some(0.23),
                source: "POMCP's published value (Silver & Veness 2010); DESPOT should match or beat it",
            },
            check: AtLeast,
            full: effort(60, 300, 0.0),
            quick: effort(10, 100, 4.0),
            horizon: 90,
        },
        Case {
            problem: RockSample15x15,
            planner: Despot,
            reference: Reference {
                value: 18.57,
                std_error: Some(0.30),
                source: "AR-DESPOT, 1 s per action (Somani et al. 2013), on that paper's random layout",
            },
            check: AtLeast,
            full: effort(40, 300, 0.0),
            quick: effort(6, 100, 5.0),
            horizon: 90,
        },
    ]
}

/// Options of a validation run.
#[derive(Clone, Debug)]
pub struct ValidateOptions {
    /// Use the quick (CI-sized) efforts.
    pub quick: bool,
    /// Override the episode count of every case.
    pub episodes: Option<usize>,
    /// Only cases whose id contains this.
    pub filter: Option<String>,
    /// Top-level seed; episode `i` of a case uses a stream derived from it.
    pub seed: u64,
    /// Worker threads for episodes.
    pub jobs: usize,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions {
            quick: false,
            episodes: None,
            filter: None,
            seed: 2026,
            jobs: std::thread::available_parallelism().map_or(1, |n| n.get()),
        }
    }
}

/// The outcome of one case.
#[derive(Clone, Debug, Serialize)]
pub struct CaseResult {
    /// `problem/planner`.
    pub id: String,
    /// The case definition.
    pub case: Case,
    /// The effort actually used.
    pub effort: Effort,
    /// Episodes run.
    pub episodes: usize,
    /// Mean discounted return, from posterior-expected rewards (the judged figure).
    pub mean: f64,
    /// Standard error of `mean`.
    pub std_error: f64,
    /// Mean discounted return from the sampled rewards.
    pub sampled_mean: f64,
    /// Standard error of `sampled_mean`.
    pub sampled_std_error: f64,
    /// Mean steps per episode.
    pub steps_per_episode: f64,
    /// Mean planning time per step, milliseconds.
    pub ms_per_step: f64,
    /// Mean simulations (or trials, or belief states) per step.
    pub simulations_per_step: f64,
    /// `Some(true)` passed, `Some(false)` failed, `None` informational.
    pub passed: Option<bool>,
}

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
    }
    Ok(out)
}

/// Runs `episodes` episodes on `jobs` threads; `make` builds a planner for an episode seed.
fn run_episodes<M, P, F>(
    model: &M,
    make: F,
    episodes: usize,
    horizon: usize,
    seed: u64,
    jobs: usize,
    progress: &indicatif::ProgressBar,
) -> Result<Vec<Episode>, ValidateError>
where
    M: EnumerablePomdp + Sync,
    P: Planner<M>,
    F: Fn(u64) -> Result<P, PlanError> + Sync,
{
    let next = AtomicUsize::new(0);
    let results = Mutex::new(vec![Episode::default(); episodes]);
    let failure: Mutex<Option<ValidateError>> = Mutex::new(None);
    std::thread::scope(|scope| {
        for _ in 0..jobs.clamp(1, episodes.max(1)) {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    if i >= episodes || failure.lock().expect("no poisoning").is_some() {
                        break;
                    }
                    let episode_seed = derive_seed(seed, i as u64);
                    let outcome = make(derive_seed(episode_seed, 1))
                        .map_err(|source| ValidateError::Plan {
                            case: "planner".into(),
                            source,
                        })
                        .and_then(|mut p| run_episode(model, &mut p, horizon, episode_seed));
                    match outcome {
                        Ok(e) => results.lock().expect("no poisoning")[i] = e,
                        Err(e) => {
                            *failure.lock().expect("no poisoning") = Some(e);
                            break;
                        }
                    }
                    progress.inc(1);
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().expect("no poisoning") {
        return Err(e);
    }
    Ok(results.into_inner().expect("no poisoning"))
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
    let per_step = |x: f64| if steps == 0 { 0.0 } else { x / steps as f64 };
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
        passed,
    }
}

/// POMCP exploration constants per problem: about the spread of returns (Silver & Veness
/// set `c = R_hi − R_lo`; smaller works better with preferred-action priors).
fn pomcp_config(problem: Problem, simulations: u64, seed: u64) -> PomcpConfig {
    let (max_depth, exploration, prior_value) = match problem {
        Problem::Tiger => (40, 110.0, 0.0),
        _ => (90, 5.0, 10.0),
    };
    PomcpConfig {
        budget: Budget::simulations(simulations),
        max_depth,
        exploration,
        prior_value,
        reuse_tree: true,
        seed,
        ..PomcpConfig::default()
    }
}

fn despot_config(problem: Problem, trials: u64, seed: u64) -> DespotConfig {
    let max_depth = match problem {
        Problem::Tiger => 40,
        _ => 90,
    };
    DespotConfig {
        budget: Budget::simulations(trials),
        scenarios: 500,
        max_depth,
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
    let mut effort = if options.quick { case.quick } else { case.full };
    if let Some(n) = options.episodes {
        effort.episodes = n;
    }
    let seed = derive_seed(options.seed, case.problem as u64 * 16 + case.planner as u64);
    let (n, h, jobs) = (effort.episodes, case.horizon, options.jobs);
    let sims = effort.simulations;
    let wrap = |source| ValidateError::Plan {
        case: case.id(),
        source,
    };
    let episodes = match (case.problem, case.planner) {
        (Problem::Tiger, PlannerKind::Qmdp) => {
            let t = Tiger::default();
            let qmdp = QmdpPlanner::new(&t, QmdpConfig::default()).map_err(wrap)?;
            run_episodes(&t, |_| Ok(qmdp.clone()), n, h, seed, jobs, progress)?
        }
        (Problem::Tiger, PlannerKind::Pomcp) => {
            let t = Tiger::default();
            run_episodes(
                &t,
                |s| {
                    PomcpPlanner::with_policy(
                        &t,
                        pomcp_config(case.problem, sims, s),
                        TigerCountingRollout,
                    )
                },
                n,
                h,
                seed,
                jobs,
                progress,
            )?
        }
        (Problem::Tiger, PlannerKind::PomcpUniform) => {
            let t = Tiger::default();
            run_episodes(
                &t,
                |s| PomcpPlanner::new(&t, pomcp_config(case.problem, sims, s)),
                n,
                h,
                seed,
                jobs,
                progress,
            )?
        }
        (Problem::Tiger, PlannerKind::Despot) => {
            let t = Tiger::default();
            run_episodes(
                &t,
                |s| {
                    DespotPlanner::new(
                        despot_config(case.problem, sims, s),
                        BlindPolicy(TigerAction::Listen),
                        TrivialUpperBound,
                    )
                },
                n,
                h,
                seed,
                jobs,
                progress,
            )?
        }
        (p, PlannerKind::Qmdp) => {
            let rs = p.rocksample();
            let qmdp = QmdpPlanner::new(&rs, QmdpConfig::default()).map_err(wrap)?;
            run_episodes(&rs, |_| Ok(qmdp.clone()), n, h, seed, jobs, progress)?
        }
        (p, PlannerKind::PomcpUniform) => {
            let rs = p.rocksample();
            run_episodes(
                &rs,
                |s| PomcpPlanner::new(&rs, pomcp_config(p, sims, s)),
                n,
                h,
                seed,
                jobs,
                progress,
            )?
        }
        (p, PlannerKind::Pomcp) => {
            let rs = p.rocksample();
            run_episodes(
                &rs,
                |s| {
                    PomcpPlanner::with_policy(
                        &rs,
                        pomcp_config(p, sims, s),
                        RockSamplePreferredActions,
                    )
                },
                n,
                h,
                seed,
                jobs,
                progress,
            )?
        }
        (p, PlannerKind::Despot) => {
            let rs = p.rocksample();
            let config = despot_config(p, sims, 0);
            if rs.num_states() <= ValueIterationConfig::default().max_states {
                let mdp = MdpUpperBound::new(
                    ValueIteration::solve(&rs, &ValueIterationConfig::default()).map_err(wrap)?,
                );
                run_episodes(
                    &rs,
                    |s| {
                        DespotPlanner::new(
                            DespotConfig {
                                seed: s,
                                ..config.clone()
                            },
                            NearestGoodRockPolicy,
                            &mdp,
                        )
                    },
                    n,
                    h,
                    seed,
                    jobs,
                    progress,
                )?
            } else {
                run_episodes(
                    &rs,
                    |s| {
                        DespotPlanner::new(
                            DespotConfig {
                                seed: s,
                                ..config.clone()
                            },
                            NearestGoodRockPolicy,
                            RockSampleUpperBound,
                        )
                    },
                    n,
                    h,
                    seed,
                    jobs,
                    progress,
                )?
            }
        }
    };
    Ok(summarise(case, effort, &episodes))
}

/// The cases selected by `options.filter`.
pub fn selected_cases(options: &ValidateOptions) -> Result<Vec<Case>, ValidateError> {
    let all = cases();
    let chosen: Vec<Case> = match &options.filter {
        None => all,
        Some(f) => all
            .into_iter()
            .filter(|c| c.id().contains(f.as_str()))
            .collect(),
    };
    if chosen.is_empty() {
        return Err(ValidateError::NoCase(
            options.filter.clone().unwrap_or_default(),
        ));
    }
    Ok(chosen)
}

/// The whole report of a run.
#[derive(Clone, Debug, Serialize)]
pub struct ValidationReport {
    /// Whether the quick efforts were used.
    pub quick: bool,
    /// The top-level seed.
    pub seed: u64,
    /// One entry per case.
    pub results: Vec<CaseResult>,
}

impl ValidationReport {
    /// Whether no judged case failed.
    pub fn passed(&self) -> bool {
        self.results.iter().all(|r| r.passed != Some(false))
    }

    /// The report as a text table.
    pub fn table(&self) -> String {
        let mut t = comfy_table::Table::new();
        t.load_style(comfy_table::presets::ASCII_MARKDOWN);
        t.set_header([
            "case",
            "episodes",
            "return (mean ± s.e.)",
            "reference",
            "check",
            "result",
            "ms/step",
            "sims/step",
        ]);
        for r in &self.results {
            let reference = match r.case.reference.std_error {
                Some(se) => format!("{:.2} ± {:.2}", r.case.reference.value, se),
                None => format!("{:.2}", r.case.reference.value),
            };
            let check = match r.case.check {
                Check::TwoSided => "two-sided",
                Check::AtLeast => "at least",
                Check::Informational(_) => "info",
            };
            let result = match r.passed {
                Some(true) => "pass",
                Some(false) => "FAIL",
                None => "-",
            };
            t.add_row([
                r.id.clone(),
                r.episodes.to_string(),
                format!("{:.2} ± {:.2}", r.mean, r.std_error),
                reference,
                check.to_string(),
                result.to_string(),
                format!("{:.2}", r.ms_per_step),
                format!("{:.0}", r.simulations_per_step),
            ]);
        }
        t.to_string()
    }
}

/// Runs every selected case.
pub fn run(
    options: &ValidateOptions,
    show_progress: bool,
) -> Result<ValidationReport, ValidateError> {
    let chosen = selected_cases(options)?;
    let mut results = Vec::new();
    for case in &chosen {
        let effort = if options.quick { case.quick } else { case.full };
        let n = options.episodes.unwrap_or(effort.episodes) as u64;
        let bar = if show_progress {
            indicatif::ProgressBar::new(n)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix:>24} [{bar:30}] {pos}/{len} episodes {elapsed}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_prefix(case.id());
        results.push(run_case(case, options, &bar)?);
        bar.finish_and_clear();
    }
    Ok(ValidationReport {
        quick: options.quick,
        seed: options.seed,
        results,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_case_has_a_distinct_id_and_sane_efforts() {
        let all = cases();
        let ids: std::collections::HashSet<String> = all.iter().map(Case::id).collect();
        assert_eq!(ids.len(), all.len());
        for c in &all {
            assert!(c.quick.episodes <= c.full.episodes);
            assert!(c.quick.simulations <= c.full.simulations);
            assert!(c.full.slack == 0.0, "{}: full runs get no slack", c.id());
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
        };
        // Mean 20.0, zero spread: 20.0 + 2·0.21 < 20.71, fails.
        let r = summarise(case, effort, &[ep(20.0), ep(20.0)]);
        assert_eq!(r.passed, Some(false));
        let r = summarise(case, effort, &[ep(20.4), ep(20.4)]);
        assert_eq!(r.passed, Some(true));
        // Above the reference always passes a one-sided check.
        assert_eq!(summarise(case, effort, &[ep(30.0)]).passed, Some(true));
    }

    /// Exact value of Tiger's "open after net ±`threshold` growls" policy over `steps` steps
    /// (`None`: to convergence), by dynamic programming on the net growl count.
    fn tiger_threshold_policy_value(threshold: i32, steps: Option<usize>) -> f64 {
        let (acc, g) = (0.85f64, 0.95f64);
        let p_left = |n: i32| 1.0 / (1.0 + ((1.0 - acc) / acc).powi(n));
        let idx = |n: i32| (n + threshold) as usize;
        let mut v = vec![0.0; (2 * threshold + 1) as usize];
        for _ in 0..steps.unwrap_or(10_000) {
            let mut next = v.clone();
            for n in -threshold..=threshold {
                next[idx(n)] = if n.abs() >= threshold {
                    let right = p_left(n.abs());
                    right * 10.0 + (1.0 - right) * -100.0 + g * v[idx(0)]
                } else {
                    let hear_left = p_left(n) * acc + (1.0 - p_left(n)) * (1.0 - acc);
                    -1.0 + g * (hear_left * v[idx(n + 1)] + (1.0 - hear_left) * v[idx(n - 1)])
                };
            }
            v = next;
        }
        v[idx(0)]
    }

    #[test]
    fn tiger_reference_is_the_exact_value_of_the_optimal_policy() {
        let infinite = tiger_threshold_policy_value(2, None);
        assert!((infinite - 19.37).abs() < 0.005, "{infinite}");
        for other in [1, 3, 4] {
            assert!(tiger_threshold_policy_value(other, None) < infinite);
        }
        let ninety = tiger_threshold_policy_value(2, Some(90));
        assert!((ninety - TIGER_OPTIMAL.value).abs() < 5e-4, "{ninety}");
    }

    #[test]
    fn qmdp_on_tiger_is_the_threshold_two_policy() {
        use crate::planners::Planner;
        use crate::pomdp::tiger::TigerObservation;
        let t = Tiger::default();
        let mut q = QmdpPlanner::new(&t, QmdpConfig::default()).unwrap();
        for net in 0..4 {
            let mut b = DiscreteBelief::initial(&t).unwrap();
            for _ in 0..net {
                b.update(&t, TigerAction::Listen, &TigerObservation::HearLeft);
            }
            let a = q.plan(&t, &b).unwrap().action;
            let expected = if net >= 2 {
                TigerAction::OpenRight
            } else {
                TigerAction::Listen
            };
            assert_eq!(a, expected, "after {net} net growls on the left");
        }
    }

    #[test]
    fn filter_must_match() {
        let o = ValidateOptions {
            filter: Some("nonesuch".into()),
            ..Default::default()
        };
        assert!(matches!(selected_cases(&o), Err(ValidateError::NoCase(_))));
    }
}
