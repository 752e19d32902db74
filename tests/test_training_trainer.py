"""The trainer: a tiny model on tiny synthetic data; resume after interruption, config errors, CLI."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from conftest import synthetic_scan
from oreos.errors import ConfigError, WeightsError
from oreos.geometry import se2_to_matrix
from oreos.models.weights import load_weights
from oreos.training.cache import CachedSequence
from oreos.training.sampling import TripletSampler
from oreos.training.batches import TrainingSet, make_batch
from oreos.training.config import load_config, make_config
from oreos.training.trainer import Trainer, TrainingInterrupted, learning_rate
from oreos.training.validation import validate

TINY = {"channels": [2, 4, 4], "pools": [[1, 2], [2, 2], [2, 2]], "fc_hidden": 16, "yaw_hidden": 8}
ROWS, COLS = 8, 32


def tiny_config(**kw):
    base = dict(arch="oreos", image_rows=ROWS, image_cols=COLS, arch_options=TINY, batch_size=4,
                epochs=2, steps_per_epoch=3, checkpoint_every_steps=2, stage2_start_epoch=1, seed=3)
    base.update(kw)
    return make_config(base)


def world_sessions(seed: int = 0, n: int = 24, step_m: float = 0.5) -> list[CachedSequence]:
    """Two sessions along a line; a place's image is a fixed random texture rolled by the heading."""
    g = np.random.default_rng(seed)
    textures = g.integers(1000, 60000, size=(int(n * step_m) + 2, ROWS, COLS), dtype=np.uint16)
    seqs = []
    for s, yaw in enumerate((0.0, 90.0)):
        xs = np.arange(n) * step_m
        poses = np.array([se2_to_matrix(x, 0.2 * s, yaw) for x in xs])
        shift = int(round(yaw / (360 / COLS)))
        imgs = np.stack([np.roll(textures[int(x)], shift, axis=-1) for x in xs])
        seqs.append(CachedSequence(f"s{s}", imgs, poses, list(range(n)), xs.copy()))
    return seqs


def tiny_set(seed: int = 0) -> TrainingSet:
    seqs = world_sessions(seed)
    return TrainingSet(seqs, [0, 0])


def test_several_lidars_in_one_training_set(tmp_path):
    """Each sequence's own LiDAR: its beam rows reach the rings damage of its anchors, a limited field of view
    limits its positives' yaw; a simulated world's LiDAR comes from its simulation.json."""
    from oreos.training.augment import DamageAugment
    from oreos.training.data import lidar_traits, world_lidar

    from oreos.sensors import get_sensor

    (tmp_path / "simulation.json").write_text(json.dumps({"kind": "oreos-sim", "sensor": "avia"}))
    assert world_lidar(tmp_path, []).name == "avia"
    assert world_lidar(tmp_path, [], data_sensor="os1-64").name == "os1-64"
    assert world_lidar(tmp_path / "nothing", []).name == "hdl64"
    rows_avia, yaw_avia = lidar_traits(get_sensor("avia"), get_sensor("hdl64"))
    rows_vlp, yaw_vlp = lidar_traits(get_sensor("vlp16"), get_sensor("hdl64"))
    assert yaw_avia == pytest.approx(35.2) and math.isinf(yaw_vlp) and len(rows_vlp) == 16
    seqs = world_sessions()
    with pytest.raises(ConfigError, match="one beam_rows entry per sequence"):
        TrainingSet(seqs, [0, 0], beam_rows=[rows_vlp])
    rows = [np.array([1, 3, 5, 7]), np.array([0, 2, 4, 6])]
    data = TrainingSet(seqs, [0, 0], beam_rows=rows, positive_max_yaw_deg=[math.inf, 35.0])
    n = len(seqs[0])
    got = data.scan_beam_rows(np.array([0, n, n - 1]))
    assert [list(r) for r in got] == [list(rows[0]), list(rows[1]), list(rows[0])]
    assert list(data.scan_max_yaw_deg()[[0, n]]) == [math.inf, 35.0]
    sampler = TripletSampler(data.pool, 1.5, (2.0, 5.0), positive_max_yaw_deg=data.scan_max_yaw_deg())
    for a in range(n, 2 * n):  # session 1 faces 90 deg from session 0: a limited field keeps its own session
        assert (data.pool.session[sampler.positives[a]] == 1).all()
    assert any((data.pool.session[sampler.positives[a]] == 1).any() for a in range(n))
    damage = DamageAugment(prob=1.0, max_range_m=80.0, beam_rows=np.arange(ROWS), kinds=("rings",))
    b = make_batch(data, sampler, np.random.default_rng(2), 16, hard=False, augment=False, damage=damage)
    t = sampler.sample(np.random.default_rng(2), 16, hard=False)
    anchors = b.images[:16, 0].numpy()
    for k, a in enumerate(t.anchor):
        own = rows[int(data.sequence_of[a])]  # only rows of the anchor's own LiDAR can have been emptied
        emptied = (anchors[k] == 0).all(axis=1) & (data.images_u16[a] > 0).any(axis=1)
        assert set(np.flatnonzero(emptied)) <= set(own.tolist()) and emptied.any()


