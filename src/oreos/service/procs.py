"""Worker processes: each ``oreos serve --processes`` worker thread drives one child process of its own.

The localizer holds Python's GIL for much of its work (measured on 2 cores:
2 threads localize no faster than 1, 2 processes about twice as fast), so
for throughput each worker thread hands its requests to a child process
(``spawn``, its own model, map and prepared places: the map's memory once a
worker) over a pipe and waits without the GIL. A child that dies fails only
the request it was running (500) and is started again for the next one.
Children exit when their pipe closes (the server stopped or was killed).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import signal
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from oreos.errors import OreosError
from oreos.service.errors import ERRORS_BY_WORD, BadRequest, ServiceError
from oreos.localization.result_line import result_line
from oreos.service.payload import ScanPayload, ScratchDir, read_written

log = logging.getLogger(__name__)

_CTX = mp.get_context("spawn")  # never fork a process with threads, torch and a running event loop


def _child(conn: Connection, map_dir: str, weights: str | None, config: Any, warm_up: bool = True) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent stops the children
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    from oreos.localization.localizer import Localizer
    from oreos.models.onnx_runtime import set_inference_threads

    set_inference_threads(1)  # torch's too, if the map's model needs torch
    try:
        loc = Localizer.load(map_dir, config=config, weights=weights)
        if warm_up:  # first-call costs paid before "ready": no answer's timings_ms holds a cold start
            loc.warm_up()
    except Exception as exc:  # noqa: BLE001 - told to the parent, which refuses to start
        conn.send(("failed", str(exc) if isinstance(exc, OreosError) else f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", ""))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        filename, path, kk = msg
        try:
            points = read_written(Path(path), filename)
            conn.send(("ok", result_line(loc.localize(points, kk), filename)))
        except ServiceError as exc:
            conn.send(("error", exc.word, str(exc)))
        except OreosError as exc:
            conn.send(("error", BadRequest.word, str(exc)))
        except Exception as exc:  # noqa: BLE001 - a bug: the request's 500, the child goes on
            conn.send(("error", ServiceError.word, f"internal error ({type(exc).__name__}: {exc})"))


class ChildLocalizer:
    """One worker thread's child process; :meth:`run` sends it a payload and waits for the JSON line."""

    def __init__(self, map_dir: Path, weights: Path | None, config: Any, name: str,
                 scratch: ScratchDir | None = None) -> None:
        """``config``: the child's :class:`~oreos.localization.localizer.LocalizerConfig`; ``scratch``: where
        payloads are handed to the child as files (memory: /dev/shm), a new folder if None; :meth:`close`
        removes it."""
        self._args = (str(map_dir), str(weights) if weights else None, config)
        self._name = name
        self._proc: Any = None
        self._conn: Connection | None = None
        self._scratch = scratch if scratch is not None else ScratchDir()
        self.start()

    def start(self, warm_up: bool = True) -> None:
        """Start the child; ``warm_up``: it warms its localizer up before it is ready (not on a restart, which
        runs on a request's clock: that one answer's timings then hold the first-call costs)."""
        parent, child = _CTX.Pipe()
        self._proc = _CTX.Process(target=_child, args=(child, *self._args, warm_up), name=self._name, daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc is not None else None

    def wait_ready(self) -> None:
        """Block until the child loaded the map; its load error as a ServiceError."""
        assert self._conn is not None
        try:
            state, message = self._conn.recv()
        except (EOFError, OSError):
            raise ServiceError(f"worker process {self._name} died while loading the map "
                               f"(exit code {self._proc.exitcode if self._proc else '?'})") from None
        if state != "ready":
            raise ServiceError(message)

    def run(self, payload: ScanPayload, k: int | None) -> dict[str, Any]:
        if self._conn is None or not self._proc.is_alive():
            log.warning("worker process %s is gone; starting a new one", self._name)
            self._close_child()
            self.start(warm_up=False)
            self.wait_ready()
        assert self._conn is not None
        path = self._scratch.write(payload)  # a file, not 2 MB through the pipe: measured 1.3 ms CPU less
        try:
            self._conn.send((payload.filename, str(path), k))
            reply = self._conn.recv()
        except (EOFError, OSError, BrokenPipeError):
            code = self._proc.exitcode if self._proc is not None else None
            self._close_child()
            raise ServiceError(f"the worker process died while localizing {payload.filename} (exit code {code}); "
                               "it is restarted for the next request") from None
        finally:
            path.unlink(missing_ok=True)
        if reply[0] == "ok":
            return reply[1]
        _, word, message = reply
        raise ERRORS_BY_WORD.get(word, ServiceError)(message)

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop the child and remove the scratch folder."""
        self._close_child(timeout_s)
        self._scratch.close()

    def _close_child(self, timeout_s: float = 1.0) -> None:
        conn, proc, self._conn = self._conn, self._proc, None
        if conn is not None:
            try:
                conn.send(None)
            except (OSError, BrokenPipeError):
                pass
            conn.close()
        if proc is not None:
            proc.join(timeout_s)
            if proc.is_alive():
                proc.terminate()
                proc.join(timeout_s)
