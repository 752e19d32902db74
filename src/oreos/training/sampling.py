"""Triplet sampling and yaw augmentation (paper, Data Sampling for Training).

* similar (positive): a scan whose ground-truth pose lies within 1.5 m of the
  anchor's, in the same world;
* stage 1 dissimilar (negative): a random scan outside that radius, from the
  anchor's own world with probability ``same_world_negative_prob``, else from
  the whole pool (another world is an easy negative: its town looks
  different);
* stage 2 dissimilar: a hard negative from the 2-5 m ring around the anchor,
  for a share ``hard_fraction`` of the batch (the rest as in stage 1).

Every input is augmented by a random yaw: a circular roll of the range
image's columns, exact thanks to the projection convention
(:mod:`oreos.sensors.projection`). The yaw target of an (anchor = query, positive =
map) pair combines the poses' relative yaw and both rolls, see
:func:`augmented_yaw_deg`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from oreos.errors import ConfigError
from oreos.geometry import wrap_deg
from oreos.sensors.projection import shift_to_yaw

log = logging.getLogger(__name__)


@dataclass
class ScanPool:
    """The scans training draws from, flattened over all datasets.

    ``group`` tells which scans share a world frame (positions are only
    comparable inside a group); ``session`` tells which dataset a scan comes
    from.
    """

    poses: np.ndarray
    """(N, 4, 4) float64 T_world_sensor, z up."""
    group: np.ndarray
    """(N,) int world id."""
    session: np.ndarray
    """(N,) int dataset id."""

    def __post_init__(self) -> None:
        n = len(self.poses)
        if self.poses.shape != (n, 4, 4) or self.group.shape != (n,) or self.session.shape != (n,):
            raise ConfigError(
                f"ScanPool: poses {self.poses.shape}, group {self.group.shape} and session "
                f"{self.session.shape} must describe the same N scans"
            )

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def xy(self) -> np.ndarray:
        return self.poses[:, :2, 3]

    def yaw_deg(self) -> np.ndarray:
        return np.degrees(np.arctan2(self.poses[:, 1, 0], self.poses[:, 0, 0]))


@dataclass
class Triplets:
    """Indices into a :class:`ScanPool` of a batch of (anchor, positive, negative)."""

    anchor: np.ndarray
    positive: np.ndarray
    negative: np.ndarray
    hard: np.ndarray
    """(B,) bool: whether the negative came from the hard-negative ring."""


def relative_yaw_batch_deg(poses_map: np.ndarray, poses_query: np.ndarray) -> np.ndarray:
    """Yaw of each query pose in its map pose's frame, (B,) in [-180, 180).

    ``delta`` with ``p_map = Rz(delta) p_query`` (the pair convention of
    :mod:`oreos.sensors.projection`), from the z-rotation parts of the poses.
    """
    r = np.einsum("bji,bjk->bik", poses_map[:, :3, :3], poses_query[:, :3, :3])  # R_m^T R_q
    return wrap_deg(np.degrees(np.arctan2(r[:, 1, 0], r[:, 0, 0])))


def augmented_yaw_deg(
    delta_deg: np.ndarray | float,
    shift_query_cols: np.ndarray | int,
    shift_map_cols: np.ndarray | int,
    cols: int,
) -> np.ndarray:
    """The yaw target after rolling the query image by ``shift_query_cols`` and the map's by ``shift_map_cols``.

    Rolling an image by ``s`` columns (``np.roll(image, s, axis=-1)``) is a
    rotation of its scan by ``a = shift_to_yaw(s)``. A query rotated by ``a_q``
    has ``delta - a_q``; a map scan rotated by ``a_m`` has ``delta + a_m``
    (``p_map' = Rz(a_m) p_map = Rz(a_m + delta) p_query``). In image terms,
    ``query == roll(map, delta / deg_per_col)`` stays true for the rolled pair.
    """
    a_q = shift_to_yaw(np.asarray(shift_query_cols, dtype=np.float64), cols)
    a_m = shift_to_yaw(np.asarray(shift_map_cols, dtype=np.float64), cols)
    return np.asarray(wrap_deg(np.asarray(delta_deg, dtype=np.float64) - a_q + a_m))


def roll_images(images: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Roll each image of a ``(B, rows, cols)`` stack by its own number of columns."""
    b, _, cols = images.shape
    idx = (np.arange(cols)[None, :] - np.asarray(shifts, dtype=np.int64)[:, None]) % cols  # (B, cols)
    return np.take_along_axis(images, idx[:, None, :], axis=2)


class TripletSampler:
    """Draws triplets from a :class:`ScanPool` (see the module docstring)."""

    def __init__(
        self,
        pool: ScanPool,
        positive_radius_m: float = 1.5,
        hard_ring_m: tuple[float, float] = (2.0, 5.0),
        cross_session_prob: float = 0.5,
        same_world_negative_prob: float = 0.0,
        positive_max_yaw_deg: np.ndarray | None = None,
    ) -> None:
        """``positive_max_yaw_deg``: (N,) the largest yaw between each scan and a positive of it (a limited field
        of view driven the other way sees nothing of the place); None: any yaw."""
        if not 0 < positive_radius_m:
            raise ConfigError(f"positive_radius_m must be > 0, got {positive_radius_m}")
        if not 0 <= hard_ring_m[0] < hard_ring_m[1]:
            raise ConfigError(f"hard_negative_ring_m must be (inner, outer) with 0 <= inner < outer, got {hard_ring_m}")
        self.pool = pool
        self.positive_radius_m = float(positive_radius_m)
        self.hard_ring_m = (float(hard_ring_m[0]), float(hard_ring_m[1]))
        self.cross_session_prob = float(cross_session_prob)
        if not 0.0 <= same_world_negative_prob <= 1.0:
            raise ConfigError(f"same_world_negative_prob must be in [0, 1], got {same_world_negative_prob}")
        self.same_world_negative_prob = float(same_world_negative_prob)
        self.members = {int(g): np.flatnonzero(pool.group == g) for g in np.unique(pool.group)}
        xy = pool.xy
        n = len(pool)
        yaw = pool.yaw_deg()
        if positive_max_yaw_deg is not None and np.shape(positive_max_yaw_deg) != (n,):
            raise ConfigError(f"positive_max_yaw_deg must give one value a scan ({n}), got {np.shape(positive_max_yaw_deg)}")
        self.positives: list[np.ndarray] = [np.empty(0, np.int64)] * n
        self.ring: list[np.ndarray] = [np.empty(0, np.int64)] * n
        for g in np.unique(pool.group):
            members = np.flatnonzero(pool.group == g)
            tree = cKDTree(xy[members])
            near = tree.query_ball_point(xy[members], self.positive_radius_m)
            outer = tree.query_ball_point(xy[members], self.hard_ring_m[1])
            for local, i in enumerate(members):
                pos = members[np.asarray(near[local], dtype=np.int64)]
                pos = pos[pos != i]
                if positive_max_yaw_deg is not None and np.isfinite(positive_max_yaw_deg[i]):
                    turn = np.abs((yaw[pos] - yaw[i] + 180.0) % 360.0 - 180.0)
                    pos = pos[turn <= positive_max_yaw_deg[i]]
                self.positives[i] = pos
                cand = members[np.asarray(outer[local], dtype=np.int64)]
                d = np.linalg.norm(xy[cand] - xy[i], axis=1)
                self.ring[i] = cand[(d >= self.hard_ring_m[0]) & (d <= self.hard_ring_m[1])]
        self.anchors = np.array([i for i in range(n) if len(self.positives[i])], dtype=np.int64)
        if len(self.anchors) == 0:
            raise ConfigError(
                f"no training scan has another scan within {self.positive_radius_m} m: "
                "the training data needs revisits or closely spaced frames"
            )
        self.hard_fallbacks = 0

    def _positive(self, rng: np.random.Generator, a: int) -> int:
        pos = self.positives[a]
        if self.cross_session_prob > 0 and rng.random() < self.cross_session_prob:
            other = pos[self.pool.session[pos] != self.pool.session[a]]
            if len(other):
                return int(rng.choice(other))
        return int(rng.choice(pos))

    def random_negative(self, rng: np.random.Generator, a: int) -> int:
        """A random scan farther than ``positive_radius_m`` from ``a`` (or of another world).

        With probability ``same_world_negative_prob`` it is drawn from ``a``'s
        own world (when that world has such a scan), else from the whole pool.
        """
        xy = self.pool.xy
        candidates = None
        if self.same_world_negative_prob > 0 and rng.random() < self.same_world_negative_prob:
            candidates = self.members[int(self.pool.group[a])]
        for _ in range(1000):
            j = int(rng.choice(candidates)) if candidates is not None else int(rng.integers(len(self.pool)))
            if self.pool.group[j] != self.pool.group[a] or np.linalg.norm(xy[j] - xy[a]) > self.positive_radius_m:
                return j
            if candidates is not None and rng.random() < 0.01:
                candidates = None  # a world (almost) all inside the radius: fall back to the pool
        raise ConfigError("cannot find a dissimilar scan: all training scans lie within the similarity radius")

    def hard_negative(self, rng: np.random.Generator, a: int) -> int | None:
        """A scan from the ``hard_ring_m`` ring around ``a``, or None if the ring is empty."""
        ring = self.ring[a]
        return int(rng.choice(ring)) if len(ring) else None

    def sample(self, rng: np.random.Generator, batch_size: int, hard: bool, hard_fraction: float = 1.0) -> Triplets:
        """``batch_size`` triplets.

        Stage 2 (``hard``) takes the negatives of the first
        ``round(hard_fraction * batch_size)`` triplets from the ring where it
        has any; the others are drawn as in stage 1.
        """
        if not 0.0 <= hard_fraction <= 1.0:
            raise ConfigError(f"hard_fraction must be in [0, 1], got {hard_fraction}")
        anchors = rng.choice(self.anchors, size=batch_size, replace=True)
        pos = np.empty(batch_size, np.int64)
        neg = np.empty(batch_size, np.int64)
        is_hard = np.zeros(batch_size, bool)
        n_hard = int(round(hard_fraction * batch_size)) if hard else 0
        for k, a in enumerate(anchors):
            pos[k] = self._positive(rng, int(a))
            j = self.hard_negative(rng, int(a)) if k < n_hard else None
            if j is None:
                if k < n_hard:
                    self.hard_fallbacks += 1
                j = self.random_negative(rng, int(a))
            else:
                is_hard[k] = True
            neg[k] = j
        return Triplets(anchors.astype(np.int64), pos, neg, is_hard)
