"""Sessions written in the KITTI layout: determinism, read-back, change, trajectories, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.datasets.factory import open_dataset
from oreos.datasets.kitti import KittiSequence, kitti_poses_in_lidar_frame, read_calib_tr, read_kitti_poses
from oreos.errors import ConfigError, DatasetError, SensorError
from oreos.geometry import yaw_deg_of
from oreos.sim.sessions import simulate
from oreos.sim.trajectory import LoopSpec, kitti00, loop

SMALL = LoopSpec(length_m=150, laps=2, n_poses=12)
FAST = dict(trajectory="loop", loop_spec=SMALL, azimuth_samples=300, every=4)


@pytest.fixture(scope="module")
def sim_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("sim")
    seqs = simulate(root / "a", sessions=2, seed=7, change=0.8, workers=1, **FAST)
    return root, seqs


def test_kitti_layout_reads_back(sim_root):
    root, seqs = sim_root
    assert [s.name for s in seqs] == ["00", "01"]
    for s in seqs:
        ds = KittiSequence(s, require_poses=True)
        assert len(ds) == 3 and ds.frame_ids == [0, 1, 2]
        assert ds.poses.shape == (3, 4, 4) and ds.times_s.shape == (3,)
        f = ds[1]
        assert f.points.dtype == np.float32 and f.points.shape[1] == 4 and len(f.points) > 1000
        same = open_dataset(s)
        np.testing.assert_allclose(same.poses, ds.poses)
        info = json.loads((s / "simulation.json").read_text())
        assert info["seed"] == 7 and info["change"] == 0.8 and info["format_version"] >= 1
        assert info["sensor"]["name"] == "hdl64" and "world" in info
    top = json.loads((root / "a" / "simulation.json").read_text())
    assert top["sequences"] == ["00", "01"] and top["frames"] == [3, 3]


def test_same_seed_same_bytes_any_worker_count(sim_root, tmp_path):
    root, seqs = sim_root
    again = simulate(tmp_path / "b", sessions=2, seed=7, change=0.8, workers=2, **FAST)
    for a, b in zip(seqs, again):
        for fa in sorted((a / "velodyne").glob("*.bin")):
            assert fa.read_bytes() == (b / "velodyne" / fa.name).read_bytes()
    assert (root / "a/poses/01.txt").read_text() == (tmp_path / "b/poses/01.txt").read_text()
    other = simulate(tmp_path / "c", sessions=1, seed=8, change=0.8, workers=1, **FAST)
    assert (other[0] / "velodyne/000000.bin").read_bytes() != (seqs[0] / "velodyne/000000.bin").read_bytes()


def test_sessions_share_the_world_but_change(sim_root):
    _, seqs = sim_root
    a, b = KittiSequence(seqs[0]), KittiSequence(seqs[1])
    # the loop's later sessions drive the same road with other offsets: the scans differ
    assert not np.array_equal(a[0].points[:100], b[0].points[:100])
    ia = json.loads((seqs[0] / "simulation.json").read_text())
    ib = json.loads((seqs[1] / "simulation.json").read_text())
    assert ia["world"] == ib["world"]  # one static world
    assert ia["vegetation"]["growth"] == 1.0 and ib["vegetation"]["growth"] != 1.0
    assert ia["sensor"]["mount_height_m"] != ib["sensor"]["mount_height_m"]


def test_loop_revisits_same_and_opposite_direction():
    spec = LoopSpec(length_m=400, laps=3, spacing_m=2.0)
    t = loop(spec, seed=3)
    n = len(t)
    lap = np.arange(n) * 3 // n
    xy, yaw = t.xy, np.array([yaw_deg_of(T) for T in t.poses])
    for other, expect in ((1, 180.0), (2, 0.0)):
        a = np.flatnonzero(lap == 0)
        b = np.flatnonzero(lap == other)
        d = np.linalg.norm(xy[a, None] - xy[None, b], axis=2)
        j = d.argmin(1)
        assert np.all(d[np.arange(len(a)), j] < 3.0 + 1.5)  # 0-3 m lateral, plus the pose spacing
        dyaw = np.abs((yaw[a] - yaw[b[j]] + 180) % 360 - 180)
        assert np.median(np.abs(dyaw - expect)) < 10
    assert len(loop(LoopSpec(length_m=200, laps=2, n_poses=150), seed=1)) == 150
    assert len(loop(LoopSpec.demo())) == 150 and len(loop(LoopSpec.training())) == 480


def test_kitti00_replay_matches_the_real_poses(shared_data, tmp_path):
    real = shared_data / "kitti" / "poses" / "00.txt"
    seqs = simulate(tmp_path / "k", trajectory="kitti00", sessions=2, every=5, seed=0, workers=1,
                    max_frames=3, azimuth_samples=200, poses_path=real)
    Tr = read_calib_tr(shared_data / "kitti/sequences/00/calib.txt")
    truth = kitti_poses_in_lidar_frame(read_kitti_poses(real), Tr)[::5]
    for s in seqs:
        ds = KittiSequence(s)
        np.testing.assert_allclose(ds.poses[:, :2, 3], truth[:3, :2, 3], atol=1e-6)
        yaw_sim = [yaw_deg_of(T) for T in ds.poses]
        yaw_real = [yaw_deg_of(T) for T in truth[:3]]
        # the heading is KITTI's; the mounting pitch on a rolled road turns it by hundredths of a degree
        np.testing.assert_allclose(yaw_sim, yaw_real, atol=0.1)
        # height, pitch and roll are re-seated on the simulated road, close to the real ones
        assert np.all(np.abs(ds.poses[:, 2, 3] - truth[:3, 2, 3]) < 1.0)
        up = np.einsum("nij,nj->ni", ds.poses[:, :3, :3], np.tile([0, 0, 1.0], (3, 1)))
        up_real = np.einsum("nij,nj->ni", truth[:3, :3, :3], np.tile([0, 0, 1.0], (3, 1)))
        assert np.all(np.degrees(np.arccos(np.clip((up * up_real).sum(1), -1, 1))) < 3.0)
    # the full replay has KITTI 00's loop closures: revisits far apart in time
    t = kitti00(real).subsample(5)
    d = np.linalg.norm(t.xy[:, None] - t.xy[None], axis=2)
    far_in_time = np.abs(np.arange(len(t))[:, None] - np.arange(len(t))[None]) > 100
    assert len(t) == 909 and (d[far_in_time] < 3.0).sum() > 50


def test_bad_inputs(tmp_path):
    with pytest.raises(SensorError, match="unknown sensor 'hdl128'"):  # every preset and sensor file simulates
        simulate(tmp_path / "x", sensor="hdl128", **FAST)
    with pytest.raises(ConfigError, match="--trajectory 'moon'"):
        simulate(tmp_path / "x", trajectory="moon")
    with pytest.raises(ConfigError, match="--change"):
        simulate(tmp_path / "x", change=2.0, **FAST)
    with pytest.raises(ConfigError, match="--every"):
        simulate(tmp_path / "x", **{**FAST, "every": 0})
    with pytest.raises(ConfigError, match="--sessions"):
        simulate(tmp_path / "x", sessions=0, **FAST)
    with pytest.raises(DatasetError, match="nothere.txt"):
        simulate(tmp_path / "x", trajectory="kitti00", poses_path=tmp_path / "nothere.txt")
    with pytest.raises(ConfigError, match="loop length_m"):
        loop(LoopSpec(length_m=5))
    (tmp_path / "file").write_text("x")
    with pytest.raises(ConfigError, match="not a folder"):
        simulate(tmp_path / "file", **FAST)


def test_cli(tmp_path):
    r = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path / "o"), "--trajectory", "loop",
                                 "--loop-length", "120", "--loop-poses", "10", "--sessions", "1",
                                 "--frames", "1", "--workers", "1", "--sensor", "hdl32"])
    assert r.exit_code == 0, r.output
    assert "wrote 1 sequences, 1 scans" in r.output
    assert (tmp_path / "o/sequences/00/velodyne/000000.bin").stat().st_size > 16 * 1000
    r = CliRunner().invoke(app, ["simulate", "--out", str(tmp_path / "o"), "--sensor", "hdl128"])
    assert r.exit_code == 1 and "error:" in r.output and "unknown sensor 'hdl128'" in r.output


def test_mulran_kaist03_replay_drives_the_real_trajectory(shared_data, tmp_path):
    from oreos.sim.trajectory import mulran_kaist03

    real = shared_data / "mulran" / "KAIST03" / "trajectory_poses_all.txt"
    t = mulran_kaist03(real)
    assert len(t) == 3179 and t.times_s[0] == 0.0 and np.all(np.diff(t.times_s) > 0)
    length = np.linalg.norm(np.diff(t.xy, axis=0), axis=1).sum()
    assert 5000 < length < 5800  # the 5.4 km drive
    # thousands of revisits: keyframes within 3 m of one 100+ keyframes older; all of them in the same direction
    # (no pair within 12 m heads the other way, although the data's README says both)
    yaw = np.degrees(np.arctan2(t.poses[:, 1, 0], t.poses[:, 0, 0]))
    d = np.linalg.norm(t.xy[:, None] - t.xy[None], axis=2)
    old = np.arange(len(t))[:, None] - np.arange(len(t))[None] > 100
    i, j = np.nonzero((d < 3.0) & old)
    dyaw = np.abs((yaw[i] - yaw[j] + 180) % 360 - 180)
    assert (dyaw < 30).sum() > 5000 and (dyaw > 150).sum() == 0
    seqs = simulate(tmp_path / "m", trajectory="mulran-kaist03", sessions=1, sensor="os1-64", every=10, seed=0,
                    workers=1, max_frames=2, azimuth_samples=128, poses_path=real)
    ds = KittiSequence(seqs[0])
    np.testing.assert_allclose(ds.poses[:, :2, 3], t.xy[::10][:2], atol=1e-6)
    assert len(ds.read_points(1)) > 500
