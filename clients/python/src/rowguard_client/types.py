"""The shapes the client takes and gives, the same over gRPC and REST.

Requests (frames, session requests) are the JSON documents of the REST API and of
`rowguard record`, typed here as `TypedDict`s: build them as dicts, or read them from a
recording. Results (decisions, sessions, planners) are frozen dataclasses, built from the
REST JSON or from the protobuf message alike, so code written against one transport runs
on the other.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Mapping, NotRequired, Required, TypedDict

__all__ = [
    "Action", "EgoState", "TrackedObject", "ObjectList", "PointField", "LidarBatch",
    "CameraBox", "CameraFrame", "Frame", "EgoVehicle", "Arm", "MapFrame", "Junction",
    "IntersectionContext", "SafetySettings", "SessionSettings", "SessionRequest",
    "ActionValue", "Intent", "StageTimings", "SafetyOverride", "Explanation", "Decision",
    "BeliefSummary",
    "Settings", "Session", "PlannerInfo", "ClosedSession",
]

Action = Literal["STOP", "YIELD", "GO"]

# ---------------------------------------------------------------- requests (JSON shapes)


class EgoState(TypedDict):
    """The ego in the junction frame: metres, m/s, radians."""
    x: float
    y: float
    speed: float
    heading: NotRequired[float]


TrackedObject = TypedDict("TrackedObject", {
    "id": Required[int],
    "class": Required[str],
    "x": Required[float],
    "y": Required[float],
    "vx": float,
    "vy": float,
    "heading": float,
    "covariance": list[float],
    "turn_signal": str,
    "length": float | None,
    "width": float | None,
    "existence_probability": float | None,
}, total=False)
"""One road user of an upstream stack's object list."""


class ObjectList(TypedDict, total=False):
    """An upstream stack's object list."""
    objects: list[TrackedObject]
    occluded_approaches: list[str]
    occluded_crosswalks: list[str]
    road_surface: str


class PointField(TypedDict):
    """One field of a lidar point (`float32` only)."""
    name: str
    offset: int
    datatype: str


class LidarBatch(TypedDict):
    """Packed little-endian points; `data` as base64 (JSON) or bytes."""
    sensor_id: str
    fields: list[PointField]
    point_step: int
    point_count: int
    data: str | bytes


CameraBox = TypedDict("CameraBox", {
    "class": Required[str],
    "score": Required[float],
    "x_min": Required[float],
    "y_min": Required[float],
    "x_max": Required[float],
    "y_max": Required[float],
    "turn_signal": str,
}, total=False)
"""A 2D detection in a camera image, pixels."""


class CameraFrame(TypedDict):
    """One camera's detections with its calibration."""
    camera_id: str
    width: int
    height: int
    intrinsics: list[float]
    extrinsics: list[float]
    boxes: list[CameraBox]


class Frame(TypedDict, total=False):
    """One frame: the ego, and an object list or raw sensor data (or both)."""
    timestamp_s: Required[float]
    ego: Required[EgoState]
    objects: ObjectList | None
    cameras: list[CameraFrame]
    lidar: list[LidarBatch]
    road_surface: str


class EgoVehicle(TypedDict, total=False):
    """The ego's body and where its reported position is on it."""
    length: float
    width: float
    reference: str
    rear_overhang: float


class Arm(TypedDict, total=False):
    """One arm of a described junction."""
    approach: Required[str]
    heading_deg: float
    lanes_in: int
    lanes_out: int
    lane_width_in_m: float
    lane_width_out_m: float
    stop_line_m: float
    crosswalk: bool
    crosswalk_m: list[float]
    control: str


class MapFrame(TypedDict, total=False):
    """Where the junction frame sits in the caller's map frame."""
    x: Required[float]
    y: Required[float]
    yaw_deg: float


class Junction(TypedDict, total=False):
    """A junction described as data."""
    traffic: str
    arms: list[Arm]
    map_frame: MapFrame


class IntersectionContext(TypedDict, total=False):
    """The junction's rule set and where the ego comes from and goes."""
    control: Required[str]
    ego_approach: Required[str]
    ego_route: Required[str]
    ego_vehicle: EgoVehicle | None
    junction: Junction | None


