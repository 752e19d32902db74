"""The loaded localizer behind the service: its state (loading, ready, failed, stopping) and its worker pool.

:class:`LocalizationService` loads the model and the map once, in a thread
of its own, so that ``GET /health`` answers (not ready) while it loads. Each
worker thread gets its own view of the :class:`~oreos.localization.localizer.Localizer`
(see :func:`worker_view`) and its own scratch folder for payloads; with
``processes`` each worker thread drives a child process instead
(:mod:`oreos.service.procs`), because the localizer holds the GIL for much
of its work.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from oreos.errors import OreosError
from oreos.service.config import ServiceConfig
from oreos.service.errors import BadRequest, NotReady
from oreos.localization.result_line import result_line
from oreos.service.payload import ScanPayload, ScratchDir
from oreos.service.pool import PoolStats, WorkerPool

log = logging.getLogger(__name__)

MAX_K = 100
STATES: tuple[str, ...] = ("loading", "ready", "failed", "stopping")


class LocalizerLike(Protocol):
    """What a worker needs of a localizer (a :class:`~oreos.localization.localizer.Localizer`, or a stand-in in tests)."""

    def localize(self, points: np.ndarray, k: int | None = None) -> Any: ...


def worker_view(loc: Any) -> Any:
    """A per-thread view of a :class:`~oreos.localization.localizer.Localizer`: shares the map, the model, the index and the
    places prepared at load, but has its own cache of places prepared later.

    ``Localizer._target`` updates an ``OrderedDict`` (lookup, move to the end,
    eviction) that is not safe across threads; with one dict per worker no two
    threads touch the same one. The prepared places themselves are only read by
    registration. Anything that is not a ``Localizer`` is used as it is.
    """
    from oreos.localization.localizer import Localizer

    if not isinstance(loc, Localizer):
        return loc
    view = loc.with_config()
    view._targets = OrderedDict(loc._targets)  # noqa: SLF001 - see the docstring; report: Localizer.fork()
    return view


@dataclass
class _Worker:
    """A worker thread's context: its localizer view and scratch folder (threads mode)."""

    localizer: Any
    scratch: ScratchDir

    def run(self, payload: ScanPayload, k: int | None) -> dict[str, Any]:
        return result_line(self.localizer.localize(self.scratch.read(payload), k), payload.filename)

    def close(self) -> None:
        self.scratch.close()


def map_name(config: ServiceConfig) -> str:
    """The map's folder name: what a client is told of the map (never the server's path to it)."""
    path = Path(config.map_dir)
    return path.name or path.resolve().name or "map"


def without_map_path(message: str, config: ServiceConfig) -> str:
    """``message`` as a client is told it: the server's path to the map (as given, resolved or absolute) is
    replaced by the map's folder name."""
    given = Path(config.map_dir)
    paths = {str(given), str(given.absolute()), str(given.resolve())} - {"", "."}
    for path in sorted(paths, key=len, reverse=True):
        message = message.replace(path, map_name(config))
    return message


def map_info(loc: Any, config: ServiceConfig) -> dict[str, Any]:
    """``GET /map``: what the service localizes in, by name and checksum, never by a path of the server's."""
    from oreos.map.manifest import DIGEST_FIELD
    from oreos.map.place_map import PlaceMap

    pm = loc.map
    model = dict(pm.model)
    build = pm.info if isinstance(pm.info, dict) else {}
    source = str(model.get("weights_source") or "")
    try:
        digest = PlaceMap.read_manifest(config.map_dir).get(DIGEST_FIELD)
    except OreosError:  # rewritten since the load: the map answers without its checksum
        digest = None
    return {
        "map": map_name(config),
        "map_sha256": digest,
        "places": len(pm),
        "sensor": {"name": pm.sensor.name, "rows": int(pm.sensor.rows), "cols": int(pm.sensor.cols)},
        "model": {"arch": model.get("arch"), "weights_sha256": model.get("weights_sha256"),  # a file: its name
                  "weights_source": source if source.startswith("packaged:") or not source else Path(source).name},
        "dataset": build.get("dataset_name") or None,  # "dataset" is the build's path to it
        "index": getattr(getattr(loc, "_index", None), "kind", None),
        "k": config.k,
        "extent_m": _extent(pm.poses),
    }


