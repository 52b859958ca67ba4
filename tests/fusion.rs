//! Fusion through the real pipeline: the synthetic rig renders camera boxes and lidar from
//! a simulated world, `SensorFusion` fuses and tracks them, and the tracks are checked
//! against the world.

use rowguard::fusion::{SensorFusion, SensorFusionConfig};
use rowguard::intersection::{Approach, Control, Layout, Route};
use rowguard::pomdp::right_of_way::{NoiseConfig, RowAction};
use rowguard::rng::child_rng;
use rowguard::sensors::{FrameError, FrameLimits, ObjectClass};
use rowguard::sim::scenario::{Scenario, VehicleSpec};
use rowguard::sim::sensors::{SensorRigConfig, SyntheticSensorRig};
use rowguard::sim::{SimConfig, Simulation};

fn scenario(others: Vec<VehicleSpec>) -> Scenario {
    Scenario {
        index: 0,
        seed: 11,
        adversarial: false,
        control: Control::AllWayStop,
        slippery: false,
        ego_approach: Approach::South,
        ego_route: Route::Straight,
        ego_arrival: 4.0,
        ego_cruise: 8.0,
        others,
        pedestrians: vec![],
        junction: None,
        decision_interval: None,
    }
}

fn car(approach: Approach, arrival: f64) -> VehicleSpec {
    VehicleSpec {
        approach,
        route: Route::Straight,
        arrival,
        cruise: 8.0,
        stop_runner: false,
        length: None,
        profile: Default::default(),
    }
}

/// A rig without the paper's random occlusion and dropouts, so that each test sees what
/// it builds.
fn clear_rig() -> SyntheticSensorRig {
    SyntheticSensorRig::new(SensorRigConfig {
        box_false_positive: 0.0,
        box_miss: 0.0,
        noise: NoiseConfig {
            dropout: 0.0,
            occlusion: 0.0,
            ..NoiseConfig::default()
        },
        ..SensorRigConfig::default()
    })
}

#[test]
fn one_rendered_car_gives_one_track_at_its_place() {
    let mut sim = Simulation::new(
        &scenario(vec![car(Approach::East, 6.0)]),
        SimConfig::default(),
    );
    let rig = clear_rig();
    let mut rng = child_rng(1, 1);
    let mut fusion = SensorFusion::new(&Layout::default(), SensorFusionConfig::default());
    for k in 0..5 {
        sim.recommend(RowAction::Stop);
        let frame = rig.render(&sim.world, &mut rng);
        let list = fusion
            .process(&frame, &FrameLimits::default())
            .unwrap()
            .unwrap();
        if k == 0 {
            // A first sighting may wait for confirmation.
            sim.run_interval();
            continue;
        }
        let vehicles: Vec<_> = list
            .objects
            .iter()
            .filter(|o| o.class == ObjectClass::Car)
            .collect();
        let ((x, y), _) = sim.world.body_centre(1);
        assert_eq!(
            vehicles.len(),
            1,
            "t={}: {:?}",
            sim.world.time,
            list.objects
        );
        let err = (vehicles[0].x - x).hypot(vehicles[0].y - y);
        assert!(err < 1.5, "t={}: {err} m off", sim.world.time);
        sim.run_interval();
    }
    // One identity throughout.
    assert_eq!(fusion.tracker().confirmed().count(), 1);
    let track = fusion.tracker().confirmed().next().unwrap();
    assert!(track.hits >= 5, "{}", track.hits);
    // It drives west, towards the box.
    assert!(
        track.filter.velocity().x < -3.0,
        "{}",
        track.filter.velocity()
    );
}

