"""The one error family of oreos.

Every error a user can cause (a bad file, a bad argument, a map that does not
fit its model) is an :class:`OreosError`. The message names the file or the
argument and says what is wrong; the CLI prints it on one line and exits
non-zero.
"""

from __future__ import annotations


class OreosError(Exception):
    """Base class of every error oreos raises on purpose."""


class ScanReadError(OreosError):
    """A scan file cannot be read or holds no usable points."""


class DatasetError(OreosError):
    """A dataset folder, poses file or calibration is missing or malformed."""


class FrameRangeError(DatasetError, IndexError):
    """A dataset has no frame at that position, or none of that frame number (an ``IndexError`` too)."""


class SensorError(OreosError):
    """An unknown sensor preset or a scan that does not fit the sensor."""


class ConfigError(OreosError):
    """A configuration file or argument has a bad value."""


class WeightsError(OreosError):
    """A weights file is missing, corrupt, truncated or of another architecture."""


class MapError(OreosError):
    """A place map is missing, corrupt, of another version or another model."""


class LocalizationError(OreosError):
    """A query cannot be localized at all (as opposed to a failed result)."""


class OutputError(OreosError):
    """An output path that would lose data: it holds files oreos did not make, or the input, or another writer's."""
