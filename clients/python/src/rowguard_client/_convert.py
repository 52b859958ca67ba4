"""JSON requests to protobuf messages, and protobuf results to the JSON shapes REST gives.

Every field of a frame is carried: the ego, the object list, the cameras, the lidar
batches and the road surface. A missing required field or an unknown one raises
`InvalidArgument` naming it (`frame.ego.speed: missing`), as the REST API refuses it.
"""
from __future__ import annotations

import base64
import binascii
import re
from typing import Any, Mapping

from google.protobuf.descriptor import EnumDescriptor, FieldDescriptor
from google.protobuf.message import Message

from .errors import InvalidArgument
from .rowguard.v1 import rowguard_pb2 as pb

__all__ = ["frame_to_proto", "create_to_proto", "message_to_json"]

# The REST names of object classes whose protobuf name differs.
_CLASS_NAMES = {"car": "vehicle", "bicycle": "cyclist"}


def _fields(d: Any, where: str, required: tuple[str, ...], optional: tuple[str, ...]
            ) -> Mapping[str, Any]:
    """`d` as a mapping with every `required` key and no key outside both lists."""
    if not isinstance(d, Mapping):
        raise InvalidArgument(f"{where}: expected an object, got {type(d).__name__}")
    for k in required:
        if d.get(k) is None:
            raise InvalidArgument(f"{where}.{k}: missing")
    unknown = set(d) - set(required) - set(optional)
    if unknown:
        raise InvalidArgument(f"{where}: unknown field {sorted(unknown)[0]}")
    return d


def _number(d: Mapping[str, Any], key: str, where: str, default: float = 0.0) -> float:
    v = d.get(key, default)
    if v is None:
        return default
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise InvalidArgument(f"{where}.{key}: expected a number, got {v!r}")
    return float(v)


def _integer(d: Mapping[str, Any], key: str, where: str, default: int = 0) -> int:
    v = d.get(key, default)
    if v is None:
        return default
    if isinstance(v, str) and v.isdigit():
        return int(v)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise InvalidArgument(f"{where}.{key}: expected a non-negative integer, got {v!r}")
    return v


def _enum(enum: Any, prefix: str, name: Any, where: str) -> Any:
    """`(pb.Control, "CONTROL", "all_way_stop")` -> `CONTROL_ALL_WAY_STOP`'s number."""
    if not isinstance(name, str):
        raise InvalidArgument(f"{where}: expected a name, got {name!r}")
    try:
        return enum.Value(f"{prefix}_{name.upper()}")
    except ValueError:
        raise InvalidArgument(f"{where}: unknown value {name!r}") from None


def _object_class(name: Any, where: str) -> Any:
    name = _CLASS_NAMES.get(name, name) if isinstance(name, str) else name
    return _enum(pb.ObjectClass, "OBJECT_CLASS", name, where)


def _turn_signal(d: Mapping[str, Any], where: str) -> Any:
    signal = d.get("turn_signal") or "unknown"
    return _enum(pb.TurnSignal, "TURN_SIGNAL", "unspecified" if signal == "unknown" else signal,
                 f"{where}.turn_signal")


def _road_surface(name: Any, where: str) -> Any:
    name = name or "unknown"
    return _enum(pb.RoadSurface, "ROAD_SURFACE", "unspecified" if name == "unknown" else name,
                 where)


def _objects_to_proto(objects: Any, where: str) -> pb.ObjectList:
    o = _fields(objects, where, (), ("objects", "occluded_approaches", "occluded_crosswalks",
                                     "road_surface"))
    out = pb.ObjectList()
    for i, t in enumerate(o.get("objects") or []):
        w = f"{where}.objects[{i}]"
        t = _fields(t, w, ("id", "class", "x", "y"),
                    ("vx", "vy", "heading", "covariance", "turn_signal", "length", "width",
                     "existence_probability"))
        tracked = pb.TrackedObject(
            id=_integer(t, "id", w), object_class=_object_class(t["class"], f"{w}.class"),
            x=_number(t, "x", w), y=_number(t, "y", w), vx=_number(t, "vx", w),
            vy=_number(t, "vy", w), heading=_number(t, "heading", w),
            covariance=[float(c) for c in t.get("covariance") or []],
            turn_signal=_turn_signal(t, w),
        )
        for optional in ("length", "width", "existence_probability"):
            if t.get(optional) is not None:
                setattr(tracked, optional, _number(t, optional, w))
        out.objects.append(tracked)
    for i, a in enumerate(o.get("occluded_approaches") or []):
        out.occluded_approaches.append(
            _enum(pb.Approach, "APPROACH", a, f"{where}.occluded_approaches[{i}]"))
    for i, a in enumerate(o.get("occluded_crosswalks") or []):
        out.occluded_crosswalks.append(
            _enum(pb.Approach, "APPROACH", a, f"{where}.occluded_crosswalks[{i}]"))
    out.road_surface = _road_surface(o.get("road_surface"), f"{where}.road_surface")
    return out


