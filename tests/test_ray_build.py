"""`oreos build-map --engine ray`: on a local two-CPU Ray the map equals the local build's; errors are one line."""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest
from localize_helpers import StreetDataset, street_kitti_and_tiny_eq, street_world
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.datasets.kitti import write_kitti_poses_text
from oreos.geometry import rotate_points_yaw

runner = CliRunner()
HAS_RAY = importlib.util.find_spec("ray") is not None and importlib.util.find_spec("ray.data") is not None
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="ray[data] is not installed: pip install 'oreos[distributed]' "
                                                   "(make test installs it)")
ARRAYS = ("poses", "frame_ids", "v", "w", "cloud_offsets", "cloud_cm")


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """20 scans of a street every 5 m in a folder with poses.txt, and the tiny untrained oreos-eq."""
    root = tmp_path_factory.mktemp("raybuild")
    _, _, weights = street_kitti_and_tiny_eq(root)
    ds = StreetDataset(street_world(), n=20, step_m=5.0)
    folder = root / "scans"
    folder.mkdir()
    for i in range(len(ds)):
        ds.read_points(i).astype(np.float32).tofile(folder / f"{i:06d}.bin")
    (folder / "poses.txt").write_text(write_kitti_poses_text(ds.poses, np.eye(4)))
    return {"root": root, "folder": folder, "weights": weights, "ds": ds}


@pytest.fixture(scope="module")
def local_ray():
    """One local two-CPU Ray for the module (the builds join it instead of starting their own)."""
    if not HAS_RAY:
        pytest.skip("ray[data] is not installed")
    from oreos.distributed.ray_build import RayBuildOptions, start_ray

    import ray

    started = start_ray(RayBuildOptions(num_cpus=2))
    yield ray
    if started:
        ray.shutdown()


def build(street, out, *extra):
    return runner.invoke(app, ["build-map", str(street["folder"]), "--every-m", "0", "--weights",
                               str(street["weights"]), "--out", str(out), *extra])


def arrays(map_dir):
    manifest = json.loads((map_dir / "manifest.json").read_text())
    return manifest, {name: np.load(map_dir / manifest["arrays"][name]["file"]) for name in ARRAYS}


@needs_ray
def test_ray_map_equals_the_local_one(street, local_ray):
    local, on_ray = street["root"] / "local", street["root"] / "ray"
    r = build(street, local)
    assert r.exit_code == 0, r.output
    r = build(street, on_ray, "--engine", "ray", "--ray-cpus", "2", "--ray-workers", "2")
    assert r.exit_code == 0, r.output
    assert "20 places" in r.output
    m_local, a_local = arrays(local)
    m_ray, a_ray = arrays(on_ray)
    for name in ("poses", "frame_ids", "cloud_offsets", "cloud_cm"):
        np.testing.assert_array_equal(a_ray[name], a_local[name], err_msg=name)
    np.testing.assert_allclose(a_ray["v"], a_local["v"], atol=1e-5)
    np.testing.assert_allclose(a_ray["w"].astype(np.float32), a_local["w"].astype(np.float32), atol=2e-3, rtol=2e-3)
    assert m_ray["model"] == m_local["model"] and m_ray["sensor"] == m_local["sensor"]
    assert [dict(s, added_utc=None) for s in m_ray["sessions"]] == [dict(s, added_utc=None) for s in m_local["sessions"]]
    assert m_ray["build"]["engine"]["name"] == "ray" and m_ray["build"]["engine"]["workers"] == 2
    assert m_ray["build"]["median_image_fill"] == m_local["build"]["median_image_fill"]

    from oreos.localization.localizer import Localizer

    queries = [rotate_points_yaw(street["ds"].read_points(i), yaw) for i, yaw in ((3, 90.0), (11, -45.0), (17, 0.0))]
    loc_local, loc_ray = Localizer.load(local), Localizer.load(on_ray)
    for q in queries:
        a, b = loc_local.localize(q), loc_ray.localize(q)
        assert (a.success, a.candidate, a.status) == (b.success, b.candidate, b.status)
        if a.success:
            assert abs(a.x_m - b.x_m) < 1e-3 and abs(a.y_m - b.y_m) < 1e-3
            assert abs((a.yaw_deg - b.yaw_deg + 180) % 360 - 180) < 1e-2


@needs_ray
def test_ray_build_of_an_unreadable_scan_is_one_line_and_writes_nothing(street, local_ray, tmp_path):
    folder = tmp_path / "scans"
    folder.mkdir()
    for i in range(6):
        (folder / f"{i:06d}.bin").write_bytes((street["folder"] / f"{i:06d}.bin").read_bytes())
    (folder / "000004.bin").write_bytes(b"\x01\x02\x03")  # no whole KITTI point
    (folder / "poses.txt").write_text(write_kitti_poses_text(street["ds"].poses[:6], np.eye(4)))
    out = tmp_path / "map"

    def error_lines(*extra):
        r = runner.invoke(app, ["build-map", str(folder), "--every-m", "0", "--weights", str(street["weights"]),
                                "--out", str(out), *extra])
        assert r.exit_code == 1, r.output
        assert "Traceback" not in r.output
        return [line for line in r.output.splitlines() if line.startswith("error:")]

    on_ray = error_lines("--engine", "ray")
    assert len(on_ray) == 1 and "000004.bin" in on_ray[0]
    assert on_ray == error_lines()  # the local build's line, word for word
    assert not (out / "manifest.json").exists()


@needs_ray
def test_a_worker_without_the_dataset_is_one_line_naming_it(street, local_ray, tmp_path):
    """A node that does not see the dataset at the driver's path (no shared file system) fails the build
    with the dataset's own error, not a Ray traceback."""
    from oreos.datasets.factory import open_dataset
    from oreos.distributed.ray_build import DatasetSource, RayBuildOptions, build_map_ray
    from oreos.errors import DatasetError
    from oreos.localization.localizer import load_model

    elsewhere = tmp_path / "not-on-this-node"
    with pytest.raises(DatasetError, match="not-on-this-node"):
        build_map_ray(open_dataset(street["folder"]), DatasetSource(str(elsewhere)), load_model(street["weights"]),
                      RayBuildOptions(workers=1), every_m=None)


def test_ray_options_need_the_ray_engine(street, tmp_path):
    for extra, words in [(["--address", "127.0.0.1:6379"], "--engine ray"), (["--ray-cpus", "2"], "--engine ray"),
                         (["--engine", "spark"], "--engine must be local or ray")]:
        r = build(street, tmp_path / "m", *extra)
        assert r.exit_code == 1 and words in r.output and r.output.count("error:") == 1, (extra, r.output)
    if HAS_RAY:
        r = build(street, tmp_path / "m", "--engine", "ray", "--address", "127.0.0.1:6379", "--ray-cpus", "4")
        assert r.exit_code == 1 and "--ray-cpus is for the local Ray" in r.output
    assert not (tmp_path / "m").exists()


def test_engine_ray_without_ray_names_the_extra(street, tmp_path, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name.startswith("ray") else real(name, *a))
    r = build(street, tmp_path / "m", "--engine", "ray")
    assert r.exit_code == 1, r.output
    assert "pip install 'oreos[distributed]'" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "m").exists()


@needs_ray
def test_an_address_where_no_ray_listens_is_one_line(street, tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = build(street, tmp_path / "m", "--engine", "ray", "--address", f"127.0.0.1:{port}")
    assert r.exit_code == 1, r.output
    assert "no Ray cluster answers" in r.output and "ray start --head" in r.output
