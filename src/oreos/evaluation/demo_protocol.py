"""``oreos demo``'s way of counting, written once, and how it differs from the paper protocol's, read off the code.

``oreos demo`` (:mod:`oreos.cli.demo`) takes its criteria from here; the
paper protocol (:class:`oreos.evaluation.splits.ProtocolConfig`) counts the
demo's criteria on its own queries with these same numbers. The demo's
re-ranking, k and yaw hypotheses are the localizer's defaults
(:class:`oreos.localization.config.LocalizerConfig`). :func:`differences`
puts every setting of the two side by side from these objects, so a page that
prints it says what the code does, never a number typed by hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from oreos.localization.config import LocalizerConfig

DEMO_PLACE_RADIUS_M = 3.0
"""``oreos demo``: a retrieved place is right if it lies within this distance of the query."""
DEMO_POSE_TOL_M, DEMO_POSE_TOL_DEG = 1.0, 5.0
"""``oreos demo``: a localization is correct if it is within these of the ground truth."""
DEMO_K = 5
"""``oreos demo --k``'s default: candidates the localizer verifies."""
DEMO_HEADINGS_DEG = (0.0, 360.0)
"""``oreos demo`` turns every session-1 scan to a heading drawn uniformly from this range."""


@dataclass(frozen=True)
class Difference:
    """One setting: what ``oreos demo`` does, what the evaluation does, and whether they are the same."""

    setting: str
    demo: str
    evaluation: str

    @property
    def same(self) -> bool:
        return self.demo == self.evaluation


def differences(protocol: dict[str, Any], *, rerank: int = 1) -> list[Difference]:
    """The demo's settings beside those of an evaluation run with ``protocol`` (a summary's ``"protocol"``
    dict: ``positive_radius_m``, ``yaw_tol_deg``, ``query_spacing_m``, ``max_k``) and ``rerank`` (1: ``v``
    alone)."""
    loc = LocalizerConfig()
    demo_rerank = f"the first {loc.rerank} places by `v`, re-ranked by the aligned correlation of `w`" \
        if loc.rerank > 1 else "`v` alone"
    eval_rerank = f"the first {rerank} places by `v`, re-ranked by the aligned correlation of `w`" \
        if rerank > 1 else "`v` alone"
    offsets = " / ".join(f"{o:+g}" for o in loc.yaw_offsets_deg)
    r, tol, sp = protocol["positive_radius_m"], protocol["yaw_tol_deg"], protocol["query_spacing_m"]
    lo, hi = DEMO_HEADINGS_DEG
    return [
        Difference("queries", "every session-1 scan", f"the scans with a map place within {r:g} m, at least "
                   f"{sp:g} m apart"),
        Difference("heading of a query", f"one, drawn uniformly from {lo:g}-{hi:g} deg",
                   "each rotation of the sweep, every one counted"),
        Difference("place counted right", f"top-1 place within {DEMO_PLACE_RADIUS_M:g} m",
                   f"top-1 place within {r:g} m"),
        Difference("success", f"the pose after ICP within {DEMO_POSE_TOL_M:g} m / {DEMO_POSE_TOL_DEG:g} deg "
                   "and the localizer's own success", f"top-1 place within {r:g} m and the yaw after ICP within "
                   f"{tol:g} deg"),
        Difference("ranking", demo_rerank, eval_rerank),
        Difference("candidates verified (k)", f"up to {DEMO_K}, the first verified one ends the search",
                   f"1 (the top-1 place; recall@k up to k = {protocol['max_k']} is counted apart)"),
        Difference("yaw tries", f"the model's yaw, then {offsets} deg added, at most {loc.max_icp_tries} ICP "
                   "alignments", "the model's yaw, one ICP"),
    ]


def differences_markdown(protocol: dict[str, Any], *, rerank: int = 1, evaluation: str = "oreos evaluate") -> list[str]:
    """:func:`differences` as a Markdown table."""
    rows = differences(protocol, rerank=rerank)
    lines = [f"| setting | `oreos demo` | `{evaluation}` |", "|---|---|---|"]
    lines += [f"| {d.setting} | {d.demo} | {'same' if d.same else d.evaluation} |" for d in rows]
    return lines
