//! The enumerable form of the right-of-way POMDP: two compact component models that QMDP
//! solves exactly, and the decomposition that maps a full state onto them.
//!
//! * The **vehicle component** is the full model restricted to the ego and one other
//!   vehicle, no pedestrians, no vehicles coming into view, arrival steps reduced to their
//!   order (which is all the rules compare).
//! * The **pedestrian component** is the ego and its two crosswalks, no vehicles.
//!
//! Both use the full model's own transition and reward functions ([`super::dynamics`]) on
//! states they can represent, so on those states they agree with the full model exactly
//! (tested). A full state projects onto one vehicle component per vehicle present (or an
//! empty one) and one pedestrian component; QMDP then adds up what each road user costs
//! the ego over the ego-alone baseline (an additive utility decomposition in the spirit of
//! Bouton et al. 2018; see `RowDecomposition`).

use super::RowAction;
use super::dynamics::{crosswalk_outcomes, ego_outcomes, other_outcomes, settle};
use super::model::RowModel;
use super::observation::{RowObservation, likelihood};
use super::state::{Agent, Other, RowState, VEHICLE_SLOTS};
use crate::intersection::Route;
use crate::intersection::zones::{CLEARED, EXITING, FAR, LINE};
use crate::pomdp::{Decomposition, EnumerablePomdp, ObservationModel, Pomdp, Step};
use rand::Rng;

/// Which component a [`ComponentModel`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ComponentKind {
    /// The ego and at most one other vehicle.
    Vehicle,
    /// The ego and its crosswalks.
    Pedestrian,
}

/// The time base canonical states are placed at.
const BASE_T: u8 = 10;

const EGO_CODES: usize = 7 * 2 * 2;
const OTHER_CODES: usize = 1 + 3 * 3 * 2 * 6 * 2 * 2;
const ARRIVAL_CODES: usize = 6;
const CROSSWALK_CODES: usize = 7 * 7;

/// One component of the decomposition, an enumerable POMDP in its own right.
#[derive(Clone, Debug)]
pub struct ComponentModel {
    /// The full model, with vehicle spawning (and for the vehicle component, pedestrians)
    /// switched off.
    pub model: RowModel,
    /// Which component.
    pub kind: ComponentKind,
}

fn encode_ego(a: &Agent) -> usize {
    ((a.zone - CLEARED) as usize * 2 + a.moving as usize) * 2 + a.stopped_once as usize
}

fn decode_ego(code: usize) -> Agent {
    Agent {
        zone: (code / 4) as i8 + CLEARED,
        moving: (code / 2) % 2 == 1,
        stopped_once: code % 2 == 1,
        arrival: None,
    }
}

fn encode_other(o: &Option<(usize, Other)>) -> usize {
    match o {
        None => 0,
        Some((k, o)) => {
            let a = &o.agent;
            let z = (a.zone - EXITING) as usize; // -2..=3 -> 0..=5
            1 + (((((k * 3 + o.route.index()) * 2 + o.runner as usize) * 6 + z) * 2
                + a.moving as usize)
                * 2
                + a.stopped_once as usize)
        }
    }
}

fn decode_other(code: usize) -> Option<(usize, Other)> {
    if code == 0 {
        return None;
    }
    let mut c = code - 1;
    let stopped_once = c % 2 == 1;
    c /= 2;
    let moving = c % 2 == 1;
    c /= 2;
    let zone = (c % 6) as i8 + EXITING;
    c /= 6;
    let runner = c % 2 == 1;
    c /= 2;
    let route = Route::ALL[c % 3];
    let k = c / 3;
    Some((
        k,
        Other {
            agent: Agent {
                zone,
                moving,
                stopped_once,
                arrival: None,
            },
            route,
            runner,
        },
    ))
}

/// Arrival order code: neither, ego only, other only, both with the other earlier, tied,
/// later.
fn encode_arrivals(ego: Option<u8>, other: Option<u8>) -> usize {
    match (ego, other) {
        (None, None) => 0,
        (Some(_), None) => 1,
        (None, Some(_)) => 2,
        (Some(e), Some(o)) if o < e => 3,
        (Some(e), Some(o)) if o == e => 4,
        _ => 5,
    }
}

