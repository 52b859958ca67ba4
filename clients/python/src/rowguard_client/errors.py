"""One exception hierarchy for both transports: every failure is a `RowguardError` whose
`.code` is the service's stable error code (`invalid_argument`, `not_found`, ...), the same
whether the call went over gRPC or REST."""
from __future__ import annotations

import grpc

__all__ = [
    "RowguardError", "InvalidArgument", "NotFound", "ResourceExhausted", "DeadlineExceeded",
    "Unavailable", "Unauthenticated", "Internal", "from_grpc", "from_rest",
]


class RowguardError(Exception):
    """A call the service (or this client, checking a request before sending it) refused.

    `code` is the stable error code, `message` the service's words (it names the field at
    fault), `http_status` the REST status (None over gRPC), `grpc_status` the gRPC status
    (None over REST), `retry_after_s` how long to wait before retrying, where the service
    said."""

    code = "unknown"

    def __init__(self, message: str, *, http_status: int | None = None,
                 grpc_status: grpc.StatusCode | None = None,
                 retry_after_s: float | None = None) -> None:
        super().__init__(f"{self.code}: {message}")
        self.message = message
        self.http_status = http_status
        self.grpc_status = grpc_status
        self.retry_after_s = retry_after_s


class InvalidArgument(RowguardError, ValueError):
    """The request is malformed; the message names the field."""
    code = "invalid_argument"


class NotFound(RowguardError, LookupError):
    """No such session (or it belongs to another client)."""
    code = "not_found"


class AlreadyExists(RowguardError):
    """A session with the id the caller chose is open already."""
    code = "already_exists"


class Aborted(RowguardError):
    """The frame was superseded by a newer frame of its session while it waited, and the
    session's backlog is "latest": the newer one is decided, this one never is."""
    code = "aborted"


class ResourceExhausted(RowguardError):
    """A limit was reached: sessions, frame rate, message size."""
    code = "resource_exhausted"


class DeadlineExceeded(RowguardError, TimeoutError):
    """The call took longer than its timeout (the client's or the service's)."""
    code = "deadline_exceeded"


class Unavailable(RowguardError, ConnectionError):
    """The service cannot be reached, or is shutting down."""
    code = "unavailable"


class Unauthenticated(RowguardError, PermissionError):
    """A missing or wrong bearer token."""
    code = "unauthenticated"


class Internal(RowguardError):
    """A fault of the service's, or a status this client does not know."""
    code = "internal"


_BY_CODE: dict[str, type[RowguardError]] = {
    c.code: c for c in (InvalidArgument, NotFound, AlreadyExists, Aborted, ResourceExhausted,
                        DeadlineExceeded, Unavailable, Unauthenticated, Internal)
}


def _class_of(code: str) -> type[RowguardError]:
    return _BY_CODE.get(code, Internal)


def from_grpc(error: grpc.RpcError) -> RowguardError:
    """The `RowguardError` of a failed gRPC call."""
    # Sync calls raise a grpc.Call, async ones a grpc.aio.AioRpcError: both have these.
    code_of, details_of = getattr(error, "code", None), getattr(error, "details", None)
    status = code_of() if callable(code_of) else None
    details = details_of() if callable(details_of) else str(error)
    if not isinstance(status, grpc.StatusCode):
        status = grpc.StatusCode.UNKNOWN
    code = str(status.name).lower()
    return _class_of(code)(str(details or code), grpc_status=status)


def from_rest(status: int, code: str | None, message: str | None,
              retry_after_s: float | None = None) -> RowguardError:
    """The `RowguardError` of a REST error answer (its status and JSON body)."""
    if code is None:
        code = {400: "invalid_argument", 401: "unauthenticated", 404: "not_found",
                409: "already_exists", 413: "resource_exhausted", 429: "resource_exhausted", 503: "unavailable",
                504: "deadline_exceeded"}.get(status, "internal")
    return _class_of(code)(message or f"HTTP {status}", http_status=status,
                           retry_after_s=retry_after_s)
