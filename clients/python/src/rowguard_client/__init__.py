"""Python client for the rowguard decision service.

- `GrpcClient` speaks gRPC, `AsyncGrpcClient` gRPC on asyncio, `RestClient` the REST API
  (standard library only). All three take the same requests and give the same results.
- Requests are the JSON documents of the REST API and of `rowguard record` (typed as
  `TypedDict`s in `rowguard_client.types`); `read_recording` reads a recording.
- Results are frozen dataclasses: `Decision`, `Session`, `PlannerInfo`, `ClosedSession`.
- Every failure is a `RowguardError` with the service's stable `.code`.
- `ResumingSession(client, request)` (`AsyncResumingSession` on asyncio) survives a lost replica: it re-creates itself (same
  id) where its id routes now and replays its last frames (docs/DEPLOY.md "Failover").

The protobuf messages are `rowguard_client.pb` (generated from the repository's proto/
when the package is built).
"""
from __future__ import annotations

import json
from typing import Any

from ._convert import create_to_proto, frame_to_proto
from .aio import AsyncGrpcClient
from .errors import (Aborted, AlreadyExists, DeadlineExceeded, Internal, InvalidArgument,
                     NotFound, ResourceExhausted, RowguardError, Unauthenticated, Unavailable)
from .grpc_client import GrpcClient
from .rest import RestClient
from .resume import DEFAULT_HISTORY, AsyncResumingSession, ResumingSession, new_session_id
from .rowguard.v1 import rowguard_pb2 as pb
from .types import (ActionValue, BeliefSummary, ClosedSession, Decision, Explanation, Frame,
                    Intent, PlannerInfo, SafetyOverride, Session, SessionRequest, Settings,
                    StageTimings)

__version__ = "1.0.0"

__all__ = [
    "GrpcClient", "AsyncGrpcClient", "RestClient", "read_recording", "frame_to_proto",
    "create_to_proto", "pb", "ResumingSession", "AsyncResumingSession", "DEFAULT_HISTORY",
    "new_session_id",
    "RowguardError", "InvalidArgument", "NotFound", "AlreadyExists", "Aborted",
    "ResourceExhausted", "DeadlineExceeded",
    "Unavailable", "Unauthenticated", "Internal",
    "ActionValue", "BeliefSummary", "ClosedSession", "Decision", "Frame", "Intent",
    "Explanation", "PlannerInfo", "SafetyOverride", "Session", "SessionRequest", "Settings",
    "StageTimings",
]


def read_recording(path: str | Any) -> tuple[SessionRequest, list[Frame]]:
    """A recording of `rowguard record`: (session request, [frames]) as JSON documents."""
    with open(path) as f:
        lines = [json.loads(line) for line in f if line.strip()]
    if not lines:
        raise InvalidArgument(f"{path}: an empty recording")
    request: SessionRequest = lines[0]
    frames: list[Frame] = lines[1:]
    return request, frames
