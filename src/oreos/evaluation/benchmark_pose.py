"""The benchmark's pose table: from the true place, how well each method recovers the query's pose.

Retrieval is the retrieval table's business; here every query of a subset (spread evenly over a world's
queries, under a few conditions, at its random heading) is paired with its *true* nearest map place, and

* the shipped default model gives the yaw from the correlation of ``w`` (before ICP, as the localizer uses it);
* Scan Context gives the yaw from its best column shift;
* FPFH + RANSAC (Open3D, :mod:`oreos.baselines.fpfh`: the paper's slow baseline) gives the whole rigid
  transform; the map place's features are computed untimed (a deployment would store them in the map).

Per method and condition: the share of trials with an estimate, the share within 5 deg (and, for FPFH, also
within 1 m), the yaw error median / p90 (and FPFH's translation error), and the time per query median / p90,
all measured in the same run. Without Open3D the FPFH row is left out and the page says so.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from oreos.baselines.scancontext import ScanContextMethod
from oreos.evaluation.benchmark import damaged_query, query_seed
from oreos.evaluation.damage import Condition
from oreos.evaluation.protocols import EvalSplit, rotated_query_pose
from oreos.geometry import relative, wrap_deg, yaw_deg_of
from oreos.map.place_map import describe_images, scan_to_input
from oreos.models.base import DescriptorModel
from oreos.sensors.lookup import get_sensor

log = logging.getLogger(__name__)

RIGHT_DEG = 5.0
RIGHT_M = 1.0
FPFH = "fpfh+ransac"


def subset(n_total: int, n: int) -> np.ndarray:
    """``n`` query numbers spread evenly over ``n_total`` (all of them when fewer)."""
    return np.unique(np.linspace(0, n_total - 1, min(n, n_total)).round().astype(int)) if n_total else np.zeros(0, int)


def summary(yaw_err_deg: list[float], t_err_m: list[float] | None, ms: list[float], trials: int) -> dict[str, Any]:
    """One cell of the table; a trial without an estimate counts as wrong (NaN error)."""
    yaw = np.asarray(yaw_err_deg, float)
    est = np.isfinite(yaw)
    right = est & (yaw <= RIGHT_DEG)
    out: dict[str, Any] = {"trials": trials, "estimated": float(est.mean()) if trials else float("nan"),
                           "within_5deg": float(right.mean()) if trials else float("nan"),
                           "yaw_err_median_deg": float(np.median(yaw[est])) if est.any() else float("nan"),
                           "yaw_err_p90_deg": float(np.percentile(yaw[est], 90)) if est.any() else float("nan"),
                           "ms_median": float(np.median(ms)) if ms else float("nan"),
                           "ms_p90": float(np.percentile(ms, 90)) if ms else float("nan")}
    if t_err_m is not None:
        t = np.asarray(t_err_m, float)
        out["within_1m_5deg"] = float((right & (t <= RIGHT_M)).mean()) if trials else float("nan")
        out["t_err_median_m"] = float(np.median(t[est])) if est.any() else float("nan")
    return out


def fpfh_available() -> bool:
    try:
        from oreos.baselines.fpfh import require_open3d

        require_open3d()
    except Exception:  # noqa: BLE001 - any import problem means: no FPFH row
        return False
    return True


def pose_table(split: EvalSplit, model: DescriptorModel, label: str, conditions: list[Condition], n_queries: int,
               world: str, *, with_fpfh: bool = True,
               on_step: Callable[[], None] | None = None) -> dict[str, dict[str, dict[str, Any]]]:
    """``{method: {condition: summary}}`` on ``n_queries`` queries of ``split`` (see the module docstring)."""
    sensor = get_sensor(model.config.sensor)
    max_range_m = float(model.config.max_range_m)
    map_xy = split.map_poses[:, :2, 3]
    qs = subset(len(split.query_refs), n_queries)
    nearest = {int(q): int(np.argmin(np.linalg.norm(map_xy - split.query_poses[q, :2, 3], axis=1))) for q in qs}
    places = sorted(set(nearest.values()))
    map_points = {m: split.read(split.map_refs[m]) for m in places}
    _, w_map = describe_images(model, np.stack([scan_to_input(map_points[m], sensor, max_range_m) for m in places]))
    w_of = {m: w_map[i] for i, m in enumerate(places)}
    sc = ScanContextMethod()
    sc.build_map([sc.describe_map(map_points[m]) for m in places], lambda i: map_points[places[i]])
    sc_index = {m: i for i, m in enumerate(places)}
    fpfh_cfg = fpfh_map = None
    if with_fpfh:
        from oreos.baselines.fpfh import FpfhConfig, fpfh_features, ransac_pose

        fpfh_cfg = FpfhConfig()
        fpfh_map = {m: fpfh_features(map_points[m], fpfh_cfg) for m in places}
    cells: dict[str, dict[str, Any]] = {}
    for c in conditions:
        acc: dict[str, dict[str, list[float]]] = {}

        def add(method: str, yaw_err: float, ms: float, t_err: float | None = None) -> None:
            a = acc.setdefault(method, {"yaw": [], "t": [], "ms": []})
            a["yaw"].append(yaw_err)
            a["ms"].append(ms)
            if t_err is not None:
                a["t"].append(t_err)

        for q in qs:
            q = int(q)
            m = nearest[q]
            pts, heading = damaged_query(split.read(split.query_refs[q]), c, query_seed(world, c.name, q))
            T_true = relative(split.map_poses[m], rotated_query_pose(split.query_poses[q], heading))
            yaw_true = float(yaw_deg_of(T_true))

            t0 = time.perf_counter()
            _, w_q = describe_images(model, scan_to_input(pts, sensor, max_range_m)[None])
            with torch.inference_mode():
                d, _ = model.estimate_yaw(torch.from_numpy(w_q), torch.from_numpy(w_of[m][None].astype(np.float32)))
            add(label, abs(float(wrap_deg(float(d[0]) - yaw_true))), 1e3 * (time.perf_counter() - t0))

            t0 = time.perf_counter()
            yaw_sc = sc.estimate_yaw(sc.describe(pts), sc_index[m])
            add("scancontext", abs(float(wrap_deg(yaw_sc - yaw_true))), 1e3 * (time.perf_counter() - t0))

            if with_fpfh:
                t0 = time.perf_counter()
                T, inliers = ransac_pose(fpfh_features(pts, fpfh_cfg), fpfh_map[m], fpfh_cfg)
                ms = 1e3 * (time.perf_counter() - t0)
                if inliers >= fpfh_cfg.min_inliers:
                    add(FPFH, abs(float(wrap_deg(yaw_deg_of(T) - yaw_true))), ms,
                        float(np.linalg.norm(T[:2, 3] - T_true[:2, 3])))
                else:
                    add(FPFH, float("nan"), ms, float("nan"))
            if on_step:
                on_step()
        for method, a in acc.items():
            cells.setdefault(method, {})[c.name] = summary(a["yaw"], a["t"] if method == FPFH else None, a["ms"],
                                                           len(qs))
    return cells
