"""The paper's claims, each judged on one world's numbers by a rule written here: holds / does not hold, by how much.

Every function takes the world's summary (:func:`oreos.evaluation.report.summarize`:
``summary["methods"][row]`` holds ``localization_recall_vs_rotation``,
``recall_at_k_mean``, ``yaw`` and ``runtime_ms``) and returns a :class:`Claim`
whose ``measured`` text puts the row's random-initialisation control and Scan
Context beside it. A claim whose rows were not run says so (``holds`` None).

The rules (a ``point`` is a percentage point of recall):

* **flat**: every rotation's localization recall within :data:`FLAT_POINTS`
  of the row's mean over the sweep.
* **level**: at 0 deg the row is no more than :data:`LEVEL_POINTS` below
  LocNet++ (NCLT: the paper has both at about 60 %); on KITTI, the row's mean
  is above LocNet (base)'s.
* **collapse**: LocNet's mean recall over the rotations of 30 deg and more is
  at most :data:`COLLAPSE_SHARE` of its recall at 0 deg.
* **FR band** (NCLT): LocNet++ + FR's mean over its rotations of 30 deg and
  more lies in 20-40 %; **FR leads** (KITTI): its mean is the highest of every
  row on the same (rotation, query) pairs.
* **beats LocNet**: the row's recall@k (mean over the rotations) is at least
  LocNet (base)'s at every k.
* **yaw**: the row's mean |yaw error| before ICP is at most the paper's and
  it gives an estimate for every correct top-1 place (100 % recall).
* **faster**: the row's total median ms per query is below LocNet++ + FR's.

Issue 27's targets, beyond the paper's words: at least LocNet (base)'s localization recall at every rotation of
30 deg and more; recall@k at least LocNet's for k >= 5; the recall@1 error at most half the random control's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from oreos.evaluation.paper_spec import PAPER_FR_BAND, PAPER_NCLT_SMALL_YAW_RECALL, PAPER_RUNTIME_MS, PAPER_YAW

FLAT_POINTS = 0.10
LEVEL_POINTS = 0.10
COLLAPSE_SHARE = 0.25
MISALIGNED_DEG = 30.0

OREOS, OREOS_EQ, LOCNET, LOCNET_PP, FR, SC = "oreos", "oreos-eq / rerank", "locnet", "locnet++", "locnet++ + FR", "scancontext"


@dataclass(frozen=True)
class Claim:
    world: str
    subject: str
    claim: str
    paper: str
    measured: str
    holds: bool | None
    """None: a row it needs was not run."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f} %"


def _vals(xs: list[float | None]) -> np.ndarray:
    return np.array([np.nan if x is None else float(x) for x in xs], dtype=np.float64)


def _mean(xs: np.ndarray) -> float:
    xs = xs[np.isfinite(xs)]
    return float(xs.mean()) if len(xs) else float("nan")


def controls_text(summary: dict[str, Any], controls: dict[str, str | None], row: str, key: str = "mean") -> str:
    """``(random control X, Scan Context Y)`` of the mean localization recall (``key="mean"``) or recall@1."""
    ms = summary["methods"]

    def val(name: str | None) -> str:
        if name is None or name not in ms:
            return "-"
        m = ms[name]
        return _pct(m["localization_recall_mean"] if key == "mean" else (m["recall_at_k_mean"] or [None])[0])

    return f"random control {val(controls.get(row))}, Scan Context {val(SC)}"


def _missing(world: str, subject: str, claim: str, paper: str, rows: list[str]) -> Claim:
    return Claim(world, subject, claim, paper, f"not measured: no {', '.join(rows)} row", None)


def flat(world: str, summary: dict[str, Any], controls: dict[str, str | None], row: str = OREOS) -> Claim:
    claim, paper = "localization recall stays flat as the yaw grows", "OREOS flat over 0-180 deg (Fig. 4)"
    ms = summary["methods"]
    if row not in ms:
        return _missing(world, row, claim, paper, [row])
    r = _vals(ms[row]["localization_recall_vs_rotation"])
    mean = _mean(r)
    dev = float(np.nanmax(np.abs(r - mean))) if np.isfinite(r).any() else float("nan")
    holds = bool(math.isfinite(dev) and dev <= FLAT_POINTS)
    return Claim(world, row, claim, paper,
                 f"mean {_pct(mean)}, {_pct(float(np.nanmin(r)))} to {_pct(float(np.nanmax(r)))}: farthest "
                 f"{100 * dev:.1f} points from the mean (rule: {100 * FLAT_POINTS:.0f}); "
                 f"{controls_text(summary, controls, row)}", holds)


