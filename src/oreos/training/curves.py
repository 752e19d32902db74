"""The outputs a training run writes each epoch besides its weights: ``log.csv`` and ``curves.png``."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

from oreos.storage.atomic import atomic_write_bytes, atomic_write_text

CSV_FIELDS = [
    "epoch", "steps", "loss", "loss_place", "loss_yaw", "loss_aligned", "hard_fraction", "val_recall_at_1",
    "val_mean_yaw_error_deg", "val_median_yaw_error_deg", "val_queries", "epoch_time_s", "lr",
]


def write_csv(path: Path, history: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    for row in history:
        w.writerow({k: (f"{row[k]:.6g}" if isinstance(row.get(k), float) else row.get(k)) for k in CSV_FIELDS})
    atomic_write_text(path, buf.getvalue())


def plot_curves(history: list[dict[str, Any]], path: Path) -> None:
    """Training losses, validation recall@1 and mean yaw error against the epoch, as a PNG."""
    fig = curves_figure(history)  # selects the Agg backend first
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def curves_figure(history: list[dict[str, Any]]) -> Any:
    """The figure of :func:`plot_curves` (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    ep = [r["epoch"] for r in history]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    ax[0].plot(ep, [r["loss_place"] for r in history], "o-", label="place (triplet/contrastive)")
    ax[0].plot(ep, [r["loss_yaw"] for r in history], "s-", label="yaw")
    ax[0].set_xlabel("epoch"), ax[0].set_ylabel("mean train loss"), ax[0].legend(), ax[0].grid(alpha=0.3)
    ax[1].plot(ep, [100 * r["val_recall_at_1"] for r in history], "o-", color="C2")
    ax[1].set_xlabel("epoch"), ax[1].set_ylabel("validation recall@1 [%]"), ax[1].grid(alpha=0.3)
    ax[2].plot(ep, [r["val_mean_yaw_error_deg"] for r in history], "o-", color="C3", label="mean")
    ax[2].plot(ep, [r["val_median_yaw_error_deg"] for r in history], "s--", color="C4", label="median")
    ax[2].set_xlabel("epoch"), ax[2].set_ylabel("validation yaw error [deg]"), ax[2].legend(), ax[2].grid(alpha=0.3)
    for a in ax:  # epochs are whole numbers
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    return fig
