"""A fixed pool of worker threads with a bounded admission count.

At most ``workers + queue`` jobs are admitted and unfinished at once;
:meth:`WorkerPool.submit` refuses one more with :class:`~oreos.service.errors.Busy`
(the HTTP 503). A slot is freed the moment its job finishes or is cancelled
(a request past its deadline cancels its job if no worker took it yet), so
with at most ``workers + queue`` clients, each waiting for its answer before
sending again, no request is ever refused.

Each worker thread owns a *context* made by ``make_context(i)`` (its own
localizer view and scratch folder), passed to every job it runs. A job that
raises only fails its own future: the worker goes on.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar

from oreos.service.errors import Busy, NotReady

log = logging.getLogger(__name__)

C = TypeVar("C")
R = TypeVar("R")


@dataclass
class _Job(Generic[C, R]):
    fn: Callable[[C], R] | None
    future: Future[R] = field(default_factory=Future)


@dataclass(frozen=True)
class PoolStats:
    workers: int
    queue: int
    admitted: int
    """Jobs admitted and not finished (running + waiting)."""
    running: int
    completed: int
    rejected: int
    failed: int
    """Jobs that raised (their requests got an error; the workers went on)."""

    @property
    def waiting(self) -> int:
        return self.admitted - self.running


class WorkerPool(Generic[C]):
    """``workers`` threads, each with its context, running submitted jobs in order of admission."""

    def __init__(self, workers: int, queue_size: int, make_context: Callable[[int], C],
                 close_context: Callable[[C], None] | None = None, *, retry_after_s: float = 1.0,
                 name: str = "oreos-worker") -> None:
        self.workers, self.queue_size, self.retry_after_s = workers, queue_size, retry_after_s
        self._jobs: queue.SimpleQueue[_Job[C, Any] | None] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._admitted = self._running = self._completed = self._rejected = self._failed = 0
        self._closed = False
        self._close_context = close_context
        contexts = [make_context(i) for i in range(workers)]  # before any thread: a failure leaves none behind
        self._threads = [threading.Thread(target=self._work, args=(ctx,), name=f"{name}-{i}", daemon=True)
                         for i, ctx in enumerate(contexts)]
        for t in self._threads:
            t.start()

    # ---------------------------------------------------------------- admission
    def submit(self, fn: Callable[[C], R]) -> Future[R]:
        """Admit ``fn(context)``; :class:`Busy` when ``workers + queue`` jobs are already unfinished."""
        job: _Job[C, R] = _Job(fn)
        with self._lock:  # admitted and queued at once: close() cannot miss it
            if self._closed:
                raise NotReady("the service is stopping", retry_after_s=self.retry_after_s)
            if self._admitted >= self.workers + self.queue_size:
                self._rejected += 1
                raise self._busy()
            self._admitted += 1
            job.future.add_done_callback(lambda _f, j=job: self._release(j))  # first callback: before any waiter
            self._jobs.put(job)
        return job.future

    def check_room(self) -> None:
        """:class:`Busy` (counted as a rejection) when a :meth:`submit` now would be refused: lets a request be
        refused before its body is read (under overload, reading 2 MB bodies only to refuse them cost CPU)."""
        with self._lock:
            if not self._closed and self._admitted >= self.workers + self.queue_size:
                self._rejected += 1
                raise self._busy()

    def _busy(self) -> Busy:
        return Busy(f"busy: {self._running} localizations running and {self._admitted - self._running} "
                    f"waiting (--workers {self.workers}, --queue {self.queue_size}); retry after "
                    f"{self.retry_after_s:g} s", retry_after_s=self.retry_after_s)

    def _release(self, job: _Job[C, Any]) -> None:
        job.fn = None  # a cancelled job waiting in the queue keeps no payload alive
        with self._lock:
            self._admitted -= 1

    # ---------------------------------------------------------------- workers
    def _work(self, ctx: C) -> None:
        try:
            while True:
                job = self._jobs.get()
                if job is None:
                    return
                if not job.future.set_running_or_notify_cancel():  # cancelled while waiting (deadline)
                    continue
                fn = job.fn
                job.fn = None
                with self._lock:
                    self._running += 1
                try:
                    assert fn is not None
                    result = fn(ctx)
                except BaseException as exc:  # noqa: BLE001 - a job's failure is its request's, never the worker's
                    with self._lock:
                        self._running -= 1
                        self._failed += 1
                    if not isinstance(exc, Exception):
                        exc = RuntimeError(f"{type(exc).__name__} in a worker")
                    job.future.set_exception(exc)
                else:
                    with self._lock:
                        self._running -= 1
                        self._completed += 1
                    job.future.set_result(result)
        finally:
            if self._close_context is not None:
                try:
                    self._close_context(ctx)
                except Exception:  # noqa: BLE001
                    log.exception("closing a worker's context failed")

    # ---------------------------------------------------------------- state, shutdown
    def stats(self) -> PoolStats:
        with self._lock:
            return PoolStats(self.workers, self.queue_size, self._admitted, self._running, self._completed,
                             self._rejected, self._failed)

    def close(self, timeout_s: float = 1.0) -> bool:
        """Refuse new jobs, fail the waiting ones with :class:`NotReady`, let running ones finish for up to
        ``timeout_s``; True when every worker stopped (they are daemon threads: the process can exit anyway)."""
        with self._lock:
            if self._closed:
                return all(not t.is_alive() for t in self._threads)
            self._closed = True
        while True:
            try:
                job = self._jobs.get_nowait()
            except queue.Empty:
                break
            if job is not None and job.future.set_running_or_notify_cancel():
                job.future.set_exception(NotReady("the service is stopping; the request was not run"))
        for _ in self._threads:
            self._jobs.put(None)
        for t in self._threads:
            t.join(timeout_s)
        return all(not t.is_alive() for t in self._threads)
