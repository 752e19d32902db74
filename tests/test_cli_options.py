"""Every numeric option of every command is checked before anything is read or written (issue 29), and the
options that several commands share are declared once, with one help text (issue 24).

The options are found by walking the typer app, so an option added later is covered too: it fails
:func:`test_every_numeric_option_declares_its_range` until it says its range.
"""

from __future__ import annotations

import inspect
import subprocess
import sys
import types
import typing
from pathlib import Path
from typing import Any

import pytest
import typer
from localize_helpers import StreetDataset, street_kitti_and_tiny_eq, street_world
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.errors import ConfigError

runner = CliRunner()


def _base_type(hint: Any) -> Any:
    """``int`` of ``int``, ``Annotated[int, ...]``, ``int | None``, ``Optional[int]``."""
    if typing.get_origin(hint) is typing.Annotated:
        hint = typing.get_args(hint)[0]
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        hint = args[0] if len(args) == 1 else hint
    return hint


def _option_info(fn: Any, name: str, hint: Any) -> Any:
    """The typer ``OptionInfo`` of parameter ``name``: in its ``Annotated`` type or as its default."""
    for extra in typing.get_args(hint)[1:] if typing.get_origin(hint) is typing.Annotated else ():
        if isinstance(extra, typer.models.OptionInfo):
            return extra
    return inspect.signature(fn).parameters[name].default


def _commands() -> list[tuple[list[str], Any]]:
    """(words, click command) of every leaf command of the app."""
    out: list[tuple[list[str], Any]] = []

    def walk(words: list[str], cmd: Any) -> None:
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                walk([*words, name], sub)
        else:
            out.append((words, cmd))

    walk([], typer.main.get_command(app))
    return out


def numeric_options() -> list[tuple[list[str], Any, Any]]:
    """(command words, click option, typer OptionInfo) of every int or float option of every command."""
    found = []
    for words, cmd in _commands():
        fn = inspect.unwrap(cmd.callback)
        hints = typing.get_type_hints(fn, include_extras=True)
        for p in cmd.params:
            if p.param_type_name == "option" and _base_type(hints.get(p.name)) in (int, float):
                found.append((words, p, _option_info(fn, p.name, hints[p.name])))
    return found


NUMERIC = numeric_options()
BAD = ("nan", "inf", "-inf", "-1", "1e30", str(10**30))
"""Refused by every numeric option: no range of ours holds a negative number or 10^30."""


def _long_name(option: Any) -> str:
    return next(o for o in option.opts if o.startswith("--"))


def _required_args(cmd: Any, skip: Any, where: Path) -> list[str]:
    """Made-up values for a command's required arguments and options (paths that do not exist)."""
    args: list[str] = []
    for p in cmd.params:
        if p is skip or not p.required:
            continue
        value = str(where / p.name)
        args += [value] if p.param_type_name == "argument" else [p.opts[0], value]
    return args


def test_the_walk_finds_the_numeric_options_of_every_command():
    names = {(" ".join(w), _long_name(p)) for w, p, _ in NUMERIC}
    for expected in [("build-map", "--voxel-m"), ("build-map", "--every-m"), ("localize", "--threads"),
                     ("localize", "--k"), ("map add", "--every-m"), ("map remove", "--session"),
                     ("simulate", "--change"), ("evaluate", "--rotation-step"), ("benchmark", "--workers"),
                     ("serve", "--port"), ("serve", "--timeout-s"), ("train", "--epochs"), ("demo", "--seed"),
                     ("sensor detect", "--cols")]:
        assert expected in names, expected
    assert len(names) >= 40


@pytest.mark.parametrize("words,option,info", NUMERIC, ids=[f"{' '.join(w)} {_long_name(p)}" for w, p, _ in NUMERIC])
def test_every_numeric_option_declares_its_range(words, option, info):
    from oreos.cli.options import Bounds

    bounds = info.parser
    assert isinstance(bounds, Bounds), f"{' '.join(words)} {_long_name(option)}: declare it with a range"
    assert bounds.option == _long_name(option)
    for good in (bounds.lo if not bounds.lo_open else None, bounds.hi, option.default):
        if good is not None:
            assert bounds(good) == good and bounds(str(good)) == good, (good, bounds(str(good)))
    hi = str(int(bounds.hi)) if float(bounds.hi).is_integer() else f"{bounds.hi:g}"
    assert bounds.metavar.startswith("<") and hi in bounds.metavar, bounds.metavar  # the range shows in --help


