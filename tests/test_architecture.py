"""The layout shows the architecture: one package a stage, imports only downward, no circles.

The stage order is written once, in :data:`oreos.STAGES`; ``scripts/architecture.py`` walks every
import (lazy ones and ``TYPE_CHECKING`` ones too) and is what these tests run.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import warnings
from pathlib import Path

import pytest

import oreos

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "oreos"
MAX_MODULE_LINES = 450


def _architecture():
    spec = importlib.util.spec_from_file_location("architecture", ROOT / "scripts" / "architecture.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("architecture", mod)
    spec.loader.exec_module(mod)
    return mod


arch = _architecture()


def _graph():
    sources = arch.module_sources()
    packages = {p.parent.relative_to(SRC.parent).as_posix().replace("/", ".") for p in SRC.rglob("__init__.py")}
    return sources, arch.imports_of(sources, packages)


def test_no_import_goes_to_a_later_stage():
    _, edges = _graph()
    assert len(edges) > 500  # the walk sees the code's imports at all
    bad = [f"{e.importer}:{e.line} -> {e.imported}" for e in arch.upward_imports(edges, oreos.STAGES)]
    assert bad == []


def test_no_import_circles():
    _, edges = _graph()
    assert arch.circles(edges) == []


def test_every_package_has_a_stage_and_the_top_level_holds_only_packages_and_the_core():
    sources, _ = _graph()
    assert arch.unstaged(sources, oreos.STAGES) == []
    files = {p.name for p in SRC.iterdir() if p.is_file() and p.suffix == ".py"}
    assert files <= arch.TOP_LEVEL_FILES
    packages = {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}
    staged = {name for stage in oreos.STAGES for name in stage}
    assert packages <= staged
    assert len({name for stage in oreos.STAGES for name in stage}) == sum(len(s) for s in oreos.STAGES)


def test_every_package_says_what_it_holds():
    for init in sorted(SRC.glob("*/__init__.py")):
        if init.parent.name == "weights":
            continue  # data, not code
        text = init.read_text(encoding="utf-8").lstrip()
        assert text.startswith('"""'), f"{init.relative_to(ROOT)} has no docstring"


def test_the_check_catches_an_upward_import_a_lazy_one_and_a_circle():
    stages = (("core",), ("low",), ("high",))
    sources = {
        "pkg": "",
        "pkg.core.a": "import os\n",
        "pkg.low.b": "from pkg.core.a import x\n",
        "pkg.low.c": "def f():\n    from pkg.high.d import y\n",  # lazy, still upward
        "pkg.high.d": "from pkg.low import b\nfrom pkg.high.e import z\n",
        "pkg.high.e": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.high.d import w\n",
    }
    edges = arch.imports_of(sources, {"pkg", "pkg.low"}, root="pkg")
    assert ("pkg.high.d", "pkg.low.b") in {(e.importer, e.imported) for e in edges}  # from a package import a module
    up = arch.upward_imports(edges, stages)
    assert [(e.importer, e.imported, e.line) for e in up] == [("pkg.low.c", "pkg.high.d", 2)]
    assert arch.circles(edges) == [["pkg.high.d", "pkg.high.e"]]


def test_relative_imports_are_resolved():
    sources = {"pkg": "", "pkg.low": "", "pkg.low.a": "from . import b\nfrom ..high import c\n",
               "pkg.low.b": "", "pkg.high": "", "pkg.high.c": ""}
    edges = arch.imports_of(sources, {"pkg", "pkg.low", "pkg.high"}, root="pkg")
    assert {(e.importer, e.imported) for e in edges} == {("pkg.low.a", "pkg.low.b"), ("pkg.low.a", "pkg.high.c")}
    assert len(arch.upward_imports(edges, (("low",), ("high",)))) == 1  # low imports the later high
    assert len(arch.upward_imports(edges, (("high",), ("low",)))) == 0


@pytest.mark.parametrize("old", sorted(oreos.MOVED))
def test_an_old_module_path_still_imports_with_a_deprecation_warning(old):
    sys.modules.pop(old, None)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        mod = importlib.import_module(old)
    assert any(issubclass(w.category, DeprecationWarning) and oreos.MOVED[old] in str(w.message) for w in caught)
    new = importlib.import_module(oreos.MOVED[old])
    public = [n for n in dir(new) if not n.startswith("_")]
    assert public and all(getattr(mod, n) is getattr(new, n) for n in public)
    assert importlib.util.find_spec(oreos.MOVED[old]).origin.startswith(str(SRC))


def test_the_public_api_is_where_the_readme_says():
    import oreos.localization as localization
    import oreos.map as map_stage
    import oreos.sensors as sensors
    from oreos.baselines.factory import make_method  # noqa: F401 (the documented paths)
    from oreos.baselines.scancontext import ScanContextConfig  # noqa: F401

    for name in ("load_model", "PlaceMap", "Localizer", "LocalizationResult", "LocalizerConfig", "open_dataset",
                 "read_scan", "get_sensor", "project", "OreosError"):
        assert callable(getattr(oreos, name)), name
    assert oreos.Localizer is localization.Localizer
    assert oreos.LocalizerConfig is localization.LocalizerConfig
    assert oreos.PlaceMap is map_stage.PlaceMap
    assert oreos.get_sensor is sensors.get_sensor
    assert sensors.SENSORS["hdl64"].rows == 64


def test_no_module_is_over_the_line_guide():
    long = {str(p.relative_to(SRC)): n for p in SRC.rglob("*.py")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES}
    assert long == {}