def level(world: str, dataset: str, summary: dict[str, Any], controls: dict[str, str | None],
          row: str = OREOS) -> Claim:
    ms = summary["methods"]
    if dataset == "NCLT":
        claim = "at small yaw about as high as LocNet++"
        paper = f"both about {100 * PAPER_NCLT_SMALL_YAW_RECALL:.0f} % (Fig. 4, NCLT)"
        if row not in ms or LOCNET_PP not in ms:
            return _missing(world, row, claim, paper, [row, LOCNET_PP])
        a = _vals(ms[row]["localization_recall_vs_rotation"])[0]
        b = _vals(ms[LOCNET_PP]["localization_recall_vs_rotation"])[0]
        holds = bool(a >= b - LEVEL_POINTS)
        return Claim(world, row, claim, paper, f"at 0 deg {_pct(a)} against LocNet++ {_pct(b)} "
                     f"({100 * (a - b):+.1f} points; rule: no more than {100 * LEVEL_POINTS:.0f} below); "
                     f"{controls_text(summary, controls, row)}", holds)
    claim, paper = "localization recall above LocNet (base)", "OREOS above LocNet (base) (Fig. 4, KITTI)"
    if row not in ms or LOCNET not in ms:
        return _missing(world, row, claim, paper, [row, LOCNET])
    a, b = ms[row]["localization_recall_mean"], ms[LOCNET]["localization_recall_mean"]
    holds = a is not None and b is not None and a > b
    return Claim(world, row, claim, paper, f"mean {_pct(a)} against LocNet {_pct(b)} "
                 f"({100 * ((a or 0) - (b or 0)):+.1f} points); {controls_text(summary, controls, row)}", bool(holds))


def collapse(world: str, summary: dict[str, Any], controls: dict[str, str | None]) -> Claim:
    claim, paper = "LocNet without a yaw estimate collapses as the yaw grows", "LocNet fails for larger yaw (Fig. 4)"
    ms = summary["methods"]
    if LOCNET not in ms:
        return _missing(world, LOCNET, claim, paper, [LOCNET])
    rots = np.asarray(summary["rotations_deg"], dtype=np.float64)
    r = _vals(ms[LOCNET]["localization_recall_vs_rotation"])
    at0, rest = r[0], _mean(r[rots >= MISALIGNED_DEG])
    holds = bool(at0 > 0 and math.isfinite(rest) and rest <= COLLAPSE_SHARE * at0)
    share = f"{rest / at0:.2f} of it" if at0 > 0 and math.isfinite(rest) else "-"
    return Claim(world, LOCNET, claim, paper, f"0 deg {_pct(at0)}, {MISALIGNED_DEG:.0f}-{rots.max():.0f} deg mean {_pct(rest)} "
                 f"({share}; rule: at most {COLLAPSE_SHARE:.2f}); {controls_text(summary, controls, LOCNET)}", holds)


def fr(world: str, dataset: str, summary: dict[str, Any], on_subset: dict[str, dict[str, Any]]) -> Claim:
    ms = summary["methods"]
    rots = np.asarray(summary["rotations_deg"], dtype=np.float64)
    if dataset == "NCLT":
        lo, hi = PAPER_FR_BAND
        claim = "LocNet++ with FPFH + RANSAC holds 20-40 % for misaligned scans"
        paper = f"{100 * lo:.0f}-{100 * hi:.0f} % (Fig. 4, NCLT)"
        if FR not in ms:
            return _missing(world, FR, claim, paper, [FR])
        r = _vals(ms[FR]["localization_recall_vs_rotation"])
        m = _mean(r[rots >= MISALIGNED_DEG])
        holds = bool(math.isfinite(m) and lo <= m <= hi)
        return Claim(world, FR, claim, paper, f"mean over its rotations of {MISALIGNED_DEG:.0f} deg and more "
                     f"{_pct(m)} ({ms[FR]['evaluated_queries']} queries)", holds)
    claim, paper = "LocNet++ with FPFH + RANSAC leads", "LocNet++ + FR leads, FR almost 100 % (Fig. 4, KITTI)"
    if FR not in ms or not on_subset:
        return _missing(world, FR, claim, paper, [FR])
    means = {n: v["mean"] for n, v in on_subset.items() if v.get("mean") is not None}
    mine = means.get(FR)
    others = {n: v for n, v in means.items() if n != FR}
    best = max(others, key=lambda n: others[n]) if others else None
    holds = mine is not None and best is not None and mine >= others[best]
    return Claim(world, FR, claim, paper, f"mean {_pct(mine)} on its (rotation, query) pairs; the best other row "
                 f"there: {best} {_pct(others.get(best) if best else None)}", bool(holds))


