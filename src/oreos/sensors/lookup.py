"""A sensor by what a user names: a preset name, a YAML sensor file, or a preset itself.

This sits above both :mod:`oreos.sensors.presets` and :mod:`oreos.sensors.file`,
so neither imports the other's caller (the presets never load YAML).
"""

from __future__ import annotations

from pathlib import Path

from oreos.errors import SensorError
from oreos.sensors.presets import SENSORS, SensorPreset


def is_sensor_file(name: str) -> bool:
    """Whether ``--sensor name`` means a YAML sensor file rather than a preset name."""
    return name.lower().endswith((".yaml", ".yml")) or "/" in name or "\\" in name or Path(name).is_file()


def get_sensor(name: str | Path | SensorPreset) -> SensorPreset:
    """The preset called ``name``, or the sensor of the YAML file ``name`` (a preset passes through)."""
    if isinstance(name, SensorPreset):
        return name
    key = str(name)
    preset = SENSORS.get(key)
    if preset is not None:
        return preset
    if isinstance(name, Path) or is_sensor_file(key):
        from oreos.sensors.file import load_sensor_file  # YAML and pydantic only when a file is named

        return load_sensor_file(key)
    raise SensorError(
        f"unknown sensor {key!r}; choose one of: {', '.join(SENSORS)}, or give a sensor .yaml file"
    )
