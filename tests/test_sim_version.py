"""The simulator digest covers everything that decides a simulated scan."""

from __future__ import annotations

import hashlib
from pathlib import Path

import oreos.sensors.presets
import oreos.sim.lidar
from oreos.sim import version


def test_digest_covers_the_simulator_and_the_sensor_presets():
    names = [p.name for p in version.simulator_sources()]
    assert Path(oreos.sensors.presets.__file__).resolve() in version.simulator_sources()
    assert Path(oreos.sim.lidar.__file__).resolve() in version.simulator_sources()
    assert {"lidar.py", "world.py", "sessions.py", "realism.py", "presets.py"} <= set(names)


def test_digest_changes_when_a_sensor_preset_changes(tmp_path, monkeypatch):
    sim_dir = tmp_path / "sim"
    sim_dir.mkdir()
    (sim_dir / "lidar.py").write_text("cast = 1\n")
    sensors = tmp_path / "sensors.py"
    sensors.write_text("ROWS = 64\n")
    monkeypatch.setattr(version, "_SIM_DIR", sim_dir)
    monkeypatch.setattr(version, "_SENSORS", sensors)
    first = version.simulator_digest()
    expected = hashlib.sha256(b"lidar.py" + b"cast = 1\n" + b"sensors.py" + b"ROWS = 64\n").hexdigest()
    assert first == expected
    sensors.write_text("ROWS = 32\n")
    assert version.simulator_digest() != first
