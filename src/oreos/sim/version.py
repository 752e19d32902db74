"""Which simulator made a world: one digest over everything that decides its scans.

A simulated world is made again, and a page names the simulator it was measured
on, by this digest: the source of :mod:`oreos.sim` and the sensor presets it
casts (:mod:`oreos.sensors.presets`: beam pattern, mounting, what the rig blocks), so a
change to either makes new worlds.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

_SIM_DIR = Path(__file__).resolve().parent
_SENSORS = _SIM_DIR.parent / "sensors" / "presets.py"


def simulator_sources() -> list[Path]:
    """The files the digest covers, in the order they are hashed."""
    return sorted(_SIM_DIR.glob("*.py")) + [_SENSORS]


def simulator_digest() -> str:
    """SHA-256 (hex) over the names and bytes of :func:`simulator_sources`."""
    h = hashlib.sha256()
    for path in simulator_sources():
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()
