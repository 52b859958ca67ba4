//! `rowguard validate`: every planner on the reference problems, against published values.
//!
//! Each [`Case`] runs one planner on one problem for a number of episodes, each from its
//! own seed, with the exact Bayes filter as the belief, and reports the mean discounted
//! return with its standard error beside the reference value. A case passes when the two
//! agree within two combined standard errors (plus, in `--quick` runs, a stated slack for
//! the smaller budgets); one-sided cases only require not falling below the reference.
//! `docs/VALIDATION.md` lists every case, its settings and why its reference applies.

mod cases;
mod episodes;

pub use cases::{Case, Check, Effort, Problem, Reference, Solver, cases};

use episodes::PreparedCase;

use crate::belief::BeliefError;
use crate::planners::PlanError;
use serde::Serialize;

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
    /// Simulations (POMCP) or trials (DESPOT) per decision for every case, instead of
    /// the case's own.
    pub simulations: Option<u64>,
    /// A wall-clock budget per decision for every case, as the C++ DESPOT's `-t`: it
    /// replaces the case's trial budget (`simulations`, if given, caps it as well).
    pub time_per_move: Option<std::time::Duration>,
    /// The search depth of POMCP and DESPOT for every case.
    pub depth: Option<usize>,
    /// POMCP's UCB1 exploration constant `c` for every POMCP case, instead of the
    /// problem's.
    pub exploration: Option<f64>,
    /// POMCP's prior value for preferred actions in every POMCP case, instead of the
    /// problem's.
    pub prior_value: Option<f64>,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions {
            quick: false,
            episodes: None,
            filter: None,
            seed: 2026,
            jobs: std::thread::available_parallelism().map_or(1, |n| n.get()),
            simulations: None,
            time_per_move: None,
            depth: None,
            exploration: None,
            prior_value: None,
        }
    }
}

impl ValidateOptions {
    /// The effort `case` runs with under these options: its full or quick one, with
    /// the episodes and budgets given here in place of its own.
    pub fn effort(&self, case: &Case) -> Effort {
        let mut effort = if self.quick { case.quick } else { case.full };
        if let Some(n) = self.episodes {
            effort.episodes = n;
        }
        if let Some(t) = self.time_per_move {
            effort.time_per_move = Some(t);
            effort.simulations = self.simulations;
        } else if let Some(n) = self.simulations {
            effort.simulations = Some(n);
        }
        if self.depth.is_some() {
            effort.depth = self.depth;
        }
        if self.exploration.is_some() {
            effort.exploration = self.exploration;
        }
        if self.prior_value.is_some() {
            effort.prior_value = self.prior_value;
        }
        effort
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
    /// Mean search-tree nodes at the end of a decision (0 for QMDP).
    pub tree_nodes_per_step: f64,
    /// DESPOT: the mean root bound gap (upper minus lower) at the end of a decision;
    /// `None` for planners without bounds.
    pub bound_gap_per_step: Option<f64>,
    /// DESPOT: the mean root bound gap at the end of each episode's first decision, which
    /// starts from the same initial belief: the gap left after the budget's trials.
    pub first_bound_gap: Option<f64>,
    /// Each episode's judged return, in episode order: episode `i` has the same seed in
    /// every run of the case under one `--seed`, so two settings can be compared pair by
    /// pair.
    pub episode_returns: Vec<f64>,
    /// `Some(true)` passed, `Some(false)` failed, `None` informational.
    pub passed: Option<bool>,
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

/// Runs every selected case: each case's setup on a thread of its own, then the
/// episodes of all of them on `options.jobs` threads (see [`episodes::run_episodes`]).
pub fn run(
    options: &ValidateOptions,
    show_progress: bool,
) -> Result<ValidationReport, ValidateError> {
    let chosen = selected_cases(options)?;
    let prepared = std::thread::scope(|scope| {
        let setups: Vec<_> = chosen
            .iter()
            .map(|case| scope.spawn(|| PreparedCase::new(case, options)))
            .collect();
        setups
            .into_iter()
            .map(|s| s.join().expect("a case's setup does not panic"))
            .collect::<Result<Vec<_>, _>>()
    })?;
    let bars = indicatif::MultiProgress::with_draw_target(if show_progress {
        indicatif::ProgressDrawTarget::stderr()
    } else {
        indicatif::ProgressDrawTarget::hidden()
    });
    let style = indicatif::ProgressStyle::with_template(
        "{prefix:>24} [{bar:30}] {pos}/{len} episodes {elapsed}",
    )
    .expect("valid template")
    .progress_chars("=> ");
    let case_bars: Vec<indicatif::ProgressBar> = prepared
        .iter()
        .map(|p| {
            let bar = bars.add(indicatif::ProgressBar::new(p.episodes() as u64));
            bar.set_style(style.clone());
            bar.set_prefix(p.case().id());
            bar
        })
        .collect();
    let done = |c: usize| {
        let bar = &case_bars[c];
        bar.inc(1);
        if bar.position() == bar.length().unwrap_or(0) {
            bar.finish_and_clear();
        }
    };
    let episodes = episodes::run_episodes(&prepared, options.jobs, &done)?;
    Ok(ValidationReport {
        quick: options.quick,
        seed: options.seed,
        results: prepared
            .iter()
            .zip(&episodes)
            .map(|(p, e)| p.summarise(e))
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn filter_must_match() {
        let o = ValidateOptions {
            filter: Some("nonesuch".into()),
            ..Default::default()
        };
        assert!(matches!(selected_cases(&o), Err(ValidateError::NoCase(_))));
    }
}
