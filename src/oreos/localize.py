"""3-DoF global localization of one scan in a place map.

Pipeline of :meth:`Localizer.localize` (each stage timed, ``timings_ms``):

1. ``project``: check the scan (points, NaN, count, does it fit the map's
   sensor), spherical projection, normalisation.
2. ``describe``: the model's ``(v, w)`` of the scan.
3. ``search``: the ``rerank`` nearest map places by ``v``; with a yaw-equivariant
   ``w`` (``oreos-eq``) they are re-ranked by the peak circular correlation of
   ``w`` (:mod:`oreos.retrieval`) and the first ``k`` are kept, else the
   ``k`` nearest by ``v``.
4. ``yaw``: the model's yaw of the query in each candidate's frame
   (``estimate_yaw``; convention of :mod:`oreos.projection`).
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
   disk and prepared (covariances, voxel map, kd-tree) on its first use, the
   first candidate's in a helper thread while the yaw and the query's cloud
   are computed, and kept in a cache bounded in megabytes (``cache_mb``).

The result is a success when the best fitness (share of query points within
``inlier_distance_m`` of the map place's cloud) reaches ``min_fitness``, ICP
did not wander more than ``max_correction_m`` from the candidate, the pose
is finite, does not slide (``max_slide_ratio``) and no alignment at a pose
far from it fits nearly as well (``min_distinctness``, the ambiguity check
of :mod:`oreos.verification`; after a sure fit, ``rival_tries`` more ICP
tries to find out); otherwise ``success=False`` with the reason, no pose,
and ICP's best alignment only under ``best_guess``. Bad scans (empty, too few points,
only NaN, another sensor than the map's) and unreadable files give
``success=False`` with a reason and never a pose (result types:
:mod:`oreos.localization_result`).
"""

from __future__ import annotations

import logging
import math
import os
import time
from collections import OrderedDict
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from oreos.errors import MapError, OreosError
from oreos.geometry import rot_z, wrap_deg, yaw_deg_of
from oreos.localization_result import STATUSES, BestGuess, Candidate, LocalizationResult  # noqa: F401 (re-exported)
from oreos.mapping import PlaceMap, check_model_matches, describe_images, scan_to_input
from oreos.models.base import DescriptorModel
from oreos.retrieval import can_rerank, rerank
from oreos.registration import (
    PreparedTarget,
    RegistrationConfig,
    long_lived_allocations,
    prepare_source,
    prepare_target,
    register,
    slide_ratio,
)
from oreos.scan_checks import CheckedScan, check_image_fit, check_scan  # noqa: F401 (re-exported)
from oreos.verification import Alignment, ambiguity_reason, judge_alignment, strongest_rival

log = logging.getLogger(__name__)

STAGES: tuple[str, ...] = ("project", "describe", "search", "yaw", "icp", "total")
UNREADABLE_PREFIX = "cannot read scan: "
"""How the reason of an unreadable file starts (then the reader's message, which names the file)."""


