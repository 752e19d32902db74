"""Shared timing helpers for the benchmark scripts (run as ``python benchmarks/bench_x.py``)."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence
from pathlib import Path


def median_ms(fn: Callable[[], object], *, repeats: int = 50, warmup: int = 5) -> float:
    """Median wall time of ``fn()`` in milliseconds, after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


def machine_line() -> str:
    try:
        import torch

        threads = f", torch threads {torch.get_num_threads()}"
    except ImportError:  # pragma: no cover
        threads = ""
    return f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores{threads}, python {platform.python_version()}"


def print_table(title: str, header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """Print (and return) a Markdown table with the machine line under it."""
    lines = [f"### {title}", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in row) + " |")
    lines += ["", machine_line()]
    text = "\n".join(lines)
    print(text)
    return text


def write_between_markers(page_path: Path, begin: str, end: str, text: str) -> None:
    """Replace what lies between the ``begin`` and ``end`` marker lines of a Markdown page with ``text``
    (a missing page is made of the markers); the rest of the page is left as it is."""
    page = page_path.read_text() if page_path.exists() else f"{begin}\n{end}\n"
    if begin not in page or end not in page:
        raise SystemExit(f"{page_path}: no {begin} ... {end} markers to write between")
    head, rest = page.split(begin, 1)
    page_path.write_text(head + begin + "\n" + text + "\n" + end + rest.split(end, 1)[1])
    print(f"wrote {page_path}")
