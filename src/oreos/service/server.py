"""Running the app: uvicorn on a socket bound here, graceful shutdown on SIGTERM / Ctrl-C, or in a thread.

On SIGTERM (or the first Ctrl-C) the service stops admitting, answers the
requests still waiting for a worker with 503 at once, lets the running ones
finish (at most :data:`GRACE_S`) and closes the connections: the process is
gone within about 1.5 s. uvicorn then raises the signal again, so the
caller's own handler (or Python's ``KeyboardInterrupt``) sees it. Every way
out (SIGTERM or Ctrl-C while loading or serving, a failed load, a forced
exit) ends in :meth:`LocalizationService.close`, which removes the workers'
scratch folders (``/dev/shm/oreos-serve-PID-*``).

The connections run :mod:`oreos.service.connections` (a deadline for a
request's headers, a cap on open connections, answered with the service's
JSON 503 at the cap) with uvicorn's own limits: ``timeout_keep_alive``, h11's
largest header; the body's deadline is the app's.
"""

from __future__ import annotations

import logging
import signal
import socket
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

import uvicorn

from oreos.errors import ConfigError
from oreos.service.app import create_app
from oreos.service.connections import limited_protocol
from oreos.service.engine import LocalizationService

log = logging.getLogger(__name__)

GRACE_S = 1.0
"""How long running requests may take to finish after SIGTERM."""


def bind(host: str, port: int) -> socket.socket:
    """A socket listening on ``host:port`` (port 0: a free one); :class:`ConfigError` if it cannot be had."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except OSError as exc:
        raise ConfigError(f"--host {host}: cannot resolve it ({exc.strerror or exc})") from None
    family, kind, proto, _, addr = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if family == socket.AF_INET6:
            sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_V6ONLY, 1)
        sock.bind(addr)
        sock.listen(128)
    except OSError as exc:
        sock.close()
        raise ConfigError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.set_inheritable(True)
    return sock


def url_of(sock: socket.socket) -> str:
    host, port = sock.getsockname()[:2]
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


class _Server(uvicorn.Server):
    """uvicorn's server, also stopping the service's admission the moment a signal arrives."""

    def __init__(self, config: uvicorn.Config, service: LocalizationService) -> None:
        super().__init__(config)
        self._service = service
        self._stopping = False

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        if not self._stopping:  # in a thread: a signal handler must not wait for the pool's locks
            self._stopping = True
            threading.Thread(target=self._service.close, args=(GRACE_S,), name="oreos-stop", daemon=True).start()
        super().handle_exit(sig, frame)


def _uvicorn_config(service: LocalizationService, log_level: str) -> uvicorn.Config:
    # h11 whatever else is installed: httptools (uvicorn[standard]) answers a bad header itself, without the
    # service's one-line error, and measured no faster here (2 MB payloads: 2.9 vs 3.3 ms server CPU a request)
    cfg = service.config
    return uvicorn.Config(create_app(service), http=limited_protocol(cfg.header_timeout_s, cfg.max_connections),
                          log_level=log_level, access_log=False, lifespan="on",
                          timeout_graceful_shutdown=int(GRACE_S), timeout_keep_alive=cfg.keep_alive_s,
                          limit_concurrency=None, h11_max_incomplete_event_size=1024 * cfg.max_header_kb,
                          server_header=False)


def serve(service: LocalizationService, sock: socket.socket, *, log_level: str = "warning",
          stop_requested: Callable[[], bool] | None = None) -> None:
    """Serve on ``sock`` until SIGTERM / Ctrl-C or until the map fails to load (then ``service.state`` is
    ``failed``); starts loading the service first.

    A SIGTERM before uvicorn takes the signals over (or one the caller saw already: ``stop_requested()``)
    stops it too: it goes to the caller's handler and stops the server, which then shuts down at once.
    """
    server = _Server(_uvicorn_config(service, log_level), service)
    previous = signal.getsignal(signal.SIGTERM)

    def early(sig: int, frame: FrameType | None) -> None:
        server.handle_exit(sig, frame)
        if callable(previous):
            previous(sig, frame)

    main = threading.current_thread() is threading.main_thread()  # signals can only be set there
    if main:
        signal.signal(signal.SIGTERM, early)  # until uvicorn installs its own (it restores this one after)
    if stop_requested is not None and stop_requested():
        server.handle_exit(signal.SIGTERM, None)

    def failed(message: str) -> None:
        log.debug("the map could not be loaded: %s", message)  # the caller tells it (oreos serve: its error line)
        server.should_exit = True

    service.on_failed = failed
    if not service.load_started:
        service.start()
    try:
        server.run(sockets=[sock])
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)
        service.close(0.0)  # done already unless uvicorn was forced out (a second Ctrl-C): the scratch folders


class BackgroundServer:
    """The service on a loopback port in a thread of this process (tests, embedding); no signal handling.

    ``with BackgroundServer(service) as srv: OreosClient(srv.url)...``; the
    service is loaded first (in this thread) unless its loading was started already.
    """

    def __init__(self, service: LocalizationService, host: str = "127.0.0.1", port: int = 0,
                 log_level: str = "warning") -> None:
        self.service = service
        self.sock = bind(host, port)
        self.url = url_of(self.sock)
        self._server = _Server(_uvicorn_config(service, log_level), service)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self.sock]},
                                        name="oreos-serve", daemon=True)

    def start(self) -> BackgroundServer:
        if not self.service.load_started:
            self.service.load_now()
        self._thread.start()
        while not self._server.started and self._thread.is_alive():
            self._thread.join(0.01)
        return self

    def stop(self, timeout_s: float = 10.0) -> None:
        self.service.close(GRACE_S)
        self._server.should_exit = True
        self._thread.join(timeout_s)
        self.sock.close()
        self.service.close(0.0)

    def __enter__(self) -> BackgroundServer:
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()
