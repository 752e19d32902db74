"""The real cases of ``cross_sensor.py`` with every method through one protocol, and the Avia walk's localizer.

For each case (a map of real scans of one LiDAR, queries of the same LiDAR
with a reference pose) and each method (:class:`oreos.baselines.base.Method`:
the shipped model, the same architecture at random initialisation, Scan
Context; the shipped model also through the other input it could take,
:func:`oreos.map.describe.sensor_rows_view`):

- *top-1 right*: the best map place among the query's candidates is a right
  place (the case says which: one of the two nearest keyframes, or within
  5 m and 60 deg for the Avia's revisits);
- *pose right*: ICP (the localizer's registration, :mod:`oreos.registration`)
  from the method's yaw at its top-1 place lands within 0.3 m and 1 deg of
  the reference (no verification: the localizer's verdicts are the CLI part).

The Avia walk's localizer (:func:`avia_localization`): a query's map is the
keyframes more than 30 s older than it (the loop-closure protocol), so a
query is never found by its own neighbours in time; each query is localized
by :class:`oreos.localization.localizer.Localizer` as ``oreos localize`` does,
the map's sensor ``avia`` (as ``oreos build-map --sensor avia``), for the
shipped model and its random initialisation.

Writes its tables between the markers of ``docs/cross_sensor.md``::

    .venv/bin/python benchmarks/cross_sensor_methods.py [--data ../shared/data] [--docs docs/cross_sensor.md]

Only the cases named above are used: the data README's cases kept back for
checking are not read.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cross_sensor import pose_error
from oreos.geometry import rot_z, wrap_deg, yaw_deg_of
from oreos.io.readers import read_scan
from oreos.registration import RegistrationConfig, prepare_source, prepare_target, register

MAX_ERROR_M = 0.3
MAX_ERROR_DEG = 1.0
REVISIT_M = 5.0
REVISIT_DEG = 60.0
EXCLUDE_S = 30.0


@dataclass
class RealCase:
    """Map scans with poses, queries with reference poses; ``candidates(q)``: the map places query ``q`` may
    match (default all), ``right(q, place)``: whether a place is a right top-1 for it."""

    name: str
    sensor: str
    map_points: list[np.ndarray]
    map_poses: list[np.ndarray]
    query_points: list[np.ndarray]
    query_poses: list[np.ndarray]
    candidates: Callable[[int], np.ndarray] | None = None
    right: Callable[[int, int], bool] | None = None
    retrieval_trivial: bool = False


@dataclass
class MethodTally:
    trials: int = 0
    top1: int = 0
    pose: int = 0
    candidates: list[int] = field(default_factory=list)
    """Map places each query was ranked among."""
    err_m: list[float] = field(default_factory=list)
    err_deg: list[float] = field(default_factory=list)


def turned(points: np.ndarray, heading_deg: float) -> np.ndarray:
    """The scan as its sensor sees it turned by ``heading_deg`` (points rotated by -heading; pose by +heading)."""
    out = points.copy()
    out[:, :3] = points[:, :3] @ rot_z(float(heading_deg))[:3, :3].astype(np.float32)
    return out


def pose_of(line: np.ndarray) -> np.ndarray:
    return np.vstack([np.asarray(line, dtype=np.float64).reshape(3, 4), [0, 0, 0, 1]])


def nearest_two(map_poses: Sequence[np.ndarray]) -> Callable[[np.ndarray], Callable[[int], bool]]:
    xy = np.array([T[:2, 3] for T in map_poses])

    def right_for(T_ref: np.ndarray) -> Callable[[int], bool]:
        near = set(np.argsort(np.hypot(*(xy - T_ref[:2, 3]).T))[:2].tolist())
        return lambda place: place in near

    return right_for


def mulran_case(data: Path, headings: Sequence[int]) -> RealCase:
    d = data / "mulran" / "KAIST03"
    poses = [pose_of(p) for p in np.loadtxt(d / "poses.txt")]
    scans = [read_scan(f) for f in sorted((d / "Scans").glob("*.pcd"))]
    map_poses = poses[0::2]
    qp, qT, rights = [], [], []
    near = nearest_two(map_poses)
    for i in range(1, len(scans), 2):
        for h in headings:
            qp.append(turned(scans[i], h))
            qT.append(poses[i] @ rot_z(float(h)))
            rights.append(near(poses[i]))
    return RealCase("mulran-kaist03", "os1-64", scans[0::2], map_poses, qp, qT,
                    right=lambda q, place: rights[q](place))


def hdl32_cases(data: Path, headings: Sequence[int]) -> list[RealCase]:
    d = data / "hdl32_pair"
    a, b = read_scan(d / "251370668.pcd"), read_scan(d / "251371071.pcd")
    rel = np.loadtxt(d / "relative.txt")
    cases = []
    for name, place, query, T in (("251370668", a, b, rel), ("251371071", b, a, np.linalg.inv(rel))):
        cases.append(RealCase(f"hdl32-pair ({name} map)", "hdl32", [place], [np.eye(4)],
                              [turned(query, h) for h in headings], [T @ rot_z(float(h)) for h in headings],
                              retrieval_trivial=True))
    return cases


def avia_walk(data: Path) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    d = data / "avia" / "hku_mb"
    scans = [read_scan(f) for f in sorted((d / "scans").glob("*.pcd"))]
    return scans, np.stack([pose_of(p) for p in np.loadtxt(d / "poses_kitti.txt")]), np.loadtxt(d / "times.txt")


def revisits(poses: np.ndarray, times: np.ndarray) -> tuple[list[int], list[int]]:
    """Keyframes within 5 m of one more than 30 s older: those where an older one looked the same way (within
    60 deg), and those where only the reverse way (the README's 39 and 38)."""
    yaw = np.array([yaw_deg_of(T) for T in poses])
    same, reverse = [], []
    for i in range(len(times)):
        old = np.flatnonzero(times < times[i] - EXCLUDE_S)
        near = old[np.linalg.norm(poses[old, :3, 3] - poses[i, :3, 3], axis=1) < REVISIT_M]
        if len(near):
            dy = np.abs((yaw[near] - yaw[i] + 180.0) % 360.0 - 180.0)
            (same if (dy < REVISIT_DEG).any() else reverse).append(i)
    return same, reverse


def avia_case(data: Path) -> RealCase:
    scans, poses, times = avia_walk(data)
    same, _ = revisits(poses, times)
    yaw = np.array([yaw_deg_of(T) for T in poses])

    def right(q: int, place: int) -> bool:
        i = same[q]
        near = np.linalg.norm(poses[place, :3, 3] - poses[i, :3, 3]) < REVISIT_M
        return bool(near and abs(wrap_deg(yaw[place] - yaw[i])) < REVISIT_DEG)

    return RealCase("avia-hku-mb (same-direction revisits)", "avia", scans, list(poses), [scans[i] for i in same],
                    [poses[i] for i in same], candidates=lambda q: np.flatnonzero(times < times[same[q]] - EXCLUDE_S),
                    right=right)


def run_method(method, case: RealCase, config: RegistrationConfig) -> MethodTally:
    """Top-1 and the pose from its yaw for every query of ``case`` (see the module docstring)."""
    method.build_map([method.describe(p) for p in case.map_points], lambda i: case.map_points[i])
    targets: dict[int, object] = {}
    tally = MethodTally()
    for q, (pts, T_ref) in enumerate(zip(case.query_points, case.query_poses)):
        tally.trials += 1
        d = method.describe(pts)
        allowed = np.arange(len(case.map_points)) if case.candidates is None else case.candidates(q)
        ranked = method.retrieve(d, len(case.map_points))
        tally.candidates.append(len(allowed))
        order = [int(i) for i in ranked.indices if int(i) in set(allowed.tolist())]
        if not order:
            continue
        top = order[0]
        if case.right is None or case.right(q, top):
            tally.top1 += 1
        yaw = method.estimate_yaw(d, top)
        if yaw is None:
            continue
        if top not in targets:
            targets[top] = prepare_target(case.map_points[top], config)
        res = register(targets[top], prepare_source(pts, config), rot_z(float(yaw)), config)
        err_m, err_deg = pose_error(case.map_poses[top] @ res.T_target_source, T_ref)
        if err_m <= MAX_ERROR_M and err_deg <= MAX_ERROR_DEG:
            tally.pose += 1
            tally.err_m.append(err_m)
            tally.err_deg.append(err_deg)
    return tally


def methods_for(case: RealCase, shipped, random_init) -> dict[str, object]:
    """The methods compared on ``case``: the shipped model through its own projection and through the sensor's
    own field of view, its random initialisation (own projection), Scan Context."""
    from oreos.baselines.deep import DeepMethod
    from oreos.baselines.scancontext import ScanContextMethod
    from oreos.map.describe import sensor_rows_view
    from oreos.sensors import get_sensor

    view = sensor_rows_view(get_sensor(case.sensor), shipped)
    return {
        f"{shipped.config.arch} (shipped), its own {shipped.config.sensor} input": DeepMethod("shipped", shipped),
        f"{shipped.config.arch} (shipped), {case.sensor}'s field of view as input": DeepMethod("view", shipped,
                                                                                              sensor=view),
        f"{shipped.config.arch} random init": DeepMethod("random", random_init),
        "Scan Context": ScanContextMethod(),
    }


# --------------------------------------------------------------------------- the Avia walk through the localizer
@dataclass
class LocTally:
    trials: int = 0
    right: int = 0
    failed: int = 0
    wrong: int = 0
    wrong_lines: list[str] = field(default_factory=list)


def avia_localization(data: Path, model, sensor: str = "avia") -> dict[str, LocTally]:
    """Every keyframe with older keyframes, localized in the map of those more than 30 s older: the 39
    same-direction revisits (right: within 0.3 m and 1 deg of its pose), the 38 reverse ones and all others
    (the place is not in its map, or only seen the other way: a success more than 0.3 m / 1 deg off is wrong)."""
    from oreos.localization.localizer import Localizer
    from oreos.map.place_map import PlaceMap

    scans, poses, times = avia_walk(data)
    same, reverse = revisits(poses, times)

    class Walk:
        name = "avia-hku-mb"
        frame_ids = list(range(len(scans)))

        def __init__(self) -> None:
            self.sensor, self.poses = sensor, poses

        def __len__(self) -> int:
            return len(scans)

        def read_points(self, i: int) -> np.ndarray:
            return scans[i]

    full = PlaceMap.build(Walk(), model, every_m=None, sensor=sensor)
    out = {"same-direction revisits": LocTally(), "reverse revisits": LocTally(), "no revisit": LocTally()}
    for i in range(len(scans)):
        keep = np.flatnonzero(times < times[i] - EXCLUDE_S)
        if not len(keep):
            continue
        kind = "same-direction revisits" if i in same else "reverse revisits" if i in reverse else "no revisit"
        tally = out[kind]
        res = Localizer(_subset(full, keep), model).localize(scans[i])
        tally.trials += 1
        if not res.success:
            tally.failed += 1
            continue
        err_m, err_deg = pose_error(res.T_world_scan, poses[i])
        if err_m <= MAX_ERROR_M and err_deg <= MAX_ERROR_DEG:
            tally.right += 1
        else:
            tally.wrong += 1
            tally.wrong_lines.append(f"avia keyframe {i}: {err_m:.2f} m, {err_deg:.1f} deg off")
    return out


def _subset(pm, places: np.ndarray):
    """The map of ``places`` of ``pm`` (an in-memory map: its arrays sliced, the clouds re-offset)."""
    clouds = [np.asarray(pm.cloud_cm[pm.cloud_offsets[i]:pm.cloud_offsets[i + 1]]) for i in places]
    offsets = np.zeros(len(places) + 1, np.int64)
    offsets[1:] = np.cumsum([len(c) for c in clouds])
    return dataclasses.replace(pm, poses=pm.poses[places], frame_ids=pm.frame_ids[places], v=pm.v[places],
                               w=pm.w[places], cloud_offsets=offsets, cloud_cm=np.concatenate(clouds), _index=None,
                               sessions=[], session=None, place_scan=None, w_rfft=None)


# --------------------------------------------------------------------------- the page
BEGIN, END = "<!-- cross_sensor_methods.py: begin -->", "<!-- cross_sensor_methods.py: end -->"
RANDOM_SEED = 0


def _median(values: list[float], nd: int) -> str:
    return "-" if not values else f"{np.median(values):.{nd}f}"


def main() -> None:
    import argparse
    import os
    import time

    import torch

    from cross_sensor import HEADINGS_DEG, ROOT, write_page

    from oreos.evaluation.benchmark import random_control
    from oreos.models.loading import load_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=Path(os.environ.get("OREOS_SHARED_DATA", ROOT.parent / "shared" /
                                                                     "data")), help="the shared real data")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "cross_sensor.md", help="page to write the tables in")
    args = ap.parse_args()
    for need in ("mulran/KAIST03", "hdl32_pair", "avia/hku_mb"):
        if not (args.data / need).is_dir():
            raise SystemExit(f"{args.data}: no {need} (the shared real data)")
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    shipped = load_model(arch="oreos-eq")
    random_init = random_control(shipped, RANDOM_SEED)
    config = RegistrationConfig()
    cases = [mulran_case(args.data, HEADINGS_DEG), *hdl32_cases(args.data, HEADINGS_DEG), avia_case(args.data)]
    lines = [
        "Every method on the same queries (one run): top-1 right = the best map place is a right one (MulRan: one "
        "of the query's two nearest keyframes; the Avia walk: an older keyframe within 5 m that looked the same way "
        "(60 deg), among those more than 30 s older; the HDL-32E pair: a one-place map, always right); pose right = "
        f"ICP from the method's yaw at its top-1 place within {MAX_ERROR_M} m and {MAX_ERROR_DEG:g} deg of the "
        "reference, pose wrong = the others (no verification here; the localizer's verdicts are the other tables). "
        f"Headings {', '.join(map(str, HEADINGS_DEG))} deg for MulRan and the pair; random init: seed {RANDOM_SEED}.",
        "",
        "| case | sensor | method | queries | map places a query min / median / max | top-1 right | pose right "
        "| pose wrong | error median [m] | yaw error median [deg] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for case in cases:
        for label, method in methods_for(case, shipped, random_init).items():
            t = run_method(method, case, config)
            top1 = "- (one place)" if case.retrieval_trivial else str(t.top1)
            n = t.candidates or [0]
            lines.append(f"| {case.name} | {case.sensor} | {label} | {t.trials} | {min(n)} / {np.median(n):g} / "
                         f"{max(n)} | {top1} | {t.pose} | "
                         f"**{t.trials - t.pose}** | {_median(t.err_m, 3)} | {_median(t.err_deg, 2)} |")
    lines += ["", "The Avia walk through the localizer (`Localizer`, as `oreos localize` runs it; the map's sensor "
              "`avia`): each keyframe in the map of the keyframes more than 30 s older; right = a success within "
              f"{MAX_ERROR_M} m and {MAX_ERROR_DEG:g} deg of its pose, wrong = any other success.", "",
              "| model | queries | trials | right | failed (success: false) | wrong success |", "|---|---|---|---|---|---|"]
    wrong_lines: list[str] = []
    for label, model in ((f"{shipped.config.arch} (shipped)", shipped), (f"{shipped.config.arch} random init",
                                                                          random_init)):
        for kind, t in avia_localization(args.data, model).items():
            lines.append(f"| {label} | {kind} | {t.trials} | {t.right} | {t.failed} | **{t.wrong}** |")
            wrong_lines += [f"{label}: {w}" for w in t.wrong_lines]
    write_page(args.docs, (BEGIN, END), lines, wrong_lines, "benchmarks/cross_sensor_methods.py",
               time.perf_counter() - t0)


if __name__ == "__main__":
    main()
