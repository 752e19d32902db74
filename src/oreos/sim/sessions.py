"""Sessions of one simulated world, written in the KITTI odometry layout.

:func:`simulate` builds one world (seed ``seed``) around the route of the
trajectory and drives it ``sessions`` times. Session ``s`` is written as
sequence ``NN = s``::

    out_dir/sequences/NN/velodyne/000000.bin ...   float32 x y z intensity
    out_dir/sequences/NN/calib.txt                 Tr: (velodyne -> cam0)
    out_dir/sequences/NN/times.txt
    out_dir/sequences/NN/simulation.json           seed, world, sensor, change, format version
    out_dir/poses/NN.txt                           cam0 poses P, T_lidar = Tr^-1 P Tr
    out_dir/simulation.json                        the whole run

Session 0 is the reference; later sessions see long-term change of level
``change`` (parked cars, vegetation, construction) and their own moving cars
and pedestrians, sensor height, noise and dropout. Every scan has its own
random stream keyed by (seed, session, frame), so the bytes do not depend on
the number of workers.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import logging
import multiprocessing as mp
import signal
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from oreos import __version__
from oreos.storage.atomic import FORMAT_VERSION, atomic_write_json, atomic_write_text
from oreos.errors import ConfigError
from oreos.storage.outputs import check_output, output_dir
from oreos.sensors.file import sensor_record
from oreos.sensors.lookup import get_sensor
from oreos.sim.beams import LidarParams
from oreos.sim.lidar import cast_scan
from oreos.sim.parts import Parts, PartsBuilder
from oreos.sim.realism import Realism
from oreos.sim.scenes import SceneCache
from oreos.sim.session_changes import add_car
from oreos.sim.trajectory import (
    MOUNT_HEIGHT_M,
    TRAJECTORIES,
    LoopSpec,
    Trajectory,
    kitti00,
    loop,
    mulran_kaist03,
    road_attitude,
    route_of,
)
from oreos.sim.world import World, WorldConfig

log = logging.getLogger(__name__)

Progress = Callable[[int, int], None]


@dataclass
class SessionSpec:
    """Everything needed to render the scans of one session."""

    index: int
    trajectory: Trajectory
    params: LidarParams
    poses: np.ndarray
    """Sensor poses actually used (the trajectory with the session's sensor height)."""
    change: float
    seed: int
    traffic: float
    pedestrians: float


def make_trajectory(name: str, *, session: int = 0, route_seed: int = 0, loop_spec: LoopSpec | None = None,
                    poses_path: str | Path | None = None) -> Trajectory:
    if name == "kitti00":
        return kitti00(poses_path)
    if name == "mulran-kaist03":
        return mulran_kaist03(poses_path)
    if name == "loop":
        return loop(loop_spec, seed=route_seed, session=session)
    raise ConfigError(f"unknown trajectory {name!r}; choose one of: {', '.join(TRAJECTORIES)}")


def build_world(route_xyz: np.ndarray, seed: int, density: float | None = None, **kwargs) -> World:
    """The world of ``seed`` around a route; its object density is itself drawn from the seed unless given."""
    if density is None:
        density = float(np.random.default_rng([seed, 601]).uniform(0.7, 1.35))
    return World(route_xyz, WorldConfig(seed=seed, density=density, mount_height_m=MOUNT_HEIGHT_M, **kwargs))


def agents_near(world: World, T: np.ndarray, rng: np.random.Generator, n_cars: int, n_peds: int) -> Parts:
    """Moving cars on the road and pedestrians on the sidewalk near the sensor pose ``T``."""
    b = PartsBuilder()
    _, i0 = world.tree.query(T[:2, 3])
    M = len(world.route)
    for kind, count in (("car", n_cars), ("ped", n_peds)):
        for _ in range(count):
            along = rng.uniform(-45, 45)
            j = int(i0 + round(along))
            if not 0 <= j < M:
                continue
            p, t = world.route[j, :2], world.route_tangent[j]
            nrm = np.array([-t[1], t[0]])
            hw, sw = world.half_width[j], world.sidewalk[j]
            yaw = float(np.arctan2(t[1], t[0])) + (np.pi if rng.uniform() < 0.5 else 0.0)
            if kind == "car":
                if hw > 5.2 and rng.uniform() < 0.6:
                    lat = rng.choice([-1, 1]) * (hw - 2.9)
                elif abs(along) > 9:
                    lat = rng.normal(0, 0.3)
                else:
                    continue
                c = p + nrm * lat
                u = rng.uniform(size=4)
                if np.hypot(*(c - T[:2, 3])) < 6.5:
                    continue
                add_car(b, world.ground, c, yaw, u)
            else:
                if sw < 1.0:
                    continue
                c = p + nrm * rng.choice([-1, 1]) * (hw + sw * rng.uniform(0.3, 0.8))
                if np.hypot(*(c - T[:2, 3])) < 2.5:
                    continue
                z = float(world.ground_height(c.reshape(1, 2))[0])
                h = rng.uniform(1.55, 1.9)
                b.add("box", (c[0], c[1], z + 0.12), (0.45, 0.35, h), yaw + rng.normal(0, 0.5), "pedestrian",
                      rng.uniform(0.15, 0.4))
    return b.build()


def session_specs(world: World, trajectories: list[Trajectory], sensor: str, change: float, seed: int,
                  azimuth_samples: int | None = None, realism: Realism | None = None) -> list[SessionSpec]:
    realism = realism or Realism()
    base = LidarParams.from_sensor(sensor, azimuth_samples)
    if not realism.rig:
        base = replace(base, blocked_fov_deg=())
    r = np.random.default_rng([seed, 501])
    traffic, peds = float(r.uniform(0.5, 1.5)), float(r.uniform(0.5, 2.0))
    specs = []
    for s, traj in enumerate(trajectories):
        params = base.randomized(np.random.default_rng([seed, 401, s]), attitude=realism.attitude)
        poses = seat_on_road(world, traj.poses, params.mount_height_m)
        poses = mount_attitude(poses, params, np.random.default_rng([seed, 402, s]))
        specs.append(SessionSpec(s, traj, params, poses, change, seed, traffic, peds))
    return specs


def mount_attitude(poses: np.ndarray, params: LidarParams, rng: np.random.Generator) -> np.ndarray:
    """Poses of a sensor pitched and rolled on its vehicle (plus per-scan suspension noise).

    Angles are those the road plane shows in the scan: a sensor of ``mount_pitch_deg = p`` sees the
    ground's normal tilted by ``p`` towards +x (``atan2(n_x, n_z) = p``), and ``mount_roll_deg`` towards +y.
    """
    if not (params.mount_pitch_deg or params.mount_roll_deg or params.attitude_jitter_deg):
        return poses
    n = len(poses)
    pitch = np.radians(params.mount_pitch_deg + params.attitude_jitter_deg * rng.standard_normal(n))
    roll = np.radians(params.mount_roll_deg + params.attitude_jitter_deg * rng.standard_normal(n))
    out = poses.copy()
    for i in range(n):
        cp, sp, cr, sr = np.cos(-pitch[i]), np.sin(-pitch[i]), np.cos(roll[i]), np.sin(roll[i])
        Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
        Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
        out[i, :3, :3] = poses[i, :3, :3] @ Ry @ Rx
    return out


def seat_on_road(world: World, poses: np.ndarray, mount_height_m: float) -> np.ndarray:
    """Poses with x, y and yaw kept, height, pitch and roll taken from the simulated road.

    The sensor sits ``mount_height_m`` above the road and the car pitches and
    rolls with it (KITTI's ground-truth heights disagree between passes by up
    to ~1 m and the world has one ground, so its own attitude would tilt the
    scan against the simulated road).
    """
    out = poses.copy()
    xy = poses[:, :2, 3]
    yaw = np.arctan2(poses[:, 1, 0], poses[:, 0, 0])
    out[:, :3, :3] = road_attitude(world.ground_height, xy, yaw, half_base_m=1.5)
    out[:, 2, 3] = world.ground_height(xy) + mount_height_m
    return out


class SessionRenderer:
    """Renders scans of sessions of one world; keeps one scene cache per session."""

    def __init__(self, world: World, specs: list[SessionSpec]) -> None:
        self.world = world
        self.specs = specs
        self._caches: dict[int, SceneCache] = {}
        self._foliage: dict[int, float] = {}

    def cache(self, s: int) -> SceneCache:
        c = self._caches.get(s)
        if c is None:
            spec = self.specs[s]
            parts = Parts.concat([self.world.static, self.world.session_parts(s, spec.change)])
            c = SceneCache(self.world, parts, spec.params.max_range_m)
            self._caches = {s: c}  # one session at a time: bounded memory
            self._foliage[s] = self.world.vegetation(s, spec.change)[1]
        return c

    def render(self, s: int, i: int) -> np.ndarray:
        spec = self.specs[s]
        cache = self.cache(s)
        rng = np.random.default_rng([spec.seed, 301, s, i])
        mult = 0.5 + (spec.change if s > 0 else 0.0)
        agents = agents_near(self.world, spec.poses[i], rng, int(rng.poisson(spec.traffic * mult * 2)),
                             int(rng.poisson(spec.pedestrians * mult * 2)))
        return cast_scan(cache, spec.poses[i], spec.params, rng, agents=agents, foliage_pass=self._foliage[s])


_RENDERER: SessionRenderer | None = None
_PR_SET_PDEATHSIG = 1


def _work(task: tuple[int, list[int], str]) -> int:
    from oreos.io.writers import write_kitti_bin

    s, frames, folder = task
    assert _RENDERER is not None
    for i in frames:
        write_kitti_bin(Path(folder) / f"{i:06d}.bin", _RENDERER.render(s, i))
    return len(frames)


def _worker_init() -> None:
    """Pool workers leave Ctrl-C to the parent (which terminates them) and die with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def simulate(out_dir: str | Path, trajectory: str = "kitti00", sessions: int = 2, sensor: str = "hdl64",
             every: int = 5, seed: int = 0, change: float = 0.3, workers: int = 2,
             progress: Progress | None = None, *, route_seed: int | None = None,
             loop_spec: LoopSpec | None = None, poses_path: str | Path | None = None,
             max_frames: int | None = None, azimuth_samples: int | None = None,
             density: float | None = None, force: bool = False, realism: Realism | None = None,
             records: dict[str, Any] | None = None) -> list[Path]:
    """Simulate ``sessions`` drives through the world of ``seed``; returns the sequence folders.

    ``trajectory`` is ``"kitti00"`` (the real KITTI 00 poses, from
    ``poses_path`` or ``../shared/data/kitti/poses/00.txt``) or ``"loop"`` (a
    procedural loop of ``loop_spec`` whose shape is drawn from ``route_seed``,
    default ``seed``). Every ``every``-th pose is rendered; ``max_frames`` cuts
    each session short (tests). ``progress(done, total)`` is called as scans
    are written. ``azimuth_samples`` overrides the sensor's (tests: fewer rays).
    ``realism``: the realism effects (:class:`oreos.sim.realism.Realism`, default all).
    ``records``: JSON files (plain name: content) written into the root with it,
    so they are the root's own (the benchmark's ``benchmark_world.json``).

    The root appears whole or not at all and replaces an earlier simulated
    root entirely; a root oreos did not make (a real dataset) is refused,
    see :mod:`oreos.storage.outputs` (``force``: replace another kind of oreos output).
    """
    if sessions < 1:
        raise ConfigError(f"--sessions must be >= 1, got {sessions}")
    if not 0.0 <= change <= 1.0:
        raise ConfigError(f"--change must be in [0, 1], got {change}")
    LidarParams.from_sensor(sensor)  # SensorError unless a preset or sensor file with a beam pattern
    if trajectory not in TRAJECTORIES:
        raise ConfigError(f"--trajectory {trajectory!r} unknown; choose one of: {', '.join(TRAJECTORIES)}")
    if every < 1:
        raise ConfigError(f"--every must be >= 1, got {every}")
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    if max_frames is not None and max_frames < 1:
        raise ConfigError(f"max_frames must be >= 1, got {max_frames}")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir}: exists and is not a folder")
    check_output(out_dir, "sim", force=force, inputs=[poses_path])  # before the world is built
    rseed = seed if route_seed is None else route_seed
    trajs = []
    for s in range(sessions):
        full = make_trajectory(trajectory, session=s, route_seed=rseed, loop_spec=loop_spec, poses_path=poses_path)
        if s == 0:
            route = route_of(full)
        t = full.subsample(every)
        if max_frames is not None and len(t) > max_frames:
            t = Trajectory(t.name, t.poses[:max_frames], t.times_s[:max_frames], t.source_frames[:max_frames],
                           t.Tr, t.info, t.route_xyz)
        trajs.append(t)
    realism = realism or Realism()
    world = build_world(route, seed, density, **realism.world_kwargs())
    specs = session_specs(world, trajs, sensor, change, seed, azimuth_samples, realism=realism)
    global _RENDERER
    _RENDERER = SessionRenderer(world, specs)
    total = sum(len(t) for t in trajs)
    if progress:
        progress(0, total)
    names = [f"{spec.index:02d}" for spec in specs]
    try:
        with output_dir(out_dir, "sim", force=force, inputs=[poses_path]) as root:
            with _pool(workers) as pool:  # stopped before the temp root is removed on Ctrl-C or an error
                _write_sessions(root, world, specs, trajectory, every, workers, pool, progress, total)
            atomic_write_json(root / "simulation.json", {
                "format_version": FORMAT_VERSION, "oreos_version": __version__, "kind": "oreos-sim",
                "seed": seed, "route_seed": rseed, "trajectory": trajectory, "sessions": sessions,
                "sensor": sensor, "sensor_definition": sensor_record(get_sensor(sensor)),  # datasets open it as theirs
                "every": every, "change": change, "world": world.summary(),
                "sequences": names, "frames": [len(s.poses) for s in specs], "realism": realism.as_dict(),
            })
            for name, record in (records or {}).items():
                atomic_write_json(root / Path(name).name, record)
    finally:
        _RENDERER = None
    return [out_dir / "sequences" / n for n in names]


@contextlib.contextmanager
def _pool(workers: int) -> Iterator[Any]:
    """A fork pool of ``workers`` renderers (None for one), terminated at once when the block ends."""
    if workers < 2 or "fork" not in mp.get_all_start_methods():
        yield None
        return
    pool = mp.get_context("fork").Pool(workers, initializer=_worker_init)
    try:
        yield pool
    finally:
        pool.terminate()  # every task is done after a normal end; at once on Ctrl-C or an error
        pool.join()


def _write_sessions(root: Path, world: World, specs: list[SessionSpec], trajectory: str, every: int, workers: int,
                    pool: Any, progress: Progress | None, total: int) -> None:
    """Render and write every session into the (temp) root folder."""
    from oreos.datasets.kitti import write_kitti_poses_text

    done = 0
    for spec in specs:
        name = f"{spec.index:02d}"
        seq = root / "sequences" / name
        vel = seq / "velodyne"
        vel.mkdir(parents=True)
        n = len(spec.poses)
        chunk = max(1, min(25, n // (4 * workers) + 1))
        tasks = [(spec.index, list(range(a, min(a + chunk, n))), str(vel)) for a in range(0, n, chunk)]
        results = pool.imap(_work, tasks) if pool is not None else map(_work, tasks)
        for k in results:
            done += k
            if progress:
                progress(done, total)
        Tr = spec.trajectory.Tr
        atomic_write_text(seq / "calib.txt", "Tr: " + " ".join(f"{v:.12e}" for v in Tr[:3, :].ravel()) + "\n")
        atomic_write_text(seq / "times.txt", "".join(f"{v:.6e}\n" for v in spec.trajectory.times_s))
        atomic_write_json(seq / "simulation.json", _session_info(world, spec, trajectory, every))
        atomic_write_text(root / "poses" / f"{name}.txt", write_kitti_poses_text(spec.poses, spec.trajectory.Tr))


def _session_info(world: World, spec: SessionSpec, trajectory: str, every: int) -> dict:
    return {
        "format_version": FORMAT_VERSION, "oreos_version": __version__, "kind": "oreos-sim-session",
        "seed": spec.seed, "session": spec.index, "change": spec.change, "trajectory": trajectory,
        "every": every, "frames": len(spec.poses),
        "source_frames": [int(v) for v in spec.trajectory.source_frames],
        "sensor": asdict(spec.params) | {"elevations_deg": list(spec.params.elevations_deg)},
        "world": world.summary(), "traffic_cars_per_scan": spec.traffic,
        "pedestrians_per_scan": spec.pedestrians,
        "vegetation": dict(zip(("growth", "foliage_pass_through"), world.vegetation(spec.index, spec.change))),
        "trajectory_info": {k: v for k, v in spec.trajectory.info.items() if not isinstance(v, list)},
    }
