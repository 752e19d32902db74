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
    "locnet++ + FR": {"color": "tab:blue", "marker": "v"},
}


def _style(name: str) -> dict[str, str]:
    """A row's colour and marker; ``X random-N`` (a control) is X's colour dashed, ``X / rerank`` X's with squares."""
    if name in STYLE:
        return dict(STYLE[name])
    base = name.split(" ")[0]
    st = dict(STYLE.get(base, {"color": "black", "marker": "."}))
    if " random-" in name:
        st.update(linestyle="--", marker="")
    if name.endswith("/ rerank"):
        st["marker"] = "s"
    return st


def _legend(ax: plt.Axes, n: int, loc: str) -> None:
    """Few rows: inside the axes; many (the paper page's 11): beside them, so no curve is hidden."""
    if n <= 6:
        ax.legend(fontsize=8, loc=loc)
    else:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))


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
    rot = np.asarray(rotations_deg, dtype=np.float64)
    for name, rec in recalls.items():
        rec = np.asarray(rec, dtype=np.float64)
        ok = np.isfinite(rec)  # a row run on a subset of the rotations: its points, joined
        ax.plot(rot[ok], 100.0 * rec[ok], label=(labels or {}).get(name, name), clip_on=False, **_style(name))
    ax.set_xlabel("rotation of the query [deg]")
    ax.set_ylabel("localization recall [%]")
    ax.set_xlim(min(rotations_deg), max(rotations_deg))
    ax.set_ylim(0, 100)
    ax.set_xticks(np.arange(0.0, max(rotations_deg) + 1e-9, 30.0 if max(rotations_deg) >= 60 else 10.0))
    ax.grid(alpha=0.3)
    ax.set_title(title)
    _legend(ax, len(recalls), "best")
    return _save(fig, path)


def plot_recall_at_k(
    curves: dict[str, tuple[np.ndarray, np.ndarray]], path: Path, title: str
) -> Path:
    """Fig. 5: recall@k for k = 1..K, mean over the rotated copies with a shaded +-std band."""
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for name, (mean, std) in curves.items():
        k = np.arange(1, len(mean) + 1)
        st = _style(name)
        ax.plot(k, 100.0 * mean, label=name, color=st["color"], marker=st["marker"], markersize=3,
                linestyle=st.get("linestyle", "-"))
        if " random-" not in name:  # the std band of the controls would hide the rest
            ax.fill_between(k, 100.0 * (mean - std), 100.0 * (mean + std), color=st["color"], alpha=0.2, linewidth=0)
    ax.set_xlabel("number of nearest place candidates k")
    ax.set_ylabel("recall@k [%]")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    _legend(ax, len(curves), "lower right")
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
