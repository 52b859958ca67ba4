//! The safety check on hand-built scenes (the table), and its property: no GO is
//! let through while a tracked road user can reach a conflict area of the ego's path
//! while the ego occupies it.

use proptest::prelude::*;
use rowguard::intersection::{Approach, ConflictTable, Control, Layout, Route};
use rowguard::pomdp::right_of_way::RowAction;
use rowguard::safety::{
    AreaName, RoadUser, SafetyCheck, SafetyLimits, SafetyScene, SafetyVerdict, Threat, Veto,
};
use rowguard::sensors::{EgoState, EgoVehicle, ObjectClass};

fn table() -> ConflictTable {
    ConflictTable::new(&Layout::default())
}

/// A check for an ego from the south going straight.
fn check(table: &ConflictTable, control: Control) -> SafetyCheck {
    check_with(table, control, SafetyLimits::default())
}

/// The same with `limits`.
fn check_with(table: &ConflictTable, control: Control, limits: SafetyLimits) -> SafetyCheck {
    SafetyCheck::new(
        limits,
        table,
        control,
        (Approach::South, Route::Straight),
        EgoVehicle::default(),
    )
}

/// The limits with the research reading of a wave (`SafetyLimits::wave_by_place`).
fn by_place() -> SafetyLimits {
    SafetyLimits {
        wave_by_place: true,
        ..SafetyLimits::default()
    }
}

/// The ego (a 4.5 m car, positions at its centre) with its front `front` metres past its
/// line, at `speed`.
fn ego(table: &ConflictTable, front: f64, speed: f64) -> EgoState {
    let (x, y) = table
        .path(Approach::South, Route::Straight)
        .position(front - 2.25);
    EgoState {
        x,
        y,
        speed,
        heading: std::f64::consts::FRAC_PI_2,
    }
}

/// A road user whose body centre is at arc length `s` of the path from `approach` along
/// `route`, moving along it at `speed`.
fn on_path(
    table: &ConflictTable,
    id: u64,
    (approach, route): (Approach, Route),
    s: f64,
    speed: f64,
    (class, length): (ObjectClass, f64),
) -> RoadUser {
    let path = table.path(approach, route);
    let (x, y) = path.position(s);
    let (a, b) = (path.position(s - 0.25), path.position(s + 0.25));
    let n = (b.0 - a.0).hypot(b.1 - a.1);
    let t = ((b.0 - a.0) / n, (b.1 - a.1) / n);
    RoadUser {
        id,
        class,
        position: (x, y),
        velocity: (t.0 * speed, t.1 * speed),
        heading: t.1.atan2(t.0),
        length,
        width: 1.8,
        arrival: None,
        may_not_comply: false,
        yielding: false,
    }
}

fn scene(time: f64, ego: EgoState, ego_arrival: Option<f64>, users: Vec<RoadUser>) -> SafetyScene {
    SafetyScene {
        time,
        ego,
        ego_arrival,
        users,
        occluded: Vec::new(),
        dropout: false,
        suspects: Vec::new(),
    }
}

const CAR: (ObjectClass, f64) = (ObjectClass::Car, 4.5);

/// What `c` says to GO at each whole second from 2 s to `until`, the ego having arrived at
/// 2 s, with the ego and the road users that `frame` gives for each time.
fn go_each_second(
    c: &mut SafetyCheck,
    until: usize,
    frame: impl Fn(f64) -> (EgoState, Vec<RoadUser>),
) -> Vec<SafetyVerdict> {
    (2..=until)
        .map(|k| {
            let time = k as f64;
            let (ego, users) = frame(time);
            c.check(&scene(time, ego, Some(2.0), users), RowAction::Go)
        })
        .collect()
}

