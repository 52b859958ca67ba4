"""Driving a session over gRPC with a bag's frames, and writing what it answered: a CSV of
the decisions and an MCAP of what was sent and answered (docs/ROS2.md "Outputs")."""
from __future__ import annotations

import csv
import pathlib
from dataclasses import dataclass

from mcap_protobuf.writer import Writer

from rowguard_client import GrpcClient, create_to_proto, frame_to_proto, pb
from rowguard_client.grpc_client import decision_from_proto
from rowguard_client.types import Decision, SessionRequest

from .bag import BagFrames

#: The MCAP's topics: the session request, each frame sent, each decision received.
REQUEST_TOPIC = "/rowguard/request"
FRAME_TOPIC = "/rowguard/frame"
DECISION_TOPIC = "/rowguard/decision"

CSV_COLUMNS = ["frame_index", "stamp_ns", "timestamp_s", "action", "confidence", "rule",
               "track_id", "uuid", "approach", "time_gap_s", "degraded", "safety_override",
               "frames_skipped", "reason"]


@dataclass
class Played:
    """A session driven with a bag's frames."""
    session_id: str
    request: SessionRequest
    frames: BagFrames
    messages: list[pb.Decision]
    decisions: list[Decision]


def play(client: GrpcClient, frames: BagFrames, request: SessionRequest) -> Played:
    """Opens a session with `request`, decides every frame in order (unary `Decide`: one
    answer per frame, none skipped), closes it."""
    session = client.create_session(request)
    messages = [client.decide_message(session.session_id, f.frame) for f in frames.frames]
    client.close_session(session.session_id)
    return Played(session.session_id, request, frames, messages,
                  [decision_from_proto(m) for m in messages])


def write_csv(path: pathlib.Path, played: Played) -> None:
    """One row per decision, with the bag stamp of its frame and the whole UUID of the
    road user its explanation names."""
    with open(path, "w", newline="") as f:
        out = csv.writer(f)
        out.writerow(CSV_COLUMNS)
        for src, d in zip(played.frames.frames, played.decisions):
            e = d.explanation
            track = e.track_id if e else None
            out.writerow([
                d.frame_index, src.stamp_ns, repr(src.frame["timestamp_s"]), d.action,
                repr(d.confidence), e.rule if e else "", "" if track is None else track,
                src.uuids.get(track, "") if track is not None else "",
                (e.approach or "") if e else "",
                "" if e is None or e.time_gap_s is None else repr(e.time_gap_s),
                int(d.degraded), int(d.safety_override), d.frames_skipped, d.reason])


def write_mcap(path: pathlib.Path, played: Played) -> None:
    """The session request, then each frame and its decision as rowguard's protobuf
    messages (schemas embedded), at the bag stamps of their frames."""
    with open(path, "wb") as f, Writer(f) as w:
        start = played.frames.epoch_ns
        w.write_message(REQUEST_TOPIC, create_to_proto(played.request), log_time=start,
                        publish_time=start)
        for src, d in zip(played.frames.frames, played.messages):
            w.write_message(FRAME_TOPIC, frame_to_proto(src.frame), log_time=src.stamp_ns,
                            publish_time=src.stamp_ns)
            w.write_message(DECISION_TOPIC, d, log_time=src.stamp_ns,
                            publish_time=src.stamp_ns)
