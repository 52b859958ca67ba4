//! The varied suite (`rowguard suite --suite varied`): the paper's scenario mix at
//! junctions it was not built from. Each scenario draws its own junction (three or four
//! arms, adjacent arms 60–120° apart, lanes 2.75–3.75 m wide, stop lines 5–12 m from the
//! centre, a fifth of them under left-hand traffic), its rule set (each of the five as
//! likely; a minor arm of a priority road has a yield sign instead of a stop sign in 30 %),
//! its frame rate (2, 2.5, 5 or 10 Hz), the other vehicles' lengths (a quarter of them
//! 6–12 m vans, trucks and buses; a tenth of the first on each approach cyclists) and
//! queues behind them (up to three vehicles an
//! approach, the ego's excepted). The drawing is its own random stream, so the base
//! scenario (routes, arrivals, compliance, pedestrians) is the paper mix's for the same
//! seed and index, moved off any arm the junction lacks.

use super::scenario::{GeneratorConfig, Scenario, SuiteSeed, VehicleSpec, generate, suite_of};
use crate::intersection::{
    Approach, ArmControl, ArmSpec, Control, JunctionSpec, Layout, Route, TrafficSide,
};
use crate::rng::{SimRng, child_rng};
use rand::RngExt;

/// Frame rates drawn, Hz: each a whole number of the simulator's 0.1 s steps apart.
const FRAME_RATES: [f64; 4] = [2.0, 2.5, 5.0, 10.0];

/// A junction drawn from `rng`.
fn draw_junction(rng: &mut SimRng, control: Control) -> JunctionSpec {
    // Four clockwise gaps of 60–120° that close the circle.
    let gaps = loop {
        let g: [f64; 3] = std::array::from_fn(|_| rng.random_range(60.0..120.0));
        let last = 360.0 - g.iter().sum::<f64>();
        if (60.0..=120.0).contains(&last) {
            break [g[0], g[1], g[2]];
        }
    };
    let north = 90.0 + rng.random_range(-20.0..20.0);
    let headings = [
        north,
        north - gaps[0],
        north - gaps[0] - gaps[1],
        north - gaps[0] - gaps[1] - gaps[2],
    ];
    let missing = rng
        .random_bool(0.3)
        .then(|| Approach::ALL[rng.random_range(0..4)]);
    let traffic = if rng.random_bool(0.2) {
        TrafficSide::Left
    } else {
        TrafficSide::Right
    };
    let mut arms: Vec<ArmSpec> = Vec::new();
    let mut stop_lines: Vec<f64> = Vec::new();
    for a in Approach::ALL {
        if Some(a) == missing {
            continue;
        }
        let width = rng.random_range(2.75..3.75);
        let minor_yield = control.must_stop(a) && !matches!(control, Control::AllWayStop);
        arms.push(ArmSpec {
            heading_deg: Some(headings[a.index()].rem_euclid(360.0)),
            lanes_in: rng.random_bool(0.2).then_some(2),
            lane_width_in_m: Some(width),
            lane_width_out_m: Some(width),
            control: (minor_yield && rng.random_bool(0.3)).then_some(ArmControl::Yield),
            ..ArmSpec::new(a)
        });
        stop_lines.push(rng.random_range(5.0..12.0));
    }
    let mut spec = JunctionSpec {
        traffic: Some(traffic),
        arms: Some(arms),
        map_frame: None,
    };
    // Stop lines where drawn if outside the crosswalk; else, if still outside the box, the
    // arm has no crosswalk; else just outside the crosswalk.
    if let Ok(layout) = Layout::new(&spec) {
        for (arm, d) in spec.arms.iter_mut().flatten().zip(stop_lines) {
            let geometry = layout.arm(arm.approach);
            let outer = geometry.crosswalk_band().1;
            if d >= outer + 0.5 {
                arm.stop_line_m = Some(d);
            } else if d >= geometry.box_edge + 1.0 {
                arm.crosswalk = Some(false);
                arm.stop_line_m = Some(d);
            } else {
                arm.stop_line_m = Some(outer + 0.5);
            }
        }
    }
    spec
}

/// A vehicle's length: a 4–5 m car, or in a quarter of cases a 6–12 m van, truck or bus.
fn draw_length(rng: &mut SimRng) -> f64 {
    if rng.random_bool(0.25) {
        rng.random_range(6.0..12.0)
    } else {
        rng.random_range(4.0..5.0)
    }
}

/// How many vehicles queue behind one: none in 70 %, one in 20 %, two in 10 %.
fn pick_queue(rng: &mut SimRng) -> usize {
    let u: f64 = rng.random();
    if u < 0.7 {
        0
    } else if u < 0.9 {
        1
    } else {
        2
    }
}

