//! Sensor frames: what one session receives per decision step, and its validation at the
//! edge.
//!
//! A [`Frame`] carries the ego's odometry, and either an [`ObjectList`] from an upstream
//! perception stack (which joins the pipeline after fusion), raw camera boxes and lidar
//! batches, or both. [`Frame::validate`] checks every number and size before anything
//! else sees the frame; each failure is a [`FrameError`] that names the field.
//!
//! * `rig.rs`: the frames (intersection, vehicle, camera), the pinhole model
//!   ([`PinholeCamera`]) and the default rig ([`RigConfig`]);
//! * `points.rs`: lidar points ([`LidarPoint`]) in and out of the packed layout.
//!
//! Synthetic sensors rendered from the simulator live beside it, in
//! `crate::sim::sensors`.

mod points;
mod rig;

pub use points::{DecodeStats, LidarPoint, decode_into, encode};
pub use rig::{CameraMount, LidarMount, PinholeCamera, RigConfig, VehiclePose, check_rotation};

use crate::intersection::{Approach, MapFrame};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Bounds on what a frame may hold.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameLimits {
    /// Largest |coordinate|, metres.
    pub max_coordinate: f64,
    /// Largest speed, m/s.
    pub max_speed: f64,
    /// Most objects in an object list.
    pub max_objects: usize,
    /// Most points over all lidar batches of a frame.
    pub max_points: usize,
    /// Most cameras, and most boxes per camera.
    pub max_cameras: usize,
    /// Most boxes per camera.
    pub max_boxes: usize,
}

impl Default for FrameLimits {
    fn default() -> Self {
        FrameLimits {
            max_coordinate: 10_000.0,
            max_speed: 100.0,
            max_objects: 256,
            max_points: 300_000,
            max_cameras: 8,
            max_boxes: 256,
        }
    }
}

/// One frame of a session.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Frame {
    /// Seconds since the session's epoch; strictly increasing within a session.
    pub timestamp_s: f64,
    /// The driver's own state, from odometry.
    pub ego: EgoState,
    /// Objects from an upstream perception stack, if there is one.
    #[serde(default)]
    pub objects: Option<ObjectList>,
    /// Camera detections.
    #[serde(default)]
    pub cameras: Vec<CameraFrame>,
    /// Lidar batches.
    #[serde(default)]
    pub lidar: Vec<LidarBatch>,
    /// The road surface as the vehicle senses it (rain sensor, wheel slip).
    #[serde(default)]
    pub road_surface: RoadSurface,
}

/// The ego's odometry.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EgoState {
    /// Position east, metres.
    pub x: f64,
    /// Position north, metres.
    pub y: f64,
    /// Speed, m/s.
    pub speed: f64,
    /// Heading, radians counter-clockwise from east.
    #[serde(default)]
    pub heading: f64,
}

/// A class of road user, as perception stacks name them (Autoware's
/// `ObjectClassification`, Apollo's `PerceptionObstacle` types).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
    /// A car or van (`vehicle` is read as one, for clients of the first API).
    #[serde(alias = "vehicle")]
    Car,
    /// A truck or trailer.
    Truck,
    /// A bus.
    Bus,
    /// A motorcycle.
    Motorcycle,
    /// A bicycle and its rider (`cyclist` is read as one): counted on crosswalks, not yet
    /// as a vehicle on the road.
    #[serde(alias = "cyclist")]
    Bicycle,
    /// A person on foot.
    Pedestrian,
    /// Something the stack could not classify: counted as a vehicle on the lanes and as a
    /// person on the crosswalks, the cautious reading of both.
    Unknown,
}

impl ObjectClass {
    /// Every class.
    pub const ALL: [ObjectClass; 7] = [
        ObjectClass::Car,
        ObjectClass::Truck,
        ObjectClass::Bus,
        ObjectClass::Motorcycle,
        ObjectClass::Bicycle,
        ObjectClass::Pedestrian,
        ObjectClass::Unknown,
    ];

    /// Whether perception takes it for a vehicle on the lanes.
    pub fn is_vehicle(self) -> bool {
        matches!(
            self,
            ObjectClass::Car
                | ObjectClass::Truck
                | ObjectClass::Bus
                | ObjectClass::Motorcycle
                | ObjectClass::Unknown
        )
    }