def test_batch_targets_include_augmentation():
    torch.set_num_threads(1)
    data = tiny_set()
    sampler = TripletSampler(data.pool, 1.5, (2.0, 5.0))
    b = make_batch(data, sampler, np.random.default_rng(0), 6, hard=False, augment=True)
    assert b.images.shape == (18, 1, ROWS, COLS) and b.images.dtype == torch.float32
    assert 0 <= float(b.images.min()) and float(b.images.max()) <= 1
    # recompute the target by hand: pose yaw difference (0 or +-90) plus the rolls in degrees
    t = sampler.sample(np.random.default_rng(0), 6, hard=False)  # same RNG stream -> same triplets
    yaw = np.degrees(np.arctan2(data.pool.poses[:, 1, 0], data.pool.poses[:, 0, 0]))
    deg_per_col = 360 / COLS
    hand = yaw[t.anchor] - yaw[t.positive] + (b.shifts[0] - b.shifts[1]) * deg_per_col
    hand = (hand + 180) % 360 - 180
    assert np.allclose(b.yaw_target_deg.numpy(), hand, atol=1e-4)
    # and the anchor image is its cached image rolled by its shift
    a0 = np.roll(data.images_u16[t.anchor[0]], b.shifts[0, 0], axis=-1) / 65535.0
    assert np.allclose(b.images[0, 0].numpy(), a0, atol=1e-6)


def run_to_end(out: Path, stop: int | None = None) -> Trainer:
    trainer = Trainer(tiny_config(), tiny_set(), out, val=[(s, 0) for s in world_sessions(5)])
    if stop is None:
        trainer.run()
    else:
        with pytest.raises(TrainingInterrupted):
            trainer.run(stop_after_steps=stop)
    return trainer


def test_resume_after_interruption_gives_identical_weights(tmp_path):
    torch.set_num_threads(1)
    straight = run_to_end(tmp_path / "a")
    run_to_end(tmp_path / "b", stop=4)  # killed in epoch 2, step 1
    ckpt = json.loads((tmp_path / "b" / "checkpoint.json").read_text())
    assert (ckpt["epoch"], ckpt["step"], ckpt["global_step"]) == (1, 1, 4)
    resumed = Trainer(tiny_config(), tiny_set(), tmp_path / "b", val=[(s, 0) for s in world_sessions(5)])
    assert resumed.resumed and resumed.global_step == 4
    resumed.run()
    sa, sb = straight.model.state_dict(), resumed.model.state_dict()
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    assert len(resumed.history) == 2
    for k in ("loss", "val_recall_at_1"):
        assert straight.history[-1][k] == resumed.history[-1][k]
    # outputs: csv, curves, last + best weights
    rows = list(csv.DictReader((tmp_path / "b" / "log.csv").open()))
    assert [r["epoch"] for r in rows] == ["1", "2"]
    assert (tmp_path / "b" / "curves.png").stat().st_size > 1000
    m = load_weights(tmp_path / "b" / "model.safetensors", arch="oreos")
    info = json.loads((tmp_path / "b" / "model.json").read_text())
    assert info["training_data"]["epochs"] == 2
    assert m.config.rows == ROWS
    assert (tmp_path / "b" / "best.json").is_file()


def test_resume_refuses_other_config(tmp_path):
    torch.set_num_threads(1)
    run_to_end(tmp_path / "r", stop=2)
    with pytest.raises(ConfigError, match=r"different config \(differs in \['margin'\]\)"):
        Trainer(tiny_config(margin=0.9), tiny_set(), tmp_path / "r")
    # more epochs is fine
    t = Trainer(tiny_config(epochs=3), tiny_set(), tmp_path / "r")
    assert t.resumed


