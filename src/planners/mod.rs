//! Planners: from a belief to a recommended action, behind one [`Planner`] trait.
//!
//! * [`qmdp::QmdpPlanner`]: value iteration on the enumerable model, then
//!   `Q(b, a) = Σ_s b(s) Q(s, a)`.
//! * [`pomcp::PomcpPlanner`]: Silver & Veness (2010), UCT over action-observation
//!   histories with particle beliefs at the nodes.
//! * [`despot::DespotPlanner`]: anytime regularised DESPOT (Somani et al. 2013; Ye et al.
//!   2017) over K determinised scenarios with lower and upper bounds.
//!
//! Solvers see a problem only through the traits of [`crate::pomdp`], plus optional
//! problem knowledge passed in as values ([`crate::pomdp`]): rollout policies
//! and node priors, DESPOT default policies and upper bounds, a QMDP decomposition.
//!
//! Every planner honours a [`Budget`] of simulations and wall-clock time, whichever ends
//! first, draws all its randomness from the seed it was built with, and returns a
//! [`Decision`] with the action, a confidence, per-action values and [`SearchStats`].
//!
//! ```
//! use rowguard::belief::DiscreteBelief;
//! use rowguard::planners::{Planner, QmdpConfig, QmdpPlanner};
//! use rowguard::pomdp::tiger::{Tiger, TigerAction, TigerObservation};
//!
//! let tiger = Tiger::default();
//! let mut qmdp = QmdpPlanner::new(&tiger, QmdpConfig::default()).unwrap();
//! let mut belief = DiscreteBelief::initial(&tiger).unwrap();
//! // Not knowing where the tiger is, listen.
//! assert_eq!(qmdp.plan(&tiger, &belief).unwrap().action, TigerAction::Listen);
//! // Two growls from the left make the right door the one to open.
//! for _ in 0..2 {
//!     belief.update(&tiger, TigerAction::Listen, &TigerObservation::HearLeft);
//! }
//! assert_eq!(qmdp.plan(&tiger, &belief).unwrap().action, TigerAction::OpenRight);
//! ```

mod despot;
mod fsm;
mod pomcp;
mod qmdp;
mod value_iteration;

pub use despot::{DespotConfig, DespotPlanner, MdpUpperBound};
pub use fsm::{FsmPhase, FsmPlanner};
pub use pomcp::{PomcpConfig, PomcpPlanner};
pub use qmdp::{FactoredQmdpPlanner, QmdpConfig, QmdpPlanner};
pub use value_iteration::{ValueIteration, ValueIterationConfig};

use crate::belief::Belief;
use crate::pomdp::PerRun;
use crate::pomdp::Pomdp;
use serde::{Deserialize, Serialize};
use std::time::{Duration, Instant};

/// The decision-making interface every planner implements.
pub trait Planner<M: Pomdp> {
    /// Short name (`"pomcp"`), as used on the command line and in reports.
    fn name(&self) -> &'static str;

    /// Chooses an action for `belief` within the planner's budget.
    fn plan(
        &mut self,
        model: &M,
        belief: &dyn Belief<M::State>,
    ) -> Result<Decision<M::Action>, PlanError>;

    /// Tells the planner the action taken and the observation received, so that it may
    /// reuse its search tree or update history-based knowledge. Default: nothing.
    fn advance(&mut self, _model: &M, _action: M::Action, _observation: &M::Observation) {}

    /// Forgets the episode so far (tree, history); keeps settings and the seed stream.
    fn reset(&mut self) {}

    /// Makes the next searches stop early when `interrupt` is raised (after at least one
    /// simulation, so that an answer exists). Default: the planner ignores it (the FSM
    /// does not search).
    fn set_interrupt(&mut self, _interrupt: Interrupt) {}
}

/// A request from outside a search to stop it: raised by whoever stops waiting for the
/// answer, or due at a wall-clock instant. Searches check it between simulations, so that
/// none runs on after its answer is no longer wanted.
#[derive(Clone, Debug, Default)]
pub struct Interrupt {
    flag: std::sync::Arc<std::sync::atomic::AtomicBool>,
    at: Option<Instant>,
}

impl Interrupt {
    /// An interrupt that only [`Interrupt::raise`] raises.
    pub fn new() -> Self {
        Interrupt::default()
    }

    /// An interrupt that is also raised once `deadline` has passed.
    pub fn at(deadline: Instant) -> Self {
        Interrupt {
            at: Some(deadline),
            ..Interrupt::default()
        }
    }