class SafetySettings(TypedDict, total=False):
    """The safety check's margins and limits (unset: the server's)."""
    entry_margin_s: float
    exit_margin_s: float
    reaction_s: float
    ego_accel: float
    speed_limit: float
    runner_threshold: float


class SessionSettings(TypedDict, total=False):
    """A session's planner settings (unset: the planner's defaults). The seed may be a
    string, as JSON carries 64-bit integers."""
    seed: int | str | None
    particles: int | None
    simulations: int | None
    max_depth: int | None
    exploration: float | None
    scenarios: int | None
    deadline_ms: float | None
    safety: SafetySettings | None
    # Frames that come while one is decided: "latest" (the default: the newest wins, the
    # older are skipped) or "queue" (every frame, in order: replays and audits).
    backlog: str | None
    # Record the session to an MCAP file on the server (it needs --record-dir).
    record: bool | None


class SessionRequest(TypedDict, total=False):
    """What opens a session. `session_id`, where given, is the caller's choice of id (32
    lowercase hex digits), so that a proxy can route the creation by it."""
    session_id: str
    planner: Required[str]
    settings: SessionSettings | None
    context: Required[IntersectionContext]


# ---------------------------------------------------------------- results (dataclasses)


def _opt_float(v: Any) -> float | None:
    return None if v is None else float(v)


def _opt_int(v: Any) -> int | None:
    return None if v is None else int(v)


@dataclass(frozen=True)
class ActionValue:
    """The planner's value of one action (None where it does not value it)."""
    action: str
    value: float | None
    visits: int

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> ActionValue:
        return cls(str(d["action"]), _opt_float(d.get("value")), int(d.get("visits", 0)))


@dataclass(frozen=True)
class Intent:
    """The belief about the road user of one approach (`yield_`: JSON's `yield`)."""
    approach: str
    presence: float
    yield_: float
    proceed: float
    turn_across: float
    # The track id of the road user the frame shows there (None: the belief holds one the
    # frame does not show).
    track_id: int | None = None

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Intent:
        return cls(str(d["approach"]), float(d.get("presence", 0)), float(d.get("yield", 0)),
                   float(d.get("proceed", 0)), float(d.get("turn_across", 0)),
                   _opt_int(d.get("track_id")))


@dataclass(frozen=True)
class StageTimings:
    """Milliseconds per pipeline stage of one frame."""
    validate_ms: float
    perception_ms: float
    belief_ms: float
    plan_ms: float
    total_ms: float

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> StageTimings:
        return cls(*(float(d.get(k, 0.0)) for k in
                     ("validate_ms", "perception_ms", "belief_ms", "plan_ms", "total_ms")))


@dataclass(frozen=True)
class SafetyOverride:
    """Why the safety check turned the planner's recommendation down."""
    planner_action: str
    track_id: int | None
    road_user: str
    approach: str | None
    conflict_area: str
    time_gap_s: float

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> SafetyOverride:
        track = d.get("track_id")
        return cls(str(d["planner_action"]), None if track is None else int(track),
                   str(d.get("road_user", "")), d.get("approach"),
                   str(d.get("conflict_area", "")), float(d.get("time_gap_s", 0.0)))


@dataclass(frozen=True)
class Explanation:
    """What decided a decision: the rule (`earlier_arrival`, `pedestrian_on_crosswalk`,
    ... docs/API.md "Explanations"), the road user by the frame's track id, the approach
    the rule is about, and the time gap where one applies."""
    rule: str
    track_id: int | None
    approach: str | None
    time_gap_s: float | None
    probability: float | None
    text: str

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Explanation:
        return cls(str(d["rule"]), _opt_int(d.get("track_id")), d.get("approach"),
                   _opt_float(d.get("time_gap_s")), _opt_float(d.get("probability")),
                   str(d.get("text", "")))