def test_stage2_hard_negatives_used_in_later_epochs(tmp_path):
    torch.set_num_threads(1)
    t = run_to_end(tmp_path / "h")
    assert t.history[0]["hard_fraction"] == 0.0
    assert t.history[1]["hard_fraction"] == 1.0


def test_stage2_hard_fraction_and_lr_schedule(tmp_path):
    torch.set_num_threads(1)
    cfg = tiny_config(epochs=3, hard_negative_fraction=0.5, lr_milestones=[1, 2], lr_gamma=0.5)
    assert [learning_rate(cfg, e) for e in range(4)] == [0.001, 0.0005, 0.00025, 0.00025]
    t = Trainer(cfg, tiny_set(), tmp_path / "f")
    t.run()
    assert [r["hard_fraction"] for r in t.history] == [0.0, 0.5, 0.5]  # 2 of 4 per batch
    assert [r["lr"] for r in t.history] == [0.001, 0.0005, 0.00025]
    assert t.optimizer.param_groups[0]["lr"] == 0.00025
    header = (tmp_path / "f" / "log.csv").read_text().splitlines()[0]
    assert header.endswith(",lr")


def test_validation_metrics_range_and_perfect_case():
    torch.set_num_threads(1)
    cfg = tiny_config()
    seqs = world_sessions(2)
    t = Trainer(cfg, tiny_set(), Path("unused"))
    out = validate(t.model, [(s, 0) for s in seqs], cfg)
    assert out["val_queries"] > 0 and 0 <= out["val_recall_at_1"] <= 1
    assert 0 <= out["val_mean_yaw_error_deg"] <= 180

    class Oracle(torch.nn.Module):
        """v = the place's texture id, w = the heading: recall 1, yaw error 0."""

        has_yaw = True

        def forward(self, x):
            flat = x.flatten(1)
            # roll-invariant place code: sorted pixel values; w: the roll that aligns with texture
            v = torch.nn.functional.normalize(flat.sort(dim=1).values, dim=1)
            return v, x[:, 0]

        def estimate_yaw(self, w_q, w_m):
            cols = w_q.shape[-1]
            scores = torch.stack([(torch.roll(w_m, k, dims=-1) - w_q).abs().sum(dim=(1, 2)) for k in range(cols)], 1)
            k = scores.argmin(dim=1).float()
            deg = k * 360.0 / cols
            return torch.remainder(deg + 180, 360) - 180, torch.ones_like(deg)

    perfect = validate(Oracle(), [(s, 0) for s in seqs], cfg)
    assert perfect["val_recall_at_1"] == 1.0
    assert perfect["val_mean_yaw_error_deg"] == pytest.approx(0.0, abs=1e-4)


def test_model_without_yaw_skips_yaw_loss(tmp_path):
    t = Trainer(tiny_config(epochs=1, steps_per_epoch=1), tiny_set(), tmp_path / "n")
    t.model.has_yaw = False
    from oreos.models.registry import has_yaw

    assert not has_yaw(t.model)
    t.use_yaw = False
    t.run()
    assert t.history[0]["loss_yaw"] == 0.0 and math.isnan(t.history[0]["val_mean_yaw_error_deg"])


def test_contrastive_loss_trains(tmp_path):
    t = Trainer(tiny_config(epochs=1, steps_per_epoch=2, loss="contrastive", yaw_weight=0.0), tiny_set(), tmp_path / "c")
    t.run()
    assert t.history[0]["loss_place"] > 0 and t.history[0]["loss_yaw"] == 0.0


