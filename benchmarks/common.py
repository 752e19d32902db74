"""Shared timing helpers for the benchmark scripts (run as ``python benchmarks/bench_x.py``)."""

from __future__ import annotations

import os
import platform
import statistics
import sys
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
    """The machine, and torch's threads where this process imported torch (never imported only for this line)."""
    torch = sys.modules.get("torch")
    threads = f", torch threads {torch.get_num_threads()}" if torch is not None else ""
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
    """:func:`oreos.evaluation.pages.write_between_markers`, saying what it wrote (a script's message on error)."""
    from oreos.errors import ConfigError
    from oreos.evaluation.pages import write_between_markers as write

    try:
        write(page_path, begin, end, text)
    except ConfigError as exc:
        raise SystemExit(str(exc)) from None
    print(f"wrote {page_path}")