#[test]
fn a_car_from_the_right_at_7_m_s_10_m_out_vetoes_go() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    // The ego waits at its line, having arrived first; the car keeps 7 m/s, its front
    // 10 m before its line: it can still stop, but it is not seen slowing.
    let car = |time: f64| {
        let s = -10.0 - 2.25 + 7.0 * time;
        on_path(&t, 7, (Approach::East, Route::Straight), s, 7.0, CAR)
    };
    let v0 = c.check(
        &scene(0.0, ego(&t, -0.3, 0.0), Some(-5.0), vec![car(-1.0)]),
        RowAction::Go,
    );
    let v = c.check(
        &scene(1.0, ego(&t, -0.3, 0.0), Some(-5.0), vec![car(0.0)]),
        RowAction::Go,
    );
    for v in [v0, v] {
        let veto = v.veto.expect("a veto");
        assert_eq!(veto.threat, Threat::Vehicle { track_id: 7 });
        assert_eq!(veto.action, RowAction::Yield, "held at the line");
        assert!(matches!(
            veto.area,
            AreaName::Path {
                approach: Approach::East,
                ..
            }
        ));
        assert!(veto.gap_s < 0.0, "{}", veto.gap_s);
        assert!(veto.to_string().contains("vehicle 7"), "{veto}");
    }
    // A car seen braking to a stop for its line is not a threat to an ego who arrived
    // first: GO passes.
    let mut c = check(&t, Control::Uncontrolled);
    let braking = |time: f64, v: f64| {
        on_path(
            &t,
            8,
            (Approach::East, Route::Straight),
            -12.0 + 4.0 * time,
            v,
            CAR,
        )
    };
    c.check(
        &scene(0.0, ego(&t, -0.3, 0.0), Some(-5.0), vec![braking(0.0, 6.0)]),
        RowAction::Go,
    );
    let v = c.check(
        &scene(1.0, ego(&t, -0.3, 0.0), Some(-5.0), vec![braking(1.0, 3.0)]),
        RowAction::Go,
    );
    assert!(v.veto.is_none(), "{:?}", v.veto);
}

#[test]
fn a_stopped_car_that_starts_moving_vetoes_go() {
    let t = table();
    let mut c = check(&t, Control::AllWayStop);
    // From the left, stopped at its line after the ego: no priority, not moving.
    let mut car = on_path(&t, 3, (Approach::West, Route::Straight), -2.55, 0.0, CAR);
    car.arrival = Some(2.0);
    let v = c.check(
        &scene(4.0, ego(&t, -0.3, 0.0), Some(1.0), vec![car]),
        RowAction::Go,
    );
    assert!(v.veto.is_none(), "{:?}", v.veto);
    // It moves off.
    let moving = RoadUser {
        velocity: (1.5, 0.0),
        ..on_path(&t, 3, (Approach::West, Route::Straight), -2.0, 1.5, CAR)
    };
    let v = c.check(
        &scene(5.0, ego(&t, -0.3, 0.0), Some(1.0), vec![moving]),
        RowAction::Go,
    );
    assert_eq!(
        v.veto.expect("a veto").threat,
        Threat::Vehicle { track_id: 3 }
    );
}

#[test]
fn a_car_perception_reads_as_yielding_its_turn_loses_its_priority_but_not_if_it_moves_off() {
    let t = table();
    // From the right, at its line before the ego (all-way stop), its tracked speed
    // noisy at 0.6 m/s: by speed it never stood still, so its patience never ran out.
    let car = |speed: f64, yielding: bool| RoadUser {
        arrival: Some(1.0),
        yielding,
        ..on_path(&t, 5, (Approach::East, Route::Straight), -2.55, speed, CAR)
    };
    let verdict = |speed: f64, yielding: bool| {
        let mut c = check(&t, Control::AllWayStop);
        go_each_second(&mut c, 9, |_| {
            (ego(&t, -0.3, 0.0), vec![car(speed, yielding)])
        })
        .pop()
        .expect("verdicts")
    };
    let held = verdict(0.6, false);
    assert_eq!(
        held.veto.expect("priority holds").threat,
        Threat::Vehicle { track_id: 5 }
    );
    assert!(
        verdict(0.6, true).veto.is_none(),
        "it is letting the ego go"
    );
    // Read as yielding, but moving off at 1.5 m/s: it is tested again.
    let off = verdict(1.5, true);
    assert_eq!(
        off.veto.expect("moving off").threat,
        Threat::Vehicle { track_id: 5 }
    );
}