def test_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="margin: Input should be greater than 0"):
        make_config({"margin": -1})
    with pytest.raises(ConfigError, match="lossy: Extra inputs are not permitted"):
        make_config({"lossy": "triplet"})
    with pytest.raises(ConfigError, match="loss: Input should be 'triplet' or 'contrastive'"):
        make_config({"loss": "hinge"})
    with pytest.raises(ConfigError, match=r"inner radius 1.0 must not be inside"):
        make_config({"hard_negative_ring_m": [1.0, 5.0]})
    bad = tmp_path / "bad.yaml"
    bad.write_text("margin: [1, 2\n")
    with pytest.raises(ConfigError, match="bad.yaml is not valid YAML"):
        load_config(bad)
    bad.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        load_config(bad)
    with pytest.raises(ConfigError, match="config file .*missing.yaml not found"):
        load_config(tmp_path / "missing.yaml")
    ok = tmp_path / "ok.yaml"
    ok.write_text("epochs: 3\nmargin: 0.3\n")
    cfg = load_config(ok, {"epochs": 7, "arch": None})
    assert cfg.epochs == 7 and cfg.margin == 0.3 and cfg.arch == "oreos"
    with pytest.raises(ConfigError, match="unknown architecture 'nope'"):
        Trainer(tiny_config(arch="nope"), tiny_set(), tmp_path / "x")
    with pytest.raises(ConfigError, match="sensor: unknown sensor"):
        tiny_config(sensor="lidar9").model_cfg()


def test_image_size_mismatch(tmp_path):
    with pytest.raises(ConfigError, match="training images are 8x32 but"):
        Trainer(tiny_config(image_cols=64), tiny_set(), tmp_path / "x")


def test_shipped_configs_parse():
    root = Path(__file__).resolve().parents[1] / "configs"
    files = sorted(root.glob("*.yaml"))
    assert files, "configs/*.yaml missing"
    for f in files:
        load_config(f)


def write_kitti_world(root: Path, n: int = 10) -> None:
    """A tiny simulated-style KITTI root: two sessions of one world in one pose frame."""
    for s in range(2):
        seq = root / "sequences" / f"{s:02d}"
        (seq / "velodyne").mkdir(parents=True)
        (seq / "calib.txt").write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n")
        (seq / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(n)))
        lines = []
        for i in range(n):
            synthetic_scan(3000, seed=i).tofile(seq / "velodyne" / f"{i:06d}.bin")
            T = se2_to_matrix(0.5 * i, 0.3 * s, 0.0)
            lines.append(" ".join(f"{v:.6e}" for v in T[:3].reshape(-1)))
        (root / "poses").mkdir(exist_ok=True)
        (root / "poses" / f"{s:02d}.txt").write_text("\n".join(lines) + "\n")


def test_cli_train_end_to_end_and_resume(tmp_path):
    from oreos.cli.main import app

    write_kitti_world(tmp_path / "world")
    write_kitti_world(tmp_path / "val")
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(json.dumps({"arch_options": {"channels": [2, 2, 2], "pools": [[2, 4], [2, 5], [2, 5]],
                                                "fc_hidden": 8, "yaw_hidden": 4},
                               "batch_size": 2, "steps_per_epoch": 2, "epochs": 1, "seed": 1}))
    run = tmp_path / "run"
    args = ["train", "--data", str(tmp_path / "world"), "--out", str(run), "--config", str(cfg),
            "--val", str(tmp_path / "val")]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "val recall@1" in text and "mean yaw error" in text
    assert list(run.glob("cache/*.npy")) and (run / "model.safetensors").is_file()
    # a second call with more epochs resumes (and reuses the cache)
    res = CliRunner().invoke(app, args + ["--epochs", "2"])
    assert res.exit_code == 0, res.output
    assert "resuming at epoch 2" in " ".join(res.output.split())
    assert len(list(csv.DictReader((run / "log.csv").open()))) == 2
    # --init fine-tunes a new run from those weights
    res = CliRunner().invoke(app, args[:4] + [str(tmp_path / "ft"), *args[5:], "--init", str(run / "model.safetensors")])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "ft" / "model.json").read_text())
    assert info["training_data"]["init_weights"]["steps"] == 4
    res = CliRunner().invoke(app, args[:4] + [str(tmp_path / "ft2"), *args[5:], "--init", str(tmp_path / "none")])
    assert res.exit_code == 1 and "none.safetensors not found" in res.output and "Traceback" not in res.output
    # errors are one line, exit 1
    res = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "nope"), "--out", str(run)])
    assert res.exit_code == 1 and "no such data folder" in res.output


def test_kill_between_tensor_and_json_write_still_resumes(tmp_path, monkeypatch):
    """A crash after the new tensors are written but before the JSON leaves a consistent pair."""
    torch.set_num_threads(1)
    import oreos.training.checkpoint as tr

    run_to_end(tmp_path / "k", stop=2)
    before = json.loads((tmp_path / "k" / "checkpoint.json").read_text())
    t = Trainer(tiny_config(), tiny_set(), tmp_path / "k")

    def crash(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tr, "atomic_write_json", crash)
    with pytest.raises(KeyboardInterrupt):
        t.run(stop_after_steps=3)
    monkeypatch.undo()
    assert json.loads((tmp_path / "k" / "checkpoint.json").read_text())["global_step"] == before["global_step"]
    again = Trainer(tiny_config(), tiny_set(), tmp_path / "k")
    assert again.resumed and again.global_step == 2


