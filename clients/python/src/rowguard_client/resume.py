"""A session that survives a lost replica: `ResumingSession(client, request)` over
`GrpcClient` or `RestClient`, `AsyncResumingSession` over `AsyncGrpcClient`.

It chooses its own id, so that a proxy routes its creation by the `x-rowguard-session`
header as it routes every later call, and keeps its last frames. When the session is gone
(`NotFound` after a restart or a re-hash, `Unavailable` while a replica is down), it
re-creates the session with the same id and request, replays the kept frames and decides
the frame at hand, so that the caller sees a decision, not the failure. A re-creation
refused at capacity (`ResourceExhausted` "at capacity": the replica it lands on has no
room yet) is tried again after the server's `Retry-After`, within the resume timeout. Decisions of the
re-created session are marked `resumed=True` until as many frames have been decided as
were replayed (docs/DEPLOY.md "Failover").
"""
from __future__ import annotations

import asyncio
import dataclasses
import functools
import random
import secrets
import time
from collections import deque
from types import TracebackType
from typing import Awaitable, Callable, Protocol, TypeVar

from .errors import AlreadyExists, NotFound, ResourceExhausted, Unavailable
from .types import ClosedSession, Decision, Frame, Session, SessionRequest

__all__ = ["ResumingSession", "AsyncResumingSession", "DEFAULT_HISTORY", "new_session_id"]

T = TypeVar("T")

# Frames kept for a replay, as rowguard-load keeps: with them a re-created session agrees
# again with an uninterrupted one within 2 frames on average (tests/failover.rs).
DEFAULT_HISTORY = 16


def new_session_id() -> str:
    """A new session id: 128 random bits as 32 lowercase hex digits."""
    return secrets.token_hex(16)


class SessionClient(Protocol):
    """What a `ResumingSession` needs of a client: `GrpcClient` and `RestClient` have it."""

    def create_session(self, request: SessionRequest, *,
                       timeout: float | None = None) -> Session: ...

    def decide(self, session_id: str, frame: Frame, *,
               timeout: float | None = None) -> Decision: ...

    def close_session(self, session_id: str, *,
                      timeout: float | None = None) -> ClosedSession: ...


class AsyncSessionClient(Protocol):
    """What an `AsyncResumingSession` needs of a client: `AsyncGrpcClient` has it."""

    async def create_session(self, request: SessionRequest, *,
                             timeout: float | None = None) -> Session: ...

    async def decide(self, session_id: str, frame: Frame, *,
                     timeout: float | None = None) -> Decision: ...

    async def close_session(self, session_id: str, *,
                            timeout: float | None = None) -> ClosedSession: ...


class _Kept:
    """The bookkeeping both kinds of session share: the request with its id, the kept
    frames, and how many decisions are still to be marked resumed."""

    def __init__(self, request: SessionRequest, history: int, resume_timeout: float) -> None:
        if history < 0:
            raise ValueError(f"history: {history} is negative")
        self.request: SessionRequest = {**request}
        self.request.setdefault("session_id", new_session_id())
        self.session_id = self.request["session_id"]
        self.resume_timeout = resume_timeout
        self.history: deque[Frame] = deque(maxlen=history)
        self.recreated = 0
        self._marked = 0
        self._creates = 0

    def _tried_before(self) -> bool:
        """Whether this session was created (or tried) before: then an `AlreadyExists` is
        its own session, made by a try whose answer was lost; on the first try it is
        someone else's."""
        self._creates += 1
        return self._creates > 1

    def _replaying(self) -> list[Frame]:
        """The frames to replay into a re-created session (which marks what follows)."""
        self.recreated += 1
        self._marked = max(len(self.history), 1)
        return list(self.history)

    def _decided(self, frame: Frame, decision: Decision) -> Decision:
        self.history.append(frame)
        resumed = self._marked > 0
        self._marked = max(self._marked - 1, 0)
        return dataclasses.replace(decision, resumed=True) if resumed else decision



def _after_refusal(error: ResourceExhausted, since: float, limit: float) -> float:
    """How long to wait before re-creating again after `error`, a refusal at capacity:
    the server's `Retry-After` (1 s) and up to half as long again, at random, so that
    sessions refused together do not come back together. `error` is raised when it is
    another refusal (a rate or session limit) or `limit` seconds have passed `since`."""
    if "at capacity" not in str(error) or time.monotonic() - since > limit:
        raise error
    return 1.0 + random.random() / 2.0


