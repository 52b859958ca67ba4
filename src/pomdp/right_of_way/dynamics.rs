//! The transition `T` and reward `R` of the right-of-way POMDP.
//!
//! A step factors, given the current state, into independent outcomes for the ego, each
//! other vehicle and each crosswalk ([`ego_outcomes`], [`other_outcomes`],
//! [`crosswalk_outcomes`]); the reward and the collision flag then follow from the combined
//! result ([`settle`]). The generative model samples each factor; the enumerable one
//! multiplies them out. Both use these functions, so they agree by construction.

use super::RowAction;
use super::model::RowModel;
use super::state::{Agent, Other, RowState};
use crate::intersection::zones::{CLEARED, EXITING, FAR, IN_BOX, LINE, NEAR};
use crate::intersection::{Approach, Claim, Control, OrderClock, Route};
use crate::pomdp::GroundTruth;
use rand::{Rng, RngExt};
use smallvec::{SmallVec, smallvec};
use std::ops::ControlFlow;

/// A factor's possible outcomes with their probabilities, kept inline: a step samples one
/// per factor for every particle, so the lists must not touch the heap. `N` bounds the
/// list (an other vehicle has at most 2 moves × 3 routes × 2 compliances).
pub(crate) type Outcomes<T, const N: usize> = SmallVec<[(T, f64); N]>;

/// One draw from outcomes met in list order: one uniform number, and the first outcome
/// whose running sum of probabilities exceeds it (the last one met if none does). The one
/// rule behind a draw from a built list and from a walked one.
pub(crate) struct CumulativeDraw {
    u: f64,
    acc: f64,
}

impl CumulativeDraw {
    /// A draw with its uniform number taken from `rng`.
    pub(crate) fn new<R: Rng + ?Sized>(rng: &mut R) -> Self {
        CumulativeDraw {
            u: rng.random::<f64>(),
            acc: 0.0,
        }
    }

    /// Adds the next outcome's probability `p`: whether the draw lands on it.
    pub(crate) fn lands(&mut self, p: f64) -> bool {
        self.acc += p;
        self.u < self.acc
    }
}

/// A vehicle as the precedence rules see it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Party<'a> {
    pub agent: &'a Agent,
    pub approach: Approach,
    pub route: Route,
}

/// The step at which `a` (on `approach`) reached or is expected to reach its line at step
/// `now` (zones count as steps; on a stop-controlled arm, arrival counts once it has
/// stopped).
fn expected_arrival(a: &Agent, approach: Approach, now: f64, model: &RowModel) -> f64 {
    match a.arrival {
        Some(step) if !model.must_stop(approach) || a.stopped_once => step as f64,
        _ => now + a.zone.max(0) as f64,
    }
}

/// A party as the rule set reads it at step `now`.
fn claim(p: Party, now: f64, model: &RowModel) -> Claim {
    Claim {
        approach: p.approach,
        route: p.route,
        committed: p.agent.entered(),
        arrival: expected_arrival(p.agent, p.approach, now, model),
    }
}

/// The order's clock in state `s`, once for every pair the state's precedence compares:
/// steps are whole (arrivals in the same step tie, a step apart do not), and under right
/// before left whether the state's vehicles are in a standoff.
pub(crate) fn order_clock(model: &RowModel, s: &RowState) -> OrderClock {
    let control = model.context.control;
    let mut clock = OrderClock {
        now: s.t as f64,
        tie_window: 0.5,
        horizon: 4.0,
        standoff: false,
        traffic: model.layout().traffic(),
    };
    if control == Control::RightBeforeLeft {
        let waiting: Vec<Claim> = std::iter::once(ego_party(model, s))
            .chain(s.active_others().map(|(k, o)| other_party(model, k, o)))
            .map(|p| claim(p, clock.now, model))
            .collect();
        clock.standoff = control.standoff(&waiting, &clock, model.conflicts());
    }
    clock
}

