"""A sensor of one's own, given by a YAML file (``--sensor my_lidar.yaml``).

The file holds one mapping::

    name: my-lidar            # letters, digits, . _ + -; not a preset's name
    rows: 32                  # image rows
    cols: 1024                # image columns
    vertical_angles_deg: [15.0, 13.0, ..., -15.0]   # the beams, top first ...
    # ... or a uniform field of view (then one beam per row):
    # fov_up_deg: 15.0
    # fov_down_deg: -15.0
    max_range_m: 100.0
    min_range_m: 0.5          # optional, default 0
    mount_height_m: 1.8       # optional (simulator), default 1.73
    mount_pitch_deg: 0.0      # optional (simulator): the sensor's pitch on the vehicle, default 0
    range_noise_m: 0.03       # optional (simulator), default 0.02
    azimuth_samples: 1800     # optional (simulator), default cols
    platform: car             # optional (simulator): car, small or none
    beam_z_offsets_m: [...]   # optional (simulator): each laser's height above the origin
    blocked_fov_deg: [[-30, 30, -90, 90]]   # optional (simulator): what the rig blocks, [azimuth from, to,
                              #   elevation from, to] in degrees (azimuth counter-clockwise from +x)
    description: "..."        # optional

With ``vertical_angles_deg`` alone the image's field of view is centred on the
beams: the top and bottom beams sit in the middle of the first and last rows
(:func:`oreos.sensors.rows_centred_fov`). With both, the field of view is as
given and must hold every beam. Every malformed file is a one-line
:class:`~oreos.errors.SensorError` naming the file and the field.

:func:`sensor_record` / :func:`sensor_from_record` write and read the same
definition as a dict, which is what a map's manifest keeps, so a map built
with a sensor file is used without it.
"""

from __future__ import annotations

import difflib
import functools
import logging
import os
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from oreos.errors import SensorError
from oreos.sensors.presets import PLATFORMS, SENSORS, SensorPreset, rows_centred_fov

log = logging.getLogger(__name__)


class SensorSpec(BaseModel):
    """The fields of a sensor file, validated."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
    rows: int = Field(ge=1, le=2048)
    cols: int = Field(ge=8, le=16384)
    vertical_angles_deg: list[float] | None = Field(None, min_length=1, max_length=2048)
    fov_up_deg: float | None = Field(None, ge=-90.0, le=90.0)
    fov_down_deg: float | None = Field(None, ge=-90.0, le=90.0)
    max_range_m: float = Field(gt=0.0, le=2000.0)
    min_range_m: float = Field(0.0, ge=0.0)
    mount_height_m: float = Field(1.73, gt=0.0, le=20.0)
    mount_pitch_deg: float = Field(0.0, ge=-10.0, le=10.0)
    range_noise_m: float = Field(0.02, ge=0.0, le=1.0)
    azimuth_samples: int | None = Field(None, ge=8, le=65536)
    platform: Literal["car", "small", "none"] = "car"
    beam_z_offsets_m: list[float] | None = Field(None, max_length=2048)
    blocked_fov_deg: list[list[float]] | None = Field(None, max_length=64)
    description: str = Field("", max_length=200)

    @field_validator("name")
    @classmethod
    def _not_a_preset(cls, v: str) -> str:
        if v in SENSORS:
            raise ValueError(f"{v!r} is a preset's name; call your sensor something else")
        return v

    @field_validator("vertical_angles_deg")
    @classmethod
    def _top_first(cls, v: list[float] | None) -> list[float] | None:
        if v is None:
            return v
        for i, a in enumerate(v):
            if not -90.0 <= a <= 90.0:
                raise ValueError(f"item {i} ({a:g}) is not within -90..90 deg")
            if i and a >= v[i - 1]:
                raise ValueError(f"must decrease, top beam first: item {i} ({a:g}) is not below item {i - 1} "
                                 f"({v[i - 1]:g})")
        return v

    @field_validator("blocked_fov_deg")
    @classmethod
    def _ranges(cls, v: list[list[float]] | None) -> list[list[float]] | None:
        for i, item in enumerate(v or ()):
            if len(item) != 4:
                raise ValueError(f"item {i}: give [azimuth from, to, elevation from, to], not {len(item)} numbers")
            a0, a1, e0, e1 = item
            if not -180.0 <= a0 < a1 <= 180.0:
                raise ValueError(f"item {i}: azimuth {a0:g}..{a1:g} must rise within -180..180 deg")
            if not -90.0 <= e0 < e1 <= 90.0:
                raise ValueError(f"item {i}: elevation {e0:g}..{e1:g} must rise within -90..90 deg")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> SensorSpec:
        up, down = self.fov_up_deg, self.fov_down_deg
        if (up is None) != (down is None):
            missing = "fov_down_deg" if down is None else "fov_up_deg"
            raise _FieldError(missing, "missing: fov_up_deg and fov_down_deg go together")
        if up is None and self.vertical_angles_deg is None:
            raise _FieldError("vertical_angles_deg", "missing: give vertical_angles_deg (top first) or "
                                                     "fov_up_deg and fov_down_deg")
        if up is not None and down is not None:
            if up <= down:
                raise _FieldError("fov_down_deg", f"{down:g} must be below fov_up_deg {up:g}")
            beams = self.vertical_angles_deg or ()
            if beams and (beams[0] > up + 1e-6 or beams[-1] < down - 1e-6):
                raise _FieldError("vertical_angles_deg", f"beams {beams[0]:g}..{beams[-1]:g} deg leave the "
                                                         f"field of view {down:g}..{up:g} deg")
        if self.min_range_m >= self.max_range_m:
            raise _FieldError("min_range_m", f"{self.min_range_m:g} must be below max_range_m {self.max_range_m:g}")
        n = len(self.vertical_angles_deg) if self.vertical_angles_deg else self.rows
        if self.beam_z_offsets_m is not None and len(self.beam_z_offsets_m) != n:
            raise _FieldError("beam_z_offsets_m", f"{len(self.beam_z_offsets_m)} values for {n} beams")
        return self


class _FieldError(ValueError):
    """A cross-field problem, attributed to one field."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