class _Backoff:
    """The pauses between tries after `Unavailable`, 10 ms doubling to 250 ms; the error
    is raised once `limit` seconds have passed."""

    def __init__(self, limit: float) -> None:
        self.start, self.limit, self.wait = time.monotonic(), limit, 0.01

    def __call__(self, error: Unavailable) -> float:
        if time.monotonic() - self.start > self.limit:
            raise error
        wait, self.wait = self.wait, min(self.wait * 2, 0.25)
        return wait


class ResumingSession(_Kept):
    """A session of `client` that re-creates itself where its id routes when it is lost.

    `history` frames are kept for the replay (0: re-create with none); `resume_timeout`
    bounds, in seconds, how long one frame may take to resume before the failure is the
    caller's."""

    def __init__(self, client: SessionClient, request: SessionRequest, *,
                 history: int = DEFAULT_HISTORY, resume_timeout: float = 10.0) -> None:
        super().__init__(request, history, resume_timeout)
        self.client = client
        self._retrying(self._create)

    def __enter__(self) -> ResumingSession:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def _retrying(self, call: Callable[[], T]) -> T:
        next_wait = _Backoff(self.resume_timeout)
        while True:
            try:
                return call()
            except Unavailable as e:
                time.sleep(next_wait(e))

    def _create(self) -> None:
        tried = self._tried_before()
        try:
            self.client.create_session(self.request)
        except AlreadyExists:
            if not tried:
                raise

    def decide(self, frame: Frame, *, timeout: float | None = None) -> Decision:
        """Decides `frame`, resuming the session elsewhere if it was lost."""
        def once(f: Frame = frame) -> Decision:
            return self.client.decide(self.session_id, f, timeout=timeout)
        try:
            decision = self._retrying(once)
        except NotFound:
            since = time.monotonic()
            while True:
                try:
                    self._retrying(self._create)
                    break
                except ResourceExhausted as e:
                    time.sleep(_after_refusal(e, since, self.resume_timeout))
            for kept in self._replaying():
                self._retrying(functools.partial(once, kept))
            decision = self._retrying(once)
        return self._decided(frame, decision)

    def close(self) -> None:
        """Closes the session where it lives now; one lost with its replica is closed
        already."""
        try:
            self._retrying(lambda: self.client.close_session(self.session_id))
        except (NotFound, Unavailable):
            pass


class AsyncResumingSession(_Kept):
    """`ResumingSession` on asyncio: `session = await AsyncResumingSession.open(client,
    request)`."""

    def __init__(self, client: AsyncSessionClient, request: SessionRequest, *,
                 history: int = DEFAULT_HISTORY, resume_timeout: float = 10.0) -> None:
        super().__init__(request, history, resume_timeout)
        self.client = client

    @classmethod
    async def open(cls, client: AsyncSessionClient, request: SessionRequest, *,
                   history: int = DEFAULT_HISTORY,
                   resume_timeout: float = 10.0) -> AsyncResumingSession:
        """Opens the session."""
        s = cls(client, request, history=history, resume_timeout=resume_timeout)
        await s._retrying(s._create)
        return s

    async def __aenter__(self) -> AsyncResumingSession:
        return self

    async def __aexit__(self, kind: type[BaseException] | None, error: BaseException | None,
                        trace: TracebackType | None) -> None:
        await self.close()

    async def _retrying(self, call: Callable[[], Awaitable[T]]) -> T:
        next_wait = _Backoff(self.resume_timeout)
        while True:
            try:
                return await call()
            except Unavailable as e:
                await asyncio.sleep(next_wait(e))

    async def _create(self) -> None:
        tried = self._tried_before()
        try:
            await self.client.create_session(self.request)
        except AlreadyExists:
            if not tried:
                raise

    async def decide(self, frame: Frame, *, timeout: float | None = None) -> Decision:
        """Decides `frame`, resuming the session elsewhere if it was lost."""
        def once(f: Frame = frame) -> Awaitable[Decision]:
            return self.client.decide(self.session_id, f, timeout=timeout)
        try:
            decision = await self._retrying(once)
        except NotFound:
            since = time.monotonic()
            while True:
                try:
                    await self._retrying(self._create)
                    break
                except ResourceExhausted as e:
                    await asyncio.sleep(_after_refusal(e, since, self.resume_timeout))
            for kept in self._replaying():
                await self._retrying(functools.partial(once, kept))
            decision = await self._retrying(once)
        return self._decided(frame, decision)

    async def close(self) -> None:
        """Closes the session where it lives now; one lost with its replica is closed
        already."""
        try:
            await self._retrying(lambda: self.client.close_session(self.session_id))
        except (NotFound, Unavailable):
            pass
