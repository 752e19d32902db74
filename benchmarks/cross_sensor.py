"""The shipped default weights on other sensors than the HDL-64E they were trained for, through the CLI.

Real scans of ``../shared/data`` (or ``$OREOS_SHARED_DATA``), maps made by
``oreos build-map`` and queries localized by ``oreos localize --json``, as a
user runs them:

- ``mulran-kaist03`` (Ouster OS1-64, ``--sensor os1-64``): a map of the even keyframes 0..20, the
  odd ones as queries, each turned to headings 0, 90, 180, 270 deg (the points
  rotated about z, the reference pose turned with them). Reference: the
  SC-A-LOAM poses of ``poses.txt`` (SLAM, about 0.1 m).
- ``hdl32-pair`` (Velodyne HDL-32E, ``--sensor hdl32``): a one-place map of each scan of the pair,
  the other scan as the query at the 4 headings. Reference: ``relative.txt``
  (a registration result).
- ``wrong map``: each data set's queries in the other's maps (another city, the
  place is not in the map): every success there is a wrong pose.

Every query is also damaged as the benchmark damages its queries
(:mod:`oreos.evaluation.damage`: 30 % of the points dropped, a 90 deg sector
occluded, every other ring removed (the sensor's own rings), 3 cm range noise,
nothing beyond 30 m), each at the same 4 headings (``--conditions``).

A localization is *right* when it succeeds within 0.3 m and 1 deg of the
reference, *failed* when it answers ``success: false``, and a *wrong success*
otherwise. Writes the table between the markers of ``docs/cross_sensor.md``::

    .venv/bin/python benchmarks/cross_sensor.py [--data ../shared/data] [--docs docs/cross_sensor.md]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from common import machine_line, write_between_markers  # noqa: E402

from oreos.evaluation.damage import CONDITIONS, get_conditions, remove_rings  # noqa: E402
from oreos.geometry import rot_z, wrap_deg, yaw_deg_of  # noqa: E402
from oreos.io.readers import read_scan  # noqa: E402
from oreos.io.writers import write_pcd  # noqa: E402
from oreos.sensors import get_sensor  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HEADINGS_DEG: tuple[int, ...] = (0, 90, 180, 270)
MAX_ERROR_M = 0.3
MAX_ERROR_DEG = 1.0
BEGIN, END = "<!-- cross_sensor.py: begin -->", "<!-- cross_sensor.py: end -->"


@dataclass
class Case:
    """One map and its queries, a folder per condition: ``refs`` maps a query file's name to its reference
    ``T_world_lidar`` (None: the place is not in the map, any success is wrong)."""

    name: str
    sensor: str
    preset: str
    """The preset whose beams ``rings_half`` removes."""
    user_sensor: str
    """``oreos build-map --sensor``: the LiDAR as its user names it."""
    map_src: Path
    work: Path
    refs: dict[str, np.ndarray | None] = field(default_factory=dict)
    queries: dict[str, Path] = field(default_factory=dict)
    """Condition -> the folder of its queries."""


@dataclass
class Tally:
    trials: int = 0
    right: int = 0
    failed: int = 0
    failed_by: dict[str, int] = field(default_factory=dict)
    wrong: int = 0
    err_m: list[float] = field(default_factory=list)
    err_deg: list[float] = field(default_factory=list)
    fitness: list[float] = field(default_factory=list)
    ms: list[float] = field(default_factory=list)
    wrong_lines: list[str] = field(default_factory=list)


def _kitti_line(T: np.ndarray) -> str:
    return " ".join(f"{v:.9g}" for v in np.asarray(T, dtype=np.float64)[:3].ravel())


def _map_source(folder: Path, scans: list[Path], poses: list[np.ndarray]) -> Path:
    """A folder of scans (links to the real files, never copies) with its ``poses.txt``."""
    folder.mkdir(parents=True)
    for scan in scans:
        (folder / scan.name).symlink_to(scan)
    (folder / "poses.txt").write_text("".join(_kitti_line(T) + "\n" for T in poses))
    return folder


def _damage(condition: str, preset: str) -> Callable[[np.ndarray, np.random.Generator], np.ndarray]:
    if condition == "rings_half":  # the sensor's own rings, not the HDL-64E's
        beams = get_sensor(preset).beam_elevations()
        return lambda p, g: remove_rings(p, g, beams)
    return CONDITIONS[condition].apply


def _turned_queries(case: Case, scan: Path, T_ref: np.ndarray | None, conditions: list[str]) -> None:
    """The scan as seen by its sensor turned to each heading h (points rotated by -h about z; its pose by +h),
    damaged by each condition (seeded by the scan, heading and condition)."""
    pts = read_scan(scan)
    for h in HEADINGS_DEG:
        R = rot_z(float(h))
        turned = pts.copy()
        turned[:, :3] = pts[:, :3] @ R[:3, :3].astype(np.float32)  # R^T p, row by row
        name = f"{scan.stem}_h{h:03d}.pcd"
        case.refs[name] = None if T_ref is None else T_ref @ R
        for k, cond in enumerate(conditions):
            folder = case.queries.setdefault(cond, case.work / f"queries_{cond}")
            folder.mkdir(parents=True, exist_ok=True)
            rng = np.random.default_rng([int(scan.stem), h, k])
            write_pcd(folder / name, _damage(cond, case.preset)(turned, rng))


def _mulran(data: Path, work: Path, conditions: list[str]) -> Case:
    d = data / "mulran" / "KAIST03"
    poses = [np.vstack([p.reshape(3, 4), [0, 0, 0, 1]]) for p in np.loadtxt(d / "poses.txt")]
    scans = sorted((d / "Scans").glob("*.pcd"))
    case = Case("mulran-kaist03", "Ouster OS1-64", "os1-64-mulran", "os1-64",
                _map_source(work / "mulran_src", scans[0::2], poses[0::2]), work / "mulran")
    for i in range(1, len(scans), 2):
        _turned_queries(case, scans[i], poses[i], conditions)
    return case


def _hdl32(data: Path, work: Path, conditions: list[str]) -> list[Case]:
    d = data / "hdl32_pair"
    a, b = d / "251370668.pcd", d / "251371071.pcd"
    rel = np.loadtxt(d / "relative.txt")  # points of b into the frame of a
    cases = []
    for place, query, T in ((a, b, rel), (b, a, np.linalg.inv(rel))):
        case = Case(f"hdl32-pair ({place.stem} map)", "Velodyne HDL-32E", "hdl32", "hdl32",
                    _map_source(work / f"hdl32_src_{place.stem}", [place], [np.eye(4)]), work / f"hdl32_{place.stem}")
        _turned_queries(case, query, T, conditions)
        cases.append(case)
    return cases


def _oreos() -> str:
    exe = Path(sys.executable).with_name("oreos")
    return str(exe) if exe.exists() else "oreos"


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    res = subprocess.run([_oreos(), *args], capture_output=True, text=True, cwd=ROOT)
    if res.returncode not in (0, 3):  # 3: some scan not localized
        raise SystemExit(f"oreos {' '.join(args)} failed ({res.returncode}):\n{res.stderr[-2000:]}")
    return res


def pose_error(T: np.ndarray, T_ref: np.ndarray) -> tuple[float, float]:
    """Horizontal distance [m] and absolute yaw difference [deg] of pose ``T`` from the reference ``T_ref``."""
    return (float(np.hypot(*(T[:2, 3] - T_ref[:2, 3]))),
            abs(float(wrap_deg(yaw_deg_of(T) - yaw_deg_of(T_ref)))))


def _localize(map_dir: Path, queries: Path, refs: dict[str, np.ndarray | None], tally: Tally) -> None:
    res = _run(["localize", str(map_dir), str(queries), "--json"])
    for line in res.stdout.splitlines():
        row = json.loads(line)
        name = Path(row["scan"]).name
        T_ref = refs[name]
        tally.trials += 1
        tally.ms.append(float(row["timings_ms"]["total"]))
        if not row["success"]:
            tally.failed += 1
            tally.failed_by[row["status"]] = tally.failed_by.get(row["status"], 0) + 1
            continue
        if T_ref is None:
            tally.wrong += 1
            tally.wrong_lines.append(f"{name} in {map_dir.name}: a success where the place is not in the map")
            continue
        err_m, err_deg = pose_error(np.asarray(row["T_world_scan"], dtype=np.float64), T_ref)
        if err_m <= MAX_ERROR_M and err_deg <= MAX_ERROR_DEG:
            tally.right += 1
            tally.err_m.append(err_m)
            tally.err_deg.append(err_deg)
            tally.fitness.append(float(row["fitness"]))
        else:
            tally.wrong += 1
            tally.wrong_lines.append(f"{name} in {map_dir.name}: {err_m:.2f} m, {err_deg:.2f} deg off")
    if tally.trials and len(res.stdout.splitlines()) != len(refs):
        raise SystemExit(f"oreos localize answered {len(res.stdout.splitlines())} rows for {len(refs)} queries")


def _failed(t: Tally) -> str:
    by = ", ".join(f"{n} {status}" for status, n in sorted(t.failed_by.items()))
    return f"{t.failed} ({by})" if by else str(t.failed)


def _span(values: list[float]) -> str:
    return "-" if not values else f"{min(values):.2f} / {max(values):.2f}"


def _fmt(values: list[float], nd: int) -> str:
    return "-" if not values else f"{np.median(values):.{nd}f} / {max(values):.{nd}f}"


def _commit(page: Path) -> str:
    """The commit measured, with the files changed since (but for the page this run writes)."""
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, cwd=ROOT).stdout
        changed = sorted(line[3:] for line in dirty.splitlines() if line.strip() and (ROOT / line[3:]).resolve() != page.resolve())
        return out.stdout.strip() + (f" (uncommitted changes in {', '.join(changed)})" if changed else "")
    except OSError:
        return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    default_data = Path(os.environ.get("OREOS_SHARED_DATA", ROOT.parent / "shared" / "data"))
    ap.add_argument("--data", type=Path, default=default_data, help="the shared real data (../shared/data)")
    ap.add_argument("--docs", type=Path, default=ROOT / "docs" / "cross_sensor.md", help="page to write the table in")
    ap.add_argument("--conditions", default=",".join(CONDITIONS), help="query damages (oreos.evaluation.damage; "
                    "clean first)")
    args = ap.parse_args()
    if not (args.data / "mulran" / "KAIST03").is_dir() or not (args.data / "hdl32_pair").is_dir():
        raise SystemExit(f"{args.data}: no mulran/KAIST03 or hdl32_pair (the shared real data)")
    t0 = time.perf_counter()
    conditions = [c.strip() for c in args.conditions.split(",") if c.strip()]
    get_conditions(conditions)  # unknown names: one error
    if conditions[0] != "clean":
        raise SystemExit("--conditions: clean comes first (the first table is of clean queries)")
    with tempfile.TemporaryDirectory(prefix="oreos-cross-sensor-") as tmp:
        work = Path(tmp)
        cases = [_mulran(args.data, work, conditions), *_hdl32(args.data, work, conditions)]
        maps: dict[str, Path] = {}
        for case in cases:
            maps[case.name] = work / f"map_{len(maps)}"
            _run(["build-map", str(case.map_src), "--out", str(maps[case.name]), "--every-m", "0",
                  "--sensor", case.user_sensor])
        # by condition: each case's own queries, and (wrong map) the other data set's, absent from the map
        by_cond: dict[str, list[tuple[str, str, Tally]]] = {}
        for cond in conditions:
            rows = by_cond.setdefault(cond, [])
            for case in cases:
                tally = Tally()
                _localize(maps[case.name], case.queries[cond], case.refs, tally)
                rows.append((case.name, case.sensor, tally))
            for case in cases:
                tally = Tally()
                for other in cases:
                    if other.sensor != case.sensor:
                        _localize(maps[case.name], other.queries[cond], dict.fromkeys(other.refs), tally)
                rows.append((f"wrong map: other queries in {case.name}", "other data set", tally))
    elapsed = time.perf_counter() - t0
    rows = by_cond["clean"]
    lines = [
        f"Shipped default weights (`oreos-eq`), maps by `oreos build-map FOLDER --every-m 0 --sensor S` (S: "
        f"{', '.join(sorted({f'`{c.user_sensor}` for {c.sensor}' for c in cases}))}), queries by "
        f"`oreos localize MAP QUERIES --json`; right = success within {MAX_ERROR_M} m and {MAX_ERROR_DEG:g} deg of "
        f"the reference, at headings {', '.join(map(str, HEADINGS_DEG))} deg.",
        "",
        "| case | sensor | trials | right | failed (success: false) | wrong success | error median / max [m] "
        "| yaw error median / max [deg] | fitness of the right ones min / max | latency median [ms] |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, sensor, t in rows:
        lines.append(f"| {name} | {sensor} | {t.trials} | {t.right} | {_failed(t)} | **{t.wrong}** | "
                     f"{_fmt(t.err_m, 3)} | {_fmt(t.err_deg, 2)} | {_span(t.fitness)} | {np.median(t.ms):.1f} |")
    if len(conditions) > 1:
        lines += ["", "Damaged queries (right / `success: false` / **wrong success**; the same headings and maps; the "
                  "wrong-map column sums the three maps):", "",
                  "| condition | " + " | ".join(n for n, _, _ in by_cond["clean"][:len(cases)]) + " | wrong map |",
                  "|---|" + "---|" * (len(cases) + 1)]
        for cond in conditions[1:]:
            own, other = by_cond[cond][:len(cases)], by_cond[cond][len(cases):]
            cells = [f"{t.right} / {t.failed} / **{t.wrong}**" for _, _, t in own]
            failed, wrong_n = sum(t.failed for _, _, t in other), sum(t.wrong for _, _, t in other)
            lines.append(f"| {cond} | " + " | ".join(cells) + f" | - / {failed} / **{wrong_n}** |")
    wrong = [f"{cond}: {w}" for cond, rows_c in by_cond.items() for _, _, t in rows_c for w in t.wrong_lines]
    write_page(args.docs, (BEGIN, END), lines, wrong, "benchmarks/cross_sensor.py", elapsed)


def write_page(page: Path, markers: tuple[str, str], lines: list[str], wrong: list[str], script: str,
               elapsed_s: float) -> None:
    """The tables ``lines``, the wrong successes and the command's line, printed and written between ``markers``."""
    lines = [*lines, "", "Wrong successes: " + ("none." if not wrong else "; ".join(wrong)), "",
             f"Command: `.venv/bin/python {script}` ({elapsed_s:.0f} s), commit {_commit(page)}, "
             f"{time.strftime('%Y-%m-%d', time.gmtime())}; {machine_line()}, load average {os.getloadavg()[0]:.1f}."]
    text = "\n".join(lines)
    print(text)
    write_between_markers(page, *markers, text)


if __name__ == "__main__":
    main()