def _describe(exc: ValidationError) -> str:
    """The first problem of a validation error as ``field: what is wrong``."""
    err = exc.errors(include_url=False)[0]
    loc = "".join(f"[{p}]" if isinstance(p, int) else (f".{p}" if i else str(p)) for i, p in enumerate(err["loc"]))
    ctx_err = (err.get("ctx") or {}).get("error")
    if isinstance(ctx_err, _FieldError):
        return f"{ctx_err.field}: {ctx_err}"
    kind = err["type"]
    if kind == "missing":
        return f"{loc}: missing (required)"
    if kind == "extra_forbidden":
        near = difflib.get_close_matches(str(err["loc"][0]), list(SensorSpec.model_fields), n=1)
        hint = f"did you mean {near[0]}?" if near else f"the fields are: {', '.join(SensorSpec.model_fields)}"
        return f"{loc}: unknown field ({hint})"
    msg = str(err["msg"]).removeprefix("Value error, ")
    got = repr(err.get("input"))
    return f"{loc}: {msg} (got {got[:60]})" if kind != "value_error" else f"{loc}: {msg}"


def sensor_from_dict(data: Any, where: str | Path) -> SensorPreset:
    """The sensor defined by ``data`` (a sensor file's mapping); SensorError naming ``where`` and the field."""
    if not isinstance(data, dict):
        raise SensorError(f"{where}: a sensor file holds one mapping of fields (name, rows, cols, ...), "
                          f"not {type(data).__name__}")
    try:
        spec = SensorSpec.model_validate(data)
    except ValidationError as exc:
        raise SensorError(f"{where}: {_describe(exc)}") from None
    return spec_to_preset(spec)


def spec_to_preset(spec: SensorSpec) -> SensorPreset:
    if spec.vertical_angles_deg is not None:
        beams = tuple(float(a) for a in spec.vertical_angles_deg)
    else:
        assert spec.fov_up_deg is not None and spec.fov_down_deg is not None
        beams = tuple(float(a) for a in _linspace(spec.fov_up_deg, spec.fov_down_deg, spec.rows))
    if spec.fov_up_deg is not None and spec.fov_down_deg is not None:
        up, down = float(spec.fov_up_deg), float(spec.fov_down_deg)
    else:
        up, down = rows_centred_fov(beams, spec.rows)
    return SensorPreset(
        name=spec.name, rows=spec.rows, cols=spec.cols, fov_up_deg=up, fov_down_deg=down,
        max_range_m=float(spec.max_range_m), min_range_m=float(spec.min_range_m), beam_elevations_deg=beams,
        azimuth_samples=int(spec.azimuth_samples or spec.cols), mount_height_m=float(spec.mount_height_m),
        mount_pitch_deg=float(spec.mount_pitch_deg), range_noise_m=float(spec.range_noise_m), description=spec.description,
        beam_z_offsets_m=tuple(float(z) for z in spec.beam_z_offsets_m or ()), platform=spec.platform,
        blocked_fov_deg=tuple(tuple(float(a) for a in b) for b in spec.blocked_fov_deg or ()),
    )


