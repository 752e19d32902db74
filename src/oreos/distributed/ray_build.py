"""``oreos build-map --engine ray``: scan reading, projection and description as a Ray Data pipeline.

The driver (this process) opens the dataset, chooses the places exactly as
the local build does (:func:`oreos.map.build.plan_build`) and hands their
positions to Ray Data in blocks. :class:`ScanDescriber`, a callable class run
by ``map_batches`` on an actor pool (one copy of the model a worker, torch at
one thread, one GPU a worker where the cluster has GPUs), reads each scan,
projects it (:func:`oreos.map.describe.scan_to_input`), describes the batch
(:func:`oreos.map.describe.describe_images`) and downsamples its cloud for ICP
(:func:`oreos.map.build.place_cloud_cm`, 1 cm ``int16`` as the map stores it).
The driver gathers the rows back in place order into a
:class:`~oreos.map.place_map.PlaceMap` with the local build's record
(:func:`oreos.map.build.build_record`, plus the ``engine``), which the caller
writes with :meth:`PlaceMap.save` like any map: the same folder, whole or not at all.

Where Ray runs: no address starts a local Ray on this machine with
``num_cpus`` CPUs (shut down afterwards); ``address`` joins a running cluster
(``ray start --head`` on one machine, ``ray start --address HEAD:6379`` on the
others). Every node needs oreos installed and the dataset at the same path
(a shared file system); the model travels with the job.

Failures are :class:`~oreos.errors.OreosError` one-liners: a worker's own
OreosError (an unreadable scan, ...) is raised again as it was, anything else
as a :class:`RayBuildError`; Ray's traceback goes to its log, not the user.
"""

from __future__ import annotations

import logging
import math
import os
import re
import socket
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from oreos.errors import ConfigError, OreosError
from oreos.map.build import build_record, describe_scan, place_cloud_cm, place_map_fields, plan_build
from oreos.map.describe import SCAN_FIT_KEYS, describe_images, model_input_sensor
from oreos.map.place_map import PlaceMap
from oreos.models.base import DescriptorModel
from oreos.sensors.presets import SensorPreset

log = logging.getLogger(__name__)

_MARK, _END = "[oreos-error:", "[/oreos-error]"
"""How a worker's OreosError travels through Ray Data's text of it."""
_ONE_THREAD = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


class RayBuildError(OreosError):
    """The Ray build failed for a reason of Ray's (a lost worker, no cluster...), not a bad scan or option."""


@dataclass(frozen=True)
class RayBuildOptions:
    """Where and how wide the Ray build runs."""

    address: str | None = None
    """A running cluster (``HOST:6379``, ``ray://HOST:10001`` or ``auto``); None: a local Ray on this machine."""
    num_cpus: int = 2
    """CPUs of the local Ray (no ``address``)."""
    workers: int | None = None
    """Copies of the model (actors) describing scans; default: one a CPU of the local Ray / cluster (a GPU where
    ``gpus``). Never more than the cluster's CPUs (GPUs)."""
    batch_size: int = 16
    """Scans described in one forward pass, as in the local build."""
    gpus: bool | None = None
    """One GPU a worker; None: where the cluster has GPUs."""

    def __post_init__(self) -> None:
        if self.num_cpus < 1:
            raise ConfigError(f"--ray-cpus must be >= 1, got {self.num_cpus}")
        if self.workers is not None and self.workers < 1:
            raise ConfigError(f"--ray-workers must be >= 1, got {self.workers}")
        if self.batch_size < 1:
            raise ConfigError(f"batch size must be >= 1, got {self.batch_size}")


@dataclass(frozen=True)
class DatasetSource:
    """How a worker opens the dataset itself: the arguments of :func:`oreos.datasets.factory.open_dataset`."""

    path: str
    sensor: str | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)

    def open(self) -> Any:
        from oreos.datasets.factory import open_dataset

        return open_dataset(self.path, sensor=self.sensor, **self.kwargs)


