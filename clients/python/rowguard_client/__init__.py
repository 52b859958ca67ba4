"""Python client for the rowguard decision service.

`GrpcClient` speaks gRPC (stubs generated from the repository's `proto/` at install time);
`RestClient` speaks the REST facade with the standard library only. Frames and session
requests are the JSON documents the REST API and `rowguard record` use; `frame_to_proto`
turns one into the protobuf message.
"""
import json
import ssl
import urllib.error
import urllib.request

import grpc

from rowguard_client.rowguard.v1 import rowguard_pb2 as pb
from rowguard_client.rowguard.v1 import rowguard_pb2_grpc as pb_grpc

__all__ = ["GrpcClient", "RestClient", "RestError", "action_name", "frame_to_proto", "read_recording", "pb"]


def _enum(enum, prefix, name):
    """`("Control", "CONTROL", "all_way_stop")` -> `CONTROL_ALL_WAY_STOP`'s number."""
    return enum.Value(f"{prefix}_{name.upper()}")


def read_recording(path):
    """A recording of `rowguard record`: (session request, [frames]) as JSON documents."""
    with open(path) as f:
        lines = [json.loads(line) for line in f if line.strip()]
    return lines[0], lines[1:]


# The REST names of classes whose protobuf name differs.
_CLASS_NAMES = {"car": "vehicle", "bicycle": "cyclist"}


def frame_to_proto(frame):
    """A JSON frame (as the REST API takes it) as a `rowguard.v1.Frame`."""
    ego = frame["ego"]
    out = pb.Frame(
        timestamp_s=frame["timestamp_s"],
        ego=pb.EgoState(x=ego["x"], y=ego["y"], speed=ego["speed"], heading=ego.get("heading", 0.0)),
    )
    objects = frame.get("objects")
    if objects is not None:
        out.objects.SetInParent()
        for o in objects.get("objects", []):
            tracked = pb.TrackedObject(
                id=o["id"],
                object_class=_enum(pb.ObjectClass, "OBJECT_CLASS", _CLASS_NAMES.get(o["class"], o["class"])),
                x=o["x"], y=o["y"], vx=o.get("vx", 0.0), vy=o.get("vy", 0.0),
                heading=o.get("heading", 0.0),
                covariance=o.get("covariance", []),
                turn_signal=_enum(pb.TurnSignal, "TURN_SIGNAL",
                                  {"unknown": "unspecified"}.get(o.get("turn_signal", "unknown"),
                                                                 o.get("turn_signal", "unknown"))),
            )
            for optional in ("length", "width", "existence_probability"):
                if o.get(optional) is not None:
                    setattr(tracked, optional, o[optional])
            out.objects.objects.append(tracked)
        for a in objects.get("occluded_approaches", []):
            out.objects.occluded_approaches.append(_enum(pb.Approach, "APPROACH", a))
        for a in objects.get("occluded_crosswalks", []):
            out.objects.occluded_crosswalks.append(_enum(pb.Approach, "APPROACH", a))
        surface = objects.get("road_surface", "unknown")
        out.objects.road_surface = _enum(pb.RoadSurface, "ROAD_SURFACE",
                                         "unspecified" if surface == "unknown" else surface)
    return out


def _create_to_proto(request):
    settings = request.get("settings", {}) or {}
    c = request["context"]
    return pb.CreateSessionRequest(
        planner=_enum(pb.Planner, "PLANNER", request["planner"]),
        settings=pb.PlannerSettings(
            seed=settings.get("seed", 0) or 0,
            particles=settings.get("particles") or 0,
            simulations=settings.get("simulations") or 0,
            max_depth=settings.get("max_depth") or 0,
            exploration=settings.get("exploration") or 0.0,
            scenarios=settings.get("scenarios") or 0,
            deadline_ms=settings.get("deadline_ms") or 0.0,
        ),
        context=pb.IntersectionContext(
            control=_enum(pb.Control, "CONTROL", c["control"]),
            ego_approach=_enum(pb.Approach, "APPROACH", c["ego_approach"]),
            ego_route=_enum(pb.Route, "ROUTE", c["ego_route"]),
            ego_vehicle=_ego_vehicle_to_proto(c.get("ego_vehicle")),
            junction=_junction_to_proto(c.get("junction")),
        ),
    )


def _ego_vehicle_to_proto(v):
    """The context's `ego_vehicle` (JSON) as an `EgoVehicle`; None: the default body."""
    if v is None:
        return None
    return pb.EgoVehicle(length=v.get("length", 0.0), width=v.get("width", 0.0),
                         reference=_enum(pb.EgoReference, "EGO_REFERENCE", v.get("reference", "unspecified")),
                         rear_overhang=v.get("rear_overhang", 0.0))


_ARM_NUMBERS = ("heading_deg", "lanes_in", "lanes_out", "lane_width_in_m", "lane_width_out_m",
                "stop_line_m", "crosswalk")


