"""Kills and Ctrl-C of the real CLI in a subprocess: the output is the old one or the new one, never absent or half."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from oreos.map.place_map import PlaceMap
from oreos.training.data import open_world
from conftest import ROOT, synthetic_scan
from test_outputs import scan_folder

OREOS = Path(sys.executable).parent / "oreos"
pytestmark = pytest.mark.skipif(not OREOS.is_file(), reason=f"the oreos command is not installed beside {sys.executable}")

SIM = ["--trajectory", "loop", "--loop-length", "120", "--loop-poses", "10", "--every", "2", "--frames", "3",
       "--workers", "2"]


# Ctrl-C as a terminal delivers it: SIGINT at its default in the command, whatever this process inherited (a
# shell's background job, and everything it starts, ignores SIGINT: then Python installs no KeyboardInterrupt)
_DEFAULT_SIGINT = "import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); os.execv(sys.argv[1], sys.argv[1:])"


def start(args: list[str], cwd: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _DEFAULT_SIGINT, str(OREOS), *args], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def run_whole(args: list[str], cwd: Path) -> float:
    t0 = time.monotonic()
    proc = start(args, cwd)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    return time.monotonic() - t0


def killed_after(args: list[str], cwd: Path, delay_s: float) -> None:
    proc = start(args, cwd)
    try:
        proc.communicate(timeout=delay_s)
    except subprocess.TimeoutExpired:
        proc.kill()  # SIGKILL, the parent only: its pool workers must die with it
        proc.communicate(timeout=30)


def siblings(path: Path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir() if p.name.startswith(f".{path.name}."))


def test_build_map_killed_at_random_moments_leaves_the_old_or_the_new_map(tmp_path):
    data = scan_folder(tmp_path / "scans")
    out = tmp_path / "map"
    old_cmd = ["build-map", str(data), "--every-m", "0", "--frames", "0-2", "--out", str(out)]
    new_cmd = ["build-map", str(data), "--every-m", "0", "--out", str(out)]
    t_full = run_whole(old_cmd, tmp_path)
    sizes = {3, 6}
    rng = np.random.default_rng(14)
    for k in range(3):
        killed_after(new_cmd if k % 2 == 0 else old_cmd, tmp_path, float(rng.uniform(0.5, 1.05)) * t_full)
        assert len(PlaceMap.load(out)) in sizes  # whole, checksums verified; never absent, never half
    run_whole(new_cmd, tmp_path)
    assert len(PlaceMap.load(out)) == 6
    assert siblings(out) == []  # the temps of the killed runs were removed, the lock released


def _root_state(root: Path) -> int:
    """The seed of the whole simulated root at ``root``; fails unless every session is complete."""
    info = json.loads((root / "simulation.json").read_text())
    sessions = open_world(root)
    assert [d.name for d in sessions] == [f"kitti-{s}" for s in info["sequences"]]
    assert [len(d) for d in sessions] == info["frames"] and all(d.poses is not None for d in sessions)
    for s in info["sequences"]:  # every session of the same run as the root
        assert json.loads((root / "sequences" / s / "simulation.json").read_text())["seed"] == info["seed"]
    return int(info["seed"])


def test_simulate_killed_at_random_moments_leaves_the_old_or_the_new_root(tmp_path):
    root = tmp_path / "sim"
    old_cmd = ["simulate", "--out", str(root), "--sessions", "2", "--seed", "1", *SIM]
    new_cmd = ["simulate", "--out", str(root), "--sessions", "1", "--seed", "2", *SIM]
    t_full = run_whole(old_cmd, tmp_path)
    rng = np.random.default_rng(41)
    for k in range(3):
        killed_after(new_cmd if k % 2 == 0 else old_cmd, tmp_path, float(rng.uniform(0.5, 1.05)) * t_full)
        assert _root_state(root) in (1, 2)
    run_whole(new_cmd, tmp_path)
    assert _root_state(root) == 2 and sorted(p.name for p in (root / "sequences").iterdir()) == ["00"]
    assert siblings(root) == []


def test_ctrl_c_stops_simulate_with_two_workers_cleanly(tmp_path):
    root = tmp_path / "sim"
    proc = start(["simulate", "--out", str(root), "--sessions", "2", "--trajectory", "loop", "--loop-length", "200",
                  "--loop-poses", "200", "--every", "1", "--workers", "2"], tmp_path)
    try:
        deadline = time.monotonic() + 90
        while not any(tmp_path.glob(".sim.oreos-tmp-*/sequences/00/velodyne/*.bin")):  # workers are rendering
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
        out, err = proc.communicate(timeout=20)  # a hang fails here
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    note = [ln for ln in err.splitlines() if ln.startswith("interrupted:")]
    assert len(note) == 1 and "left as it was" in note[0] and "run the same command again" in note[0], err
    assert not root.exists() and siblings(root) == []  # no temp root left, lock released


def _interrupt(proc: subprocess.Popen, ready, timeout_s: float = 120.0) -> tuple[str, str]:
    """Wait until ``ready()``, then Ctrl-C the process group; returns (stdout, stderr). A hang fails."""
    try:
        deadline = time.monotonic() + timeout_s
        while not ready():
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.05)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=20)
        assert time.monotonic() - t0 < 20
        return out, err
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def _one_note(err: str) -> str:
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    notes = [ln for ln in err.splitlines() if ln.startswith("interrupted:")]
    assert len(notes) == 1, err
    return notes[0]


def test_ctrl_c_stops_build_map_and_keeps_the_old_map(tmp_path):
    data = scan_folder(tmp_path / "scans", n=60)
    out = tmp_path / "map"
    run_whole(["build-map", str(data), "--every-m", "0", "--frames", "0-2", "--out", str(out)], tmp_path)
    proc = start(["build-map", str(data), "--every-m", "0", "--out", str(out)], tmp_path)
    _out, err = _interrupt(proc, lambda: (tmp_path / f".{out.name}.oreos-lock").exists())
    assert proc.returncode == 130, err
    _one_note(err)
    assert len(PlaceMap.load(out)) == 3  # the old map, whole
    assert siblings(out) == []


def test_ctrl_c_stops_train_and_the_run_resumes(tmp_path):
    data = tmp_path / "scans"
    data.mkdir()
    rows = []
    for i in range(12):  # 1 m apart: every scan has a positive within 1.5 m
        (data / f"{i:06d}.bin").write_bytes(synthetic_scan(4000, seed=i).tobytes())
        rows.append(" ".join(f"{v:.6f}" for v in [1, 0, 0, float(i), 0, 1, 0, 0, 0, 0, 1, 0]))
    (data / "poses.txt").write_text("\n".join(rows) + "\n")
    run = tmp_path / "run"
    cmd = ["train", "--config", str(ROOT / "configs" / "tiny.yaml"), "--data", str(data), "--out", str(run),
           "--epochs", "200"]
    proc = start(cmd, tmp_path)
    _out, err = _interrupt(proc, lambda: (run / "checkpoint.json").exists())
    assert proc.returncode == 130, err
    assert "resume" in _one_note(err)
    step = json.loads((run / "checkpoint.json").read_text())["global_step"]
    assert step >= 5
    proc = start([*cmd[:-1], "2"], tmp_path)  # the same run, asked for fewer epochs: resumed, not restarted
    _out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    assert json.loads((run / "checkpoint.json").read_text())["global_step"] >= step
