//! The sensor rig: where the cameras and the lidar sit on the vehicle, and the geometry
//! between the intersection frame, the vehicle frame and a camera's image.
//!
//! Frames, all right-handed, z up unless said otherwise:
//! * **intersection** (world): x east, y north, origin at the centre of the box, ground at
//!   z = 0; the ego's odometry is in this frame;
//! * **vehicle**: origin on the ground under the ego's reference point, x forward, y left;
//!   lidar points arrive in this frame;
//! * **camera** (optical): x right, y down, z along the optical axis. A camera's
//!   extrinsics are the camera-to-vehicle transform `p_vehicle = R p_camera + t`.
//!
//! The default rig ([`RigConfig::default`]) is a roof lidar with 32 beams from −30.67° to
//! +10.67° (an HDL-32E's fan) and 1 024 columns over 360°, at 1.9 m, plus a front camera
//! (90° horizontal field of view) and two side cameras (100°, facing ±90°), 1280×720.

use super::{CameraBox, CameraFrame, EgoState, FrameError};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// The ego's pose in the intersection frame: what maps vehicle coordinates to the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VehiclePose {
    /// Position east, metres.
    pub x: f64,
    /// Position north, metres.
    pub y: f64,
    /// Heading, radians counter-clockwise from east.
    pub heading: f64,
}

impl VehiclePose {
    /// The pose odometry reports.
    pub fn of(ego: &EgoState) -> Self {
        VehiclePose {
            x: ego.x,
            y: ego.y,
            heading: ego.heading,
        }
    }

    /// A world point in the vehicle frame.
    pub fn to_vehicle(&self, p: (f64, f64)) -> (f64, f64) {
        let (c, s) = (self.heading.cos(), self.heading.sin());
        let (dx, dy) = (p.0 - self.x, p.1 - self.y);
        (c * dx + s * dy, -s * dx + c * dy)
    }

    /// A vehicle-frame point in the world.
    pub fn to_world(&self, p: (f64, f64)) -> (f64, f64) {
        let (c, s) = (self.heading.cos(), self.heading.sin());
        (self.x + c * p.0 - s * p.1, self.y + s * p.0 + c * p.1)
    }

    /// A vehicle-frame 2×2 covariance in the world frame.
    pub fn covariance_to_world(&self, cov: &nalgebra::Matrix2<f64>) -> nalgebra::Matrix2<f64> {
        let r = nalgebra::Rotation2::new(self.heading);
        r.matrix() * cov * r.matrix().transpose()
    }
}

/// Where one camera sits and what it sees.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraMount {
    /// Its name.
    pub id: String,
    /// Position in the vehicle frame, metres.
    pub position: [f64; 3],
    /// Direction of its optical axis, degrees counter-clockwise from forward.
    pub yaw_deg: f64,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

/// Where the lidar sits and how it scans.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LidarMount {
    /// Its name.
    pub id: String,
    /// Height of its optical centre above the ground, metres (it sits over the origin).
    pub height: f64,
    /// Lowest beam elevation, degrees.
    pub min_elevation_deg: f64,
    /// Highest beam elevation, degrees.
    pub max_elevation_deg: f64,
    /// Beams, evenly spread between the two.
    pub beams: usize,
    /// Firings per revolution.
    pub columns: usize,
    /// Returns beyond this are lost, metres.
    pub max_range: f64,
}

impl LidarMount {
    /// The elevation of beam `k`, radians.
    pub fn elevation(&self, k: usize) -> f64 {
        let n = self.beams.max(2) - 1;
        (self.min_elevation_deg
            + (self.max_elevation_deg - self.min_elevation_deg) * k as f64 / n as f64)
            .to_radians()
    }

    /// The azimuth of column `j` in the vehicle frame, radians in [−π, π).
    pub fn azimuth(&self, j: usize) -> f64 {
        -std::f64::consts::PI + std::f64::consts::TAU * j as f64 / self.columns.max(1) as f64
    }

    /// The column whose firing is nearest azimuth `a`.
    pub fn column_of(&self, a: f64) -> usize {
        let n = self.columns.max(1);
        let f = (a + std::f64::consts::PI) / std::f64::consts::TAU * n as f64;
        (f.round() as i64).rem_euclid(n as i64) as usize
    }
}