#[test]
fn two_rendered_cars_keep_their_identities() {
    let mut sim = Simulation::new(
        &scenario(vec![car(Approach::East, 5.0), car(Approach::West, 5.5)]),
        SimConfig::default(),
    );
    let rig = clear_rig();
    let mut rng = child_rng(2, 1);
    let mut fusion = SensorFusion::new(&Layout::default(), SensorFusionConfig::default());
    let mut ids: Vec<(u64, u64)> = Vec::new();
    for _ in 0..5 {
        sim.recommend(RowAction::Stop);
        let frame = rig.render(&sim.world, &mut rng);
        fusion.process(&frame, &FrameLimits::default()).unwrap();
        let (east, _) = sim.world.body_centre(1);
        let (west, _) = sim.world.body_centre(2);
        let nearest = |p: (f64, f64)| {
            fusion
                .tracker()
                .nearest(nalgebra::Vector2::new(p.0, p.1))
                .map(|t| t.id)
                .unwrap()
        };
        ids.push((nearest(east), nearest(west)));
        sim.run_interval();
    }
    let first = ids[1];
    assert_ne!(first.0, first.1);
    for pair in &ids[1..] {
        assert_eq!(*pair, first, "{ids:?}");
    }
}

#[test]
fn a_bad_frame_is_rejected_by_name_and_leaves_the_tracks_as_they_were() {
    let mut sim = Simulation::new(
        &scenario(vec![car(Approach::East, 6.0)]),
        SimConfig::default(),
    );
    let rig = clear_rig();
    let mut rng = child_rng(3, 1);
    let mut fusion = SensorFusion::new(&Layout::default(), SensorFusionConfig::default());
    for _ in 0..2 {
        let frame = rig.render(&sim.world, &mut rng);
        fusion.process(&frame, &FrameLimits::default()).unwrap();
        sim.run_interval();
    }
    let before = fusion.tracker().clone();
    let good = rig.render(&sim.world, &mut rng);
    type Spoil = Box<dyn Fn(&mut rowguard::sensors::Frame)>;
    let cases: Vec<(&str, Spoil)> = vec![
        (
            "lidar[0].data",
            Box::new(|f| {
                let n = f.lidar[0].data.len();
                f.lidar[0].data.truncate(n - 3)
            }),
        ),
        (
            "cameras[0].intrinsics[0]",
            Box::new(|f| f.cameras[0].intrinsics[0] = f64::NAN),
        ),
        (
            "cameras[1].extrinsics",
            Box::new(|f| f.cameras[1].extrinsics[0] = 3.0),
        ),
        (
            "lidar.point_count",
            Box::new(|f| {
                let b = f.lidar[0].clone();
                f.lidar = vec![b; 20];
            }),
        ),
        ("ego.x", Box::new(|f| f.ego.x = f64::INFINITY)),
    ];
    for (field, spoil) in cases {
        let mut bad = good.clone();
        spoil(&mut bad);
        let err: FrameError = fusion.process(&bad, &FrameLimits::default()).unwrap_err();
        assert_eq!(err.field(), field, "{err}");
        assert!(!err.to_string().is_empty());
        assert_eq!(
            fusion.tracker(),
            &before,
            "the tracks changed on a rejected frame ({field})"
        );
    }
    // The good frame still goes through.
    assert!(
        fusion
            .process(&good, &FrameLimits::default())
            .unwrap()
            .is_some()
    );
    assert_ne!(fusion.tracker(), &before);
}

#[test]
fn a_lost_frame_is_a_dropout_and_the_tracks_coast() {
    let mut sim = Simulation::new(
        &scenario(vec![car(Approach::East, 6.0)]),
        SimConfig::default(),
    );
    let rig = clear_rig();
    let mut rng = child_rng(4, 1);
    let mut fusion = SensorFusion::new(&Layout::default(), SensorFusionConfig::default());
    for _ in 0..3 {
        fusion
            .process(&rig.render(&sim.world, &mut rng), &FrameLimits::default())
            .unwrap();
        sim.run_interval();
    }
    let mut lost = rig.render(&sim.world, &mut rng);
    lost.cameras.clear();
    lost.lidar.clear();
    assert!(
        fusion
            .process(&lost, &FrameLimits::default())
            .unwrap()
            .is_none()
    );
    let track = fusion.tracker().confirmed().next().unwrap();
    assert!(track.coasting());
    assert!(
        fusion.tracked_objects().is_empty(),
        "a coasting track is not reported as seen"
    );
}