    /// Whether perception takes it for a road user on the lanes, whom the right of way
    /// concerns: a vehicle, and a cyclist riding there (on a crosswalk a cyclist counts as
    /// crossing too, the cautious reading).
    pub fn rides_the_lanes(self) -> bool {
        self.is_vehicle() || self == ObjectClass::Bicycle
    }

    /// Whether perception takes it for someone crossing on a crosswalk.
    pub fn crosses_on_foot(self) -> bool {
        matches!(
            self,
            ObjectClass::Pedestrian | ObjectClass::Bicycle | ObjectClass::Unknown
        )
    }

    /// Length and width of its body when a stack gives none, metres (docs/API.md).
    pub fn default_size(self) -> (f64, f64) {
        match self {
            ObjectClass::Car | ObjectClass::Unknown => (4.5, 1.8),
            ObjectClass::Truck => (10.0, 2.5),
            ObjectClass::Bus => (12.0, 2.55),
            ObjectClass::Motorcycle => (2.2, 0.8),
            ObjectClass::Bicycle => (1.8, 0.6),
            ObjectClass::Pedestrian => (0.5, 0.5),
        }
    }
}

/// A turn indicator.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TurnSignal {
    /// Not reported.
    #[default]
    Unknown,
    /// Off.
    Off,
    /// Left.
    Left,
    /// Right.
    Right,
}

/// The road surface.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum RoadSurface {
    /// Not reported.
    #[default]
    Unknown,
    /// Dry.
    Dry,
    /// Wet, icy or otherwise slippery.
    Slippery,
}

/// A tracked object from an upstream perception stack.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct TrackedObject {
    /// Track id, stable across frames.
    pub id: u64,
    /// What it is.
    pub class: ObjectClass,
    /// Position east, metres.
    pub x: f64,
    /// Position north, metres.
    pub y: f64,
    /// Velocity east, m/s.
    #[serde(default)]
    pub vx: f64,
    /// Velocity north, m/s.
    #[serde(default)]
    pub vy: f64,
    /// Heading, radians counter-clockwise from east.
    #[serde(default)]
    pub heading: f64,
    /// Position covariance, row-major 2×2, m² (empty: unknown).
    #[serde(default)]
    pub covariance: Vec<f64>,
    /// Its turn indicator.
    #[serde(default)]
    pub turn_signal: TurnSignal,
    /// Length of its body, metres (`x`, `y` are the body's centre); absent: its class's
    /// default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length: Option<f64>,
    /// Width of its body, metres; absent: its class's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<f64>,
    /// The stack's probability that it exists, in [0, 1]; absent: 1. Carried and checked;
    /// every listed object counts whatever its figure (the cautious reading).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub existence_probability: Option<f64>,
}

impl TrackedObject {
    /// An object `id` of `class` at `(x, y)` moving at `(vx, vy)`, heading along its
    /// velocity (east when still), with nothing else known: what a bare object list gives.
    pub fn moving(id: u64, class: ObjectClass, (x, y): (f64, f64), (vx, vy): (f64, f64)) -> Self {
        TrackedObject {
            id,
            class,
            x,
            y,
            vx,
            vy,
            heading: vy.atan2(vx),
            covariance: Vec::new(),
            turn_signal: TurnSignal::default(),
            length: None,
            width: None,
            existence_probability: None,
        }
    }

    /// Its speed, m/s.
    pub fn speed(&self) -> f64 {
        self.vx.hypot(self.vy)
    }

    /// Length and width of its body: as given, else its class's default.
    pub fn size(&self) -> (f64, f64) {
        let (length, width) = self.class.default_size();
        (self.length.unwrap_or(length), self.width.unwrap_or(width))
    }
}

/// Which point of the ego its position gives.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum EgoReference {
    /// The centre of its body.
    #[default]
    Centre,
    /// The centre of its rear axle, as ROS `base_link` (Autoware) and Apollo's
    /// localization report it.
    RearAxle,
}

/// The ego's body, given once per session: its size and which point of it the position
/// of each frame gives.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct EgoVehicle {
    /// Length, metres. Default 4.5.
    #[serde(default = "EgoVehicle::default_length")]
    pub length: f64,
    /// Width, metres. Default 1.8.
    #[serde(default = "EgoVehicle::default_width")]
    pub width: f64,
    /// The point the position gives. Default `centre`.
    #[serde(default)]
    pub reference: EgoReference,
    /// From the rear bumper to the rear axle, metres (for `rear_axle`). Default 1.0.
    #[serde(default = "EgoVehicle::default_rear_overhang")]
    pub rear_overhang: f64,
}