fn decode_arrivals(code: usize) -> (Option<u8>, Option<u8>) {
    let e = BASE_T - 1;
    match code {
        0 => (None, None),
        1 => (Some(e), None),
        2 => (None, Some(e)),
        3 => (Some(e), Some(e - 1)),
        4 => (Some(e), Some(e)),
        _ => (Some(e - 1), Some(e)),
    }
}

impl ComponentModel {
    /// The vehicle or pedestrian component of `full`.
    pub fn new(full: &RowModel, kind: ComponentKind) -> Self {
        let mut model = full.clone();
        model.config.dynamics.spawn = 0.0;
        if kind == ComponentKind::Vehicle {
            model.config.dynamics.pedestrian_spawn = 0.0;
        }
        ComponentModel { model, kind }
    }

    /// The component state of `s` holding only the vehicle in slot `k` (or none), or only
    /// the crosswalks: its index. States the component cannot hold exactly (a vehicle
    /// zone beyond the component's range) are mapped to the nearest one.
    pub fn project(&self, s: &RowState, slot: Option<usize>) -> usize {
        let mut c = RowState {
            t: BASE_T,
            ego: s.ego,
            others: [None; VEHICLE_SLOTS],
            crosswalks: [0; 2],
            slippery: s.slippery,
            crashed: false,
        };
        match self.kind {
            ComponentKind::Vehicle => {
                if let Some(k) = slot {
                    c.others[k] = s.others[k].filter(|o| !o.agent.cleared());
                }
            }
            ComponentKind::Pedestrian => c.crosswalks = s.crosswalks,
        }
        self.canonical_index(&c)
    }

    fn canonical_index(&self, s: &RowState) -> usize {
        let ego = encode_ego(&s.ego);
        let slip = s.slippery as usize;
        match self.kind {
            ComponentKind::Vehicle => {
                let other = s
                    .others
                    .iter()
                    .enumerate()
                    .find_map(|(k, o)| o.filter(|o| !o.agent.cleared()).map(|o| (k, o)));
                let arrivals = encode_arrivals(
                    s.ego.arrival,
                    other.map(|(_, o)| o.agent.arrival).unwrap_or(None),
                );
                ((ego * OTHER_CODES + encode_other(&other)) * ARRIVAL_CODES + arrivals) * 2 + slip
            }
            ComponentKind::Pedestrian => {
                let cw = s.crosswalks[0].min(6) as usize * 7 + s.crosswalks[1].min(6) as usize;
                (ego * CROSSWALK_CODES + cw) * 2 + slip
            }
        }
    }

    fn all_outcomes(&self, s: &RowState, a: RowAction) -> Vec<(RowState, f64, f64)> {
        if self.model.is_terminal(s) {
            return vec![(*s, 1.0, 0.0)];
        }
        let mut partial: Vec<(RowState, f64)> = ego_outcomes(&self.model, s, a)
            .into_iter()
            .map(|(e, p)| (RowState { ego: e, ..*s }, p))
            .collect();
        for k in 0..VEHICLE_SLOTS {
            let outs = other_outcomes(&self.model, s, k);
            partial = branch(partial, &outs, |m, o| m.others[k] = o);
        }
        for c in 0..2 {
            let outs = crosswalk_outcomes(&self.model, s, c);
            partial = branch(partial, &outs, |m, r| m.crosswalks[c] = r);
        }
        partial
            .into_iter()
            .map(|(mut n, p)| {
                let r = settle(&self.model, s, a, &mut n);
                (n, p, r)
            })
            .collect()
    }
}

/// Every state of `partial` continued by every outcome of `outs` (set into it by `set`),
/// with the product of their probabilities, in order.
fn branch<T: Copy>(
    partial: Vec<(RowState, f64)>,
    outs: &[(T, f64)],
    set: impl Fn(&mut RowState, T),
) -> Vec<(RowState, f64)> {
    let set = &set;
    partial
        .into_iter()
        .flat_map(|(n, p)| {
            outs.iter().map(move |&(o, q)| {
                let mut m = n;
                set(&mut m, o);
                (m, p * q)
            })
        })
        .collect()
}

impl Pomdp for ComponentModel {
    type State = RowState;
    type Action = RowAction;
    type Observation = RowObservation;

