"""3-DoF global localization of one scan in a place map.

Pipeline of :meth:`Localizer.localize` (each stage timed, ``timings_ms``):

1. ``project``: check the scan (points, NaN, count, does it fit the map's
   sensor: :mod:`oreos.localization.scan_checks`, in the map's sensor's own
   image), the model's input made by the model's projection
   (:attr:`~oreos.map.place_map.PlaceMap.input_sensor`), normalisation.
2. ``describe``: the model's ``(v, w)`` of the scan.
3. ``search``: the ``rerank`` nearest map places by ``v``; with a yaw-equivariant
   ``w`` (``oreos-eq``) they are re-ranked by the peak circular correlation of
   ``w`` (:mod:`oreos.localization.retrieval`; from the spectra the map stores,
   :mod:`oreos.localization.rerank_stored`) and the first ``k`` are kept, else the
   ``k`` nearest by ``v``.
4. ``yaw``: the model's yaw of the query in each candidate's frame
   (``estimate_yaw``; convention of :mod:`oreos.sensors.projection`).
5. ``icp``: the query is downsampled once; then for each yaw hypothesis
   (the estimate, then the estimate + each of ``yaw_offsets_deg``, default
   +180 deg, the typical failure of a yaw head, then -10 and +10 deg) and
   each candidate, VGICP from ``(0, 0, yaw)`` in the candidate's frame. The
   first alignment whose fitness reaches ``sure_fitness`` ends the search, one
   reaching ``accept_fitness`` ends it after its round of candidates (the best
   wins); otherwise the best fitness over all tries wins. The tries are budgeted
   (``max_icp_tries``; a candidate whose yaw the re-ranking is sure of gets
   no extra hypotheses, ``confident_yaw``; one far behind the best aligned
   similarity is not tried, ``max_similarity_gap``), so a hopeless query
   ends in a bounded time, as a failure. A map place's cloud is read from
   disk and prepared (covariances, read from the map where it stores them
   (layout 4, :mod:`oreos.map.normals`), voxel map, kd-tree) on its first use, the
   first candidate's in a helper thread while the yaw and the query's cloud
   are computed, and kept in a cache bounded in megabytes (``cache_mb``).

The result is a success when the best fitness (share of query points within
``inlier_distance_m`` of the map place's cloud) reaches ``min_fitness``, ICP
did not wander more than ``max_correction_m`` from the candidate, the pose
is finite, does not slide (``max_slide_ratio``) and no alignment at a pose
far from it fits nearly as well (``min_distinctness``, the ambiguity check
of :mod:`oreos.localization.verification`; after a sure fit, ``rival_tries`` more ICP
tries to find out, on far candidates that look like the accepted one, ``rival_max_gap``); otherwise ``success=False`` with the reason, no pose,
and ICP's best alignment only under ``best_guess``. Bad scans (empty, too few points,
only NaN, another sensor than the map's) and unreadable files give
``success=False`` with a reason and never a pose (result types:
:mod:`oreos.localization.result`).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections import OrderedDict
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from oreos.errors import MapError, OreosError
from oreos.geometry import rot_z, wrap_deg, yaw_deg_of
from oreos.localization.result import STATUSES, BestGuess, Candidate, LocalizationResult  # noqa: F401 (re-exported)
from oreos.localization.config import LocalizerConfig
from oreos.map.folder import check_model_matches
from oreos.map.describe import reference_fit
from oreos.map.place_map import PlaceMap, describe_images, scan_to_input
from oreos.models import inference
from oreos.models.loading import load_map_model, load_model  # noqa: F401 (re-exported)
from oreos.localization.rerank_stored import rerank_spectra
from oreos.localization.retrieval import can_rerank, rerank
from oreos.registration import (
    PreparedTarget,
    RegistrationConfig,
    long_lived_allocations,
    prepare_source,
    prepare_target,
    register,
    slide_ratio,
)
from oreos.localization.scan_checks import CheckedScan, check_image_fit, check_scan  # noqa: F401 (re-exported)
from oreos.sensors.lookup import get_sensor
from oreos.sensors.presets import SensorPreset
from oreos.sensors.projection import project
from oreos.localization.verification import Alignment, ambiguity_reason, judge_alignment, strongest_rival

if TYPE_CHECKING:
    from oreos.models.base import DescriptorModel

log = logging.getLogger(__name__)

STAGES: tuple[str, ...] = ("project", "describe", "search", "yaw", "icp", "total")
UNREADABLE_PREFIX = "cannot read scan: "
"""How the reason of an unreadable file starts (then the reader's message, which names the file)."""


class _Timer:
    """Wall time per stage (``ms``) and the process's CPU time per stage (``cpu_ms``, all threads)."""

    def __init__(self) -> None:
        self.t0 = self.last = time.perf_counter()
        self.c0 = self.clast = time.process_time()
        self.ms: dict[str, float] = {s: 0.0 for s in STAGES}
        self.cpu_ms: dict[str, float] = {s: 0.0 for s in STAGES}

    def lap(self, stage: str) -> None:
        now, cnow = time.perf_counter(), time.process_time()
        self.ms[stage] += 1e3 * (now - self.last)
        self.cpu_ms[stage] += 1e3 * (cnow - self.clast)
        self.last, self.clast = now, cnow

    def done(self) -> dict[str, float]:
        self.ms["total"] = 1e3 * (time.perf_counter() - self.t0)
        self.cpu_ms["total"] = 1e3 * (time.process_time() - self.c0)
        return self.ms


def _pose_fields(T_world: np.ndarray) -> dict[str, Any]:
    return {"x_m": float(T_world[0, 3]), "y_m": float(T_world[1, 3]), "yaw_deg": yaw_deg_of(T_world),
            "T_world_scan": T_world}


class Localizer:
    """Localize scans in a :class:`~oreos.map.place_map.PlaceMap` with a model.

    ``Localizer.load(map_dir)`` reads the map and the model it was built with
    (shipped weights, or the weights file the map names); pass ``model=`` to
    use a model in memory (it must be the map's model). ``sensor``: the
    queries' LiDAR when it is not the map's (``oreos localize --sensor``): they
    are checked against it, and the model reads them through the map's input
    projection as it read the map's scans.
    """

    def __init__(self, place_map: PlaceMap, model: DescriptorModel, config: LocalizerConfig | None = None,
                 sensor: SensorPreset | None = None) -> None:
        from oreos.map.place_map import check_model_sensor, model_identity, same_model

        self.map = place_map
        self.model = model.eval()
        self.config = config or LocalizerConfig()
        if not same_model(place_map.model, model_identity(model)):
            raise MapError(
                f"the map was built with {place_map.model.get('arch')!r} weights "
                f"{str(place_map.model.get('weights_sha256'))[:18]}..., not with the given model"
            )
        check_model_sensor(model, place_map.input_sensor)
        if sensor is None and self.config.sensor is not None:
            sensor = get_sensor(self.config.sensor)
        self.sensor = place_map.sensor if sensor is None else sensor
        """The queries' sensor, against which they are checked (the map's unless given)."""
        self._own_image = place_map.input_sensor == self.sensor  # one projection serves the checks and the model
        # how the map's own scans fit its sensor (maps built before: its own); queries of another sensor: no reference
        self._reference = reference_fit(place_map.info if self.sensor == place_map.sensor else {})
        self._targets: OrderedDict[int, PreparedTarget] = OrderedDict()
        self._target_bytes = 0
        self._index = place_map.index(self.config.index)
        self._rerank = self.config.rerank > 1 and can_rerank(model)
        if self._rerank and place_map.w_rfft is None and place_map.path is not None:
            log.info("%s: the map stores no spectra of w (made before layout 3): re-ranking computes them for "
                     "every query; `oreos map index %s` or a rebuild adds them", place_map.path, place_map.path)
        t0 = time.perf_counter()
        for i in range(min(len(place_map), self.config.preload, self.config.cache_size)):
            self._target(i)
            if self._target_bytes >= self.config.cache_mb * 1e6:
                break
        self.prepare_s = time.perf_counter() - t0

    @property
    def cache_bytes(self) -> int:
        """Estimated bytes of the prepared places held now (at most ``cache_mb`` MB, or one place)."""
        return sum(t.nbytes for t in self._targets.values())

    # ---------------------------------------------------------------- construction
    @classmethod
    def load(cls, map_dir: str | Path, model: DescriptorModel | None = None, config: LocalizerConfig | None = None,
             *, weights: str | Path | None = None, runtime: str | None = None,
             sensor: str | SensorPreset | None = None) -> Localizer:
        """Read ``map_dir`` and its model; ``weights`` overrides where the model comes from. The model runs in
        the torch-free ONNX runtime where its weights have a checked export (the shipped models), else in
        torch; ``runtime`` (default ``$OREOS_RUNTIME``, else ``auto``) forces ``onnx`` or ``torch``
        (:func:`oreos.models.loading.load_inference_model`). ``sensor`` (a preset, a sensor file): the
        queries' LiDAR, if not the map's."""
        manifest = PlaceMap.read_manifest(map_dir)
        if model is None:
            model = load_map_model(manifest, map_dir, weights, runtime)
        check_model_matches(manifest, model, map_dir)
        return cls(PlaceMap.load(map_dir), model, config, sensor=None if sensor is None else get_sensor(sensor))

    def _target(self, i: int, pending: dict[int, Any] | None = None) -> PreparedTarget:
        """Place ``i`` prepared for registration: from the cache, else read from the map and prepared (or
        taken from ``pending``, preparations started ahead); the least recently used places are dropped
        while the cache holds more than ``cache_mb`` (or ``cache_size`` places), the newest always kept."""
        t = self._targets.get(i)
        if t is not None:
            self._targets.move_to_end(i)
            return t
        future = (pending or {}).pop(i, None) or self._start_preparing(i)
        t = future.result()
        self._targets[i] = t
        # counted from the dict itself (about 100 entries, microseconds against the milliseconds of a
        # preparation): a with_config() copy shares the dict, a service worker gets a copy of it
        self._target_bytes = sum(x.nbytes for x in self._targets.values())
        limit = self.config.cache_mb * 1e6
        while len(self._targets) > 1 and (self._target_bytes > limit or len(self._targets) > self.config.cache_size):
            _, old = self._targets.popitem(last=False)
            self._target_bytes -= old.nbytes
        return t

    def _start_preparing(self, i: int) -> Any:
        """A future of place ``i`` prepared (its cloud and the covariances the map stores of it read here: a
        damaged map file raises here)."""
        cfg = self.config.registration
        return _preparer().submit(_prepare_long_lived, self.map.cloud(i), cfg, self.map.normals(i, cfg.num_neighbors))

    # ---------------------------------------------------------------- localization
    def localize(self, points: np.ndarray, k: int | None = None) -> LocalizationResult:
        """Pose of one scan (``(N, 3|4)`` points in its sensor frame) in the map's world frame. The first call's
        ``timings_ms`` include first-call costs (network, FFT, index) unless :meth:`warm_up` ran before."""
        cfg = self.config
        k = max(1, min(int(k or cfg.k), len(self.map)))
        timer = _Timer()
        sensor = self.sensor
        self.map.check_files()  # a map file truncated or rewritten since the load: MapError, not garbage

        ref = self._reference
        checked = check_scan(points, sensor, cfg, ref.outside_fov)
        pts, notes = checked.points, checked.notes
        if pts is None:
            timer.lap("project")
            return LocalizationResult(False, checked.reason, status=checked.status, notes=notes,
                                      timings_ms=timer.done(), cpu_ms=timer.cpu_ms)
        image = scan_to_input(pts, self.map.input_sensor, float(self.model.config.max_range_m))
        misfit = check_image_fit(image if self._own_image else project(pts, sensor), sensor, ref.fill, cfg,
                                 ref.row_share, ref.col_share)
        if misfit:
            timer.lap("project")
            return LocalizationResult(False, misfit, status="other_sensor", notes=notes,
                                      timings_ms=timer.done(), cpu_ms=timer.cpu_ms)
        timer.lap("project")

        v, w = describe_images(self.model, image[None])
        timer.lap("describe")

        ranked = None
        if self._rerank:
            pool, _ = self._index.search(v[0], max(k, min(cfg.rerank, len(self.map))))
            spectra = self.map.spectra_of(pool)  # stored with the map (layout 3): the map side's FFTs done
            ranked = (rerank(self.model, w[0], pool, self.map.w_places) if spectra is None
                      else rerank_spectra(self.model, w[0], pool, spectra))
            keep = ranked.similarity[:k] >= ranked.similarity[0] - cfg.max_similarity_gap
            keep[0] = True
            idx, dist = ranked.indices[:k][keep], ranked.distances[:k][keep]
        else:
            idx, dist = self._index.search(v[0], k)
        timer.lap("search")
        first = int(idx[0])  # the likeliest candidate: prepared in a helper thread during the next two stages
        pending = {} if first in self._targets or not cfg.prefetch else {first: self._start_preparing(first)}

        if ranked is not None:  # the re-ranking's correlation curves already hold the yaw
            deltas, confs = inference.yaw_from_correlation(self.model, ranked.correlation[:k][keep])
        else:  # the map's w is float16
            deltas, confs = inference.estimate_yaw(self.model, w[0], self.map.w_of(idx).astype(np.float32))
        fids = np.asarray(self.map.frame_ids[np.asarray(idx, dtype=np.int64)])
        cands = [Candidate(int(i), int(f), float(d), float(wrap_deg(float(dl))), float(c))
                 for i, f, d, dl, c in zip(idx, fids, dist, deltas, confs)]
        timer.lap("yaw")

        source = prepare_source(pts, cfg.registration)
        best: tuple[Any, Candidate, float] | None = None
        aligned: list[Alignment] = []  # every try, in the world frame (the ambiguity check's rivals)
        tries = best_i = 0
        hyps = [self._hypotheses(c.yaw_delta_deg)[:2 if c.yaw_confidence >= cfg.confident_yaw else None]
                for c in cands]
        no_yaw = any(not math.isfinite(c.yaw_delta_deg) for c in cands)
        budget = cfg.max_icp_tries_without_yaw if no_yaw else cfg.max_icp_tries
        done = accepted = False
        for h in range(max(len(x) for x in hyps)):
            for cand, cand_hyps in zip(cands, hyps):
                if h >= len(cand_hyps) or tries >= budget:
                    continue
                yaw0 = cand_hyps[h]
                res = register(self._target(cand.index, pending), source, rot_z(yaw0), cfg.registration)
                tries += 1
                aligned.append(self._aligned(cand.index, res))
                if not math.isfinite(cand.fitness) or res.fitness > cand.fitness:
                    cand.fitness = res.fitness
                if best is None or res.fitness > best[0].fitness:
                    best, best_i = (res, cand, yaw0), len(aligned) - 1
                if res.fitness >= cfg.sure_fitness:
                    done = True
                    break
                accepted = accepted or res.fitness >= cfg.accept_fitness
            if done or accepted:
                break
        timer.lap("icp")
        assert best is not None
        res, cand, yaw0 = best
        T_place = np.asarray(self.map.poses[cand.index], dtype=np.float64)
        T_world = aligned[best_i].T_world
        correction = float(np.hypot(*res.T_target_source[:2, 3]))
        slide = None
        if res.fitness >= cfg.min_fitness and cfg.max_slide_ratio > 0:
            fit_pts = source.points if source.fitness_points is None else source.fitness_points
            slide = slide_ratio(self._target(cand.index, pending), fit_pts, res.T_target_source, cfg.slide_m,
                                inlier_distance_m=cfg.registration.inlier_distance_m)
        reason = judge_alignment(res.fitness, correction, T_world, cand.index, tries, cfg, slide)
        if not reason and cfg.min_distinctness > 0:
            reason, extra = self._ambiguity(aligned, best_i, cands, source, pending)
            tries += extra
            timer.lap("icp")
        ok = not reason
        yaw_estimate = float(wrap_deg(yaw_deg_of(T_place) + cand.yaw_delta_deg))
        pose = _pose_fields(T_world)
        # a failure answers with no pose; its best alignment (if finite) is a diagnostic of its own
        guess = None if ok or not np.isfinite(T_world).all() else BestGuess(
            **pose, candidate=cand.index, candidate_frame_id=cand.frame_id, yaw_estimate_deg=yaw_estimate,
            fitness=res.fitness)
        return LocalizationResult(
            success=ok, reason=reason or "ok", status="ok" if ok else "not_verified", **(pose if ok else {}),
            best_guess=guess, candidate=cand.index, candidate_frame_id=cand.frame_id, yaw_estimate_deg=yaw_estimate,
            yaw_delta_deg=cand.yaw_delta_deg, yaw_confidence=cand.yaw_confidence, yaw_hypothesis_deg=yaw0,
            fitness=res.fitness, rmse_m=res.rmse_m, icp_iterations=res.iterations, icp_converged=res.converged,
            icp_tries=tries, candidates=cands, notes=notes, timings_ms=timer.done(), cpu_ms=timer.cpu_ms,
        )

    def warm_up(self) -> float:
        """Pay the first-call costs of every stage once, on a made-up scan (a ring of points 10 m around the
        sensor): the network's first call (ONNX Runtime or torch), the FFTs, the index search, the projection, a
        registration, by the calls :meth:`localize` makes. The next :meth:`localize` then times the localization
        alone (``oreos localize`` reports this as ``startup_ms``). No map place is prepared or cached: a place's
        cloud is still prepared on its first use. Returns ms."""
        t0 = time.perf_counter()
        az = np.linspace(-np.pi, np.pi, 4096, endpoint=False)
        pts = np.stack([10 * np.cos(az), 10 * np.sin(az), np.zeros_like(az), np.zeros_like(az)], 1).astype(np.float32)
        image = scan_to_input(pts, self.map.input_sensor, float(self.model.config.max_range_m))
        v, w = describe_images(self.model, image[None])
        if self._rerank:
            pool, _ = self._index.search(v[0], min(self.config.rerank, len(self.map)))
            spectra = self.map.spectra_of(pool)
            ranked = (rerank(self.model, w[0], pool, self.map.w_places) if spectra is None
                      else rerank_spectra(self.model, w[0], pool, spectra))
            inference.yaw_from_correlation(self.model, ranked.correlation[:1])
        else:
            idx, _ = self._index.search(v[0], 1)
            inference.estimate_yaw(self.model, w[0], self.map.w_of(idx).astype(np.float32))
        cfg = self.config.registration
        register(prepare_target(pts[:, :3], cfg), prepare_source(pts, cfg), np.eye(4), cfg)
        return 1e3 * (time.perf_counter() - t0)

    def _aligned(self, place: int, res: Any) -> Alignment:
        return Alignment(place, res.fitness, np.asarray(self.map.poses[place], dtype=np.float64) @ res.T_target_source)

    def _ambiguity(self, aligned: list[Alignment], best_i: int, cands: list[Candidate], source: Any,
                   pending: dict[int, Any]) -> tuple[str, int]:
        """Why the accepted alignment ``aligned[best_i]`` is ambiguous (``""``: it is not) and the extra ICP
        tries made to tell: first each untried candidate whose place lies more than ``rival_m`` from the
        accepted pose and whose descriptor distance is within ``rival_max_gap`` of the accepted candidate's
        (a look-alike place, or the same place mapped twice), at its yaw estimate (at most ``rival_tries``)."""
        cfg, best = self.config, aligned[best_i]
        accepted = min((c.descriptor_distance for c in cands if c.index == best.place), default=-math.inf)
        far = [c for c in cands if not math.isfinite(c.fitness)
               and c.descriptor_distance - accepted <= cfg.rival_max_gap
               and np.hypot(*(np.asarray(self.map.poses[c.index])[:2, 3] - best.T_world[:2, 3])) > cfg.rival_m]
        far = far[:cfg.rival_tries]
        for cand in far:
            yaw0 = self._hypotheses(cand.yaw_delta_deg)[0]
            res = register(self._target(cand.index, pending), source, rot_z(yaw0), cfg.registration)
            cand.fitness = res.fitness
            aligned.append(self._aligned(cand.index, res))
        extra = len(far)
        rival = strongest_rival(best, aligned, cfg.rival_m)
        if rival is not None:
            log.debug("ambiguity check: place %d fits %.3f, rival place %d %.3f at %.1f m (%d extra tries)",
                      best.place, best.fitness, rival.place, rival.fitness, best.distance_m(rival), extra)
        return ambiguity_reason(best, rival, cfg.min_distinctness), extra

    def _hypotheses(self, delta_deg: float) -> list[float]:
        """Initial yaws to try on one candidate, in order: the estimate, then the offsets.

        A model without a yaw estimate (NaN, e.g. LocNet) gets 12 guesses 30 deg apart.
        """
        if not math.isfinite(delta_deg):
            return [float(wrap_deg(30.0 * i)) for i in range(12)]
        return [float(wrap_deg(delta_deg + off)) for off in (0.0, *self.config.yaw_offsets_deg)]

    def localize_file(self, path: str | Path, k: int | None = None) -> LocalizationResult:
        """Read a scan file and localize it; an unreadable file is a failed result, not an exception."""
        from oreos.io.readers import read_scan

        t0 = time.perf_counter()
        try:
            points = read_scan(path, min_points=1)
        except (OreosError, OSError) as exc:  # OSError: a permission or I/O error the reader did not name
            why = str(exc) if isinstance(exc, OreosError) else f"{path}: {exc.strerror or type(exc).__name__}"
            return LocalizationResult(False, UNREADABLE_PREFIX + why, status="unreadable",
                                      timings_ms={"total": 1e3 * (time.perf_counter() - t0)})
        return self.localize(points, k)

    def with_config(self, **changes: Any) -> Localizer:
        """A copy sharing map, model and prepared places, with some config fields changed."""
        new = object.__new__(Localizer)
        new.__dict__.update(self.__dict__)
        new.config = replace(self.config, **changes)
        return new


_PREPARER: list[Any] = []


def _preparer() -> Any:
    """The threads that prepare map places. A prepared place lives in the cache and dies in any order; made in
    these threads, its many small allocations come from their own glibc arenas, not from the heap the
    network and the query use, so evicted places leave reusable holes instead of fragmenting it (the
    1,000-place simulated map, 200 MB cache, 300 queries: RssAnon 354 MB, 473 MB when the main thread
    prepared them; 153 MB at start-up)."""
    if not _PREPARER:
        from concurrent.futures import ThreadPoolExecutor

        _PREPARER.append(ThreadPoolExecutor(max_workers=2, thread_name_prefix="oreos-prepare"))
    return _PREPARER[0]


os.register_at_fork(after_in_child=_PREPARER.clear)  # a forked child has none of its parent's threads


def _prepare_long_lived(cloud: np.ndarray, config: RegistrationConfig, normals: np.ndarray | None) -> PreparedTarget:
    with long_lived_allocations():  # its large blocks mmapped: given back when it is evicted
        return prepare_target(cloud, config, downsampled=True, normals=normals)
