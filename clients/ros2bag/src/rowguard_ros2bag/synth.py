"""Writing a synthetic ROS 2 bag from a rowguard recording (`rowguard record`'s JSON
lines): the frames as an Autoware-like stack would have recorded them, in the map frame of
a junction file, for the tests and for trying the tool without a vehicle.

A bag carries less than a frame: Autoware's object messages have no turn signal, and no
message says which approaches could not be seen or how the road surface is. `bag_view`
is what of a frame survives the trip; a frame's camera boxes cannot be written at all.
"""
from __future__ import annotations

import base64
import math
import pathlib
from typing import Any, Iterable

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer

from .config import JunctionFile
from .mapping import LABELS
from .messages import ODOMETRY, POINT_CLOUD, PREDICTED_OBJECTS, TRACKED_OBJECTS, typestore
from rowguard_client.types import EgoState, Frame

#: The stamp of a bag's first frame: 2026-01-01T00:00:00Z (ROS time is Unix time).
EPOCH_NS = 1_767_225_600 * 1_000_000_000

#: Autoware's topics for the tracker's and the predictor's objects, and the ego.
TOPICS = {TRACKED_OBJECTS: "/perception/object_recognition/tracking/objects",
          PREDICTED_OBJECTS: "/perception/object_recognition/objects",
          ODOMETRY: "/localization/kinematic_state",
          POINT_CLOUD: "/sensing/lidar/concatenated/pointcloud"}


def bag_view(frame: Frame) -> Frame:
    """What of `frame` a bag carries: the ego, the objects without turn signals, the lidar;
    not the occluded approaches and crosswalks or the road surface."""
    out: dict[str, Any] = {"timestamp_s": frame["timestamp_s"], "ego": dict(frame["ego"])}
    if frame.get("lidar"):
        out["lidar"] = frame["lidar"]
    else:
        objects = (frame.get("objects") or {}).get("objects", [])
        out["objects"] = {"objects": [{k: v for k, v in o.items() if k != "turn_signal"}
                                      for o in objects]}
    return out  # type: ignore[return-value]


class MapFrame:
    """The junction frame placed in the map frame at a junction file's origin."""

    def __init__(self, origin: dict[str, float]):
        self.x, self.y = origin["x"], origin["y"]
        self.yaw = math.radians(origin.get("yaw_deg", 0.0))
        self.c, self.s = math.cos(self.yaw), math.sin(self.yaw)

    def point(self, x: float, y: float) -> tuple[float, float]:
        return self.x + self.c * x - self.s * y, self.y + self.s * x + self.c * y

    def covariance(self, m: list[float]) -> list[float]:
        """R Σ Rᵀ of a row-major 2×2."""
        r = [[self.c, -self.s], [self.s, self.c]]
        sigma = [[m[0], m[1]], [m[2], m[3]]]
        return [sum(r[i][k] * sigma[k][l] * r[j][l] for k in range(2) for l in range(2))
                for i in range(2) for j in range(2)]


