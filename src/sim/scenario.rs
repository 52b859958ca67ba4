//! Scenarios and the generator of the paper's mix.
//!
//! A [`Scenario`] fixes everything random about one run: the control type, the road, the
//! ego's approach, route and arrival, up to three other vehicles (one per remaining
//! approach) with their routes, arrival times and compliance, pedestrians, and the seeds of
//! the sensor noise and the planner. The generator draws them with the paper's mix
//! (see [`GeneratorConfig`] and `docs/SCENARIOS.md`); a suite is `n` scenarios from one
//! seed, the adversarial third first. The paper's suite is [`SuiteSeed::Paper60`].

use super::drivers::DriverProfile;
use crate::intersection::{Approach, Control, JunctionSpec, Layout, Route};
use crate::rng::{SimRng, child_rng, derive_seed};
use rand::RngExt;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// A vehicle of a scenario other than the ego.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct VehicleSpec {
    /// Where it comes from.
    pub approach: Approach,
    /// Where it goes.
    pub route: Route,
    /// When it would reach its line at cruise speed with no one in the way, seconds.
    pub arrival: f64,
    /// Its cruise speed, m/s.
    pub cruise: f64,
    /// Whether it ignores the stop sign and right of way.
    pub stop_runner: bool,
    /// Its body's length, metres (absent: a 4.5 m car).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// How its driver follows, accepts gaps and keeps the rules (absent: the paper's).
    #[serde(default, skip_serializing_if = "DriverProfile::is_paper")]
    pub profile: DriverProfile,
}

/// A pedestrian of a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PedestrianSpec {
    /// The road whose crosswalk they cross.
    pub road: Approach,
    /// When they step out, seconds.
    pub start: f64,
    /// Walking speed, m/s.
    pub speed: f64,
    /// Which kerb they start from.
    pub from_right: bool,
    /// Hidden from the ego's sensors until they step out.
    pub occluded_until_start: bool,
}

/// One scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Position in its suite.
    pub index: usize,
    /// Seed of everything random while it runs (sensor noise, planner).
    pub seed: u64,
    /// Whether it was drawn from the adversarial mix.
    pub adversarial: bool,
    /// Sign control.
    pub control: Control,
    /// Whether the road is slippery.
    pub slippery: bool,
    /// The ego's approach.
    pub ego_approach: Approach,
    /// The ego driver's intended route.
    pub ego_route: Route,
    /// When the ego would reach its line at cruise speed, seconds.
    pub ego_arrival: f64,
    /// The ego's cruise speed, m/s.
    pub ego_cruise: f64,
    /// The other vehicles (at most three, one per other approach).
    pub others: Vec<VehicleSpec>,
    /// The pedestrians.
    pub pedestrians: Vec<PedestrianSpec>,
    /// The junction (absent: the simulator's, by default the built-in one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub junction: Option<JunctionSpec>,
    /// Seconds between decisions (absent: the simulator's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decision_interval: Option<f64>,
}

impl Scenario {
    /// The junction the scenario runs at: its own, or `default` (also where its own
    /// does not validate, which the generator never draws).
    pub fn layout(&self, default: &Layout) -> Layout {
        self.junction
            .as_ref()
            .and_then(|j| Layout::new(j).ok())
            .unwrap_or_else(|| default.clone())
    }

    /// The family of its junction, for the results tables: `built-in`, or `3-arm` /
    /// `4-arm`, with `, left-hand` under left-hand traffic.
    pub fn family(&self) -> &'static str {
        let Some(j) = &self.junction else {
            return "built-in";
        };
        let arms = j.arms.as_ref().map_or(4, Vec::len);
        let left = j.traffic == Some(crate::intersection::TrafficSide::Left);
        match (arms, left) {
            (3, false) => "3-arm",
            (3, true) => "3-arm, left-hand",
            (_, false) => "4-arm",
            (_, true) => "4-arm, left-hand",
        }
    }

    /// A one-line description, in the style of the paper's Table 2 (with the junction's
    /// family first where the scenario has its own junction).
    pub fn describe(&self) -> String {
        let mut s = format!(
            "{}{}{} ego from {:?} going {:?}, {} other vehicle(s)",
            if self.junction.is_some() {
                format!("[{}] ", self.family())
            } else {
                String::new()
            },
            if self.adversarial {
                "adversarial, "
            } else {
                ""
            },
            match self.control {
                Control::Uncontrolled => "uncontrolled;",
                Control::AllWayStop => "all-way stop;",
                Control::RightBeforeLeft => "right before left;",
                Control::PriorityNorthSouth => "priority road north-south;",
                Control::PriorityEastWest => "priority road east-west;",
            },
            self.ego_approach,
            self.ego_route,
            self.others.len()
        );
        let runners = self.others.iter().filter(|o| o.stop_runner).count();
        if runners > 0 {
            s.push_str(&format!(", {runners} stop-runner(s)"));
        }
        if !self.pedestrians.is_empty() {
            s.push_str(&format!(", {} pedestrian(s)", self.pedestrians.len()));
        }
        if self.slippery {
            s.push_str(", slippery road");
        }
        s
    }
}