@dataclass(frozen=True)
class Decision:
    """The service's answer to one frame."""
    frame_index: int
    action: str
    confidence: float
    action_values: tuple[ActionValue, ...]
    intents: tuple[Intent, ...]
    reason: str
    degraded: bool
    timings: StageTimings
    simulations: int
    safety_override: bool
    safety: SafetyOverride | None
    # Set by `ResumingSession`: decided by a session re-created on another replica that
    # still holds replayed frames (docs/DEPLOY.md "Failover"). Never set by the service.
    resumed: bool = False
    # Frames of the session skipped since the last decision, the newest having won
    # (settings' backlog "latest").
    frames_skipped: int = 0
    # What decided it (None from a server that does not say).
    explanation: Explanation | None = None

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Decision:
        safety = d.get("safety")
        return cls(
            frame_index=int(d.get("frame_index", 0)),
            action=str(d["action"]),
            confidence=float(d.get("confidence", 0)),
            action_values=tuple(ActionValue.from_json(v) for v in d.get("action_values", [])),
            intents=tuple(Intent.from_json(i) for i in d.get("intents", [])),
            reason=str(d.get("reason", "")),
            degraded=bool(d.get("degraded", False)),
            timings=StageTimings.from_json(d.get("timings", {})),
            simulations=int(d.get("simulations", 0)),
            safety_override=bool(d.get("safety_override", False)),
            safety=None if safety is None else SafetyOverride.from_json(safety),
            frames_skipped=int(d.get("frames_skipped", 0)),
            explanation=None if d.get("explanation") is None
            else Explanation.from_json(d["explanation"]),
        )


@dataclass(frozen=True)
class BeliefSummary:
    """What a session believes after its last frame."""
    particles: int
    effective_sample_size: float
    slippery: float
    road_users: tuple[Intent, ...]
    last_action: str | None

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> BeliefSummary:
        return cls(int(d.get("particles", 0)), float(d.get("effective_sample_size", 0)),
                   float(d.get("slippery", 0)),
                   tuple(Intent.from_json(i) for i in d.get("road_users", [])),
                   d.get("last_action"))


@dataclass(frozen=True)
class Settings:
    """A session's settings as the service resolved them (None: the planner's own)."""
    seed: int
    particles: int | None
    simulations: int | None
    max_depth: int | None
    exploration: float | None
    scenarios: int | None
    deadline_ms: float | None
    safety: dict[str, float] | None
    backlog: str = "latest"
    record: bool = False

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Settings:
        def opt_int(k: str) -> int | None:
            v = d.get(k)
            return None if v is None else int(v)
        safety = d.get("safety")
        return cls(
            seed=int(d.get("seed") or 0),
            particles=opt_int("particles"),
            simulations=opt_int("simulations"),
            max_depth=opt_int("max_depth"),
            exploration=_opt_float(d.get("exploration")),
            scenarios=opt_int("scenarios"),
            deadline_ms=_opt_float(d.get("deadline_ms")),
            safety=None if not safety else {k: float(v) for k, v in safety.items()
                                            if v is not None},
            backlog=str(d.get("backlog") or "latest"),
            record=bool(d.get("record") or False),
        )


@dataclass(frozen=True)
class Session:
    """An open session as the service describes it. `context` is the JSON shape of the
    context the session runs under (with the server's defaults filled in)."""
    session_id: str
    planner: str
    settings: Settings
    context: dict[str, Any]
    frames: int
    last_timestamp_s: float | None
    idle_s: float
    belief: BeliefSummary | None

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Session:
        belief = d.get("belief")
        return cls(
            session_id=str(d["session_id"]),
            planner=str(d["planner"]),
            settings=Settings.from_json(d.get("settings") or {}),
            context=dict(d["context"]),
            frames=int(d.get("frames", 0)),
            last_timestamp_s=_opt_float(d.get("last_timestamp_s")),
            idle_s=float(d.get("idle_s", 0.0)),
            belief=None if belief is None else BeliefSummary.from_json(belief),
        )


@dataclass(frozen=True)
class PlannerInfo:
    """A planner the service offers, with its default settings."""
    planner: str
    description: str
    defaults: Settings

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> PlannerInfo:
        return cls(str(d["planner"]), str(d.get("description", "")),
                   Settings.from_json(d.get("defaults") or {}))


@dataclass(frozen=True)
class ClosedSession:
    """A session closed: how many frames it decided."""
    session_id: str
    frames: int

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> ClosedSession:
        return cls(str(d["session_id"]), int(d.get("frames", 0)))
