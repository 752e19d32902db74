"""oreos train without --val: a validation split of the training data itself, recorded; no queries: a warning."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.geometry import se2_to_matrix
from oreos.training.cache import CachedSequence
from oreos.training.curves import curves_figure
from oreos.training.val_split import SplitConfig, split_validation
from test_training_trainer import write_kitti_world


def _line(name: str, n: int, y_m: float = 0.0, reverse: bool = False) -> CachedSequence:
    """``n`` scans 1 m apart along x (0 .. n-1 m), frame ids 0..n-1; images hold their x."""
    xs = np.arange(n, dtype=np.float64)[::-1] if reverse else np.arange(n, dtype=np.float64)
    poses = np.stack([se2_to_matrix(x, y_m, 0.0) for x in xs])
    images = np.broadcast_to(xs.astype(np.uint16)[:, None, None], (n, 2, 4)).copy()
    return CachedSequence(name, images, poses, list(range(n)), None)


def test_the_end_of_the_last_session_and_every_scan_near_it_validate_far_scans_train():
    s0, s1 = _line("s0", 100), _line("s1", 100, y_m=0.5, reverse=True)  # s1 drives back: its end is x = 14..0
    train, val, record = split_validation([(s0, 0), (s1, 0)], ["town"], SplitConfig(0.15, area_m=3.0, gap_m=20.0))
    # stretch: s1's last 15 frames (ids 85..99) at x = 14..0, y = 0.5; validation within 3 m of one:
    # s0 (y = 0) up to x = 14 + sqrt(9 - 0.25) = 16.96 (17 scans), s1 up to x = 17 (18 scans)
    assert record["worlds"][0]["stretch"] == {"session": "s1", "frames": [[85, 99]]}
    assert [(s.name, len(s), g) for s, g in val] == [("s0", 17, 0), ("s1", 18, 0)]
    assert sorted(val[0][0].images_u16[:, 0, 0].tolist()) == list(range(17))
    # training: farther than 20 m from every stretch pose: s0 from x = 14 + sqrt(400 - 0.25) = 33.99, s1 beyond 34
    assert [(s.name, len(s)) for s, _ in train] == [("s0", 66), ("s1", 65)]
    assert train[0][0].images_u16[:, 0, 0].min() == 34 and train[1][0].images_u16[:, 0, 0].min() == 35
    sessions = record["worlds"][0]["sessions"]
    assert [(d["train"], d["validation"], d["unused"]) for d in sessions] == [(66, 17, 17), (65, 18, 17)]
    assert sessions[0]["validation_frames"] == [[0, 16]] and sessions[1]["validation_frames"] == [[82, 99]]
    # no scan of a training subset lies within 20 m of a validation one
    far = min(np.hypot(*(a.poses[:, None, :2, 3] - b.poses[None, :, :2, 3]).transpose(2, 0, 1)).min()
              for a, _ in train for b, _ in val)
    assert far > 20.0 - 3.0


def test_an_area_too_small_to_split_trains_on_all_of_it_and_says_why():
    seqs = [(_line("s0", 10), 0)]
    train, val, record = split_validation(seqs, ["tiny"])
    assert train == seqs and val == [] and "no training scan would be left farther than 20 m" in record["skipped"]


def test_training_curves_tick_whole_epochs():
    rows = [{"epoch": e, "loss_place": 1.0 / e, "loss_yaw": 0.5, "val_recall_at_1": 0.5, "val_mean_yaw_error_deg": 3.0,
             "val_median_yaw_error_deg": 2.0} for e in (1, 2, 3)]
    fig = curves_figure(rows)
    fig.canvas.draw()
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        ticks = [t for t in ax.get_xticks() if lo <= t <= hi]
        assert ticks and all(float(t).is_integer() for t in ticks), ticks


def _config(path: Path, **extra: object) -> Path:
    path.write_text(json.dumps({"arch_options": {"channels": [2, 2, 2], "pools": [[2, 4], [2, 5], [2, 5]],
                                                 "fc_hidden": 8, "yaw_hidden": 4},
                                "batch_size": 2, "steps_per_epoch": 2, "epochs": 1, "seed": 1, **extra}))
    return path


def test_cli_train_without_val_splits_records_and_validates(tmp_path):
    write_kitti_world(tmp_path / "world", n=60)  # two drives along a 30 m line, 0.3 m apart
    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "world"), "--out", str(run),
                                   "--config", str(_config(tmp_path / "tiny.yaml"))])
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert "no --val: validation is the end of the last session" in text and "validation_split.json" in text
    record = json.loads((run / "validation_split.json").read_text())
    # the last 15 % of session 01 (60 frames: 9, ids 51..59, x = 25.5..29.5 m) and every scan within 3 m of it:
    # x >= 22.5 on its own line, x >= 25.5 - sqrt(9 - 0.09) = 22.52 on session 00's, 0.3 m beside it
    assert record["worlds"][0]["stretch"] == {"session": "kitti-01", "frames": [[51, 59]]}
    assert [d["validation_frames"] for d in record["worlds"][0]["sessions"]] == [[[46, 59]], [[45, 59]]]
    assert [d["train"] for d in record["worlds"][0]["sessions"]] == [12, 11]  # x < 25.5 - 20 (-0.002 beside)
    assert "val recall@1" in text and "(best val, epoch 1)" in text and "warning" not in text
    meta = json.loads((run / "model.json").read_text())
    assert meta["training_data"]["validation_split"]["worlds"][0]["stretch"]["session"] == "kitti-01"
    # the same command with more epochs resumes the run (its split file is the run's own), with the same split
    res = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "world"), "--out", str(run),
                                   "--config", str(tmp_path / "tiny.yaml"), "--epochs", "2"])
    assert res.exit_code == 0, res.output
    assert "resuming at epoch 2" in " ".join(res.output.split())
    assert json.loads((run / "validation_split.json").read_text()) == record


def test_cli_train_warns_when_validation_has_no_queries_and_names_no_best_epoch(tmp_path):
    write_kitti_world(tmp_path / "world", n=60)  # of which only session 00
    run = tmp_path / "run"
    cfg = _config(tmp_path / "tiny.yaml", val_radius_m=0.1, epochs=2)  # no validation scan within 0.1 m of another
    res = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "world" / "sequences" / "00"), "--out", str(run),
                                   "--config", str(cfg)])
    assert res.exit_code == 0, res.output
    text = " ".join(res.output.split())
    assert text.count("warning: validation has no queries") == 1
    assert "best val" not in text and "(the last too: validation had no queries)" in text
    from safetensors.numpy import load_file

    last, best = load_file(run / "model.safetensors"), load_file(run / "best.safetensors")
    assert last.keys() == best.keys() and all(np.array_equal(last[k], best[k]) for k in last)  # epoch 2's, not 1's
    assert json.loads((run / "best.json").read_text())["training_data"]["epochs"] == 2