/// The probabilities of the scenario mix; the defaults are the paper's where it states
/// them, and documented choices where it does not (`docs/SCENARIOS.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratorConfig {
    /// Ego route probabilities: straight, left, right. Paper: 55 / 30 / 15 %.
    pub ego_route: [f64; 3],
    /// Probabilities of 0, 1, 2, 3 other vehicles.
    pub other_count: [f64; 4],
    /// Fraction of adversarial scenarios. Paper: about one third.
    pub adversarial_fraction: f64,
    /// Range of the per-scenario pedestrian probability. Paper: 12–25 %.
    pub pedestrian_probability: (f64, f64),
    /// Probability of a slippery road. Paper: 12 %.
    pub slippery: f64,
    /// Probability of an all-way stop (else uncontrolled).
    pub all_way_stop: f64,
    /// One rule set for every scenario instead of the paper's mix; everything else about
    /// each scenario is drawn as it would be, so that rule sets compare scenario by
    /// scenario.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rule_set: Option<Control>,
    /// Probability that another driver runs the sign, outside the adversarial mix.
    pub stop_runner: f64,
    /// In adversarial scenarios: probability that one driver is a stop-runner.
    pub adversarial_stop_runner: f64,
    /// In adversarial scenarios: probability of a pedestrian stepping into the ego's path
    /// from behind an occlusion.
    pub adversarial_pedestrian: f64,
    /// In adversarial scenarios: probability that each other vehicle arrives together with
    /// the ego (within half a second).
    pub adversarial_simultaneous: f64,
}

impl Default for GeneratorConfig {
    fn default() -> Self {
        GeneratorConfig {
            ego_route: [0.55, 0.30, 0.15],
            other_count: [0.10, 0.30, 0.30, 0.30],
            adversarial_fraction: 1.0 / 3.0,
            pedestrian_probability: (0.12, 0.25),
            slippery: 0.12,
            all_way_stop: 0.4,
            rule_set: None,
            stop_runner: 0.03,
            adversarial_stop_runner: 0.5,
            adversarial_pedestrian: 0.5,
            adversarial_simultaneous: 0.6,
        }
    }
}

/// The seed of a suite: the paper's fixed suite or any number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SuiteSeed {
    /// The paper's 60 scenarios.
    Paper60,
    /// A fresh suite.
    Number(u64),
}

impl SuiteSeed {
    /// The numeric seed (for `paper60`, a fixed constant).
    pub fn value(self) -> u64 {
        match self {
            // "paper60" as ASCII.
            SuiteSeed::Paper60 => 0x0070_6170_6572_3630,
            SuiteSeed::Number(n) => n,
        }
    }

    /// How many scenarios the seed means when no count is given.
    pub fn default_count(self) -> usize {
        60
    }
}

impl fmt::Display for SuiteSeed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SuiteSeed::Paper60 => write!(f, "paper60"),
            SuiteSeed::Number(n) => write!(f, "{n}"),
        }
    }
}

impl FromStr for SuiteSeed {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("paper60") {
            return Ok(SuiteSeed::Paper60);
        }
        s.parse::<u64>().map(SuiteSeed::Number).map_err(|_| {
            format!("seed {s:?} is neither \"paper60\" nor a number in 0..=18446744073709551615")
        })
    }
}

/// Earliest arrival of another vehicle, seconds: far enough out that it can still stop
/// comfortably for the vehicles it meets.
pub const MIN_ARRIVAL: f64 = 2.5;

fn pick(weights: &[f64], rng: &mut SimRng) -> usize {
    let total: f64 = weights.iter().sum();
    let mut u = rng.random::<f64>() * total;
    for (i, w) in weights.iter().enumerate() {
        if u < *w {
            return i;
        }
        u -= w;
    }
    weights.len() - 1
}

