"""Every number of an evaluation as a JSON-able dict, Markdown tables, and the files on disk."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from oreos.storage.atomic import FORMAT_VERSION, atomic_write_json, atomic_write_text
from oreos.baselines.base import STAGES
from oreos.evaluation import plots
from oreos.evaluation.demo_protocol import differences_markdown
from oreos.evaluation.protocols import (
    EvalSplit,
    MethodResult,
    ProtocolConfig,
    demo_criteria,
    localization_recall,
    modern_metrics,
    place_recognition,
    runtime_table,
    yaw_summary,
)


def _f(x: float) -> float | None:
    """JSON-safe float (NaN -> None)."""
    x = float(x)
    return None if math.isnan(x) or math.isinf(x) else x


def _fl(a: np.ndarray) -> list[float | None]:
    return [_f(x) for x in np.asarray(a, dtype=np.float64).ravel()]


def _records(res: MethodResult) -> dict[str, Any]:
    """The per-(rotation, query) raw numbers, as nested lists [rotation][query] (null: not run)."""
    ev = res.evaluated

    def grid(a: np.ndarray) -> list[list[float | None]]:
        return [[_f(v) if ev[r, q] else None for q, v in enumerate(row)] for r, row in enumerate(a)]

    return {
        "top1_place": [[int(v) if ev[r, q] else None for q, v in enumerate(row)] for r, row in enumerate(res.retrieved[:, :, 0])],
        "top1_distance": grid(res.distances[:, :, 0]),
        "top1_correct": [[bool(v) if ev[r, q] else None for q, v in enumerate(row)] for r, row in enumerate(res.correct[:, :, 0])],
        "yaw_estimate_deg": grid(res.yaw_estimate_deg),
        "yaw_truth_deg": grid(res.yaw_truth_deg),
        "yaw_error_after_icp_deg": grid(res.yaw_error_icp_deg),
        "success": [[bool(v) if ev[r, q] else None for q, v in enumerate(row)] for r, row in enumerate(res.success)],
        "top1_distance_m": grid(res.top1_distance_m),
        "pose_success": [[bool(v) if ev[r, q] else None for q, v in enumerate(row)] for r, row in enumerate(res.pose_success)],
    }


def summarize(split: EvalSplit, results: dict[str, MethodResult], config: ProtocolConfig,
              rerank: int = 1) -> dict[str, Any]:
    """All numbers of one dataset's evaluation; ``rerank``: the places ``oreos-eq`` re-ranked by ``w`` (1: none)."""
    methods: dict[str, Any] = {}
    runtime = runtime_table(results)
    for name, res in results.items():
        yaw, yaw_per_rot = yaw_summary(res)
        pr_mean, pr_std = place_recognition(res, config.max_k)
        mm = modern_metrics(res)
        rec = localization_recall(res)
        demo_place, demo_pose = demo_criteria(res, config.demo_place_radius_m)
        methods[name] = {
            "has_yaw": res.has_yaw,
            "descriptor_bytes_per_place": res.descriptor_bytes,
            "evaluated_pairs": int(res.evaluated.sum()),
            "evaluated_queries": int(res.evaluated.any(axis=0).sum()),
            "evaluated_rotations_deg": _fl(res.rotations_deg[res.evaluated.any(axis=1)]),
            "localization_recall_vs_rotation": _fl(rec),
            "localization_recall_mean": _f(np.nanmean(rec)) if np.isfinite(rec).any() else None,
            "recall_at_k_mean": _fl(pr_mean),
            "recall_at_k_std": _fl(pr_std),
            "yaw": {
                "mean_abs_error_deg": _f(yaw.mean_deg),
                "std_abs_error_deg": _f(yaw.std_deg),
                "median_abs_error_deg": _f(yaw.median_deg),
                "estimate_fraction": _f(yaw.estimate_fraction),
                "count": yaw.count,
                "mean_abs_error_vs_rotation_deg": _fl(yaw_per_rot),
            },
            "icp": {
                "median_yaw_error_deg": _f(np.nanmedian(res.yaw_error_icp_deg)) if np.isfinite(res.yaw_error_icp_deg).any() else None,
                "median_translation_error_m": _f(np.nanmedian(res.translation_error_icp_m)) if np.isfinite(res.translation_error_icp_m).any() else None,
            },
            "modern": {
                "recall_at_1": _f(mm.recall_at_1),
                "recall_at_1pct": _f(mm.recall_at_1pct),
                "one_percent_k": mm.one_percent_k,
                "f1_max": _f(mm.f1_max),
                "auc": _f(mm.auc),
            },
            "demo_criteria": {
                "place_recall_vs_rotation": _fl(demo_place),
                "place_recall_mean": _f(np.nanmean(demo_place)) if np.isfinite(demo_place).any() else None,
                "pose_recall_vs_rotation": _fl(demo_pose),
                "pose_recall_mean": _f(np.nanmean(demo_pose)) if np.isfinite(demo_pose).any() else None,
            },
            "runtime_ms": {k: _f(v) for k, v in runtime[name].items()},
            "records": _records(res),
        }
    return {
        "format_version": FORMAT_VERSION,
        "dataset": split.name,
        "map_places": len(split.map_refs),
        "queries": len(split.query_refs),
        "candidate_query_frames": split.candidate_queries,
        "selected_queries_before_cap": split.selected_queries,
        "query_frames": [[int(d), int(i)] for d, i in split.query_refs],
        "map_frames": [[int(d), int(i)] for d, i in split.map_refs],
        "rotations_deg": _fl(np.asarray(config.rotations_deg)),
        "protocol": {
            "map_split_s": config.map_split_s,
            "query_spacing_m": config.query_spacing_m,
            "positive_radius_m": config.positive_radius_m,
            "yaw_tol_deg": config.yaw_tol_deg,
            "max_k": config.max_k,
            "demo_place_radius_m": config.demo_place_radius_m,
            "demo_pose_tol_m": config.demo_pose_tol_m,
            "demo_pose_tol_deg": config.demo_pose_tol_deg,
            "rerank": int(rerank),
        },
        "methods": methods,
    }


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100.0 * x:.1f}"


