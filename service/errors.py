"""Every error the service reports, and the one table mapping each to HTTP and gRPC.

HTTP errors are JSON ``{"error": {"code": <kind>, "message": <text>}}``; gRPC
errors carry the same message as the status details.  The kind's value is also
the ``reason`` label of ``grasp_rejections_total``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import grpc


class ErrorKind(StrEnum):
    """What went wrong; the value is the JSON ``code`` and the metrics label."""

    BODY_TOO_LARGE = "body_too_large"
    UNSUPPORTED_MEDIA_TYPE = "unsupported_media_type"
    BAD_IMAGE = "bad_image"
    TOO_MANY_PIXELS = "too_many_pixels"
    INVALID_ARGUMENT = "invalid_argument"
    NOT_FOUND = "not_found"
    QUEUE_FULL = "queue_full"
    DEADLINE_EXCEEDED = "deadline_exceeded"
    NOT_READY = "not_ready"
    UNAUTHENTICATED = "unauthenticated"
    TOO_MANY_CONNECTIONS = "too_many_connections"
    REQUEST_TIMEOUT = "request_timeout"
    INTERNAL = "internal"


@dataclass(frozen=True)
class Mapping:
    """How one error kind is reported on each protocol."""

    http_status: int
    grpc_code: grpc.StatusCode


# The one table.  BODY_TOO_LARGE is RESOURCE_EXHAUSTED on gRPC as gRPC's own
# message-size limit reports it; QUEUE_FULL tells clients to retry later.  TOO_MANY_CONNECTIONS: a new
# connection over the connection budget with none to shed (service.connections); on gRPC, a call over
# grpc_max_concurrent_rpcs (gRPC's own answer is that code).  REQUEST_TIMEOUT: a request that did not
# arrive within its receipt deadlines; on gRPC, the handshake deadline or a stream that stopped reading.
ERROR_TABLE: dict[ErrorKind, Mapping] = {
    ErrorKind.BODY_TOO_LARGE: Mapping(413, grpc.StatusCode.RESOURCE_EXHAUSTED),
    ErrorKind.UNSUPPORTED_MEDIA_TYPE: Mapping(415, grpc.StatusCode.INVALID_ARGUMENT),
    ErrorKind.BAD_IMAGE: Mapping(400, grpc.StatusCode.INVALID_ARGUMENT),
    ErrorKind.TOO_MANY_PIXELS: Mapping(413, grpc.StatusCode.INVALID_ARGUMENT),
    ErrorKind.INVALID_ARGUMENT: Mapping(422, grpc.StatusCode.INVALID_ARGUMENT),
    ErrorKind.NOT_FOUND: Mapping(404, grpc.StatusCode.NOT_FOUND),
    ErrorKind.QUEUE_FULL: Mapping(429, grpc.StatusCode.RESOURCE_EXHAUSTED),
    ErrorKind.DEADLINE_EXCEEDED: Mapping(504, grpc.StatusCode.DEADLINE_EXCEEDED),
    ErrorKind.NOT_READY: Mapping(503, grpc.StatusCode.UNAVAILABLE),
    ErrorKind.UNAUTHENTICATED: Mapping(401, grpc.StatusCode.UNAUTHENTICATED),
    ErrorKind.TOO_MANY_CONNECTIONS: Mapping(503, grpc.StatusCode.RESOURCE_EXHAUSTED),
    ErrorKind.REQUEST_TIMEOUT: Mapping(408, grpc.StatusCode.DEADLINE_EXCEEDED),
    ErrorKind.INTERNAL: Mapping(500, grpc.StatusCode.INTERNAL),
}

# Kinds that say "try again later": HTTP adds Retry-After, gRPC the retry-after metadata.
RETRYABLE = frozenset({ErrorKind.QUEUE_FULL, ErrorKind.NOT_READY, ErrorKind.TOO_MANY_CONNECTIONS})
# HTTP 401 names the scheme to use (RFC 6750).
CHALLENGE = {"WWW-Authenticate": 'Bearer realm="grasp"'}


class ServiceError(Exception):
    """An error with a kind from :data:`ERROR_TABLE` and a message naming the problem."""

    def __init__(self, kind: ErrorKind, message: str, retry_after_s: int | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.message = message
        self.retry_after_s = retry_after_s

    @property
    def http_status(self) -> int:
        return ERROR_TABLE[self.kind].http_status

    @property
    def grpc_code(self) -> grpc.StatusCode:
        return ERROR_TABLE[self.kind].grpc_code

    def to_json(self) -> dict:
        """The HTTP error body."""
        return {"error": {"code": self.kind.value, "message": self.message}}

    def http_headers(self) -> dict[str, str]:
        """``Retry-After`` for the retryable kinds, ``WWW-Authenticate`` for a missing or wrong token."""
        if self.kind in RETRYABLE and self.retry_after_s is not None:
            return {"Retry-After": str(self.retry_after_s)}
        if self.kind is ErrorKind.UNAUTHENTICATED:
            return dict(CHALLENGE)
        return {}
