"""ROS 2 messages to rowguard frames, field by field as docs/ROS2.md lists them.

Every function reads one decoded message (a `rosbags` dataclass) and returns the JSON
shape of the REST API (`rowguard_client.types`). Poses stay in the map frame: the session's
context carries the junction's origin there (`map_frame`), and the service brings them into
the junction frame. A number that is not finite is refused here, naming the message and
the field, rather than sent.
"""
from __future__ import annotations

import base64
import math
from typing import Any

from rowguard_client.types import Frame, TrackedObject


class MappingError(ValueError):
    """A message that cannot become part of a frame: names the topic, the stamp and the
    field."""


#: Autoware's `ObjectClassification.label` to rowguard's class. A trailer is drawn by a
#: truck; what rowguard has no class for (an animal, a hazard, something drivable over or
#: under) is `unknown`, which perception counts as a vehicle on the lanes and a person on
#: the crosswalks: the cautious reading (docs/ROS2.md).
AUTOWARE_CLASSES = {0: "unknown", 1: "car", 2: "truck", 3: "bus", 4: "truck",
                    5: "motorcycle", 6: "bicycle", 7: "pedestrian", 8: "unknown",
                    9: "unknown", 10: "unknown", 11: "unknown"}

#: rowguard's class to Autoware's label (the synthetic bags of the tests).
LABELS = {"unknown": 0, "car": 1, "vehicle": 1, "truck": 2, "bus": 3, "motorcycle": 5,
          "bicycle": 6, "cyclist": 6, "pedestrian": 7}

#: `sensor_msgs/PointField` FLOAT32.
FLOAT32 = 7

#: `TrackedObjectKinematics.orientation_availability`: UNAVAILABLE.
ORIENTATION_UNAVAILABLE = 0


def stamp_ns(header: Any) -> int:
    """A `std_msgs/Header`'s stamp in nanoseconds."""
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def yaw(q: Any) -> float:
    """The rotation about z of a `geometry_msgs/Quaternion`, radians counter-clockwise."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def track_id(uuid: Any) -> int:
    """A `unique_identifier_msgs/UUID` as rowguard's 64-bit track id: its first eight bytes,
    big-endian (the CSV keeps the whole UUID beside it)."""
    return int.from_bytes(bytes(uuid.uuid[:8]), "big")


def uuid_hex(uuid: Any) -> str:
    """A UUID's 16 bytes as 32 hex digits."""
    return bytes(uuid.uuid).hex()


class Checked:
    """Reads numbers out of one message, refusing the first that is not finite."""

    def __init__(self, where: str):
        self.where = where

    def __call__(self, field: str, value: float) -> float:
        v = float(value)
        if not math.isfinite(v):
            raise MappingError(f"{self.where}: {field} is {v}, not a finite number")
        return v


def ego_state(odometry: Any, where: str) -> dict[str, float]:
    """A `nav_msgs/Odometry` as the frame's ego: position and heading of its pose (the map
    frame, `base_link`), speed the norm of its twist's linear part (the child frame's)."""
    n = Checked(where)
    p, t = odometry.pose.pose, odometry.twist.twist.linear
    return {"x": n("pose.pose.position.x", p.position.x),
            "y": n("pose.pose.position.y", p.position.y),
            "speed": math.hypot(n("twist.twist.linear.x", t.x), n("twist.twist.linear.y", t.y)),
            "heading": n("pose.pose.orientation", yaw(p.orientation))}


def body_size(shape: Any, n: Checked) -> tuple[float | None, float | None]:
    """Length and width of an Autoware `Shape`: a box's x and y dimensions, a cylinder's
    diameter both ways, a polygon's extent along the object's axes; 0 is unknown (None:
    the class's default size)."""
    if shape.type == 2 and len(shape.footprint.points) >= 3:
        xs = [n("shape.footprint.points[].x", p.x) for p in shape.footprint.points]
        ys = [n("shape.footprint.points[].y", p.y) for p in shape.footprint.points]
        length, width = max(xs) - min(xs), max(ys) - min(ys)
    else:
        length = n("shape.dimensions.x", shape.dimensions.x)
        width = length if shape.type == 1 else n("shape.dimensions.y", shape.dimensions.y)
    return (length if length > 0 else None), (width if width > 0 else None)