class Messages:
    """Builds the ROS 2 messages of one bag."""

    def __init__(self, junction: JunctionFile):
        self.t = typestore().types
        self.map = MapFrame(junction.origin)
        body = junction.context.get("ego_vehicle") or {}
        # Where the odometry's base_link sits on the ego, from its body's centre.
        self.base_link = 0.0
        if body.get("reference") == "rear_axle":
            self.base_link = body.get("length", 4.5) / 2 - body.get("rear_overhang", 0.0)

    def header(self, stamp: int, frame_id: str) -> Any:
        t = self.t
        return t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9),
            frame_id=frame_id)

    def pose(self, x: float, y: float, heading: float, cov: list[float] | None = None) -> Any:
        t = self.t
        covariance = np.zeros(36)
        if cov:
            covariance[[0, 1, 6, 7]] = self.map.covariance(cov)
        h = heading + self.map.yaw
        return t["geometry_msgs/msg/PoseWithCovariance"](
            pose=t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(h / 2), w=math.cos(h / 2))),
            covariance=covariance)

    def twist(self, vx: float, vy: float) -> Any:
        t = self.t
        v3 = t["geometry_msgs/msg/Vector3"]
        return t["geometry_msgs/msg/TwistWithCovariance"](
            twist=t["geometry_msgs/msg/Twist"](linear=v3(x=vx, y=vy, z=0.0),
                                               angular=v3(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36))

    def odometry(self, stamp: int, ego: EgoState) -> Any:
        h = ego["heading"]
        x = ego["x"] - self.base_link * math.cos(h)
        y = ego["y"] - self.base_link * math.sin(h)
        return self.t[ODOMETRY](header=self.header(stamp, "map"), child_frame_id="base_link",
                                pose=self.pose(*self.map.point(x, y), h),
                                twist=self.twist(ego["speed"], 0.0))

    def object(self, msgtype: str, o: dict[str, Any]) -> Any:
        t = self.t
        v3 = t["geometry_msgs/msg/Vector3"]
        h = o.get("heading", 0.0)
        # The object's twist in its own frame, x along its heading.
        c, s = math.cos(h), math.sin(h)
        vx, vy = o.get("vx", 0.0), o.get("vy", 0.0)
        pose = self.pose(*self.map.point(o["x"], o["y"]), h, o.get("covariance") or None)
        twist = self.twist(c * vx + s * vy, -s * vx + c * vy)
        accel = t["geometry_msgs/msg/AccelWithCovariance"](
            accel=t["geometry_msgs/msg/Accel"](linear=v3(x=0.0, y=0.0, z=0.0),
                                               angular=v3(x=0.0, y=0.0, z=0.0)),
            covariance=np.zeros(36))
        uuid = t["unique_identifier_msgs/msg/UUID"](uuid=np.frombuffer(
            int(o["id"]).to_bytes(8, "big") + b"rowguard", dtype=np.uint8))
        shape = t["autoware_perception_msgs/msg/Shape"](
            type=0, footprint=t["geometry_msgs/msg/Polygon"](points=[]),
            # A size the recording leaves to the class default goes as 0, which the mapping
            # reads back as left out (docs/ROS2.md): the service fills in its own default.
            dimensions=v3(x=o.get("length", 0.0), y=o.get("width", 0.0), z=1.5))
        classes = [t["autoware_perception_msgs/msg/ObjectClassification"](
            label=LABELS.get(o["class"], 0), probability=1.0)]
        if msgtype == TRACKED_OBJECTS:
            k = t["autoware_perception_msgs/msg/TrackedObjectKinematics"](
                pose_with_covariance=pose, orientation_availability=2,
                twist_with_covariance=twist, acceleration_with_covariance=accel,
                is_stationary=math.hypot(vx, vy) < 0.1)
            kind = "TrackedObject"
        else:
            k = t["autoware_perception_msgs/msg/PredictedObjectKinematics"](
                initial_pose_with_covariance=pose, initial_twist_with_covariance=twist,
                initial_acceleration_with_covariance=accel, predicted_paths=[])
            kind = "PredictedObject"
        return t[f"autoware_perception_msgs/msg/{kind}"](
            object_id=uuid, existence_probability=o.get("existence_probability", 1.0),
            classification=classes, kinematics=k, shape=shape)

    def objects(self, msgtype: str, stamp: int, frame: Frame) -> Any:
        listed = (frame.get("objects") or {}).get("objects", [])
        return self.t[msgtype](header=self.header(stamp, "map"),
                               objects=[self.object(msgtype, dict(o)) for o in listed])

    def cloud(self, stamp: int, batch: dict[str, Any]) -> Any:
        t = self.t
        data = batch["data"]
        raw = base64.b64decode(data) if isinstance(data, str) else bytes(data)
        n, step = int(batch["point_count"]), int(batch["point_step"])
        return t[POINT_CLOUD](
            header=self.header(stamp, "base_link"), height=1, width=n,
            fields=[t["sensor_msgs/msg/PointField"](name=f["name"], offset=int(f["offset"]),
                                                    datatype=7, count=1)
                    for f in batch["fields"]],
            is_bigendian=False, point_step=step, row_step=n * step,
            data=np.frombuffer(raw, dtype=np.uint8), is_dense=False)


def write_bag(path: pathlib.Path, frames: Iterable[Frame], junction: JunctionFile, *,
              objects_type: str = TRACKED_OBJECTS, storage: str = "mcap") -> int:
    """Writes `frames` (junction frame, ego at its body's centre) as a bag at `path` (a new
    folder); returns the frames written."""
    store = typestore()
    build = Messages(junction)
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    written = 0
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns: dict[str, Any] = {}

        def put(msgtype: str, stamp: int, msg: Any) -> None:
            if msgtype not in conns:
                conns[msgtype] = w.add_connection(TOPICS[msgtype], msgtype, typestore=store)
            w.write(conns[msgtype], stamp, store.serialize_cdr(msg, msgtype))

        for frame in frames:
            if frame.get("cameras"):
                raise ValueError(f"frame at {frame['timestamp_s']} s: camera boxes have no "
                                 "ROS 2 message here; record the objects path")
            stamp = EPOCH_NS + round(frame["timestamp_s"] * 1e9)
            put(ODOMETRY, stamp, build.odometry(stamp, frame["ego"]))
            for batch in frame.get("lidar") or []:
                put(POINT_CLOUD, stamp, build.cloud(stamp, dict(batch)))
            put(objects_type, stamp, build.objects(objects_type, stamp, frame))
            written += 1
    return written
