"""A Python client of ``oreos serve`` (httpx): ``OreosClient(url).localize("000000.bin")``.

Every failure is a :class:`~oreos.service.errors.ServiceError` subclass with
the server's one-line message (``Busy`` for a 503 with its ``retry_after_s``,
``UnreadableScan`` for a payload that is no scan, ...), or a plain
``ServiceError`` when the server cannot be reached.
"""

from __future__ import annotations

import time
from pathlib import Path
from types import TracebackType
from typing import Any

from oreos.service.extra import require_extra

require_extra("httpx")
import httpx  # noqa: E402

from oreos.service.errors import ERRORS_BY_WORD, BadRequest, Busy, NotReady, ServiceError


class OreosClient:
    """Talks to one ``oreos serve``; safe to share between threads (one connection pool).

    ``retries``: how many times a 503 (busy, loading) is retried after its
    ``Retry-After`` (at most ``max_wait_s`` in all); 0 raises :class:`Busy` at once.
    """

    def __init__(self, url: str = "http://127.0.0.1:8765", *, token: str | None = None, timeout_s: float = 30.0,
                 retries: int = 0, max_wait_s: float = 30.0) -> None:
        self.url = url.rstrip("/")
        self.retries, self.max_wait_s = retries, max_wait_s
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout_s)

    # ---------------------------------------------------------------- calls
    def localize(self, scan: str | Path | bytes, *, filename: str | None = None, k: int | None = None) -> dict[str, Any]:
        """The JSON line of ``oreos localize --json`` for a scan file, or for its bytes named ``filename``
        (the extension picks the reader; a path under ``velodyne_sync/`` reads as NCLT)."""
        if isinstance(scan, bytes | bytearray | memoryview):
            if not filename:
                raise BadRequest("localize(bytes) needs filename= (its extension picks the reader)")
            data = bytes(scan)
        else:
            path = Path(scan)
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise ServiceError(f"{path}: cannot read the file ({exc.strerror or exc})") from None
            filename = filename or (f"velodyne_sync/{path.name}" if path.parent.name == "velodyne_sync" else path.name)
        params = {"k": str(k)} if k is not None else None
        return self._request("POST", "/localize", content=data, params=params,
                             headers={"X-Filename": filename, "Content-Type": "application/octet-stream"})

    def health(self) -> dict[str, Any]:
        """The service's state; also when it is not ready (``ready: false``), never raising for a 503."""
        try:
            resp = self._http.get("/health")
        except httpx.HTTPError as exc:
            raise self._unreachable(exc) from None
        return self._json(resp)

    def map_info(self) -> dict[str, Any]:
        return self._request("GET", "/map")

    def wait_ready(self, timeout_s: float = 60.0, poll_s: float = 0.1) -> dict[str, Any]:
        """Poll /health until the map is loaded; :class:`NotReady` after ``timeout_s`` or if loading failed."""
        deadline = time.monotonic() + timeout_s
        last = "no answer"
        while True:
            try:
                h = self.health()
                if h.get("ready"):
                    return h
                if h.get("state") == "failed":
                    raise NotReady(f"{self.url}: the map could not be loaded: {h.get('error', '?')}")
                last = f"state {h.get('state')}"
            except NotReady:
                raise
            except ServiceError as exc:
                last = str(exc)
            if time.monotonic() >= deadline:
                raise NotReady(f"{self.url} not ready after {timeout_s:g} s ({last})")
            time.sleep(poll_s)

    # ---------------------------------------------------------------- plumbing
    def _request(self, method: str, path: str, **kw: Any) -> dict[str, Any]:
        waited = 0.0
        for attempt in range(self.retries + 1):
            try:
                resp = self._http.request(method, path, **kw)
            except httpx.HTTPError as exc:
                raise self._unreachable(exc) from None
            if resp.status_code < 400:
                return self._json(resp)
            err = self._error(resp)
            pause = err.retry_after_s
            if (not isinstance(err, Busy | NotReady) or pause is None or attempt == self.retries
                    or waited + pause > self.max_wait_s):
                raise err
            time.sleep(pause)
            waited += pause
        raise AssertionError("unreachable")  # pragma: no cover

    def _json(self, resp: httpx.Response) -> dict[str, Any]:
        try:
            body = resp.json()
        except ValueError:
            raise ServiceError(f"{self.url}: HTTP {resp.status_code} with a body that is not JSON") from None
        if not isinstance(body, dict):
            raise ServiceError(f"{self.url}: HTTP {resp.status_code} with JSON that is not an object")
        return body

    def _error(self, resp: httpx.Response) -> ServiceError:
        try:
            body = resp.json()
        except ValueError:
            body = {}
        if not isinstance(body, dict):
            body = {}
        msg = str(body.get("error") or f"HTTP {resp.status_code}")
        cls = ERRORS_BY_WORD.get(str(body.get("status")), ServiceError)
        retry = resp.headers.get("retry-after")
        err = cls(msg, retry_after_s=float(retry) if retry and retry.replace(".", "", 1).isdigit() else None)
        err.received_status = resp.status_code
        return err

    def _unreachable(self, exc: httpx.HTTPError) -> ServiceError:
        return ServiceError(f"{self.url}: {type(exc).__name__}: {exc or 'no answer'}")

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> OreosClient:
        return self

    def __exit__(self, t: type[BaseException] | None, e: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
