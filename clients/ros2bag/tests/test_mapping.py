"""The mapping of single messages, and what the tool refuses: each refusal names the
message and the field (docs/ROS2.md)."""
from __future__ import annotations

import base64
import json
import math
import pathlib
import struct
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Writer

from conftest import RECORDING, rowguard
from rowguard_client import GrpcClient, read_recording
from rowguard_ros2bag import (BagError, ConfigError, MappingError, parse, play, read_frames,
                              write_bag)
from rowguard_ros2bag import mapping
from rowguard_ros2bag.messages import ODOMETRY, TRACKED_OBJECTS, typestore
from rowguard_ros2bag.synth import TOPICS, Messages

CONTEXT = {"control": "all_way_stop", "ego_approach": "south", "ego_route": "straight"}
JUNCTION = parse({"origin": {"x": 100.0, "y": 200.0, "yaw_deg": 30.0}, "context": CONTEXT})
CAR = {"id": 7, "class": "vehicle", "x": -1.75, "y": 30.0, "vx": 0.0, "vy": -8.0,
       "heading": -math.pi / 2, "covariance": [0.04, 0.0, 0.0, 1.0], "length": 4.6,
       "width": 1.9}


def tracked(o: dict[str, Any] = CAR) -> Any:
    return Messages(JUNCTION).object(TRACKED_OBJECTS, dict(o))


def test_an_object_keeps_its_id_class_body_and_velocity_in_the_map_frame() -> None:
    got = mapping.tracked_object(tracked(), "test")
    assert got["id"] == 7 and got["class"] == "car"
    assert (got["length"], got["width"]) == (4.6, 1.9)
    # An object the recording gives no size is written with zero dimensions, read back as
    # none given: the service applies its class default.
    unsized = mapping.tracked_object(
        tracked({k: v for k, v in CAR.items() if k not in ("length", "width")}), "test")
    assert "length" not in unsized and "width" not in unsized
    # The map is the junction turned 30 degrees: the velocity turns with it.
    yaw = math.radians(30.0)
    want = (8.0 * math.sin(yaw), -8.0 * math.cos(yaw))
    assert (got["vx"], got["vy"]) == pytest.approx(want, abs=1e-9)
    assert got["heading"] == pytest.approx(-math.pi / 2 + yaw)
    # A covariance the map turns: still symmetric, same trace.
    c = got["covariance"]
    assert c[1] == pytest.approx(c[2]) and c[0] + c[3] == pytest.approx(1.04)


def test_the_most_probable_class_wins_and_unknown_labels_stay_road_users() -> None:
    o = tracked()
    cls = typestore().types["autoware_perception_msgs/msg/ObjectClassification"]
    o.classification = [cls(label=1, probability=0.3), cls(label=7, probability=0.6)]
    assert mapping.tracked_object(o, "t")["class"] == "pedestrian"
    o.classification = [cls(label=4, probability=1.0)]
    assert mapping.tracked_object(o, "t")["class"] == "truck"
    o.classification = [cls(label=10, probability=1.0)]
    assert mapping.tracked_object(o, "t")["class"] == "unknown"
    o.classification = []
    assert mapping.tracked_object(o, "t")["class"] == "unknown"


def test_an_unfilled_covariance_and_size_are_unknown_not_exact() -> None:
    o = tracked({**CAR, "covariance": []})
    o.shape.dimensions.x = o.shape.dimensions.y = 0.0
    got = mapping.tracked_object(o, "t")
    assert "covariance" not in got and "length" not in got and "width" not in got


def test_a_non_finite_number_is_refused_naming_the_message_and_field() -> None:
    o = tracked()
    o.kinematics.pose_with_covariance.pose.position.x = math.nan
    with pytest.raises(MappingError, match=r"objects at 5 ns: object 0000000000000007726f77677561726"
                                           r"4: kinematics.pose.position.x is nan"):
        mapping.tracked_object(o, "objects at 5 ns")
    o = tracked()
    o.existence_probability = 1.5
    with pytest.raises(MappingError, match="existence_probability is 1.5, not in"):
        mapping.tracked_object(o, "t")
    odo = Messages(JUNCTION).odometry(0, {"x": 0, "y": 0, "speed": math.inf, "heading": 0})
    with pytest.raises(MappingError, match="twist.twist.linear.x is inf"):
        mapping.ego_state(odo, "odometry")


