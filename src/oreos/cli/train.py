"""``oreos train``: train a descriptor model, resumable, with validation each epoch."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import typer

from oreos.cli.common import console, handle_errors, on_interrupt, progress
from oreos.cli.options import MAX_THREADS, DataSensor, ForceOutput, PoseTopic, Topic, int_option
from oreos.errors import ConfigError
from oreos.training.limits import MAX_EPOCHS, MAX_STEPS  # the config's own bounds, from a module that imports nothing


def register(app: typer.Typer) -> None:
    @app.command("train")
    @handle_errors
    def train_cmd(
        data: list[Path] = typer.Option(..., "--data", "-d", help="Training world(s): a dataset folder, a KITTI root "
                                        "whose sequences/ are sessions of one world, or a ROS bag (with --topic, "
                                        "--pose-topic or --poses). Repeat for several."),
        out: Path = typer.Option(..., "--out", "-o", help="Run folder (checkpoints, log.csv, curves.png, weights). "
                                 "An existing run there is resumed; a folder holding files oreos did not make is refused."),
        config: Path | None = typer.Option(None, "--config", "-c", help="YAML training config (see configs/)."),
        arch: str | None = typer.Option(None, "--arch", help="Architecture: oreos, oreos-eq or locnet."),
        device: str | None = typer.Option(None, "--device", help="cpu or cuda."),
        epochs: int | None = int_option(None, "--epochs", lo=1, hi=MAX_EPOCHS, help="Number of epochs (overrides the "
                                        "config)."),
        val: list[Path] | None = typer.Option(None, "--val", help="Held-out validation world(s), same layout as --data "
                                              "(default: a split of --data: the end of each world's last session and "
                                              "every scan near it, kept 20 m from the training scans; recorded in "
                                              "RUN/validation_split.json)."),
        cache: Path | None = typer.Option(None, "--cache", help="Range-image cache folder (default RUN/cache)."),
        threads: int | None = int_option(None, "--threads", lo=1, hi=MAX_THREADS, help="Torch CPU threads "
                                         "(overrides the config)."),
        steps_per_epoch: int | None = int_option(None, "--steps-per-epoch", lo=1, hi=MAX_STEPS, help="Steps per "
                                                 "epoch (overrides the config)."),
        init: Path | None = typer.Option(None, "--init", help="Start from these weights (fine-tuning: a fresh optimizer "
                                         "and lr schedule); ignored when --out holds a run to resume."),
        force: ForceOutput = False,
        topic: Topic = None,
        pose_topic: PoseTopic = None,
        poses: Path = typer.Option(None, "--poses", help="Bag --data: a poses file (KITTI or TUM) matched by time."),
        sensor: DataSensor = None,
    ) -> None:
        """Train with the triplet (or contrastive) loss plus the yaw loss; validate each epoch on --val, or on a
        validation split of --data when --val is not given."""
        import torch

        from oreos.storage.outputs import check_output, claim
        from oreos.training.config import load_config

        cfg = load_config(config, {"arch": arch, "device": device, "epochs": epochs, "threads": threads,
                                   "steps_per_epoch": steps_per_epoch})
        torch.set_num_threads(cfg.threads)
        if out.exists() and not out.is_dir():
            raise ConfigError(f"--out {out}: exists and is not a folder")
        if sensor is not None:
            from oreos.sensors.lookup import get_sensor

            get_sensor(sensor)  # an unknown preset or a bad sensor file: one error line before anything is written
        from oreos.cli.build_map import dataset_options

        source = None
        if topic or pose_topic or poses is not None:
            sources = [dataset_options(d, topic, pose_topic, poses) for d in data]  # refuses them for a non-bag
            source = next((o for o in sources if o), None)
        inputs = [*data, *(val or []), config, init, poses]
        check_output(out, "train", force=force, inputs=inputs)
        with claim(out, "train", force=force, inputs=inputs):
            on_interrupt(f"the run in {out} is kept up to its last checkpoint; run the same command to resume it")
            _train(cfg, data, val, out, cache or out / "cache", init, source, sensor)


def _train(cfg: Any, data: list[Path], val: list[Path] | None, out: Path, cache_dir: Path, init: Path | None,
           source: dict[str, Any] | None = None, sensor: str | None = None) -> None:
    """Cache the worlds, then train (resuming a run in ``out``), with progress bars."""
    from oreos.training.data import load_worlds
    from oreos.training.batches import TrainingSet
    from oreos.training.trainer import Trainer

    with progress() as bar:
        task = bar.add_task("caching range images", total=None, info="")

        def cb(label: str, done: int, total: int) -> None:
            bar.update(task, total=total, completed=done, info=label)

        train_seqs, train_info, lidars = load_worlds(data, cfg.sensor, cache_dir, cb, source=source, data_sensor=sensor)
        val_seqs, val_info, _ = load_worlds(val or [], cfg.sensor, cache_dir, cb, data_sensor=sensor)
    info: dict[str, Any] = {"train_worlds": train_info, "val_worlds": val_info, "sensor": cfg.sensor}
    if sensor:
        from oreos.sensors.lookup import get_sensor

        info["data_sensor"] = get_sensor(sensor).name
    if not val:
        train_seqs, val_seqs, info["validation_split"] = _split(train_seqs, train_info, out)
    from oreos.sensors.lookup import get_sensor
    from oreos.training.data import lidar_traits

    image = get_sensor(cfg.sensor)
    traits = [lidar_traits(lidar, image) for lidar in lidars]  # one a world
    train_set = TrainingSet([s for s, _ in train_seqs], [g for _, g in train_seqs],
                            beam_rows=[traits[g][0] for _, g in train_seqs],
                            positive_max_yaw_deg=[traits[g][1] for _, g in train_seqs])
    trainer = Trainer(cfg, train_set, out, val=val_seqs, data_info=info, init_weights=init)
    console.print(
        f"training [bold]{cfg.arch}[/] on {len(train_set.pool)} scans of {len(data)} world(s), "
        f"{len(trainer.sampler.anchors)} anchors; validation on {sum(len(s) for s, _ in val_seqs)} scans"
        + (f"; resuming at epoch {trainer.epoch + 1}, step {trainer.step}" if trainer.resumed else "")
    )
    warned: list[bool] = []
    total = cfg.epochs * cfg.steps_per_epoch
    with progress() as bar:
        task = bar.add_task("training", total=total, completed=trainer.global_step, info="")

        def on_step(s: dict) -> None:
            bar.update(task, completed=s["global_step"],
                       info=f"ep {s['epoch'] + 1} st{s['stage']} loss {s['loss']:.3f} "
                            f"place {s['loss_place']:.3f} yaw {s['loss_yaw']:.3f}")

        def on_epoch(row: dict) -> None:
            r, y = row["val_recall_at_1"], row["val_mean_yaw_error_deg"]
            bar.console.print(
                f"epoch {row['epoch']}: loss {row['loss']:.4f} (place {row['loss_place']:.4f}, "
                f"yaw {row['loss_yaw']:.4f})"
                + ("" if math.isnan(r) else f", val recall@1 {100 * r:.1f}% of {int(row['val_queries'])}")
                + ("" if math.isnan(y) else f", mean yaw error {y:.2f} deg")
            )
            if not row["val_queries"] and not warned:
                warned.append(True)
                bar.console.print(f"[yellow]warning:[/] validation has no queries (no validation scan of a later "
                                  f"session or pass has one of the first within {cfg.val_radius_m:g} m): no epoch "
                                  "is chosen by validation", highlight=False)

        trainer.run(on_step=on_step, on_epoch=on_epoch)
    chosen = trainer.best is not None and bool(trainer.best.get("val_queries"))
    best = (f"{out / 'best.safetensors'} (best val, epoch {trainer.best['epoch']})" if chosen and trainer.best
            else f"{out / 'best.safetensors'} (the last too: validation had no queries)")
    console.print(f"done: weights {out / 'model.safetensors'} (last), {best}, log {out / 'log.csv'}, "
                  f"curves {out / 'curves.png'}", highlight=False)


def _split(train_seqs: list[Any], train_info: list[dict[str, Any]], out: Path) -> tuple[list[Any], list[Any], dict]:
    """The validation split of the training data (no --val), said and recorded in ``out/validation_split.json``."""
    import json

    from oreos.storage.atomic import atomic_write_text
    from oreos.training.val_split import split_validation

    train_seqs, val_seqs, record = split_validation(train_seqs, [w["name"] for w in train_info])
    atomic_write_text(out / "validation_split.json", json.dumps(record, indent=1) + "\n")
    if "skipped" in record:
        console.print(f"[yellow]warning:[/] no --val and no validation split: {record['skipped']}; every scan "
                      "trains and nothing validates (give --val WORLD)", highlight=False, soft_wrap=True)
        return train_seqs, val_seqs, record
    n_val, n_train = sum(len(s) for s, _ in val_seqs), sum(len(s) for s, _ in train_seqs)
    stretches = ", ".join(f"{w['world']}/{w['stretch']['session']} frames "
                          + ",".join(f"{a}-{b}" for a, b in w["stretch"]["frames"]) for w in record["worlds"])
    console.print(f"no --val: validation is the end of the last session of each world ({stretches}) and every scan "
                  f"within {record['area_m']:g} m of it: {n_val} scans; {n_train} scans farther than "
                  f"{record['gap_m']:g} m train; recorded in {out / 'validation_split.json'}",
                  highlight=False, soft_wrap=True)
    return train_seqs, val_seqs, record