def _num(x: float | None, nd: int = 2) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def _rotation_table(ms: dict[str, Any], rots: list[float], per_rot: Any, mean: Any) -> list[str]:
    """A table with a column per rotation, the mean and the spread (max - min) of each method's row."""
    lines = ["| method | " + " | ".join(f"{a:.0f}" for a in rots) + " | mean | max - min |",
             "|---" * (len(rots) + 3) + "|"]
    for n, m in ms.items():
        r = per_rot(m)
        vals = [v for v in r if v is not None]
        spread = (max(vals) - min(vals)) if vals else None
        lines.append(f"| {n} | " + " | ".join(_pct(v) for v in r) + f" | {_pct(mean(m))} | {_pct(spread)} |")
    return lines


def markdown(summary: dict[str, Any]) -> str:
    """The tables of one dataset's summary as Markdown."""
    ms = summary["methods"]
    rots = summary["rotations_deg"]
    lines = [
        f"### {summary['dataset']}",
        "",
        f"{summary['map_places']} map places, {summary['queries']} queries "
        f"({summary['selected_queries_before_cap']} of {summary['candidate_query_frames']} candidate frames have a map "
        f"place within {summary['protocol']['positive_radius_m']} m and are >= {summary['protocol']['query_spacing_m']} m "
        f"apart{'' if summary['selected_queries_before_cap'] == summary['queries'] else '; evenly thinned to the count'}), "
        f"{len(rots)} rotations {rots[0]:.0f}..{rots[-1]:.0f} deg.",
        "",
    ]
    subset = [f"{n}: {m['evaluated_queries']} queries x {len(m['evaluated_rotations_deg'])} rotations"
              for n, m in ms.items() if m["evaluated_pairs"] < summary["queries"] * len(rots)]
    if subset:
        lines += ["Evaluated on a subset: " + "; ".join(subset) + ".", ""]
    # Fig. 4 as a table: every rotation the mean averages over.
    p = summary["protocol"]
    lines += [f"**Metric global localization** (k = 1; place within {p['positive_radius_m']:g} m and yaw after ICP "
              f"within {p['yaw_tol_deg']:g} deg), recall % "
              "at every query rotation (columns, deg; the mean is over the rotations each method ran):", ""]
    lines += _rotation_table(ms, rots, lambda m: m["localization_recall_vs_rotation"],
                             lambda m: m["localization_recall_mean"])
    lines += ["", f"**The same queries by `oreos demo`'s criteria** (k = 1, ranked as above, one ICP): top-1 place "
              f"within {p['demo_place_radius_m']:g} m, and pose after ICP within {p['demo_pose_tol_m']:g} m / "
              f"{p['demo_pose_tol_deg']:g} deg, recall % (mean over the rotations):", "",
              "| method | place within " + f"{p['demo_place_radius_m']:g} m | pose within {p['demo_pose_tol_m']:g} m / "
              f"{p['demo_pose_tol_deg']:g} deg | paper's success ({p['positive_radius_m']:g} m / {p['yaw_tol_deg']:g} deg) |", "|---|---|---|---|"]
    for n, m in ms.items():
        d = m["demo_criteria"]
        lines.append(f"| {n} | {_pct(d['place_recall_mean'])} | {_pct(d['pose_recall_mean'])} | "
                     f"{_pct(m['localization_recall_mean'])} |")
    lines += ["", "Why `oreos demo` reports more on the same world: what it does, beside what this evaluation did "
              "(read off the code: `oreos.evaluation.demo_protocol`):", ""]
    lines += differences_markdown(p, rerank=int(p.get("rerank", 1)))
    n_k = len(next(iter(ms.values()))["recall_at_k_mean"])
    ks = [k for k in (1, 5, 10, 25) if k <= n_k]
    lines += ["", f"**Place recognition** recall@k %, mean +- std over the {len(rots)} rotated copies of the table "
              f"above; k = {', '.join(map(str, ks))} shown of 1..{n_k} (every k: results.json, "
              "`recall_at_k_mean`):", ""]
    lines.append("| method | " + " | ".join(f"@{k}" for k in ks) + " |")
    lines.append("|---" * (len(ks) + 1) + "|")
    for n, m in ms.items():
        cells = []
        for k in ks:
            mu, sd = m["recall_at_k_mean"][k - 1], m["recall_at_k_std"][k - 1]
            cells.append("-" if mu is None else f"{100 * mu:.1f} +- {100 * (sd or 0):.1f}")
        lines.append(f"| {n} | " + " | ".join(cells) + " |")
    lines += ["", f"**Yaw estimation** before ICP (correct top-1 places, pooled over all {len(rots)} rotations):", "",
              "| method | mean [deg] | std [deg] | median [deg] | with estimate [%] | max over rotations of the mean [deg] |",
              "|---|---|---|---|---|---|"]
    for n, m in ms.items():
        y = m["yaw"]
        per = [v for v in y["mean_abs_error_vs_rotation_deg"] if v is not None]
        lines.append(f"| {n} | {_num(y['mean_abs_error_deg'])} | {_num(y['std_abs_error_deg'])} | "
                     f"{_num(y['median_abs_error_deg'])} | {_pct(y['estimate_fraction'])} | {_num(max(per) if per else None)} |")
    lines += ["", "**Modern metrics** (top-1 descriptor distance as the score, pooled over rotations):", "",
              "| method | recall@1 % | recall@1% % (k) | F1 max | AUC |", "|---|---|---|---|---|"]
    for n, m in ms.items():
        mo = m["modern"]
        lines.append(f"| {n} | {_pct(mo['recall_at_1'])} | {_pct(mo['recall_at_1pct'])} ({mo['one_percent_k']}) | "
                     f"{_num(mo['f1_max'], 3)} | {_num(mo['auc'], 3)} |")
    stages = [s for s in STAGES if any(s in m["runtime_ms"] for m in ms.values())]
    lines += ["", "**Runtime** per query, median ms per stage on this machine (same run):", "",
              "| method | " + " | ".join(stages) + " | total | x OREOS | descriptor bytes / place |",
              "|---" * (len(stages) + 4) + "|"]
    for n, m in ms.items():
        rt = m["runtime_ms"]
        nb = m["descriptor_bytes_per_place"]
        lines.append(f"| {n} | " + " | ".join(_num(rt.get(s)) for s in stages)
                     + f" | {_num(rt.get('total'))} | {_num(rt.get('ratio_to_oreos'))} | {'-' if nb is None else nb} |")
    lines.append("")
    return "\n".join(lines)


