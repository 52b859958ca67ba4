//! Properties of the fusion geometry and the tracker, over random inputs.

use nalgebra::{Matrix2, Vector2, Vector3};
use proptest::prelude::*;
use rowguard::fusion::{
    ConstantVelocityKalman, Detection, DetectionSource, MultiObjectTracker, TrackerConfig,
};
use rowguard::sensors::{ObjectClass, PinholeCamera, RigConfig, TurnSignal, VehiclePose};

fn detection(x: f64, y: f64, sigma: f64, vehicle: bool, lidar: bool) -> Detection {
    Detection {
        class: Some(if vehicle {
            ObjectClass::Car
        } else {
            ObjectClass::Pedestrian
        }),
        position: Vector2::new(x, y),
        covariance: Matrix2::identity() * sigma * sigma,
        source: if lidar {
            DetectionSource::Lidar
        } else {
            DetectionSource::Fused
        },
        turn_signal: TurnSignal::Unknown,
        points: 10,
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    /// A point a camera projects into its image comes back on the pixel's ray.
    #[test]
    fn projection_and_rays_agree(
        cam in 0usize..3,
        x in -60.0f64..60.0,
        y in -60.0f64..60.0,
        z in 0.0f64..3.0,
    ) {
        let camera = PinholeCamera::mounted(&RigConfig::default().cameras[cam]);
        let p = Vector3::new(x, y, z);
        if let Some((u, v)) = camera.project(&p) {
            let ray = camera.ray(u, v);
            let dir = (p - camera.translation).normalize();
            prop_assert!((ray - dir).norm() < 1e-9, "{ray} vs {dir}");
            // A frame's calibration describes the same camera.
            let back = PinholeCamera::from_frame(&camera.to_frame("c", vec![]));
            let (u2, v2) = back.project(&p).unwrap();
            prop_assert!((u - u2).abs() < 1e-6 && (v - v2).abs() < 1e-6);
        }
    }

    /// Vehicle and world frames are inverse, and covariances keep their eigenvalues.
    #[test]
    fn poses_round_trip(
        px in -100.0f64..100.0, py in -100.0f64..100.0, heading in -7.0f64..7.0,
        x in -80.0f64..80.0, y in -80.0f64..80.0, a in 0.01f64..4.0, b in 0.01f64..4.0,
    ) {
        let pose = VehiclePose { x: px, y: py, heading };
        let w = pose.to_world((x, y));
        let v = pose.to_vehicle(w);
        prop_assert!((v.0 - x).abs() < 1e-9 && (v.1 - y).abs() < 1e-9);
        let cov = Matrix2::new(a, 0.0, 0.0, b);
        let world = pose.covariance_to_world(&cov);
        prop_assert!((world.trace() - (a + b)).abs() < 1e-9);
        prop_assert!((world.determinant() - a * b).abs() < 1e-6 * (1.0 + a * b));
    }

    /// Kalman updates keep the covariance symmetric and positive definite.
    #[test]
    fn kalman_covariances_stay_valid(
        steps in proptest::collection::vec((0.01f64..3.0, -50.0f64..50.0, -50.0f64..50.0, 0.01f64..5.0), 1..30),
    ) {
        let mut kf = ConstantVelocityKalman::new(Vector2::zeros(), Matrix2::identity(), 5.0);
        for (dt, x, y, s) in steps {
            kf.predict(dt, 2.0);
            kf.update(&Vector2::new(x, y), &(Matrix2::identity() * s * s));
            let p = kf.covariance;
            prop_assert!((p - p.transpose()).abs().max() < 1e-9);
            prop_assert!(p.symmetric_eigen().eigenvalues.min() > 0.0, "{p}");
            prop_assert!(kf.state.iter().all(|v| v.is_finite()));
        }
    }

    /// Whatever the detections, the tracker keeps distinct ids, a bounded number of
    /// tracks, and finite states.
    #[test]
    fn the_tracker_stays_bounded_and_consistent(
        frames in proptest::collection::vec(
            proptest::collection::vec((-80.0f64..80.0, -80.0f64..80.0, 0.05f64..3.0, any::<bool>(), any::<bool>()), 0..12),
            1..25,
        ),
    ) {
        let mut tracker = MultiObjectTracker::new(TrackerConfig::default());
        for (k, frame) in frames.iter().enumerate() {
            let detections: Vec<Detection> = frame
                .iter()
                .map(|(x, y, s, vehicle, lidar)| detection(*x, *y, *s, *vehicle, *lidar))
                .collect();
            tracker.step(k as f64 * 0.5, &detections);
            let ids: std::collections::HashSet<u64> = tracker.tracks().iter().map(|t| t.id).collect();
            prop_assert_eq!(ids.len(), tracker.tracks().len());
            // Tentative tracks live one frame unseen; confirmed ones 3 s (6 frames here).
            prop_assert!(tracker.tracks().len() <= 12 * 8);
            for t in tracker.tracks() {
                prop_assert!(t.filter.state.iter().all(|v| v.is_finite()));
            }
        }
    }
}
