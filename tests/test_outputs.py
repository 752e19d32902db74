"""Output folders never lose a user's data: refusals, markers, --force, lock, stale temps, umask, atomic swap."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from conftest import synthetic_scan
from oreos.cli.main import app
from oreos.datasets.factory import open_dataset
from oreos.errors import OutputError
from oreos.map.place_map import PlaceMap
from oreos.storage.outputs import MARKER, check_output, clean_stale, inspect
from oreos.sim.sessions import simulate
from oreos.sim.trajectory import LoopSpec
from test_mapping import tiny_map

FAST_SIM = dict(trajectory="loop", loop_spec=LoopSpec(length_m=120, laps=1, n_poses=6), azimuth_samples=200, every=2)


def scan_folder(path: Path, n: int = 6) -> Path:
    """A folder of ``n`` synthetic .bin scans with a KITTI poses.txt, 2 m apart."""
    path.mkdir(parents=True)
    rows = []
    for i in range(n):
        (path / f"{i:06d}.bin").write_bytes(synthetic_scan(4000, seed=i).tobytes())
        T = np.eye(4)[:3].copy()
        T[0, 3] = 2.0 * i
        rows.append(" ".join(f"{v:.6f}" for v in T.ravel()))
    (path / "poses.txt").write_text("\n".join(rows) + "\n")
    return path


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def run_cli(*args: str):
    return CliRunner().invoke(app, list(args))


def one_error_line(res, *needles: str) -> str:
    assert res.exit_code == 1, res.output
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), res.output
    assert "Traceback" not in res.output
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ the data-loss cases of issue 14
def test_build_map_keeps_a_users_thesis(tmp_path):
    data = scan_folder(tmp_path / "scans")
    user = tmp_path / "u"
    user.mkdir()
    (user / "thesis.tex").write_text("x")
    for extra in ([], ["--force"]):
        res = run_cli("build-map", str(data), "--every-m", "0", "--out", str(user), *extra)
        one_error_line(res, "thesis.tex", "oreos did not make")
    assert (user / "thesis.tex").read_text() == "x"
    with pytest.raises(OutputError, match="thesis.tex"):
        tiny_map().save(user, force=True)  # the Python API refuses it too
    assert sorted(p.name for p in user.iterdir()) == ["thesis.tex"]


def test_out_equal_to_the_input_is_refused(tmp_path):
    data = scan_folder(tmp_path / "scans")
    before = snapshot(data)
    one_error_line(run_cli("build-map", str(data), "--out", str(data)), "is the input")
    one_error_line(run_cli("build-map", str(data / "."), "--out", str(tmp_path)), "holds the input")
    assert snapshot(data) == before


def test_out_above_the_working_directory_is_refused(tmp_path, monkeypatch):
    data = scan_folder(tmp_path / "scans")
    inner = tmp_path / "inner"
    inner.mkdir()
    (inner / "notes.txt").write_text("mine")
    monkeypatch.chdir(inner)
    one_error_line(run_cli("build-map", str(data), "--out", "../inner"), "working directory")
    one_error_line(run_cli("build-map", str(data), "--out", "."), "--out .", "working directory")
    one_error_line(run_cli("simulate", "--out", "..", "--trajectory", "loop"), "working directory")
    assert (inner / "notes.txt").read_text() == "mine"


def test_simulate_never_touches_a_real_kitti_root(tmp_path):
    root = tmp_path / "kitti"
    (root / "sequences" / "00" / "velodyne").mkdir(parents=True)
    (root / "sequences" / "00" / "velodyne" / "000000.bin").write_bytes(synthetic_scan(100).tobytes())
    (root / "sequences" / "00" / "calib.txt").write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    (root / "poses").mkdir()
    (root / "poses" / "00.txt").write_text("1 0 0 0 0 1 0 0 0 0 1 0\n")
    before = snapshot(root)
    one_error_line(run_cli("simulate", "--out", str(root), "--trajectory", "loop", "--frames", "2", "--force"),
                   "oreos did not make")
    with pytest.raises(OutputError, match="oreos did not make"):
        simulate(root, sessions=1, workers=1, **FAST_SIM)
    assert snapshot(root) == before


def test_resimulating_with_fewer_sessions_leaves_no_old_session(tmp_path):
    root = tmp_path / "sim"
    simulate(root, sessions=2, seed=1, workers=1, **FAST_SIM)
    assert sorted(p.name for p in (root / "sequences").iterdir()) == ["00", "01"]
    seqs = simulate(root, sessions=1, seed=2, workers=1, **FAST_SIM)
    assert sorted(p.name for p in (root / "sequences").iterdir()) == ["00"]
    assert sorted(p.name for p in (root / "poses").iterdir()) == ["00.txt"]
    assert open_dataset(seqs[0]).poses is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim"]  # no temp, old or lock left beside


@pytest.mark.parametrize("mask", [0o022, 0o002])
def test_outputs_get_the_users_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        out = tiny_map().save(tmp_path / "map")
        sim = simulate(tmp_path / "sim", sessions=1, workers=1, **FAST_SIM)[0].parent.parent
    finally:
        os.umask(old)
    for root in (out, sim):
        assert (root.stat().st_mode & 0o777) == 0o777 & ~mask
        for p in root.rglob("*"):
            assert (p.stat().st_mode & 0o777) == (0o777 if p.is_dir() else 0o666) & ~mask, p


# ------------------------------------------------------------------ what oreos recognises as its own
def test_oreos_outputs_are_marked_and_replaced_only_by_their_kind(tmp_path):
    out = tiny_map(5).save(tmp_path / "map")
    assert inspect(out).kind == "map" and (out / MARKER).is_file()
    assert len(PlaceMap.load(tiny_map(7, seed=1).save(out))) == 7  # a map replaces a map
    sim = simulate(tmp_path / "sim", sessions=1, workers=1, **FAST_SIM)[0].parent.parent
    one_error_line(run_cli("build-map", str(tmp_path), "--out", str(sim)), "simulated root", "--force")
    with pytest.raises(OutputError, match="simulated root"):
        tiny_map().save(sim)
    assert inspect(tiny_map(4).save(sim, force=True)).kind == "map"  # --force: another kind of oreos output
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="notes.txt"):
        tiny_map().save(out, force=True)
    assert (out / "notes.txt").read_text() == "mine"


def test_a_map_of_an_older_oreos_without_marker_is_still_replaced(tmp_path):
    out = tiny_map(5).save(tmp_path / "map")
    (out / MARKER).unlink()
    assert inspect(out).kind == "map"
    assert len(PlaceMap.load(tiny_map(6).save(out))) == 6


def test_an_empty_folder_or_missing_path_is_fine_a_file_is_not(tmp_path):
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty", "map") == (tmp_path / "empty").resolve()
    assert check_output(tmp_path / "new" / "deeper", "map")
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="not a folder"):
        check_output(tmp_path / "f", "map")


# ------------------------------------------------------------------ lock and stale temps
def test_a_second_concurrent_writer_is_refused_naming_the_first(tmp_path):
    out = tmp_path / "map"
    holder = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(f"""
            import sys
            from oreos.storage.outputs import locked
            with locked({str(out)!r}):
                print("locked", flush=True)
                sys.stdin.readline()
        """)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OutputError, match=f"another oreos \\(PID {holder.pid}\\) is writing it"):
            tiny_map().save(out)
        res = run_cli("build-map", str(tmp_path), "--out", str(out))
        one_error_line(res, f"PID {holder.pid}")
    finally:
        holder.communicate("\n", timeout=30)
    assert len(PlaceMap.load(tiny_map(5).save(out))) == 5  # free again once the first is done
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map"]


def _dead_pid() -> int:
    proc = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    return int(proc.stdout)


def test_stale_temp_folders_of_dead_runs_are_cleaned(tmp_path):
    out = tiny_map(5).save(tmp_path / "map")
    dead = _dead_pid()
    stale = tmp_path / f".map.oreos-tmp-{dead}-0badc0de"
    legacy = tmp_path / ".map.k2j_x9aa.tmp"  # tempfile.mkdtemp of an oreos without markers
    live = tmp_path / f".map.oreos-tmp-{os.getppid()}-0123abcd"  # a running process: not touched
    for d in (stale, legacy, live):
        d.mkdir()
        (d / "v.npy").write_bytes(b"half")
    tiny_map(6).save(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["map", live.name])


def test_an_old_map_stranded_by_a_kill_between_two_renames_is_put_back(tmp_path):
    """The fallback where the filesystem cannot exchange, or an oreos without markers: the next run restores the old map."""
    out = tiny_map(5).save(tmp_path / "map")
    stranded = tmp_path / f".map.old-{_dead_pid()}"
    os.rename(out, stranded)
    assert clean_stale(out) == [stranded]
    assert len(PlaceMap.load(out)) == 5


def test_the_two_rename_fallback_also_replaces(tmp_path, monkeypatch):
    monkeypatch.setattr("oreos.storage.atomic.exchange", lambda a, b: False)
    out = tiny_map(5).save(tmp_path / "map")
    assert len(PlaceMap.load(tiny_map(8).save(out))) == 8
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map"]


def test_the_map_is_never_absent_during_a_replacement(tmp_path, monkeypatch):
    """After every rename of the save the map is there: the swap is one exchange, not remove-then-rename."""
    out = tiny_map(5).save(tmp_path / "map")
    present = []
    for name in ("rename", "replace"):
        def spy(a, b, *args, _real=getattr(os, name), **kwargs):
            _real(a, b, *args, **kwargs)
            present.append((out / "manifest.json").is_file())

        monkeypatch.setattr(os, name, spy)
    tiny_map(7).save(out)
    monkeypatch.undo()
    assert present and all(present)
    assert len(PlaceMap.load(out)) == 7


# ------------------------------------------------------------------ loaders skip hidden folders
def test_loaders_ignore_hidden_leftovers(tmp_path):
    root = simulate(tmp_path / "sim", sessions=1, workers=1, **FAST_SIM)[0].parent.parent
    tmp_seq = root / "sequences" / ".00.c6xn_5zz.tmp"
    (tmp_seq / "velodyne").mkdir(parents=True)
    (tmp_seq / "velodyne" / "000000.bin").write_bytes(b"half")
    (root / "sequences" / "00" / "velodyne" / ".000000.bin").write_bytes(b"junk")
    from oreos.training.data import open_world

    sessions = open_world(root)
    assert [d.name for d in sessions] == ["kitti-00"]
    assert all(not p.name.startswith(".") for p in sessions[0].paths)
    folder = scan_folder(tmp_path / "scans", n=3)
    (folder / ".000009.bin").write_bytes(b"junk")
    assert len(open_dataset(folder)) == 3


@pytest.mark.parametrize("command", [
    ["demo"], ["train", "--data", "DATA"], ["evaluate", "DATA", "--methods", "scancontext"], ["simulate"],
])
def test_every_output_command_refuses_a_users_folder(tmp_path, command):
    data = scan_folder(tmp_path / "scans", n=3)
    user = tmp_path / "u"
    user.mkdir()
    (user / "thesis.tex").write_text("x")
    args = [str(data) if a == "DATA" else a for a in command]
    one_error_line(run_cli(*args, "--out", str(user), "--force"), "thesis.tex")
    assert sorted(p.name for p in user.iterdir()) == ["thesis.tex"]


def test_demo_reuses_its_earlier_simulation_by_hard_links(tmp_path):
    from oreos.cli.demo import DEMO_SEED, EVERY, LOOP_LENGTH_M, _simulate

    earlier = tmp_path / "demo_out" / "sim"
    (earlier / "sequences" / "00" / "velodyne").mkdir(parents=True)
    scan = earlier / "sequences" / "00" / "velodyne" / "000000.bin"
    scan.write_bytes(b"scan")
    (earlier / "simulation.json").write_text(json.dumps({
        "seed": DEMO_SEED, "trajectory": "loop", "sessions": 2, "sensor": "hdl64", "every": EVERY,
        "world": {"route_m": LOOP_LENGTH_M}}))
    new = tmp_path / "tmp" / "sim"
    *_, reused = _simulate(new, DEMO_SEED, None, earlier)
    assert reused and (new / "simulation.json").is_file()
    assert (new / "sequences" / "00" / "velodyne" / "000000.bin").stat().st_ino == scan.stat().st_ino