class ScanDescriber:
    """One Ray worker: the model, the dataset opened once; ``__call__`` describes a batch of places.

    A batch holds ``data`` (row numbers into ``positions``); the answer holds, per
    row, ``i``, ``v`` (float32), ``w`` (float16, as the map stores it), ``fit``
    (how the scan fits the sensor, :func:`~oreos.map.describe.scan_fit`) and ``cloud`` (the ICP cloud as the bytes of
    an ``(n, 3)`` int16 array in centimetres).
    """

    def __init__(self, source: DatasetSource, model: DescriptorModel, preset: SensorPreset, positions: np.ndarray,
                 cloud_voxel_m: float, cloud_max_range_m: float, use_gpu: bool) -> None:
        import torch

        torch.set_num_threads(1)
        try:  # a node without the dataset at this path (no shared file system): the driver's one line
            self.dataset = source.open()
        except OreosError as exc:
            raise _carried(exc) from None
        self.device = torch.device("cuda" if use_gpu and torch.cuda.is_available() else "cpu")
        self.model = model.to(self.device).eval()
        self.preset = preset
        self.model_input = model_input_sensor(model, preset)  # the model reads every sensor's scans through it
        self.positions = positions
        self.max_range_m = float(model.config.max_range_m)
        self.cloud_voxel_m, self.cloud_max_range_m = cloud_voxel_m, cloud_max_range_m

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        try:
            return self._describe_batch(batch)
        except OreosError as exc:
            raise _carried(exc) from None

    def _describe_batch(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        rows = np.asarray(batch["data"], dtype=np.int64)
        images, clouds, fits = [], [], []
        for row in rows:
            points = self.dataset.read_points(int(self.positions[row]))
            image, fit = describe_scan(points, self.preset, self.model_input, self.max_range_m)
            images.append(image)
            fits.append(fit)
            clouds.append(place_cloud_cm(points, self.cloud_voxel_m, self.cloud_max_range_m).tobytes())
        v, w = self._describe(np.stack(images))
        cloud_col = np.empty(len(clouds), dtype=object)
        cloud_col[:] = clouds
        return {"i": rows, "v": v, "w": w.astype(np.float16),
                "fit": np.asarray(fits, np.float32).reshape(-1, len(SCAN_FIT_KEYS)), "cloud": cloud_col}

    def _describe(self, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.device.type == "cpu":
            return describe_images(self.model, images)
        import torch

        with torch.inference_mode():
            v, w = self.model(torch.from_numpy(np.ascontiguousarray(images, dtype=np.float32))[:, None].to(self.device))
        return v.float().cpu().numpy(), w.float().cpu().numpy()


def _carried(exc: OreosError) -> RuntimeError:
    """A worker's OreosError as Ray Data passes it on: only its text survives, so the class travels in it
    (read back by :func:`as_oreos_error`)."""
    return RuntimeError(f"{_MARK}{type(exc).__name__}]{' '.join(str(exc).split())}{_END}")


# --------------------------------------------------------------------------- Ray itself
def _check_reachable(address: str) -> None:
    """ConfigError at once when nothing listens at ``HOST:PORT`` (Ray itself would retry for a minute)."""
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1].rstrip("/")
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        raise ConfigError(f"--address {address!r}: give HOST:PORT (the head's `ray start --head` port, 6379 by "
                          "default), ray://HOST:10001 or auto")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=5).close()
    except OSError as exc:
        raise ConfigError(f"--address {address}: no Ray cluster answers there ({exc.strerror or exc}); start one "
                          "with `ray start --head`, or leave --address out for a local Ray") from None