impl Default for EgoVehicle {
    fn default() -> Self {
        EgoVehicle {
            length: Self::default_length(),
            width: Self::default_width(),
            reference: EgoReference::Centre,
            rear_overhang: Self::default_rear_overhang(),
        }
    }
}

impl EgoVehicle {
    fn default_length() -> f64 {
        4.5
    }

    fn default_width() -> f64 {
        1.8
    }

    fn default_rear_overhang() -> f64 {
        1.0
    }

    /// From the reference point forward to the front bumper, metres.
    pub fn front_offset(&self) -> f64 {
        match self.reference {
            EgoReference::Centre => self.length / 2.0,
            EgoReference::RearAxle => self.length - self.rear_overhang,
        }
    }

    /// From the reference point back to the rear bumper, metres.
    pub fn rear_offset(&self) -> f64 {
        match self.reference {
            EgoReference::Centre => self.length / 2.0,
            EgoReference::RearAxle => self.rear_overhang,
        }
    }

    /// Checks the numbers; `field` prefixes the name of the one at fault.
    pub fn validate(&self, field: &str) -> Result<(), FrameError> {
        within(|| format!("{field}.length"), self.length, 1.0, 30.0)?;
        within(|| format!("{field}.width"), self.width, 0.5, 5.0)?;
        within(
            || format!("{field}.rear_overhang"),
            self.rear_overhang,
            0.0,
            self.length,
        )
    }
}

/// What an upstream stack reports for one frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ObjectList {
    /// The objects.
    #[serde(default)]
    pub objects: Vec<TrackedObject>,
    /// Approaches whose inbound lane could not be seen.
    #[serde(default)]
    pub occluded_approaches: Vec<Approach>,
    /// Crosswalks, named by their road, that could not be seen.
    #[serde(default)]
    pub occluded_crosswalks: Vec<Approach>,
    /// The road surface.
    #[serde(default)]
    pub road_surface: RoadSurface,
}

/// The type of a lidar point field. Only 32-bit floats are accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum PointFieldType {
    /// Little-endian IEEE 754 single precision.
    Float32,
}

/// One field of a lidar point, as in sensor_msgs/PointField.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PointField {
    /// Its name: `x`, `y` and `z` are required.
    pub name: String,
    /// Byte offset within a point.
    pub offset: u32,
    /// Its type.
    pub datatype: PointFieldType,
}

/// A lidar batch: `point_count` points of `point_step` bytes, little-endian, packed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct LidarBatch {
    /// Which lidar.
    #[serde(default)]
    pub sensor_id: String,
    /// The layout of a point.
    pub fields: Vec<PointField>,
    /// Bytes per point.
    pub point_step: u32,
    /// Points in the batch.
    pub point_count: u32,
    /// The packed points (base64 in JSON).
    #[serde(with = "base64_bytes")]
    #[schema(value_type = String, format = Byte)]
    pub data: Vec<u8>,
}

/// A 2D detection in a camera image, pixels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraBox {
    /// What it is.
    pub class: ObjectClass,
    /// Detector score in [0, 1].
    pub score: f32,
    /// Left edge.
    pub x_min: f32,
    /// Top edge.
    pub y_min: f32,
    /// Right edge.
    pub x_max: f32,
    /// Bottom edge.
    pub y_max: f32,
    /// The vehicle's turn indicator, where the detector classifies it.
    #[serde(default)]
    pub turn_signal: TurnSignal,
}

/// One camera's detections with its calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct CameraFrame {
    /// Which camera.
    #[serde(default)]
    pub camera_id: String,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Pinhole intrinsics `fx, fy, cx, cy`.
    pub intrinsics: Vec<f64>,
    /// Camera-to-vehicle transform, row-major 3×4.
    pub extrinsics: Vec<f64>,
    /// The detections.
    #[serde(default)]
    pub boxes: Vec<CameraBox>,
}

