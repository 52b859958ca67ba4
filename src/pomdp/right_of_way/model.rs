//! [`RowModel`]: the right-of-way POMDP of one session, with every probability and reward
//! as a documented setting (`docs/MODEL.md` lists them with their values).

use super::RowAction;
use super::dynamics::{
    CumulativeDraw, Outcomes, crosswalk_outcomes, draw_other, ego_must_yield, ego_outcomes,
    ego_party, must_yield, order_clock, other_outcomes, other_party, runner_threat, settle,
    settle_state,
};
use super::observation::{CrosswalkView, Cue, RowObservation, VehicleView, likelihood};
use super::state::{Agent, Other, RowState, VEHICLE_SLOTS};
use crate::intersection::zones::{CLEARED, FAR, IN_BOX, LINE};
use crate::intersection::{Approach, ConflictTable, Control, Intent, Layout, Route};
use crate::pomdp::{GroundTruth, ObservationModel, PerRun, Pomdp, Step};
use crate::rng::{SimRng, noisy_reading};
use rand::{Rng, RngExt};
use rustc_hash::FxHashMap;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// What is known about the session and does not change: the sign control and the ego's
/// approach and intended route.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RowContext {
    /// Sign control.
    pub control: Control,
    /// The ego's approach.
    pub ego_approach: Approach,
    /// The driver's intended route.
    pub ego_route: Route,
}

/// Transition probabilities, per one-second step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DynamicsConfig {
    /// A moving vehicle advances one zone. Default 0.85.
    pub advance: f64,
    /// A vehicle in the far zone advances (the far zone is long). Default 0.5.
    pub far_advance: f64,
    /// A stopped ego gets going again within the step (multiplies the advance). Default 0.6.
    pub restart: f64,
    /// A compliant driver whose turn it is leaves the line. Default 0.8.
    pub other_go: f64,
    /// STOP brakes for the line at once: it multiplies the advance probability. Default 0.4.
    pub stop_advance: f64,
    /// YIELD slows to the approach speed: it multiplies the advance probability. Default 0.7.
    pub yield_advance: f64,
    /// Braking at the line while still moving slides into the box, dry road. Default 0.02.
    pub dry_slide: f64,
    /// ... and on a slippery road. Default 0.25.
    pub slippery_slide: f64,
    /// A vehicle comes into view on an empty approach. Default 0.01.
    pub spawn: f64,
    /// Route of a vehicle that comes into view: straight, left, right. Default 0.5/0.3/0.2.
    pub route_prior: [f64; 3],
    /// A vehicle that comes into view is a stop-runner. Default 0.05.
    pub runner_prior: f64,
    /// A driver who has not entered redraws route and compliance from the priors (changes
    /// their mind), per step. Default 0.03.
    pub intent_change: f64,
    /// A pedestrian steps onto a clear crosswalk of the ego's. Default 0.01.
    pub pedestrian_spawn: f64,
    /// Steps a pedestrian takes to cross. Default 6.
    pub pedestrian_steps: u8,
}

impl Default for DynamicsConfig {
    fn default() -> Self {
        DynamicsConfig {
            advance: 0.85,
            far_advance: 0.5,
            restart: 0.6,
            other_go: 0.8,
            stop_advance: 0.4,
            yield_advance: 0.7,
            dry_slide: 0.02,
            slippery_slide: 0.25,
            spawn: 0.01,
            route_prior: [0.5, 0.3, 0.2],
            runner_prior: 0.05,
            intent_change: 0.03,
            pedestrian_spawn: 0.01,
            pedestrian_steps: 6,
        }
    }
}

