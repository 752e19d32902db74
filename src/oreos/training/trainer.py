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

The loop is here; the config, batches, validation, checkpoints and curves it uses
are in :mod:`~oreos.training.config`, :mod:`~oreos.training.batches`,
:mod:`~oreos.training.validation`, :mod:`~oreos.training.checkpoint` and
:mod:`~oreos.training.curves`.
"""

from __future__ import annotations

import importlib
import json
import logging
import math
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml

from oreos.errors import ConfigError, OreosError
from oreos.models.registry import build_model, has_yaw
from oreos.models.weights import load_weights, save_weights
from oreos.sensors.lookup import get_sensor
from oreos.storage.atomic import atomic_write_text
from oreos.training.augment import DamageAugment
from oreos.training.batches import Batch, TrainingSet, make_batch
from oreos.training.cache import CachedSequence
from oreos.training.checkpoint import load_checkpoint, save_checkpoint
from oreos.training.config import TrainConfig
from oreos.training.curves import plot_curves, write_csv
from oreos.training.losses import aligned_triplet_loss, contrastive_loss, triplet_loss
from oreos.training.sampling import TripletSampler
from oreos.training.validation import validate, validation_rank

log = logging.getLogger(__name__)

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
                                      config.cross_session_prob, config.same_world_negative_prob,
                                      train.scan_max_yaw_deg())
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
                  or (not math.isnan(recall) and validation_rank(row) > validation_rank(self.best)))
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


MOVED_NAMES: dict[str, str] = {
    **dict.fromkeys(("TrainConfig", "make_config", "load_config"), "oreos.training.config"),
    **dict.fromkeys(("TrainingSet", "to_tensor", "Batch", "make_batch", "describe"), "oreos.training.batches"),
    **dict.fromkeys(("split_map_queries", "validate"), "oreos.training.validation"),
    **dict.fromkeys(("save_checkpoint", "load_checkpoint"), "oreos.training.checkpoint"),
    **dict.fromkeys(("CSV_FIELDS", "write_csv", "plot_curves", "curves_figure"), "oreos.training.curves"),
}
"""Names of release 0.1's ``oreos.training.trainer`` that live in another module now. Importing one from here
still works for this release, with a :class:`DeprecationWarning` for those this module does not use itself."""


def __getattr__(name: str) -> Any:
    home = MOVED_NAMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(f"oreos.training.trainer.{name} moved to {home}; the old path goes in the next release",
                  DeprecationWarning, stacklevel=2)
    return getattr(importlib.import_module(home), name)