/// A car from the right, at its line before the ego (all-way stop, the ego arrived at 2 s):
/// seen at rest at 2 s, then with a tracker's noisy speed and place (0.4–0.9 m/s, ±0.4 m)
/// while its place holds; from `moved` on, `shift` metres on along its path.
fn noisy_standing_car(t: &ConflictTable, time: f64, moved: f64, shift: f64) -> RoadUser {
    let k = (time - 2.0).round() as usize;
    let speed = [0.0, 0.6, 0.9, 0.4, 0.7, 0.6, 0.8, 0.5][k.min(7)];
    let jitter = [0.0, 0.4, -0.3, 0.2, -0.4, 0.3, -0.2, 0.4][k.min(7)];
    let s = -2.55 + jitter + if time >= moved { shift } else { 0.0 };
    RoadUser {
        arrival: Some(1.0),
        ..on_path(t, 5, (Approach::East, Route::Straight), s, speed, CAR)
    }
}

#[test]
fn by_place_a_priority_holder_that_holds_its_place_through_a_noisy_speed_waves_the_ego_through() {
    let t = table();
    // What the check says to GO at each frame from 2 s to `until`, the ego standing at its
    // line and the car leaving its place at `moved`.
    let verdicts_with = |limits: SafetyLimits, until: f64, moved: f64| {
        let mut c = check_with(&t, Control::AllWayStop, limits);
        go_each_second(&mut c, until as usize, |time| {
            let car = noisy_standing_car(&t, time, moved, 2.0);
            (ego(&t, -0.3, 0.0), vec![car])
        })
    };
    let verdicts = |until: f64, moved: f64| verdicts_with(by_place(), until, moved);
    // By default standing is read by speed, which this car's never is: no wave.
    for v in verdicts_with(SafetyLimits::default(), 6.0, f64::INFINITY) {
        assert_eq!(
            v.veto.expect("priority holds").threat,
            Threat::Vehicle { track_id: 5 }
        );
    }
    let v = verdicts(6.0, f64::INFINITY);
    // Until it has held its place for the patience time (3 s) it keeps its priority.
    for early in &v[..3] {
        assert_eq!(
            early.veto.expect("priority holds").threat,
            Threat::Vehicle { track_id: 5 }
        );
    }
    // Then it is waving the ego through, though its speed never read still again.
    assert!(v[3].veto.is_none(), "{:?}", v[3].veto);
    assert!(v[4].veto.is_none(), "{:?}", v[4].veto);
    // Once it leaves its place (2 m on, at a noisy 0.5–0.8 m/s, too slow to read as
    // moving off) its priority is back.
    let v = verdicts(7.0, 6.0);
    assert!(v[3].veto.is_none(), "{:?}", v[3].veto);
    for late in &v[4..] {
        assert_eq!(
            late.veto.expect("it left its place").threat,
            Threat::Vehicle { track_id: 5 }
        );
    }
}