/// Rewards: `r_safety < 0`, `r_efficiency > 0` and a small cost of time.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardConfig {
    /// Cost of each step before the ego clears. Default 1.
    pub time: f64,
    /// The ego clears the intersection. Default +20.
    pub cleared: f64,
    /// A collision with a vehicle or a pedestrian. Default −200.
    pub collision: f64,
    /// Entering against the right of way, or without the all-way stop. Default −30.
    pub violation: f64,
    /// The recommendation differs from what the right-of-way rules prescribe in the true
    /// state (pedestrians first, the all-way stop, precedence, stop-runners). Default −5.
    pub misjudged: f64,
    /// STOP inside the box. Default −5.
    pub blocking: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        RewardConfig {
            time: 1.0,
            cleared: 20.0,
            collision: -200.0,
            violation: -30.0,
            misjudged: -5.0,
            blocking: -5.0,
        }
    }
}

/// The observation model's probabilities (the paper's noise, in zone terms).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseConfig {
    /// A frame is lost. Paper: 2 %.
    pub dropout: f64,
    /// A vehicle or crosswalk is hidden from view. Paper: 15 %.
    pub occlusion: f64,
    /// The observed zone is right (σ = 1 m position noise against 6.5–8 m zones). 0.85.
    pub zone_correct: f64,
    /// It is a neighbouring zone. 0.07.
    pub zone_adjacent: f64,
    /// Moving or stopped is seen right. 0.95.
    pub motion_correct: f64,
    /// A compliant driver's turn signal matches their route. 0.8.
    pub cue_correct: f64,
    /// A stop-runner's does. 0.5.
    pub runner_cue_correct: f64,
    /// The arrival order is right (the paper's ±1 step arrival error). 0.7.
    pub order_correct: f64,
    /// Braking is seen right for a vehicle approaching its line. 0.85.
    pub braking_correct: f64,
    /// Braking is reported for a vehicle elsewhere (uninformative). 0.3.
    pub braking_elsewhere: f64,
    /// A vehicle in view is missed. 0.01.
    pub miss: f64,
    /// A far vehicle is missed (out of range). 0.3.
    pub far_miss: f64,
    /// A vehicle is reported on an empty approach. 0.002.
    pub false_positive: f64,
    /// A pedestrian is missed, or reported on a clear crosswalk. 0.01.
    pub pedestrian_miss: f64,
    /// The road-condition hint is right. 0.8.
    pub road_hint_correct: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            dropout: 0.02,
            occlusion: 0.15,
            zone_correct: 0.85,
            zone_adjacent: 0.07,
            motion_correct: 0.95,
            cue_correct: 0.8,
            runner_cue_correct: 0.5,
            order_correct: 0.7,
            braking_correct: 0.85,
            braking_elsewhere: 0.3,
            miss: 0.01,
            far_miss: 0.3,
            false_positive: 0.002,
            pedestrian_miss: 0.01,
            road_hint_correct: 0.8,
        }
    }
}

/// Everything configurable about the model.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RowConfig {
    /// `T`.
    pub dynamics: DynamicsConfig,
    /// `R`.
    pub rewards: RewardConfig,
    /// `O`.
    pub noise: NoiseConfig,
    /// γ. Default 0.95.
    pub discount: f64,
    /// Prior probability that a vehicle is a stop-runner. Default 0.1.
    pub runner_prior: f64,
    /// Prior probability of a slippery road. Paper: 12 %.
    pub slippery_prior: f64,
    /// Episodes end after this many steps. Default 60.
    pub max_steps: u8,
    /// The length of one step, seconds: arrival steps are measured in it. Default 1 (the
    /// paper's).
    #[serde(default = "one_second")]
    pub step_seconds: f64,
}

fn one_second() -> f64 {
    1.0
}

impl Default for RowConfig {
    fn default() -> Self {
        RowConfig {
            dynamics: DynamicsConfig::default(),
            rewards: RewardConfig::default(),
            noise: NoiseConfig::default(),
            discount: 0.95,
            runner_prior: 0.1,
            slippery_prior: 0.12,
            max_steps: 60,
            step_seconds: 1.0,
        }
    }
}