def object_class(classification: list[Any]) -> str:
    """The most probable of an object's classifications (the first of equals); none:
    `unknown`."""
    if not classification:
        return "unknown"
    best = max(classification, key=lambda c: float(c.probability))
    return AUTOWARE_CLASSES.get(int(best.label), "unknown")


def tracked_object(o: Any, where: str) -> TrackedObject:
    """One Autoware `TrackedObject` or `PredictedObject` as a rowguard object."""
    n = Checked(f"{where}: object {uuid_hex(o.object_id)}")
    k = o.kinematics
    # A TrackedObject's kinematics name their fields plainly, a PredictedObject's `initial_`.
    pose_cov = getattr(k, "pose_with_covariance", None) or k.initial_pose_with_covariance
    twist = (getattr(k, "twist_with_covariance", None) or k.initial_twist_with_covariance).twist
    pose = pose_cov.pose
    heading = n("kinematics.pose.orientation", yaw(pose.orientation))
    # Autoware gives an object's twist in its own frame (x along its heading).
    lx, ly = n("kinematics.twist.linear.x", twist.linear.x), \
        n("kinematics.twist.linear.y", twist.linear.y)
    c, s = math.cos(heading), math.sin(heading)
    out: TrackedObject = {
        "id": track_id(o.object_id),
        "class": object_class(list(o.classification)),
        "x": n("kinematics.pose.position.x", pose.position.x),
        "y": n("kinematics.pose.position.y", pose.position.y),
        "vx": c * lx - s * ly,
        "vy": s * lx + c * ly,
        "heading": heading,
    }
    cov = [n(f"kinematics.pose.covariance[{i}]", pose_cov.covariance[i]) for i in (0, 1, 6, 7)]
    # An all-zero covariance is what a stack that does not fill it sends: unknown, not exact.
    if any(cov):
        out["covariance"] = cov
    length, width = body_size(o.shape, n)
    if length is not None:
        out["length"] = length
    if width is not None:
        out["width"] = width
    p = n("existence_probability", o.existence_probability)
    if not 0.0 <= p <= 1.0:
        raise MappingError(f"{n.where}: existence_probability is {p}, not in [0, 1]")
    out["existence_probability"] = p
    return out


def lidar_batch(cloud: Any, where: str) -> dict[str, Any]:
    """A `sensor_msgs/PointCloud2` as a lidar batch: its FLOAT32 fields, its points packed
    row after row (row padding dropped). It must be little-endian with FLOAT32 x, y, z."""
    if cloud.is_bigendian:
        raise MappingError(f"{where}: a big-endian point cloud (rowguard reads little-endian)")
    fields = [f for f in cloud.fields if int(f.datatype) == FLOAT32 and int(f.count) == 1]
    names = {f.name for f in fields}
    missing = [a for a in ("x", "y", "z") if a not in names]
    if missing:
        raise MappingError(f"{where}: fields {', '.join(missing)} are not FLOAT32 (or absent)")
    step, width, height = int(cloud.point_step), int(cloud.width), int(cloud.height)
    data = bytes(cloud.data)
    row = width * step
    if int(cloud.row_step) < row or len(data) < int(cloud.row_step) * (height - 1) + row:
        raise MappingError(f"{where}: data holds {len(data)} bytes, fewer than its "
                           f"{height} rows of {width} points of {step} bytes")
    packed = b"".join(data[r * int(cloud.row_step):r * int(cloud.row_step) + row]
                      for r in range(height))
    return {"sensor_id": cloud.header.frame_id or "lidar",
            "fields": [{"name": f.name, "offset": int(f.offset), "datatype": "float32"}
                       for f in fields],
            "point_step": step, "point_count": width * height,
            "data": base64.b64encode(packed).decode()}


def frame(timestamp_s: float, ego: dict[str, float], objects: list[TrackedObject] | None,
          lidar: dict[str, Any] | None = None) -> Frame:
    """One frame: the ego, and either the object list or the lidar batch (a frame with raw
    sensors is fused by the service, which then ignores an object list)."""
    out: dict[str, Any] = {"timestamp_s": timestamp_s, "ego": ego}
    if lidar is not None:
        out["lidar"] = [lidar]
    else:
        out["objects"] = {"objects": objects or []}
    return out  # type: ignore[return-value]
