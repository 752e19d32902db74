"""One benchmark run, end to end: worlds, rows, retrieval, poses, verified localization, the real frames.

:func:`run_benchmark` makes (or reuses) the mode's worlds, evaluates every
row on every condition (:mod:`oreos.evaluation.benchmark`): each shipped model,
its random controls, the baselines (LocNet, LocNet++ with their shipped weights)
and Scan Context; the pose estimation from the true place on a subset
(:mod:`oreos.evaluation.benchmark_pose`, with FPFH + RANSAC); the whole
localizer of the default model and its random control on a subset; and the
real-frame cases of ``../shared/data`` (:mod:`oreos.evaluation.benchmark_real`)
with the same damage at four headings. It returns one JSON-ready dict;
:mod:`oreos.evaluation.benchmark_report` writes it out.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import platform
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from oreos import __version__
from oreos.baselines.scancontext import ScanContextMethod
from oreos.evaluation.benchmark import (
    ModelRow,
    damaged_query,
    evaluate_world,
    prepare_world,
    query_seed,
    random_control,
)
from oreos.evaluation.benchmark_pose import fpfh_available, pose_table
from oreos.evaluation.benchmark_real import REAL_HEADINGS_DEG, real_cases
from oreos.evaluation.benchmark_worlds import (
    MODES,
    POSITIVE_RADIUS_M,
    ensure_world,
    queries_turned,
    simulator_digest,
    world_split,
)
from oreos.evaluation.damage import Condition, for_beams, get_conditions
from oreos.evaluation.protocols import EvalSplit, rotated_query_pose
from oreos.geometry import wrap_deg, yaw_deg_of
from oreos.sensors.lookup import get_sensor

log = logging.getLogger(__name__)

CONTROL_SEEDS: tuple[int, ...] = (0, 1)
"""Seeds of the random-initialisation controls."""
LOCALIZED_M = 1.0
LOCALIZED_DEG = 5.0
"""A successful localization is right when within this position and yaw error of the truth (else: a wrong pose)."""

Progress = Callable[[str, int, int], None]


def model_rows(models: dict[str, Any], baselines: dict[str, Any] | None = None) -> list[ModelRow]:
    """Each shipped model and its architecture at random initialisation (one row per seed), then the baselines."""
    rows = []
    for label, model in models.items():
        rows.append(ModelRow(label, model.config.arch, model, control=False))
        for seed in CONTROL_SEEDS:
            rows.append(ModelRow(f"{model.config.arch} random-{seed}", model.config.arch,
                                 random_control(model, seed), control=True))
    for label, model in (baselines or {}).items():
        rows.append(ModelRow(label, model.config.arch, model, control=False))
    return rows


# ----------------------------------------------------------------------------- verified localization


def localization_summary(records: list[dict[str, float]]) -> dict[str, float]:
    """Share localized right, wrong poses reported as success, latency median / p90 / max of the records."""
    n = len(records)
    ok = np.array([r["success"] for r in records], bool)
    right = np.array([r["right"] for r in records], bool)
    ms = np.array([r["ms"] for r in records], float)
    tries = np.array([r["icp_tries"] for r in records], float)
    return {
        "queries": n,
        "localized": float(right.mean()) if n else float("nan"),
        "success_reported": float(ok.mean()) if n else float("nan"),
        "wrong_success": int((ok & ~right).sum()),
        "latency_median_ms": float(np.median(ms)) if n else float("nan"),
        "latency_p90_ms": float(np.percentile(ms, 90)) if n else float("nan"),
        "latency_max_ms": float(ms.max()) if n else float("nan"),
        "icp_tries_median": float(np.median(tries)) if n else float("nan"),
    }


PREPARED = "places prepared"
"""Label suffix of the localization run whose map places are all prepared for ICP before the first query."""


def localize_world(split: EvalSplit, row: ModelRow, conditions: list[Condition], n_queries: int,
                   world: str, *, prepared: bool = False, turn: bool = True) -> dict[str, dict[str, float]]:
    """The :class:`~oreos.localization.localizer.Localizer` of ``row``'s model on ``n_queries`` queries per condition.

    Default config: places are prepared for ICP when first tried (a bounded cache, the first candidate in a
    helper thread). ``prepared``: every place prepared before the first query and no helper thread: the
    localization itself on one core, as a service that preloads its map (``oreos serve --preload``) runs it.
    ``turn``: each query turned to a random heading; else as its sensor saw it (a limited field of view).
    """
    from oreos.localization.localizer import Localizer, LocalizerConfig
    from oreos.map.place_map import PlaceMap

    ds = split.datasets[0]
    frames = [int(ds.frame_ids[i]) for d, i in split.map_refs if d == 0]
    pm = PlaceMap.build(ds, row.model, frames=frames, every_m=None)
    config = LocalizerConfig(preload=len(pm), cache_mb=1e6, prefetch=False) if prepared else LocalizerConfig()
    loc = Localizer(pm, row.model, config)
    qs = np.unique(np.linspace(0, len(split.query_refs) - 1, min(n_queries, len(split.query_refs))).round().astype(int))
    out = {}
    for c in conditions:
        records = []
        for qi in qs:
            pts, heading = damaged_query(split.read(split.query_refs[qi]), c, query_seed(world, c.name, int(qi)),
                                         None if turn else 0.0)
            res = loc.localize(pts)
            T_true = rotated_query_pose(split.query_poses[qi], heading)
            right = False
            if res.success:
                err_m = float(np.hypot(res.x_m - T_true[0, 3], res.y_m - T_true[1, 3]))
                err_deg = abs(float(wrap_deg(res.yaw_deg - yaw_deg_of(T_true))))
                right = err_m <= LOCALIZED_M and err_deg <= LOCALIZED_DEG
            records.append({"success": bool(res.success), "right": right, "icp_tries": res.icp_tries,
                            "ms": float(res.timings_ms.get("total", np.nan))})
        out[c.name] = localization_summary(records)
    return out


# ----------------------------------------------------------------------------- the run


def machine_info() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpus": os.cpu_count(), "cpu": cpu, "python": platform.python_version(),
            "load_average": list(os.getloadavg()), "platform": platform.platform()}


def git_commit(repo: Path) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return out.stdout.strip() + (" (with uncommitted changes)" if dirty.stdout.strip() else "")


def run_benchmark(mode: str, data_root: Path, models: dict[str, Any], *, shared: Path | None = None,
                  conditions: list[str] | None = None, workers: int = 2, localize: bool = True,
                  progress: Progress | None = None, baselines: dict[str, Any] | None = None,
                  sensor: str | None = None) -> dict[str, Any]:
    """Every number of one benchmark run (see the module docstring); ``models``: label -> shipped model (the
    first is the default), ``baselines``: label -> a learned baseline (a row without random controls);
    ``sensor``: the LiDAR the worlds are simulated with (default: each world's, the HDL-64E), which the models
    see through their own projection and the maps record as theirs."""
    import torch

    torch.set_num_threads(1)
    if mode not in MODES:
        from oreos.errors import ConfigError

        raise ConfigError(f"unknown benchmark mode {mode!r}; choose {', '.join(MODES)}")
    spec = MODES[mode]
    from oreos.localization.localizer import LocalizerConfig

    rerank_n = spec.rerank or LocalizerConfig().rerank
    conds = get_conditions(conditions)
    rows = model_rows(models, baselines)
    default_label = next(iter(models))
    with_fpfh = fpfh_available()
    t_start = time.time()
    result: dict[str, Any] = {
        "mode": mode, "oreos_version": __version__, "simulator_sha256": simulator_digest(),
        "started_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t_start)),
        "machine": machine_info(), "positive_radius_m": POSITIVE_RADIUS_M, "rerank": rerank_n,
        "conditions": {c.name: c.description for c in conds}, "default_model": default_label,
        "models": {label: {"arch": m.config.arch, "weights": dict(getattr(m, "weights_info", {}) or {})}
                   for label, m in models.items()},
        "baselines": {label: {"arch": m.config.arch, "weights": dict(getattr(m, "weights_info", {}) or {})}
                      for label, m in (baselines or {}).items()},
        "pose_subset": {"queries": spec.pose_queries, "conditions": list(spec.pose_conditions), "fpfh": with_fpfh},
        "worlds": {}, "retrieval": {}, "poses": {}, "localization": {}, "real": {},
    }
    worlds = spec.worlds if sensor is None else tuple(dataclasses.replace(w, sensor=sensor) for w in spec.worlds)
    if sensor is not None:
        result["sensor"] = sensor
    for w in worlds:
        t0 = time.time()
        world_conds = for_beams(conds, get_sensor(w.sensor).beam_elevations())  # rings_half: this world's rings
        # a limited field of view turned is no scan its sensor could make (the localizer refuses it, rightly):
        # such a world's queries keep the heading they were driven at (each way round the loop)
        turn = queries_turned(w)
        path, info = ensure_world(w, data_root, workers=workers,
                                  progress=(lambda d, t, _n=w.name: progress(f"simulate {_n}", d, t)) if progress else None)
        split = world_split(path, max_queries=spec.max_queries, name=w.name)
        sc = ScanContextMethod()
        n_steps = len(split.map_refs) + len(split.query_refs)
        done = [0]

        def step(_n=w.name, _t=n_steps) -> None:
            done[0] += 1
            if progress:
                progress(f"prepare {_n}", done[0], _t)

        data = prepare_world(split, world_conds, sensor=rows[0].model.config.sensor,
                             max_range_m=float(rows[0].model.config.max_range_m), sc=sc, world=w.name, on_step=step,
                             headings_deg=None if turn else np.zeros(len(split.query_refs)))
        if progress:
            progress(f"rank {w.name}", 0, 1)
        result["retrieval"][w.name] = evaluate_world(split, data, rows, sc, world_conds, rerank_n=rerank_n)
        del data
        pose_conds = [c for c in world_conds if c.name in spec.pose_conditions]
        if pose_conds and spec.pose_queries:
            if progress:
                progress(f"poses {w.name}", 0, 1)
            result["poses"][w.name] = pose_table(split, models[default_label], default_label, pose_conds,
                                                 spec.pose_queries, w.name, with_fpfh=with_fpfh)
        result["worlds"][w.name] = {**info, "description": w.description, "map_places": len(split.map_refs),
                                    "queries_turned": turn,
                                    "queries": len(split.query_refs), "query_candidates": split.candidate_queries,
                                    "queries_with_match": split.selected_queries}
        if localize:
            loc_conds = [c for c in world_conds if c.name in spec.localize_conditions]
            result["localization"][w.name] = {}
            for row in rows:
                if row.label == default_label or (row.control and row.arch == rows[0].arch and row.label.endswith("-0")):
                    if progress:
                        progress(f"localize {w.name} {row.label}", 0, 1)
                    result["localization"][w.name][row.label] = localize_world(split, row, loc_conds,
                                                                               spec.localize_queries, w.name, turn=turn)
                    if row.label == default_label:
                        result["localization"][w.name][f"{row.label} ({PREPARED})"] = localize_world(
                            split, row, loc_conds, spec.localize_queries, w.name, prepared=True, turn=turn)
        result["worlds"][w.name]["seconds"] = round(time.time() - t0, 1)
    for case in real_cases(shared) if shared is not None else []:
        real = case.split
        if progress:
            progress(f"real {case.name}", 0, 1)
        sc = ScanContextMethod()
        headings = np.tile(np.asarray(REAL_HEADINGS_DEG), len(real.query_refs) // len(REAL_HEADINGS_DEG))
        data = prepare_world(real, conds, sensor=rows[0].model.config.sensor,
                             max_range_m=float(rows[0].model.config.max_range_m), sc=sc, world=f"real-{case.name}",
                             headings_deg=headings)
        result["real"][case.name] = {
            "description": case.description, "map_places": len(real.map_refs), "queries": real.selected_queries,
            "trials": len(real.query_refs), "headings_deg": list(REAL_HEADINGS_DEG),
            "retrieval": evaluate_world(real, data, rows, sc, conds, rerank_n=rerank_n),
        }
    result["seconds"] = round(time.time() - t_start, 1)
    return result
