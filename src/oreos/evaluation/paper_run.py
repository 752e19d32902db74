"""The paper's experiments, end to end, on the paper mode's worlds (:mod:`oreos.evaluation.paper_spec`).

Every row runs through the one protocol of :func:`oreos.evaluation.protocols.run_evaluation`
(each query turned by every angle of the sweep, ``max_k`` places, the same ICP):

* ``oreos`` (the faithful network), ``oreos-eq`` (ranked by ``v``, as the paper
  ranks) and ``oreos-eq / rerank`` (the first places by ``v`` re-ranked by ``w``,
  as the localizer ranks), ``locnet``, ``locnet++``: the shipped weights;
* beside each, its architecture at random initialisation (seeded, the same
  config): ``oreos random-0``, ``oreos-eq random-0`` (and ``/ rerank``),
  ``locnet random-0`` (LocNet and LocNet++ share one architecture and config,
  so one control serves both);
* ``locnet++ + FR``: LocNet++'s places, FPFH + RANSAC's pose (Open3D), on a
  fixed subset of queries and rotations (``PaperMode.fpfh_*``);
* ``scancontext``.

:func:`run_paper` returns one JSON-ready dict; :mod:`oreos.evaluation.paper_page` writes the page from it alone.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from oreos import __version__
from oreos.baselines.base import Method
from oreos.evaluation.paper_claims import FR, world_claims
from oreos.evaluation.paper_spec import PAPER_MODES, PAPER_SEEDS, PaperMode, PaperWorld
from oreos.evaluation.protocols import EvalSplit, MethodResult, rate_per_rotation, run_evaluation, subset_mask
from oreos.evaluation.splits import ProtocolConfig, make_split

log = logging.getLogger(__name__)

Progress = Callable[[str, int, int], None]
LEARNED = ("oreos", "oreos-eq", "locnet", "locnet++")
REVISIT_EXCLUDE_S = 30.0


def load_models(names: tuple[str, ...] = LEARNED) -> tuple[dict[str, Any], dict[str, str]]:
    """The shipped models of ``names`` that this installation has, and ``{name: why not}`` of the others."""
    from oreos.baselines.factory import load_model, unavailable_reason

    models, skipped = {}, {}
    for n in names:
        why = unavailable_reason(n)
        if why is None:
            models[n] = load_model(n, {})
        else:
            skipped[n] = why
    return models, skipped


def paper_rows(models: dict[str, Any], mode: PaperMode, *, with_fpfh: bool) -> tuple[list[Method], dict[str, str | None]]:
    """The rows (see the module docstring) and ``{row: its random control's row}``."""
    from oreos.baselines.deep import DeepMethod
    from oreos.baselines.scancontext import ScanContextMethod
    from oreos.evaluation.benchmark import random_control
    from oreos.evaluation.reranked import RerankedMethod

    rows: list[Method] = []
    controls: dict[str, str | None] = {}
    made: dict[str, tuple[str, Any]] = {}  # a control per distinct (arch, config)

    def control_of(name: str, model: Any) -> tuple[str, Any]:
        key = repr(model.config)
        if key not in made:
            made[key] = (f"{model.config.arch} random-{mode.control_seed}", random_control(model, mode.control_seed))
        return made[key]

    for name in LEARNED:
        if name not in models:
            continue
        model = models[name]
        ctrl_name, ctrl = control_of(name, model)
        rows.append(DeepMethod(name, model))
        controls[name] = ctrl_name
        if not any(r.name == ctrl_name for r in rows):
            rows.append(DeepMethod(ctrl_name, ctrl))
            controls[ctrl_name] = None
        if name == "oreos-eq":
            rows.append(RerankedMethod(f"{name} / rerank", model, mode.rerank))
            rows.append(RerankedMethod(f"{ctrl_name} / rerank", ctrl, mode.rerank))
            controls[f"{name} / rerank"] = f"{ctrl_name} / rerank"
            controls[f"{ctrl_name} / rerank"] = None
    if with_fpfh and "locnet++" in models:
        from oreos.baselines.fpfh import FpfhConfig, FpfhRansacMethod

        rows.append(FpfhRansacMethod(DeepMethod("locnet++", models["locnet++"]),
                                     FpfhConfig(max_iterations=mode.fpfh_iterations), name=FR))
        controls[FR] = None
    rows.append(ScanContextMethod())
    controls["scancontext"] = None
    return rows, controls


def paper_split(world: PaperWorld, path: Path, max_queries: int) -> EvalSplit:
    """``revisit``: one session, queries revisit a place >= 30 s later (1.5 m); ``sessions``: the paper's NCLT split."""
    from oreos.evaluation.benchmark_worlds import revisit_split
    from oreos.training.data import open_world

    datasets = open_world(path)
    cfg = ProtocolConfig(max_queries=max_queries)
    if world.split == "revisit":
        return revisit_split(datasets[0], radius_m=cfg.positive_radius_m, exclude_s=REVISIT_EXCLUDE_S,
                             max_queries=max_queries, name=world.name)
    return make_split(datasets, cfg, name=world.name)


def subset_rates(results: dict[str, MethodResult], mask: np.ndarray) -> dict[str, dict[str, Any]]:
    """Every row's localization recall on the (rotation, query) pairs of ``mask`` (FPFH's): per rotation, mean."""
    out = {}
    for name, res in results.items():
        ev = res.evaluated & mask
        per = rate_per_rotation(res.success, ev)
        rows = np.flatnonzero(mask.any(axis=1))
        out[name] = {"recall_vs_rotation": [None if not np.isfinite(per[r]) else float(per[r]) for r in rows],
                     "mean": float(np.nanmean(per[rows])) if np.isfinite(per[rows]).any() else None,
                     "pairs": int(ev.sum())}
    return out


def evaluate_world(world: PaperWorld, split: EvalSplit, rows: list[Method], controls: dict[str, str | None],
                   mode: PaperMode, progress: Progress | None = None) -> dict[str, Any]:
    """One world: the protocol's summary (with every per-query record), FPFH's subset and the claims."""
    from oreos.evaluation.report import summarize

    cfg = ProtocolConfig(rotations_deg=mode.rotations_deg(), max_k=mode.max_k)
    R, Q = len(cfg.rotations_deg), len(split.query_refs)
    mask = subset_mask(R, Q, np.asarray(cfg.rotations_deg), mode.fpfh_queries, mode.fpfh_rotation_step_deg)
    subsets = {FR: mask} if any(r.name == FR for r in rows) else {}
    done = {"map": 0, "q": 0}

    def tick(key: str, label: str, total: int) -> Callable[[], None]:
        def cb() -> None:
            done[key] += 1
            if progress:
                progress(f"{world.name}: {label}", done[key], total)
        return cb

    t0 = time.time()
    results = run_evaluation(split, rows, cfg, subsets=subsets, on_map_place=tick("map", "map", len(split.map_refs)),
                             on_query=tick("q", f"queries ({R} rotations x {len(rows)} rows)", Q))
    seconds = time.time() - t0
    summary = summarize(split, results, cfg)
    on_subset = subset_rates(results, mask) if subsets else {}
    claims = world_claims(world.name, world.paper_dataset, summary, controls, on_subset)
    return {"spec": asdict(world), "paper_dataset": world.paper_dataset, "summary": summary,
            "fpfh_subset": {"queries": [int(q) for q in np.flatnonzero(mask.any(axis=0))],
                            "query_frames": [list(split.query_refs[int(q)]) for q in np.flatnonzero(mask.any(axis=0))],
                            "rotations_deg": [float(cfg.rotations_deg[r]) for r in np.flatnonzero(mask.any(axis=1))],
                            "on_subset": on_subset} if subsets else None,
            "claims": [c.as_dict() for c in claims], "seconds": round(seconds, 1)}


def run_paper(mode: PaperMode, worlds: dict[str, tuple[Path, dict[str, Any]]], *, models: dict[str, Any] | None = None,
              with_fpfh: bool | None = None, progress: Progress | None = None) -> dict[str, Any]:
    """Every number of one paper run; ``worlds``: name -> (folder, its simulation record) for each world of ``mode``."""
    import os

    import torch

    from oreos.evaluation.benchmark_pose import fpfh_available
    from oreos.evaluation.benchmark_run import machine_info
    from oreos.sim.version import simulator_digest

    torch.set_num_threads(1)
    skipped: dict[str, str] = {}
    if models is None:
        models, skipped = load_models()
    fpfh = fpfh_available() if with_fpfh is None else with_fpfh
    if not fpfh:
        skipped[FR] = "needs Open3D: pip install '.[baselines]'"
    elif mode.fpfh_queries == 0:
        fpfh = False
        skipped[FR] = "--fpfh-queries 0"
    base = PAPER_MODES.get(mode.name)
    t_start = time.time()
    result: dict[str, Any] = {
        "kind": "oreos-paper", "mode": mode.name, "sizes": asdict(mode) | {"rotations_deg": list(mode.rotations_deg())},
        "reduced": base is None or mode.name != "paper" or asdict(base) != asdict(mode),
        "oreos_version": __version__, "simulator_sha256": simulator_digest(), "evaluation_seeds": list(PAPER_SEEDS),
        "started_utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(t_start)), "machine": machine_info(),
        "models": {n: dict(getattr(m, "weights_info", {}) or {}).get("weights_sha256") for n, m in models.items()},
        "skipped": skipped, "worlds": {},
    }
    for world in mode.worlds:
        path, info = worlds[world.name]
        split = paper_split(world, path, mode.max_queries)
        rows, controls = paper_rows(models, mode, with_fpfh=fpfh)
        log.info("paper %s: %d map places, %d queries, %d rows", world.name, len(split.map_refs),
                 len(split.query_refs), len(rows))
        out = evaluate_world(world, split, rows, controls, mode, progress)
        out["simulation"] = {k: info.get(k) for k in ("simulator_sha256", "oreos_version", "frames")}
        out["controls"] = controls
        result["worlds"][world.name] = out
    result["seconds"] = round(time.time() - t_start, 1)
    result["load_average_end"] = list(os.getloadavg())
    return result
