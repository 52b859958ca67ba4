"""The small YAML that says where the junction is and what to ask the service
(docs/ROS2.md "The junction file"):

```yaml
origin: {x: 89123.5, y: 43000.25, yaw_deg: 12.0}   # junction centre in the map frame
context:                                          # the session's context (docs/API.md)
  control: all_way_stop
  ego_approach: south
  ego_route: straight
  ego_vehicle: {length: 4.9, width: 1.9, reference: rear_axle, rear_overhang: 1.1}
planner: qmdp                                     # optional
settings: {seed: 7, deadline_ms: 500}             # optional
topics:                                           # optional: found by type otherwise
  objects: /perception/object_recognition/tracking/objects
  odometry: /localization/kinematic_state
  pointcloud: /sensing/lidar/concatenated/pointcloud
max_ego_gap_s: 0.1                                # optional
```
"""
from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass, field
from typing import Any, cast

import yaml

from rowguard_client.types import SessionRequest

KEYS = {"origin", "context", "planner", "settings", "topics", "max_ego_gap_s"}
TOPIC_KEYS = {"objects", "odometry", "pointcloud"}


class ConfigError(ValueError):
    """A junction file the tool cannot use: names the key."""


@dataclass(frozen=True)
class Topics:
    """Which topics to read (None: the one topic of the right type, if there is one)."""
    objects: str | None = None
    odometry: str | None = None
    pointcloud: str | None = None


@dataclass(frozen=True)
class JunctionFile:
    """A parsed junction file."""
    origin: dict[str, float]
    context: dict[str, Any]
    planner: str = "qmdp"
    settings: dict[str, Any] = field(default_factory=dict)
    topics: Topics = Topics()
    max_ego_gap_s: float = 0.1

    def session_request(self) -> SessionRequest:
        """The session request: the context with the origin as its junction's `map_frame`."""
        context = dict(self.context)
        junction = dict(context.get("junction") or {})
        junction["map_frame"] = dict(self.origin)
        context["junction"] = junction
        return cast(SessionRequest, {"planner": self.planner, "settings": dict(self.settings),
                                     "context": context})


def parse(data: Any) -> JunctionFile:
    """A junction file from its parsed YAML."""
    if not isinstance(data, dict):
        raise ConfigError("the junction file is not a mapping")
    unknown = sorted(set(data) - KEYS)
    if unknown:
        raise ConfigError(f"unknown key {unknown[0]!r} (known: {', '.join(sorted(KEYS))})")
    origin = data.get("origin")
    if not isinstance(origin, dict) or not {"x", "y"} <= set(origin) \
            or set(origin) - {"x", "y", "yaw_deg"}:
        raise ConfigError("origin: give {x, y, yaw_deg}: the junction's centre in the map "
                          "frame and the direction of its x axis (east)")
    clean = {}
    for k in ("x", "y", "yaw_deg"):
        v = origin.get(k, 0.0)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"origin.{k}: {v!r} is not a finite number")
        clean[k] = float(v)
    context = data.get("context")
    if not isinstance(context, dict):
        raise ConfigError("context: the session's context is required (docs/API.md)")
    topics = data.get("topics") or {}
    if not isinstance(topics, dict) or set(topics) - TOPIC_KEYS:
        raise ConfigError(f"topics: a mapping of {', '.join(sorted(TOPIC_KEYS))}")
    gap = data.get("max_ego_gap_s", 0.1)
    if isinstance(gap, bool) or not isinstance(gap, (int, float)) or not 0 < gap <= 10:
        raise ConfigError(f"max_ego_gap_s: {gap!r} is not a number of seconds in (0, 10]")
    settings = data.get("settings") or {}
    if not isinstance(settings, dict):
        raise ConfigError("settings: a mapping (the session's settings, docs/API.md)")
    return JunctionFile(origin=clean, context=context, planner=str(data.get("planner", "qmdp")),
                        settings=settings, topics=Topics(**topics), max_ego_gap_s=float(gap))


def load(path: pathlib.Path) -> JunctionFile:
    """Reads a junction file."""
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not YAML: {e}") from None
    try:
        return parse(data)
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None