/// Whether `x` must let `y` go first: the session's rule set ([`Control::yields`]) on
/// zones and steps, on the state's [`order_clock`]. A vehicle in the box never yields (the
/// model has no stop in the box).
pub(crate) fn must_yield(model: &RowModel, clock: &OrderClock, x: Party, y: Party) -> bool {
    if model
        .conflicts()
        .conflict(x.approach, x.route, y.approach, y.route)
        .is_none()
    {
        return false;
    }
    if y.agent.zone <= EXITING || x.agent.zone <= EXITING {
        return false;
    }
    match (x.agent.entered(), y.agent.entered()) {
        (true, _) => return false,
        (false, true) => return true,
        _ => {}
    }
    let control = model.context.control;
    control.yields(
        &claim(x, clock.now, model),
        &claim(y, clock.now, model),
        clock,
    )
}

/// The ego as a party.
pub(crate) fn ego_party<'a>(model: &RowModel, s: &'a RowState) -> Party<'a> {
    Party {
        agent: &s.ego,
        approach: model.context.ego_approach,
        route: model.context.ego_route,
    }
}

/// Other vehicle `k` as a party.
pub(crate) fn other_party<'a>(model: &RowModel, k: usize, o: &'a Other) -> Party<'a> {
    Party {
        agent: &o.agent,
        approach: model.slot_approach(k),
        route: o.route,
    }
}

/// Whether the ego must yield to someone in `s`.
pub(crate) fn ego_must_yield(model: &RowModel, s: &RowState) -> bool {
    let (ego, clock) = (ego_party(model, s), order_clock(model, s));
    s.active_others()
        .any(|(k, o)| must_yield(model, &clock, ego, other_party(model, k, o)))
}

/// Whether a stop-runner on a conflicting path will reach the intersection about when the
/// ego would.
pub(crate) fn runner_threat(model: &RowModel, s: &RowState) -> bool {
    let ego = ego_party(model, s);
    s.active_others().any(|(k, o)| {
        let p = other_party(model, k, o);
        o.runner
            && o.agent.zone >= IN_BOX
            && model
                .conflicts()
                .conflict(ego.approach, ego.route, p.approach, p.route)
                .is_some()
            && o.agent.zone <= s.ego.zone.max(0) + 2
    })
}

fn arrive(mut a: Agent, t: u8) -> Agent {
    if a.zone <= LINE && a.arrival.is_none() {
        a.arrival = Some(t.saturating_add(1));
    }
    if a.zone == LINE && !a.moving {
        a.stopped_once = true;
    }
    a
}

fn advanced(a: &Agent, moving: bool) -> Agent {
    Agent {
        zone: a.zone - 1,
        moving,
        ..*a
    }
}

fn held(a: &Agent) -> Agent {
    Agent {
        moving: false,
        ..*a
    }
}

/// The ego's possible next agent states under `action`, with probabilities.
pub(crate) fn ego_outcomes(
    model: &RowModel,
    s: &RowState,
    action: RowAction,
) -> Outcomes<Agent, 2> {
    let d = &model.config.dynamics;
    let e = &s.ego;
    let t = s.t;
    let mut out: Outcomes<Agent, 2> = match e.zone {
        CLEARED => smallvec![(*e, 1.0)],
        EXITING | IN_BOX if action == RowAction::Stop => smallvec![(held(e), 1.0)],
        EXITING | IN_BOX => smallvec![(advanced(e, true), d.advance), (*e, 1.0 - d.advance)],
        LINE => match action {
            RowAction::Go => {
                let p = if e.moving { d.advance } else { d.restart };
                smallvec![(advanced(e, true), p), (held(e), 1.0 - p)]
            }
            _ => {
                // Braking at the line itself, still moving: on a slippery road the ego may
                // slide into the box.
                let slide = if !e.moving {
                    0.0
                } else if s.slippery {
                    d.slippery_slide
                } else {
                    d.dry_slide
                };
                let mut v: Outcomes<Agent, 2> = smallvec![(held(e), 1.0 - slide)];
                if slide > 0.0 {
                    v.push((advanced(e, true), slide));
                }
                v
            }
        },
        zone => {
            let base = if zone == FAR {
                d.far_advance
            } else {
                d.advance
            };
            // STOP brakes for the line at once, YIELD slows to the approach speed, GO cruises.
            let base = match action {
                RowAction::Stop => base * d.stop_advance,
                RowAction::Yield => base * d.yield_advance,
                RowAction::Go => base,
            };
            let p = if e.moving { base } else { base * d.restart };
            // Braking for the line from the near zone ends at rest on it.
            let halt_at_line = action != RowAction::Go && zone == NEAR;
            smallvec![
                (advanced(e, !halt_at_line), p),
                (Agent { moving: true, ..*e }, 1.0 - p),
            ]
        }
    };
    // In place: a step builds this list for every particle.
    out.retain(|(_, p)| *p > 0.0);
    for (a, _) in out.iter_mut() {
        *a = arrive(*a, t);
    }
    out
}