def _extent(poses: np.ndarray) -> dict[str, float]:
    xy = poses[:, :2, 3]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return {"x_min": round(float(lo[0]), 3), "x_max": round(float(hi[0]), 3),
            "y_min": round(float(lo[1]), 3), "y_max": round(float(hi[1]), 3)}


class LocalizationService:
    """The model, the map and the worker pool of one ``oreos serve``.

    ``load`` makes the localizer (default: :meth:`Localizer.load` of the
    configured map); :meth:`start` runs it in a background thread and
    :meth:`wait_ready` waits for it. ``on_failed(message)`` is called if it fails.
    """

    def __init__(self, config: ServiceConfig, load: Callable[[], Any] | None = None,
                 on_failed: Callable[[str], None] | None = None) -> None:
        self.config = config
        self._load = load or self._load_map
        self.on_failed = on_failed
        self._state = "loading"
        self._error = ""
        self._loaded = threading.Event()
        self._lock = threading.Lock()
        self._pool: WorkerPool[Any] | None = None
        self._info: dict[str, Any] = {}
        self.load_s = float("nan")
        self.started_at = time.time()
        self.load_started = False
        """Whether :meth:`start` or :meth:`load_now` was called."""
        self.contexts: list[Any] = []
        """The workers' contexts (localizer views, or child processes with ``processes``)."""
        self._scratch: list[ScratchDir] = []
        self._scratch_closed = False

    # ---------------------------------------------------------------- loading
    def _load_map(self) -> Any:
        from oreos.localization.localizer import Localizer

        loc = Localizer.load(self.config.map_dir, config=self.config.localizer_config(), weights=self.config.weights)
        loc.warm_up()  # as each worker process does: no answer's timings_ms holds a cold start
        return loc

    def start(self) -> None:
        """Load in a daemon thread (a SIGTERM during loading need not wait for it)."""
        self.load_started = True
        threading.Thread(target=self.load_now, name="oreos-load", daemon=True).start()

    def load_now(self) -> None:
        """Load the localizer and start the workers here; on failure the state is ``failed`` with the message."""
        from oreos.models.onnx_runtime import set_inference_threads

        self.load_started = True
        t0 = time.perf_counter()
        try:
            set_inference_threads(1)  # one core a worker: measured fastest on a shared machine
            if self.config.processes:
                contexts, info = self._start_children()
            else:
                loc = self._load()
                info = map_info(loc, self.config) if hasattr(loc, "map") else {"map": map_name(self.config)}
                contexts = [_Worker(worker_view(loc), self.new_scratch()) for _ in range(self.config.workers)]
            self.contexts = contexts
            pool: WorkerPool[Any] = WorkerPool(self.config.workers, self.config.queue, lambda i: contexts[i],
                                               lambda w: w.close(), retry_after_s=self.config.retry_after_s)
        except Exception as exc:  # noqa: BLE001 - any failure is the service's state, told once
            with self._lock:
                stopping = self._state == "stopping"
            if stopping:  # stopped while loading (SIGTERM): not a failed load
                log.debug("loading stopped: %s", exc)
                self.remove_scratch()
                self._loaded.set()
                return
            msg = str(exc) if isinstance(exc, OreosError) else f"{type(exc).__name__}: {exc}"
            if not isinstance(exc, OreosError):
                log.exception("loading the map failed")
            with self._lock:
                self._state, self._error = "failed", " ".join(msg.split())
            self._loaded.set()
            if self.on_failed is not None:
                self.on_failed(self._error)
            return
        with self._lock:
            stopping = self._state == "stopping"
            if not stopping:
                self._pool, self._info, self._state = pool, info, "ready"
                self.load_s = time.perf_counter() - t0
        if stopping:
            pool.close(0.0)
            self.remove_scratch()
        else:
            log.info("map %s loaded in %.1f s: %s places; %d workers, queue %d", self.config.map_dir, self.load_s,
                     info.get("places", "?"), self.config.workers, self.config.queue)
        self._loaded.set()

    def _start_children(self) -> tuple[list[Any], dict[str, Any]]:
        """``--processes``: one child process a worker, all loading at once; the map's info read here."""
        from types import SimpleNamespace

        from oreos.map.place_map import PlaceMap
        from oreos.service.procs import ChildLocalizer

        cfg = self.config
        children: list[ChildLocalizer] = []
        try:
            for i in range(cfg.workers):
                children.append(ChildLocalizer(cfg.map_dir, cfg.weights, cfg.localizer_config(), f"oreos-worker-{i}",
                                               scratch=self.new_scratch()))
            info = map_info(SimpleNamespace(map=PlaceMap.load(cfg.map_dir, verify=False)), cfg)
            info["index"] = cfg.index
            for child in children:
                child.wait_ready()
        except BaseException:
            for child in children:
                child.close(0.5)
            raise
        return children, info

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        self._loaded.wait(timeout_s)
        return self.state == "ready"

    # ---------------------------------------------------------------- state
    @property
    def state(self) -> str:
        return self._state

    @property
    def error(self) -> str:
        return self._error

    def stats(self) -> PoolStats | None:
        pool = self._pool
        return pool.stats() if pool is not None else None

    def health(self) -> dict[str, Any]:
        out: dict[str, Any] = {"ready": self.state == "ready", "state": self.state}
        if self._error:
            out["error"] = without_map_path(self._error, self.config)
        st = self.stats()
        if st is not None:
            out.update(places=self._info.get("places"), workers=st.workers, queue=st.queue, running=st.running,
                       waiting=st.waiting, completed=st.completed, rejected=st.rejected, failed=st.failed)
        out["uptime_s"] = round(time.time() - self.started_at, 3)
        return out

    def map_info(self) -> dict[str, Any]:
        self.require_ready()
        return dict(self._info, workers=self.config.workers, queue=self.config.queue,
                    timeout_s=self.config.timeout_s, load_s=round(self.load_s, 3))

    def require_ready(self) -> WorkerPool[Any]:
        pool = self._pool
        if self.state == "ready" and pool is not None:
            return pool
        if self.state == "loading":
            raise NotReady(f"the map {map_name(self.config)} is still loading; retry after "
                           f"{self.config.retry_after_s:g} s", retry_after_s=self.config.retry_after_s)
        if self.state == "failed":
            raise NotReady(f"the map could not be loaded: {without_map_path(self._error, self.config)}",
                           retry_after_s=None)
        raise NotReady("the service is stopping", retry_after_s=None)

    # ---------------------------------------------------------------- work
    def submit(self, payload: ScanPayload, k: int | None = None) -> Future[tuple[dict[str, Any], float, float]]:
        """Admit a localization of ``payload``: a future of its JSON line (``oreos localize --json``) and the
        ``perf_counter`` times its work started and ended.

        Raises :class:`~oreos.service.errors.Busy` when full, ``NotReady`` before the map is
        loaded or while stopping, ``BadRequest`` for a bad ``k``; the future fails with
        ``UnreadableScan`` when the bytes are no scan.
        """
        if k is not None and not 1 <= k <= MAX_K:
            raise BadRequest(f"k must be in 1..{MAX_K}, got {k}")
        pool = self.require_ready()

        def job(worker: Any) -> tuple[dict[str, Any], float, float]:
            started = time.perf_counter()
            line = worker.run(payload, k)
            return line, started, time.perf_counter()

        return pool.submit(job)

    def close(self, timeout_s: float = 1.0) -> None:
        """Stop: refuse new requests, fail the waiting ones, give running ones ``timeout_s``, then remove every
        scratch folder (also of a load still running: it stops at its next one). Safe to call again."""
        with self._lock:
            pool = self._pool
            if self._state != "failed":  # a failed load stays failed: the CLI exits 1 with its message
                self._state = "stopping"
        if pool is not None and not pool.close(timeout_s):
            log.warning("a worker was still busy after %.1f s (a localization, or its child process stopping); "
                        "not waiting for it", timeout_s)
        self.remove_scratch()

    # ---------------------------------------------------------------- scratch folders
    def new_scratch(self) -> ScratchDir:
        """A scratch folder for one worker, removed by :meth:`close`; NotReady once the service stopped."""
        with self._lock:
            if self._scratch_closed:
                raise NotReady("the service is stopping")
            scratch = ScratchDir()
            self._scratch.append(scratch)
            return scratch

    def remove_scratch(self) -> None:
        """Remove every scratch folder of this service (a worker still running fails its request: it is stopping)."""
        with self._lock:
            self._scratch_closed = True
            folders, self._scratch = self._scratch, []
        for scratch in folders:
            scratch.close()