def beats_locnet(world: str, summary: dict[str, Any], controls: dict[str, str | None], row: str = OREOS) -> Claim:
    claim, paper = "place recognition beats LocNet (base) at every k", "OREOS above LocNet (base) (Fig. 5)"
    ms = summary["methods"]
    if row not in ms or LOCNET not in ms:
        return _missing(world, row, claim, paper, [row, LOCNET])
    a, b = _vals(ms[row]["recall_at_k_mean"]), _vals(ms[LOCNET]["recall_at_k_mean"])
    d = a - b
    if not np.isfinite(d).any():
        return Claim(world, row, claim, paper, "no recall@k measured", False)
    worst = int(np.nanargmin(d))
    holds = bool(np.isfinite(d).all() and (d >= 0).all())
    return Claim(world, row, claim, paper, f"recall@1 {_pct(a[0])} against {_pct(b[0])} ({100 * d[0]:+.1f} points), "
                 f"recall@{len(a)} {_pct(a[-1])} against {_pct(b[-1])} ({100 * d[-1]:+.1f}); smallest gap "
                 f"{100 * d[worst]:+.1f} at k = {worst + 1}; recall@1: {controls_text(summary, controls, row, 'r1')}",
                 holds)


def yaw(world: str, dataset: str, summary: dict[str, Any], controls: dict[str, str | None], row: str = OREOS) -> Claim:
    p_mean, p_std, p_rec = PAPER_YAW[dataset]["OREOS"]
    claim = "yaw error before ICP no worse than the paper's, at 100 % yaw recall"
    paper = f"{p_mean:.2f} deg mean, {p_std:.2f} std, {p_rec:.0f} % recall (Table II, {dataset})"
    ms = summary["methods"]
    if row not in ms:
        return _missing(world, row, claim, paper, [row])
    y = ms[row]["yaw"]
    mean, frac = y["mean_abs_error_deg"], y["estimate_fraction"]
    holds = mean is not None and frac is not None and mean <= p_mean and frac >= 1.0
    ctrl = ms.get(controls.get(row) or "", {}).get("yaw", {}).get("mean_abs_error_deg")
    sc = ms.get(SC, {}).get("yaw", {}).get("mean_abs_error_deg")

    def deg(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f} deg"

    return Claim(world, row, claim, paper, f"{deg(mean)} mean ({'-' if mean is None else f'{mean - p_mean:+.2f}'} "
                 f"against the paper), {deg(y['std_abs_error_deg'])} std, {_pct(frac)} recall over {y['count']} "
                 f"correct top-1 places; random control {deg(ctrl)}, Scan Context {deg(sc)}", bool(holds))


def faster(world: str, dataset: str, summary: dict[str, Any], row: str = OREOS) -> Claim:
    paper_ratio = PAPER_RUNTIME_MS[dataset]["OREOS"]["total"] / PAPER_RUNTIME_MS[dataset]["FPFH"]["total"]
    claim = "runs faster than LocNet + FPFH + RANSAC"
    paper = f"{PAPER_RUNTIME_MS[dataset]['OREOS']['total']:g} against {PAPER_RUNTIME_MS[dataset]['FPFH']['total']:g} ms " \
            f"({paper_ratio:.3f} of it; Table I, {dataset})"
    ms = summary["methods"]
    if row not in ms or FR not in ms:
        return _missing(world, row, claim, paper, [row, FR])
    a, b = ms[row]["runtime_ms"].get("total"), ms[FR]["runtime_ms"].get("total")
    holds = a is not None and b is not None and a < b
    ratio = f"{a / b:.3f} of it" if a is not None and b else "-"
    return Claim(world, row, claim, paper, f"{'-' if a is None else f'{a:.1f}'} against "
                 f"{'-' if b is None else f'{b:.1f}'} ms median per query on this machine ({ratio})", bool(holds))


TARGET_FROM_K = 5
"""Issue 27's target: recall@k at least LocNet (base)'s for every k from this one."""
TARGET_ERROR_SHARE = 0.5
"""Issue 27's target: the row's recall@1 error (1 - recall@1) at most this share of its random control's."""