    /// Asks every search that holds this interrupt to stop.
    pub fn raise(&self) {
        self.flag.store(true, std::sync::atomic::Ordering::Relaxed);
    }

    /// Whether the searches must stop: raised, or past the deadline.
    pub fn is_raised(&self) -> bool {
        self.flag.load(std::sync::atomic::Ordering::Relaxed)
            || self.at.is_some_and(|t| Instant::now() >= t)
    }
}

/// How long a planner may search: a simulation count, a wall-clock deadline, or both
/// (whichever is reached first).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Budget {
    /// Maximum number of simulations (POMCP), trials (DESPOT) or belief states evaluated
    /// (QMDP).
    pub simulations: Option<u64>,
    /// Maximum wall-clock time for one decision.
    pub deadline: Option<Duration>,
}

impl Budget {
    /// A budget of `n` simulations and no deadline (deterministic under a seed).
    pub fn simulations(n: u64) -> Self {
        Budget {
            simulations: Some(n),
            deadline: None,
        }
    }

    /// A wall-clock budget only.
    pub fn deadline(d: Duration) -> Self {
        Budget {
            simulations: None,
            deadline: Some(d),
        }
    }

    /// Both limits.
    pub fn new(simulations: u64, deadline: Duration) -> Self {
        Budget {
            simulations: Some(simulations),
            deadline: Some(deadline),
        }
    }

    /// Checks that the budget ends: at least one limit, and neither is zero.
    pub fn check(&self) -> Result<(), PlanError> {
        match (self.simulations, self.deadline) {
            (None, None) => Err(PlanError::InvalidConfig(
                "the budget needs a simulation count, a deadline or both".into(),
            )),
            (Some(0), _) => Err(PlanError::InvalidConfig(
                "simulations must be at least 1".into(),
            )),
            (_, Some(d)) if d.is_zero() => Err(PlanError::InvalidConfig(
                "the deadline must be positive".into(),
            )),
            _ => Ok(()),
        }
    }
}

/// Why a search stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The simulation budget was used up.
    SimulationBudget,
    /// The wall-clock deadline was reached.
    Deadline,
    /// The search finished early: DESPOT's bounds met, or QMDP evaluated the whole belief.
    Converged,
    /// The caller raised its [`Interrupt`] (it no longer waits for the answer).
    Interrupted,
}

/// What a search did.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SearchStats {
    /// Simulations (POMCP), trials (DESPOT) or belief states evaluated (QMDP).
    pub simulations: u64,
    /// Deepest tree level reached below the root.
    pub depth_reached: usize,
    /// Nodes in the search tree at the end (0 for planners without a tree).
    pub tree_nodes: usize,
    /// Wall-clock time of the decision.
    pub elapsed: Duration,
    /// Why the search stopped.
    pub stop: StopReason,
    /// DESPOT: the root's upper minus lower bound when the search stopped (unregularised,
    /// the gap the C++ DESPOT reports); `None` for planners without bounds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bound_gap: Option<f64>,
}

/// The estimated value of one action at the root.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionValue<A> {
    /// The action.
    pub action: A,
    /// Estimated discounted return of taking it now; `None` if never tried.
    pub value: Option<f64>,
    /// How often the search tried it at the root.
    pub visits: u64,
}

/// Where a confidence figure comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConfidenceBasis {
    /// Belief mass of the states whose oracle action equals the chosen one
    /// ([`crate::pomdp::GroundTruth::oracle_action`]): the probability, under the belief,
    /// that the action is the right one.
    OracleMass,
    /// QMDP without an oracle: belief mass of the states whose own best action
    /// (`argmax_a Q(s, a)`) is the chosen one.
    StateArgmaxMass,
    /// Tree search without an oracle: the chosen action's share of root visits.
    VisitShare,
}

/// The belief's distribution over one road user's intent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntentMarginal {
    /// The road user (the model's numbering).
    pub subject: usize,
    /// Belief mass on the road user being there at all.
    pub presence: f64,
    /// `P(intent = class | present)`, by class.
    pub probabilities: Vec<f64>,
}

impl IntentMarginal {
    /// The most likely class.
    pub fn most_likely(&self) -> Option<usize> {
        argmax(self.probabilities.iter().copied())
    }
}

