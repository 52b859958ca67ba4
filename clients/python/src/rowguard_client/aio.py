"""The gRPC client on `grpc.aio`: `async with AsyncGrpcClient("127.0.0.1:50051") as c:`.

The same calls, arguments, results and errors as `GrpcClient`, awaited; `drive` is an
async iterator and takes an iterable or an async iterable of frames.
"""
from __future__ import annotations

from types import TracebackType
from typing import Any, AsyncIterable, AsyncIterator, Callable, Iterable, TypeVar

import grpc
import grpc.aio

from . import _convert
from .errors import from_grpc
from .grpc_client import (SERVICE, channel_options, decision_from_proto, planner_from_proto, routed,
                          session_from_proto, unary_stub)
from .rowguard.v1 import rowguard_pb2 as pb
from .types import ClosedSession, Decision, Frame, PlannerInfo, Session, SessionRequest

__all__ = ["AsyncGrpcClient"]

T = TypeVar("T")


class AsyncGrpcClient:
    """An asyncio gRPC client; the arguments are `GrpcClient`'s."""

    def __init__(self, target: str, *, token: str | None = None,
                 root_certificates: bytes | None = None, gzip: bool = False,
                 timeout: float | None = 10.0) -> None:
        compression = grpc.Compression.Gzip if gzip else None
        if root_certificates is None:
            self.channel = grpc.aio.insecure_channel(target, options=channel_options(),
                                                     compression=compression)
        else:
            credentials = grpc.ssl_channel_credentials(root_certificates=root_certificates)
            self.channel = grpc.aio.secure_channel(target, credentials,
                                                   options=channel_options(),
                                                   compression=compression)
        self.metadata: tuple[tuple[str, str], ...] = (
            (("authorization", f"Bearer {token}"),) if token else ())
        self.timeout = timeout
        self._stubs: dict[str, Any] = {}

    async def __aenter__(self) -> AsyncGrpcClient:
        return self

    async def __aexit__(self, kind: type[BaseException] | None, error: BaseException | None,
                        trace: TracebackType | None) -> None:
        await self.close()

    async def close(self) -> None:
        """Closes the channel."""
        await self.channel.close()

    async def _call(self, method: str, request: Any, reply: Callable[[bytes], T],
                    timeout: float | None, session: str | None = None) -> T:
        stub = unary_stub(self.channel, self._stubs, method, request, reply)
        try:
            result: T = await stub(request, metadata=routed(self.metadata, session),
                                   timeout=self.timeout if timeout is None else timeout)
        except grpc.RpcError as e:
            raise from_grpc(e) from None
        return result

    async def planners(self, *, timeout: float | None = None) -> list[PlannerInfo]:
        """The planners the service offers, with their defaults."""
        r = await self._call("ListPlanners", pb.ListPlannersRequest(),
                             pb.ListPlannersResponse.FromString, timeout)
        return [planner_from_proto(p) for p in r.planners]

    async def create_session(self, request: SessionRequest, *,
                             timeout: float | None = None) -> Session:
        """Opens a session from a JSON session request."""
        r = await self._call("CreateSession", _convert.create_to_proto(request),
                             pb.CreateSessionResponse.FromString, timeout,
                             request.get("session_id"))
        return session_from_proto(r.session)

    async def session(self, session_id: str, *, timeout: float | None = None) -> Session:
        """One of this client's sessions."""
        r = await self._call("GetSession", pb.GetSessionRequest(session_id=session_id),
                             pb.GetSessionResponse.FromString, timeout, session_id)
        return session_from_proto(r.session)

    async def list_sessions(self, *, timeout: float | None = None) -> list[Session]:
        """This client's open sessions (every client's, for an admin token)."""
        r = await self._call("ListSessions", pb.ListSessionsRequest(),
                             pb.ListSessionsResponse.FromString, timeout)
        return [session_from_proto(s) for s in r.sessions]

    async def close_session(self, session_id: str, *,
                            timeout: float | None = None) -> ClosedSession:
        """Closes a session."""
        r = await self._call("CloseSession", pb.CloseSessionRequest(session_id=session_id),
                             pb.CloseSessionResponse.FromString, timeout, session_id)
        return ClosedSession(session_id, int(r.frames))

    async def decide(self, session_id: str, frame: Frame, *,
                     timeout: float | None = None) -> Decision:
        """Decides on one JSON frame."""
        request = pb.DecideRequest(session_id=session_id, frame=_convert.frame_to_proto(frame))
        r = await self._call("Decide", request, pb.DecideResponse.FromString, timeout,
                             session_id)
        return decision_from_proto(r.decision)

    async def drive(self, session_id: str, frames: Iterable[Frame] | AsyncIterable[Frame], *,
                    timeout: float | None = None) -> AsyncIterator[Decision]:
        """Streams frames on one `Drive` stream and yields the decisions, in order: one per
        frame with the session's backlog "queue"; under the default ("latest") frames that
        arrive while one is decided are skipped and counted in `frames_skipped`."""
        async def requests() -> AsyncIterator[pb.DriveRequest]:
            if isinstance(frames, AsyncIterable):
                async for f in frames:
                    yield pb.DriveRequest(session_id=session_id,
                                          frame=_convert.frame_to_proto(f))
            else:
                for f in frames:
                    yield pb.DriveRequest(session_id=session_id,
                                          frame=_convert.frame_to_proto(f))
        stream = self.channel.stream_stream(SERVICE + "Drive",
                                            request_serializer=pb.DriveRequest.SerializeToString,
                                            response_deserializer=pb.DriveResponse.FromString)
        call = stream(requests(), metadata=routed(self.metadata, session_id), timeout=timeout)
        try:
            async for reply in call:
                yield decision_from_proto(reply.decision)
        except grpc.RpcError as e:
            raise from_grpc(e) from None
