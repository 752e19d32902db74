"""The networks run at one thread, ONNX Runtime and torch alike, in ``oreos localize`` and the Python API (issue 25):
ONNX sessions with 1 intra-op and 1 inter-op thread, torch at 1 intra-op and 1 inter-op thread, also where the
user's process had set torch to more; a user's own weights (no ONNX export) localize through torch."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from test_onnx_runtime import _env, maps  # noqa: F401 (the fixture)

pytest.importorskip("onnxruntime")

_PROBE = """
import json, sys
from oreos.models import onnx_runtime
mode, runtime, map_dir, scan = sys.argv[1:5]
weights = sys.argv[5:]
if runtime == "torch":  # the user's process runs torch at 2 threads
    import torch
    torch.set_num_threads(2)
sessions = []
_session = onnx_runtime._session
def recording(path):
    s = _session(path)
    o = s.get_session_options()
    sessions.append([o.intra_op_num_threads, o.inter_op_num_threads])
    return s
onnx_runtime._session = recording
if mode == "api":
    import oreos
    loc = oreos.Localizer.load(map_dir, weights=weights[0] if weights else None)
    res = loc.localize(oreos.read_scan(scan))
    ok, kind = res.icp_tries > 0, type(loc.model).__name__
else:
    from oreos.cli.main import app
    sys.argv = ["oreos", "localize", map_dir, scan, "--json", *(["--weights", weights[0]] if weights else [])]
    try:
        app()
    except SystemExit as exc:
        ok, kind = exc.code in (0, 3), ""
t = sys.modules.get("torch")
print(json.dumps({"ok": ok, "model": kind, "onnx": sessions,
                  "torch": None if t is None else [t.get_num_threads(), t.get_num_interop_threads()]}))
"""


def _probe(mode: str, runtime: str, map_dir, scan, *weights) -> dict:
    env = _env()
    if runtime == "torch":
        env["OREOS_RUNTIME"] = "torch"
    r = subprocess.run([sys.executable, "-c", _PROBE, mode, runtime, str(map_dir), str(scan), *map(str, weights)],
                       env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["ok"], out
    return out


@pytest.mark.parametrize("mode", ["api", "cli"])
def test_onnx_sessions_run_at_one_thread(maps, mode):  # noqa: F811
    out = _probe(mode, "auto", maps["oreos-eq"], maps["query"])
    assert out["onnx"] == [[1, 1]] and out["torch"] is None  # the describe graph; torch never imported


@pytest.mark.parametrize("mode", ["api", "cli"])
def test_torch_runs_at_one_thread(maps, mode):  # noqa: F811
    out = _probe(mode, "torch", maps["oreos-eq"], maps["query"])
    assert out["onnx"] == [] and out["torch"] == [1, 1]


@pytest.mark.parametrize("mode", ["api", "cli"])
def test_a_users_own_weights_localize_through_torch_at_one_thread(maps, mode):  # noqa: F811
    out = _probe(mode, "auto", maps["own_map"], maps["query"], maps["own"])
    assert out["onnx"] == [] and out["torch"] == [1, 1]
    assert mode == "cli" or not out["model"].startswith("Onnx")