#[test]
fn by_place_the_wave_holds_while_the_ego_moves_off_on_it_but_not_for_an_ego_that_never_stopped() {
    let t = table();
    // The ego stands at its line from 2 s to 5 s, then moves off at 1 m/s, half a metre
    // on, and is told GO at 6 s.
    let ego_at = |time: f64| {
        if time < 6.0 {
            ego(&t, -0.3, 0.0)
        } else {
            ego(&t, 0.2, 1.0)
        }
    };
    let at_six_with =
        |limits: SafetyLimits, car: &dyn Fn(f64) -> RoadUser, ego_at: &dyn Fn(f64) -> EgoState| {
            let mut c = check_with(&t, Control::AllWayStop, limits);
            go_each_second(&mut c, 6, |time| (ego_at(time), vec![car(time)]))
                .pop()
                .expect("verdicts")
        };
    let at_six = |car: &dyn Fn(f64) -> RoadUser, ego_at: &dyn Fn(f64) -> EgoState| {
        at_six_with(by_place(), car, ego_at)
    };
    let standing = |time: f64| noisy_standing_car(&t, time, f64::INFINITY, 0.0);
    let v = at_six(&standing, &ego_at);
    assert!(v.veto.is_none(), "the ego took the wave: {:?}", v.veto);
    // By default the wave ends as the ego rolls, even from a car read at rest throughout.
    let at_rest = |time: f64| RoadUser {
        velocity: (0.0, 0.0),
        ..standing(time)
    };
    let v = at_six_with(SafetyLimits::default(), &at_rest, &ego_at);
    assert_eq!(
        v.veto.expect("the wave is taken back").threat,
        Threat::Vehicle { track_id: 5 }
    );
    assert!(
        at_six_with(SafetyLimits::default(), &at_rest, &|_| ego(&t, -0.3, 0.0))
            .veto
            .is_none(),
        "an ego still standing keeps the wave"
    );
    // The same ego, where the car never read at rest: no wave, and the GO is judged (not
    // let through as one the next decision could take back).
    let never_still = |time: f64| RoadUser {
        velocity: (-0.6, 0.0),
        ..noisy_standing_car(&t, time.max(3.0), f64::INFINITY, 0.0)
    };
    let v = at_six(&never_still, &ego_at);
    assert_eq!(
        v.veto.expect("priority holds").threat,
        Threat::Vehicle { track_id: 5 }
    );
    // An ego that never stood at its line (rolling up to it at 1 m/s) has not been waved
    // through, however long the car has stood.
    let rolling = |time: f64| ego(&t, 0.2 - (6.0 - time), 1.0);
    let v = at_six(&standing, &rolling);
    assert_eq!(
        v.veto.expect("priority holds").threat,
        Threat::Vehicle { track_id: 5 }
    );
}

#[test]
fn a_truck_whose_rear_still_occupies_the_box_vetoes_go() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    let path = t.path(Approach::East, Route::Straight);
    let area = c
        .corridor()
        .areas
        .iter()
        .find(|a| a.approach == Approach::East && a.route == Route::Straight)
        .copied()
        .unwrap();
    // A 12 m truck crawling west: its front is past the conflict area, its rear inside.
    let front = area.other.1 + 3.0;
    let truck = on_path(
        &t,
        11,
        (Approach::East, Route::Straight),
        front - 6.0,
        0.8,
        (ObjectClass::Truck, 12.0),
    );
    assert!(front - 12.0 < area.other.1 && front < path.end);
    let v = c.check(
        &scene(0.0, ego(&t, -0.3, 0.0), Some(-5.0), vec![truck]),
        RowAction::Go,
    );
    let veto = v.veto.expect("the truck's rear is in the ego's way");
    assert_eq!(veto.threat, Threat::Vehicle { track_id: 11 });
    // Once its rear is past the area, GO passes.
    let gone = on_path(
        &t,
        11,
        (Approach::East, Route::Straight),
        area.other.1 + 6.5,
        0.8,
        (ObjectClass::Truck, 12.0),
    );
    let v = c.check(
        &scene(8.0, ego(&t, -0.3, 0.0), Some(-5.0), vec![gone]),
        RowAction::Go,
    );
    assert!(v.veto.is_none(), "{:?}", v.veto);
}

/// A pedestrian at the ego's entry crosswalk (across the south road), `across` metres
/// from the road's centre line, walking across at `speed` (positive: east).
fn pedestrian(id: u64, across_east: f64, speed: f64) -> RoadUser {
    let layout = Layout::default();
    let arm = layout.arm(Approach::South);
    let (near, far) = arm.crosswalk.unwrap();
    // The south arm's inbound side is the east half of the road.
    let east = arm.inbound_side;
    let p = arm.point((near + far) / 2.0, across_east);
    RoadUser {
        id,
        class: ObjectClass::Pedestrian,
        position: p,
        velocity: (east.0 * speed, east.1 * speed),
        heading: 0.0,
        length: 0.5,
        width: 0.5,
        arrival: None,
        may_not_comply: false,
        yielding: false,
    }
}

