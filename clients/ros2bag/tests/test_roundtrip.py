"""The bag round trip: a recorded scenario written as an Autoware-like ROS 2 bag (map
frame, rear-axle odometry, objects with their twist in their own frame), read back, played
through a real server over gRPC, gives the decisions of the in-process run
(`rowguard decide`) of the same frames."""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import pathlib
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from conftest import RECORDING, rowguard
from rowguard_client import Decision, GrpcClient, read_recording
from rowguard_client.types import Frame
from rowguard_ros2bag import bag_view, parse, play, read_frames, write_bag, write_csv, write_mcap
from rowguard_ros2bag.messages import PREDICTED_OBJECTS, TRACKED_OBJECTS
from rowguard_ros2bag.synth import MapFrame

#: A UTM-like origin with the junction turned 12 degrees in the map.
ORIGIN = {"x": 651234.5, "y": 5412345.25, "yaw_deg": 12.0}
#: The default car (the recording's ego), reported at its rear axle as base_link is.
EGO = {"length": 4.5, "width": 1.8, "reference": "rear_axle", "rear_overhang": 1.0}


def scenario() -> tuple[dict[str, Any], list[Frame]]:
    """The recorded scenario's request (a deadline no machine misses) and its frames as a
    bag can carry them."""
    request, frames = read_recording(RECORDING)
    request = dict(request)
    request["settings"] = dict(request.get("settings") or {}, deadline_ms=1000.0,
                               backlog="queue")
    return request, [bag_view(f) for f in frames]


def in_process(tmp: pathlib.Path, request: dict[str, Any], frames: list[Frame]) -> list[Decision]:
    """The in-process run of `frames` (`rowguard decide`, no server)."""
    src = tmp / "reference.jsonl"
    src.write_text("\n".join(json.dumps(x) for x in [request, *frames]) + "\n")
    rowguard("decide", str(src), "--out", str(tmp / "reference-decisions.jsonl"))
    lines = (tmp / "reference-decisions.jsonl").read_text().splitlines()
    return [Decision.from_json(json.loads(line)) for line in lines]


def comparable(d: Decision) -> Decision:
    """A decision less its wall-clock timings and its explanation's time gap."""
    e = d.explanation
    return dataclasses.replace(
        d, timings=None, explanation=e and dataclasses.replace(e, time_gap_s=None))


def junction_file(request: dict[str, Any]) -> Any:
    context = dict(request["context"], ego_vehicle=EGO)
    return parse({"origin": ORIGIN, "context": context, "planner": request["planner"],
                  "settings": request["settings"]})


def to_junction(x: float, y: float) -> tuple[float, float]:
    """A map-frame point in the junction frame (the inverse of the bag's placement)."""
    m = MapFrame(ORIGIN)
    dx, dy = x - m.x, y - m.y
    return m.c * dx + m.s * dy, -m.s * dx + m.c * dy


@pytest.mark.parametrize("storage,objects", [("mcap", TRACKED_OBJECTS),
                                             ("sqlite3", PREDICTED_OBJECTS)])
def test_a_bag_gives_the_decisions_of_the_in_process_run(
        grpc_target: str, tmp_path: pathlib.Path, storage: str, objects: str) -> None:
    request, frames = scenario()
    expected = in_process(tmp_path, request, frames)
    junction = junction_file(request)
    bag = tmp_path / "bag"
    assert write_bag(bag, frames, junction, objects_type=objects, storage=storage) == len(frames)
    assert list(bag.glob("*.mcap" if storage == "mcap" else "*.db3")), "the storage asked for"

    read = read_frames(bag, junction)
    assert read.objects_type == objects and not read.skipped
    assert len(read.frames) == len(frames)
    # The frames come back: times from the first stamp, the ego (at its rear axle) and the
    # objects in the map frame, each object's twist turned out of its own frame.
    m = MapFrame(ORIGIN)
    for got, want in zip(read.frames, frames):
        f = got.frame
        assert f["timestamp_s"] == pytest.approx(want["timestamp_s"], abs=1e-9)
        ego, sent_ego = f["ego"], want["ego"]
        assert ego["heading"] == pytest.approx(sent_ego["heading"] + m.yaw, abs=1e-9)
        axle = EGO["length"] / 2 - EGO["rear_overhang"]
        centre = to_junction(ego["x"] + axle * math.cos(ego["heading"]),
                             ego["y"] + axle * math.sin(ego["heading"]))
        assert centre == pytest.approx((sent_ego["x"], sent_ego["y"]), abs=1e-6)
        assert ego["speed"] == pytest.approx(sent_ego["speed"], abs=1e-9)
        sent = want.get("objects", {}).get("objects", [])
        assert [o["id"] for o in f["objects"]["objects"]] == [o["id"] for o in sent]
        for o, s in zip(f["objects"]["objects"], sent):
            assert to_junction(o["x"], o["y"]) == pytest.approx((s["x"], s["y"]), abs=1e-6)
            velocity = (m.c * o["vx"] + m.s * o["vy"], -m.s * o["vx"] + m.c * o["vy"])
            assert velocity == pytest.approx((s["vx"], s["vy"]), abs=1e-9)
            assert o["heading"] == pytest.approx(s["heading"] + m.yaw, abs=1e-9)
            assert o["class"] == {"vehicle": "car"}.get(s["class"], s["class"])

    with GrpcClient(grpc_target) as client:
        played = play(client, read, junction.session_request())
    got = played.decisions
    # Field for field the in-process decisions, timings aside; the time gap, computed from
    # positions that went through the map frame and back, to within 1e-6 s.
    assert len(got) == len(expected)
    for g, e in zip(got, expected):
        assert comparable(g) == comparable(e), g.frame_index
        assert g.explanation is not None and e.explanation is not None
        gaps = (g.explanation.time_gap_s, e.explanation.time_gap_s)
        assert (gaps[0] is None) == (gaps[1] is None), g.frame_index
        if gaps[0] is not None and gaps[1] is not None:
            assert gaps[0] == pytest.approx(gaps[1], abs=1e-6), g.frame_index
    # The scenario is not trivial: the decisions change and name road users.
    assert len({d.action for d in got}) > 1
    assert any(d.explanation and d.explanation.track_id is not None for d in got)

    write_csv(tmp_path / "decisions.csv", played)
    write_mcap(tmp_path / "decisions.mcap", played)
    with open(tmp_path / "decisions.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["action"] for r in rows] == [d.action for d in got]
    named = [r for r in rows if r["track_id"]]
    assert named and all(r["uuid"].startswith(f"{int(r['track_id']):016x}") for r in named)
    with open(tmp_path / "decisions.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        by_topic: dict[str, list[Any]] = {}
        for _, channel, message, proto in reader.iter_decoded_messages():
            by_topic.setdefault(channel.topic, []).append((message.log_time, proto))
    assert len(by_topic["/rowguard/request"]) == 1
    assert [p.action for _, p in by_topic["/rowguard/decision"]] == \
        [{"STOP": 1, "YIELD": 2, "GO": 3}[d.action] for d in got]
    assert [t for t, _ in by_topic["/rowguard/frame"]] == [f.stamp_ns for f in read.frames]