def _camera_to_proto(camera: Any, where: str) -> pb.CameraFrame:
    c = _fields(camera, where, ("camera_id", "width", "height", "intrinsics", "extrinsics"),
                ("boxes",))
    out = pb.CameraFrame(
        camera_id=str(c["camera_id"]), width=_integer(c, "width", where),
        height=_integer(c, "height", where),
        intrinsics=[float(v) for v in c["intrinsics"]],
        extrinsics=[float(v) for v in c["extrinsics"]],
    )
    for i, b in enumerate(c.get("boxes") or []):
        w = f"{where}.boxes[{i}]"
        b = _fields(b, w, ("class", "score", "x_min", "y_min", "x_max", "y_max"),
                    ("turn_signal",))
        out.boxes.append(pb.CameraBox(
            object_class=_object_class(b["class"], f"{w}.class"),
            score=_number(b, "score", w), x_min=_number(b, "x_min", w),
            y_min=_number(b, "y_min", w), x_max=_number(b, "x_max", w),
            y_max=_number(b, "y_max", w), turn_signal=_turn_signal(b, w),
        ))
    return out


def _lidar_to_proto(batch: Any, where: str) -> pb.LidarBatch:
    b = _fields(batch, where, ("fields", "point_step", "point_count", "data"), ("sensor_id",))
    data = b["data"]
    if isinstance(data, str):
        try:
            data = base64.b64decode(data, validate=True)
        except (binascii.Error, ValueError):
            raise InvalidArgument(f"{where}.data: not base64") from None
    elif not isinstance(data, (bytes, bytearray, memoryview)):
        raise InvalidArgument(f"{where}.data: expected base64 text or bytes")
    out = pb.LidarBatch(sensor_id=str(b.get("sensor_id") or ""),
                        point_step=_integer(b, "point_step", where),
                        point_count=_integer(b, "point_count", where), data=bytes(data))
    for i, f in enumerate(b["fields"]):
        w = f"{where}.fields[{i}]"
        f = _fields(f, w, ("name", "offset", "datatype"), ())
        out.fields.append(pb.PointField(
            name=str(f["name"]), offset=_integer(f, "offset", w),
            datatype=_enum(pb.PointFieldType, "POINT_FIELD_TYPE", f["datatype"],
                           f"{w}.datatype")))
    return out


def frame_to_proto(frame: Any) -> pb.Frame:
    """A JSON frame (as the REST API takes it) as a `rowguard.v1.Frame`, every field
    carried."""
    f = _fields(frame, "frame", ("timestamp_s", "ego"),
                ("objects", "cameras", "lidar", "road_surface"))
    ego = _fields(f["ego"], "frame.ego", ("x", "y", "speed"), ("heading",))
    out = pb.Frame(
        timestamp_s=_number(f, "timestamp_s", "frame"),
        ego=pb.EgoState(x=_number(ego, "x", "frame.ego"), y=_number(ego, "y", "frame.ego"),
                        speed=_number(ego, "speed", "frame.ego"),
                        heading=_number(ego, "heading", "frame.ego")),
    )
    if f.get("objects") is not None:
        out.objects.CopyFrom(_objects_to_proto(f["objects"], "frame.objects"))
    for i, c in enumerate(f.get("cameras") or []):
        out.cameras.append(_camera_to_proto(c, f"frame.cameras[{i}]"))
    for i, b in enumerate(f.get("lidar") or []):
        out.lidar.append(_lidar_to_proto(b, f"frame.lidar[{i}]"))
    out.road_surface = _road_surface(f.get("road_surface"), "frame.road_surface")
    return out


_ARM_NUMBERS = ("heading_deg", "lanes_in", "lanes_out", "lane_width_in_m", "lane_width_out_m",
                "stop_line_m", "crosswalk")


def _junction_to_proto(j: Any) -> pb.Junction:
    j = _fields(j, "context.junction", (), ("traffic", "arms", "map_frame"))
    out = pb.Junction()
    if j.get("traffic") is not None:
        out.traffic = _enum(pb.TrafficSide, "TRAFFIC_SIDE", j["traffic"],
                            "context.junction.traffic")
    for i, a in enumerate(j.get("arms") or []):
        w = f"context.junction.arms[{i}]"
        a = _fields(a, w, ("approach",), ("crosswalk_m", "control", *_ARM_NUMBERS))
        arm = out.arms.add(approach=_enum(pb.Approach, "APPROACH", a["approach"],
                                          f"{w}.approach"))
        for k in _ARM_NUMBERS:
            if k in a:
                setattr(arm, k, a[k])
        arm.crosswalk_m.extend(float(v) for v in a.get("crosswalk_m") or [])
        if "control" in a:
            arm.control = _enum(pb.ArmControl, "ARM_CONTROL", a["control"], f"{w}.control")
    if j.get("map_frame") is not None:
        m = _fields(j["map_frame"], "context.junction.map_frame", ("x", "y"), ("yaw_deg",))
        w = "context.junction.map_frame"
        out.map_frame.CopyFrom(pb.MapFrame(x=_number(m, "x", w), y=_number(m, "y", w),
                                           yaw_deg=_number(m, "yaw_deg", w)))
    return out