/// The right-of-way POMDP of one session.
#[derive(Clone, Debug)]
pub struct RowModel {
    /// The fixed facts of the session.
    pub context: RowContext,
    /// Probabilities and rewards.
    pub config: RowConfig,
    conflicts: Arc<ConflictTable>,
}

impl RowModel {
    /// A model for `context` with `config`, on the default intersection layout.
    pub fn new(context: RowContext, config: RowConfig) -> Self {
        Self::with_conflicts(
            context,
            config,
            Arc::new(ConflictTable::new(&Layout::default())),
        )
    }

    /// A model sharing an existing conflict table.
    pub fn with_conflicts(
        context: RowContext,
        config: RowConfig,
        conflicts: Arc<ConflictTable>,
    ) -> Self {
        RowModel {
            context,
            config,
            conflicts,
        }
    }

    /// The conflict table.
    pub fn conflicts(&self) -> &ConflictTable {
        &self.conflicts
    }

    /// The junction the session is at.
    pub fn layout(&self) -> &Layout {
        self.conflicts.layout()
    }

    /// Whether traffic on `approach` must stop at its line: the rule set's sign there, or
    /// the layout's own.
    pub fn must_stop(&self, approach: Approach) -> bool {
        self.context.control.must_stop_at(self.layout(), approach)
    }

    /// The route prior of a vehicle in slot `k`: the configured one, with the routes into
    /// an arm the junction lacks taken out and the rest scaled up.
    pub fn route_prior(&self, k: usize) -> [f64; 3] {
        let prior = self.config.dynamics.route_prior;
        let from = self.slot_approach(k);
        let layout = self.layout();
        if Route::ALL.iter().all(|&r| layout.has_route(from, r)) {
            return prior;
        }
        let mut masked = prior;
        for (p, r) in masked.iter_mut().zip(Route::ALL) {
            if !layout.has_route(from, r) {
                *p = 0.0;
            }
        }
        let total: f64 = masked.iter().sum();
        if total > 0.0 {
            masked.map(|p| p / total)
        } else {
            masked
        }
    }

    /// How often a vehicle comes into view on slot `k`'s empty approach, per step: never on
    /// an arm the junction lacks.
    pub fn spawn_rate(&self, k: usize) -> f64 {
        if self.layout().has(self.slot_approach(k)) {
            self.config.dynamics.spawn
        } else {
            0.0
        }
    }

    /// The absolute approach of slot `k`.
    pub fn slot_approach(&self, k: usize) -> Approach {
        self.context.ego_approach.rotated(k + 1)
    }

    /// The slot of an absolute approach (`None` for the ego's own).
    pub fn slot_of(&self, approach: Approach) -> Option<usize> {
        (0..VEHICLE_SLOTS).find(|&k| self.slot_approach(k) == approach)
    }

    /// The true intent of the vehicle in slot `k` relative to the ego, if there is one.
    pub fn intent(&self, s: &RowState, k: usize) -> Option<Intent> {
        let o = s.others[k].filter(|o| !o.agent.cleared())?;
        let yields = !o.runner
            && !o.agent.entered()
            && must_yield(
                self,
                &order_clock(self, s),
                other_party(self, k, &o),
                ego_party(self, s),
            );
        Some(if yields {
            Intent::Yield
        } else {
            Intent::going(o.route)
        })
    }

    fn sample_from(outcomes: &[(impl Copy, f64)], rng: &mut (impl Rng + ?Sized)) -> usize {
        let mut draw = CumulativeDraw::new(rng);
        outcomes
            .iter()
            .position(|(_, p)| draw.lands(*p))
            .unwrap_or_else(|| outcomes.len() - 1)
    }

