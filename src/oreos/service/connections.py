"""The connections of ``oreos serve``: uvicorn's h11 protocol with a deadline for a request's headers and a cap.

uvicorn closes an idle keep-alive connection some seconds after its last
answer (``timeout_keep_alive``), but never one that sends no request at all,
nor one that sends its headers a byte at a time (each byte cancels that
timer): such connections stayed open for good (1,100 idle ones, 320 slow
ones in a test of the issue). :func:`limited_protocol` makes the protocol
class the server runs: a connection must send a request's headers whole
within ``header_timeout_s`` of its opening or of its previous answer, else
it is closed; and a connection beyond ``max_connections`` open ones is
closed at once. The body has a deadline of its own, in the app
(:func:`oreos.service.app.read_body`: 408).
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from typing import Any, ClassVar

import h11
from uvicorn.protocols.http.h11_impl import H11Protocol

from oreos.service.errors import Busy

log = logging.getLogger(__name__)

WARN_EVERY_S = 10.0
"""Connections refused for the cap are logged at most once in this many seconds (a flood is one line)."""


class LimitedH11Protocol(H11Protocol):
    """uvicorn's h11 protocol, closing a connection whose request headers are late and one beyond the cap."""

    header_timeout_s: ClassVar[float] = 10.0
    max_connections: ClassVar[int | None] = None
    _last_warned: ClassVar[float] = -float("inf")
    _refused: ClassVar[int] = 0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._header_timer: asyncio.TimerHandle | None = None
        self._waits = 0
        """Counts the waits for a request's headers, so that a timer of an earlier one does nothing."""
        self._app = self.app
        self.app = self._app_or_full  # uvicorn calls self.app for each request of this connection

    async def _app_or_full(self, scope: Any, receive: Any, send: Any) -> None:
        """The app, or, while the server holds the most connections allowed, the service's JSON 503 (uvicorn's
        own ``limit_concurrency`` answered in plain text, unlike every other error of the service)."""
        cap = self.max_connections
        if cap is None or scope.get("type") != "http" or len(self.connections) < cap:
            await self._app(scope, receive, send)
            return
        body = json.dumps({"error": f"the server holds {cap} open connections, the most allowed; retry later",
                           "status": Busy.word}).encode()
        await send({"type": "http.response.start", "status": Busy.http_status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"retry-after", str(math.ceil(Busy.retry_after_s or 1.0)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body, "more_body": False})

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        cap = self.max_connections
        if cap is not None and len(self.connections) > cap:
            self._refuse(cap)
            transport.close()
            return
        self._wait_for_headers()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_header_timer()
        super().connection_lost(exc)

    def on_response_complete(self) -> None:
        super().on_response_complete()
        if not self.transport.is_closing():
            self._wait_for_headers()  # the next request's headers are due as the first one's were

    def _wait_for_headers(self) -> None:
        self._cancel_header_timer()
        self._waits += 1
        self._header_timer = self.loop.call_later(self.header_timeout_s, self._headers_late, self._waits)

    def _cancel_header_timer(self) -> None:
        if self._header_timer is not None:
            self._header_timer.cancel()
            self._header_timer = None

    def _headers_late(self, wait: int) -> None:
        self._header_timer = None
        if wait != self._waits or self.transport.is_closing():
            return
        if self.conn.their_state is h11.IDLE:  # no request, or its headers still coming
            client = "%s:%d" % self.client if self.client else "a client"
            log.debug("%s sent no request headers within %g s; connection closed", client, self.header_timeout_s)
            self.transport.close()

    @classmethod
    def _refuse(cls, cap: int) -> None:  # the counters live on the class made by limited_protocol
        now = time.monotonic()
        cls._refused += 1
        if now - cls._last_warned >= WARN_EVERY_S:
            log.warning("%d open connections, the most allowed (max_connections): closed %d new one(s)",
                        cap, cls._refused)
            cls._last_warned, cls._refused = now, 0


def limited_protocol(header_timeout_s: float, max_connections: int | None) -> type[LimitedH11Protocol]:
    """A protocol class for ``uvicorn.Config(http=...)`` with these limits (a class of its own: one server's
    limits and counters are not another's)."""
    return type("LimitedH11Protocol", (LimitedH11Protocol,),
                {"header_timeout_s": float(header_timeout_s), "max_connections": max_connections,
                 "_last_warned": -float("inf"), "_refused": 0})