/// The veto of `v`, which must be a STOP for pedestrian `track_id` (`why` names the scene).
fn stopped_for_pedestrian(v: &SafetyVerdict, track_id: u64, why: &str) -> Veto {
    let veto = v.veto.unwrap_or_else(|| panic!("no veto: {why}"));
    assert_eq!(veto.threat, Threat::Pedestrian { track_id }, "{why}");
    assert_eq!(veto.action, RowAction::Stop, "{why}");
    veto
}

#[test]
fn a_pedestrian_stepping_off_the_kerb_vetoes_go_with_stop() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    let kerb = -(Layout::default().arm(Approach::South).outbound_width() + 0.5);
    // Stepping off the west kerb towards the ego's lane (the east half), at a walk.
    let ped = pedestrian(21, kerb, 1.4);
    let v = c.check(
        &scene(0.0, ego(&t, -3.0, 0.0), None, vec![ped]),
        RowAction::Go,
    );
    let veto = stopped_for_pedestrian(&v, 21, "a veto");
    assert!(matches!(
        veto.area,
        AreaName::Crosswalk {
            road: Approach::South
        }
    ));
    // One standing at the kerb is waited for only so long: after the patience, GO passes.
    let mut c = check(&t, Control::Uncontrolled);
    let standing = pedestrian(22, kerb, 0.0);
    let first = c.check(
        &scene(0.0, ego(&t, -3.0, 0.0), None, vec![standing]),
        RowAction::Go,
    );
    assert!(
        first.veto.is_some(),
        "waiting at the kerb: they may step out"
    );
    for time in [1.0, 2.0] {
        let v = c.check(
            &scene(time, ego(&t, -3.0, 0.0), None, vec![standing]),
            RowAction::Go,
        );
        assert!(v.veto.is_some(), "still waited for at {time} s");
    }
    let later = c.check(
        &scene(3.0, ego(&t, -3.0, 0.0), None, vec![standing]),
        RowAction::Go,
    );
    assert!(later.veto.is_none(), "{:?}", later.veto);
}

#[test]
fn an_occluded_priority_road_is_a_phantom_at_the_speed_limit() {
    let t = table();
    // The ego comes from the south, a minor arm of the east-west priority road.
    let mut c = check(&t, Control::PriorityEastWest);
    let mut s = scene(0.0, ego(&t, -0.3, 0.0), Some(-3.0), Vec::new());
    s.occluded = vec![Approach::East];
    let veto = c.check(&s, RowAction::Go).veto.expect("a veto");
    assert_eq!(
        veto.threat,
        Threat::Phantom {
            approach: Approach::East
        }
    );
    assert!(
        veto.to_string()
            .contains("unseen vehicle on the east approach"),
        "{veto}"
    );
    // Seen clear for its whole visible length a moment ago, it no longer blocks the
    // crossing (a vehicle at the limit would need more than the ego's window).
    let mut c = check(&t, Control::PriorityEastWest);
    let clear = scene(0.0, ego(&t, -0.3, 0.0), Some(-3.0), Vec::new());
    c.check(&clear, RowAction::Yield);
    let mut s = scene(0.1, ego(&t, -0.3, 0.0), Some(-3.0), Vec::new());
    s.occluded = vec![Approach::East];
    let v = c.check(&s, RowAction::Go);
    assert!(
        !matches!(
            v.veto.map(|v| v.threat),
            Some(Threat::Phantom {
                approach: Approach::East
            })
        ),
        "{:?}",
        v.veto
    );
}

#[test]
fn a_go_the_next_decision_can_take_back_passes_and_other_actions_are_not_judged() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    let car = on_path(&t, 5, (Approach::East, Route::Straight), -3.0, 0.5, CAR);
    // Far back, slow: GO commits nothing yet.
    let v = c.check(
        &scene(0.0, ego(&t, -45.0, 5.0), None, vec![car]),
        RowAction::Go,
    );
    assert!(v.veto.is_none());
    // STOP, and a YIELD that holds the ego at its line, are never vetoed.
    for action in [RowAction::Stop, RowAction::Yield] {
        let v = c.check(&scene(1.0, ego(&t, -0.3, 0.0), None, vec![car]), action);
        assert!(v.veto.is_none());
    }
    // A YIELD that would take a rolling ego past its line is judged like GO.
    let fast = on_path(&t, 6, (Approach::East, Route::Straight), -6.0, 9.0, CAR);
    let v = c.check(
        &scene(2.0, ego(&t, -1.0, 3.0), None, vec![fast]),
        RowAction::Yield,
    );
    let veto = v.veto.expect("a veto");
    assert_eq!(
        (veto.vetoed, veto.action),
        (RowAction::Yield, RowAction::Stop)
    );
}