def write_outputs(out_dir: Path, summaries: list[dict[str, Any]], results: list[dict[str, MethodResult]],
                  command: str) -> dict[str, Path]:
    """Figures per dataset, ``results.md`` and ``results.json`` under ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    for summary, res in zip(summaries, results):
        tag = "".join(c if c.isalnum() or c in "-_" else "_" for c in summary["dataset"])[:60]
        rots = np.asarray(summary["rotations_deg"])
        rec = {n: np.asarray(localization_recall(r)) for n, r in res.items()}
        files[f"{tag}_fig4"] = plots.plot_recall_vs_rotation(
            rots, rec, out_dir / f"{tag}_localization_vs_rotation.png", f"Metric global localization: {summary['dataset']}")
        curves = {n: place_recognition(r) for n, r in res.items()}
        files[f"{tag}_fig5"] = plots.plot_recall_at_k(curves, out_dir / f"{tag}_recall_at_k.png",
                                                      f"Place recognition: {summary['dataset']}")
        yaw = {n: yaw_summary(r)[1] for n, r in res.items() if r.has_yaw}
        if yaw:
            files[f"{tag}_yaw"] = plots.plot_yaw_error_vs_rotation(
                rots, yaw, out_dir / f"{tag}_yaw_error_vs_rotation.png", f"Yaw before ICP: {summary['dataset']}")
    md = ["# oreos evaluate", "", f"Command: `{command}`", ""] + [markdown(s) for s in summaries]
    files["markdown"] = out_dir / "results.md"
    atomic_write_text(files["markdown"], "\n".join(md))
    files["json"] = out_dir / "results.json"
    atomic_write_json(files["json"], {"format_version": FORMAT_VERSION, "command": command, "datasets": summaries})
    return files
