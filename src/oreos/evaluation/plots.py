"""PNG figures in the style of the paper: Fig. 4 (localization recall against
query rotation) and Fig. 5 (place-recognition recall@k with a shaded std band),
plus a yaw-error-against-rotation panel. Matplotlib with the Agg backend,
written atomically."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from oreos.storage.atomic import atomic_write_bytes  # noqa: E402

STYLE: dict[str, dict[str, str]] = {
    "oreos": {"color": "tab:green", "marker": "o"},
    "oreos-eq": {"color": "tab:purple", "marker": "D"},
    "locnet": {"color": "tab:red", "marker": "s"},
    "locnet++": {"color": "tab:orange", "marker": "^"},
    "fpfh": {"color": "tab:blue", "marker": "v"},
    "scancontext": {"color": "tab:gray", "marker": "x"},
}


def _style(name: str) -> dict[str, str]:
    return STYLE.get(name, {"color": "black", "marker": "."})


def _save(fig: plt.Figure, path: Path) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())
    return path


def plot_recall_vs_rotation(
    rotations_deg: np.ndarray, recalls: dict[str, np.ndarray], path: Path, title: str, labels: dict[str, str] | None = None
) -> Path:
    """Fig. 4: localization recall (k = 1, 1.5 m / 2.5 deg) against the query's yaw rotation."""
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for name, rec in recalls.items():
        ax.plot(rotations_deg, 100.0 * np.asarray(rec), label=(labels or {}).get(name, name), clip_on=False,
                **_style(name))
    ax.set_xlabel("rotation of the query [deg]")
    ax.set_ylabel("localization recall [%]")
    ax.set_xlim(min(rotations_deg), max(rotations_deg))
    ax.set_ylim(0, 100)
    ax.set_xticks(np.arange(0.0, max(rotations_deg) + 1e-9, 30.0 if max(rotations_deg) >= 60 else 10.0))
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)


def plot_recall_at_k(
    curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path, title: str
) -> Path:
    """Fig. 5: recall@k for k = 1..K, mean over the rotated copies with a shaded +-std band."""
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for name, (mean, std) in curves.items():
        k = np.arange(1, len(mean) + 1)
        st = _style(name)
        ax.plot(k, 100.0 * mean, label=name, color=st["color"], marker=st["marker"], markersize=3)
        ax.fill_between(k, 100.0 * (mean - std), 100.0 * (mean + std), color=st["color"], alpha=0.2, linewidth=0)
    ax.set_xlabel("number of nearest place candidates k")
    ax.set_ylabel("recall@k [%]")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="lower right")
    return _save(fig, path)


def plot_yaw_error_vs_rotation(
    rotations_deg: np.ndarray, errors: dict[str, np.ndarray], path: Path, title: str
) -> Path:
    """Mean |yaw error| before ICP against the query rotation (methods with a yaw estimate)."""
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for name, err in errors.items():
        ax.plot(rotations_deg, err, label=name, **_style(name))
    ax.set_xlabel("rotation of the query [deg]")
    ax.set_ylabel("mean |yaw error| before ICP [deg]")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.set_title(title)
    ax.legend(fontsize=8, loc="best")
    return _save(fig, path)