/// The whole rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RigConfig {
    /// The cameras.
    pub cameras: Vec<CameraMount>,
    /// The lidar.
    pub lidar: LidarMount,
}

impl Default for RigConfig {
    fn default() -> Self {
        let camera = |id: &str, position: [f64; 3], yaw_deg: f64, hfov_deg: f64| CameraMount {
            id: id.into(),
            position,
            yaw_deg,
            hfov_deg,
            width: 1280,
            height: 720,
        };
        RigConfig {
            cameras: vec![
                camera("front", [2.0, 0.0, 1.4], 0.0, 90.0),
                camera("left", [1.0, 0.9, 1.3], 90.0, 100.0),
                camera("right", [1.0, -0.9, 1.3], -90.0, 100.0),
            ],
            lidar: LidarMount {
                id: "roof".into(),
                height: 1.9,
                min_elevation_deg: -30.67,
                max_elevation_deg: 10.67,
                beams: 32,
                columns: 1024,
                max_range: 100.0,
            },
        }
    }
}

/// A calibrated pinhole camera, from a frame's calibration or a mount.
#[derive(Clone, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Focal lengths and principal point, pixels.
    pub fx: f64,
    /// Vertical focal length.
    pub fy: f64,
    /// Principal point, x.
    pub cx: f64,
    /// Principal point, y.
    pub cy: f64,
    /// Image width, pixels.
    pub width: f64,
    /// Image height, pixels.
    pub height: f64,
    /// Camera-to-vehicle rotation.
    pub rotation: Matrix3<f64>,
    /// The camera's centre in the vehicle frame.
    pub translation: Vector3<f64>,
}

/// Points nearer the image plane than this are not projected, metres.
const NEAR_PLANE: f64 = 0.3;

impl PinholeCamera {
    /// The camera a mount describes (square pixels, principal point at the centre).
    pub fn mounted(m: &CameraMount) -> Self {
        let (w, h) = (m.width as f64, m.height as f64);
        let f = w / 2.0 / (m.hfov_deg.to_radians() / 2.0).tan();
        let (c, s) = (m.yaw_deg.to_radians().cos(), m.yaw_deg.to_radians().sin());
        // Columns: the camera's x (right), y (down) and z (forward) in the vehicle frame.
        let rotation = Matrix3::new(s, 0.0, c, -c, 0.0, s, 0.0, -1.0, 0.0);
        PinholeCamera {
            fx: f,
            fy: f,
            cx: w / 2.0,
            cy: h / 2.0,
            width: w,
            height: h,
            rotation,
            translation: Vector3::from(m.position),
        }
    }

    /// The camera a frame's calibration describes. The frame must be validated.
    pub fn from_frame(c: &CameraFrame) -> Self {
        let e = &c.extrinsics;
        PinholeCamera {
            fx: c.intrinsics[0],
            fy: c.intrinsics[1],
            cx: c.intrinsics[2],
            cy: c.intrinsics[3],
            width: c.width as f64,
            height: c.height as f64,
            rotation: Matrix3::new(e[0], e[1], e[2], e[4], e[5], e[6], e[8], e[9], e[10]),
            translation: Vector3::new(e[3], e[7], e[11]),
        }
    }

    /// Its calibration and `boxes` as a frame.
    pub fn to_frame(&self, id: &str, boxes: Vec<CameraBox>) -> CameraFrame {
        let (r, t) = (&self.rotation, &self.translation);
        CameraFrame {
            camera_id: id.into(),
            width: self.width as u32,
            height: self.height as u32,
            intrinsics: vec![self.fx, self.fy, self.cx, self.cy],
            extrinsics: vec![
                r[(0, 0)],
                r[(0, 1)],
                r[(0, 2)],
                t.x,
                r[(1, 0)],
                r[(1, 1)],
                r[(1, 2)],
                t.y,
                r[(2, 0)],
                r[(2, 1)],
                r[(2, 2)],
                t.z,
            ],
            boxes,
        }
    }