/// Why a frame was rejected; `field` is a path into the frame such as
/// `objects.objects[3].x`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FrameError {
    /// A number that must be finite is not.
    #[error("{field}: {value} is not a finite number")]
    NotFinite {
        /// The path of the field in the frame.
        field: String,
        /// What it was.
        value: f64,
    },
    /// A number outside its range.
    #[error("{field}: {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// The path of the field in the frame.
        field: String,
        /// What it was.
        value: f64,
        /// Smallest allowed.
        min: f64,
        /// Largest allowed.
        max: f64,
    },
    /// Too many items.
    #[error("{field}: {count} items, more than the limit of {limit}")]
    TooMany {
        /// The path of the field in the frame.
        field: String,
        /// How many.
        count: usize,
        /// The bound.
        limit: usize,
    },
    /// A field with the wrong shape.
    #[error("{field}: {reason}")]
    Invalid {
        /// The path of the field in the frame.
        field: String,
        /// What is wrong.
        reason: String,
    },
}

impl FrameError {
    /// The path of the offending field.
    pub fn field(&self) -> &str {
        match self {
            FrameError::NotFinite { field, .. }
            | FrameError::OutOfRange { field, .. }
            | FrameError::TooMany { field, .. }
            | FrameError::Invalid { field, .. } => field,
        }
    }
}

fn finite(field: impl FnOnce() -> String, value: f64) -> Result<(), FrameError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(FrameError::NotFinite {
            field: field(),
            value,
        })
    }
}

fn within(field: impl Fn() -> String, value: f64, min: f64, max: f64) -> Result<(), FrameError> {
    finite(&field, value)?;
    if (min..=max).contains(&value) {
        Ok(())
    } else {
        Err(FrameError::OutOfRange {
            field: field(),
            value,
            min,
            max,
        })
    }
}

fn count(field: &str, count: usize, limit: usize) -> Result<(), FrameError> {
    if count > limit {
        Err(FrameError::TooMany {
            field: field.to_string(),
            count,
            limit,
        })
    } else {
        Ok(())
    }
}

impl Frame {
    /// Brings the frame's positions, velocities and headings (the ego's and the object
    /// list's) from the map frame `map` into the junction frame; lidar and cameras are in
    /// the vehicle frame and follow the ego. Run before [`Frame::validate`], whose limits
    /// are the junction frame's (a number that is not finite stays so, and is refused
    /// there).
    pub fn into_junction_frame(&mut self, map: &MapFrame) {
        (self.ego.x, self.ego.y) = map.to_junction((self.ego.x, self.ego.y));
        self.ego.heading = map.heading_to_junction(self.ego.heading);
        let Some(list) = self.objects.as_mut() else {
            return;
        };
        let (s, c) = map.yaw_deg.to_radians().sin_cos();
        for o in &mut list.objects {
            (o.x, o.y) = map.to_junction((o.x, o.y));
            (o.vx, o.vy) = map.vector_to_junction((o.vx, o.vy));
            o.heading = map.heading_to_junction(o.heading);
            if let [a, b, c2, d] = o.covariance[..] {
                // R Σ Rᵀ with R the map-to-junction rotation.
                let r = [[c, s], [-s, c]];
                let m = [[a, b], [c2, d]];
                let mut out = [0.0; 4];
                for i in 0..2 {
                    for j in 0..2 {
                        out[i * 2 + j] = (0..2)
                            .map(|k| (0..2).map(|l| r[i][k] * m[k][l] * r[j][l]).sum::<f64>())
                            .sum();
                    }
                }
                o.covariance = out.to_vec();
            }
        }
    }

