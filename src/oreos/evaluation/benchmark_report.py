"""The benchmark's report: ``results.json`` (every number), ``results.md`` and its figures.

The Markdown is written from the JSON alone, so the page and the numbers
cannot disagree. :func:`targets` checks the three goals of the learning issue
on a result (the shipped default model against its random controls and Scan
Context; yaw; latency) and the page says which are met.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

import numpy as np

from oreos.storage.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text
from oreos.evaluation.benchmark import SCANCONTEXT

DEFAULT_RANKER = "rerank"
"""The ranker of the default model that the localizer uses."""


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"


def _num(x: float | None, nd: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def mean_of(per_cond: dict[str, dict[str, float]], key: str = "recall_at_1") -> float:
    vals = [float(m[key]) for m in per_cond.values() if m.get(key) is not None and math.isfinite(float(m[key]))]
    return float(np.mean(vals)) if vals else float("nan")


def default_row(result: dict[str, Any], per_world: dict[str, Any]) -> str:
    """Row name of the shipped default model with its best ranker present."""
    label = result["default_model"]
    name = f"{label} / {DEFAULT_RANKER}"
    return name if name in per_world else f"{label} / v"


def targets(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The issue's targets on this result, each with the measured numbers and whether it is met."""
    out = []
    label = result["default_model"]
    for world, rows in result["retrieval"].items():
        name = default_row(result, rows)
        ranker = name.split(" / ")[1]
        arch = result["models"][label]["arch"]
        mine = mean_of(rows[name])
        controls = [mean_of(v) for k, v in rows.items() if k.startswith(f"{arch} random-") and k.endswith(f"/ {ranker}")]
        ctrl = float(np.mean(controls)) if controls else float("nan")
        err_cut = 1.0 - (1.0 - mine) / max(1.0 - ctrl, 1e-9)
        out.append({"world": world, "target": "recall@1 error cut by >= 50 % against the random control",
                    "measured": f"{_pct(mine)} % vs control {_pct(ctrl)} %: error cut {100 * err_cut:.0f} %",
                    "met": bool(err_cut >= 0.5)})
        sc = rows.get(SCANCONTEXT, {})
        gap = [rows[name][c]["recall_at_1"] - sc[c]["recall_at_1"] for c in rows[name] if c in sc]
        mean_gap = mine - mean_of(sc)
        out.append({"world": world, "target": "beats Scan Context on mean recall@1, never > 5 points below",
                    "measured": f"mean {100 * mean_gap:+.1f} points, worst condition {100 * min(gap):+.1f} points",
                    "met": bool(mean_gap > 0 and min(gap) >= -0.05)})
        yaw = [rows[name][c]["yaw_err_median_deg"] for c in rows[name]]
        yaw = [y for y in yaw if y is not None and math.isfinite(y)]
        out.append({"world": world, "target": "yaw error before ICP <= 1 deg median in every condition",
                    "measured": f"worst condition median {_num(max(yaw) if yaw else float('nan'))} deg",
                    "met": bool(yaw and max(yaw) <= 1.0)})
        per_world = result.get("localization", {}).get(world, {})
        loc, warm = per_world.get(label), per_world.get(f"{label} (places prepared)")
        if loc:
            med = max(v["latency_median_ms"] for v in loc.values())
            if warm:  # the target is the localization on one core; the default also prepares places on first use
                med_warm = max(v["latency_median_ms"] for v in warm.values())
                out.append({"world": world, "target": "whole localization <= 15 ms median (one core)",
                            "measured": f"worst condition median {_num(med_warm, 1)} ms with the map's places "
                                        f"prepared; {_num(med, 1)} ms by default (each place prepared on first use)",
                            "met": bool(med_warm <= 15.0)})
            else:
                out.append({"world": world, "target": "whole localization <= 15 ms median (one core)",
                            "measured": f"worst condition median {_num(med, 1)} ms", "met": bool(med <= 15.0)})
    return out


def _retrieval_table(rows: dict[str, dict[str, dict[str, float]]], conds: list[str]) -> list[str]:
    head = "| row | " + " | ".join(conds) + " | mean | R@5 | R@1% | F1 max | AUC | yaw med [deg] | search ms |"
    lines = [head, "|" + "---|" * (len(conds) + 8)]
    for name, per in rows.items():
        cells = [_pct(per[c]["recall_at_1"]) for c in conds]
        yaw = [per[c]["yaw_err_median_deg"] for c in conds if per[c]["yaw_err_median_deg"] is not None]
        yaw = [y for y in yaw if math.isfinite(y)]
        lines.append(f"| {name} | " + " | ".join(cells) + f" | **{_pct(mean_of(per))}** | {_pct(mean_of(per, 'recall_at_5'))}"
                     f" | {_pct(mean_of(per, 'recall_at_1pct'))} | {_num(mean_of(per, 'f1_max'), 3)}"
                     f" | {_num(mean_of(per, 'auc'), 3)} | {_num(float(np.median(yaw)) if yaw else float('nan'))}"
                     f" | {_num(mean_of(per, 'ms_per_query_search'))} |")
    return lines