/// Draws scenario `index` of the suite seeded with `seed`.
pub fn generate(config: &GeneratorConfig, seed: u64, index: usize, adversarial: bool) -> Scenario {
    let scenario_seed = derive_seed(seed, index as u64);
    let mut rng = child_rng(scenario_seed, 0);
    let paper_control = if rng.random_bool(config.all_way_stop) {
        Control::AllWayStop
    } else {
        Control::Uncontrolled
    };
    let control = config.rule_set.unwrap_or(paper_control);
    let slippery = rng.random_bool(config.slippery);
    let ego_approach = Approach::ALL[rng.random_range(0..4)];
    let ego_route = Route::ALL[pick(&config.ego_route, &mut rng)];
    let ego_arrival: f64 = rng.random_range(3.0..5.0);
    let ego_cruise = rng.random_range(8.0..10.0);
    let count = pick(&config.other_count, &mut rng);
    // The other approaches, in random order; the first `count` get a vehicle.
    let mut roads: Vec<Approach> = Approach::ALL
        .iter()
        .copied()
        .filter(|a| *a != ego_approach)
        .collect();
    for i in (1..roads.len()).rev() {
        roads.swap(i, rng.random_range(0..=i));
    }
    let runner = adversarial && rng.random_bool(config.adversarial_stop_runner);
    let runner_index = rng.random_range(0..count.max(1));
    let others = roads
        .into_iter()
        .take(count)
        .enumerate()
        .map(|(i, approach)| {
            let simultaneous = adversarial && rng.random_bool(config.adversarial_simultaneous);
            let arrival = if simultaneous {
                (ego_arrival + rng.random_range(-0.5..0.5)).max(MIN_ARRIVAL)
            } else {
                (ego_arrival + rng.random_range(-3.0..4.0)).max(MIN_ARRIVAL)
            };
            VehicleSpec {
                approach,
                route: Route::ALL[pick(&[0.5, 0.3, 0.2], &mut rng)],
                arrival,
                cruise: rng.random_range(7.0..11.0),
                stop_runner: (runner && i == runner_index) || rng.random_bool(config.stop_runner),
                length: None,
                profile: Default::default(),
            }
        })
        .collect();
    let mut pedestrians = Vec::new();
    let p_ped = rng.random_range(config.pedestrian_probability.0..config.pedestrian_probability.1);
    if rng.random_bool(p_ped) {
        pedestrians.push(PedestrianSpec {
            road: Approach::ALL[rng.random_range(0..4)],
            start: rng.random_range(0.0..8.0),
            speed: rng.random_range(1.0..1.6),
            from_right: rng.random_bool(0.5),
            occluded_until_start: false,
        });
    }
    if adversarial && rng.random_bool(config.adversarial_pedestrian) {
        // Into the ego's path: its entry or its exit crosswalk, just as the ego arrives.
        let road = if rng.random_bool(0.5) {
            ego_approach
        } else {
            ego_route.exit(ego_approach)
        };
        pedestrians.push(PedestrianSpec {
            road,
            start: (ego_arrival + rng.random_range(-1.0..2.0)).max(0.0),
            speed: rng.random_range(1.0..1.6),
            from_right: rng.random_bool(0.5),
            occluded_until_start: true,
        });
    }
    Scenario {
        index,
        seed: scenario_seed,
        adversarial,
        control,
        slippery,
        ego_approach,
        ego_route,
        ego_arrival,
        ego_cruise,
        others,
        pedestrians,
        junction: None,
        decision_interval: None,
    }
}

/// A suite of `count` scenarios from `seed`: the adversarial ones (a rounded third) first.
pub fn suite(config: &GeneratorConfig, seed: SuiteSeed, count: usize) -> Vec<Scenario> {
    suite_of(generate, config, seed, count)
}