    /// Checks every number and size against `limits`.
    pub fn validate(&self, limits: &FrameLimits) -> Result<(), FrameError> {
        let c = limits.max_coordinate;
        within(|| "timestamp_s".into(), self.timestamp_s, 0.0, 1e9)?;
        within(|| "ego.x".into(), self.ego.x, -c, c)?;
        within(|| "ego.y".into(), self.ego.y, -c, c)?;
        within(|| "ego.speed".into(), self.ego.speed, 0.0, limits.max_speed)?;
        finite(|| "ego.heading".into(), self.ego.heading)?;
        if let Some(list) = &self.objects {
            count("objects.objects", list.objects.len(), limits.max_objects)?;
            for (i, o) in list.objects.iter().enumerate() {
                let f = |name: &str| format!("objects.objects[{i}].{name}");
                within(|| f("x"), o.x, -c, c)?;
                within(|| f("y"), o.y, -c, c)?;
                let s = limits.max_speed;
                within(|| f("vx"), o.vx, -s, s)?;
                within(|| f("vy"), o.vy, -s, s)?;
                finite(|| f("heading"), o.heading)?;
                if !(o.covariance.is_empty() || o.covariance.len() == 4) {
                    return Err(FrameError::Invalid {
                        field: f("covariance"),
                        reason: format!("{} values; expected 4 (row-major 2x2) or none", {
                            o.covariance.len()
                        }),
                    });
                }
                for (j, v) in o.covariance.iter().enumerate() {
                    within(|| format!("{}[{j}]", f("covariance")), *v, -1e6, 1e6)?;
                }
                if o.covariance.len() == 4 && (o.covariance[0] < 0.0 || o.covariance[3] < 0.0) {
                    return Err(FrameError::Invalid {
                        field: f("covariance"),
                        reason: "a negative variance".into(),
                    });
                }
                if let Some(l) = o.length {
                    within(|| f("length"), l, 0.1, 30.0)?;
                }
                if let Some(w) = o.width {
                    within(|| f("width"), w, 0.1, 5.0)?;
                }
                if let Some(p) = o.existence_probability {
                    within(|| f("existence_probability"), p, 0.0, 1.0)?;
                }
            }
            for (name, list) in [
                ("objects.occluded_approaches", &list.occluded_approaches),
                ("objects.occluded_crosswalks", &list.occluded_crosswalks),
            ] {
                count(name, list.len(), 4)?;
            }
        }
        count("cameras", self.cameras.len(), limits.max_cameras)?;
        for (i, cam) in self.cameras.iter().enumerate() {
            cam.validate(i, limits)?;
        }
        let mut points = 0usize;
        for (i, batch) in self.lidar.iter().enumerate() {
            batch.validate(i)?;
            points += batch.point_count as usize;
        }
        count("lidar.point_count", points, limits.max_points)?;
        Ok(())
    }

    /// Whether it carries raw sensor data (camera boxes or lidar points).
    pub fn has_raw_sensors(&self) -> bool {
        !self.cameras.is_empty() || !self.lidar.is_empty()
    }
}

impl CameraFrame {
    fn validate(&self, i: usize, limits: &FrameLimits) -> Result<(), FrameError> {
        let f = |name: &str| format!("cameras[{i}].{name}");
        for (name, v) in [("width", self.width), ("height", self.height)] {
            within(|| f(name), v as f64, 1.0, 16_384.0)?;
        }
        if self.intrinsics.len() != 4 {
            return Err(FrameError::Invalid {
                field: f("intrinsics"),
                reason: format!("{} values; expected fx, fy, cx, cy", self.intrinsics.len()),
            });
        }
        if self.extrinsics.len() != 12 {
            return Err(FrameError::Invalid {
                field: f("extrinsics"),
                reason: format!("{} values; expected a row-major 3x4", self.extrinsics.len()),
            });
        }
        for (j, v) in self.intrinsics.iter().enumerate() {
            within(|| format!("{}[{j}]", f("intrinsics")), *v, -1e5, 1e5)?;
        }
        for k in 0..2 {
            within(
                || format!("{}[{k}]", f("intrinsics")),
                self.intrinsics[k],
                1e-3,
                1e5,
            )?;
        }
        for (j, v) in self.extrinsics.iter().enumerate() {
            within(
                || format!("{}[{j}]", f("extrinsics")),
                *v,
                -limits.max_coordinate,
                limits.max_coordinate,
            )?;
        }
        rig::check_rotation(&f("extrinsics"), &self.extrinsics)?;
        count(&f("boxes"), self.boxes.len(), limits.max_boxes)?;
        for (j, b) in self.boxes.iter().enumerate() {
            let g = |name: &str| format!("cameras[{i}].boxes[{j}].{name}");
            within(|| g("score"), b.score as f64, 0.0, 1.0)?;
            let (w, h) = (self.width as f64, self.height as f64);
            for (name, v, max) in [
                ("x_min", b.x_min, w),
                ("x_max", b.x_max, w),
                ("y_min", b.y_min, h),
                ("y_max", b.y_max, h),
            ] {
                within(|| g(name), v as f64, 0.0, max)?;
            }
            if b.x_min > b.x_max || b.y_min > b.y_max {
                return Err(FrameError::Invalid {
                    field: format!("cameras[{i}].boxes[{j}]"),
                    reason: "min edge beyond max edge".into(),
                });
            }
        }
        Ok(())
    }
}

