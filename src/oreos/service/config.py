"""The options of ``oreos serve``, checked once (a bad value is a :class:`~oreos.errors.ConfigError`)."""

from __future__ import annotations

import ipaddress
import math
import socket
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from oreos.errors import ConfigError

DEFAULT_PORT = 8765
MAX_WORKERS = 64


def is_loopback(host: str) -> bool:
    """Whether ``host`` only listens on this machine (``127.0.0.0/8``, ``::1``, ``localhost``)."""
    if host.lower() in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        pass
    try:  # a host name: loopback only if every address it names is
        infos = socket.getaddrinfo(host, None)
    except OSError:
        return False
    return bool(infos) and all(ipaddress.ip_address(str(i[4][0]).split("%")[0]).is_loopback for i in infos)


@dataclass(frozen=True)
class ServiceConfig:
    """What ``oreos serve`` was asked for; see ``oreos serve --help`` for each option."""

    map_dir: Path
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    """0: any free port (the URL printed at start names it)."""
    workers: int = 2
    """Threads running the localizer (the network at one thread each: ONNX Runtime, or torch for a model it cannot run)."""
    queue: int = 8
    """Requests admitted beyond the running ones; more than ``workers + queue`` at once get 503."""
    timeout_s: float = 10.0
    """Deadline of one request from its admission (queue wait included): 504 after it."""
    token: str | None = None
    """Required as ``Authorization: Bearer TOKEN`` on /localize, /map and /openapi.json (then /docs and /redoc are
    off); mandatory off loopback."""
    k: int = 5
    """Candidate places verified by ICP (a request may ask for another with ``?k=``)."""
    max_mb: float = 64.0
    """Largest scan accepted (413 above)."""
    weights: Path | None = None
    index: str = "auto"
    retry_after_s: float = 1.0
    """``Retry-After`` of a 503."""
    processes: bool = False
    """Each worker thread drives a child process with its own localizer (the map's memory once a worker):
    the localizer holds the GIL for much of its work, so threads do not add throughput."""
    cache_mb: float | None = None
    """Prepared map places each worker keeps (``LocalizerConfig.cache_mb``; None: its default). A map
    place not in it is prepared for ICP on its way (5-10 ms CPU): a map held whole needs about 1.8 MB a place
    of a simulated HDL-64E map, once a worker."""
    preload: int = 0
    """Map places prepared at start (within ``cache_mb``)."""
    header_timeout_s: float = 10.0
    """A connection must send a request's headers whole within this of its opening (or of its previous
    answer): else it is closed (slow or idle clients hold no connection for long)."""
    body_timeout_s: float = 60.0
    """A request's body must arrive whole within this of its headers: else 408 and the connection is closed
    (a 64 MiB scan at 1.1 MB/s, a 2 MB one at 35 kB/s)."""
    keep_alive_s: float = 5.0
    """An idle keep-alive connection is closed this long after its last answer (uvicorn's ``timeout_keep_alive``)."""
    max_connections: int = 256
    """Open connections at most: one more is closed at once, and while this many are open a request gets 503
    (uvicorn's ``limit_concurrency``). Admission (``workers + queue``) bounds the work; this bounds the sockets."""
    max_header_kb: int = 16
    """Largest request line and headers, in KiB (h11's ``max_incomplete_event_size``): more is a 400."""

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must be in 0..65535, got {self.port}")
        if not 1 <= self.workers <= MAX_WORKERS:
            raise ConfigError(f"--workers must be in 1..{MAX_WORKERS}, got {self.workers}")
        if self.queue < 0:
            raise ConfigError(f"--queue must be >= 0, got {self.queue}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ConfigError(f"--timeout-s must be a positive number of seconds, got {self.timeout_s}")
        if not (math.isfinite(self.max_mb) and self.max_mb > 0):
            raise ConfigError(f"--max-mb must be a positive number, got {self.max_mb}")
        if self.k < 1:
            raise ConfigError(f"--k must be >= 1, got {self.k}")
        if not (math.isfinite(self.retry_after_s) and self.retry_after_s >= 0):
            raise ConfigError(f"retry_after_s must be >= 0, got {self.retry_after_s}")
        if self.cache_mb is not None and not (math.isfinite(self.cache_mb) and self.cache_mb >= 0):
            raise ConfigError(f"--cache-mb must be a number >= 0, got {self.cache_mb}")
        if self.preload < 0:
            raise ConfigError(f"--preload must be >= 0, got {self.preload}")
        for name in ("header_timeout_s", "body_timeout_s", "keep_alive_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ConfigError(f"{name} must be a positive number of seconds, got {value}")
        if self.max_connections < 1:
            raise ConfigError(f"max_connections must be >= 1, got {self.max_connections}")
        if self.max_header_kb < 1:
            raise ConfigError(f"max_header_kb must be >= 1, got {self.max_header_kb}")
        if self.token is not None:
            if not self.token or any(c.isspace() or not c.isprintable() for c in self.token):
                raise ConfigError("--token must be a non-empty string without spaces or control characters")
            if len(self.token) < 16:
                raise ConfigError(f"--token is {len(self.token)} characters long; use at least 16 "
                                  "(e.g. python -c 'import secrets; print(secrets.token_urlsafe())')")
        if self.token is None and not is_loopback(self.host):
            raise ConfigError(f"--host {self.host} is not a loopback address: anyone who reaches it could use the "
                              "service, so --token is required (or $OREOS_SERVE_TOKEN)")

    def localizer_config(self) -> Any:
        """The :class:`~oreos.localization.localizer.LocalizerConfig` of every worker."""
        from oreos.localization.localizer import LocalizerConfig

        extra = {} if self.cache_mb is None else {"cache_mb": float(self.cache_mb)}
        return LocalizerConfig(k=self.k, index=self.index, preload=self.preload, **extra)

    @property
    def max_bytes(self) -> int:
        return int(self.max_mb * 1024 * 1024)

    @property
    def capacity(self) -> int:
        """Requests admitted at once: running plus waiting."""
        return self.workers + self.queue
