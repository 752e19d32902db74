"""Issue 29, "Files lost": no user file inside an oreos output folder is ever deleted, by any writer.

Each case puts a user's files into an earlier oreos output, named like oreos' own (``*.npy``, ``*.png``,
``*.bin``, ``*.safetensors``, in subfolders too), runs the command that replaces that output (with and
without ``--force``) and asserts the command refused with one ``error:`` line naming a user's file and
that the folder, the user's files and oreos' own, is byte-identical afterwards. Also for outputs of an
older oreos, whose marker lists no files (their known layout is named exactly, no ``*`` crossing ``/``).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from conftest import ROOT
from localize_helpers import street_map_with_queries
from oreos.errors import OreosError, OutputError
from oreos.storage.atomic import atomic_write_bytes, atomic_write_json
from oreos.storage.outputs import MARKER, claim, clean_stale, inspect, output_dir
from test_outputs import _dead_pid, one_error_line, run_cli, scan_folder, snapshot

SIM = ["--trajectory", "loop", "--loop-length", "120", "--loop-poses", "6", "--every", "2", "--frames", "2",
       "--workers", "1"]
USER = b"u\n"


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("userfiles")
    s = street_map_with_queries(root)
    s["weights"] = root / "tiny_eq.safetensors"
    assert s["weights"].is_file()
    pics = root / "pics"
    r = run_cli("localize", str(s["map"]), str(s["queries"] / "a_turned.bin"), "--plot", str(pics))
    assert r.exit_code == 0, r.output
    s["pics"] = pics
    return s


def _forget_the_list(out: Path) -> None:
    """Make ``out`` look like an output of an oreos whose marker lists no files."""
    mark = json.loads((out / MARKER).read_text())
    mark.pop("files", None)
    (out / MARKER).write_text(json.dumps(mark))


def _user_files(out: Path, *rels: str) -> None:
    for rel in rels:
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(USER)


def _refused(out: Path, args: list[str], needles: tuple[str, ...], forces=((), ("--force",))) -> None:
    before = snapshot(out)
    assert before
    for extra in forces:
        one_error_line(run_cli(*args, *extra), *needles)
        assert snapshot(out) == before  # the user's files and oreos' own, byte-identical
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]  # no temp or lock left


def _map_copy(setup, tmp_path: Path, legacy: str = "") -> Path:
    x = tmp_path / "x"
    shutil.copytree(setup["map"], x)  # cp -r MAP x
    if legacy == "unlisted":
        _forget_the_list(x)
    elif legacy == "unmarked":
        (x / MARKER).unlink()
    _user_files(x, "my.npy", "mine/s.npy")
    return x


LEGACY = ["", "unlisted", "unmarked"]


# ------------------------------------------------------------------ maps
@pytest.mark.parametrize("legacy", LEGACY)
def test_build_map_keeps_the_users_npy_files_in_a_map(setup, tmp_path, legacy):
    x = _map_copy(setup, tmp_path, legacy)
    _refused(x, ["build-map", str(setup["seq"]), "--frames", "0-1", "--every-m", "0", "--weights",
                 str(setup["weights"]), "--out", str(x)], ("my.npy", "oreos did not make"))


@pytest.mark.parametrize("legacy", LEGACY)
def test_map_merge_add_remove_index_keep_the_users_files(setup, tmp_path, legacy):
    two = tmp_path / "two"
    shutil.copytree(setup["map"], two)
    r = run_cli("map", "add", str(two), str(setup["seq"]), "--frames", "2-3", "--every-m", "0", "--weights",
                str(setup["weights"]))
    assert r.exit_code == 0, r.output  # two sessions: one can be removed
    x = _map_copy({"map": two}, tmp_path, legacy)
    _refused(x, ["map", "merge", str(setup["map"]), str(setup["map"]), "--out", str(x)], ("my.npy",))
    once = ((),)
    _refused(x, ["map", "add", str(x), str(setup["seq"]), "--frames", "2-3", "--every-m", "0", "--weights",
                 str(setup["weights"])], ("my.npy",), once)
    _refused(x, ["map", "remove", str(x), "--session", "0"], ("my.npy",), once)
    _refused(x, ["map", "index", str(x), "--kind", "exact"], ("my.npy",), once)


def test_a_file_only_in_a_subfolder_is_found(setup, tmp_path):
    x = tmp_path / "x"
    shutil.copytree(setup["map"], x)
    _user_files(x, "mine/s.npy")
    _refused(x, ["build-map", str(setup["seq"]), "--frames", "0-1", "--every-m", "0", "--weights",
                 str(setup["weights"]), "--out", str(x)], ("mine/s.npy",))
    (x / "mine" / "s.npy").unlink()  # an empty folder of the user's is theirs too
    _refused(x, ["build-map", str(setup["seq"]), "--frames", "0-1", "--every-m", "0", "--weights",
                 str(setup["weights"]), "--out", str(x)], ("mine",))
    assert (x / "mine").is_dir()


def test_the_marker_lists_exactly_what_oreos_wrote_and_a_replacement_keeps_nothing_else(setup, tmp_path):
    x = tmp_path / "x"
    shutil.copytree(setup["map"], x)
    listed = json.loads((x / MARKER).read_text())["files"]
    assert sorted(listed) == sorted(p for p in snapshot(x) if p != MARKER)
    assert "manifest.json" in listed and "v.npy" in listed and MARKER not in listed
    r = run_cli("build-map", str(setup["seq"]), "--frames", "0-1", "--every-m", "0", "--weights",
                str(setup["weights"]), "--out", str(x))
    assert r.exit_code == 0, r.output  # its own output is replaced
    assert json.loads((x / "manifest.json").read_text())["num_places"] == 2


# ------------------------------------------------------------------ demo, localize --plot
def _demo_output(out: Path, legacy: bool) -> None:
    """An earlier demo's folder: results, figures, its simulated root and map (written the way demo writes)."""
    with output_dir(out, "demo") as work:
        atomic_write_json(work / "demo_results.json", {"summary": {}, "queries": []})
        for name in ("trajectory.png", "recall_vs_heading.png"):
            atomic_write_bytes(work / name, b"\x89PNG\r\n\x1a\n")
        with output_dir(work / "sim", "sim") as sim:
            atomic_write_json(sim / "simulation.json", {"kind": "oreos-sim", "sequences": ["00"], "frames": [1]})
            atomic_write_bytes(sim / "sequences" / "00" / "velodyne" / "000000.bin", b"scan")
            atomic_write_bytes(sim / "poses" / "00.txt", b"1 0 0 0 0 1 0 0 0 0 1 0\n")
        with output_dir(work / "map", "map") as m:
            atomic_write_json(m / "manifest.json", {"format": "oreos-place-map"})
            atomic_write_bytes(m / "v.npy", b"v")
    if legacy:
        for d in (out, out / "sim", out / "map"):
            _forget_the_list(d)


