"""Sensors: the LiDAR a scan comes from, and how its points become a range image.

Named for what a user chooses (``--sensor``), not for the maths: a preset or a YAML file fixes the
range image's rows, columns and field of view, and :mod:`~oreos.sensors.projection` turns points into
that image. Modules:

- :mod:`~oreos.sensors.presets`: the named presets (:data:`SENSORS`, :class:`SensorPreset`);
- :mod:`~oreos.sensors.file`: a sensor of one's own as a YAML file (read, checked, written);
- :mod:`~oreos.sensors.lookup`: :func:`get_sensor`, a preset name or a file;
- :mod:`~oreos.sensors.projection`: points -> range image (:func:`~oreos.sensors.projection.project`);
- :mod:`~oreos.sensors.fit`: does a scan fit a sensor (the one decision of ``sensor detect``,
  ``project`` and the localizer);
- :mod:`~oreos.sensors.detect`: which sensor recorded a scan (``oreos sensor detect``), its result
  :mod:`~oreos.sensors.detected` and the presets ranked against it, :mod:`~oreos.sensors.match`.

The names below are re-exported because ``oreos.sensors`` was the presets' module before.
"""

from oreos.sensors.lookup import get_sensor, is_sensor_file
from oreos.sensors.presets import PLATFORMS, SENSORS, SensorPreset, rows_centred_fov

__all__ = ["PLATFORMS", "SENSORS", "SensorPreset", "get_sensor", "is_sensor_file", "rows_centred_fov"]