def _quiet_ray_logs() -> None:
    """Ray's and Ray Data's own console logging off: errors reach the user as one oreos line (Ray's files keep all)."""
    for name in ("ray", "ray.data", "ray.train", "ray.tune"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def start_ray(options: RayBuildOptions) -> bool:
    """Connect to ``options.address`` or start a local Ray; True when this call started it (then shut it down)."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no network but the cluster's
    import ray

    if options.address:
        _check_reachable(options.address)
    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.ERROR,
                              "runtime_env": {"env_vars": dict(_ONE_THREAD)}}
    try:
        if options.address:
            ray.init(address=options.address, **kwargs)
        else:
            # "local": always a new Ray of its own, never the cluster a `ray start` on this machine left running
            ray.init(address="local", num_cpus=options.num_cpus, **kwargs)
    except OreosError:
        raise
    except Exception as exc:  # noqa: BLE001 - Ray's many ways to fail, as one line
        where = f"join the Ray cluster at {options.address}" if options.address else "start a local Ray"
        raise RayBuildError(f"could not {where}: {_first_line(exc)}") from None
    _quiet_ray_logs()
    return True


def _first_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split("\n", 1)[0].split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def as_oreos_error(exc: BaseException) -> OreosError:
    """The OreosError a worker raised (its class and message, carried in the text of Ray's error), else a
    :class:`RayBuildError`."""
    import oreos.errors

    found = re.search(re.escape(_MARK) + r"(\w+)\](.*?)" + re.escape(_END), str(exc))
    if found:
        cls = getattr(oreos.errors, found[1], None)
        cls = cls if isinstance(cls, type) and issubclass(cls, OreosError) else OreosError
        return cls(found[2])
    seen: set[int] = set()
    todo: list[BaseException | None] = [exc]
    while todo:
        cur = todo.pop()
        if cur is None or id(cur) in seen:
            continue
        seen.add(id(cur))
        if isinstance(cur, OreosError):
            return cur
        todo += [getattr(cur, "cause", None), cur.__cause__, cur.__context__]
    return RayBuildError(f"the Ray build failed: {_first_line(exc)} (Ray's logs: /tmp/ray/session_latest/logs)")


def _worker_plan(options: RayBuildOptions) -> tuple[int, bool]:
    """(workers, use_gpu) for the connected cluster; at most its CPUs (GPUs), or the actors would wait forever."""
    import ray

    res = ray.cluster_resources()
    cpus, gpus = int(res.get("CPU", 0)), int(res.get("GPU", 0))
    use_gpu = bool(gpus) if options.gpus is None else options.gpus
    if use_gpu and gpus < 1:
        raise ConfigError("one GPU a worker was asked for, but the Ray cluster has no GPU")
    if cpus < 1:
        raise RayBuildError("the Ray cluster has no CPU to run a worker on")
    most = min(cpus, gpus) if use_gpu else cpus
    workers = options.workers or most
    if workers > most:
        log.warning("%d Ray workers asked for, the cluster has room for %d; using %d", workers, most, most)
        workers = most
    return workers, use_gpu


# --------------------------------------------------------------------------- the build
def build_map_ray(dataset: Any, source: DatasetSource, model: DescriptorModel, options: RayBuildOptions, *,
                  every_m: float | None = 1.0, frames: str | None = None, cloud_voxel_m: float = 0.75,
                  cloud_max_range_m: float = 80.0,
                  on_progress: Callable[[int, int], None] | None = None) -> PlaceMap:
    """The place map of ``dataset`` described on Ray (see the module docstring).

    ``dataset`` is opened here (poses, frame choice); ``source`` says how the
    workers open it again. The same places, poses and clouds as
    :meth:`PlaceMap.build` with the same arguments; descriptors equal within
    float tolerance (other batches).
    """
    from oreos.distributed import require_ray

    require_ray()
    preset, positions = plan_build(dataset, model, sensor=source.sensor, frames=frames, every_m=every_m,
                                   cloud_voxel_m=cloud_voxel_m, name=source.path)
    model.eval()
    started = start_ray(options)
    try:
        t0 = time.perf_counter()
        workers, use_gpu = _worker_plan(options)
        rows = _describe_on_ray(source, model, preset, positions, cloud_voxel_m, cloud_max_range_m, options,
                                workers, use_gpu, on_progress)
        elapsed = time.perf_counter() - t0
    finally:
        if started:
            import ray

            ray.shutdown()
    info = build_record(dataset, frames=frames, every_m=every_m, cloud_max_range_m=cloud_max_range_m,
                        fits=rows["fit"], places=len(positions), elapsed_s=elapsed)
    info["engine"] = {"name": "ray", "address": options.address or "local", "workers": workers,
                      "gpu": use_gpu, "ray_version": _ray_version()}
    log.info("described %d places on Ray (%d workers) in %.1f s (%.1f scans/s)", len(positions), workers,
             elapsed, len(positions) / max(elapsed, 1e-9))
    clouds = [np.frombuffer(c, dtype=np.int16).reshape(-1, 3) for c in rows["cloud"]]
    return PlaceMap(**place_map_fields(dataset, model, preset, positions, v=rows["v"], w=rows["w"], clouds=clouds,
                                       cloud_voxel_m=cloud_voxel_m, info=info))


def _describe_on_ray(source: DatasetSource, model: DescriptorModel, preset: SensorPreset, positions: np.ndarray,
                     cloud_voxel_m: float, cloud_max_range_m: float, options: RayBuildOptions, workers: int,
                     use_gpu: bool, on_progress: Callable[[int, int], None] | None) -> dict[str, np.ndarray]:
    """Every place's row (see :class:`ScanDescriber`), gathered in place order."""
    import ray.data

    with warnings.catch_warnings():  # Ray Data's own deprecated settings, warned about on first use
        warnings.simplefilter("ignore", DeprecationWarning)
        ray.data.DataContext.get_current().enable_progress_bars = False
    _quiet_ray_logs()
    n = len(positions)
    blocks = min(n, max(4 * workers, math.ceil(n / (4 * options.batch_size))))
    # the row numbers, made into blocks here: no read or map task of its own, which would wait forever for a CPU
    # that the describers hold (column "data")
    ds = ray.data.from_numpy(np.array_split(np.arange(n, dtype=np.int64), blocks))
    with warnings.catch_warnings():  # max_restarts as a remote argument: deprecated, still the only way in 2.61
        warnings.simplefilter("ignore", DeprecationWarning)
        described = _map_batches(ds, source, model, preset, positions, cloud_voxel_m, cloud_max_range_m, options,
                                 workers, use_gpu)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("i", "v", "w", "fit", "cloud")}
    done = 0
    try:
        for batch in described.iter_batches(batch_format="numpy", batch_size=None):
            for key, part in parts.items():
                part.append(np.asarray(batch[key]))
            done += len(batch["i"])
            if on_progress:
                on_progress(done, n)
    except Exception as exc:  # noqa: BLE001 - a worker's OreosError as it was, Ray's failures as one line
        raise as_oreos_error(exc) from None
    out = {key: np.concatenate(part) for key, part in parts.items()}
    order = np.argsort(out["i"], kind="stable")
    if not np.array_equal(out["i"][order], np.arange(n)):
        raise RayBuildError(f"the Ray build returned {len(out['i'])} rows for {n} places")
    return {key: arr[order] for key, arr in out.items()}


def _map_batches(ds: Any, source: DatasetSource, model: DescriptorModel, preset: SensorPreset, positions: np.ndarray,
                 cloud_voxel_m: float, cloud_max_range_m: float, options: RayBuildOptions, workers: int,
                 use_gpu: bool) -> Any:
    """The describing stage: :class:`ScanDescriber` on ``workers`` actors, one CPU (and a GPU with ``use_gpu``)
    each; no restarts (a lost worker fails the build with one line rather than hanging on it)."""
    import ray.data

    return ds.map_batches(
        ScanDescriber, batch_format="numpy", batch_size=options.batch_size,
        compute=ray.data.ActorPoolStrategy(size=workers),
        fn_constructor_kwargs={"source": source, "model": model, "preset": preset, "positions": positions,
                               "cloud_voxel_m": cloud_voxel_m, "cloud_max_range_m": cloud_max_range_m,
                               "use_gpu": use_gpu},
        num_cpus=1, num_gpus=1 if use_gpu else 0, max_restarts=0)


def _ray_version() -> str:
    import ray

    return str(ray.__version__)


def source_of(data: Path, sensor: str | None, kwargs: dict[str, Any] | None) -> DatasetSource:
    """The :class:`DatasetSource` of a build-map call (paths absolute: workers may run elsewhere)."""
    return DatasetSource(str(Path(data).expanduser().resolve()), sensor,
                         {k: (str(Path(v).expanduser().resolve()) if isinstance(v, Path) else v)
                          for k, v in (kwargs or {}).items()})