def test_a_second_checkpoint_at_the_same_step_cut_before_its_json_still_resumes(tmp_path, monkeypatch):
    """The end of an epoch checkpoints again at the step a step's checkpoint was just written at; with other tensors
    and a Ctrl-C before its JSON, the JSON's own tensors are still there and match."""
    torch.set_num_threads(1)
    import oreos.training.checkpoint as tr

    run_to_end(tmp_path / "s", stop=2)
    t = Trainer(tiny_config(), tiny_set(), tmp_path / "s")
    with torch.no_grad():
        next(t.model.parameters()).add_(1.0)  # other tensors at the same global step

    def crash(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(tr, "atomic_write_json", crash)
    with pytest.raises(KeyboardInterrupt):
        t.checkpoint()
    monkeypatch.undo()
    again = Trainer(tiny_config(), tiny_set(), tmp_path / "s")  # loads and checks the tensors' SHA-256
    assert again.resumed and again.global_step == 2


def test_corrupt_checkpoint_is_named(tmp_path):
    torch.set_num_threads(1)
    run_to_end(tmp_path / "c", stop=2)
    meta = json.loads((tmp_path / "c" / "checkpoint.json").read_text())
    st = tmp_path / "c" / meta["tensors_file"]
    st.write_bytes(st.read_bytes()[:100])

    with pytest.raises(WeightsError, match="corrupt or truncated"):
        Trainer(tiny_config(), tiny_set(), tmp_path / "c")


def test_validation_fixed_rotation_oracle():
    cfg = tiny_config()
    seqs = world_sessions(4)

    class Oracle(torch.nn.Module):
        has_yaw = True

        def forward(self, x):
            return torch.nn.functional.normalize(x.flatten(1).sort(dim=1).values, dim=1), x[:, 0]

        def estimate_yaw(self, w_q, w_m):
            cols = w_q.shape[-1]
            scores = torch.stack([(torch.roll(w_m, k, dims=-1) - w_q).abs().sum(dim=(1, 2)) for k in range(cols)], 1)
            deg = scores.argmin(dim=1).float() * 360.0 / cols
            return torch.remainder(deg + 180, 360) - 180, torch.ones_like(deg)

    for rot in (0.0, 45.0, 180.0):
        out = validate(Oracle(), [(s, 0) for s in seqs], cfg, query_rotation_deg=rot)
        assert out["val_recall_at_1"] == 1.0 and out["val_mean_yaw_error_deg"] == pytest.approx(0.0, abs=1e-4)


def test_init_weights_fine_tunes_from_an_earlier_run(tmp_path):
    torch.set_num_threads(1)
    first = run_to_end(tmp_path / "first")
    src = tmp_path / "first" / "model.safetensors"
    # before any step the model holds exactly the initial weights; the data info names them
    t = Trainer(tiny_config(seed=9), tiny_set(), tmp_path / "ft", init_weights=src)
    for k, v in first.model.state_dict().items():
        assert torch.equal(t.model.state_dict()[k], v), k
    assert t.data_info["init_weights"]["path"] == str(src)
    assert t.data_info["init_weights"]["steps"] == first.global_step
    assert not t.resumed and t.global_step == 0
    t.run()
    info = json.loads((tmp_path / "ft" / "model.json").read_text())
    assert info["training_data"]["init_weights"]["weights_sha256"] == json.loads(
        (tmp_path / "first" / "model.json").read_text())["weights_sha256"]
    # a second fine-tuning from those weights records the whole lineage
    t2 = Trainer(tiny_config(seed=9), tiny_set(), tmp_path / "ft2", init_weights=tmp_path / "ft" / "model.safetensors")
    assert t2.data_info["init_weights"]["init_weights"]["path"] == str(src)
    assert t2.data_info["init_weights"]["steps"] == t.global_step
    # a resumed fine-tuning run keeps its own state; --init is then ignored
    again = Trainer(tiny_config(seed=9, epochs=3), tiny_set(), tmp_path / "ft", init_weights=src)
    assert again.resumed and again.global_step == t.global_step


def test_init_weights_of_another_model_is_refused(tmp_path):
    torch.set_num_threads(1)
    run_to_end(tmp_path / "first")
    other = {**TINY, "fc_hidden": 12}
    with pytest.raises(ConfigError, match=r"--init .*model\.safetensors: its model .* differs from the config's"):
        Trainer(tiny_config(arch_options=other), tiny_set(), tmp_path / "x", init_weights=tmp_path / "first" / "model.safetensors")
    assert not (tmp_path / "x" / "checkpoint.json").exists()
    with pytest.raises(WeightsError, match="not found"):
        Trainer(tiny_config(), tiny_set(), tmp_path / "y", init_weights=tmp_path / "nope.safetensors")


def test_cli_train_from_a_ros_bag_with_poses_from_a_topic(tmp_path):
    """One command trains on a bag: scans of its PointCloud2 topic, poses of its Odometry topic, a split of it."""
    pytest.importorskip("rosbags")
    from oreos.cli.main import app
    from oreos.io.bag_writer import scans_bag

    n = 40
    scans = [synthetic_scan(3000, seed=i) for i in range(n)]
    poses = [se2_to_matrix(1.0 * i, 0.0, 0.0) for i in range(n)]  # a 39 m drive: room for a validation area
    bag = scans_bag(tmp_path / "drive.bag", "ros1", scans, [1_700_000_000_000_000_000 + i * 100_000_000
                                                              for i in range(n)], poses)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(json.dumps({"arch_options": {"channels": [2, 2, 2], "pools": [[2, 4], [2, 5], [2, 5]],
                                                "fc_hidden": 8, "yaw_hidden": 4},
                               "batch_size": 2, "steps_per_epoch": 2, "epochs": 1, "seed": 1}))
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["train", "--data", str(bag), "--topic", "/velodyne_points", "--pose-topic", "/odom",
                                   "--out", str(run), "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    info = json.loads((run / "model.json").read_text())
    assert info["training_data"]["train_worlds"][0]["frames"] == n  # every scan of the bag, with its pose
    assert (run / "validation_split.json").is_file()
    # the bag options are refused for data that is not a bag
    write_kitti_world(tmp_path / "world")
    res = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "world"), "--topic", "/points",
                                   "--out", str(tmp_path / "r2"), "--config", str(cfg)])
    assert res.exit_code == 1 and "are for ROS bags" in res.output