def above_locnet_misaligned(world: str, summary: dict[str, Any], controls: dict[str, str | None],
                            row: str = OREOS) -> Claim:
    claim = f"localization recall at least LocNet (base)'s at every yaw of {MISALIGNED_DEG:.0f} deg and more"
    paper = "issue 27's target (Fig. 4: LocNet fails for larger yaw)"
    ms = summary["methods"]
    if row not in ms or LOCNET not in ms:
        return _missing(world, row, claim, paper, [row, LOCNET])
    rots = np.asarray(summary["rotations_deg"], dtype=np.float64)
    d = (_vals(ms[row]["localization_recall_vs_rotation"]) - _vals(ms[LOCNET]["localization_recall_vs_rotation"]))
    d = d[rots >= MISALIGNED_DEG]
    if not np.isfinite(d).any():
        return Claim(world, row, claim, paper, "no rotation of 30 deg or more measured", False)
    worst = float(np.nanmin(d))
    at = float(rots[rots >= MISALIGNED_DEG][int(np.nanargmin(d))])
    return Claim(world, row, claim, paper, f"smallest gap {100 * worst:+.1f} points at {at:g} deg; "
                 f"{controls_text(summary, controls, row)}", bool(np.isfinite(d).all() and worst >= 0))


def beats_locnet_from_k(world: str, summary: dict[str, Any], row: str = OREOS, from_k: int = TARGET_FROM_K) -> Claim:
    claim = f"recall@k at least LocNet (base)'s for k >= {from_k}"
    paper = "issue 27's target (Fig. 5: OREOS above LocNet (base))"
    ms = summary["methods"]
    if row not in ms or LOCNET not in ms:
        return _missing(world, row, claim, paper, [row, LOCNET])
    d = (_vals(ms[row]["recall_at_k_mean"]) - _vals(ms[LOCNET]["recall_at_k_mean"]))[from_k - 1:]
    if not len(d) or not np.isfinite(d).any():
        return Claim(world, row, claim, paper, f"no recall@{from_k} or beyond measured", False)
    worst = int(np.nanargmin(d))
    return Claim(world, row, claim, paper, f"smallest gap {100 * d[worst]:+.1f} points at k = {worst + from_k}",
                 bool(np.isfinite(d).all() and (d >= 0).all()))


def halves_control(world: str, summary: dict[str, Any], controls: dict[str, str | None], row: str = OREOS) -> Claim:
    claim = "cuts its random initialisation's recall@1 error by at least half"
    paper = "issue 27's target (learning pays)"
    ms = summary["methods"]
    ctrl = controls.get(row)
    if row not in ms or ctrl is None or ctrl not in ms:
        return _missing(world, row, claim, paper, [row, str(ctrl)])
    a, b = ms[row]["recall_at_k_mean"][0], ms[ctrl]["recall_at_k_mean"][0]
    if a is None or b is None:
        return Claim(world, row, claim, paper, "no recall@1 measured", False)
    err, err_c = 1.0 - a, 1.0 - b
    sc = _pct((ms.get(SC, {}).get("recall_at_k_mean") or [None])[0])
    if err_c <= 0:  # nothing to halve: the world cannot tell whether learning paid
        return Claim(world, row, claim, paper, f"recall@1 error {100 * err:.1f} % against its random control's "
                     f"0.0 %: the control makes no error, nothing to halve; Scan Context's recall@1 {sc}", None)
    return Claim(world, row, claim, paper, f"recall@1 error {100 * err:.1f} % against its random control's "
                 f"{100 * err_c:.1f} % ({err / err_c:.2f} of it; rule: at most {TARGET_ERROR_SHARE:.2f}); Scan "
                 f"Context's recall@1 {sc}", bool(err <= TARGET_ERROR_SHARE * err_c))


def world_claims(world: str, dataset: str, summary: dict[str, Any], controls: dict[str, str | None],
                 on_subset: dict[str, dict[str, Any]]) -> list[Claim]:
    """Every claim of the paper on one world, for OREOS and then for ``oreos-eq / rerank`` (not in the paper)."""
    out = [flat(world, summary, controls), level(world, dataset, summary, controls), collapse(world, summary, controls),
           fr(world, dataset, summary, on_subset), beats_locnet(world, summary, controls),
           yaw(world, dataset, summary, controls), faster(world, dataset, summary)]
    rows = [OREOS] + ([OREOS_EQ] if OREOS_EQ in summary["methods"] else [])
    if OREOS_EQ in summary["methods"]:
        out += [flat(world, summary, controls, OREOS_EQ), beats_locnet(world, summary, controls, OREOS_EQ),
                yaw(world, dataset, summary, controls, OREOS_EQ), faster(world, dataset, summary, OREOS_EQ)]
    for row in rows:  # issue 27's targets beyond the paper's own words
        out += [above_locnet_misaligned(world, summary, controls, row), beats_locnet_from_k(world, summary, row),
                halves_control(world, summary, controls, row)]
    return out