def cloud(fields: list[tuple[str, int, int]], points: list[bytes], *, row_pad: int = 0,
          height: int = 1, bigendian: bool = False) -> Any:
    t = typestore().types
    step = len(points[0])
    width = len(points) // height
    rows = [b"".join(points[r * width:(r + 1) * width]) + b"\0" * row_pad for r in range(height)]
    return t["sensor_msgs/msg/PointCloud2"](
        header=Messages(JUNCTION).header(0, "base_link"), height=height, width=width,
        fields=[t["sensor_msgs/msg/PointField"](name=n, offset=o, datatype=d, count=1)
                for n, o, d in fields],
        is_bigendian=bigendian, point_step=step, row_step=width * step + row_pad,
        data=np.frombuffer(b"".join(rows), dtype=np.uint8), is_dense=True)


def test_a_point_cloud_keeps_its_float_fields_and_drops_row_padding() -> None:
    xyz_i = [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("ring", 12, 4)]
    pts = [struct.pack("<fffH2x", i, -i, 0.5, i) for i in range(4)]
    got = mapping.lidar_batch(cloud(xyz_i, pts, row_pad=3, height=2), "cloud")
    assert [f["name"] for f in got["fields"]] == ["x", "y", "z"]
    assert got["point_count"] == 4 and got["point_step"] == 16
    assert base64.b64decode(got["data"]) == b"".join(pts)
    with pytest.raises(MappingError, match="big-endian"):
        mapping.lidar_batch(cloud(xyz_i, pts, bigendian=True), "cloud")
    with pytest.raises(MappingError, match="fields z are not FLOAT32"):
        mapping.lidar_batch(cloud([("x", 0, 7), ("y", 4, 7), ("z", 8, 8)], pts), "cloud")


def test_the_junction_file_names_what_is_wrong() -> None:
    with pytest.raises(ConfigError, match="unknown key 'orign'"):
        parse({"orign": {}, "context": CONTEXT})
    with pytest.raises(ConfigError, match=r"origin.yaw_deg: nan is not a finite number"):
        parse({"origin": {"x": 0, "y": 0, "yaw_deg": math.nan}, "context": CONTEXT})
    with pytest.raises(ConfigError, match="max_ego_gap_s"):
        parse({"origin": {"x": 0, "y": 0}, "context": CONTEXT, "max_ego_gap_s": -1})
    request = parse({"origin": {"x": 1, "y": 2, "yaw_deg": 3}, "context": CONTEXT}).session_request()
    assert request["context"]["junction"]["map_frame"] == {"x": 1.0, "y": 2.0, "yaw_deg": 3.0}


def write(path: pathlib.Path, messages: list[tuple[str, str, int, Any]]) -> None:
    store = typestore()
    with Writer(path, version=9) as w:
        conns: dict[str, Any] = {}
        for topic, msgtype, stamp, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=store)
            w.write(conns[topic], stamp, store.serialize_cdr(msg, msgtype))