/// When the ego, stopped with its front at `front`, is in `[start, end]` of its path on
/// GO at 2 m/s² (the limits' default; the distances here stay below its 10 m/s top
/// speed): its front there at once at the earliest, its rear past after the 0.5 s
/// reaction time at the latest.
fn ego_window(front: f64, (start, end): (f64, f64)) -> (f64, f64) {
    (
        (2.0 * (start - front) / 2.0).sqrt(),
        0.5 + (2.0 * (end + 4.5 - front) / 2.0).sqrt(),
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(400))]

    /// Whatever the rule set and the ego's arrival, a vehicle on a conflicting path that
    /// is in the area, or cannot stop before it (braking at 4 m/s²), and that at its
    /// speed is in it while the ego is (a stopped one stays), is never let through on GO.
    #[test]
    fn no_go_while_a_road_user_can_reach_the_area_in_the_window(
        control in 0usize..5,
        other in 0usize..9,
        s in -40.0f64..12.0,
        speed in 0.0f64..16.0,
        arrived in proptest::option::of(-10.0f64..0.0),
        heading_noise in -0.3f64..0.3,
    ) {
        let t = table();
        let control = Control::ALL[control];
        let mut c = check(&t, control);
        let (approach, route) = {
            let others: Vec<(Approach, Route)> = [Approach::East, Approach::North, Approach::West]
                .into_iter()
                .flat_map(|a| Route::ALL.into_iter().map(move |r| (a, r)))
                .collect();
            others[other]
        };
        let mut user = on_path(&t, 1, (approach, route), s, speed, CAR);
        let (vx, vy) = user.velocity;
        let (sin, cos) = heading_noise.sin_cos();
        user.velocity = (vx * cos - vy * sin, vx * sin + vy * cos);
        let ego_state = ego(&t, -0.3, 0.0);
        let areas: Vec<_> = c
            .corridor()
            .areas
            .iter()
            .filter(|a| a.approach == approach && a.route == route)
            .copied()
            .collect();
        let verdict = c.check(&scene(0.0, ego_state, arrived, vec![user]), RowAction::Go);
        for area in areas {
            let (front, rear) = (s + 2.25, s - 2.25);
            if rear > area.other.1 {
                continue;
            }
            let inside = front >= area.other.0;
            let d = (area.other.0 - front).max(0.0);
            let cannot_stop = inside || speed * speed / 8.0 >= d;
            let (enters, leaves) = if speed > 0.5 {
                (d / speed, (area.other.1 - rear) / speed)
            } else {
                (if inside { 0.0 } else { f64::INFINITY }, f64::INFINITY)
            };
            let (ego_in, ego_out) = ego_window(-0.3, area.ego);
            if cannot_stop && enters < ego_out && leaves > ego_in {
                prop_assert!(
                    verdict.veto.is_some(),
                    "{control:?}: {approach:?}-{route:?} at s {s:.1}, {speed:.1} m/s, area {area:?}"
                );
            }
        }
    }
}