    /// `n` equally weighted particles consistent with a first observation: each seen
    /// vehicle placed as seen (its zone perturbed by the zone noise), its route drawn from
    /// its turn signal, its compliance from the prior; occluded approaches and crosswalks
    /// filled at random.
    pub fn initial_particles(
        &self,
        obs: &RowObservation,
        n: usize,
        rng: &mut SimRng,
    ) -> Vec<RowState> {
        let noise = &self.config.noise;
        let d = &self.config.dynamics;
        (0..n)
            .map(|_| {
                let mut s = RowState {
                    t: 0,
                    ego: obs.ego,
                    others: [None; VEHICLE_SLOTS],
                    crosswalks: [0; 2],
                    slippery: rng.random_bool(if obs.slippery_hint { 0.35 } else { 0.04 }),
                    crashed: false,
                };
                for (k, view) in obs.vehicles.iter().enumerate() {
                    let vehicle = |zone: i8, moving: bool, cue: Cue, rng: &mut SimRng| {
                        let weights: Vec<f64> = Route::ALL
                            .iter()
                            .zip(self.route_prior(k))
                            .map(|(r, p)| {
                                p * super::observation::cue_likelihood(noise, cue, *r, false)
                            })
                            .collect();
                        let total: f64 = weights.iter().sum();
                        let mut u = rng.random::<f64>() * total;
                        let mut route = Route::Straight;
                        for (r, w) in Route::ALL.iter().zip(&weights) {
                            if u < *w {
                                route = *r;
                                break;
                            }
                            u -= w;
                        }
                        let jitter = rng.random::<f64>();
                        let zone = if jitter < noise.zone_adjacent {
                            (zone + 1).min(FAR)
                        } else if jitter < 2.0 * noise.zone_adjacent {
                            (zone - 1).max(CLEARED + 1)
                        } else {
                            zone
                        };
                        Some(Other {
                            agent: Agent {
                                zone,
                                moving,
                                stopped_once: zone == LINE && !moving,
                                arrival: (zone <= LINE).then_some(0),
                            },
                            route,
                            runner: rng.random_bool(self.config.runner_prior),
                        })
                    };
                    s.others[k] = match view {
                        VehicleView::Absent => None,
                        VehicleView::Seen {
                            zone,
                            moving,
                            decelerating,
                            cue,
                            ..
                        } => {
                            let mut v = vehicle(*zone, *moving, *cue, rng);
                            // Braking (or not) on the approach says who is a stop-runner.
                            if let Some(o) = v.as_mut() {
                                let prior = self.config.runner_prior;
                                let runner_like = super::observation::braking_likelihood(
                                    noise,
                                    *decelerating,
                                    &Other { runner: true, ..*o },
                                );
                                let compliant_like = super::observation::braking_likelihood(
                                    noise,
                                    *decelerating,
                                    &Other {
                                        runner: false,
                                        ..*o
                                    },
                                );
                                let p = prior * runner_like
                                    / (prior * runner_like + (1.0 - prior) * compliant_like);
                                o.runner = rng.random_bool(p);
                            }
                            v
                        }
                        VehicleView::Occluded if obs.dropout || rng.random_bool(0.5) => {
                            let zone = rng.random_range(IN_BOX..=FAR);
                            vehicle(zone, true, Cue::None, rng)
                        }
                        VehicleView::Occluded => None,
                    };
                }
                for (c, view) in obs.crosswalks.iter().enumerate() {
                    let occupied = match view {
                        CrosswalkView::Occupied => true,
                        CrosswalkView::Occluded => rng.random_bool(0.3),
                        CrosswalkView::Clear => false,
                    };
                    if occupied {
                        s.crosswalks[c] = rng.random_range(1..=d.pedestrian_steps);
                    }
                }
                s
            })
            .collect()
    }
}

impl Pomdp for RowModel {
    type State = RowState;
    type Action = RowAction;
    type Observation = RowObservation;

    fn actions(&self) -> &[RowAction] {
        &RowAction::ALL
    }

    fn action_index(&self, action: RowAction) -> Option<usize> {
        Some(action.index())
    }