def _unturned(result: dict[str, Any]) -> str:
    """The page's note on the worlds whose queries keep their own heading (a limited field of view)."""
    kept = [w for w, info in result.get("worlds", {}).items() if info.get("queries_turned") is False]
    if not kept:
        return ""
    return (f", except on {', '.join(kept)}: a limited field of view turned is no scan its sensor could make (the "
            "localizer refuses it as another sensor's), so those queries keep the heading they were driven at, each "
            "way round the loop")


def markdown(result: dict[str, Any], command: str, figures: dict[str, str]) -> str:
    conds = list(result["conditions"])
    m = result["machine"]
    lines = [
        PAGE_TITLE,
        "",
        "This page is written by the command below, from the data it makes; nothing on it is typed by hand.",
        "",
        "```", command, "```", "",
        f"- mode `{result['mode']}`, oreos {result['oreos_version']}, commit `{result.get('commit')}`, "
        f"started {result['started_utc']} UTC, {result['seconds'] / 60:.1f} min in all",
        f"- machine: {m['cpus']} CPUs ({m['cpu']}), Python {m['python']}, load average at the start "
        f"{', '.join(f'{x:.2f}' for x in m['load_average'])}, at the end "
        f"{', '.join(f'{x:.2f}' for x in result.get('load_average_end') or [])}; torch uses 1 thread",
        f"- simulator: SHA-256 of `src/oreos/sim/*.py` and `src/oreos/sensors/presets.py` `{result['simulator_sha256'][:16]}...`",
        f"- a retrieved place within {result['positive_radius_m']:g} m of the query is a true match; every query is "
        "turned to a random heading (its own seed)" + _unturned(result) + "; `rerank`: the first "
        f"{result['rerank']} places by `v`, re-ranked by the peak circular correlation of `w` (`oreos.localization.retrieval`)",
        "- rows: each shipped model, the same architecture at random initialisation (seeds 0 and 1: the control), "
        + (", ".join(f"`{k}`" for k in result.get("baselines", {})) + " (baselines, shipped weights), "
           if result.get("baselines") else "")
        + "Scan Context (20 x 60, 10 ring-key candidates)",
        "",
        "## Conditions", "",
    ]
    lines += [f"- `{k}`: {v}" for k, v in result["conditions"].items()]
    lines += ["", "## Worlds", "", "| world | seed | what | map places | queries (1 query =) | made in |", "|---|---|---|---|---|---|"]
    for name, w in result["worlds"].items():
        lines.append(f"| {name} | {w['spec']['seed']} | {w['description']} | {w['map_places']} | {w['queries']} "
                     f"({100 / max(w['queries'], 1):.2f} points) | {w['seconds']:.0f} s |")
    lines += ["", "Training and validation worlds of the shipped models (from their weights files): "]
    for label, info in result["models"].items():
        td = (info.get("weights") or {}).get("training_data") or {}
        worlds = td.get("worlds") or td.get("train") or "see docs/training.md"
        lines.append(f"- `{label}`: {_short(worlds)}")
    for label, info in result.get("baselines", {}).items():
        td = (info.get("weights") or {}).get("training_data") or {}
        worlds = td.get("worlds") or td.get("train") or "see docs/training.md"
        lines.append(f"- `{label}` (baseline): {_short(worlds)}")
    lines += ["", "## Targets of the learning issue (shipped default model)", "", "| world | target | measured | met |",
              "|---|---|---|---|"]
    for t in targets(result):
        lines.append(f"| {t['world']} | {t['target']} | {t['measured']} | {'yes' if t['met'] else '**no**'} |")
    lines += ["", "## Retrieval (recall@1 at k = 1 per condition, %; means over conditions)", ""]
    for world, rows in result["retrieval"].items():
        lines += [f"### {world}", ""] + _retrieval_table(rows, conds) + [""]
        if world in figures:
            lines += [f"![recall@1 per condition, {world}]({figures[world]})", ""]
    if result.get("poses"):
        lines += _pose_lines(result)
    if result.get("localization"):
        lines += ["## Verified localization (the whole `Localizer`, default k, ICP)", "",
                  "Right: success within 1 m and 5 deg of the truth; wrong: success reported but outside that. "
                  "A model's row runs the default `LocalizerConfig` (each map place prepared for ICP when first "
                  "tried, into a bounded cache, the first candidate in a helper thread); `(places prepared)`: "
                  "every place prepared before the first query, no helper thread (one core), as "
                  "`oreos serve --preload` runs.", "",
                  "| world | model | condition | queries | right % | wrong successes | median ms | p90 ms | max ms | ICP tries (median) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for world, per_model in result["localization"].items():
            for label, per in per_model.items():
                for c, s in per.items():
                    lines.append(f"| {world} | {label} | {c} | {s['queries']} | {_pct(s['localized'])} | {s['wrong_success']} "
                                 f"| {_num(s['latency_median_ms'], 1)} | {_num(s['latency_p90_ms'], 1)} "
                                 f"| {_num(s['latency_max_ms'], 1)} | {_num(s['icp_tries_median'], 0)} |")
        lines.append("")
    for name, real in result.get("real", {}).items():
        lines += [f"## Real frames: {name} (`../shared/data`)", "",
                  f"{real.get('description', '')}. Map: {real['map_places']} real frames; {real['queries']} "
                  f"queries at headings {', '.join(f'{h:g}' for h in real['headings_deg'])} deg: "
                  f"{real['trials']} trials a condition (1 trial = {100 / max(real['trials'], 1):.1f} points).", ""]
        lines += _retrieval_table(real["retrieval"], conds) + [""]
    return "\n".join(lines) + "\n"


def _pose_lines(result: dict[str, Any]) -> list[str]:
    sub = result.get("pose_subset", {})
    lines = ["## Pose from the true place (a subset; retrieval left out)", "",
             f"{sub.get('queries')} queries a world and condition, each against its true nearest map place, at its "
             "random heading: the default model's yaw from the correlation of `w` (before ICP), Scan Context's from "
             "its column shift, FPFH + RANSAC's whole transform (Open3D; the map place's features untimed). "
             "Right: yaw within 5 deg (FPFH: and within 1 m)."
             + ("" if sub.get("fpfh", True) else " **Open3D is not installed here: no FPFH + RANSAC row.**"), "",
             "| world | method | condition | trials | estimated % | right % | yaw med [deg] | yaw p90 [deg] "
             "| t med [m] | ms median | ms p90 |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for world, per_method in result["poses"].items():
        for method, per in per_method.items():
            for c, s in per.items():
                right = s.get("within_1m_5deg", s["within_5deg"])
                lines.append(f"| {world} | {method} | {c} | {s['trials']} | {_pct(s['estimated'])} | {_pct(right)} "
                             f"| {_num(s['yaw_err_median_deg'])} | {_num(s['yaw_err_p90_deg'])} "
                             f"| {_num(s.get('t_err_median_m'))} | {_num(s['ms_median'], 1)} | {_num(s['ms_p90'], 1)} |")
    return lines + [""]


def _short(x: Any) -> str:
    s = str(x)
    return s if len(s) < 300 else s[:297] + "..."


def figure(result: dict[str, Any], world: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["retrieval"][world]
    conds = list(result["conditions"])
    fig, ax = plt.subplots(figsize=(10, 4))
    width = 0.8 / max(len(rows), 1)
    for j, (name, per) in enumerate(rows.items()):
        ax.bar(np.arange(len(conds)) + j * width, [100 * per[c]["recall_at_1"] for c in conds], width, label=name)
    ax.set_xticks(np.arange(len(conds)) + 0.4 - width / 2, conds)
    ax.set_ylabel("recall@1 [%]")
    ax.set_ylim(0, 100)
    ax.set_title(f"{world}: recall@1 per condition ({result['mode']} mode)")
    ax.legend(fontsize=6, ncol=2, loc="lower left")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


PAGE_TITLE = "# Benchmark: retrieval and localization of every model, its random control and Scan Context"


def check_docs_page(docs: Path) -> None:
    """The page ``--docs`` replaces must be absent or an earlier benchmark page (never a user's own file)."""
    from oreos.errors import OutputError

    if docs.is_dir():
        raise OutputError(f"--docs {docs}: is a folder; give the page's file name (e.g. docs/results.md)")
    if docs.exists():
        try:
            first = docs.read_text(encoding="utf-8").splitlines()[:1]
        except (OSError, UnicodeDecodeError) as exc:
            raise OutputError(f"--docs {docs}: cannot read it ({exc}); refusing to replace it") from None
        if first != [PAGE_TITLE]:
            raise OutputError(f"--docs {docs}: holds a page oreos benchmark did not write; refusing to replace it")


def write_report(result: dict[str, Any], out_dir: Path | None, command: str, docs: Path | None = None) -> None:
    """``out_dir/results.json``, ``results.md`` and figures; with ``docs``, the page there, figures in its ``img/``."""
    data = {"kind": "oreos-benchmark", **_jsonable(result)}
    places = []
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out_dir / "results.json", data)
        places.append((out_dir, out_dir / "results.md", ""))
    if docs is not None:
        atomic_write_json(docs.with_suffix(".json"), data)
        places.append((docs.parent / "img", docs, "img/"))
    for fig_dir, md_path, rel in places:
        figs = {}
        for world in result["retrieval"]:
            name = f"benchmark_{result['mode']}_{world}.png"
            figure(result, world, fig_dir / name)
            figs[world] = rel + name
        atomic_write_text(md_path, markdown(result, command, figs))


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (str, int, bool)) or x is None:
        return x
    return str(x)