/// At 10 Hz: the ego, stopped 1.5 m past its line (on its crosswalk, short of every
/// vehicle's path), stands from 2 s and creeps on at 0.3 m/s from 5.5 s, after the
/// patience time; a car from the right that arrived first stands at its line (read at
/// rest) from 2 s and, if `moves_at` comes, moves off at 1.5 m/s from there. What the
/// check says to GO at each frame from 5.5 s to 6.5 s: each a GO the next decision, 0.1 s
/// on, can still take back before the first vehicle's path (3.5 m past the line).
fn creeping_off_on_a_wave(limits: SafetyLimits, moves_at: f64) -> Vec<SafetyVerdict> {
    let t = table();
    let mut c = check_with(&t, Control::AllWayStop, limits);
    let mut out = Vec::new();
    for k in 20..=65 {
        let time = k as f64 / 10.0;
        let ego_at = if time < 5.5 {
            ego(&t, 1.5, 0.0)
        } else {
            ego(&t, 1.5 + 0.3 * (time - 5.5), 0.3)
        };
        let (s, speed) = if time < moves_at {
            (-2.55, 0.0)
        } else {
            (-2.55 + 1.5 * (time - moves_at), 1.5)
        };
        let car = RoadUser {
            arrival: Some(1.0),
            ..on_path(&t, 5, (Approach::East, Route::Straight), s, speed, CAR)
        };
        let v = c.check(&scene(time, ego_at, Some(2.0), vec![car]), RowAction::Go);
        if time >= 5.5 {
            out.push(v);
        }
    }
    out
}

#[test]
fn by_place_a_waved_ego_creeping_off_is_stopped_when_the_holder_moves_off() {
    // The holder keeps standing: the wave holds, and the creep is a GO the next decision
    // can take back, so nothing is vetoed.
    for v in creeping_off_on_a_wave(by_place(), f64::INFINITY) {
        assert!(v.veto.is_none(), "{:?}", v.veto);
    }
    // It moves off at 6 s: from its first frame read moving, the creep is vetoed, though
    // the next decision could still take it back.
    let v = creeping_off_on_a_wave(by_place(), 6.0);
    assert!(v[..5].iter().all(|v| v.veto.is_none()));
    for later in &v[5..] {
        let veto = later.veto.expect("the holder moved off");
        assert_eq!(veto.threat, Threat::Vehicle { track_id: 5 });
        assert_eq!(
            veto.action,
            RowAction::Stop,
            "past its line only STOP holds the ego"
        );
    }
    // By default no wave holds once the ego rolls, but a GO the next decision can take
    // back is never judged: the default is as it was.
    for v in creeping_off_on_a_wave(SafetyLimits::default(), 6.0) {
        assert!(v.veto.is_none(), "{:?}", v.veto);
    }
}

/// The ego's entry (`true`) or exit crosswalk.
fn ego_crosswalk(c: &SafetyCheck, entry: bool) -> rowguard::safety::CrosswalkArea {
    *c.corridor()
        .crosswalks
        .iter()
        .find(|cw| cw.entry == entry)
        .expect("the crosswalk")
}

/// Someone standing on crosswalk `cw` of the ego's path, right in the ego's lane.
fn standing_in_the_ego_lane(id: u64, cw: &rowguard::safety::CrosswalkArea) -> RoadUser {
    let layout = Layout::default();
    let arm = layout.arm(cw.road);
    let (near, far) = arm.crosswalk.unwrap();
    RoadUser {
        velocity: (0.0, 0.0),
        position: arm.point((near + far) / 2.0, cw.across),
        ..pedestrian(id, 0.0, 0.0)
    }
}

#[test]
fn a_pedestrian_on_the_exit_crosswalk_stops_an_ego_committed_to_the_box() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    let exit = ego_crosswalk(&c, false);
    // 3 m short of the first area shared with traffic at 8 m/s, the ego can no longer
    // stop before it (after the reaction time, braking hardest), but it can before the
    // exit crosswalk.
    let l = SafetyLimits::default();
    let first_traffic = c.corridor().first_start_after(f64::NEG_INFINITY, false);
    let front = first_traffic - 3.0;
    let stops_at = front + 8.0 * l.reaction_s + 64.0 / (2.0 * l.ego_max_brake);
    assert!(stops_at >= first_traffic);
    assert!(
        stops_at < exit.ego.0,
        "the scene needs a stoppable crosswalk"
    );
    let ped = standing_in_the_ego_lane(31, &exit);
    let v = c.check(
        &scene(0.0, ego(&t, front, 8.0), None, vec![ped]),
        RowAction::Go,
    );
    let veto = stopped_for_pedestrian(&v, 31, "the ego must stop short of the pedestrian");
    assert_eq!(veto.area, AreaName::Crosswalk { road: exit.road });
    // Committed to the traffic areas, the ego is not stopped in them for a vehicle.
    let mut c = check(&t, Control::Uncontrolled);
    let car = on_path(&t, 32, (Approach::East, Route::Straight), -8.0, 8.0, CAR);
    let v = c.check(
        &scene(0.0, ego(&t, front, 8.0), None, vec![car]),
        RowAction::Go,
    );
    assert!(v.veto.is_none(), "{:?}", v.veto);
}