@dataclass(frozen=True)
class LocalizerConfig:
    """Knobs of the localizer (defaults tuned on simulated and KITTI HDL-64E scans)."""

    k: int = 5
    """Candidates retrieved and verified by registration (demo, shipped oreos-eq: k=3 localized 82.5%,
    k=5 91.2% of the queries, no wrong pose either way; the first verified candidate ends the search)."""
    yaw_offsets_deg: tuple[float, ...] = (180.0, -10.0, 10.0)
    """Extra yaw hypotheses (added to the estimate), tried in this order when no candidate reaches
    ``accept_fitness``: the reverse direction (the typical failure of a yaw head), then +-10 deg
    (VGICP converges from about +-8 deg on simulated scans, +-15 deg on the KITTI 08 pair)."""
    min_fitness: float = 0.55
    """Best fitness below this: ``success=False``. Measured on simulated HDL-64E pairs: a wrong place
    reaches at most 0.27, a right one 0.57-0.91 (median 0.72); KITTI 08 720/1500: 0.81 right, <= 0.20 wrong.
    Damaged queries of the benchmark's change world (60 each, clean / crop30 / sector90 / rings_half):
    right 0.68-0.97, wrong up to 0.50 (a scan cropped at 30 m: 0.43-0.48), which 0.4 let through as
    successes (5 wrong poses in 100 cropped queries, ``docs/results.md`` before this change)."""
    accept_fitness: float = 0.55
    """A try reaching this fitness ends the search after its round (every candidate's try of the same hypothesis;
    the best fitness wins); one reaching ``sure_fitness`` ends it at once."""
    sure_fitness: float = 0.7
    """A try reaching this fitness ends the search at once. Below it a first fit is not trusted alone: on a
    simulated street of repeated houses (c1f9049) a query turned by 77 deg fitted a place 6 m away at 0.66, 0.53 m
    off, and was reported a success; the next candidate fitted 0.88, 0 m off. Right alignments of real scans here
    fit 0.75-0.89 (KITTI 08, MulRan, the HDL-32E pair: docs/cross_sensor.md), simulated ones 0.57-0.91. On the
    quick benchmark's change and dense worlds (150 queries x clean / sector90 / rings_half / crop30 each,
    ``benchmarks/sure_fitness.py``) 0.7 and 0.55 gave the same successes, no wrong one, and 1.00-1.45 ICP tries
    a query on average (0.01 more at most)."""
    max_correction_m: float = 20.0
    """ICP moving the query farther than this from the candidate place: ``success=False``. (In the
    demo, a correct alignment 10.3 m from its candidate, fitness 0.77, 4 mm error, was rejected at 10 m.)"""
    min_points: int = 1000
    """Fewer valid points than this: a tiny scan, ``success=False``."""
    max_outside_fov: float = 0.10
    """More than this share of points outside the sensor's vertical field of view (+-3 deg), beyond the share of
    the map's own scans (recorded at build; 0 for the sensor's own scans, a third for OS1-64 scans in the
    HDL-64E projection of the shipped models): another sensor."""
    min_row_share: float = 0.5
    """The scan must fill at least this share of the image rows (2% of a row's pixels) that the map's scans fill
    (recorded at build; all for the sensor's own scans, 22 of 64 for HDL-32E scans in an HDL-64E image):
    else another sensor."""
    min_fill_ratio: float = 0.5
    """The scan must fill at least this share of the image pixels that the map's scans fill (median,
    recorded at build time): else another sensor. Real and simulated HDL-64E scans fill about 0.75-0.8
    of a 64x900 image; a real NCLT HDL-32E scan fills 0.12 of it."""
    preload: int = 0
    """Map places prepared for registration at load (within ``cache_mb``); the others on first use (5-10 ms
    each). 0: start-up reads no cloud (measured: 1,000 places took 9 s and 1.5 GB at start-up)."""
    cache_mb: float = 128.0
    """Prepared places kept in memory, in megabytes (estimated, :attr:`PreparedTarget.nbytes`, about 1.8 MB a
    place of a simulated HDL-64E map: about 70 places); the least recently used are dropped. With 200 a
    localizer of a 10^6-place map reached 659 MB RSS after 1,000 queries (torch about 240 MB, the index's
    touched lists about 150 MB); 128 is for the 600 MB target (docs/scale.md)."""
    cache_size: int = 1_000_000
    """At most this many prepared places as well (the bound that counts is ``cache_mb``)."""
    max_icp_tries: int = 12
    """ICP alignments per query at most (was 4 hypotheses x k = 20 for a query that fails), tried candidates
    first, then hypotheses: then the query fails, never a success by a lowered bar. On the 1,000-place
    simulated map (500 revisit queries) every success came from the first try; the 15 failures used all 20
    (up to 322 ms), docs/scale.md."""
    max_icp_tries_without_yaw: int = 36
    """The same for a model without a yaw estimate (12 guesses a candidate: 3 candidates' worth)."""
    confident_yaw: float = 0.95
    """A candidate whose yaw confidence reaches this gets only its yaw estimate and the first offset (+180 deg,
    a yaw head's typical confident mistake) tried, not the +-10 deg ones: on that map the first candidates
    of successes had 0.98-1.0 (5th percentile 0.98), those of
    failures 0.32-0.78. > 1: every candidate gets every hypothesis."""
    prefetch: bool = True
    """Prepare the first candidate in a helper thread while the yaw and the query's cloud are computed
    (False: when it is first tried, in line)."""
    max_slide_ratio: float = 0.9
    """An alignment that fits this well or better slid ``slide_m`` in some horizontal direction is not unique:
    ``success=False`` (0: not checked). On the benchmark's change world (100 queries cropped at 30 m, 100
    clean) right alignments gave 0.35-0.83 and the one wrong success (4.6 m off along a street, fitness
    0.67) 1.02 (``registration.slide_ratio``)."""
    slide_m: float = 2.0
    min_distinctness: float = 0.5
    """The ambiguity check (0: off): the accepted alignment must explain at least this share of the query's points
    that its strongest rival (the best other try whose pose lies more than ``rival_m`` away) leaves unexplained,
    ``(f - f_rival) / (1 - f_rival)`` (:func:`oreos.verification.distinctness`); else ``not_verified``, no pose,
    and a reason naming both places and fits. On the full benchmark's dense world (streets of repeated houses)
    4 of 100 queries cropped at 30 m were wrong successes without it: fits 0.58-0.62 on look-alike places 7-30 m
    from the truth (the true place not among the k candidates; from the truth it fits 0.94-0.96), rivals 0.40-0.52,
    distinctness 0.19-0.33. Right successes of the dense (6 conditions) and change worlds (clean, sector90,
    rings_half, crop30), 100 queries each: 0.59 or more. ``benchmarks/ambiguity.py`` (dense x 6, change x
    sector90 / crop30): the 4 wrong successes refused, no other query refused, the same right successes."""
    rival_m: float = 5.0
    """Alignments whose poses lie farther apart than this are rivals (``min_distinctness``): closer, ICP from
    neighbouring places converging onto (nearly) the same pose, which agrees with the accepted one."""
    rival_tries: int = 1
    """A sure fit ends the search before the other candidates are tried; then up to this many of them whose place
    lies more than ``rival_m`` from its pose are tried (at their yaw estimate) as its rivals (0: the check sees only
    the search's tries; an unsure fit's round has tried every candidate already). It is what catches a place
    mapped twice (the same scan at two poses). Cost (``benchmarks/ambiguity.py``, dense x 6 conditions, change
    x sector90 / crop30, 100 queries each): 0.42-0.61 more ICP tries a query on average (1.55-4.35 without the check,
    the most still 12), median CPU time 1.4-14 ms more on a loaded 2-core machine (32-56 ms without; that run's
    noise: 0, the same ICP work as no check, came out 1.8 ms faster to 5.2 ms slower); with 0 no extra try
    and still the same 4 refusals there."""
    max_similarity_gap: float = 1.0
    """Candidates whose aligned similarity (re-ranking) is more than this below the best one's are not
    verified (1: all ``k`` are)."""
    rerank: int = 50
    """Places of the ``v`` search re-ranked by the aligned correlation of ``w`` (models with an equivariant ``w``;
    1: no re-ranking). ``oreos benchmark`` reports both: rows ``/ v`` and ``/ rerank`` of docs/results.md. On the
    validation world 210 (400 places, damaged queries) 50 gave 95.2 % mean recall@1 against 89.8 % with 25, for
    about 1.6 ms a query (``benchmarks/val_retrieval.py --rerank``)."""
    index: str = "auto"
    """kNN index over ``v``: ``exact`` (numpy), ``hnsw`` / ``ivf`` (faiss, approximate, for maps of
    hundreds of thousands of places), ``auto`` (exact below 50,000 places; a map saved with an index uses it)."""
    registration: RegistrationConfig = field(default_factory=RegistrationConfig)

    def __post_init__(self) -> None:
        from oreos.errors import ConfigError

        if self.k < 1:
            raise ConfigError(f"k must be >= 1, got {self.k}")
        if self.rerank < 1:
            raise ConfigError(f"rerank must be >= 1 (1: no re-ranking), got {self.rerank}")
        if not 0.0 <= self.min_fitness <= 1.0 or not 0.0 <= self.accept_fitness <= self.sure_fitness <= 1.0:
            raise ConfigError("min_fitness, accept_fitness <= sure_fitness must lie in [0, 1]")
        if not self.max_slide_ratio >= 0 or not self.slide_m > 0:
            raise ConfigError("max_slide_ratio must be >= 0 (0: not checked) and slide_m > 0")
        if not 0 <= self.min_distinctness <= 1 or not self.rival_m > 0 or self.rival_tries < 0:
            raise ConfigError("min_distinctness must lie in [0, 1] (0: not checked), rival_m > 0, rival_tries >= 0")
        if not self.cache_mb >= 0 or min(self.max_icp_tries, self.max_icp_tries_without_yaw) < 1 or self.preload < 0:
            raise ConfigError("cache_mb must be >= 0, max_icp_tries(_without_yaw) >= 1 and preload >= 0")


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
    """Localize scans in a :class:`~oreos.mapping.PlaceMap` with a model.

    ``Localizer.load(map_dir)`` reads the map and the model it was built with
    (shipped weights, or the weights file the map names); pass ``model=`` to
    use a model in memory (it must be the map's model).
    """

    def __init__(self, place_map: PlaceMap, model: DescriptorModel, config: LocalizerConfig | None = None) -> None:
        from oreos.mapping import check_model_sensor, model_identity, same_model

        self.map = place_map
        self.model = model.eval()
        self.config = config or LocalizerConfig()
        if not same_model(place_map.model, model_identity(model)):
            raise MapError(
                f"the map was built with {place_map.model.get('arch')!r} weights "
                f"{str(place_map.model.get('weights_sha256'))[:18]}..., not with the given model"
            )
        check_model_sensor(model, place_map.sensor)
        self._targets: OrderedDict[int, PreparedTarget] = OrderedDict()
        self._target_bytes = 0
        self._index = place_map.index(self.config.index)
        self._rerank = self.config.rerank > 1 and can_rerank(model)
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
             *, weights: str | Path | None = None) -> Localizer:
        """Read ``map_dir`` and its model; ``weights`` overrides where the model comes from."""
        manifest = PlaceMap.read_manifest(map_dir)
        if model is None:
            model = load_map_model(manifest, map_dir, weights)
        check_model_matches(manifest, model, map_dir)
        return cls(PlaceMap.load(map_dir), model, config)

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
        """A future of place ``i`` prepared (its cloud read here: a damaged map file raises here)."""
        return _preparer().submit(_prepare_long_lived, self.map.cloud(i), self.config.registration)

    # ---------------------------------------------------------------- localization
    def localize(self, points: np.ndarray, k: int | None = None) -> LocalizationResult:
        """Pose of one scan (``(N, 3|4)`` points in its sensor frame) in the map's world frame."""
        cfg = self.config
        k = max(1, min(int(k or cfg.k), len(self.map)))
        timer = _Timer()
        sensor = self.map.sensor
        self.map.check_files()  # a map file truncated or rewritten since the load: MapError, not garbage

        built = self.map.info  # how the map's own scans fit its sensor (maps built before: the sensor's own scans)
        checked = check_scan(points, sensor, cfg, float(built.get("median_outside_fov") or 0.0))
        pts, notes = checked.points, checked.notes
        if pts is None:
            timer.lap("project")
            return LocalizationResult(False, checked.reason, status=checked.status, notes=notes,
                                      timings_ms=timer.done(), cpu_ms=timer.cpu_ms)
        image = scan_to_input(pts, sensor, float(self.model.config.max_range_m))
        misfit = check_image_fit(image, sensor, float(built.get("median_image_fill") or 0.0), cfg,
                                 float(built.get("median_row_share") or 1.0))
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
            ranked = rerank(self.model, w[0], pool, self.map.w_places)
            keep = ranked.similarity[:k] >= ranked.similarity[0] - cfg.max_similarity_gap
            keep[0] = True
            idx, dist = ranked.indices[:k][keep], ranked.distances[:k][keep]
        else:
            idx, dist = self._index.search(v[0], k)
        timer.lap("search")
        first = int(idx[0])  # the likeliest candidate: prepared in a helper thread during the next two stages
        pending = {} if first in self._targets or not cfg.prefetch else {first: self._start_preparing(first)}

        with torch.inference_mode():
            if ranked is not None:  # the re-ranking's correlation curves already hold the yaw
                delta_t, conf_t = self.model.yaw_from_correlation(ranked.correlation[:k][torch.from_numpy(keep)])
            else:
                w_q = torch.from_numpy(w).expand(len(idx), *w.shape[1:])
                w_m = torch.from_numpy(self.map.w_of(idx).astype(np.float32))  # float16 in the map
                delta_t, conf_t = self.model.estimate_yaw(w_q, w_m)
        deltas = delta_t.float().numpy().astype(np.float64)
        confs = conf_t.float().numpy().astype(np.float64)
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

    def _aligned(self, place: int, res: Any) -> Alignment:
        return Alignment(place, res.fitness, np.asarray(self.map.poses[place], dtype=np.float64) @ res.T_target_source)

    def _ambiguity(self, aligned: list[Alignment], best_i: int, cands: list[Candidate], source: Any,
                   pending: dict[int, Any]) -> tuple[str, int]:
        """Why the accepted alignment ``aligned[best_i]`` is ambiguous (``""``: it is not) and the extra ICP
        tries made to tell: first each untried candidate whose place lies more than ``rival_m`` from the
        accepted pose, at its yaw estimate (at most ``rival_tries``)."""
        cfg, best = self.config, aligned[best_i]
        far = [c for c in cands if not math.isfinite(c.fitness)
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


def _prepare_long_lived(cloud: np.ndarray, config: RegistrationConfig) -> PreparedTarget:
    with long_lived_allocations():  # its large blocks mmapped: given back when it is evicted
        return prepare_target(cloud, config, downsampled=True)


def load_map_model(manifest: dict[str, Any], map_dir: str | Path, weights: str | Path | None = None) -> DescriptorModel:
    """The model a map was built with: ``weights`` if given, else shipped or file weights named in the map."""
    ident = manifest["model"]
    arch = ident.get("arch")
    if weights is not None:
        return load_model(weights)
    source = str(ident.get("weights_source", ""))
    if source.startswith("packaged:"):
        return load_model(arch=source.split(":", 1)[1])
    if source and source not in ("in-memory", "file") and Path(source).is_file():
        return load_model(source)
    raise MapError(
        f"{map_dir}: the map was built with a {arch!r} model from {source or 'an unknown source'}, "
        "which cannot be found; pass its weights (--weights / model=)"
    )


def load_model(weights: str | Path | None = None, arch: str | None = None) -> DescriptorModel:
    """A model from a weights path, or the shipped default of ``arch`` (``oreos-eq``, else ``oreos``).

    The model remembers where it came from (``weights_info["_source"]``), so
    that a map built with it can find it again.
    """
    from oreos.errors import WeightsError
    from oreos.models.weights import load_default, load_weights

    if weights is not None:
        path = Path(weights).expanduser().resolve()
        model = load_weights(path, arch=arch)
        source = str(path)
    else:
        archs = [arch] if arch else ["oreos-eq", "oreos"]
        model = None
        errors = []
        for a in archs:
            try:
                model = load_default(a)
                source = f"packaged:{a}"
                break
            except WeightsError as exc:
                errors.append(str(exc))
        if model is None:
            raise WeightsError("; ".join(errors))
    info = getattr(model, "weights_info", None)
    if isinstance(info, dict):
        info["_source"] = source
    return model