    fn actions(&self) -> &[RowAction] {
        &RowAction::ALL
    }

    fn sample_initial_state<R: Rng + ?Sized>(&self, rng: &mut R) -> RowState {
        let s = self.model.sample_initial_state(rng);
        self.state(self.project(&s, Some(0)))
    }

    fn step<R: Rng + ?Sized>(
        &self,
        s: &RowState,
        a: RowAction,
        rng: &mut R,
    ) -> Step<RowState, RowObservation> {
        let step = self.model.step(s, a, rng);
        Step {
            next: self.state(self.canonical_index(&step.next)),
            ..step
        }
    }

    fn is_terminal(&self, s: &RowState) -> bool {
        self.model.is_terminal(s)
    }

    fn discount(&self) -> f64 {
        self.model.discount()
    }

    fn reward_range(&self) -> (f64, f64) {
        self.model.reward_range()
    }
}

impl ObservationModel for ComponentModel {
    fn observation_probability(
        &self,
        _s: &RowState,
        _a: RowAction,
        next: &RowState,
        obs: &RowObservation,
    ) -> f64 {
        likelihood(&self.model.config.noise, obs, next)
    }
}

impl EnumerablePomdp for ComponentModel {
    fn num_states(&self) -> usize {
        match self.kind {
            ComponentKind::Vehicle => EGO_CODES * OTHER_CODES * ARRIVAL_CODES * 2,
            ComponentKind::Pedestrian => EGO_CODES * CROSSWALK_CODES * 2,
        }
    }

    fn state_index(&self, s: &RowState) -> usize {
        self.canonical_index(s)
    }

    fn state(&self, index: usize) -> RowState {
        let slippery = index % 2 == 1;
        let rest = index / 2;
        let mut s = RowState {
            t: BASE_T,
            ego: Agent {
                zone: FAR,
                moving: true,
                stopped_once: false,
                arrival: None,
            },
            others: [None; VEHICLE_SLOTS],
            crosswalks: [0; 2],
            slippery,
            crashed: false,
        };
        match self.kind {
            ComponentKind::Vehicle => {
                let arrivals = rest % ARRIVAL_CODES;
                let rest = rest / ARRIVAL_CODES;
                let other = decode_other(rest % OTHER_CODES);
                s.ego = decode_ego(rest / OTHER_CODES);
                let (ea, oa) = decode_arrivals(arrivals);
                s.ego.arrival = ea;
                if let Some((k, mut o)) = other {
                    o.agent.arrival = oa;
                    s.others[k] = Some(o);
                }
            }
            ComponentKind::Pedestrian => {
                let cw = rest % CROSSWALK_CODES;
                s.ego = decode_ego(rest / CROSSWALK_CODES);
                s.ego.arrival = (s.ego.zone <= LINE).then_some(BASE_T - 1);
                s.crosswalks = [(cw / 7) as u8, (cw % 7) as u8];
            }
        }
        s
    }

    fn transitions(&self, state: usize, action: RowAction, out: &mut Vec<(usize, f64)>) {
        let s = self.state(state);
        for (n, p, _) in self.all_outcomes(&s, action) {
            let i = self.canonical_index(&n);
            match out.iter_mut().find(|(j, _)| *j == i) {
                Some((_, q)) => *q += p,
                None => out.push((i, p)),
            }
        }
    }

    fn transitions_and_reward(
        &self,
        state: usize,
        action: RowAction,
        out: &mut Vec<(usize, f64)>,
    ) -> f64 {
        let s = self.state(state);
        let mut reward = 0.0;
        for (n, p, r) in self.all_outcomes(&s, action) {
            reward += p * r;
            let i = self.canonical_index(&n);
            match out.iter_mut().find(|(j, _)| *j == i) {
                Some((_, q)) => *q += p,
                None => out.push((i, p)),
            }
        }
        reward
    }

    fn reward(&self, state: usize, action: RowAction) -> f64 {
        let s = self.state(state);
        self.all_outcomes(&s, action)
            .iter()
            .map(|(_, p, r)| p * r)
            .sum()
    }