/// The intent marginals of `belief` under `model` (empty if the model has no
/// [`crate::pomdp::GroundTruth`]).
pub fn intent_marginals<M: Pomdp>(model: &M, belief: &dyn Belief<M::State>) -> Vec<IntentMarginal> {
    let Some(truth) = model.ground_truth() else {
        return Vec::new();
    };
    let classes = truth.intent_classes();
    if classes == 0 {
        return Vec::new();
    }
    let mut out: Vec<IntentMarginal> = Vec::new();
    let mut intents = PerRun::default();
    belief.for_each_weighted(&mut |s, w| {
        for &(subject, class) in intents.of(s, |s| truth.intents(s)) {
            if class >= classes {
                continue;
            }
            let m = match out.iter_mut().position(|m| m.subject == subject) {
                Some(i) => &mut out[i],
                None => {
                    out.push(IntentMarginal {
                        subject,
                        presence: 0.0,
                        probabilities: vec![0.0; classes],
                    });
                    out.last_mut().expect("just pushed")
                }
            };
            m.presence += w;
            m.probabilities[class] += w;
        }
    });
    for m in &mut out {
        if m.presence > 0.0 {
            m.probabilities.iter_mut().for_each(|p| *p /= m.presence);
        }
        m.presence = m.presence.clamp(0.0, 1.0);
    }
    out.sort_by_key(|m| m.subject);
    out
}

/// A planner's answer.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Decision<A> {
    /// The recommended action.
    pub action: A,
    /// Probability in `[0, 1]` that `action` is right; see [`ConfidenceBasis`].
    pub confidence: f64,
    /// How `confidence` was computed.
    pub confidence_basis: ConfidenceBasis,
    /// Per-action value estimates, in the model's action order.
    pub action_values: Vec<ActionValue<A>>,
    /// The belief's intent marginals of the other road users (empty for models without).
    pub intents: Vec<IntentMarginal>,
    /// Whether `intents` are exactly `intent_marginals` of the belief planned on (set by
    /// [`Decision::reported`]), so that a caller may reuse them for that belief; a planner
    /// with intents of its own (the FSM's heuristic ones) leaves it false. Not serialised.
    #[serde(skip)]
    pub intents_of_belief: bool,
    /// Search statistics.
    pub stats: SearchStats,
}

impl<A: Copy + PartialEq> Decision<A> {
    /// A search's decision on `belief`: `action_values[chosen]`'s action, its confidence the
    /// belief's oracle mass where the model has a ground truth (else `own_confidence()`,
    /// the planner's own figure and its basis), and the belief's intent marginals.
    pub(crate) fn reported<M: Pomdp<Action = A>>(
        model: &M,
        belief: &dyn Belief<M::State>,
        action_values: Vec<ActionValue<A>>,
        chosen: usize,
        own_confidence: impl FnOnce() -> (f64, ConfidenceBasis),
        stats: SearchStats,
    ) -> Self {
        let action = action_values[chosen].action;
        let (confidence, confidence_basis) = match oracle_confidence(model, belief, action) {
            Some(c) => (c, ConfidenceBasis::OracleMass),
            None => own_confidence(),
        };
        Decision {
            action,
            confidence,
            confidence_basis,
            action_values,
            intents: intent_marginals(model, belief),
            intents_of_belief: true,
            stats,
        }
    }
}

/// Errors a planner returns instead of a decision.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlanError {
    /// The model has no actions.
    #[error("the model has no actions")]
    NoActions,
    /// A setting is out of range.
    #[error("invalid planner setting: {0}")]
    InvalidConfig(String),
    /// Every state of the belief is terminal: there is nothing to decide.
    #[error("every state of the belief is terminal")]
    TerminalBelief,
    /// QMDP was given a state outside its value table.
    #[error("state index {index} is outside the solved model's {states} states")]
    UnknownState {
        /// The index.
        index: usize,
        /// States in the solved model.
        states: usize,
    },
}

/// The clock of one search: checks the budget cheaply (the time is read every few
/// simulations, not every one).
#[derive(Debug)]
pub(crate) struct SearchClock {
    start: Instant,
    budget: Budget,
    done: u64,
    interrupt: Option<Interrupt>,
}

impl SearchClock {
    const TIME_CHECK_EVERY: u64 = 8;

    pub(crate) fn start(budget: Budget) -> Self {
        SearchClock {
            start: Instant::now(),
            budget,
            done: 0,
            interrupt: None,
        }
    }

    /// The clock of a search that also stops when `interrupt` is raised.
    pub(crate) fn interruptible(budget: Budget, interrupt: &Interrupt) -> Self {
        SearchClock {
            interrupt: Some(interrupt.clone()),
            ..SearchClock::start(budget)
        }
    }