impl LidarBatch {
    fn validate(&self, i: usize) -> Result<(), FrameError> {
        let f = |name: &str| format!("lidar[{i}].{name}");
        if self.point_step == 0 || self.point_step > 256 {
            return Err(FrameError::OutOfRange {
                field: f("point_step"),
                value: self.point_step as f64,
                min: 1.0,
                max: 256.0,
            });
        }
        for axis in ["x", "y", "z"] {
            let Some(field) = self.fields.iter().find(|p| p.name == axis) else {
                return Err(FrameError::Invalid {
                    field: f("fields"),
                    reason: format!("no field named {axis:?}"),
                });
            };
            if field.offset as u64 + 4 > self.point_step as u64 {
                return Err(FrameError::Invalid {
                    field: f("fields"),
                    reason: format!(
                        "field {axis:?} at offset {} does not fit a {}-byte point",
                        field.offset, self.point_step
                    ),
                });
            }
        }
        if !self.data.len().is_multiple_of(self.point_step as usize) {
            return Err(FrameError::Invalid {
                field: f("data"),
                reason: format!(
                    "{} bytes is not a multiple of the {}-byte point step",
                    self.data.len(),
                    self.point_step
                ),
            });
        }
        let expected = self.point_count as u64 * self.point_step as u64;
        if self.data.len() as u64 != expected {
            return Err(FrameError::Invalid {
                field: f("data"),
                reason: format!(
                    "{} bytes for {} points of {} bytes (expected {expected})",
                    self.data.len(),
                    self.point_count,
                    self.point_step
                ),
            });
        }
        Ok(())
    }
}

/// Base64 for byte fields in JSON (standard alphabet, with padding).
mod base64_bytes {
    use base64::Engine;
    use base64::engine::general_purpose::STANDARD;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&STANDARD.encode(bytes))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let text = String::deserialize(d)?;
        STANDARD.decode(text).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lidar(points: u32, step: u32, bytes: usize) -> LidarBatch {
        LidarBatch {
            sensor_id: "top".into(),
            fields: ["x", "y", "z"]
                .iter()
                .enumerate()
                .map(|(k, n)| PointField {
                    name: n.to_string(),
                    offset: 4 * k as u32,
                    datatype: PointFieldType::Float32,
                })
                .collect(),
            point_step: step,
            point_count: points,
            data: vec![0; bytes],
        }
    }

    #[test]
    fn errors_name_the_field() {
        let limits = FrameLimits::default();
        let mut f = Frame::default();
        assert!(f.validate(&limits).is_ok());
        f.ego.x = f64::NAN;
        assert_eq!(f.validate(&limits).unwrap_err().field(), "ego.x");
        f.ego.x = 0.0;
        f.objects = Some(ObjectList {
            objects: vec![TrackedObject {
                id: 1,
                class: ObjectClass::Car,
                x: 1.0,
                y: f64::INFINITY,
                vx: 0.0,
                vy: 0.0,
                heading: 0.0,
                covariance: vec![],
                turn_signal: TurnSignal::Off,
                length: None,
                width: None,
                existence_probability: None,
            }],
            ..ObjectList::default()
        });
        assert_eq!(
            f.validate(&limits).unwrap_err().field(),
            "objects.objects[0].y"
        );
        f.objects = None;
        f.lidar = vec![lidar(2, 12, 25)];
        let e = f.validate(&limits).unwrap_err();
        assert_eq!(e.field(), "lidar[0].data");
        assert!(e.to_string().contains("not a multiple"), "{e}");
        f.lidar = vec![lidar(200_000, 12, 2_400_000), lidar(200_000, 12, 2_400_000)];
        assert_eq!(
            f.validate(&limits).unwrap_err().field(),
            "lidar.point_count"
        );
    }

    #[test]
    fn base64_round_trips() {
        for n in 0..10 {
            let bytes: Vec<u8> = (0..n).map(|i| (i * 37 + 5) as u8).collect();
            let batch = LidarBatch {
                data: bytes.clone(),
                ..lidar(0, 12, 0)
            };
            let json = serde_json::to_string(&batch).unwrap();
            let back: LidarBatch = serde_json::from_str(&json).unwrap();
            assert_eq!(back.data, bytes);
        }
    }
}