/// A suite of `count` scenarios drawn by `draw` (the paper's mix or another) from `seed`:
/// the adversarial ones (a rounded third) first.
pub fn suite_of(
    draw: fn(&GeneratorConfig, u64, usize, bool) -> Scenario,
    config: &GeneratorConfig,
    seed: SuiteSeed,
    count: usize,
) -> Vec<Scenario> {
    let adversarial = (count as f64 * config.adversarial_fraction).round() as usize;
    (0..count)
        .map(|i| draw(config, seed.value(), i, i < adversarial))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper60_is_fixed_and_adversarial_first() {
        let a = suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
        let b = suite(&GeneratorConfig::default(), SuiteSeed::Paper60, 60);
        assert_eq!(a, b);
        assert_eq!(a.iter().filter(|s| s.adversarial).count(), 20);
        assert!(a[..20].iter().all(|s| s.adversarial));
        assert!(a[20..].iter().all(|s| !s.adversarial));
        let other = suite(&GeneratorConfig::default(), SuiteSeed::Number(1), 60);
        assert_ne!(a, other);
    }

    #[test]
    fn seeds_parse() {
        assert_eq!("paper60".parse::<SuiteSeed>(), Ok(SuiteSeed::Paper60));
        assert_eq!("17".parse::<SuiteSeed>(), Ok(SuiteSeed::Number(17)));
        assert!("-3".parse::<SuiteSeed>().unwrap_err().contains("neither"));
    }

    /// The drawn mix matches the configured probabilities within four standard errors.
    #[test]
    fn generator_statistics_match_the_mix() {
        let cfg = GeneratorConfig::default();
        let n = 20_000;
        let normal: Vec<Scenario> = (0..n).map(|i| generate(&cfg, 99, i, false)).collect();
        let within = |count: usize, p: f64, what: &str| {
            let f = count as f64 / n as f64;
            let se = (p * (1.0 - p) / n as f64).sqrt();
            assert!((f - p).abs() < 4.0 * se, "{what}: {f:.4} vs {p}");
        };
        for (k, route) in Route::ALL.iter().enumerate() {
            within(
                normal.iter().filter(|s| s.ego_route == *route).count(),
                cfg.ego_route[k],
                "ego route",
            );
        }
        within(
            normal.iter().filter(|s| s.slippery).count(),
            cfg.slippery,
            "slippery",
        );
        within(
            normal
                .iter()
                .filter(|s| s.control == Control::AllWayStop)
                .count(),
            cfg.all_way_stop,
            "all-way stop",
        );
        for k in 0..4 {
            within(
                normal.iter().filter(|s| s.others.len() == k).count(),
                cfg.other_count[k],
                "vehicle count",
            );
        }
        // Pedestrian probability is uniform on [12 %, 25 %]: its mean is 18.5 %.
        let mean = (cfg.pedestrian_probability.0 + cfg.pedestrian_probability.1) / 2.0;
        within(
            normal.iter().filter(|s| !s.pedestrians.is_empty()).count(),
            mean,
            "pedestrians",
        );
        let vehicles: usize = normal.iter().map(|s| s.others.len()).sum();
        let runners: usize = normal
            .iter()
            .map(|s| s.others.iter().filter(|o| o.stop_runner).count())
            .sum();
        let f = runners as f64 / vehicles as f64;
        assert!((f - cfg.stop_runner).abs() < 0.005, "runners {f}");
        // Every vehicle has its own approach.
        for s in &normal {
            let mut roads: Vec<Approach> = s.others.iter().map(|o| o.approach).collect();
            roads.push(s.ego_approach);
            roads.sort();
            roads.dedup();
            assert_eq!(roads.len(), s.others.len() + 1);
        }
    }

    #[test]
    fn adversarial_scenarios_stress_the_planner() {
        let cfg = GeneratorConfig::default();
        let n = 5_000;
        let adv: Vec<Scenario> = (0..n).map(|i| generate(&cfg, 7, i, true)).collect();
        let with_vehicles = adv.iter().filter(|s| !s.others.is_empty()).count() as f64;
        let runners = adv
            .iter()
            .filter(|s| s.others.iter().any(|o| o.stop_runner))
            .count() as f64;
        assert!((runners / with_vehicles - 0.5).abs() < 0.04);
        let hidden = adv
            .iter()
            .filter(|s| s.pedestrians.iter().any(|p| p.occluded_until_start))
            .count() as f64;
        assert!((hidden / n as f64 - 0.5).abs() < 0.03);
        let simultaneous = adv
            .iter()
            .flat_map(|s| {
                s.others
                    .iter()
                    .map(move |o| (o.arrival - s.ego_arrival).abs() < 0.5)
            })
            .filter(|x| *x)
            .count() as f64;
        let total: usize = adv.iter().map(|s| s.others.len()).sum();
        assert!(simultaneous / total as f64 > 0.55);
    }
}
