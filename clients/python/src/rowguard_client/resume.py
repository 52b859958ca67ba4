"""A session that survives a lost replica: `ResumingSession(client, request)`.

It chooses its own id, so that a proxy routes its creation by the `x-rowguard-session`
header as it routes every later call, and keeps its last frames. When the session is gone
(`NotFound` after a restart or a re-hash, `Unavailable` while a replica is down), it
re-creates the session with the same id and request, replays the kept frames and decides
the frame at hand, so that the caller sees a decision, not the failure. Decisions of the
re-created session are marked `resumed=True` until as many frames have been decided as
were replayed (docs/DEPLOY.md "Failover").
"""
from __future__ import annotations

import dataclasses
import secrets
import time
from collections import deque
from types import TracebackType
from typing import Callable, Protocol, TypeVar

from .errors import AlreadyExists, NotFound, Unavailable
from .types import ClosedSession, Decision, Frame, Session, SessionRequest

__all__ = ["ResumingSession", "DEFAULT_HISTORY", "new_session_id"]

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


class ResumingSession:
    """A session of `client` that re-creates itself where its id routes when it is lost.

    `history` frames are kept for the replay (0: re-create with none); `resume_timeout`
    bounds, in seconds, how long one frame may take to resume before the failure is the
    caller's."""

    def __init__(self, client: SessionClient, request: SessionRequest, *,
                 history: int = DEFAULT_HISTORY, resume_timeout: float = 10.0) -> None:
        if history < 0:
            raise ValueError(f"history: {history} is negative")
        self.client = client
        self.request: SessionRequest = {**request}
        self.request.setdefault("session_id", new_session_id())
        self.session_id = self.request["session_id"]
        self.resume_timeout = resume_timeout
        self.history: deque[Frame] = deque(maxlen=history)
        self.recreated = 0
        self._marked = 0
        self._retrying(self._create_once)

    def __enter__(self) -> ResumingSession:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def _create_once(self) -> None:
        try:
            self.client.create_session(self.request)
        except AlreadyExists:
            # An earlier try made it before its answer was lost.
            pass

    def _retrying(self, call: Callable[[], T]) -> T:
        """`call`, tried again while the replica is unavailable, up to the resume timeout."""
        start, wait = time.monotonic(), 0.01
        while True:
            try:
                return call()
            except Unavailable:
                if time.monotonic() - start > self.resume_timeout:
                    raise
                time.sleep(wait)
                wait = min(wait * 2, 0.25)

    def decide(self, frame: Frame, *, timeout: float | None = None) -> Decision:
        """Decides `frame`, resuming the session elsewhere if it was lost."""
        try:
            decision = self._retrying(
                lambda: self.client.decide(self.session_id, frame, timeout=timeout))
        except NotFound:
            decision = self._recreate(frame, timeout)
        self.history.append(frame)
        resumed = self._marked > 0
        self._marked = max(self._marked - 1, 0)
        return dataclasses.replace(decision, resumed=True) if resumed else decision

    def _recreate(self, frame: Frame, timeout: float | None) -> Decision:
        """Re-creates the session, replays the kept frames and decides `frame`."""
        self._retrying(self._create_once)
        self.recreated += 1
        for kept in list(self.history):
            self._retrying(lambda: self.client.decide(self.session_id, kept, timeout=timeout))
        self._marked = max(len(self.history), 1)
        return self._retrying(
            lambda: self.client.decide(self.session_id, frame, timeout=timeout))

    def close(self) -> None:
        """Closes the session where it lives now; one lost with its replica is closed
        already."""
        try:
            self._retrying(lambda: self.client.close_session(self.session_id))
        except (NotFound, Unavailable):
            pass
