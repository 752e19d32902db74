"""The errors of the service, one class an HTTP status: raised by the server's code and rebuilt by the client.

Every one is an :class:`~oreos.errors.OreosError` with a one-line message;
the server answers it as ``{"error": message, "status": code_word}`` with
its HTTP status (and ``Retry-After`` for the ``503`` ones).
"""

from __future__ import annotations

from typing import ClassVar

from oreos.errors import OreosError


class ServiceError(OreosError):
    """An error of ``oreos serve`` or of a request to it; ``http_status`` is what the server answers."""

    http_status: ClassVar[int] = 500
    word: ClassVar[str] = "internal_error"
    retry_after_s: float | None = None
    received_status: int | None = None
    """On the client: the HTTP status the server answered (None: no answer)."""

    def __init__(self, message: str, *, retry_after_s: float | None = None) -> None:
        super().__init__(" ".join(str(message).split()))  # one line, whatever the cause said
        if retry_after_s is not None:
            self.retry_after_s = retry_after_s


class BadRequest(ServiceError):
    """The request is malformed: no scan, no file name, a bad option."""

    http_status = 400
    word = "bad_request"


class UnreadableScan(BadRequest):
    """The payload is no readable scan (the reader's message, naming the client's file name)."""

    word = "unreadable"


class Unauthorized(ServiceError):
    """A token is required and the request has none, or another one."""

    http_status = 401
    word = "unauthorized"


class RequestTimeout(ServiceError):
    """The request's body did not arrive whole within ``ServiceConfig.body_timeout_s`` (a slow or stalled client)."""

    http_status = 408
    word = "request_timeout"


class PayloadTooLarge(ServiceError):
    http_status = 413
    word = "too_large"


class UnsupportedMediaType(ServiceError):
    http_status = 415
    word = "unsupported_media_type"


class Busy(ServiceError):
    """Every worker is busy and the queue is full (``Retry-After`` says when to try again)."""

    http_status = 503
    word = "busy"
    retry_after_s = 1.0


class NotReady(ServiceError):
    """The map is still loading, failed to load, or the service is stopping."""

    http_status = 503
    word = "not_ready"
    retry_after_s = 1.0


class DeadlineExceeded(ServiceError):
    """No answer within the per-request timeout (queue wait included)."""

    http_status = 504
    word = "timeout"


ERRORS_BY_WORD: dict[str, type[ServiceError]] = {
    cls.word: cls for cls in (ServiceError, BadRequest, UnreadableScan, Unauthorized, RequestTimeout,
                              PayloadTooLarge, UnsupportedMediaType, Busy, NotReady, DeadlineExceeded)
}
"""For the client: the ``status`` word of an error body back to its class."""