    fn sample_initial_state<R: Rng + ?Sized>(&self, rng: &mut R) -> RowState {
        let mut others = [None; VEHICLE_SLOTS];
        for (k, o) in others.iter_mut().enumerate() {
            if self.layout().has(self.slot_approach(k)) && rng.random_bool(0.5) {
                let zone = rng.random_range(LINE..=FAR);
                *o = Some(Other {
                    agent: Agent {
                        zone,
                        moving: zone != LINE,
                        stopped_once: zone == LINE,
                        arrival: (zone == LINE).then_some(0),
                    },
                    route: {
                        let drawn = Route::ALL[rng.random_range(0..3)];
                        let from = self.slot_approach(k);
                        if self.layout().has_route(from, drawn) {
                            drawn
                        } else {
                            Route::ALL
                                .into_iter()
                                .find(|&r| self.layout().has_route(from, r))
                                .unwrap_or(drawn)
                        }
                    },
                    runner: rng.random_bool(self.config.runner_prior),
                });
            }
        }
        RowState {
            t: 0,
            ego: Agent {
                zone: FAR,
                moving: true,
                stopped_once: false,
                arrival: None,
            },
            others,
            crosswalks: [0; 2],
            slippery: rng.random_bool(self.config.slippery_prior),
            crashed: false,
        }
    }

    fn step<R: Rng + ?Sized>(
        &self,
        s: &RowState,
        action: RowAction,
        rng: &mut R,
    ) -> Step<RowState, RowObservation> {
        let mut next = Factors::draw(self, s, action, rng);
        let reward = settle(self, s, action, &mut next);
        let observation = self.sample_observation(&next, rng);
        Step {
            next,
            observation,
            reward,
        }
    }

    fn is_terminal(&self, s: &RowState) -> bool {
        s.crashed || s.ego.cleared() || s.t >= self.config.max_steps
    }

    fn discount(&self) -> f64 {
        self.config.discount
    }

    fn reward_range(&self) -> (f64, f64) {
        let r = &self.config.rewards;
        (
            r.collision + 2.0 * r.violation + r.blocking + r.misjudged - r.time,
            r.cleared - r.time,
        )
    }

    fn ground_truth(&self) -> Option<&dyn GroundTruth<RowState, RowAction>> {
        Some(self)
    }
}

impl GroundTruth<RowState, RowAction> for RowModel {
    fn intents(&self, s: &RowState) -> Vec<(usize, usize)> {
        (0..VEHICLE_SLOTS)
            .filter_map(|k| self.intent(s, k).map(|i| (k, i as usize)))
            .collect()
    }

    fn intent_classes(&self) -> usize {
        Intent::ALL.len()
    }

    fn oracle_action(&self, s: &RowState) -> Option<RowAction> {
        Some(if s.ego.zone <= IN_BOX {
            RowAction::Go
        } else if s.crosswalks.iter().any(|c| *c > 0)
            || (self.must_stop(self.context.ego_approach) && !s.ego.stopped_once)
        {
            RowAction::Stop
        } else if ego_must_yield(self, s) || runner_threat(self, s) {
            RowAction::Yield
        } else {
            RowAction::Go
        })
    }
}

impl RowModel {
    /// Draws an observation of `s` from the observation model (what the planners imagine
    /// perception would report).
    pub fn sample_observation<R: Rng + ?Sized>(&self, s: &RowState, rng: &mut R) -> RowObservation {
        self.draw_observation(s, rng)
    }