@pytest.mark.parametrize("legacy", [False, True])
def test_demo_keeps_the_users_pictures(tmp_path, monkeypatch, legacy):
    def no_model(*_a, **_k):  # the demo must refuse before it loads a model
        raise OreosError("the model was loaded")

    monkeypatch.setattr("oreos.localization.localizer.load_model", no_model)
    d = tmp_path / "D"
    _demo_output(d, legacy)
    _user_files(d, "photo.png", "holiday/pic.png", "sim/sequences/00/velodyne/mine.bin", "map/my.npy")
    for user in ("photo.png", "holiday/pic.png", "map/my.npy", "sim/sequences/00/velodyne/mine.bin"):
        _refused(d, ["demo", "--out", str(d)], (user, "oreos did not make"))  # the first one found, each in turn
        (d / user).unlink()
        if user.startswith("holiday/"):
            (d / "holiday").rmdir()
    assert inspect(d).foreign is None  # then only the demo's own files are left


@pytest.mark.parametrize("legacy", [False, True])
def test_localize_plot_keeps_the_users_pictures(setup, tmp_path, legacy):
    p = tmp_path / "P"
    shutil.copytree(setup["pics"], p)
    if legacy:
        _forget_the_list(p)
    _user_files(p, "photo.png", "holiday/pic.png")
    for user in ("photo.png", "holiday/pic.png"):
        _refused(p, ["localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"), "--plot", str(p)],
                 (user,), ((),))
        (p / user).unlink()
        if user.startswith("holiday/"):
            (p / "holiday").rmdir()
    r = run_cli("localize", str(setup["map"]), str(setup["queries"] / "a_turned.bin"), "--plot", str(setup["pics"]))
    assert r.exit_code == 0, r.output  # its own pictures are replaced