    fn initial_distribution(&self) -> Vec<(usize, f64)> {
        let s = RowState {
            t: BASE_T,
            ego: Agent {
                zone: FAR,
                moving: true,
                stopped_once: false,
                arrival: None,
            },
            others: [None; VEHICLE_SLOTS],
            crosswalks: [0; 2],
            slippery: false,
            crashed: false,
        };
        vec![(self.canonical_index(&s), 1.0)]
    }
}

/// How a full right-of-way state projects onto the components: component 0 is the vehicle
/// component (once per vehicle present, or once empty), component 1 the pedestrian one.
#[derive(Clone, Debug)]
pub struct RowDecomposition {
    /// The vehicle component.
    pub vehicle: ComponentModel,
    /// The pedestrian component.
    pub pedestrian: ComponentModel,
}

impl RowDecomposition {
    /// Both components of `full`.
    pub fn new(full: &RowModel) -> Self {
        RowDecomposition {
            vehicle: ComponentModel::new(full, ComponentKind::Vehicle),
            pedestrian: ComponentModel::new(full, ComponentKind::Pedestrian),
        }
    }
}

impl Decomposition<RowModel> for RowDecomposition {
    /// `Q(s) = Q_base + Σ_vehicles (Q_vehicle − Q_base) + (Q_pedestrians − Q_base)`, where
    /// the base is the vehicle component with no vehicle: the ego's own progress is counted
    /// once and each road user adds what it costs.
    fn project(&self, s: &RowState, out: &mut Vec<(usize, usize, f64)>) {
        let base = self.vehicle.project(s, None);
        let mut terms = 0.0;
        for (k, _) in s.active_others() {
            out.push((0, self.vehicle.project(s, Some(k)), 1.0));
            terms += 1.0;
        }
        out.push((1, self.pedestrian.project(s, None), 1.0));
        terms += 1.0;
        out.push((0, base, 1.0 - terms));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Approach, Control};
    use crate::pomdp::right_of_way::{RowConfig, RowContext};

    fn full() -> RowModel {
        RowModel::new(
            RowContext {
                control: Control::Uncontrolled,
                ego_approach: Approach::South,
                ego_route: Route::Left,
            },
            RowConfig::default(),
        )
    }

    #[test]
    fn indices_round_trip() {
        for kind in [ComponentKind::Vehicle, ComponentKind::Pedestrian] {
            let c = ComponentModel::new(&full(), kind);
            for i in (0..c.num_states()).step_by(7) {
                // Some indices are non-canonical (an arrival order without a vehicle); every
                // index maps to a canonical one that maps to itself.
                let j = c.state_index(&c.state(i));
                assert_eq!(c.state_index(&c.state(j)), j, "{kind:?} {i}");
                assert_eq!(c.state(j), c.state(c.state_index(&c.state(j))));
            }
        }
    }

    #[test]
    fn transitions_are_distributions_and_match_sampling() {
        let c = ComponentModel::new(&full(), ComponentKind::Vehicle);
        let states: Vec<usize> = (0..c.num_states()).step_by(4_001).collect();
        crate::pomdp::checks::generative_matches_explicit(&c, &states, 3_000, 0.04);
    }

    #[test]
    fn the_component_agrees_with_the_full_model_on_its_states() {
        // Expected reward of the full model (spawning off) from a one-vehicle state equals
        // the component's.
        let mut m = full();
        m.config.dynamics.spawn = 0.0;
        m.config.dynamics.pedestrian_spawn = 0.0;
        let c = ComponentModel::new(&m, ComponentKind::Vehicle);
        let mut rng = crate::rng::rng_from_seed(3);
        for i in (0..c.num_states()).step_by(9_973) {
            let s = c.state(i);
            if c.is_terminal(&s) {
                continue;
            }
            for a in RowAction::ALL {
                let n = 4_000;
                let rewards: Vec<f64> = (0..n).map(|_| m.step(&s, a, &mut rng).reward).collect();
                let mean = rewards.iter().sum::<f64>() / n as f64;
                let var = rewards.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
                let se = (var / n as f64).sqrt();
                let exact = c.reward(i, a);
                assert!(
                    (mean - exact).abs() <= 4.0 * se + 1e-9,
                    "state {i} {a:?}: {mean} vs {exact} (se {se})"
                );
            }
        }
    }
}