def _linspace(a: float, b: float, n: int) -> list[float]:
    return [a] if n == 1 else [a + (b - a) * i / (n - 1) for i in range(n)]


def sensor_record(sensor: SensorPreset) -> dict[str, Any]:
    """The whole definition of ``sensor`` as a JSON- and YAML-able dict (a sensor file's fields)."""
    assert sensor.platform in PLATFORMS
    rec: dict[str, Any] = {
        "name": sensor.name, "rows": sensor.rows, "cols": sensor.cols,
        "vertical_angles_deg": [float(a) for a in sensor.beam_elevations_deg or sensor.beam_elevations()],
        "fov_up_deg": float(sensor.fov_up_deg), "fov_down_deg": float(sensor.fov_down_deg),
        "max_range_m": float(sensor.max_range_m), "min_range_m": float(sensor.min_range_m),
        "mount_height_m": float(sensor.mount_height_m), "mount_pitch_deg": float(sensor.mount_pitch_deg),
        "range_noise_m": float(sensor.range_noise_m),
        "azimuth_samples": int(sensor.azimuth_samples or sensor.cols), "platform": sensor.platform,
        "description": sensor.description,
    }
    if sensor.beam_z_offsets_m:
        rec["beam_z_offsets_m"] = [float(z) for z in sensor.beam_z_offsets_m]
    if sensor.blocked_fov_deg:
        rec["blocked_fov_deg"] = [[float(a) for a in b] for b in sensor.blocked_fov_deg]
    return rec


def sensor_from_record(record: dict[str, Any], where: str | Path) -> SensorPreset:
    """The sensor of a recorded definition (a map manifest's ``sensor``): a preset by name, else rebuilt whole.

    Records of presets hold only a few fields (older maps); the preset of that
    name is returned and the caller compares its shape with the record's.
    """
    name = record.get("name") if isinstance(record, dict) else None
    if isinstance(name, str) and name in SENSORS:
        return SENSORS[name]
    return sensor_from_dict(record, where)


def sensor_to_yaml(sensor: SensorPreset) -> str:
    """A sensor file's text for ``sensor`` (loads back to an equal sensor, preset names aside)."""
    import yaml

    return yaml.safe_dump(sensor_record(sensor), sort_keys=False, default_flow_style=None, width=100)


def write_sensor_file(sensor: SensorPreset, path: str | Path) -> Path:
    """Write ``sensor`` as a YAML sensor file, atomically."""
    from oreos.storage.atomic import atomic_write_text

    path = Path(path)
    atomic_write_text(path, sensor_to_yaml(sensor))
    log.info("wrote sensor %s to %s", sensor.name, path)
    return path


def load_sensor_file(path: str | Path) -> SensorPreset:
    """The sensor of the YAML file ``path`` (read once per file version); SensorError if it is malformed."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise SensorError(f"{p}: no such sensor file (and no preset of that name; presets: "
                          f"{', '.join(SENSORS)})") from None
    except OSError as exc:
        raise SensorError(f"{p}: cannot read the sensor file ({exc.strerror})") from None
    return _load_cached(str(p.resolve()), str(p), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=32)
def _load_cached(resolved: str, shown: str, _mtime_ns: int, _size: int) -> SensorPreset:
    if not os.path.isfile(resolved):
        raise SensorError(f"{shown}: is not a file")
    try:
        text = Path(resolved).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SensorError(f"{shown}: cannot read the sensor file ({exc})") from None
    import yaml  # here, not at the top: a map's sensor is read from its manifest, not from YAML

    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or "malformed"
        raise SensorError(f"{shown}: not valid YAML{at} ({problem})") from None
    sensor = sensor_from_dict(data, shown)
    log.debug("sensor %s from %s: %dx%d, %d beams", sensor.name, shown, sensor.rows, sensor.cols, sensor.n_beams)
    return sensor