    /// A vehicle-frame point in camera coordinates.
    pub fn to_camera(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (p - self.translation)
    }

    /// The pixel a camera-frame point projects to, if it is in front of the camera.
    pub fn pixel_of_camera_point(&self, q: &Vector3<f64>) -> Option<(f64, f64)> {
        (q.z > NEAR_PLANE).then(|| (self.fx * q.x / q.z + self.cx, self.fy * q.y / q.z + self.cy))
    }

    /// The pixel a vehicle-frame point projects to, if it is in front of the camera
    /// (it may fall outside the image).
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        self.pixel_of_camera_point(&self.to_camera(p))
    }

    /// The unit ray through pixel `(u, v)`, in the vehicle frame.
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        let d = Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0);
        (self.rotation * d).normalize()
    }

    /// Whether `(u, v)` lies in the image.
    pub fn in_image(&self, u: f64, v: f64) -> bool {
        (0.0..=self.width).contains(&u) && (0.0..=self.height).contains(&v)
    }
}

/// Checks that the rotation block of a 3×4 extrinsic is orthonormal and right-handed.
pub fn check_rotation(field: &str, e: &[f64]) -> Result<(), FrameError> {
    let r = Matrix3::new(e[0], e[1], e[2], e[4], e[5], e[6], e[8], e[9], e[10]);
    let off = (r.transpose() * r - Matrix3::identity()).abs().max();
    if off > 1e-3 || r.determinant() < 0.0 {
        return Err(FrameError::Invalid {
            field: field.into(),
            reason: format!(
                "the rotation block is not a rotation (|RᵀR − I| = {off:.2e}, det = {:.3})",
                r.determinant()
            ),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_ahead_projects_to_the_principal_point() {
        let rig = RigConfig::default();
        let front = PinholeCamera::mounted(&rig.cameras[0]);
        let (u, v) = front.project(&Vector3::new(20.0, 0.0, 1.4)).unwrap();
        assert!(
            (u - 640.0).abs() < 1e-9 && (v - 360.0).abs() < 1e-9,
            "{u} {v}"
        );
        // Left of the axis is left in the image; below it, lower in the image.
        let (u, v) = front.project(&Vector3::new(20.0, 2.0, 0.0)).unwrap();
        assert!(u < 640.0 && v > 360.0);
        // Behind the camera: nothing.
        assert!(front.project(&Vector3::new(-5.0, 0.0, 1.0)).is_none());
        // The left camera sees +y.
        let left = PinholeCamera::mounted(&rig.cameras[1]);
        let (u, _) = left.project(&Vector3::new(1.0, 15.0, 1.3)).unwrap();
        assert!((u - 640.0).abs() < 1e-6);
    }

    #[test]
    fn rays_invert_projection_and_frames_round_trip() {
        let cam = PinholeCamera::mounted(&RigConfig::default().cameras[2]);
        let p = Vector3::new(3.0, -12.0, 0.5);
        let (u, v) = cam.project(&p).unwrap();
        let ray = cam.ray(u, v);
        let dir = (p - cam.translation).normalize();
        assert!((ray - dir).norm() < 1e-9);
        let back = PinholeCamera::from_frame(&cam.to_frame("right", vec![]));
        assert!((back.rotation - cam.rotation).norm() < 1e-12);
        assert!(check_rotation("e", &cam.to_frame("r", vec![]).extrinsics).is_ok());
        let mut bad = cam.to_frame("r", vec![]).extrinsics;
        bad[0] = 2.0;
        assert!(check_rotation("e", &bad).is_err());
    }

    #[test]
    fn poses_round_trip() {
        let pose = VehiclePose {
            x: 1.75,
            y: -20.0,
            heading: std::f64::consts::FRAC_PI_2,
        };
        // Facing north, a point 10 m ahead is 10 m north.
        let w = pose.to_world((10.0, 0.0));
        assert!((w.0 - 1.75).abs() < 1e-9 && (w.1 + 10.0).abs() < 1e-9);
        let v = pose.to_vehicle(w);
        assert!((v.0 - 10.0).abs() < 1e-9 && v.1.abs() < 1e-9);
    }
}