@pytest.mark.parametrize("words,option,info", NUMERIC, ids=[f"{' '.join(w)} {_long_name(p)}" for w, p, _ in NUMERIC])
def test_a_bad_number_is_one_error_line_and_nothing_is_touched(words, option, info, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # defaults such as out/benchmark or demo_out would land here
    monkeypatch.setenv("OREOS_SHARED_DATA", str(tmp_path / "no-shared-data"))
    cmd = dict((" ".join(w), c) for w, c in _commands())[" ".join(words)]
    name = _long_name(option)
    for value in BAD:
        r = runner.invoke(app, [*words, *_required_args(cmd, option, tmp_path), f"{name}={value}"])
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert r.exit_code == 1, (value, r.output, r.exception)
        assert len(lines) == 1 and lines[0].startswith(f"error: {name}: "), (value, r.output)
        assert value.lstrip("-") in lines[0] or "whole number" in lines[0], lines[0]
        assert f"{name} must be" in lines[0] and "Traceback" not in r.output
    assert list(tmp_path.iterdir()) == [], "a refused option touched the disk"


def test_the_ranges_of_the_issue():
    from oreos.cli.options import MAX_THREADS, Bounds

    by_name = {(" ".join(w), _long_name(p)): info.parser for w, p, info in NUMERIC}
    voxel: Bounds = by_name[("build-map", "--voxel-m")]
    assert (voxel.lo, voxel.hi) == (0.01, 10.0)
    assert voxel(0.005).message == "--voxel-m: 0.005 is out of range; --voxel-m must be in 0.01..10 m"
    assert voxel("nan").message == "--voxel-m: nan is not a number; --voxel-m must be in 0.01..10 m"
    for words in ("localize", "evaluate", "train"):
        threads = by_name[(words, "--threads")]
        assert (threads.lo, threads.hi) == (1, MAX_THREADS) and MAX_THREADS >= 256
        assert threads(100000).message.startswith("--threads: 100000 is out of range; --threads must be in 1..")
    for words in ("localize", "serve", "demo"):
        assert (by_name[(words, "--k")].lo, by_name[(words, "--k")].hi) == (1, 1000)
    assert by_name[("localize", "--k")]("2.5").message.startswith("--k: '2.5' is not a whole number")
    step = by_name[("evaluate", "--rotation-step")]
    assert step(0.0).message == "--rotation-step: 0 is out of range; --rotation-step must be in (0, 180] deg"
    assert step(180) == 180.0


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    root = tmp_path_factory.mktemp("options")
    ds, seq, weights = street_kitti_and_tiny_eq(root)
    good = root / "map"
    r = runner.invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights", str(weights), "--out", str(good)])
    assert r.exit_code == 0, r.output
    return {"seq": seq, "weights": weights, "map": good, "frames": len(ds)}


def snapshot(path: Path) -> dict[str, bytes]:
    return {str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*"))}


@pytest.mark.parametrize("extra,says", [
    (["--voxel-m", "nan"], "error: --voxel-m: nan is not a number"),
    (["--voxel-m", "-0.5"], "error: --voxel-m: -0.5 is out of range"),
    (["--every-m", "inf"], "error: --every-m: inf is not a finite number"),
    (["--frames", "5-2"], "error: --frames: bad range '5-2'"),
    (["--frames", "0-99999999999999"], "error: --frames: 0-99999999999999 runs past the last frame"),
])
def test_a_refused_build_map_leaves_a_good_map_byte_for_byte(street, extra, says):
    before = snapshot(street["map"])
    r = runner.invoke(app, ["build-map", str(street["seq"]), "--weights", str(street["weights"]), "--out",
                            str(street["map"]), *extra])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 1 and len(lines) == 1 and lines[0].startswith(says), r.output
    if "past the last frame" in says:
        assert f"{street['frames']} frames" in lines[0], lines[0]  # the dataset's frame count, named
    assert snapshot(street["map"]) == before
    assert sorted(p.name for p in street["map"].parent.iterdir() if p.name.startswith(".")) == []  # no temp left


def test_localize_threads_100000_is_refused_not_a_crash(street):
    r = subprocess.run([sys.executable, "-c", "from oreos.cli.main import app; app()", "localize", str(street["map"]),
                        str(street["seq"] / "velodyne" / "000000.bin"), "--threads", "100000"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert r.stderr.strip().startswith("error: --threads: 100000 is out of range; --threads must be in 1..")
    assert len(r.stderr.strip().splitlines()) == 1 and r.stdout == ""


def test_frames_are_ranges_not_lists():
    from oreos.map.describe import frame_ranges, parse_frames

    assert frame_ranges("0-99999999999999") == [range(0, 100000000000000)]
    assert frame_ranges("0-10:5, 3") == [range(0, 11, 5), range(3, 4)]
    with pytest.raises(ConfigError, match=r"--frames: '0-99999999999999' names 100000000000000 frames"):
        parse_frames("0-99999999999999")
    assert parse_frames("0-10:5, 3") == [0, 3, 5, 10]


def test_frames_past_the_end_name_the_range_and_the_frame_count():
    from oreos.map.describe import select_frames

    ds = StreetDataset(street_world(), n=6)
    assert list(select_frames(ds, "1-4:3", None)) == [1, 4]
    for spec, part in [("0-99999999999999", "0-99999999999999"), ("1,3-6", "3-6"), ("2-9:4", "2-9:4")]:
        with pytest.raises(ConfigError) as e:
            select_frames(ds, spec, None)
        assert str(e.value).startswith(f"--frames: {part} runs past the last frame of {ds.name}"), str(e.value)
        assert "its 6 frames are numbered 0..5" in str(e.value)
    with pytest.raises(ConfigError, match="selects none of the 6 frames"):
        select_frames(ds, "500-600", None)


SHARED = {
    "--frames": [("build-map", "map add")],
    "--every-m": [("build-map", "map add")],
    "--weights": [("build-map", "demo"), ("map add", "localize", "serve")],
    "--arch": [("build-map", "demo")],
    "--sensor": [("build-map", "evaluate"), ("simulate", "project")],
    "--topic": [("build-map", "map add", "localize", "train")],
    "--pose-topic": [("build-map", "map add", "train")],
    "--poses": [("build-map", "map add")],
    "--threads": [("localize", "evaluate")],
    "--k": [("localize", "serve", "demo")],
    "--index": [("localize", "serve")],
    "--force": [("build-map", "simulate", "demo", "evaluate", "train", "benchmark", "map merge")],
}
"""Options that mean the same in several commands: one declaration, one help text, one set of names."""


@pytest.mark.parametrize("name", sorted(SHARED))
def test_a_shared_option_is_declared_once(name):
    cmds = dict((" ".join(w), c) for w, c in _commands())
    for group in SHARED[name]:
        seen = set()
        for words in group:
            opt = next(p for p in cmds[words].params if name in p.opts)
            seen.add((opt.help, tuple(opt.opts), repr(opt.default)))
        assert len(seen) == 1, (name, group, seen)
