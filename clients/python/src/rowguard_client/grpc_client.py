"""The gRPC client, synchronous: `with GrpcClient("127.0.0.1:50051") as c: ...`.

Each call takes `timeout` (seconds; default the client's), and every failure is a
`RowguardError`. Results are the dataclasses of `rowguard_client.types`, the same as
`RestClient` gives.
"""
from __future__ import annotations

from types import TracebackType
from typing import Any, Callable, Iterable, Iterator, TypeVar

import grpc

from . import _convert
from .errors import from_grpc
from .rowguard.v1 import rowguard_pb2 as pb
from .types import ClosedSession, Decision, Frame, PlannerInfo, Session, SessionRequest

__all__ = ["GrpcClient", "channel_options", "session_from_proto", "SERVICE", "SESSION_HEADER"]

SERVICE = "/rowguard.v1.DecisionService/"
# The routing key a proxy hashes (docs/API.md "Routing"), sent on every call of a session.
SESSION_HEADER = "x-rowguard-session"
T = TypeVar("T")


def channel_options() -> list[tuple[str, Any]]:
    """The channel options both gRPC clients use."""
    return [("grpc.max_receive_message_length", 8 * 1024 * 1024),
            ("grpc.max_send_message_length", 64 * 1024 * 1024)]


def session_from_proto(s: pb.Session) -> Session:
    """A `Session` message in the shape REST gives."""
    d = _convert.message_to_json(s)
    if "last_timestamp_s" not in d and s.frames > 0:
        d["last_timestamp_s"] = 0.0
    return Session.from_json(d)


def planner_from_proto(p: pb.PlannerInfo) -> PlannerInfo:
    """A `PlannerInfo` message in the shape REST gives."""
    return PlannerInfo.from_json(_convert.message_to_json(p))


def decision_from_proto(d: pb.Decision) -> Decision:
    """A `Decision` message in the shape REST gives."""
    return Decision.from_json(_convert.message_to_json(d))


def routed(metadata: tuple[tuple[str, str], ...],
           session: str | None) -> tuple[tuple[str, str], ...]:
    """`metadata` with the routing key of `session`, where the call concerns one."""
    return metadata + ((SESSION_HEADER, session),) if session else metadata


def unary_stub(channel: Any, stubs: dict[str, Any], method: str, request: Any,
               reply: Callable[[bytes], Any]) -> Any:
    """The callable of a unary `method` on `channel` (sync or asyncio), made on first use
    and kept in `stubs` (not made on every call)."""
    stub = stubs.get(method)
    if stub is None:
        stub = stubs[method] = channel.unary_unary(
            SERVICE + method, request_serializer=type(request).SerializeToString,
            response_deserializer=reply)
    return stub


class GrpcClient:
    """A gRPC client. With `root_certificates` (the PEM bytes of the CA to trust) it speaks
    TLS; with `token` it sends `authorization: Bearer TOKEN`; `gzip` compresses requests;
    `timeout` is every call's default deadline in seconds (None: no deadline)."""

    def __init__(self, target: str, *, token: str | None = None,
                 root_certificates: bytes | None = None, gzip: bool = False,
                 timeout: float | None = 10.0) -> None:
        compression = grpc.Compression.Gzip if gzip else None
        if root_certificates is None:
            self.channel = grpc.insecure_channel(target, options=channel_options(),
                                                 compression=compression)
        else:
            credentials = grpc.ssl_channel_credentials(root_certificates=root_certificates)
            self.channel = grpc.secure_channel(target, credentials, options=channel_options(),
                                               compression=compression)
        self.metadata: tuple[tuple[str, str], ...] = (
            (("authorization", f"Bearer {token}"),) if token else ())
        self.timeout = timeout
        self._stubs: dict[str, Any] = {}

    def __enter__(self) -> GrpcClient:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Closes the channel."""
        self.channel.close()

    def _call(self, method: str, request: Any, reply: Callable[[bytes], T],
              timeout: float | None, session: str | None = None) -> T:
        stub = unary_stub(self.channel, self._stubs, method, request, reply)
        try:
            result: T = stub(request, metadata=routed(self.metadata, session),
                             timeout=self.timeout if timeout is None else timeout)
        except grpc.RpcError as e:
            raise from_grpc(e) from None
        return result

    def planners(self, *, timeout: float | None = None) -> list[PlannerInfo]:
        """The planners the service offers, with their defaults."""
        r = self._call("ListPlanners", pb.ListPlannersRequest(),
                       pb.ListPlannersResponse.FromString, timeout)
        return [planner_from_proto(p) for p in r.planners]

    def create_session(self, request: SessionRequest, *,
                       timeout: float | None = None) -> Session:
        """Opens a session from a JSON session request."""
        r = self._call("CreateSession", _convert.create_to_proto(request),
                       pb.CreateSessionResponse.FromString, timeout,
                       request.get("session_id"))
        return session_from_proto(r.session)

    def session(self, session_id: str, *, timeout: float | None = None) -> Session:
        """One of this client's sessions."""
        r = self._call("GetSession", pb.GetSessionRequest(session_id=session_id),
                       pb.GetSessionResponse.FromString, timeout, session_id)
        return session_from_proto(r.session)

    def list_sessions(self, *, timeout: float | None = None) -> list[Session]:
        """This client's open sessions (every client's, for an admin token)."""
        r = self._call("ListSessions", pb.ListSessionsRequest(),
                       pb.ListSessionsResponse.FromString, timeout)
        return [session_from_proto(s) for s in r.sessions]

    def close_session(self, session_id: str, *, timeout: float | None = None) -> ClosedSession:
        """Closes a session."""
        r = self._call("CloseSession", pb.CloseSessionRequest(session_id=session_id),
                       pb.CloseSessionResponse.FromString, timeout, session_id)
        return ClosedSession(session_id, int(r.frames))

    def decide(self, session_id: str, frame: Frame, *,
               timeout: float | None = None) -> Decision:
        """Decides on one JSON frame."""
        return decision_from_proto(self.decide_message(session_id, frame, timeout=timeout))

    def decide_message(self, session_id: str, frame: Frame, *,
                       timeout: float | None = None) -> pb.Decision:
        """`decide`, with the answer as the protobuf message it came in (to record it)."""
        request = pb.DecideRequest(session_id=session_id, frame=_convert.frame_to_proto(frame))
        r = self._call("Decide", request, pb.DecideResponse.FromString, timeout, session_id)
        decision: pb.Decision = r.decision
        return decision

    def drive(self, session_id: str, frames: Iterable[Frame], *,
              timeout: float | None = None) -> Iterator[Decision]:
        """Streams JSON frames on one `Drive` stream and yields the decisions, in order.
        Under the session's default backlog ("latest") frames that arrive while one is
        decided are skipped, and the next decision counts them in `frames_skipped`; a
        session created with `backlog: "queue"` gets one decision per frame. `timeout`
        bounds the whole stream (default: none)."""
        # A frame that cannot be converted fails here, before anything is sent.
        requests = [pb.DriveRequest(session_id=session_id, frame=_convert.frame_to_proto(f))
                    for f in frames]
        stream = self.channel.stream_stream(SERVICE + "Drive",
                                            request_serializer=pb.DriveRequest.SerializeToString,
                                            response_deserializer=pb.DriveResponse.FromString)
        try:
            for reply in stream(iter(requests), metadata=routed(self.metadata, session_id),
                                timeout=timeout):
                yield decision_from_proto(reply.decision)
        except grpc.RpcError as e:
            raise from_grpc(e) from None
