"""Training data and batches: the pool of cached scans, triplet batches, descriptors of image stacks."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from oreos.errors import ConfigError
from oreos.models.base import DescriptorModel
from oreos.sensors.projection import from_uint16
from oreos.training.augment import DamageAugment
from oreos.training.cache import CachedSequence
from oreos.training.sampling import (
    ScanPool,
    TripletSampler,
    augmented_yaw_deg,
    relative_yaw_batch_deg,
    roll_images,
)


@dataclass
class TrainingSet:
    """Cached sequences flattened into one pool; ``group`` ids say which share a world frame.

    Scans of several LiDARs (all seen through the model's one projection) may carry, one entry a sequence:
    ``beam_rows``, the model image's row of each beam of the sequence's own LiDAR (the ``rings`` damage of
    :mod:`oreos.training.augment` empties every other one), and ``positive_max_yaw_deg``, the largest yaw
    between a scan and its positive (a limited field of view sees nothing of its place when turned round; a
    spinning LiDAR: ``inf``)."""

    sequences: list[CachedSequence]
    groups: list[int]
    beam_rows: list[np.ndarray] | None = None
    positive_max_yaw_deg: list[float] | None = None
    images_u16: np.ndarray = field(init=False)
    pool: ScanPool = field(init=False)
    offsets: np.ndarray = field(init=False)
    sequence_of: np.ndarray = field(init=False)
    """(N,) the sequence of each scan of the pool."""

    def __post_init__(self) -> None:
        if not self.sequences:
            raise ConfigError("no training sequences")
        if len(self.groups) != len(self.sequences):
            raise ConfigError("one group id per sequence is needed")
        shapes = {s.images_u16.shape[1:] for s in self.sequences}
        if len(shapes) != 1:
            raise ConfigError(f"all sequences must have the same image size, got {sorted(shapes)}")
        for name, per_seq in (("beam_rows", self.beam_rows), ("positive_max_yaw_deg", self.positive_max_yaw_deg)):
            if per_seq is not None and len(per_seq) != len(self.sequences):
                raise ConfigError(f"one {name} entry per sequence is needed")
        self.images_u16 = np.concatenate([np.asarray(s.images_u16) for s in self.sequences])
        self.offsets = np.cumsum([0] + [len(s) for s in self.sequences])
        self.sequence_of = np.repeat(np.arange(len(self.sequences)), [len(s) for s in self.sequences])
        self.pool = ScanPool(
            poses=np.concatenate([s.poses for s in self.sequences]).astype(np.float64),
            group=np.concatenate([np.full(len(s), g, np.int64) for s, g in zip(self.sequences, self.groups)]),
            session=np.concatenate([np.full(len(s), k, np.int64) for k, s in enumerate(self.sequences)]),
        )

    def scan_beam_rows(self, index: np.ndarray) -> list[np.ndarray] | None:
        """The own LiDAR's beam rows of each scan of ``index`` (None: one LiDAR, the damage's default)."""
        if self.beam_rows is None:
            return None
        return [self.beam_rows[int(k)] for k in self.sequence_of[np.asarray(index)]]

    def scan_max_yaw_deg(self) -> np.ndarray | None:
        """(N,) :attr:`positive_max_yaw_deg` of each scan, or None when no sequence limits it."""
        if self.positive_max_yaw_deg is None:
            return None
        return np.asarray(self.positive_max_yaw_deg, dtype=np.float64)[self.sequence_of]


def to_tensor(images_u16: np.ndarray, device: torch.device | str = "cpu") -> torch.Tensor:
    """``(B, rows, cols)`` uint16 -> ``(B, 1, rows, cols)`` normalised float32 tensor."""
    return torch.from_numpy(from_uint16(images_u16))[:, None].to(device)


@dataclass
class Batch:
    images: torch.Tensor
    """(3B, 1, rows, cols): anchors, positives, negatives."""
    yaw_target_deg: torch.Tensor
    """(B,): yaw of each anchor (query) in its positive's (map) frame, augmentation included."""
    hard_fraction: float
    shifts: np.ndarray
    """(3, B) column rolls of anchors, positives, negatives."""


def make_batch(
    data: TrainingSet, sampler: TripletSampler, rng: np.random.Generator, batch_size: int,
    hard: bool, augment: bool, device: torch.device | str = "cpu", hard_fraction: float = 1.0,
    damage: DamageAugment | None = None,
) -> Batch:
    """Draw triplets, roll every image by a random number of columns, compute the yaw targets.

    ``damage`` (if given) damages the anchors before the roll (a damaged query against a clean map).
    """
    t = sampler.sample(rng, batch_size, hard, hard_fraction)
    cols = data.images_u16.shape[-1]
    shifts = rng.integers(0, cols, size=(3, batch_size)) if augment else np.zeros((3, batch_size), np.int64)
    sources = [data.images_u16[t.anchor], data.images_u16[t.positive], data.images_u16[t.negative]]
    if damage is not None:
        sources[0] = damage(sources[0], rng, data.scan_beam_rows(t.anchor))[0]
    imgs = [roll_images(src, s) for src, s in zip(sources, shifts)]
    delta = relative_yaw_batch_deg(data.pool.poses[t.positive], data.pool.poses[t.anchor])
    target = augmented_yaw_deg(delta, shifts[0], shifts[1], cols)
    return Batch(
        images=to_tensor(np.concatenate(imgs), device),
        yaw_target_deg=torch.from_numpy(target.astype(np.float32)).to(device),
        hard_fraction=float(t.hard.mean()),
        shifts=shifts,
    )


@torch.inference_mode()
def describe(model: DescriptorModel, images_u16: np.ndarray, device: torch.device | str = "cpu",
             batch: int = 32) -> tuple[torch.Tensor, torch.Tensor]:
    """``(v, w)`` of a stack of uint16 range images, in batches, on the CPU."""
    vs, ws = [], []
    for i in range(0, len(images_u16), batch):
        v, w = model(to_tensor(np.asarray(images_u16[i : i + batch]), device))
        vs.append(v.float().cpu())
        ws.append(w.float().cpu())
    return torch.cat(vs), torch.cat(ws)
