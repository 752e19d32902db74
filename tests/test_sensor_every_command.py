"""Issue 28, part 1: ``--sensor`` is the user's LiDAR in every command (simulate, project, build-map, localize,
train, evaluate, benchmark, serve), a preset or the file ``oreos sensor detect`` writes; the map records it, and
no message tells the user to name another sensor. Tiny simulated OS1-64 worlds (a few scans each)."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import httpx
import pytest
from typer.testing import CliRunner

from oreos.cli.main import app

runner = CliRunner()
KINDS = ("os1-64", "detected")
TINY_WORLD = ["--trajectory", "loop", "--loop-length", "60", "--loop-poses", "8", "--loop-laps", "1", "--every", "1",
              "--sessions", "2", "--frames", "4", "--workers", "1", "--seed", "3"]


def _ok(args: list[str]) -> str:
    r = runner.invoke(app, [str(a) for a in args])
    assert r.exit_code == 0, r.output
    return " ".join(r.output.split())


def _names_no_other_sensor(text: str, mine: set[str]) -> None:
    """No ``--sensor X`` but the user's own, and never the model's HDL-64E (what users were once told to name)."""
    named = {n.strip("`'\".,;()") for n in re.findall(r"--sensor\s+(\S+)", text)}
    assert named <= mine, f"told to name {named - mine}: {text}"
    assert "hdl64" not in text.lower() and "hdl-64" not in text.lower(), text


@pytest.fixture(scope="module")
def worlds(tmp_path_factory) -> dict[str, dict[str, Any]]:
    """A world simulated with ``--sensor os1-64``; the sensor file ``sensor detect`` writes for one of its scans;
    a world simulated with that file."""
    root = tmp_path_factory.mktemp("every_sensor")
    _ok(["simulate", "--out", root / "os1", "--sensor", "os1-64", *TINY_WORLD])
    mine = root / "mine.yaml"
    _ok(["sensor", "detect", root / "os1/sequences/00/velodyne/000000.bin", "--out", mine, "--name", "my-ouster"])
    text = _ok(["simulate", "--out", root / "mine", "--sensor", mine, *TINY_WORLD])
    _names_no_other_sensor(text, {str(mine)})
    return {"os1-64": {"root": root / "os1", "sensor": "os1-64", "name": "os1-64", "tmp": root},
            "detected": {"root": root / "mine", "sensor": str(mine), "name": "my-ouster", "tmp": root}}


@pytest.mark.parametrize("kind", KINDS)
def test_simulate_and_project_take_the_users_sensor(worlds, kind, tmp_path):
    w = worlds[kind]
    record = json.loads((w["root"] / "simulation.json").read_text())
    assert record["sensor_definition"]["name"] == w["name"]
    scan = w["root"] / "sequences/01/velodyne/000002.bin"
    text = _ok(["project", scan, "--sensor", w["sensor"], "--out", tmp_path / "x.npy"])
    assert "warning" not in text and "does not fit" not in text
    _names_no_other_sensor(text, {w["sensor"]})


@pytest.fixture(scope="module")
def maps(worlds) -> dict[str, Path]:
    out = {}
    for kind, w in worlds.items():
        out[kind] = w["tmp"] / f"map_{kind}"
        text = _ok(["build-map", w["root"] / "sequences/00", "--sensor", w["sensor"], "--every-m", "0", "--out",
                    out[kind]])
        _names_no_other_sensor(text, {w["sensor"]})
        assert "these scans are not" not in text
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_build_map_records_the_users_sensor_and_localize_takes_its_scans(worlds, maps, kind):
    w = worlds[kind]
    manifest = json.loads((maps[kind] / "manifest.json").read_text())
    assert manifest["sensor"]["name"] == w["name"] and manifest["sensor"]["cols"] == 1024
    assert (manifest["model_input"]["rows"], manifest["model_input"]["cols"]) == (64, 900)  # the model's own input
    queries = w["root"] / "sequences/01/velodyne"
    for extra in ([], ["--sensor", w["sensor"]]):  # the map's sensor, or the same named again
        r = runner.invoke(app, ["localize", str(maps[kind]), str(queries), "--json", *extra])
        assert r.exit_code in (0, 3), r.output
        rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
        assert len(rows) == 4 and all(row["status"] != "other_sensor" for row in rows), rows
        assert sum(row["success"] for row in rows) >= 2, [row["reason"] for row in rows]
        _names_no_other_sensor(" ".join(r.output.split()), {w["sensor"]})


def test_a_map_of_the_detected_sensor_takes_the_preset_worlds_scans_named_as_theirs(worlds, maps):
    """``localize --sensor``: the scans' own LiDAR when it is not the map's; they are checked against it."""
    r = runner.invoke(app, ["localize", str(maps["detected"]), str(worlds["os1-64"]["root"] / "sequences/01/velodyne"),
                            "--json", "--sensor", "os1-64"])
    assert r.exit_code in (0, 3), r.output
    rows = [json.loads(line) for line in r.stdout.splitlines() if line.startswith("{")]
    assert len(rows) == 4 and all(row["status"] != "other_sensor" for row in rows), rows
    _names_no_other_sensor(" ".join(r.output.split()), {"os1-64"})


@pytest.mark.parametrize("kind", KINDS)
def test_serve_localizes_the_users_scans(worlds, maps, kind):
    from oreos.service.config import ServiceConfig
    from oreos.service.engine import LocalizationService
    from oreos.service.server import BackgroundServer

    w = worlds[kind]
    scan = (w["root"] / "sequences/01/velodyne/000001.bin").read_bytes()
    with BackgroundServer(LocalizationService(ServiceConfig(map_dir=maps[kind], workers=1, queue=1,
                                                            sensor=w["sensor"]))) as srv:
        res = httpx.post(srv.url + "/localize", content=scan, headers={"X-Filename": "q.bin"}, timeout=120)
    assert res.status_code == 200, res.text
    line = res.json()
    assert line["status"] != "other_sensor", line
    _names_no_other_sensor(json.dumps(line), {w["sensor"]})
    r = runner.invoke(app, ["serve", str(maps[kind]), "--sensor", str(w["tmp"] / "missing.yaml")])
    assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1 and "missing.yaml" in r.output


@pytest.mark.parametrize("kind", KINDS)
def test_evaluate_reads_the_users_sensor(worlds, kind, tmp_path):
    w = worlds[kind]
    r = runner.invoke(app, ["evaluate", str(w["root"]), "--sensor", w["sensor"], "--methods", "scancontext,oreos-eq",
                            "--out", str(tmp_path / "eval"), "--rotation-step", "90", "--queries", "2", "--json"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout[r.stdout.index("{"):])
    assert set(data["datasets"][0]["methods"]) == {"scancontext", "oreos-eq"}
    _names_no_other_sensor(" ".join(r.stderr.split()), {w["sensor"]})


@pytest.mark.parametrize("kind", KINDS)
def test_train_sees_the_users_sensor_through_the_models_projection(worlds, kind, tmp_path):
    w = worlds[kind]
    config = tmp_path / "tiny.json"
    config.write_text(json.dumps({"arch_options": {"channels": [2, 2, 2], "pools": [[2, 4], [2, 5], [2, 5]],
                                                   "fc_hidden": 8, "yaw_hidden": 4},
                                  "batch_size": 2, "steps_per_epoch": 1, "epochs": 1, "seed": 1}))
    text = _ok(["train", "--data", w["root"], "--sensor", w["sensor"], "--out", tmp_path / "run", "--config", config])
    _names_no_other_sensor(text, {w["sensor"]})
    meta = json.loads((tmp_path / "run" / "model.json").read_text())
    assert meta["training_data"]["data_sensor"] == w["name"]
    assert [wi["sensor"] for wi in meta["training_data"]["train_worlds"]] == [w["name"]]


@pytest.mark.parametrize("kind", KINDS)
def test_benchmark_simulates_its_worlds_with_the_users_sensor(worlds, kind, tmp_path, monkeypatch):
    from dataclasses import replace

    import oreos.evaluation.benchmark_run as run
    from oreos.errors import OreosError
    from oreos.evaluation.benchmark_worlds import MODES

    seen: dict[str, Any] = {}

    def stop(mode: str, data_root: Path, models: dict[str, Any], **kw: Any) -> dict[str, Any]:
        seen.update(kw)
        raise OreosError("stopped before simulating")

    monkeypatch.setattr(run, "run_benchmark", stop)
    w = worlds[kind]
    r = runner.invoke(app, ["benchmark", "--sensor", w["sensor"], "--data", str(tmp_path / "data"), "--out",
                            str(tmp_path / "out"), "--no-localize"])
    assert r.exit_code == 1 and "stopped before simulating" in r.output and seen["sensor"] == w["sensor"]
    spec = replace(MODES["quick"].worlds[0], sensor=w["sensor"])  # as run_benchmark makes its worlds
    assert spec.simulate_kwargs()["sensor"] == w["sensor"]
    r = runner.invoke(app, ["benchmark", "--sensor", "no-such-lidar", "--data", str(tmp_path / "d2"), "--out",
                            str(tmp_path / "o2")])
    assert r.exit_code == 1 and len(r.output.strip().splitlines()) == 1 and not (tmp_path / "d2").exists()
