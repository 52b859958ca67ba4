//! Fusion throughput: one 120 000-point lidar batch with 20 camera boxes, validated,
//! decoded, fused, tracked and checked for occlusion (`SensorFusion::process`), on one
//! core. The scene: 20 road users around the ego, in the fields of view of the default
//! rig's three cameras, each a surface of lidar returns; the rest of the points are ground.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::Vector3;
use rowguard::fusion::{SensorFusion, SensorFusionConfig};
use rowguard::intersection::Layout;
use rowguard::sensors::{
    CameraBox, EgoState, Frame, FrameLimits, LidarPoint, ObjectClass, PinholeCamera, RigConfig,
    TurnSignal, encode,
};
use std::hint::black_box;

const POINTS: usize = 120_000;
const OBJECTS: usize = 20;

fn scene() -> Frame {
    let rig = RigConfig::default();
    let cameras: Vec<PinholeCamera> = rig.cameras.iter().map(PinholeCamera::mounted).collect();
    let mut points = Vec::with_capacity(POINTS);
    let mut boxes: Vec<Vec<CameraBox>> = vec![Vec::new(); cameras.len()];
    for k in 0..OBJECTS {
        // Azimuth from -120° to 120°, range 8 to 40 m.
        let azimuth = (-120.0 + 240.0 * k as f64 / (OBJECTS - 1) as f64).to_radians();
        let range = 8.0 + (k * 7 % 33) as f64;
        let (cx, cy) = (range * azimuth.cos(), range * azimuth.sin());
        let pedestrian = k % 4 == 3;
        let (half_w, height) = if pedestrian { (0.25, 1.75) } else { (0.9, 1.5) };
        // The face toward the sensor: 20 columns by 20 rows.
        let (nx, ny) = (-azimuth.sin(), azimuth.cos());
        for i in 0..20 {
            for j in 0..20 {
                let across = -half_w + 2.0 * half_w * i as f64 / 19.0;
                points.push(LidarPoint {
                    x: (cx + nx * across) as f32,
                    y: (cy + ny * across) as f32,
                    z: (0.3 + (height - 0.3) * j as f64 / 19.0) as f32,
                    intensity: 0.6,
                });
            }
        }
        // Its box in the camera that sees its centre best.
        let corners: Vec<Vector3<f64>> = [-1.0, 1.0]
            .iter()
            .flat_map(|s| {
                [0.0, height].map(|z| Vector3::new(cx + nx * half_w * s, cy + ny * half_w * s, z))
            })
            .collect();
        let best = cameras
            .iter()
            .enumerate()
            .filter_map(|(c, cam)| {
                let px: Option<Vec<(f64, f64)>> = corners.iter().map(|p| cam.project(p)).collect();
                let px = px?;
                px.iter()
                    .all(|(u, v)| cam.in_image(*u, *v))
                    .then_some((c, px))
            })
            .next();
        if let Some((c, px)) = best {
            let (u0, v0, u1, v1) = px.iter().fold(
                (
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ),
                |(a, b, c, d), (u, v)| (a.min(*u), b.min(*v), c.max(*u), d.max(*v)),
            );
            boxes[c].push(CameraBox {
                class: if pedestrian {
                    ObjectClass::Pedestrian
                } else {
                    ObjectClass::Car
                },
                score: 0.9,
                x_min: (u0 - 3.0).max(0.0) as f32,
                y_min: (v0 - 3.0).max(0.0) as f32,
                x_max: (u1 + 3.0).min(cameras[c].width) as f32,
                y_max: (v1 + 3.0).min(cameras[c].height) as f32,
                turn_signal: TurnSignal::Unknown,
            });
        }
    }
    let mut k = 0usize;
    while points.len() < POINTS {
        let a = (k % 2048) as f64 / 2048.0 * std::f64::consts::TAU;
        let r = 3.0 + (k / 2048) as f64 * 1.2;
        points.push(LidarPoint {
            x: (r * a.cos()) as f32,
            y: (r * a.sin()) as f32,
            z: 0.02,
            intensity: 0.1,
        });
        k += 1;
    }
    Frame {
        timestamp_s: 1.0,
        ego: EgoState {
            x: 1.75,
            y: -30.0,
            speed: 5.0,
            heading: std::f64::consts::FRAC_PI_2,
        },
        cameras: cameras
            .iter()
            .zip(boxes)
            .enumerate()
            .map(|(c, (cam, b))| cam.to_frame(&rig.cameras[c].id, b))
            .collect(),
        lidar: vec![encode("roof", &points)],
        ..Frame::default()
    }
}

fn fusion(c: &mut Criterion) {
    let frame = scene();
    let boxes: usize = frame.cameras.iter().map(|c| c.boxes.len()).sum();
    assert_eq!(boxes, OBJECTS, "every object in a camera");
    assert_eq!(frame.lidar[0].point_count as usize, POINTS);
    let limits = FrameLimits::default();
    let mut group = c.benchmark_group("fusion");
    group.throughput(Throughput::Elements(POINTS as u64));
    group.bench_function("120k_points_20_boxes", |b| {
        let mut fusion = SensorFusion::new(&Layout::default(), SensorFusionConfig::default());
        let mut frame = frame.clone();
        b.iter(|| {
            frame.timestamp_s += 0.1;
            black_box(fusion.process(&frame, &limits).expect("a valid frame"))
        })
    });
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = fusion
}
criterion_main!(benches);