#[test]
fn an_ego_standing_with_its_front_on_a_crosswalk_waits_for_whoever_walks_in_front() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    let entry = ego_crosswalk(&c, true);
    // At rest with its front half a metre onto its entry crosswalk.
    let ped = standing_in_the_ego_lane(33, &entry);
    let v = c.check(
        &scene(0.0, ego(&t, entry.ego.0 + 0.5, 0.0), None, vec![ped]),
        RowAction::Go,
    );
    stopped_for_pedestrian(&v, 33, "the pedestrian in front holds the ego");
}

#[test]
fn someone_standing_at_the_kerb_waves_the_ego_on_only_after_the_ego_has_waited() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    let kerb = -(Layout::default().arm(Approach::South).outbound_width() + 0.5);
    let standing = pedestrian(34, kerb, 0.0);
    // Five seconds at the kerb while the ego drives up slowly: they have not yet been
    // offered the crossing, so they are still tested.
    for (time, front) in [
        (0.0, -20.0),
        (1.0, -17.0),
        (2.0, -14.0),
        (3.0, -11.0),
        (4.0, -8.0),
    ] {
        let v = c.check(
            &scene(time, ego(&t, front, 3.0), None, vec![standing]),
            RowAction::Go,
        );
        assert!(
            v.gaps
                .iter()
                .any(|g| g.threat == Threat::Pedestrian { track_id: 34 }),
            "waved at {time} s before the ego stopped"
        );
    }
    // The ego stands at its line from 5 s; a frame at 6 s misses them (1 Hz: 2 s unseen),
    // which must not start their patience again.
    let at_line = ego(&t, -0.5, 0.0);
    for (time, users) in [(5.0, vec![standing]), (6.0, vec![]), (7.0, vec![standing])] {
        let v = c.check(&scene(time, at_line, None, users), RowAction::Go);
        assert!(
            v.veto.is_some(),
            "waved at {time} s, the ego stood {} s",
            time - 5.0
        );
    }
    let v = c.check(&scene(8.0, at_line, None, vec![standing]), RowAction::Go);
    assert!(
        v.veto.is_none(),
        "after 3 s standing together: {:?}",
        v.veto
    );
    // The wave holds while the ego moves off on it.
    let v = c.check(
        &scene(9.0, ego(&t, 0.5, 2.0), None, vec![standing]),
        RowAction::Go,
    );
    assert!(v.veto.is_none(), "moving off on the wave: {:?}", v.veto);
}

#[test]
fn a_pedestrian_on_the_crosswalk_that_frames_miss_is_kept_for_two_missed_seconds() {
    let t = table();
    let mut c = check(&t, Control::Uncontrolled);
    let entry = ego_crosswalk(&c, true);
    let ped = standing_in_the_ego_lane(35, &entry);
    let at_line = ego(&t, -0.5, 0.0);
    assert!(
        c.check(&scene(0.0, at_line, None, vec![ped]), RowAction::Go)
            .veto
            .is_some()
    );
    // Hidden for the next two frames (a hidden sector, a dropout): still there.
    for time in [1.0, 2.0, 3.0] {
        let v = c.check(&scene(time, at_line, None, vec![]), RowAction::Go);
        let veto = v.veto.unwrap_or_else(|| panic!("forgotten after {time} s"));
        assert_eq!(veto.threat, Threat::Pedestrian { track_id: 35 });
    }
    // Unseen for longer than that, they are no longer tested.
    let v = c.check(&scene(3.5, at_line, None, vec![]), RowAction::Go);
    assert!(v.veto.is_none(), "{:?}", v.veto);
}