    /// The body of [`Self::sample_observation`], always inlined, so that where the
    /// observation is dropped (a particle filter's step) the optimiser removes the building
    /// and keeps only the draws: the random stream stays the one a step per particle draws.
    #[inline(always)]
    fn draw_observation<R: Rng + ?Sized>(&self, s: &RowState, rng: &mut R) -> RowObservation {
        let noise = &self.config.noise;
        let mut obs = RowObservation {
            ego: s.ego,
            vehicles: [VehicleView::Occluded; VEHICLE_SLOTS],
            crosswalks: [CrosswalkView::Occluded; 2],
            slippery_hint: false,
            dropout: rng.random_bool(noise.dropout),
        };
        if obs.dropout {
            return obs;
        }
        for (k, view) in obs.vehicles.iter_mut().enumerate() {
            let present = s.others[k].filter(|o| !o.agent.cleared());
            let u: f64 = rng.random::<f64>();
            *view = match present {
                None if u < noise.occlusion => VehicleView::Occluded,
                None => VehicleView::Absent,
                Some(_) if u < noise.occlusion => VehicleView::Occluded,
                Some(o) => {
                    let miss = if o.agent.zone == FAR {
                        noise.far_miss
                    } else {
                        noise.miss
                    };
                    if u < noise.occlusion + miss {
                        VehicleView::Absent
                    } else {
                        self.sample_seen(&o, s.ego.arrival, rng)
                    }
                }
            };
        }
        for (c, view) in obs.crosswalks.iter_mut().enumerate() {
            let occupied = s.crosswalks[c] > 0;
            let u: f64 = rng.random::<f64>();
            *view = if u < noise.occlusion {
                CrosswalkView::Occluded
            } else if u < noise.occlusion + noise.pedestrian_miss {
                if occupied {
                    CrosswalkView::Clear
                } else {
                    CrosswalkView::Occupied
                }
            } else if occupied {
                CrosswalkView::Occupied
            } else {
                CrosswalkView::Clear
            };
        }
        obs.slippery_hint = noisy_reading(s.slippery, noise.road_hint_correct, rng);
        obs
    }

    /// The view of a vehicle `o` that perception sees: its zone, motion, turn cue, arrival
    /// order against the ego's `ego_arrival` and braking, each drawn with its noise.
    #[inline(always)]
    fn sample_seen<R: Rng + ?Sized>(
        &self,
        o: &Other,
        ego_arrival: Option<u8>,
        rng: &mut R,
    ) -> VehicleView {
        use super::observation::Order;
        let noise = &self.config.noise;
        let j: f64 = rng.random::<f64>();
        let zone = if j < noise.zone_adjacent {
            (o.agent.zone + 1).min(FAR)
        } else if j < 2.0 * noise.zone_adjacent {
            (o.agent.zone - 1).max(CLEARED)
        } else {
            o.agent.zone
        };
        let moving = noisy_reading(o.agent.moving, noise.motion_correct, rng);
        let right = if o.runner {
            noise.runner_cue_correct
        } else {
            noise.cue_correct
        };
        let cue = Cue::sampled(o.route, right, rng);
        let truth = Order::between(o.agent.arrival, ego_arrival);
        let order = match truth {
            Order::Unknown => Order::Unknown,
            t => {
                let v: f64 = rng.random::<f64>();
                if v < noise.order_correct {
                    t
                } else {
                    let shifted = if v < (1.0 + noise.order_correct) / 2.0 {
                        -1
                    } else {
                        1
                    };
                    match (t, shifted) {
                        (Order::Earlier, 1) | (Order::Later, -1) => Order::Tie,
                        (Order::Tie, -1) => Order::Earlier,
                        (Order::Tie, _) => Order::Later,
                        (t, _) => t,
                    }
                }
            }
        };
        let decelerating = match super::observation::brakes(o) {
            Some(t) => noisy_reading(t, noise.braking_correct, rng),
            None => rng.random_bool(noise.braking_elsewhere),
        };
        VehicleView::Seen {
            zone,
            moving,
            decelerating,
            cue,
            order,
            yielding: false,
        }
    }
}

impl ObservationModel for RowModel {
    fn observation_probability(
        &self,
        _s: &RowState,
        _a: RowAction,
        next: &RowState,
        obs: &RowObservation,
    ) -> f64 {
        likelihood(&self.config.noise, obs, next)
    }