/// Whether other vehicle `k` may leave its line now.
fn other_may_go(model: &RowModel, s: &RowState, k: usize, o: &Other) -> bool {
    if o.runner {
        return true;
    }
    if model.must_stop(model.slot_approach(k)) && !o.agent.stopped_once {
        return false;
    }
    let (me, clock) = (other_party(model, k, o), order_clock(model, s));
    if must_yield(model, &clock, me, ego_party(model, s)) {
        return false;
    }
    !s.active_others()
        .any(|(j, other)| j != k && must_yield(model, &clock, me, other_party(model, j, other)))
}

/// The possible next states of slot `k` (a vehicle, or an empty approach where one may
/// appear), with probabilities.
pub(crate) fn other_outcomes(
    model: &RowModel,
    s: &RowState,
    k: usize,
) -> Outcomes<Option<Other>, 12> {
    let mut out = Outcomes::new();
    visit_other_outcomes(model, s, k, |next, p| {
        out.push((next, p));
        ControlFlow::Continue(())
    });
    out
}

/// One draw of slot `k`'s next state, the one the generative step makes on
/// [`other_outcomes`] (one uniform number, the first outcome whose running sum exceeds it,
/// else the last), without building the list: a step walks it only as far as the draw.
pub(crate) fn draw_other<R: Rng + ?Sized>(
    model: &RowModel,
    s: &RowState,
    k: usize,
    rng: &mut R,
) -> Option<Other> {
    let mut draw = CumulativeDraw::new(rng);
    let mut drawn = s.others[k];
    visit_other_outcomes(model, s, k, |next, p| {
        drawn = next;
        if draw.lands(p) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    drawn
}

/// Hands `visit` the outcomes of slot `k` of positive probability, in list order, until it
/// breaks: the one body behind [`other_outcomes`] and [`draw_other`].
#[inline(always)]
fn visit_other_outcomes(
    model: &RowModel,
    s: &RowState,
    k: usize,
    mut visit: impl FnMut(Option<Other>, f64) -> ControlFlow<()>,
) {
    let d = &model.config.dynamics;
    let t = s.t;
    let Some(o) = s.others[k].filter(|o| !o.agent.cleared()) else {
        // An empty approach: a vehicle may come into view far out.
        let spawn = model.spawn_rate(k);
        if 1.0 - spawn > 0.0 && visit(None, 1.0 - spawn).is_break() {
            return;
        }
        for (route, pr) in Route::ALL.iter().zip(model.route_prior(k)) {
            for (runner, pc) in [(false, 1.0 - d.runner_prior), (true, d.runner_prior)] {
                let agent = Agent {
                    zone: FAR,
                    moving: true,
                    stopped_once: false,
                    arrival: None,
                };
                let p = spawn * pr * pc;
                let next = Some(Other {
                    agent,
                    route: *route,
                    runner,
                });
                if p > 0.0 && visit(next, p).is_break() {
                    return;
                }
            }
        }
        return;
    };
    let a = &o.agent;
    let with = |agent: Agent| Other {
        agent: arrive(agent, t),
        ..o
    };
    let moves: Outcomes<Other, 2> = match a.zone {
        EXITING | IN_BOX => smallvec![
            (with(advanced(a, true)), d.advance),
            (with(*a), 1.0 - d.advance),
        ],
        LINE => {
            if other_may_go(model, s, k, &o) {
                let p = if a.moving || o.runner {
                    d.advance
                } else {
                    d.other_go
                };
                smallvec![(with(advanced(a, true)), p), (with(held(a)), 1.0 - p)]
            } else {
                smallvec![(with(held(a)), 1.0)]
            }
        }
        zone => {
            let p = if zone == FAR {
                d.far_advance
            } else {
                d.advance
            };
            smallvec![
                (with(advanced(a, true)), p),
                (with(Agent { moving: true, ..*a }), 1.0 - p),
            ]
        }
    };
    // Before it commits, a driver may change their mind: route and compliance are redrawn
    // with a small probability (which also keeps a particle filter from losing them).
    let change = d.intent_change;
    if change <= 0.0 || a.entered() {
        for (n, p) in moves {
            if p > 0.0 && visit(Some(n), p).is_break() {
                return;
            }
        }
        return;
    }
    let prior = model.route_prior(k);
    for (n, p) in moves {
        for (route, pr) in Route::ALL.iter().zip(prior) {
            for (runner, pc) in [(false, 1.0 - d.runner_prior), (true, d.runner_prior)] {
                let mut q = change * pr * pc;
                if *route == n.route && runner == n.runner {
                    q += 1.0 - change;
                }
                let next = Other {
                    route: *route,
                    runner,
                    ..n
                };
                if p * q > 0.0 && visit(Some(next), p * q).is_break() {
                    return;
                }
            }
        }
    }
}

/// The possible next states of crosswalk `c` (steps a pedestrian still needs).
pub(crate) fn crosswalk_outcomes(model: &RowModel, s: &RowState, c: usize) -> Outcomes<u8, 2> {
    let d = &model.config.dynamics;
    let mut v: Outcomes<u8, 2> = match s.crosswalks[c] {
        0 => smallvec![
            (0, 1.0 - d.pedestrian_spawn),
            (d.pedestrian_steps, d.pedestrian_spawn),
        ],
        r => smallvec![(r - 1, 1.0)],
    };
    v.retain(|(_, p)| *p > 0.0);
    v
}

/// Completes a transition: given the state before, the action and the factor outcomes
/// already placed in `next`, sets the collision flag and returns the reward.
pub(crate) fn settle(
    model: &RowModel,
    s: &RowState,
    action: RowAction,
    next: &mut RowState,
) -> f64 {
    let r = &model.config.rewards;
    let collided = settle_state(model, s, next);
    if s.crashed || s.ego.cleared() {
        return 0.0;
    }
    let mut reward = -r.time;
    if next.ego.cleared() {
        reward += r.cleared;
    }
    if !s.ego.entered() && next.ego.entered() {
        if ego_must_yield(model, s) {
            reward += r.violation;
        }
        if model.must_stop(model.context.ego_approach) && !s.ego.stopped_once {
            reward += r.violation;
        }
    }
    if collided {
        reward += r.collision;
    }
    // A recommendation other than the one the right-of-way rules prescribe in the true
    // state (what the oracle would say) is a misjudgement. (A penalty, not a bonus for the
    // right one: a bonus would pay the ego for dawdling.)
    if model.oracle_action(s).is_some_and(|right| right != action) {
        reward += r.misjudged;
    }
    if action == RowAction::Stop && s.ego.entered() {
        reward += r.blocking;
    }
    reward
}

/// Completes a transition's state without its reward: the step count, the road surface
/// and the collision flag. Returns whether the ego collided on this step.
pub(crate) fn settle_state(model: &RowModel, s: &RowState, next: &mut RowState) -> bool {
    next.t = s.t.saturating_add(1);
    next.slippery = s.slippery;
    if s.crashed || s.ego.cleared() {
        next.crashed = s.crashed;
        return false;
    }
    let entering = !s.ego.entered() && next.ego.entered();
    // A collision: the ego in the box with a conflicting vehicle, or crossing a crosswalk a
    // pedestrian is on.
    let ego = ego_party(model, next);
    let hit_vehicle = next.ego.zone == IN_BOX
        && next.active_others().any(|(k, o)| {
            let p = other_party(model, k, o);
            o.agent.zone == IN_BOX
                && model
                    .conflicts()
                    .conflict(ego.approach, ego.route, p.approach, p.route)
                    .is_some()
        });
    let hit_pedestrian = (entering && (s.crosswalks[0] > 0 || next.crosswalks[0] > 0))
        || (s.ego.zone == IN_BOX
            && next.ego.zone == EXITING
            && (s.crosswalks[1] > 0 || next.crosswalks[1] > 0));
    let collided = hit_vehicle || hit_pedestrian;
    if collided {
        next.crashed = true;
    }
    collided
}