def test_a_bag_without_what_a_frame_needs_is_refused_by_name(tmp_path: pathlib.Path) -> None:
    m = Messages(JUNCTION)
    ego = {"x": 1.75, "y": -30.0, "speed": 5.0, "heading": math.pi / 2}
    frame = {"timestamp_s": 0.0, "ego": ego, "objects": {"objects": [CAR]}}
    objs = m.objects(TRACKED_OBJECTS, 10**9, frame)  # type: ignore[arg-type]
    write(tmp_path / "no-ego", [("/objects", TRACKED_OBJECTS, 10**9, objs)])
    with pytest.raises(BagError, match="the ego: 0 topics of type nav_msgs/msg/Odometry"):
        read_frames(tmp_path / "no-ego", JUNCTION)
    write(tmp_path / "two", [("/a", TRACKED_OBJECTS, 10**9, objs),
                             ("/b", TRACKED_OBJECTS, 10**9, objs),
                             ("/odom", ODOMETRY, 10**9, m.odometry(10**9, ego))])
    with pytest.raises(BagError, match=r"2 topics .* \(/a, /b\); name one"):
        read_frames(tmp_path / "two", JUNCTION)
    # Odometry 0.5 s away from the objects: that frame is skipped and counted.
    write(tmp_path / "late", [("/odom", ODOMETRY, 10**9, m.odometry(10**9, ego)),
                              ("/a", TRACKED_OBJECTS, 10**9, objs),
                              ("/a", TRACKED_OBJECTS, 15 * 10**8,
                               m.objects(TRACKED_OBJECTS, 15 * 10**8, frame))])  # type: ignore
    read = read_frames(tmp_path / "late", JUNCTION)
    assert len(read.frames) == 1 and read.skipped == {"no odometry within max_ego_gap_s": 1}
    with pytest.raises(BagError, match="not a readable ROS 2 bag"):
        read_frames(tmp_path / "nothing-here", JUNCTION)


def test_a_point_cloud_bag_is_fused_by_the_service(grpc_target: str,
                                                   tmp_path: pathlib.Path) -> None:
    rowguard("record", "--perception", "sensors", "--out", str(tmp_path / "sensors.jsonl"))
    request, frames = read_recording(tmp_path / "sensors.jsonl")
    lidar_only = [{"timestamp_s": f["timestamp_s"], "ego": f["ego"], "lidar": f["lidar"]}
                  for f in frames]
    junction = parse({"origin": {"x": 0.0, "y": 0.0}, "context": request["context"]})
    write_bag(tmp_path / "bag", lidar_only, junction)  # type: ignore[arg-type]
    read = read_frames(tmp_path / "bag", junction, use_pointcloud=True)
    assert read.pointcloud_topic == TOPICS["sensor_msgs/msg/PointCloud2"]
    assert all("lidar" in f.frame and "objects" not in f.frame for f in read.frames)
    assert base64.b64decode(read.frames[0].frame["lidar"][0]["data"]) == \
        base64.b64decode(frames[0]["lidar"][0]["data"])
    with GrpcClient(grpc_target) as client:
        played = play(client, read, junction.session_request())
    assert len(played.decisions) == len(frames)
    # The fused tracks reach the belief: some decision names a road user's intent.
    assert any(d.intents for d in played.decisions)


def test_the_command_line_synthesises_and_plays_a_bag(grpc_target: str,
                                                      tmp_path: pathlib.Path) -> None:
    junction = tmp_path / "junction.yaml"
    junction.write_text("origin: {x: 500.0, y: -20.0, yaw_deg: -90.0}\n"
                        "context: {control: all_way_stop, ego_approach: south, "
                        "ego_route: straight}\nsettings: {deadline_ms: 1000}\n")
    tool = [sys.executable, "-m", "rowguard_ros2bag"]

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*tool, *args], capture_output=True, text=True, timeout=300)
    made = run("synth", str(RECORDING), "--junction", str(junction), "--out",
               str(tmp_path / "bag"), "--storage", "sqlite3", "--objects", "predicted")
    assert made.returncode == 0, made.stderr
    played = run("play", str(tmp_path / "bag"), "--junction", str(junction), "--target",
                 grpc_target, "--out", str(tmp_path / "out"))
    assert played.returncode == 0, played.stderr
    summary = json.loads(played.stdout)
    assert summary["frames"] == 16 and summary["objects_type"].endswith("PredictedObjects")
    assert sum(summary["actions"].values()) == 16
    assert (tmp_path / "out" / "decisions.csv").read_text().count("\n") == 17
    junction.write_text("origin: {x: 0, y: 0}\ncontext: {control: all_way_stop}\ntopic: {}\n")
    refused = run("play", str(tmp_path / "bag"), "--junction", str(junction), "--out",
                  str(tmp_path / "out2"))
    assert refused.returncode == 2 and "unknown key 'topic'" in refused.stderr
    assert not (tmp_path / "out2").exists()
