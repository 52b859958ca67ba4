"""The REST client, standard library only: `with RestClient("http://127.0.0.1:8080") as c:`.

The same calls, results and errors as `GrpcClient`.
"""
from __future__ import annotations

import json
import socket
import ssl
import urllib.error
import urllib.request
from types import TracebackType
from typing import Any

from .errors import DeadlineExceeded, Unavailable, from_rest
from .grpc_client import SESSION_HEADER
from .types import ClosedSession, Decision, Frame, PlannerInfo, Session, SessionRequest

__all__ = ["RestClient"]


def _seconds(retry_after: str | None) -> float | None:
    """A `Retry-After` header's delay in seconds (None for an HTTP date or garbage)."""
    try:
        return None if retry_after is None else float(retry_after)
    except ValueError:
        return None


class RestClient:
    """A REST client. For an `https://` base, `cafile` names the PEM file of the CA to
    trust (default: the system's); with `token` it sends `Authorization: Bearer TOKEN`;
    `timeout` is every call's default in seconds."""

    def __init__(self, base: str, *, token: str | None = None, cafile: str | None = None,
                 timeout: float | None = 10.0) -> None:
        self.base = base.rstrip("/")
        self.headers = {"content-type": "application/json", "accept": "application/json"}
        if token:
            self.headers["authorization"] = f"Bearer {token}"
        self.context = ssl.create_default_context(cafile=cafile) if cafile else None
        self.timeout = timeout

    def __enter__(self) -> RestClient:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 trace: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Nothing to release: each call has its own connection."""

    def _call(self, method: str, path: str, body: Any = None,
              timeout: float | None = None, session: str | None = None) -> Any:
        data = None if body is None else json.dumps(body, allow_nan=True).encode()
        headers = {**self.headers, SESSION_HEADER: session} if session else self.headers
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers=headers)
        limit = self.timeout if timeout is None else timeout
        try:
            with urllib.request.urlopen(req, context=self.context, timeout=limit) as r:
                return json.load(r)
        except urllib.error.HTTPError as e:
            try:
                err = json.load(e).get("error", {})
            except (ValueError, AttributeError):
                err = {}
            raise from_rest(e.code, err.get("code"), err.get("message"),
                            _seconds(e.headers.get("retry-after"))) from None
        except (socket.timeout, TimeoutError):
            raise DeadlineExceeded(f"no answer within {limit} s") from None
        except urllib.error.URLError as e:
            if isinstance(e.reason, (socket.timeout, TimeoutError)):
                raise DeadlineExceeded(f"no answer within {limit} s") from None
            raise Unavailable(str(e.reason)) from None
        except OSError as e:
            raise Unavailable(str(e)) from None

    def planners(self, *, timeout: float | None = None) -> list[PlannerInfo]:
        """The planners the service offers, with their defaults."""
        return [PlannerInfo.from_json(p) for p in self._call("GET", "/v1/planners",
                                                             timeout=timeout)]

    def create_session(self, request: SessionRequest, *,
                       timeout: float | None = None) -> Session:
        """Opens a session from a JSON session request."""
        return Session.from_json(self._call("POST", "/v1/sessions", request, timeout,
                                            request.get("session_id")))

    def session(self, session_id: str, *, timeout: float | None = None) -> Session:
        """One of this client's sessions."""
        return Session.from_json(self._call("GET", f"/v1/sessions/{session_id}",
                                            timeout=timeout, session=session_id))

    def list_sessions(self, *, timeout: float | None = None) -> list[Session]:
        """This client's open sessions (every client's, for an admin token)."""
        return [Session.from_json(s) for s in self._call("GET", "/v1/sessions",
                                                         timeout=timeout)]

    def close_session(self, session_id: str, *, timeout: float | None = None) -> ClosedSession:
        """Closes a session."""
        return ClosedSession.from_json(self._call("DELETE", f"/v1/sessions/{session_id}",
                                                  timeout=timeout, session=session_id))

    def decide(self, session_id: str, frame: Frame, *,
               timeout: float | None = None) -> Decision:
        """Decides on one JSON frame."""
        return Decision.from_json(self._call("POST", f"/v1/sessions/{session_id}/frames",
                                             frame, timeout, session_id))