    /// Counts one finished simulation.
    pub(crate) fn tick(&mut self) {
        self.done += 1;
    }

    /// Simulations counted so far.
    pub(crate) fn done(&self) -> u64 {
        self.done
    }

    /// Time since the start.
    pub(crate) fn elapsed(&self) -> Duration {
        self.start.elapsed()
    }

    /// Returns why the search must stop now, if it must.
    pub(crate) fn exhausted(&self) -> Option<StopReason> {
        if let Some(n) = self.budget.simulations
            && self.done >= n
        {
            return Some(StopReason::SimulationBudget);
        }
        let check_time = self.done.is_multiple_of(Self::TIME_CHECK_EVERY);
        if let Some(d) = self.budget.deadline
            && check_time
            && self.start.elapsed() >= d
        {
            return Some(StopReason::Deadline);
        }
        // Checked after every simulation: one of a deep search over many scenarios can
        // take milliseconds.
        if let Some(interrupt) = &self.interrupt
            && self.done > 0
            && interrupt.is_raised()
        {
            return Some(StopReason::Interrupted);
        }
        None
    }
}

/// Belief mass of the states whose oracle action is `action`, if the model has a
/// [`crate::pomdp::GroundTruth`] that defines one for every state in the support.
pub fn oracle_confidence<M: Pomdp>(
    model: &M,
    belief: &dyn Belief<M::State>,
    action: M::Action,
) -> Option<f64> {
    let truth = model.ground_truth()?;
    let mut mass = 0.0;
    let mut defined = true;
    let mut oracle = PerRun::default();
    belief.for_each_weighted(
        &mut |s, w| match *oracle.of(s, |s| truth.oracle_action(s)) {
            Some(a) if a == action => mass += w,
            Some(_) => {}
            None => defined = false,
        },
    );
    defined.then_some(mass.clamp(0.0, 1.0))
}

/// Index of the largest value; ties go to the lowest index (deterministic).
pub fn argmax(values: impl IntoIterator<Item = f64>) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, v) in values.into_iter().enumerate() {
        if v.is_nan() {
            continue;
        }
        if best.is_none_or(|(_, b)| v > b) {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn budget_must_end() {
        assert!(
            Budget {
                simulations: None,
                deadline: None
            }
            .check()
            .is_err()
        );
        assert!(Budget::simulations(0).check().is_err());
        assert!(Budget::deadline(Duration::ZERO).check().is_err());
        assert!(Budget::new(10, Duration::from_millis(5)).check().is_ok());
    }

    #[test]
    fn clock_stops_when_interrupted_after_one_simulation() {
        let interrupt = Interrupt::new();
        let mut c = SearchClock::interruptible(Budget::simulations(1000), &interrupt);
        interrupt.raise();
        // Raised before the first simulation: one runs, so that an answer exists.
        assert_eq!(c.exhausted(), None);
        c.tick();
        assert_eq!(c.exhausted(), Some(StopReason::Interrupted));
        // Due at an instant already past.
        let past = Interrupt::at(Instant::now());
        let mut c = SearchClock::interruptible(Budget::simulations(1000), &past);
        c.tick();
        assert_eq!(c.exhausted(), Some(StopReason::Interrupted));
        // Never raised: the budget ends the search.
        let mut c = SearchClock::interruptible(Budget::simulations(2), &Interrupt::new());
        c.tick();
        assert_eq!(c.exhausted(), None);
        c.tick();
        assert_eq!(c.exhausted(), Some(StopReason::SimulationBudget));
    }

    #[test]
    fn clock_stops_on_simulations() {
        let mut c = SearchClock::start(Budget::simulations(3));
        for _ in 0..3 {
            assert_eq!(c.exhausted(), None);
            c.tick();
        }
        assert_eq!(c.exhausted(), Some(StopReason::SimulationBudget));
    }

    #[test]
    fn clock_stops_on_deadline() {
        let c = SearchClock::start(Budget::deadline(Duration::from_millis(1)));
        std::thread::sleep(Duration::from_millis(3));
        assert_eq!(c.exhausted(), Some(StopReason::Deadline));
    }

    #[test]
    fn argmax_breaks_ties_low_and_skips_nan() {
        assert_eq!(argmax([1.0, 3.0, 3.0]), Some(1));
        assert_eq!(argmax([f64::NAN, 2.0]), Some(1));
        assert_eq!(argmax(Vec::<f64>::new()), None);
    }
}