    /// As the default, but the factors' outcome lists are built once per distinct state and
    /// the likelihood once per run of equal successors; the observation each step would
    /// draw is drawn and dropped through the sampler's inlined body, whose building the
    /// optimiser removes, so the random stream is the same.
    fn step_weighted<R: Rng + ?Sized>(
        &self,
        states: &[RowState],
        action: RowAction,
        observation: &RowObservation,
        rng: &mut R,
        weighed: &mut dyn FnMut(usize, RowState, f64),
    ) {
        // Resampling leaves a few distinct states in many copies, side by side or not
        // (12-40 distinct of 500 on a typical frame): the outcome lists are built once for
        // each, in the order the states first appear.
        let mut index: FxHashMap<RowState, usize> = FxHashMap::default();
        let mut built: Vec<Factors> = Vec::new();
        let mut current: Option<(RowState, usize)> = None;
        let mut likelihoods = PerRun::default();
        for (i, s) in states.iter().enumerate() {
            let k = match current {
                Some((from, k)) if from == *s => k,
                _ => {
                    let k = *index.entry(*s).or_insert_with(|| {
                        built.push(Factors::of(self, s, action));
                        built.len() - 1
                    });
                    current = Some((*s, k));
                    k
                }
            };
            let mut next = built[k].sample(s, rng);
            settle_state(self, s, &mut next);
            let _ = self.draw_observation(&next, rng);
            let l = *likelihoods.of(&next, |next| {
                likelihood(&self.config.noise, observation, next)
            });
            weighed(i, next, l);
        }
    }
}

/// The outcome lists of every factor of a transition from one state under one action
/// (ego, each vehicle slot, each crosswalk), before [`settle`] completes a draw of them.
struct Factors {
    ego: Outcomes<Agent, 2>,
    others: [Outcomes<Option<Other>, 12>; VEHICLE_SLOTS],
    crosswalks: [Outcomes<u8, 2>; 2],
}

impl Factors {
    fn of(model: &RowModel, s: &RowState, action: RowAction) -> Self {
        Factors {
            ego: ego_outcomes(model, s, action),
            others: std::array::from_fn(|k| other_outcomes(model, s, k)),
            crosswalks: std::array::from_fn(|c| crosswalk_outcomes(model, s, c)),
        }
    }

    /// One draw of every factor, in the order ego, slots, crosswalks.
    fn sample<R: Rng + ?Sized>(&self, s: &RowState, rng: &mut R) -> RowState {
        let mut next = *s;
        next.ego = self.ego[RowModel::sample_from(&self.ego, rng)].0;
        for (k, o) in self.others.iter().enumerate() {
            next.others[k] = o[RowModel::sample_from(o, rng)].0;
        }
        for (c, o) in self.crosswalks.iter().enumerate() {
            next.crosswalks[c] = o[RowModel::sample_from(o, rng)].0;
        }
        next
    }

