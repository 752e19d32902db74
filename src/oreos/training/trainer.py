"""Joint training of a descriptor model: place loss + yaw loss, two sampling stages.

The run folder ``RUN`` holds

* ``checkpoint.json`` + the ``checkpoint-<step>.safetensors`` it names:
  model, optimizer and progress (epoch, step, history), written atomically every
  ``checkpoint_every_steps`` and at the end of each epoch; a new
  :class:`Trainer` on the same folder continues from it. No pickle.
* ``log.csv``: one row per epoch (losses, validation recall@1, yaw error).
* ``curves.png``: the training curves.
* ``model.safetensors`` + ``.json`` (last epoch) and ``best.safetensors`` +
  ``.json`` (best validation recall@1): the weights format of
  :mod:`oreos.models.weights`.

Batches are drawn by an RNG seeded with ``(seed, epoch, step)``, so a resumed
run draws exactly the batches the interrupted one would have.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from oreos.storage.atomic import FORMAT_VERSION, atomic_write_bytes, atomic_write_json, atomic_write_text
from oreos.datasets.sampling import nearest_within, sample_by_distance
from oreos.errors import ConfigError, OreosError, WeightsError
from oreos.geometry import wrap_deg
from oreos.models.base import DescriptorModel, ModelConfig
from oreos.models.registry import build_model, has_yaw
from oreos.models.weights import load_state, load_weights, read_tensors, save_weights, state_tensors
from oreos.sensors.projection import from_uint16, yaw_to_shift
from oreos.sensors.lookup import get_sensor
from oreos.training.cache import CachedSequence
from oreos.training.run_files import CHECKPOINT_FORMAT, read_checkpoint_meta, read_yaml_config
from oreos.training.augment import KINDS as DAMAGE_KINDS
from oreos.training.augment import DamageAugment
from oreos.training.losses import aligned_triplet_loss, contrastive_loss, triplet_loss
from oreos.training.sampling import (
    ScanPool,
    TripletSampler,
    augmented_yaw_deg,
    relative_yaw_batch_deg,
    roll_images,
)

log = logging.getLogger(__name__)

CSV_FIELDS = [
    "epoch", "steps", "loss", "loss_place", "loss_yaw", "loss_aligned", "hard_fraction", "val_recall_at_1",
    "val_mean_yaw_error_deg", "val_median_yaw_error_deg", "val_queries", "epoch_time_s", "lr",
]


class TrainConfig(BaseModel):
    """Everything a training run depends on (YAML file, CLI overrides)."""

    model_config = ConfigDict(extra="forbid")

    arch: str = "oreos"
    sensor: str = "hdl64"
    image_rows: int | None = Field(None, ge=1)
    """Range-image rows (default: the sensor preset's)."""
    image_cols: int | None = Field(None, ge=1)
    """Range-image columns (default: the sensor preset's)."""
    place_dim: int = Field(64, ge=1)
    orient_dim: int = Field(64, ge=1)
    arch_options: dict[str, Any] = Field(default_factory=dict)
    """Architecture hyper-parameters, ``ModelConfig.extra`` (e.g. channels, pools)."""
    loss: Literal["triplet", "contrastive"] = "triplet"
    margin: float = Field(0.5, gt=0)
    yaw_weight: float = Field(1.0, ge=0)
    """Weight of the orientation loss (the paper: 1); 0, or a model without yaw, trains the place loss only."""
    positive_radius_m: float = Field(1.5, gt=0)
    hard_negative_ring_m: tuple[float, float] = (2.0, 5.0)
    stage2_start_epoch: int = Field(5, ge=0)
    """First epoch (0-based) of stage 2, the hard negatives."""
    hard_negative_fraction: float = Field(1.0, ge=0, le=1)
    """Stage 2: share of each batch whose negative comes from the hard ring (the paper: all)."""
    same_world_negative_prob: float = Field(0.0, ge=0, le=1)
    """Probability that a random (stage-1) negative is drawn from the anchor's own world, not the whole pool."""
    cross_session_prob: float = Field(0.5, ge=0, le=1)
    """Probability of taking the positive from another session of the same world, when there is one."""
    augment_yaw: bool = True
    damage_prob: float = Field(0.0, ge=0, le=1)
    """Probability that an anchor image is damaged (:mod:`oreos.training.augment`: drop, sector, rings, noise, crop)."""
    damage_kinds: list[str] = Field(default_factory=lambda: list(DAMAGE_KINDS))
    aligned_weight: float = Field(0.0, ge=0)
    """Weight of the aligned place loss: a triplet hinge on the peak circular correlation of ``w``
    (the similarity the re-ranking of :mod:`oreos.localization.retrieval` uses); 0: off. Needs a model with ``correlation``."""
    aligned_margin: float = Field(0.1, gt=0)
    batch_size: int = Field(16, ge=1)
    lr: float = Field(0.001, gt=0)
    lr_milestones: list[int] = Field(default_factory=list)
    """Epochs (0-based) from which the learning rate is multiplied by ``lr_gamma`` once more (none: constant)."""
    lr_gamma: float = Field(0.1, gt=0, le=1)
    seed: int = 0
    epochs: int = Field(10, ge=1)
    steps_per_epoch: int = Field(200, ge=1)
    checkpoint_every_steps: int = Field(50, ge=1)
    threads: int = Field(1, ge=1)
    device: str = "cpu"
    val_radius_m: float = Field(1.5, gt=0)
    """A retrieved map scan within this distance of the query counts as correct."""
    val_query_spacing_m: float = Field(3.0, ge=0)
    val_max_queries: int = Field(300, ge=1)

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        lo, hi = self.hard_negative_ring_m
        if not 0 <= lo < hi:
            raise ValueError(f"hard_negative_ring_m must be (inner, outer) with 0 <= inner < outer, got {self.hard_negative_ring_m}")
        if lo < self.positive_radius_m:
            raise ValueError(f"hard_negative_ring_m inner radius {lo} must not be inside positive_radius_m {self.positive_radius_m}")
        return self

    def model_cfg(self) -> ModelConfig:
        try:
            s = get_sensor(self.sensor)
        except OreosError as exc:
            raise ConfigError(f"sensor: {exc}") from None
        return ModelConfig(arch=self.arch, sensor=s.name, rows=self.image_rows or s.rows,
                           cols=self.image_cols or s.cols, max_range_m=s.max_range_m,
                           place_dim=self.place_dim, orient_dim=self.orient_dim, extra=dict(self.arch_options))


def _format_validation(source: str, exc: ValidationError) -> str:
    parts = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(config)"
        parts.append(f"{loc}: {e['msg']}")
    return f"{source}: " + "; ".join(parts)


def make_config(values: dict[str, Any], source: str = "config") -> TrainConfig:
    """A :class:`TrainConfig` from a dict, with a :class:`ConfigError` naming ``source`` and the field."""
    try:
        return TrainConfig(**values)
    except ValidationError as exc:
        raise ConfigError(_format_validation(source, exc)) from None


def load_config(path: str | Path | None, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """Read a YAML training config (or the defaults) and apply CLI overrides (None values are skipped)."""
    values: dict[str, Any] = {}
    source = "defaults"
    if path is not None:
        path = Path(path)
        source = str(path)
        values.update(read_yaml_config(path))
    for k, v in (overrides or {}).items():
        if v is not None:
            values[k] = v
    return make_config(values, source)


# --------------------------------------------------------------------------- data


@dataclass
class TrainingSet:
    """Cached sequences flattened into one pool; ``group`` ids say which share a world frame."""

    sequences: list[CachedSequence]
    groups: list[int]
    images_u16: np.ndarray = field(init=False)
    pool: ScanPool = field(init=False)
    offsets: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        if not self.sequences:
            raise ConfigError("no training sequences")
        if len(self.groups) != len(self.sequences):
            raise ConfigError("one group id per sequence is needed")
        shapes = {s.images_u16.shape[1:] for s in self.sequences}
        if len(shapes) != 1:
            raise ConfigError(f"all sequences must have the same image size, got {sorted(shapes)}")
        self.images_u16 = np.concatenate([np.asarray(s.images_u16) for s in self.sequences])
        self.offsets = np.cumsum([0] + [len(s) for s in self.sequences])
        self.pool = ScanPool(
            poses=np.concatenate([s.poses for s in self.sequences]).astype(np.float64),
            group=np.concatenate([np.full(len(s), g, np.int64) for s, g in zip(self.sequences, self.groups)]),
            session=np.concatenate([np.full(len(s), k, np.int64) for k, s in enumerate(self.sequences)]),
        )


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
        sources[0] = damage(sources[0], rng)[0]
    imgs = [roll_images(src, s) for src, s in zip(sources, shifts)]
    delta = relative_yaw_batch_deg(data.pool.poses[t.positive], data.pool.poses[t.anchor])
    target = augmented_yaw_deg(delta, shifts[0], shifts[1], cols)
    return Batch(
        images=to_tensor(np.concatenate(imgs), device),
        yaw_target_deg=torch.from_numpy(target.astype(np.float32)).to(device),
        hard_fraction=float(t.hard.mean()),
        shifts=shifts,
    )


# --------------------------------------------------------------------------- validation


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


def split_map_queries(seqs: list[CachedSequence]) -> list[tuple[CachedSequence, CachedSequence | None]]:
    """Pairs (map, query sequence) of a group: first session = map, each other session = queries.

    A group of one session is split in halves by time (queries are the second
    half; only revisits count then).
    """
    if len(seqs) >= 2:
        return [(seqs[0], q) for q in seqs[1:]]
    return [(seqs[0], None)]


def validate(
    model: DescriptorModel, val: list[tuple[CachedSequence, int]], config: TrainConfig,
    device: torch.device | str = "cpu", query_rotation_deg: float | None = None,
) -> dict[str, float]:
    """Recall@1 and yaw error on held-out sequences; queries at random headings.

    Per world (group): map = first session, queries = the other sessions'
    scans at least ``val_query_spacing_m`` apart that have a map scan within
    ``val_radius_m``; each query is rolled by a random number of columns
    (seeded), or by ``query_rotation_deg`` when given. Recall@1: the nearest map descriptor lies within
    ``val_radius_m``. Yaw error: between the query and its true nearest map
    scan, against the ground truth including the roll.
    """
    was_training = model.training
    model.eval()
    if hasattr(model, "fused_copy"):
        infer = model.fused_copy()  # same outputs, about 2x faster (tested in test_models_oreos)
    else:
        infer = model
    rng = np.random.default_rng([config.seed, 7919])
    hits: list[bool] = []
    yaw_err: list[float] = []
    by_group: dict[int, list[CachedSequence]] = {}
    for seq, g in val:
        by_group.setdefault(g, []).append(seq)
    try:
        for g in sorted(by_group):
            for map_seq, q_seq in split_map_queries(by_group[g]):
                if q_seq is None:
                    n = len(map_seq)
                    m_idx, q_idx = np.arange(n // 2), np.arange(n // 2, n)
                    q_seq = map_seq
                else:
                    m_idx, q_idx = np.arange(len(map_seq)), np.arange(len(q_seq))
                m_xy = map_seq.poses[m_idx, :2, 3]
                q_xy_all = q_seq.poses[q_idx, :2, 3]
                near = nearest_within(q_xy_all, m_xy, config.val_radius_m)
                cand = np.flatnonzero(near >= 0)
                if len(cand) == 0:
                    continue
                keep = sample_by_distance(q_xy_all, config.val_query_spacing_m, candidates=cand)
                keep = keep[: config.val_max_queries]
                if len(keep) == 0:
                    continue
                cols = q_seq.images_u16.shape[-1]
                shifts = rng.integers(0, cols, size=len(keep))
                if query_rotation_deg is not None:
                    shifts[:] = int(round(yaw_to_shift(query_rotation_deg, cols)))
                q_imgs = roll_images(np.asarray(q_seq.images_u16[q_idx[keep]]), shifts)
                v_m, w_m = describe(infer, np.asarray(map_seq.images_u16[m_idx]), device)
                v_q, w_q = describe(infer, q_imgs, device)
                nn_idx = torch.cdist(v_q, v_m).argmin(dim=1).numpy()
                d = np.linalg.norm(m_xy[nn_idx] - q_xy_all[keep], axis=1)
                hits.extend((d <= config.val_radius_m).tolist())
                if has_yaw(model):
                    true_m = near[keep]
                    delta = relative_yaw_batch_deg(map_seq.poses[m_idx[true_m]], q_seq.poses[q_idx[keep]])
                    target = augmented_yaw_deg(delta, shifts, 0, cols)
                    with torch.inference_mode():
                        est, _ = infer.estimate_yaw(w_q.to(device), w_m[true_m].to(device))
                    err = np.abs(wrap_deg(est.float().cpu().numpy().astype(np.float64) - target))
                    yaw_err.extend(err.tolist())
    finally:
        model.train(was_training)
    out = {"val_queries": float(len(hits)),
           "val_recall_at_1": float(np.mean(hits)) if hits else math.nan,
           "val_mean_yaw_error_deg": float(np.mean(yaw_err)) if yaw_err else math.nan,
           "val_median_yaw_error_deg": float(np.median(yaw_err)) if yaw_err else math.nan}
    return out


# --------------------------------------------------------------------------- checkpoints


def save_checkpoint(run_dir: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer,
                    state: dict[str, Any]) -> None:
    """Model + optimizer tensors in safetensors, progress in JSON.

    The tensors go to a new ``checkpoint-<step>-<sha>.safetensors`` first, then the
    JSON that names them (with their SHA-256) replaces the old one, then older
    tensor files are removed: a kill at any moment leaves a JSON whose tensors
    exist and match.
    """
    import hashlib

    from safetensors.torch import save

    tensors = {f"model.{k}": v for k, v in state_tensors(model).items()}
    opt_state = optimizer.state_dict()
    for pid, st in opt_state["state"].items():
        for name, value in st.items():
            if not isinstance(value, torch.Tensor):
                value = torch.tensor(value)
            tensors[f"opt.{pid}.{name}"] = value.detach().cpu().contiguous()
    data = save(tensors, metadata={"format": CHECKPOINT_FORMAT, "format_version": str(FORMAT_VERSION)})
    sha = hashlib.sha256(data).hexdigest()
    # named by step and content: a second checkpoint at the same step (the end of an epoch after a step's
    # checkpoint) whose tensors differ never replaces the file the current JSON names (a Ctrl-C between the two
    # writes left a JSON whose tensors did not match: test_kill, 1 run in 8)
    tensors_file = f"checkpoint-{int(state.get('global_step', 0)):08d}-{sha[:12]}.safetensors"
    meta = dict(state)
    meta.update({
        "format": CHECKPOINT_FORMAT, "format_version": FORMAT_VERSION,
        "param_groups": opt_state["param_groups"],
        "tensors_file": tensors_file,
        "tensors_sha256": sha,
    })
    atomic_write_bytes(run_dir / tensors_file, data)
    atomic_write_json(run_dir / "checkpoint.json", meta)
    for old in list(run_dir.glob("checkpoint*.safetensors")):
        if old.name != tensors_file:
            old.unlink(missing_ok=True)


def load_checkpoint(run_dir: Path, model: torch.nn.Module, optimizer: torch.optim.Optimizer) -> dict[str, Any]:
    """Restore model and optimizer from ``run_dir``; returns the progress dict."""
    json_path = run_dir / "checkpoint.json"
    meta = read_checkpoint_meta(json_path)
    st_path = run_dir / meta["tensors_file"]
    tensors, _ = read_tensors(st_path, meta["tensors_sha256"])
    model_t = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    load_state(model, model_t, st_path)
    state: dict[int, dict[str, torch.Tensor]] = {}
    for k, v in tensors.items():
        if k.startswith("opt."):
            _, pid, name = k.split(".", 2)
            state.setdefault(int(pid), {})[name] = v
    param_groups = meta["param_groups"]
    try:
        optimizer.load_state_dict({"state": state, "param_groups": param_groups})
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise WeightsError(f"checkpoint {st_path}: optimizer state does not fit: {exc}") from None
    return meta


# --------------------------------------------------------------------------- trainer

StepCallback = Callable[[dict[str, Any]], None]


class TrainingInterrupted(Exception):
    """Raised by :meth:`Trainer.run` when ``stop_after_steps`` is reached (tests, time limits)."""


class Trainer:
    """Trains a model of ``config.arch`` on ``train`` and validates on ``val`` each epoch."""

    def __init__(
        self,
        config: TrainConfig,
        train: TrainingSet,
        out_dir: str | Path,
        val: list[tuple[CachedSequence, int]] | None = None,
        data_info: dict[str, Any] | None = None,
        init_weights: str | Path | None = None,
    ) -> None:
        self.config = config
        self.data = train
        self.val = val or []
        self.out_dir = Path(out_dir)
        self.data_info = data_info or {}
        try:
            self.device = torch.device(config.device)
        except RuntimeError as exc:
            raise ConfigError(f"device: {exc}") from None
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ConfigError("device: 'cuda' was asked for but torch sees no CUDA GPU")
        torch.manual_seed(config.seed)
        self.model = build_model(config.model_cfg()).to(self.device)
        rows, cols = self.model.config.rows, self.model.config.cols
        if tuple(train.images_u16.shape[1:]) != (rows, cols):
            raise ConfigError(
                f"training images are {train.images_u16.shape[1]}x{train.images_u16.shape[2]} but the "
                f"{config.arch!r} model of sensor {config.sensor!r} needs {rows}x{cols}"
            )
        resuming = (self.out_dir / "checkpoint.json").is_file()
        if init_weights is not None and not resuming:
            self.data_info = {**self.data_info, "init_weights": self._init_from(init_weights)}
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.lr)
        self.sampler = TripletSampler(train.pool, config.positive_radius_m, tuple(config.hard_negative_ring_m),
                                      config.cross_session_prob, config.same_world_negative_prob)
        self.use_yaw = has_yaw(self.model) and config.yaw_weight > 0
        self.use_aligned = config.aligned_weight > 0
        if self.use_aligned and not callable(getattr(self.model, "correlation", None)):
            raise ConfigError(f"aligned_weight needs a model with an equivariant w (oreos-eq), not {config.arch!r}")
        self.damage = (DamageAugment.for_sensor(get_sensor(config.sensor), config.damage_prob, tuple(config.damage_kinds))
                       if config.damage_prob > 0 else None)
        self.epoch = 0
        self.step = 0
        self.global_step = 0
        self.history: list[dict[str, Any]] = []
        self.sums = self._zero_sums()
        self.best: dict[str, Any] | None = None
        self.resumed = False
        if resuming:
            self._resume()

    # -- state
    @staticmethod
    def _zero_sums() -> dict[str, float]:
        return {"loss": 0.0, "loss_place": 0.0, "loss_yaw": 0.0, "loss_aligned": 0.0, "hard_fraction": 0.0, "n": 0.0,
                "time_s": 0.0}

    def _config_for_compare(self, d: dict[str, Any]) -> dict[str, Any]:
        # may change between an interruption and the resume (the log records the stages run)
        skip = {"epochs", "stage2_start_epoch", "device", "threads", "checkpoint_every_steps"}
        return {k: v for k, v in d.items() if k not in skip}

    def _init_from(self, path: str | Path) -> dict[str, Any]:
        """Start from the weights of an earlier run (fine-tuning); a fresh optimizer and lr schedule."""
        init = load_weights(path, arch=self.config.arch, for_inference=False)
        own, theirs = self.model.config.to_dict(), init.config.to_dict()
        # options of the input's preprocessing (no weight depends on them) may change in a fine-tuning
        free = set(getattr(self.model, "preprocessing_options", ()))
        own["extra"] = {k: v for k, v in own["extra"].items() if k not in free}
        theirs["extra"] = {k: v for k, v in (theirs.get("extra") or {}).items() if k not in free}
        differ = [k for k in own if own[k] != theirs.get(k)]
        if differ:
            raise ConfigError(
                f"--init {path}: its model ({', '.join(f'{k} {theirs.get(k)}' for k in differ)}) differs from the "
                f"config's ({', '.join(f'{k} {own[k]}' for k in differ)})"
            )
        self.model.load_state_dict(init.state_dict())
        info = getattr(init, "weights_info", {})
        trained = info.get("training_data", {})
        log.info("starting from the weights of %s", path)
        # the lineage: what the initial weights were trained on, and from what they started
        record = {"path": str(path), "weights_sha256": info.get("weights_sha256"), "steps": trained.get("steps"),
                  "train_worlds": [w.get("name") for w in trained.get("train_worlds", [])]}
        if "init_weights" in trained:
            record["init_weights"] = trained["init_weights"]
        return record

    def _resume(self) -> None:
        meta = load_checkpoint(self.out_dir, self.model, self.optimizer)
        old = json.loads(json.dumps(meta["config"]))
        new = json.loads(json.dumps(self.config.model_dump()))
        if self._config_for_compare(old) != self._config_for_compare(new):
            diff = sorted(k for k in set(old) | set(new)
                          if k in self._config_for_compare(new) and old.get(k) != new.get(k))
            raise ConfigError(
                f"{self.out_dir} holds a run with a different config (differs in {diff}); "
                "use a new --out folder or the same config"
            )
        self.epoch, self.step, self.global_step = int(meta["epoch"]), int(meta["step"]), int(meta["global_step"])
        self.history = list(meta["history"])
        self.sums = dict(meta["sums"])
        self.best = meta.get("best")
        self.resumed = True
        log.info("resuming %s at epoch %d step %d", self.out_dir, self.epoch + 1, self.step)

    def _progress_state(self) -> dict[str, Any]:
        return {"config": self.config.model_dump(), "epoch": self.epoch, "step": self.step,
                "global_step": self.global_step, "history": self.history, "sums": self.sums,
                "best": self.best, "data": self.data_info}

    def checkpoint(self) -> None:
        save_checkpoint(self.out_dir, self.model, self.optimizer, self._progress_state())

    # -- one step
    def train_step(self, batch: Batch) -> dict[str, float]:
        cfg = self.config
        b = cfg.batch_size
        self.model.train()
        v, w = self.model(batch.images)
        va, vp, vn = v[:b], v[b : 2 * b], v[2 * b :]
        if cfg.loss == "triplet":
            loss_place = triplet_loss(va, vp, vn, cfg.margin)
        else:
            ones = torch.ones(b, device=v.device)
            loss_place = 0.5 * (contrastive_loss(va, vp, ones, cfg.margin) + contrastive_loss(va, vn, 0 * ones, cfg.margin))
        loss = loss_place
        loss_yaw = torch.zeros((), device=v.device)
        if self.use_yaw:
            loss_yaw = self.model.yaw_loss(w[:b], w[b : 2 * b], batch.yaw_target_deg)
            loss = loss + cfg.yaw_weight * loss_yaw
        loss_aligned = torch.zeros((), device=v.device)
        if self.use_aligned:
            loss_aligned = aligned_triplet_loss(self.model, w[:b], w[b : 2 * b], w[2 * b :], cfg.aligned_margin)
            loss = loss + cfg.aligned_weight * loss_aligned
        if not torch.isfinite(loss):
            raise OreosError(f"training diverged at step {self.global_step}: loss {float(loss)}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return {"loss": float(loss.detach()), "loss_place": float(loss_place.detach()), "loss_yaw": float(loss_yaw.detach()),
                "loss_aligned": float(loss_aligned.detach()), "hard_fraction": batch.hard_fraction}

    # -- the loop
    def run(self, on_step: StepCallback | None = None, on_epoch: StepCallback | None = None,
            stop_after_steps: int | None = None) -> list[dict[str, Any]]:
        """Train until ``config.epochs``; returns the per-epoch history.

        ``stop_after_steps`` (global steps) checkpoints and raises
        :class:`TrainingInterrupted` there, as a kill would (minus the lost steps).
        """
        cfg = self.config
        self.out_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.out_dir / "config.yaml", yaml.safe_dump(cfg.model_dump(), sort_keys=True))
        while self.epoch < cfg.epochs:
            hard = self.epoch >= cfg.stage2_start_epoch
            for group in self.optimizer.param_groups:
                group["lr"] = learning_rate(cfg, self.epoch)
            while self.step < cfg.steps_per_epoch:
                t0 = time.perf_counter()
                rng = np.random.default_rng([cfg.seed, self.epoch, self.step])
                batch = make_batch(self.data, self.sampler, rng, cfg.batch_size, hard, cfg.augment_yaw, self.device,
                                   cfg.hard_negative_fraction, damage=self.damage)
                out = self.train_step(batch)
                for k, val in out.items():
                    self.sums[k] += val
                self.sums["n"] += 1
                self.sums["time_s"] += time.perf_counter() - t0
                self.step += 1
                self.global_step += 1
                if on_step is not None:
                    on_step({"epoch": self.epoch, "step": self.step, "global_step": self.global_step,
                             "stage": 2 if hard else 1, **out})
                if self.global_step % cfg.checkpoint_every_steps == 0:
                    self.checkpoint()
                if stop_after_steps is not None and self.global_step >= stop_after_steps:
                    self.checkpoint()
                    raise TrainingInterrupted(f"stopped after {self.global_step} steps")
            row = self._end_epoch()
            if on_epoch is not None:
                on_epoch(row)
        return self.history

    def _end_epoch(self) -> dict[str, Any]:
        n = max(self.sums["n"], 1.0)
        row: dict[str, Any] = {"epoch": self.epoch + 1, "steps": self.global_step,
                               "lr": learning_rate(self.config, self.epoch)}
        for k in ("loss", "loss_place", "loss_yaw", "loss_aligned", "hard_fraction"):
            row[k] = self.sums[k] / n
        t0 = time.perf_counter()
        if self.val:
            row.update(validate(self.model, self.val, self.config, self.device))
        else:
            row.update({"val_recall_at_1": math.nan, "val_mean_yaw_error_deg": math.nan,
                        "val_median_yaw_error_deg": math.nan, "val_queries": 0.0})
        row["epoch_time_s"] = self.sums["time_s"] + (time.perf_counter() - t0)
        self.history.append(row)
        meta = {"training": {**self.data_info, "epochs": self.epoch + 1, "steps": self.global_step,
                             "config": self.config.model_dump(), "validation": row}}
        save_weights(self.model, self.out_dir / "model", meta)
        recall = row["val_recall_at_1"]
        # a best row without validation (no queries: NaN) is never kept over a later epoch: it is no choice
        better = (self.best is None or math.isnan(self.best["val_recall_at_1"])
                  or (not math.isnan(recall) and _rank(row) > _rank(self.best)))
        if better:
            self.best = dict(row)
            save_weights(self.model, self.out_dir / "best", meta)
        self.epoch += 1
        self.step = 0
        self.sums = self._zero_sums()
        self.checkpoint()
        write_csv(self.out_dir / "log.csv", self.history)
        try:
            plot_curves(self.history, self.out_dir / "curves.png")
        except Exception as exc:  # a plotting failure must not kill a training run
            log.warning("could not draw the curves: %s", exc)
        return row


def learning_rate(config: TrainConfig, epoch: int) -> float:
    """The learning rate of a (0-based) epoch: ``lr * lr_gamma ** (milestones passed)``."""
    return config.lr * config.lr_gamma ** sum(1 for m in config.lr_milestones if epoch >= m)


def _rank(row: dict[str, Any]) -> tuple[float, float]:
    """Order of validation rows: higher recall@1 first, then lower mean yaw error."""
    recall = row["val_recall_at_1"]
    yaw = row["val_mean_yaw_error_deg"]
    return (-1.0 if math.isnan(recall) else recall, 0.0 if math.isnan(yaw) else -yaw)


def write_csv(path: Path, history: list[dict[str, Any]]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CSV_FIELDS, extrasaction="ignore")
    w.writeheader()
    for row in history:
        w.writerow({k: (f"{row[k]:.6g}" if isinstance(row.get(k), float) else row.get(k)) for k in CSV_FIELDS})
    atomic_write_text(path, buf.getvalue())


def plot_curves(history: list[dict[str, Any]], path: Path) -> None:
    """Training losses, validation recall@1 and mean yaw error against the epoch, as a PNG."""
    fig = curves_figure(history)  # selects the Agg backend first
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def curves_figure(history: list[dict[str, Any]]) -> Any:
    """The figure of :func:`plot_curves` (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    ep = [r["epoch"] for r in history]
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    ax[0].plot(ep, [r["loss_place"] for r in history], "o-", label="place (triplet/contrastive)")
    ax[0].plot(ep, [r["loss_yaw"] for r in history], "s-", label="yaw")
    ax[0].set_xlabel("epoch"), ax[0].set_ylabel("mean train loss"), ax[0].legend(), ax[0].grid(alpha=0.3)
    ax[1].plot(ep, [100 * r["val_recall_at_1"] for r in history], "o-", color="C2")
    ax[1].set_xlabel("epoch"), ax[1].set_ylabel("validation recall@1 [%]"), ax[1].grid(alpha=0.3)
    ax[2].plot(ep, [r["val_mean_yaw_error_deg"] for r in history], "o-", color="C3", label="mean")
    ax[2].plot(ep, [r["val_median_yaw_error_deg"] for r in history], "s--", color="C4", label="median")
    ax[2].set_xlabel("epoch"), ax[2].set_ylabel("validation yaw error [deg]"), ax[2].legend(), ax[2].grid(alpha=0.3)
    for a in ax:  # epochs are whole numbers
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.tight_layout()
    return fig