# ------------------------------------------------------------------ --force: simulate, train
def test_simulate_force_keeps_the_users_files_in_a_map(setup, tmp_path):
    x = _map_copy(setup, tmp_path)
    _refused(x, ["simulate", "--out", str(x), *SIM], ("my.npy",))


@pytest.mark.parametrize("legacy", [False, True])
def test_simulate_keeps_the_users_files_in_a_simulated_root(tmp_path, legacy):
    root = tmp_path / "sim"
    r = run_cli("simulate", "--out", str(root), "--sessions", "1", *SIM)
    assert r.exit_code == 0, r.output
    if legacy:
        _forget_the_list(root)
    _user_files(root, "poses/notes.txt", "sequences/00/velodyne/mine.bin")
    _refused(root, ["simulate", "--out", str(root), "--sessions", "1", *SIM], ("notes.txt",))
    (root / "poses" / "notes.txt").unlink()
    _refused(root, ["simulate", "--out", str(root), "--sessions", "1", *SIM], ("mine.bin",))


def _no_training(monkeypatch) -> None:
    def stop(*_a, **_k):  # the run folder is claimed (and, before the fix, replaced) before this
        raise OreosError("training started")

    monkeypatch.setattr("oreos.cli.train._train", stop)


def test_train_force_keeps_the_users_files_in_a_map(setup, tmp_path, monkeypatch):
    _no_training(monkeypatch)
    x = _map_copy(setup, tmp_path)
    data = scan_folder(tmp_path / "scans", n=3)
    _refused(x, ["train", "--config", str(ROOT / "configs" / "tiny.yaml"), "--data", str(data), "--out", str(x)],
             ("my.npy",))


@pytest.mark.parametrize("legacy", [False, True])
def test_train_keeps_the_users_files_in_a_run(tmp_path, monkeypatch, legacy):
    _no_training(monkeypatch)
    run = tmp_path / "run"
    with claim(run, "train") as r:
        atomic_write_json(r / "checkpoint.json", {"format": "oreos-checkpoint"})
        atomic_write_bytes(r / "checkpoint-00000005-0123456789ab.safetensors", b"t")
        atomic_write_bytes(r / "cache" / "scans-0123456789abcdef.npy", b"c")
    if legacy:
        _forget_the_list(run)
    _user_files(run, "checkpoint-mine.safetensors", "cache/mine.npy")
    data = scan_folder(tmp_path / "scans", n=3)
    _refused(run, ["train", "--config", str(ROOT / "configs" / "tiny.yaml"), "--data", str(data), "--out", str(run)],
             ("checkpoint-mine.safetensors",))
    (run / "checkpoint-mine.safetensors").unlink()
    _refused(run, ["train", "--config", str(ROOT / "configs" / "tiny.yaml"), "--data", str(data), "--out", str(run)],
             ("cache/mine.npy",))


