"""Shared timing helpers for the benchmark scripts (run as ``python benchmarks/bench_x.py``)."""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable, Sequence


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