def _junction_to_proto(j):
    """The context's `junction` (JSON, as the REST API takes it) as a `Junction`; None: the
    built-in junction. An unknown field raises ValueError naming it, as the REST API
    refuses it."""
    if j is None:
        return None
    unknown = set(j) - {"traffic", "arms", "map_frame"}
    if unknown:
        raise ValueError(f"junction: unknown field {sorted(unknown)[0]}")
    out = pb.Junction()
    if "traffic" in j:
        out.traffic = _enum(pb.TrafficSide, "TRAFFIC_SIDE", j["traffic"])
    for i, a in enumerate(j.get("arms", [])):
        unknown = set(a) - {"approach", "crosswalk_m", "control", *_ARM_NUMBERS}
        if unknown:
            raise ValueError(f"junction.arms[{i}]: unknown field {sorted(unknown)[0]}")
        arm = out.arms.add(approach=_enum(pb.Approach, "APPROACH", a["approach"]))
        for k in _ARM_NUMBERS:
            if k in a:
                setattr(arm, k, a[k])
        arm.crosswalk_m.extend(a.get("crosswalk_m", []))
        if "control" in a:
            arm.control = _enum(pb.ArmControl, "ARM_CONTROL", a["control"])
    if "map_frame" in j:
        m = j["map_frame"]
        out.map_frame.CopyFrom(pb.MapFrame(x=m["x"], y=m["y"], yaw_deg=m.get("yaw_deg", 0.0)))
    return out


def action_name(decision):
    """`STOP`, `YIELD` or `GO` of a protobuf decision."""
    return pb.Action.Name(decision.action).removeprefix("ACTION_")


class GrpcClient:
    """A gRPC client: `GrpcClient("127.0.0.1:50051")`. With `root_certificates` (the PEM
    bytes of the CA to trust) it speaks TLS; with `token` it sends
    `authorization: Bearer TOKEN` on every call."""

    def __init__(self, target, gzip=False, token=None, root_certificates=None):
        options = [("grpc.max_receive_message_length", 8 * 1024 * 1024)]
        compression = grpc.Compression.Gzip if gzip else None
        if root_certificates is None:
            self.channel = grpc.insecure_channel(target, options=options, compression=compression)
        else:
            credentials = grpc.ssl_channel_credentials(root_certificates=root_certificates)
            self.channel = grpc.secure_channel(target, credentials, options=options,
                                               compression=compression)
        self.metadata = (("authorization", f"Bearer {token}"),) if token else ()
        self.stub = pb_grpc.DecisionServiceStub(self.channel)

    def close(self):
        self.channel.close()

    def planners(self):
        return list(self.stub.ListPlanners(pb.ListPlannersRequest(), metadata=self.metadata).planners)

    def create_session(self, request):
        """Opens a session from a JSON session request; returns the `Session` message."""
        return self.stub.CreateSession(_create_to_proto(request), metadata=self.metadata).session

    def session(self, session_id):
        return self.stub.GetSession(pb.GetSessionRequest(session_id=session_id), metadata=self.metadata).session

    def close_session(self, session_id):
        return self.stub.CloseSession(pb.CloseSessionRequest(session_id=session_id), metadata=self.metadata).frames

    def decide(self, session_id, frame):
        return self.stub.Decide(pb.DecideRequest(session_id=session_id, frame=frame_to_proto(frame)), metadata=self.metadata).decision

    def drive(self, session_id, frames):
        """Streams JSON frames on one `Drive` stream; yields one decision per frame."""
        def requests():
            for f in frames:
                yield pb.DriveRequest(session_id=session_id, frame=frame_to_proto(f))
        for reply in self.stub.Drive(requests(), metadata=self.metadata):
            yield reply.decision


class RestError(Exception):
    """A REST error: the HTTP status and the body's stable code and message."""

    def __init__(self, status, code, message):
        super().__init__(f"{status} {code}: {message}")
        self.status, self.code, self.message = status, code, message


class RestClient:
    """A REST client: `RestClient("http://127.0.0.1:8080")`. For an `https://` base,
    `cafile` names the PEM file of the CA to trust (default: the system's); with `token`
    it sends `Authorization: Bearer TOKEN`."""

    def __init__(self, base, token=None, cafile=None):
        self.base = base.rstrip("/")
        self.headers = {"content-type": "application/json"}
        if token:
            self.headers["authorization"] = f"Bearer {token}"
        self.context = ssl.create_default_context(cafile=cafile) if cafile else None

    def _call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers=self.headers)
        try:
            with urllib.request.urlopen(req, context=self.context) as r:
                return json.load(r)
        except urllib.error.HTTPError as e:
            err = json.load(e).get("error", {})
            raise RestError(e.code, err.get("code"), err.get("message")) from None

    def planners(self):
        return self._call("GET", "/v1/planners")

    def create_session(self, request):
        return self._call("POST", "/v1/sessions", request)

    def session(self, session_id):
        return self._call("GET", f"/v1/sessions/{session_id}")

    def close_session(self, session_id):
        return self._call("DELETE", f"/v1/sessions/{session_id}")

    def decide(self, session_id, frame):
        return self._call("POST", f"/v1/sessions/{session_id}/frames", frame)