def test_names_moved_out_of_the_trainer_module_still_import_with_a_warning():
    import oreos.training.config as config_module
    import oreos.training.curves as curves_module

    with pytest.warns(DeprecationWarning, match="make_config moved to oreos.training.config"):
        from oreos.training.trainer import make_config as old
    assert old is config_module.make_config
    with pytest.warns(DeprecationWarning, match="curves_figure moved to oreos.training.curves"):
        from oreos.training.trainer import curves_figure as old_figure
    assert old_figure is curves_module.curves_figure
    with pytest.raises(ImportError):
        from oreos.training.trainer import no_such_name  # noqa: F401


def test_a_checkpoint_removes_only_oreos_own_earlier_tensor_files(tmp_path):
    """Earlier checkpoints go by their exact oreos names (``checkpoint-<step>-<sha12>.safetensors``); a file of the
    user's whose name merely starts the same way stays (it went with the old ``checkpoint*`` pattern)."""
    from oreos.training.checkpoint import OWN_CHECKPOINT, save_checkpoint

    torch.set_num_threads(1)
    run = tmp_path / "run"
    run.mkdir()
    model = torch.nn.Linear(2, 2)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)
    mine = run / "checkpoint-mine.safetensors"
    mine.write_bytes(b"u")
    save_checkpoint(run, model, opt, {"global_step": 1})
    first = json.loads((run / "checkpoint.json").read_text())["tensors_file"]
    with torch.no_grad():
        model.weight.add_(1.0)
    save_checkpoint(run, model, opt, {"global_step": 2})
    second = json.loads((run / "checkpoint.json").read_text())["tensors_file"]
    assert first != second and OWN_CHECKPOINT.fullmatch(first) and OWN_CHECKPOINT.fullmatch(second)
    assert not (run / first).exists() and (run / second).is_file()
    assert mine.read_bytes() == b"u"