    /// The draw [`Self::sample`] makes on [`Self::of`]'s lists, with each vehicle slot's
    /// drawn as its list is walked, not built: a single step uses its lists once.
    fn draw<R: Rng + ?Sized>(
        model: &RowModel,
        s: &RowState,
        action: RowAction,
        rng: &mut R,
    ) -> RowState {
        let mut next = *s;
        let ego = ego_outcomes(model, s, action);
        next.ego = ego[RowModel::sample_from(&ego, rng)].0;
        for k in 0..VEHICLE_SLOTS {
            next.others[k] = draw_other(model, s, k, rng);
        }
        for c in 0..next.crosswalks.len() {
            let o = crosswalk_outcomes(model, s, c);
            next.crosswalks[c] = o[RowModel::sample_from(&o, rng)].0;
        }
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::intersection::{Approach, Control};
    use crate::pomdp::right_of_way::RowContext;
    use crate::rng::rng_from_seed;

    /// `step_weighted`'s shortcuts (outcome lists per run of equal states, a likelihood per
    /// run of equal successors) give what one `step` per state gives, draw for draw.
    #[test]
    fn step_weighted_is_one_step_per_state() {
        let model = RowModel::new(
            RowContext {
                control: Control::AllWayStop,
                ego_approach: Approach::South,
                ego_route: Route::Left,
            },
            RowConfig::default(),
        );
        let mut rng = rng_from_seed(11);
        let mut states = Vec::new();
        for _ in 0..40 {
            let s = model.sample_initial_state(&mut rng);
            // Runs of copies, as resampling leaves them.
            states.extend(std::iter::repeat_n(s, 1 + states.len() % 5));
        }
        // Copies apart from their first run, and states later in an episode.
        states.extend_from_within(0..30);
        states.extend(stepped_states(&model, 60, &mut rng));
        states.extend_from_within(10..20);
        let obs = model.sample_observation(&states[0], &mut rng);
        for action in RowAction::ALL {
            let (mut a, mut b) = (rng_from_seed(5), rng_from_seed(5));
            let mut shared = Vec::new();
            model.step_weighted(&states, action, &obs, &mut a, &mut |i, s, l| {
                shared.push((i, s, l))
            });
            let plain: Vec<(usize, RowState, f64)> = states
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let next = model.step(s, action, &mut b).next;
                    (
                        i,
                        next,
                        model.observation_probability(s, action, &next, &obs),
                    )
                })
                .collect();
            assert_eq!(shared, plain, "{action:?}");
            assert_eq!(a.random::<u64>(), b.random::<u64>(), "the streams part");
            assert!(plain.iter().any(|(_, _, l)| *l > 0.0));
        }
    }

    /// A step's draw, walking each vehicle slot's outcomes as far as the draw, is the draw
    /// of the built lists, state for state and number for number: under the default
    /// dynamics, with no change of mind, and with vehicles certain to appear or never.
    #[test]
    fn a_step_draws_what_the_outcome_lists_draw() {
        let variants: [fn(&mut DynamicsConfig); 4] = [
            |_| {},
            |d| d.intent_change = 0.0,
            |d| d.spawn = 1.0,
            |d| {
                d.spawn = 0.0;
                d.runner_prior = 0.0;
            },
        ];
        for (v, vary) in variants.iter().enumerate() {
            let mut config = RowConfig::default();
            vary(&mut config.dynamics);
            let model = RowModel::new(
                RowContext {
                    control: [Control::AllWayStop, Control::Uncontrolled][v % 2],
                    ego_approach: Approach::West,
                    ego_route: Route::Straight,
                },
                config,
            );
            let mut rng = rng_from_seed(23 + v as u64);
            let mut states: Vec<RowState> = (0..40)
                .map(|_| model.sample_initial_state(&mut rng))
                .collect();
            states.extend(stepped_states(&model, 200, &mut rng));
            let mut with_vehicles = 0;
            for s in &states {
                with_vehicles += s.others.iter().flatten().count();
                for action in RowAction::ALL {
                    let seed = rng.random::<u64>();
                    let (mut a, mut b) = (rng_from_seed(seed), rng_from_seed(seed));
                    assert_eq!(
                        Factors::draw(&model, s, action, &mut a),
                        Factors::of(&model, s, action).sample(s, &mut b),
                        "variant {v}, {action:?} from {s:?}"
                    );
                    assert_eq!(a.random::<u64>(), b.random::<u64>(), "the streams part");
                }
            }
            assert!(with_vehicles > 100, "variant {v}: too few vehicles to test");
        }
    }

    /// States of a few episodes under random actions: vehicles at every zone, moving or
    /// not, with arrivals, as a filter meets them.
    fn stepped_states(model: &RowModel, n: usize, rng: &mut SimRng) -> Vec<RowState> {
        let mut out = Vec::new();
        while out.len() < n {
            let mut s = model.sample_initial_state(rng);
            for _ in 0..12 {
                if model.is_terminal(&s) {
                    break;
                }
                let action = RowAction::ALL[rng.random_range(0..RowAction::ALL.len())];
                s = model.step(&s, action, rng).next;
                out.push(s);
            }
        }
        out
    }
}