_SAFETY = ("entry_margin_s", "exit_margin_s", "reaction_s", "ego_accel", "speed_limit",
           "runner_threshold")


def create_to_proto(request: Any) -> pb.CreateSessionRequest:
    """A JSON session request as a `CreateSessionRequest`."""
    r = _fields(request, "request", ("planner", "context"), ("settings", "session_id"))
    s = _fields(r.get("settings") or {}, "settings", (),
                ("seed", "particles", "simulations", "max_depth", "exploration", "scenarios",
                 "deadline_ms", "safety", "backlog", "record"))
    settings = pb.PlannerSettings(
        seed=_integer(s, "seed", "settings"), particles=_integer(s, "particles", "settings"),
        simulations=_integer(s, "simulations", "settings"),
        max_depth=_integer(s, "max_depth", "settings"),
        exploration=_number(s, "exploration", "settings"),
        scenarios=_integer(s, "scenarios", "settings"),
        deadline_ms=_number(s, "deadline_ms", "settings"),
    )
    if s.get("backlog") is not None:
        settings.backlog = _enum(pb.Backlog, "BACKLOG", s["backlog"], "settings.backlog")
    if s.get("record") is not None:
        if not isinstance(s["record"], bool):
            raise ValueError(f"settings.record: {s['record']!r} is not a bool")
        settings.record = s["record"]
    if s.get("safety") is not None:
        safety = _fields(s["safety"], "settings.safety", (), _SAFETY)
        for k in _SAFETY:
            if safety.get(k) is not None:
                setattr(settings.safety, k, _number(safety, k, "settings.safety"))
    c = _fields(r["context"], "context", ("control", "ego_approach", "ego_route"),
                ("ego_vehicle", "junction"))
    context = pb.IntersectionContext(
        control=_enum(pb.Control, "CONTROL", c["control"], "context.control"),
        ego_approach=_enum(pb.Approach, "APPROACH", c["ego_approach"], "context.ego_approach"),
        ego_route=_enum(pb.Route, "ROUTE", c["ego_route"], "context.ego_route"),
    )
    if c.get("ego_vehicle") is not None:
        v = _fields(c["ego_vehicle"], "context.ego_vehicle", (),
                    ("length", "width", "reference", "rear_overhang"))
        w = "context.ego_vehicle"
        context.ego_vehicle.CopyFrom(pb.EgoVehicle(
            length=_number(v, "length", w), width=_number(v, "width", w),
            reference=_enum(pb.EgoReference, "EGO_REFERENCE",
                            v.get("reference") or "unspecified", f"{w}.reference"),
            rear_overhang=_number(v, "rear_overhang", w)))
    if c.get("junction") is not None:
        context.junction.CopyFrom(_junction_to_proto(c["junction"]))
    return pb.CreateSessionRequest(planner=_enum(pb.Planner, "PLANNER", r["planner"], "planner"),
                                   settings=settings, context=context,
                                   session_id=str(r.get("session_id") or ""))


def _enum_prefix(enum: EnumDescriptor) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "_", enum.name).upper() + "_"


def _enum_to_json(enum: EnumDescriptor, number: int) -> str | None:
    value = enum.values_by_number.get(number)
    if value is None or number == 0:
        return None
    name = value.name.removeprefix(_enum_prefix(enum))
    # Actions are upper case in JSON (STOP, YIELD, GO); every other name is lower case.
    return name if enum.name == "Action" else name.lower()


def _value_to_json(field: FieldDescriptor, value: Any) -> Any:
    if field.type == FieldDescriptor.TYPE_MESSAGE:
        return message_to_json(value)
    if field.type == FieldDescriptor.TYPE_ENUM and field.enum_type is not None:
        return _enum_to_json(field.enum_type, value)
    return value


def message_to_json(message: Message) -> dict[str, Any]:
    """A protobuf result in the JSON shape the REST API gives: enum names as JSON spells
    them, unset fields left out."""
    out: dict[str, Any] = {}
    for field, value in message.ListFields():
        # Repeated fields are sequences (a message or a string is not).
        if not isinstance(value, (str, bytes, Message)) and hasattr(value, "__len__"):
            out[field.name] = [_value_to_json(field, v) for v in value]
        else:
            v = _value_to_json(field, value)
            if v is not None:
                out[field.name] = v
    return out
