"""A sensor frame (camera boxes and lidar batches, no object list) reaches the server whole
over gRPC: the server decides on it as it does over REST, the decisions depend on the
sensor data, and the lidar points themselves are decoded there (the points it drops as NaN
are counted in its metrics, one for one)."""
from __future__ import annotations

import base64
import copy
import math
import pathlib
import struct
import subprocess
import urllib.request
from typing import Any

import pytest

from conftest import BINARY
from rowguard_client import GrpcClient, RestClient, read_recording
from test_client import without_timings


@pytest.fixture(scope="module")
def sensor_recording(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """Scenario 0 of paper60 recorded with camera boxes and lidar batches."""
    path = tmp_path_factory.mktemp("rec") / "sensors.jsonl"
    subprocess.run([BINARY, "record", "--perception", "sensors", "--out", str(path)],
                   check=True, capture_output=True)
    return path


def dropped_points(base: str) -> float:
    with urllib.request.urlopen(base + "/metrics") as r:
        for line in r.read().decode().splitlines():
            if line.startswith("rowguard_lidar_points_dropped_total "):
                return float(line.split()[1])
    raise AssertionError("rowguard_lidar_points_dropped_total is not in /metrics")


def test_a_sensor_frame_round_trips_over_grpc(server: tuple[str, str],
                                              sensor_recording: pathlib.Path) -> None:
    request, frames = read_recording(sensor_recording)
    frames = frames[:6]
    assert all(f.get("objects") is None and f["lidar"] and f["cameras"] for f in frames)
    assert frames[0]["road_surface"] == "dry"
    with GrpcClient(server[0]) as g, RestClient(server[1]) as r:
        a, b = g.create_session(request), r.create_session(request)
        by_grpc = [g.decide(a.session_id, f) for f in frames]
        by_rest = [r.decide(b.session_id, f) for f in frames]
        assert [without_timings(d) for d in by_grpc] == [without_timings(d) for d in by_rest]
        assert not any(d.degraded for d in by_grpc), "a sensor frame is not a dropout"
        # The same frames without their sensors: a different belief.
        blind = g.create_session(request)
        stripped: list[Any] = [dict(f, cameras=[], lidar=[]) for f in frames]
        by_blind = [g.decide(blind.session_id, f) for f in stripped]
        assert [d.intents for d in by_blind] != [d.intents for d in by_grpc]

        # Five NaN points added to the first batch: the server decodes them and drops them.
        nan_frame: Any = copy.deepcopy(frames[0])
        batch = nan_frame["lidar"][0]
        data = base64.b64decode(batch["data"])
        assert len(data) == batch["point_count"] * batch["point_step"] == batch["point_count"] * 16
        batch["data"] = data + struct.pack("<4f", *[math.nan] * 4) * 5
        batch["point_count"] += 5
        before = dropped_points(server[1])
        fresh = g.create_session(request)
        g.decide(fresh.session_id, nan_frame)
        assert dropped_points(server[1]) - before == 5
        for s in (a.session_id, blind.session_id, fresh.session_id):
            g.close_session(s)
        r.close_session(b.session_id)
