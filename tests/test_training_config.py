"""Training config values (issue 29): every numeric field is bounded and finite, refused in one line naming it."""

from __future__ import annotations

import math
import re

import pytest
from typer.testing import CliRunner

from oreos.errors import ConfigError
from oreos.training.config import TrainConfig, load_config, make_config

NAN, INF = math.nan, math.inf

# (field, value, what the message says); the values of issue 29 first
OUT_OF_RANGE = [
    ("seed", -1, "greater than or equal to 0"),
    ("seed", 100000000000000000000000, "less than 4294967296"),
    ("seed", 2**32, "less than 4294967296"),
    ("threads", 100000, "less than or equal to 256"),
    ("threads", 0, "greater than or equal to 1"),
    ("batch_size", 100000000, "less than or equal to 1024"),
    ("epochs", 10**9, "less than or equal to 10000"),
    ("steps_per_epoch", 10**12, "less than or equal to 1000000"),
    ("checkpoint_every_steps", 10**12, "less than or equal to 1000000"),
    ("stage2_start_epoch", 10**9, "less than or equal to 10000"),
    ("val_max_queries", 10**12, "less than or equal to 100000"),
    ("image_rows", 10**6, "less than or equal to 2048"),
    ("image_cols", 10**6, "less than or equal to 16384"),
    ("place_dim", 10**6, "less than or equal to 4096"),
    ("orient_dim", 10**6, "less than or equal to 4096"),
    ("lr_milestones", [3, 10**12], "less than or equal to 10000"),
    ("lr_milestones", [-1], "greater than or equal to 0"),
    ("lr", 10.0, "less than or equal to 1"),
    ("margin", 5.0, "less than or equal to 4"),
    ("aligned_margin", 3.0, "less than or equal to 2"),
    ("yaw_weight", 1e30, "less than or equal to 100"),
    ("aligned_weight", 1e30, "less than or equal to 100"),
    ("positive_radius_m", 1e6, "less than or equal to 100"),
    ("val_radius_m", 1e6, "less than or equal to 100"),
    ("val_query_spacing_m", 1e6, "less than or equal to 1000"),
    ("hard_negative_ring_m", [2.0, 1e6], "less than or equal to 1000"),
]

FLOAT_FIELDS = ["margin", "yaw_weight", "positive_radius_m", "hard_negative_fraction", "same_world_negative_prob",
                "cross_session_prob", "damage_prob", "aligned_weight", "aligned_margin", "lr", "lr_gamma",
                "val_radius_m", "val_query_spacing_m"]
NOT_FINITE = [(f, v, "finite number") for f in FLOAT_FIELDS for v in (NAN, INF, -INF)]
NOT_FINITE += [("hard_negative_ring_m", [2.0, v], "finite number") for v in (NAN, INF)]
NEGATIVE = [(f, -0.5, "greater than") for f in FLOAT_FIELDS] + [("hard_negative_ring_m", [-1.0, 5.0], "greater than")]


def field_pattern(field: str) -> str:
    """The message's ``<field>: `` (an item of a list or tuple field is ``<field>.<i>: ``)."""
    return rf"{field}(\.\d+)?: "


@pytest.mark.parametrize("field, value, why", OUT_OF_RANGE + NOT_FINITE + NEGATIVE)
def test_make_config_refuses_a_value_naming_its_field(field, value, why):
    with pytest.raises(ConfigError) as exc:
        make_config({field: value}, "bad.yaml")
    message = str(exc.value)
    assert re.match(rf"bad\.yaml: {field_pattern(field)}Input should be", message), message
    assert why in message and "\n" not in message


def test_the_bounds_themselves_are_usable():
    cfg = make_config({"seed": 2**32 - 1, "threads": 256, "batch_size": 1024, "epochs": 10000,
                       "stage2_start_epoch": 10000, "steps_per_epoch": 1_000_000, "lr": 1.0, "margin": 4.0,
                       "lr_milestones": [0, 10000], "hard_negative_ring_m": [100.0, 1000.0]})
    assert (cfg.seed, cfg.threads, cfg.batch_size, cfg.lr) == (4294967295, 256, 1024, 1.0)
    assert cfg.hard_negative_ring_m == (100.0, 1000.0)


