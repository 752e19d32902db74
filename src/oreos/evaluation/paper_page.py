"""``docs/paper.md``'s generated section, its figures and JSON, written from one paper run's result alone.

The section lies between :data:`BEGIN` and :data:`END`
(:func:`oreos.evaluation.pages.write_between_markers`); the rest of the page is
prose kept by hand. Every table prints every step it averages over: the
localization table a column per rotation of the sweep (``-`` where a row did
not run: FPFH + RANSAC's subset, named under it), the recall@k table a line
per k.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from oreos.baselines.base import STAGES
from oreos.errors import OutputError
from oreos.evaluation.paper_spec import PAPER_FIG4, PAPER_FIG5, PAPER_RUNTIME_MS, PAPER_YAW
from oreos.storage.atomic import atomic_write_json, atomic_write_text

BEGIN = "<!-- oreos benchmark --mode paper: begin -->"
END = "<!-- oreos benchmark --mode paper: end -->"
STAGE_HEADS = {"preprocessing": "Preprocessing", "feature_extraction": "Feature Extraction", "cnn": "CNN",
               "nn_search": "NN Loc", "yaw": "FCN (yaw)", "ransac": "RANSAC", "icp": "ICP"}
PAPER_ROW_OF = {"oreos": "OREOS", "locnet": "LocNet (base/++)", "locnet++": "LocNet (base/++)", "locnet++ + FR": "FPFH"}
PAPER_YAW_ROW_OF = {"oreos": "OREOS", "locnet++ + FR": "FPFH + RANSAC"}


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(float(x)) else f"{100 * float(x):.1f}"


def _num(x: float | None, nd: int = 2) -> str:
    return "-" if x is None or not math.isfinite(float(x)) else f"{float(x):.{nd}f}"


def check_page(docs: Path) -> None:
    """The page ``--docs`` writes into must be absent or hold the two markers (never a user's own page)."""
    if docs.is_dir():
        raise OutputError(f"--docs {docs}: is a folder; give the page's file name (e.g. docs/paper.md)")
    if docs.exists():
        try:
            text = docs.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise OutputError(f"--docs {docs}: cannot read it ({exc}); refusing to write into it") from None
        if BEGIN not in text or END not in text:
            raise OutputError(f"--docs {docs}: has no '{BEGIN}' ... '{END}' markers; refusing to write into it")


def reduced_sizes(result: dict[str, Any]) -> list[str]:
    """Every size of ``result``'s run that differs from ``--mode paper``'s, as ``what: paper's -> this run's``."""
    from dataclasses import asdict

    from oreos.evaluation.paper_spec import PAPER_MODES

    full = asdict(PAPER_MODES["paper"])
    s = result["sizes"]
    out = [f"{k}: {full[k]} -> {s[k]}" for k in full if k not in ("name", "worlds") and full[k] != s.get(k)]
    worlds = {w["name"]: w for w in full["worlds"]}
    for name, w in result["worlds"].items():
        base = worlds.get(name, {})
        out += [f"{name} {k}: {base[k]} -> {v}" for k, v in w["spec"].items()
                if k != "description" and k in base and base[k] != v]
    out += [f"{name}: {w['summary']['queries']} queries (1 query = {100 / max(w['summary']['queries'], 1):.2f} "
            "points of recall)" for name, w in result["worlds"].items()]
    return out


def _header(result: dict[str, Any], command: str) -> list[str]:
    m, s = result["machine"], result["sizes"]
    proto = next(iter(result["worlds"].values()))["summary"]["protocol"]
    lines = []
    if result.get("reduced"):
        what = "it checks the command end to end and measures nothing" if result["mode"] == "paper-quick" else \
            "its numbers are measured, on smaller samples than the paper mode's"
        lines += [f"> **A reduced run (mode `{result['mode']}`): {what}.** How it differs from `--mode paper` "
                  "(`make paper`, hours on 2 cores): " + "; ".join(reduced_sizes(result)) + ".", ""]
    lines += ["Written by the command below from the data it makes; nothing in this section is typed by hand.", "",
              "```", command, "```", "",
              f"- mode `{result['mode']}`, oreos {result['oreos_version']}, commit `{result.get('commit')}`, started "
              f"{result['started_utc']} UTC, {result['seconds'] / 60:.1f} min in all (simulating the worlds not "
              "counted: they are made once and reused)",
              f"- machine: {m['cpus']} CPUs ({m['cpu']}), load average at the start "
              f"{', '.join(f'{x:.2f}' for x in m['load_average'])}, at the end "
              f"{', '.join(f'{x:.2f}' for x in result.get('load_average_end') or [])}; torch and ICP one thread",
              f"- yaw sweep {', '.join(f'{a:g}' for a in s['rotations_deg'])} deg; k = 1..{s['max_k']}; success: "
              f"the top-1 place within {proto['positive_radius_m']:g} m and the yaw after ICP within "
              f"{proto['yaw_tol_deg']:g} deg (the paper's)",
              f"- FPFH + RANSAC (`locnet++ + FR`): {s['fpfh_queries']} queries of each world (evenly spread, the "
              f"same every run) at the rotations that are multiples of {s['fpfh_rotation_step_deg']:g} deg, Open3D, "
              f"at most {s.get('fpfh_iterations', 100_000):,} RANSAC iterations",
              f"- evaluation-only seeds: {', '.join(str(x) for x in result['evaluation_seeds'])} (no training, "
              "validation or other evaluation uses them)"]
    if result.get("skipped"):
        lines.append("- **not run here**: " + "; ".join(f"`{n}` ({w})" for n, w in result["skipped"].items()))
    lines += ["", "| world | seed | what | map places | queries (1 query =) | the paper's data set | run time |",
              "|---|---|---|---|---|---|---|"]
    for name, w in result["worlds"].items():
        sm = w["summary"]
        lines.append(f"| {name} | {w['spec']['seed']} | {w['spec']['description']} | {sm['map_places']} | "
                     f"{sm['queries']} ({100 / max(sm['queries'], 1):.2f} points) | {w['paper_dataset']} | "
                     f"{w['seconds'] / 60:.1f} min |")
    return lines + [""]


def _claims(result: dict[str, Any]) -> list[str]:
    lines = ["## The paper's claims", "", "Rules: `src/oreos/evaluation/paper_claims.py`. Each line puts the row's "
             "random-initialisation control and Scan Context, measured in the same run, beside it.", "",
             "| world | row | claim | paper | measured | holds |", "|---|---|---|---|---|---|"]
    for name, w in result["worlds"].items():
        for c in w["claims"]:
            holds = "not measured" if c["holds"] is None else ("holds" if c["holds"] else "**does not hold**")
            lines.append(f"| {name} | {c['subject']} | {c['claim']} | {c['paper']} | {c['measured']} | {holds} |")
    return lines + [""]


def _fig4(name: str, w: dict[str, Any], fig: str | None) -> list[str]:
    sm = w["summary"]
    rots = sm["rotations_deg"]
    lines = [f"### Fig. 4, {name}: localization recall against the yaw discrepancy", "",
             f"Paper ({w['paper_dataset']}): {PAPER_FIG4[w['paper_dataset']]}.", "",
             "Recall % at every rotation of the sweep (columns, deg); the mean is over the rotations a row ran:", "",
             "| row | " + " | ".join(f"{a:g}" for a in rots) + " | mean | max - min |", "|---" * (len(rots) + 3) + "|"]
    for row, m in sm["methods"].items():
        r = m["localization_recall_vs_rotation"]
        vals = [v for v in r if v is not None]
        spread = max(vals) - min(vals) if vals else None
        lines.append(f"| {row} | " + " | ".join(_pct(v) for v in r) + f" | **{_pct(m['localization_recall_mean'])}** "
                     f"| {_pct(spread)} |")
    sub = w.get("fpfh_subset")
    if sub:
        lines += ["", f"`locnet++ + FR` ran on {len(sub['queries'])} queries (numbers {', '.join(map(str, sub['queries']))} "
                  f"of the {sm['queries']}) at {', '.join(f'{a:g}' for a in sub['rotations_deg'])} deg only. Every row on "
                  "those same pairs:", "",
                  "| row | " + " | ".join(f"{a:g}" for a in sub["rotations_deg"]) + " | mean | pairs |",
                  "|---" * (len(sub["rotations_deg"]) + 3) + "|"]
        for row, v in sub["on_subset"].items():
            lines.append(f"| {row} | " + " | ".join(_pct(x) for x in v["recall_vs_rotation"])
                         + f" | **{_pct(v['mean'])}** | {v['pairs']} |")
    if fig:
        lines += ["", f"![Fig. 4, {name}]({fig})"]
    return lines + [""]


def _fig5(name: str, w: dict[str, Any], fig: str | None) -> list[str]:
    ms = w["summary"]["methods"]
    rows = list(ms)
    lines = [f"### Fig. 5, {name}: place recognition recall@k", "", f"Paper: {PAPER_FIG5}.", "",
             f"Recall@k %, mean (std) over the {len(w['summary']['rotations_deg'])} rotations of the sweep (each "
             "row over those it ran), every k:", "",
             "| k | " + " | ".join(rows) + " |", "|---" * (len(rows) + 1) + "|"]
    K = max(len(m["recall_at_k_mean"]) for m in ms.values())
    for k in range(K):
        cells = []
        for m in ms.values():
            mu = m["recall_at_k_mean"][k] if k < len(m["recall_at_k_mean"]) else None
            sd = m["recall_at_k_std"][k] if k < len(m["recall_at_k_std"]) else None
            cells.append("-" if mu is None else f"{100 * mu:.1f} ({100 * (sd or 0):.1f})")
        lines.append(f"| {k + 1} | " + " | ".join(cells) + " |")
    if fig:
        lines += ["", f"![Fig. 5, {name}]({fig})"]
    return lines + [""]


def _table2(name: str, w: dict[str, Any]) -> list[str]:
    ds = w["paper_dataset"]
    lines = [f"### Table II, {name}: |yaw error| before ICP", "",
             f"Over the (rotation, query) pairs whose top-1 place is within "
             f"{w['summary']['protocol']['positive_radius_m']:g} m, the yaw measured against that place; "
             "recall: the share of them with an estimate.", "",
             "| row | mean [deg] | std [deg] | median [deg] | recall [%] | pairs | paper: mean / std / recall |",
             "|---|---|---|---|---|---|---|"]
    for row, m in w["summary"]["methods"].items():
        if not m["has_yaw"]:
            continue
        y = m["yaw"]
        p = PAPER_YAW[ds].get(PAPER_YAW_ROW_OF.get(row, ""))
        paper = f"{p[0]:.2f} / {p[1]:.2f} / {p[2]:.1f}" if p else "-"
        lines.append(f"| {row} | {_num(y['mean_abs_error_deg'])} | {_num(y['std_abs_error_deg'])} | "
                     f"{_num(y['median_abs_error_deg'])} | {_pct(y['estimate_fraction'])} | {y['count']} | {paper} |")
    return lines + [""]


def _table1(name: str, w: dict[str, Any]) -> list[str]:
    ds = w["paper_dataset"]
    heads = [STAGE_HEADS[s] for s in STAGES]
    lines = [f"### Table I, {name}: runtime per query [ms]", "",
             "Median per stage over this run's queries, on this machine (one thread; the paper: a GTX 980 Ti and an "
             "i7-4810MQ). `locnet++ + FR` adds LocNet++'s stages to FPFH's; the paper's FPFH row has FPFH's alone.", "",
             "| row | " + " | ".join(heads) + " | Total | paper's row (" + ds + "): " + " / ".join(heads) + " / Total |",
             "|---" * (len(heads) + 3) + "|"]
    for row, m in w["summary"]["methods"].items():
        rt = m["runtime_ms"]
        p = PAPER_RUNTIME_MS[ds].get(PAPER_ROW_OF.get(row, ""))
        paper = " / ".join(_num(p.get(s), 1) if s in p else "-" for s in STAGES) + f" / {p['total']:g}" if p else "-"
        lines.append(f"| {row} | " + " | ".join(_num(rt.get(s), 1) for s in STAGES)
                     + f" | **{_num(rt.get('total'), 1)}** | {paper} |")
    return lines + [""]


def _demo(name: str, w: dict[str, Any]) -> list[str]:
    sm = w["summary"]
    p = sm["protocol"]
    lines = [f"### {name}: the same queries by `oreos demo`'s criteria", "",
             f"Top-1 place within {p['demo_place_radius_m']:g} m; pose after the one ICP within "
             f"{p['demo_pose_tol_m']:g} m / {p['demo_pose_tol_deg']:g} deg; means over the rotations, %.", "",
             f"| row | place within {p['positive_radius_m']:g} m (recall@1) | place within "
             f"{p['demo_place_radius_m']:g} m | pose within {p['demo_pose_tol_m']:g} m / {p['demo_pose_tol_deg']:g} "
             "deg | paper's success |",
             "|---|---|---|---|---|"]
    for row, m in sm["methods"].items():
        d = m["demo_criteria"]
        lines.append(f"| {row} | {_pct(m['recall_at_k_mean'][0] if m['recall_at_k_mean'] else None)} | "
                     f"{_pct(d['place_recall_mean'])} | {_pct(d['pose_recall_mean'])} | "
                     f"{_pct(m['localization_recall_mean'])} |")
    return lines + [""]


def _reconcile(result: dict[str, Any]) -> list[str]:
    """What ``oreos demo`` does beside this run, from the code (:mod:`oreos.evaluation.demo_protocol`)."""
    from oreos.evaluation.demo_protocol import differences, differences_markdown

    first = next(iter(result["worlds"].values()))
    p = first["summary"]["protocol"]
    ranking = next(d.evaluation for d in differences(p, rerank=int(result["sizes"]["rerank"])) if d.setting == "ranking")
    return ["## `oreos demo`'s figure and this page", "",
            "`oreos demo` reports more than `oreos evaluate` on the same world: they count different "
            "things. Every setting, read off the code (`oreos.evaluation.demo_protocol`, `LocalizerConfig`, "
            "`ProtocolConfig`); the rows `... / rerank` rank as the demo does:", ""] + \
        differences_markdown(p, rerank=1, evaluation="oreos evaluate` and this page's rows `oreos`, `oreos-eq") + \
        ["", "Rows `... / rerank`: " + ranking + ". Each world's last table counts the demo's place and pose "
         "criteria on this page's queries.", ""]


def section(result: dict[str, Any], command: str, figures: dict[str, dict[str, str]] | None = None) -> str:
    """The generated section's Markdown; ``figures``: world -> {"fig4": path, "fig5": path} relative to the page."""
    figures = figures or {}
    lines = _header(result, command) + _claims(result)
    for name, w in result["worlds"].items():
        lines += [f"## {name}", ""]
        lines += _fig4(name, w, figures.get(name, {}).get("fig4"))
        lines += _fig5(name, w, figures.get(name, {}).get("fig5"))
        lines += _table2(name, w) + _table1(name, w) + _demo(name, w)
    lines += _reconcile(result)
    return "\n".join(lines).rstrip() + "\n"


def write_figures(result: dict[str, Any], folder: Path, rel: str = "") -> dict[str, dict[str, str]]:
    """Fig. 4 and Fig. 5 of every world as PNGs in ``folder``; returns their paths as the page links them."""
    import numpy as np

    from oreos.evaluation import plots

    out: dict[str, dict[str, str]] = {}
    tag = "paper" if result["mode"] == "paper" else result["mode"].replace("-", "_")
    for name, w in result["worlds"].items():
        ms = w["summary"]["methods"]
        rots = np.asarray(w["summary"]["rotations_deg"], dtype=np.float64)
        rec = {r: np.array([np.nan if v is None else v for v in m["localization_recall_vs_rotation"]]) for r, m in ms.items()}
        f4, f5 = f"{tag}_{name}_fig4.png", f"{tag}_{name}_fig5.png"
        plots.plot_recall_vs_rotation(rots, rec, folder / f4, f"Fig. 4 ({name}): localization recall, k = 1")
        curves = {r: (np.array([np.nan if v is None else v for v in m["recall_at_k_mean"]]),
                      np.array([0.0 if v is None else v for v in m["recall_at_k_std"]])) for r, m in ms.items()}
        plots.plot_recall_at_k(curves, folder / f5, f"Fig. 5 ({name}): place recognition")
        out[name] = {"fig4": rel + f4, "fig5": rel + f5}
    return out


def slim(result: dict[str, Any]) -> dict[str, Any]:
    """The result without the per-query records (the page's numbers, for docs/)."""
    out = {**result, "worlds": {}}
    for name, w in result["worlds"].items():
        sm = {**w["summary"], "methods": {r: {k: v for k, v in m.items() if k != "records"}
                                          for r, m in w["summary"]["methods"].items()}}
        out["worlds"][name] = {**w, "summary": sm}
    return out


def write_outputs(result: dict[str, Any], command: str, out_dir: Path | None, docs: Path | None = None) -> None:
    """``out_dir``: ``paper.json`` (every per-query record), ``paper.md`` (the section) and the figures;
    ``docs``: the section written into that page, its figures in ``img/`` beside it, ``paper.json`` without records."""
    from oreos.evaluation.benchmark_report import _jsonable
    from oreos.evaluation.pages import write_between_markers

    data = _jsonable(result)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out_dir / "paper.json", data)
        atomic_write_text(out_dir / "paper.md", section(data, command, write_figures(data, out_dir)))
    if docs is not None:
        figs = write_figures(data, docs.parent / "img", "img/")
        atomic_write_json(docs.with_suffix(".json"), slim(data))
        write_between_markers(docs, BEGIN, END, section(data, command, figs))


README_BEGIN = "<!-- docs/paper.md claims: begin -->"
README_END = "<!-- docs/paper.md claims: end -->"


def readme_lines(result: dict[str, Any]) -> list[str]:
    """One README line per claim of the paper: its verdict on every world (``tests/test_paper.py`` checks the
    README's block against the committed ``docs/paper.json``)."""
    by: dict[tuple[str, str], list[str]] = {}
    for name, w in result["worlds"].items():
        for c in w["claims"]:
            verdict = "not measured" if c["holds"] is None else ("holds" if c["holds"] else "does not hold")
            by.setdefault((c["subject"], c["claim"]), []).append(f"{name}: {verdict}")
    return [f"- `{subject}`: {claim} — {'; '.join(v)}" for (subject, claim), v in by.items()]