/// Scenario `index` of the varied suite seeded with `seed`.
pub fn generate_varied(
    config: &GeneratorConfig,
    seed: u64,
    index: usize,
    adversarial: bool,
) -> Scenario {
    let mut s = generate(config, seed, index, adversarial);
    let mut rng = child_rng(s.seed, 7);
    s.control = config
        .rule_set
        .unwrap_or(Control::ALL[rng.random_range(0..Control::ALL.len())]);
    let junction = draw_junction(&mut rng, s.control);
    let layout = match Layout::new(&junction) {
        Ok(l) => l,
        // Never drawn; the base scenario stands at the built-in junction.
        Err(_) => return s,
    };
    let present: Vec<Approach> = Approach::ALL
        .into_iter()
        .filter(|a| layout.has(*a))
        .collect();
    let valid_route = |from: Approach, route: Route, rng: &mut SimRng| {
        if layout.has_route(from, route) {
            route
        } else {
            let routes: Vec<Route> = Route::ALL
                .into_iter()
                .filter(|r| layout.has_route(from, *r))
                .collect();
            routes[rng.random_range(0..routes.len())]
        }
    };
    if !layout.has(s.ego_approach) {
        s.ego_approach = s.ego_approach.rotated(2);
    }
    s.ego_route = valid_route(s.ego_approach, s.ego_route, &mut rng);
    let ego = s.ego_approach;
    let mut taken = vec![ego];
    let mut others = Vec::new();
    for mut o in std::mem::take(&mut s.others) {
        if !layout.has(o.approach) || taken.contains(&o.approach) {
            match present.iter().find(|a| !taken.contains(a)) {
                Some(a) => o.approach = *a,
                None => continue,
            }
        }
        taken.push(o.approach);
        o.route = valid_route(o.approach, o.route, &mut rng);
        o.length = Some(draw_length(&mut rng));
        if rng.random_bool(0.1) {
            // A cyclist on the road: 1.8 m, 4–6.5 m/s.
            o.length = Some(1.8);
            o.cruise = rng.random_range(4.0..6.5);
        }
        // Up to two more queue behind it, each arriving 1.5–3 s after the one ahead.
        let queued = pick_queue(&mut rng);
        let mut ahead = o.clone();
        others.push(o);
        for _ in 0..queued {
            let route = Route::ALL[rng.random_range(0..3)];
            let follower = VehicleSpec {
                route: valid_route(ahead.approach, route, &mut rng),
                arrival: ahead.arrival + rng.random_range(1.5..3.0),
                cruise: (ahead.cruise + rng.random_range(-1.0..1.0)).max(6.0),
                stop_runner: false,
                length: Some(draw_length(&mut rng)),
                ..ahead.clone()
            };
            others.push(follower.clone());
            ahead = follower;
        }
    }
    s.others = others;
    s.pedestrians
        .retain(|p| layout.has(p.road) && layout.arm(p.road).crosswalk.is_some());
    s.decision_interval = Some(1.0 / FRAME_RATES[rng.random_range(0..FRAME_RATES.len())]);
    s.junction = Some(junction);
    s
}

/// A varied suite of `count` scenarios from `seed`, the adversarial third first.
pub fn varied_suite(config: &GeneratorConfig, seed: SuiteSeed, count: usize) -> Vec<Scenario> {
    suite_of(generate_varied, config, seed, count)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varied_scenarios_are_valid_and_varied() {
        let list = varied_suite(&GeneratorConfig::default(), SuiteSeed::Number(5), 400);
        assert_eq!(
            list,
            varied_suite(&GeneratorConfig::default(), SuiteSeed::Number(5), 400)
        );
        let mut families = std::collections::BTreeMap::new();
        for s in &list {
            let j = s.junction.as_ref().expect("a junction");
            let layout = Layout::new(j).expect("a valid junction");
            assert!(layout.has_route(s.ego_approach, s.ego_route), "{}", s.index);
            for o in &s.others {
                assert!(layout.has_route(o.approach, o.route));
                assert_ne!(o.approach, s.ego_approach);
                let queue = s.others.iter().filter(|q| q.approach == o.approach).count();
                assert!(queue <= 3);
                let l = o.length.unwrap();
                assert!((4.0..=12.0).contains(&l) || l == 1.8, "{l}");
            }
            for arm in layout.arms() {
                assert!(arm.stop_line <= 12.0 + 4.0, "{}", arm.stop_line);
            }
            assert!(s.control.check_signs(&layout).is_ok());
            let rate = 1.0 / s.decision_interval.unwrap();
            assert!(FRAME_RATES.iter().any(|r| (r - rate).abs() < 1e-9));
            *families.entry(s.family()).or_insert(0) += 1;
        }
        assert_eq!(families.len(), 4, "{families:?}");
        assert!(
            list.iter()
                .any(|s| s.others.iter().any(|o| o.length == Some(1.8)))
        );
        assert!(list.iter().any(|s| {
            s.others
                .iter()
                .any(|o| s.others.iter().filter(|q| q.approach == o.approach).count() == 3)
        }));
        let controls: std::collections::HashSet<_> = list.iter().map(|s| s.control).collect();
        assert_eq!(controls.len(), Control::ALL.len());
    }
}