def test_every_numeric_field_has_an_upper_bound():
    """A new numeric field without a bound fails here (the schema of each int or float, items included)."""
    unbounded = []

    def walk(name: str, schema: dict) -> None:
        if schema.get("type") in ("integer", "number"):
            if "maximum" not in schema and "exclusiveMaximum" not in schema:
                unbounded.append(name)
            if "minimum" not in schema and "exclusiveMinimum" not in schema:
                unbounded.append(name + " (no lower bound)")
        for key in ("anyOf", "prefixItems"):
            for sub in schema.get(key, []):
                walk(name, sub)
        if isinstance(schema.get("items"), dict):
            walk(name, schema["items"])

    props = TrainConfig.model_json_schema()["properties"]
    numeric = 0
    for name, schema in props.items():
        before = len(unbounded)
        walk(name, schema)
        numeric += "integer" in str(schema) or "number" in str(schema)
        assert len(unbounded) == before, f"{name}: {unbounded[before:]}"
    assert numeric >= 27  # all of them were walked (ints, floats, the ring's pair, the milestones)


def test_a_yaml_file_with_a_bad_value_is_named(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: -1\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(bad))}: seed: Input should be greater than or equal to 0$"):
        load_config(bad)
    for text in ("lr: .nan\n", "lr: .inf\n", "margin: -.inf\n"):
        bad.write_text(text)
        field = text.split(":")[0]
        with pytest.raises(ConfigError, match=rf"^{re.escape(str(bad))}: {field}: Input should be a finite number$"):
            load_config(bad)


def test_an_override_is_named_by_its_option():
    with pytest.raises(ConfigError, match=r"^--steps-per-epoch: Input should be less than or equal to 1000000$"):
        load_config(None, {"steps_per_epoch": 10**12, "arch": None})
    with pytest.raises(ConfigError, match=r"^--threads: Input should be greater than or equal to 1$"):
        load_config(None, {"threads": 0})


def test_an_override_and_a_file_error_are_both_named(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("seed: -1\nepochs: 3\n")
    with pytest.raises(ConfigError) as exc:
        load_config(bad, {"epochs": 0})
    assert str(exc.value) == (f"{bad}: seed: Input should be greater than or equal to 0; "
                              "--epochs: Input should be greater than or equal to 1")
    # a good override of a bad file value wins, as any override does
    assert load_config(bad, {"seed": 5}).epochs == 3


# --------------------------------------------------------------------------- through `oreos train`

CLI_FILE_CASES = [
    ("seed: -1\n", "seed", "greater than or equal to 0"),
    ("seed: 100000000000000000000000\n", "seed", "less than 4294967296"),
    ("threads: 100000\n", "threads", "less than or equal to 256"),
    ("batch_size: 100000000\n", "batch_size", "less than or equal to 1024"),
    ("lr: .nan\n", "lr", "finite number"),
    ("margin: .inf\n", "margin", "finite number"),
    ("yaw_weight: -1\n", "yaw_weight", "greater than or equal to 0"),
    ("hard_negative_ring_m: [2.0, .inf]\n", "hard_negative_ring_m.1", "finite number"),
]


def run_train(tmp_path, *args: str):
    from oreos.cli.main import app

    run = tmp_path / "run"
    # no such --data: a config that got through would fail on the data (another message), never train
    res = CliRunner().invoke(app, ["train", "--data", str(tmp_path / "world"), "--out", str(run), *args])
    return res, run


def assert_one_line_error(res, run, expected: str) -> None:
    lines = res.output.strip().splitlines()
    assert res.exit_code == 1, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.output
    assert expected in lines[0], res.output
    assert "Traceback" not in res.output and not run.exists()  # refused before anything is written


@pytest.mark.parametrize("text, field, why", CLI_FILE_CASES)
def test_cli_train_refuses_a_bad_config_value_in_one_line(tmp_path, text, field, why):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    res, run = run_train(tmp_path, "--config", str(bad))
    assert_one_line_error(res, run, f"error: {bad}: {field}: Input should be")
    assert why in res.output


@pytest.mark.parametrize("option, value, field", [
    ("--epochs", "0", "epochs"),
    ("--epochs", "100000000000000000000", "epochs"),
    ("--threads", "100000", "threads"),
    ("--steps-per-epoch", "1000000000000", "steps_per_epoch"),
])
def test_cli_train_overrides_go_through_the_same_bounds(tmp_path, option, value, field):
    # the CLI refuses what TrainConfig would (its own bounds, read from the config's fields), before anything runs
    from oreos.training.config import TrainConfig

    meta = {type(m).__name__: m for m in TrainConfig.model_fields[field].metadata}
    lo, hi = meta["Ge"].ge, meta["Le"].le
    assert (lo, hi) == {"epochs": (1, 10_000), "threads": (1, 256), "steps_per_epoch": (1, 1_000_000)}[field]
    res, run = run_train(tmp_path, option, value)
    assert_one_line_error(res, run, f"error: {option}: {value} is out of range; {option} must be in {lo}..{hi}")