# ------------------------------------------------------------------ benchmark --data
def test_benchmark_data_keeps_a_users_benchmark_world_json(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    w = tmp_path / "ud" / "kitti00"
    w.mkdir(parents=True)
    (w / "notes.txt").write_bytes(USER)
    (w / "benchmark_world.json").write_text('{"x":1}\n')
    before = snapshot(w)
    res = run_cli("benchmark", "--mode", "quick", "--data", "ud", "--out", "bo", "--no-localize")
    one_error_line(res, "kitti00", "benchmark_world.json")
    assert snapshot(w) == before and not (tmp_path / "bo").exists()


def test_a_simulated_root_of_an_older_oreos_keeps_a_users_benchmark_world_json(tmp_path):
    from oreos.evaluation import benchmark_worlds as bw

    spec = bw.WorldSpec("tiny", "a tiny loop", "loop", 977, 1, 50, 0.0, loop_length_m=200.0, loop_laps=1,
                        max_frames=1)
    path, _ = bw.ensure_world(spec, tmp_path)
    assert "benchmark_world.json" in json.loads((path / MARKER).read_text())["files"]  # the sim root's own file
    _forget_the_list(path)
    (path / "benchmark_world.json").write_text('{"x":1}\n')  # not the benchmark's record: the user's
    before = snapshot(path)
    with pytest.raises(OutputError, match="benchmark_world.json"):
        bw.ensure_world(spec, tmp_path)
    assert snapshot(path) == before


# ------------------------------------------------------------------ temp leftovers
def test_only_oreos_own_temp_names_are_cleaned(tmp_path):
    from test_mapping import tiny_map

    out = tiny_map().save(tmp_path / "map")
    dead = _dead_pid()
    stale = tmp_path / f".map.oreos-tmp-{dead}-0badc0de"
    mine = [tmp_path / ".map.oreos-tmp-notes", tmp_path / ".map.holidays.tmp", tmp_path / f".map.oreos-old-{dead}-x"]
    for d in (stale, *mine):
        d.mkdir()
        (d / "notes.txt").write_bytes(USER)
    assert clean_stale(out) == [stale]
    assert all((d / "notes.txt").read_bytes() == USER for d in mine)
    (out / f".v.npy.{dead}-0badc0de.tmp").write_bytes(b"half")  # an atomic write of a killed run: oreos' own
    assert inspect(out).foreign is None
    (out / f".my.npy.{dead}-0badc0de.tmp").write_bytes(b"half")  # not the leftover of a file oreos wrote
    assert inspect(out).foreign == f".my.npy.{dead}-0badc0de.tmp"
    (out / "notes.tmp").write_bytes(USER)
    assert inspect(out).foreign == f".my.npy.{dead}-0badc0de.tmp"
    (out / f".my.npy.{dead}-0badc0de.tmp").unlink()
    assert inspect(out).foreign == "notes.tmp"


# ------------------------------------------------------------------ while oreos writes
def test_a_file_the_user_adds_while_oreos_writes_is_never_removed(tmp_path, monkeypatch):
    from test_mapping import tiny_map

    out = tiny_map(5).save(tmp_path / "map")
    before = snapshot(out)
    with pytest.raises(OutputError, match="late.npy"):
        with output_dir(out, "map") as tmp:
            atomic_write_bytes(tmp / "v.npy", b"new")
            (out / "late.npy").write_bytes(USER)  # checked again just before the swap: refused, nothing touched
    assert snapshot(out) == {**before, "late.npy": USER}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map"]
    (out / "late.npy").unlink()
    # after that last check the swap removes of the old folder exactly what oreos wrote; the rest is kept, visible
    from oreos.storage import atomic

    real = atomic.swap_in

    def late_then_swap(new, path):
        (path / "later.npy").write_bytes(USER)
        return real(new, path)

    monkeypatch.setattr(atomic, "swap_in", late_then_swap)
    tiny_map(6).save(out)
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("map.oreos-kept-")]
    assert len(kept) == 1 and snapshot(kept[0]) == {"later.npy": USER}
    assert "later.npy" not in snapshot(out) and len(json.loads((out / MARKER).read_text())["files"]) >= 7


def test_a_run_written_in_place_lists_each_file_before_it_is_written(tmp_path):
    run = tmp_path / "run"
    with claim(run, "train") as r:
        atomic_write_bytes(r / "cache" / "a-0123456789abcdef.npy", b"c")
        assert "cache/a-0123456789abcdef.npy" in json.loads((r / MARKER).read_text())["files"]
        atomic_write_bytes(r / "checkpoint-00000005-0123456789ab.safetensors", b"t")
        (r / "checkpoint-00000005-0123456789ab.safetensors").unlink()  # an old checkpoint, removed by the trainer
        atomic_write_bytes(r / "log.csv", b"epoch\n")
        (r / f".log.csv.{_dead_pid()}-0badc0de.tmp").write_bytes(b"half")  # a later write of it, killed midway
    assert json.loads((run / MARKER).read_text())["files"] == ["cache/a-0123456789abcdef.npy", "log.csv"]
    with claim(run, "train"):  # resumed: the killed write's leftover removed, the list kept
        assert sorted(p.name for p in run.iterdir()) == [MARKER, "cache", "log.csv"]
    (run / "cache" / "b.npy").write_bytes(USER)
    with pytest.raises(OutputError, match="cache/b.npy"):
        with claim(run, "train"):
            pass
