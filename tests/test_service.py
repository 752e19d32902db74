"""`oreos serve`: the HTTP service, its worker pool and queue bound, bad payloads, the token, the client,
and a bounded load test against a real `oreos serve` process (real KITTI scans when ../shared/data is there).

In-process tests run the app with :class:`BackgroundServer` on a free loopback port. Where a test needs
workers that are provably busy it uses a gated stand-in localizer, so that no assertion depends on timing.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from conftest import shared_data_dir
from localize_helpers import StreetDataset, street_world
from typer.testing import CliRunner

from oreos.cli.main import app
from oreos.errors import ConfigError, MapError
from oreos.geometry import rotate_points_yaw, wrap_deg, yaw_deg_of
from oreos.io.writers import write_pcd, write_ply
from oreos.localization.result import LocalizationResult
from oreos.service.client import OreosClient
from oreos.service.config import ServiceConfig, is_loopback
from oreos.service.engine import LocalizationService
from oreos.service.errors import Busy, BadRequest, ServiceError, UnreadableScan
from oreos.service.payload import SCRATCH_PREFIX, ScanPayload, ScratchDir, safe_name, scratch_root
from oreos.service.pool import WorkerPool
from oreos.service.server import BackgroundServer

runner = CliRunner()
TOKEN = "test-token-0123456789abcdef"
JSON_KEYS = {"scan", "x", "y", "yaw_deg", "candidate", "candidate_frame_id", "yaw_estimate_deg", "yaw_confidence",
             "fitness", "success", "status", "reason", "best_guess", "timings_ms", "T_world_scan", "time_s"}
"""The keys of a result line (docs/result.schema.json) that the service and the CLI share; the CLI adds its run's
startup_ms."""


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def street(tmp_path_factory) -> dict[str, Any]:
    """A 6-place simulated street mapped with the shipped oreos-eq, and query files in every format."""
    from oreos.localization.localizer import load_model
    from oreos.map.place_map import PlaceMap

    root = tmp_path_factory.mktemp("service")
    ds = StreetDataset(street_world(), n=6, step_m=12.0)
    PlaceMap.build(ds, load_model(), every_m=None).save(root / "map")
    pts = rotate_points_yaw(ds.read_points(2), 90.0).astype(np.float32)  # place 2 (x = 34 m), points turned by 90 deg
    files = {"bin": root / "q.bin", "npy": root / "q.npy", "pcd": root / "q.pcd", "ply": root / "q.ply"}
    pts.tofile(files["bin"])
    np.save(files["npy"], pts)
    write_pcd(files["pcd"], pts)
    write_ply(files["ply"], pts)
    bad = root / "bad.bin"
    bad.write_bytes(b"\x01\x02\x03")
    return {"root": root, "map": root / "map", "ds": ds, "files": files, "bad": bad,
            "truth": (34.0, 0.0, -90.0)}  # points turned +90 deg: a sensor turned -90


def _config(street: dict[str, Any], **kw: Any) -> ServiceConfig:
    return ServiceConfig(map_dir=street["map"], **{"workers": 2, "queue": 2, **kw})


@pytest.fixture(scope="module")
def server(street) -> Iterator[BackgroundServer]:
    with BackgroundServer(LocalizationService(_config(street, token=TOKEN))) as srv:
        yield srv


def _post(url: str, data: bytes, name: str | None, token: str | None = TOKEN, **kw: Any) -> httpx.Response:
    headers = {"X-Filename": name} if name is not None else {}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    return httpx.post(url + "/localize", content=data, headers=headers, timeout=60, **kw)


def _close_to(line: dict[str, Any], truth: tuple[float, float, float], tol_m: float = 0.5) -> bool:
    x, y, yaw = truth
    dyaw = (line["yaw_deg"] - yaw + 180.0) % 360.0 - 180.0
    return bool(line["success"]) and abs(line["x"] - x) < tol_m and abs(line["y"] - y) < tol_m and abs(dyaw) < 2.0


class Gate:
    """A stand-in localizer whose calls block until released (so workers are provably busy), or raise."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.entered = threading.Semaphore(0)
        self.calls = 0

    def localize(self, points: np.ndarray, k: int | None = None) -> LocalizationResult:
        self.calls += 1
        if len(points) == 13:  # a scan of 13 points: a bug in the localizer
            raise RuntimeError("boom")
        self.entered.release()
        assert self.release.wait(60)
        return LocalizationResult(False, "gated", status="not_verified")


def _gated(street: dict[str, Any], **kw: Any) -> tuple[BackgroundServer, Gate]:
    gate = Gate()
    return BackgroundServer(LocalizationService(_config(street, **kw), load=lambda: gate)).start(), gate


def _in_thread(fn: Callable[[], Any]) -> tuple[threading.Thread, list[Any]]:
    out: list[Any] = []
    t = threading.Thread(target=lambda: out.append(fn()), daemon=True)
    t.start()
    return t, out


def _wait_for(cond: Callable[[], bool], what: str) -> None:
    for _ in range(6000):  # a hang guard, not a timing assertion
        if cond():
            return
        time.sleep(0.01)
    raise AssertionError(f"never: {what}")


SMALL = np.ones((200, 4), np.float32).tobytes()  # a readable .bin of 200 points


def _npy_bytes(arr: np.ndarray) -> bytes:
    import io

    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


# ---------------------------------------------------------------------------- answers
def test_localize_answers_the_json_line_of_the_cli(street, server):
    q = street["files"]["bin"]
    r = runner.invoke(app, ["localize", str(street["map"]), str(q), "--json"])
    assert r.exit_code == 0, r.output
    cli = json.loads(r.stdout.splitlines()[0])
    resp = _post(server.url, q.read_bytes(), "q.bin")
    assert resp.status_code == 200, resp.text
    line = resp.json()
    assert set(line) == JSON_KEYS and set(line["timings_ms"]) == set(cli["timings_ms"])
    assert line["scan"] == "q.bin"
    for key in JSON_KEYS - {"scan", "timings_ms"}:
        assert line[key] == cli[key], key
    assert _close_to(line, street["truth"])
    assert "queue;dur=" in resp.headers["server-timing"]


def test_every_answer_is_a_line_of_the_one_schema(street, server):
    """The service's JSON lacked T_world_scan and time_s, which the CLI gives (issue 26): one function makes both,
    and both fit docs/result.schema.json."""
    from test_result_schema import check_line

    ok = _post(server.url, street["files"]["bin"].read_bytes(), "q.bin").json()
    elsewhere = StreetDataset(street_world(seed=5), n=3, step_m=15.0).read_points(1).astype(np.float32)
    failed = _post(server.url, elsewhere.tobytes(), "elsewhere.bin").json()
    tiny = _post(server.url, SMALL, "tiny.bin").json()  # read, but no scan to localize
    for line in (ok, failed, tiny):
        check_line(line)
        assert set(line) == JSON_KEYS and line["time_s"] is None
    assert ok["success"] and failed["status"] == "not_verified" and not tiny["success"]
    T = np.asarray(ok["T_world_scan"])
    assert np.allclose(T[:2, 3], [ok["x"], ok["y"]], atol=1e-4) and abs(wrap_deg(yaw_deg_of(T) - ok["yaw_deg"])) < 1e-3
    assert failed["T_world_scan"] is None and tiny["T_world_scan"] is None


@pytest.mark.parametrize("fmt", ["npy", "pcd", "ply"])
def test_x_filename_picks_the_reader(street, server, fmt):
    path = street["files"][fmt]
    assert _close_to(_post(server.url, path.read_bytes(), f"some/dir/{path.name}").json(), street["truth"])


def test_multipart_upload(street, server):
    q = street["files"]["ply"]
    resp = httpx.post(server.url + "/localize", files={"scan": ("q.ply", q.read_bytes())},
                      headers={"Authorization": f"Bearer {TOKEN}"}, timeout=60)
    assert resp.status_code == 200, resp.text
    assert resp.json()["scan"] == "q.ply" and _close_to(resp.json(), street["truth"])
    empty = httpx.post(server.url + "/localize", files={"note": (None, "hello")},
                       headers={"Authorization": f"Bearer {TOKEN}"})
    assert empty.status_code == 400 and "holds no file" in empty.json()["error"]


def test_a_scan_that_is_read_but_not_localized_is_a_200_answer(street, server):
    far = rotate_points_yaw(StreetDataset(street_world(seed=5), n=3).read_points(1), 0.0).astype(np.float32)
    line = _post(server.url, far.tobytes(), "elsewhere.bin").json()
    assert line["success"] is False and line["status"] == "not_verified" and line["x"] is None
    tiny = _post(server.url, SMALL[: 16 * 50], "tiny.bin").json()
    assert tiny["status"] == "bad_scan" and tiny["success"] is False


# ---------------------------------------------------------------------------- bad requests
def test_a_bad_payload_gets_the_clis_one_line_message(street, server):
    r = runner.invoke(app, ["localize", str(street["map"]), str(street["bad"]), "--json"])
    cli_reason = json.loads(r.stdout.splitlines()[0])["reason"]
    resp = _post(server.url, street["bad"].read_bytes(), "bad.bin")
    assert resp.status_code == 400
    body = resp.json()
    assert body["status"] == "unreadable" and "\n" not in body["error"]
    assert cli_reason == "cannot read scan: " + body["error"].replace("bad.bin", str(street["bad"]), 1)


@pytest.mark.parametrize("name,data,status,words", [
    ("b.bin", b"", 400, "the file is empty"),
    ("b.npy", b"PK\x03\x04rest of a zip", 400, "an .npz?"),
    ("b.npy", _npy_bytes(np.zeros((1000, 4), np.float32))[:300], 400, "truncated or a corrupt header"),
    ("b.ply", b"ply\nformat ascii 1.0\nelement vertex 10\n", 400, "b.ply"),
    ("b.pcd", b"not a pcd at all", 400, "b.pcd"),
    ("b.txt", SMALL, 400, "unknown scan extension '.txt'"),
    (None, SMALL, 400, "X-Filename"),
    ("bad\x01name.bin", SMALL, 400, "control characters"),
])
def test_bad_payloads_get_4xx(server, name, data, status, words):
    try:
        resp = _post(server.url, data, name)
    except httpx.LocalProtocolError:  # httpx itself refuses a control character in a header
        assert name is not None and "\x01" in name
        return
    assert resp.status_code == status, resp.text
    assert words in resp.json()["error"] and "\n" not in resp.json()["error"]


def _npy_header(shape: str) -> bytes:
    """An .npy file whose header claims ``shape`` (float32), followed by 64 bytes of data."""
    head = ("{'descr': '<f4', 'fortran_order': False, 'shape': %s, }" % shape).ljust(117) + "\n"
    return b"\x93NUMPY\x01\x00" + len(head).to_bytes(2, "little") + head.encode() + b"\x00" * 64


_PCD_HEAD = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH {n}\nHEIGHT 1\nPOINTS {n}\nDATA {d}\n"
_PLY_HEAD = "ply\nformat {f} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\nend_header\n"


@pytest.mark.parametrize("name,data", [
    ("shape.npy", _npy_header("(-2, -2)")),
    ("huge.npy", _npy_header("(0, %d)" % 10**26)),
    ("many.npy", _npy_header("(%d, 4)" % 10**15)),
    ("huge.pcd", _PCD_HEAD.format(n=10**20, d="ascii").encode() + b"1 2 3\n"),
    ("huge_bin.pcd", _PCD_HEAD.format(n=10**20, d="binary").encode() + b"\x00" * 64),
    ("huge.ply", _PLY_HEAD.format(f="ascii", n=10**20).encode() + b"1 2 3\n"),
    ("huge_bin.ply", _PLY_HEAD.format(f="binary_little_endian", n=10**20).encode() + b"\x00" * 64),
])
def test_a_malformed_scan_header_is_a_400_with_one_line(server, name, data):
    """Headers claiming impossible or huge shapes: whatever the reader raises on the client's bytes (an
    OreosError, or numpy's ValueError, an OverflowError), the answer is a 400 naming the client's file."""
    resp = _post(server.url, data, name)
    assert resp.status_code == 400, resp.text
    body = resp.json()
    assert body["status"] == "unreadable" and body["error"].startswith(name + ": ")
    assert "\n" not in body["error"] and "Traceback" not in body["error"] and "oreos-serve-" not in body["error"]
    assert _post(server.url, SMALL, "after.bin").status_code == 200  # the worker goes on


def test_an_unexpected_exception_is_a_500_with_one_line_and_no_traceback(street):
    srv, gate = _gated(street, workers=1, queue=0)
    gate.release.set()

    def broken() -> dict[str, Any]:
        raise KeyError("a bug\nover two lines")

    try:
        srv.service.map_info = broken  # type: ignore[method-assign]
        resp = httpx.get(srv.url + "/map", timeout=60)
        assert resp.status_code == 500 and resp.headers["content-type"] == "application/json"
        body = resp.json()
        assert body["status"] == "internal_error" and "KeyError" in body["error"]
        assert "\n" not in body["error"] and "Traceback" not in resp.text and "File " not in resp.text
        assert httpx.get(srv.url + "/health", timeout=60).status_code == 200  # the service goes on
    finally:
        srv.stop()


def test_bad_k_and_too_large_and_paths_in_names(street):
    with BackgroundServer(LocalizationService(_config(street, max_mb=0.5))) as srv:
        q = street["files"]["bin"].read_bytes()
        assert len(q) > 0.5 * 2**20
        big = httpx.post(srv.url + "/localize", content=q, headers={"X-Filename": "q.bin"})
        assert big.status_code == 413 and big.json()["status"] == "too_large"
        multi = httpx.post(srv.url + "/localize", files={"scan": ("q.bin", q)})
        assert multi.status_code == 413
        assert httpx.post(srv.url + "/localize?k=0", content=SMALL, headers={"X-Filename": "s.bin"}).status_code == 400
        assert httpx.post(srv.url + "/localize?k=x", content=SMALL, headers={"X-Filename": "s.bin"}).status_code == 400
        ok = httpx.post(srv.url + "/localize?k=2", content=SMALL, headers={"X-Filename": "../../../etc/s.bin"})
        assert ok.status_code == 200 and ok.json()["scan"] == "../../../etc/s.bin"
    assert safe_name("../../etc/passwd.bin").as_posix() == "passwd.bin"
    assert safe_name("a/velodyne_sync/1.bin").as_posix() == "velodyne_sync/1.bin"
    assert safe_name("velodyne_sync/1.npy").as_posix() == "1.npy"


def test_an_nclt_payload_under_velodyne_sync_reads_as_nclt():
    real = shared_data_dir() / "nclt" / "2012-01-15" / "velodyne_sync" / "1326652795280148.bin"
    if real.is_file():
        data = real.read_bytes()
    else:  # synthetic NCLT records: uint16 x y z (value * 0.005 - 100 m), uint8 intensity, uint8 laser
        rec = np.zeros(500, dtype=[("x", "<u2"), ("y", "<u2"), ("z", "<u2"), ("i", "u1"), ("l", "u1")])
        rec["x"], rec["y"], rec["z"] = 22000, 20000, 20000  # (10, 0, 0) m
        data = rec.tobytes()
    scratch = ScratchDir()
    try:
        nclt = scratch.read(ScanPayload("velodyne_sync/1.bin", data))
        assert len(nclt) == len(data) // 8 and np.abs(nclt[:, :3]).max() < 200
        with pytest.raises(UnreadableScan, match=r"^x\.bin: size \d+ bytes is not a whole number of KITTI"):
            scratch.read(ScanPayload("x.bin", data[:-4] if len(data) % 16 == 0 else data))
    finally:
        scratch.close()
    assert not scratch.path.exists()


# ---------------------------------------------------------------------------- bounded concurrency
def test_the_queue_bound_answers_503_exactly_when_full(street):
    srv, gate = _gated(street, workers=1, queue=1, retry_after_s=2.0)
    try:
        a, a_out = _in_thread(lambda: _post(srv.url, SMALL, "a.bin", token=None))
        assert gate.entered.acquire(timeout=60)  # a runs
        b, b_out = _in_thread(lambda: _post(srv.url, SMALL, "b.bin", token=None))
        _wait_for(lambda: srv.service.stats().waiting == 1, "b waiting")
        c = _post(srv.url, SMALL, "c.bin", token=None)
        assert c.status_code == 503 and c.headers["retry-after"] == "2"
        assert c.json()["status"] == "busy" and "1 localizations running and 1 waiting" in c.json()["error"]
        with pytest.raises(Busy) as busy:
            OreosClient(srv.url).localize(SMALL, filename="d.bin")
        assert busy.value.retry_after_s == 2.0 and busy.value.received_status == 503
        gate.release.set()
        a.join(60), b.join(60)
        assert [r.status_code for r in a_out + b_out] == [200, 200]
        assert a_out[0].json()["reason"] == "gated"
        assert _post(srv.url, SMALL, "e.bin", token=None).status_code == 200  # the slots were given back
        st = srv.service.stats()
        assert (st.completed, st.rejected, st.admitted) == (3, 2, 0)
    finally:
        gate.release.set()
        srv.stop()


def test_a_request_past_its_deadline_gets_504_and_frees_its_slot(street):
    srv, gate = _gated(street, workers=1, queue=1, timeout_s=0.3)
    try:
        a, a_out = _in_thread(lambda: _post(srv.url, SMALL, "a.bin", token=None))
        assert gate.entered.acquire(timeout=60)
        late = _post(srv.url, SMALL, "b.bin", token=None)  # waits behind a, never runs
        assert late.status_code == 504 and late.json()["status"] == "timeout"
        a.join(60)
        assert a_out[0].status_code == 504  # a too: it is still running, so its slot is still held
        st = srv.service.stats()
        assert (st.running, st.waiting) == (1, 0)
        c, c_out = _in_thread(lambda: _post(srv.url, SMALL, "c.bin", token=None))
        _wait_for(lambda: srv.service.stats().waiting == 1, "c admitted in b's slot")
        gate.release.set()
        c.join(60)
        assert c_out[0].status_code == 200
        assert gate.calls == 2  # a and c ran; b was dropped before it ran
    finally:
        gate.release.set()
        srv.stop()


def test_a_bug_in_the_localizer_is_a_500_and_the_workers_go_on(street):
    srv, gate = _gated(street, workers=1, queue=0)
    gate.release.set()
    try:
        for _ in range(3):
            bug = _post(srv.url, SMALL[: 16 * 13], "bug.bin", token=None)
            assert bug.status_code == 500 and "RuntimeError: boom" in bug.json()["error"]
            assert _post(srv.url, SMALL, "ok.bin", token=None).status_code == 200
        st = srv.service.stats()
        assert (st.failed, st.completed) == (3, 3)
    finally:
        srv.stop()


def test_the_k_of_a_request_is_the_number_of_candidates_tried(street):
    """``?k=`` reaches :meth:`Localizer.localize` and sets how many candidate places it verifies (the real
    localizer of the street map, watched for the candidates of each result)."""
    from oreos.localization.localizer import Localizer

    class Watched:
        def __init__(self, loc: Localizer) -> None:
            self.loc, self.candidates = loc, []

        def localize(self, points: np.ndarray, k: int | None = None) -> LocalizationResult:
            res = self.loc.localize(points, k)
            self.candidates.append([c.index for c in res.candidates])
            return res

    cfg = _config(street, k=4, workers=1)
    watched = Watched(Localizer.load(street["map"], config=cfg.localizer_config()))
    q = street["files"]["bin"].read_bytes()
    with BackgroundServer(LocalizationService(cfg, load=lambda: watched)) as srv:
        for query, want in (("?k=1", 1), ("?k=3", 3), ("", 4), ("?k=50", 6)):  # none: --k; more than the map: all
            resp = httpx.post(srv.url + "/localize" + query, content=q, headers={"X-Filename": "q.bin"}, timeout=60)
            assert resp.status_code == 200 and _close_to(resp.json(), street["truth"]), resp.text
            assert len(watched.candidates[-1]) == len(set(watched.candidates[-1])) == want, (query, watched.candidates)
        assert OreosClient(srv.url).localize(q, filename="q.bin", k=2)["success"] is True
        assert len(watched.candidates[-1]) == 2


def test_worker_pool_alone():
    seen: list[int] = []
    pool: WorkerPool[int] = WorkerPool(2, 1, lambda i: 10 + i)
    gate = threading.Event()
    futs = [pool.submit(lambda ctx: (gate.wait(60), ctx)[1]) for _ in range(3)]
    with pytest.raises(Busy):
        pool.submit(lambda ctx: ctx)
    gate.set()
    seen = sorted(f.result(60) for f in futs)
    assert set(seen) <= {10, 11} and len(seen) == 3
    boom = pool.submit(lambda ctx: 1 // 0)
    with pytest.raises(ZeroDivisionError):
        boom.result(60)
    assert pool.submit(lambda ctx: ctx + 1).result(60) in (11, 12)
    assert pool.close(5.0)
    with pytest.raises(ServiceError, match="stopping"):
        pool.submit(lambda ctx: ctx)


def test_worker_processes_answer_the_same_and_a_dead_one_is_restarted(street):
    with BackgroundServer(LocalizationService(_config(street, processes=True, workers=1, queue=0))) as srv:
        q = street["files"]["bin"]
        line = _post(srv.url, q.read_bytes(), "q.bin", token=None).json()
        assert set(line) == JSON_KEYS and _close_to(line, street["truth"])
        bad = _post(srv.url, b"\x01\x02\x03", "bad.bin", token=None)
        assert bad.status_code == 400 and bad.json()["error"].startswith("bad.bin: size 3 bytes")
        child = srv.service.contexts[0]
        assert not list(child._scratch.path.rglob("*.bin"))  # the payload files handed to the child are gone
        first = child.pid
        os.kill(first, signal.SIGKILL)
        _wait_for(lambda: not child._proc.is_alive(), "the child died")
        again = _post(srv.url, q.read_bytes(), "q.bin", token=None)
        assert again.status_code == 200 and _close_to(again.json(), street["truth"])
        assert child.pid != first
        assert httpx.get(srv.url + "/map").json()["places"] == 6


# ---------------------------------------------------------------------------- state, token, client, CLI
def test_health_is_not_ready_while_loading_and_after_a_failed_load(street):
    loaded = threading.Event()
    gate = Gate()
    gate.release.set()
    svc = LocalizationService(_config(street), load=lambda: (loaded.wait(60), gate)[1])
    svc.start()
    with BackgroundServer(svc) as srv:
        h = httpx.get(srv.url + "/health")
        assert h.status_code == 503 and h.json()["state"] == "loading" and "retry-after" in h.headers
        r = httpx.post(srv.url + "/localize", content=SMALL, headers={"X-Filename": "a.bin"})
        assert r.status_code == 503 and "still loading" in r.json()["error"]
        loaded.set()
        assert OreosClient(srv.url).wait_ready(60)["ready"] is True
        assert httpx.get(srv.url + "/health").status_code == 200

    map_dir = Path(street["map"])

    def fail() -> Any:
        raise MapError(f"{map_dir.resolve()}/manifest.json: checksum mismatch")

    with BackgroundServer(LocalizationService(_config(street), load=fail)) as srv:
        h = httpx.get(srv.url + "/health")  # no token needed: the server's path to the map is never shown
        assert h.status_code == 503 and h.json()["state"] == "failed"
        assert h.json()["error"] == f"{map_dir.name}/manifest.json: checksum mismatch"
        with pytest.raises(ServiceError, match=f"could not be loaded: {map_dir.name}/manifest.json: checksum mismatch"):
            OreosClient(srv.url).wait_ready(10)
    assert srv.service.state == "failed"  # stopping keeps it: the CLI exits 1 with the message


def test_cli_serve_of_a_map_that_fails_to_load_exits_1_with_one_line(street, tmp_path):
    broken = tmp_path / "map"
    shutil.copytree(street["map"], broken)
    v = broken / "v.npy"
    v.write_bytes(v.read_bytes()[:-8])  # its manifest is fine, the array is short: the load fails
    r = subprocess.run([sys.executable, "-c", "from oreos.cli.main import app; app()", "serve", str(broken), "--port", "0",
                        "--threads"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stderr
    errors = [line for line in r.stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and errors[0].startswith("error: ") and "v.npy" in errors[0], r.stderr


def test_the_token(street, server):
    q = street["files"]["bin"].read_bytes()
    assert _post(server.url, q, "q.bin", token=None).status_code == 401
    wrong = _post(server.url, q, "q.bin", token="x" * 26)
    assert wrong.status_code == 401 and wrong.json()["error"] == "wrong token"
    assert httpx.get(server.url + "/map").status_code == 401
    assert httpx.get(server.url + "/health").status_code == 200  # health tells nothing about the map
    info = OreosClient(server.url, token=TOKEN).map_info()
    assert info["places"] == 6 and info["sensor"]["name"] == "hdl64" and info["model"]["arch"] == "oreos-eq"
    assert info["workers"] == 2 and info["queue"] == 2
    with pytest.raises(ConfigError, match="--token is required"):
        ServiceConfig(map_dir=street["map"], host="0.0.0.0")
    with pytest.raises(ConfigError, match="at least 16"):
        ServiceConfig(map_dir=street["map"], token="short")
    assert ServiceConfig(map_dir=street["map"], host="0.0.0.0", token=TOKEN).token == TOKEN
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("10.1.2.3")


def _option_help(command: str, option: str) -> str:
    import typer

    cmd = typer.main.get_command(app).commands[command]
    return next(p.help for p in cmd.params if option in getattr(p, "opts", ()))


def test_the_serve_help_says_what_the_token_protects_and_that_workers_are_processes(street, server):
    """--token's help named /localize and /map; the token also guards /openapi.json (and turns off /docs and
    /redoc); --workers was called threads, and processes are the default (issue 26)."""
    from oreos.service.app import create_app

    routes = {r.path for r in create_app(LocalizationService(_config(street))).routes
              if not r.path.startswith("/docs/")}  # /docs/oauth2-redirect: a part of /docs
    assert {"/health", "/map", "/localize", "/openapi.json", "/docs", "/redoc"} <= routes
    said = _option_help("serve", "--token")
    named = set(re.findall(r"(/[a-z][a-z.]*)", said))
    assert named == routes, said  # every route is named, and says what the token does to it
    for path in routes:
        got = (_post(server.url, SMALL, "q.bin", token=None) if path == "/localize"
               else httpx.get(server.url + path)).status_code
        guarded, off = got == 401, got == 404
        assert guarded == (f"{path}" in said.split("guards", 1)[1].split(";", 1)[0]), (path, got, said)
        assert off == (path in ("/docs", "/redoc")), (path, got)
    assert httpx.get(server.url + "/health").status_code == 200 and "/health stays open" in said
    workers = _option_help("serve", "--workers")
    assert "processes" in workers and "--threads" in workers and "Threads running" not in workers


def test_the_api_pages_need_the_token_and_map_shows_no_path(street, server):
    for page in ("/docs", "/redoc"):  # a browser cannot send the token: off when there is one
        assert httpx.get(server.url + page).status_code == 404
    schema = httpx.get(server.url + "/openapi.json")
    assert schema.status_code == 401 and schema.json()["status"] == "unauthorized"
    assert httpx.get(server.url + "/openapi.json", headers={"Authorization": "Bearer " + "x" * 26}).status_code == 401
    ok = httpx.get(server.url + "/openapi.json", headers={"Authorization": f"Bearer {TOKEN}"})
    assert ok.status_code == 200 and "/localize" in ok.json()["paths"] and "/openapi.json" not in ok.json()["paths"]
    resp = httpx.get(server.url + "/map", headers={"Authorization": f"Bearer {TOKEN}"})
    info = resp.json()
    assert info["map"] == "map" and info["places"] == 6 and info["dataset"] == "street"
    assert info["map_sha256"] == json.loads((street["map"] / "manifest.json").read_text())["manifest_sha256"]
    assert info["model"]["weights_source"] == "packaged:oreos-eq"
    strings = re.findall(r'"([^"]*)"', resp.text)  # every key and value of the answer
    assert str(street["root"]) not in resp.text and not [v for v in strings if "/" in v and not v.startswith("packaged:")]
    with BackgroundServer(LocalizationService(_config(street))) as open_srv:  # no token (loopback): all open
        assert httpx.get(open_srv.url + "/docs").status_code == 200
        assert httpx.get(open_srv.url + "/openapi.json").status_code == 200


def test_the_client(street, server):
    with OreosClient(server.url, token=TOKEN) as client:
        assert client.health()["ready"] is True
        assert _close_to(client.localize(street["files"]["pcd"], k=3), street["truth"])
        assert client.localize(street["files"]["bin"].read_bytes(), filename="q.bin")["scan"] == "q.bin"
        with pytest.raises(UnreadableScan, match="^bad.bin: size 3 bytes"):
            client.localize(street["bad"])
        with pytest.raises(BadRequest, match="no file name|needs filename"):
            client.localize(b"1234")
        with pytest.raises(ServiceError, match="cannot read the file"):
            client.localize(street["root"] / "missing.bin")
    with pytest.raises(ServiceError, match="ConnectError"):
        OreosClient("http://127.0.0.1:9", timeout_s=5).health()


def test_the_workers_warm_up_before_the_first_answer(street, monkeypatch):
    """The first answer's timings_ms are its localization, not a cold start: the localizer is warmed up at load,
    before the service is ready (thread workers here; each worker process does the same in procs._child)."""
    from oreos.localization.localizer import Localizer

    calls: list[str] = []
    real_warm_up, real_localize = Localizer.warm_up, Localizer.localize
    monkeypatch.setattr(Localizer, "warm_up", lambda self: calls.append("warm_up") or real_warm_up(self))
    monkeypatch.setattr(Localizer, "localize",
                        lambda self, points, k=None: calls.append("localize") or real_localize(self, points, k))
    with BackgroundServer(LocalizationService(_config(street, workers=1, queue=0))) as srv:
        r = _post(srv.url, street["files"]["bin"].read_bytes(), "q.bin", token=None)
    assert r.status_code == 200 and _close_to(r.json(), street["truth"]), r.text
    assert calls == ["warm_up", "localize"]


def test_the_localizer_options_reach_every_worker(street):
    from oreos.localization.localizer import LocalizerConfig

    default = _config(street).localizer_config()
    assert default.cache_mb == LocalizerConfig().cache_mb and default.preload == 0
    cfg = _config(street, cache_mb=50.0, preload=3, k=2).localizer_config()
    assert (cfg.cache_mb, cfg.preload, cfg.k) == (50.0, 3, 2)


def test_cli_serve_refuses_bad_options_with_one_line(street, tmp_path):
    for args, words in [([str(tmp_path / "nomap")], "nomap"),
                        ([str(street["map"]), "--host", "0.0.0.0"], "--token is required"),
                        ([str(street["map"]), "--workers", "0"], "--workers must be in"),
                        ([str(street["map"]), "--port", "70000"], "--port must be in"),
                        ([str(street["map"]), "--cache-mb", "-1"], "--cache-mb must be")]:
        r = runner.invoke(app, ["serve", *args])
        assert r.exit_code == 1, (args, r.output)
        assert r.output.count("error:") == 1 and words in r.output and "Traceback" not in r.output
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        r = runner.invoke(app, ["serve", str(street["map"]), "--port", str(taken.getsockname()[1])])
        assert r.exit_code == 1 and "cannot listen on 127.0.0.1" in r.output


def _scratch_of(pid: int) -> list[Path]:
    """The scratch folders of the server process ``pid`` (``/dev/shm/oreos-serve-PID-*``)."""
    return sorted(Path(scratch_root() or tempfile.gettempdir()).glob(f"{SCRATCH_PREFIX}{pid}-*"))


def test_cli_serve_runs_worker_processes_by_default(street):
    proc = subprocess.Popen([sys.executable, "-c", "from oreos.cli.main import app; app()", "serve", str(street["map"]),
                             "--port", "0", "--workers", "2"], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                            text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()
        assert "2 worker processes" in first, first
        _wait_for(lambda: len(_scratch_of(proc.pid)) == 2, "a scratch folder a worker")  # the children load now
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(60) == 0
    assert _scratch_of(proc.pid) == []  # SIGTERM while loading: removed (they were left, empty)


def test_every_scratch_folder_is_removed_on_stop(street):
    with BackgroundServer(LocalizationService(_config(street))) as srv:
        folders = [w.scratch.path for w in srv.service.contexts]
        assert len(folders) == 2 and all(f.is_dir() and f.name.startswith(f"{SCRATCH_PREFIX}{os.getpid()}-")
                                         for f in folders)
        assert _post(srv.url, street["files"]["bin"].read_bytes(), "q.bin", token=None).status_code == 200
    assert not any(f.exists() for f in folders)
    loaded = threading.Event()  # stopped while loading: the folders it made are removed, the load stops quietly
    made: list[Path] = []

    def slow_load() -> Any:
        made.append(svc.new_scratch().path)
        assert loaded.wait(60)
        return Gate()

    svc = LocalizationService(_config(street), load=slow_load)
    svc.start()
    _wait_for(lambda: bool(made), "the load started")
    svc.close(0.0)
    assert not made[0].exists()
    loaded.set()
    assert not svc.wait_ready(60) and svc.state == "stopping" and svc.contexts == []
    with pytest.raises(ServiceError, match="stopping"):
        svc.new_scratch()


# ---------------------------------------------------------------------------- connections: timeouts, cap, disconnects
class _Records(logging.Handler):
    """The log records of some loggers (uvicorn's own do not reach the root logger)."""

    def __init__(self, *names: str) -> None:
        super().__init__(logging.DEBUG)
        self.records: list[logging.LogRecord] = []
        self.loggers = [logging.getLogger(n) for n in names]

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)

    def __enter__(self) -> _Records:
        self.levels = [lg.level for lg in self.loggers]
        for lg in self.loggers:
            lg.addHandler(self)
            lg.setLevel(logging.DEBUG)
        return self

    def __exit__(self, *exc: Any) -> None:
        for lg, level in zip(self.loggers, self.levels):
            lg.removeHandler(self)
            lg.setLevel(level)


def _raw(srv: BackgroundServer) -> socket.socket:
    return socket.create_connection(srv.sock.getsockname()[:2], timeout=30)  # 30 s: a hang guard only


def _closed_by_server(sock: socket.socket, chunks: int = 200) -> bool:
    """Whether the server closes ``sock`` (reads until EOF; False if it answers more than ``chunks`` reads)."""
    for _ in range(chunks):
        try:
            if not sock.recv(65536):
                return True
        except ConnectionResetError:
            return True
    return False


def _head(name: str, length: int) -> bytes:
    return (f"POST /localize HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Filename: {name}\r\n"
            f"Content-Length: {length}\r\n\r\n").encode()


def test_a_client_gone_mid_body_is_one_line_of_the_log(street):
    srv, gate = _gated(street, workers=1, queue=0)
    gate.release.set()
    try:
        with _Records("uvicorn.error", "uvicorn", "oreos") as log:
            s = _raw(srv)
            s.sendall(_head("gone.bin", 100_000) + SMALL[:1000])  # 1,000 of 100,000 bytes, then gone
            s.close()
            _wait_for(lambda: any("disconnected" in r.getMessage() for r in log.records), "the disconnect logged")
            assert _post(srv.url, SMALL, "after.bin", token=None).status_code == 200
        gone = [r for r in log.records if "disconnected" in r.getMessage()]
        assert len(gone) == 1 and "\n" not in gone[0].getMessage() and gone[0].exc_info is None
        assert "POST /localize" in gone[0].getMessage()
        assert not [r for r in log.records if r.exc_info or r.levelno >= logging.ERROR], \
            [r.getMessage() for r in log.records]
        assert srv.service.stats().admitted == 0  # nothing was queued for it
    finally:
        srv.stop()


def test_slow_and_idle_connections_are_closed_and_a_slow_body_gets_408(street):
    srv, gate = _gated(street, workers=1, queue=1, header_timeout_s=0.3, body_timeout_s=0.3, keep_alive_s=0.3)
    gate.release.set()
    try:
        idle = [_raw(srv) for _ in range(5)]  # connected, never a byte
        assert all(_closed_by_server(s) for s in idle)
        slow = _raw(srv)  # headers a byte at a time: each byte would reset uvicorn's keep-alive timer
        slow.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        with pytest.raises(OSError):
            for _ in range(300):  # 300 x 50 ms = 15 s, 50 times the header deadline: a hang guard
                slow.sendall(b"X")
                time.sleep(0.05)
        body = _raw(srv)  # headers whole, then 1,000 of its 100,000 bytes
        body.sendall(_head("slow.bin", 100_000) + SMALL[:1000])
        answer = b""
        while chunk := body.recv(65536):
            answer += chunk
        head, _, text = answer.partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.1 408 ") and b"connection: close" in head.lower()
        err = json.loads(text)
        assert err["status"] == "request_timeout" and "within 0.3 s (1000 bytes came)" in err["error"]
        kept = _raw(srv)  # an answered keep-alive connection is closed once idle
        kept.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        assert kept.recv(65536).startswith(b"HTTP/1.1 200 ") and _closed_by_server(kept)
        assert _post(srv.url, SMALL, "ok.bin", token=None).status_code == 200  # nothing stuck
        assert srv.service.stats().admitted == 0 and gate.calls == 1
    finally:
        srv.stop()


def test_connections_beyond_the_cap_are_closed_and_a_full_server_answers_503(street):
    srv, gate = _gated(street, workers=1, queue=0, max_connections=4, header_timeout_s=60.0)
    gate.release.set()
    try:
        held = [_raw(srv) for _ in range(3)]
        at_cap = _raw(srv)  # the 4th: open, but a request on it finds the server full
        at_cap.sendall(b"GET /health HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        answer = at_cap.recv(65536)
        while not answer.endswith(b"}"):  # the body may come in a packet of its own
            more = at_cap.recv(65536)
            assert more, answer
            answer += more
        assert answer.startswith(b"HTTP/1.1 503 ") and b"retry-after: 1" in answer.lower()
        head, _, body = answer.partition(b"\r\n\r\n")
        assert b"application/json" in head and json.loads(body) == {  # the service's own error, not uvicorn's text
            "error": "the server holds 4 open connections, the most allowed; retry later", "status": "busy"}
        _wait_for(lambda: _closed_by_server(at_cap), "the full server closed it")
        _wait_for(lambda: len(srv._server.server_state.connections) == 3, "the 503 connection gone")
        filler = _raw(srv)  # 4 open again
        _wait_for(lambda: len(srv._server.server_state.connections) == 4, "4 open")
        beyond = [_raw(srv) for _ in range(3)]  # 5th to 7th: closed at once, without an answer
        assert all(_closed_by_server(s) for s in beyond)
        for s in held:  # the held ones are still open (the header deadline is 60 s)
            s.setblocking(False)
            with pytest.raises(BlockingIOError):
                s.recv(1)
        for s in [*held, filler]:
            s.close()
        _wait_for(lambda: httpx.get(srv.url + "/health", timeout=30).status_code == 200, "served again")
    finally:
        srv.stop()


def test_the_connection_options_are_checked(street):
    for bad in ({"header_timeout_s": 0}, {"body_timeout_s": -1.0}, {"keep_alive_s": float("nan")},
                {"max_connections": 0}, {"max_header_kb": 0}):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            _config(street, **bad)
    cfg = _config(street)
    assert (cfg.header_timeout_s, cfg.body_timeout_s, cfg.keep_alive_s, cfg.max_connections) == (10.0, 60.0, 5.0, 256)


# ---------------------------------------------------------------------------- the load test
@dataclass
class Query:
    name: str
    data: bytes
    truth: tuple[float, float, float] | None
    """x, y, yaw of the answer; None: a bad payload (400 expected)."""


@dataclass
class Tally:
    codes: Counter[int] = field(default_factory=Counter)
    problems: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, q: Query, resp: httpx.Response | None, exc: BaseException | None, capacity: int,
            stopping: bool = False) -> None:
        why = _check(q, resp, exc, capacity, stopping)
        with self.lock:
            self.codes[resp.status_code if resp is not None else -1] += 1
            if why:
                self.problems.append(f"{q.name}: {why}")


def _check(q: Query, resp: httpx.Response | None, exc: BaseException | None, capacity: int,
           stopping: bool = False) -> str:
    """Why an answer is wrong ("": it is right). ``stopping``: a 503 "the service is stopping" is right too."""
    if resp is None:
        return f"no answer: {exc!r}"
    body = resp.json()
    if stopping and resp.status_code == 503 and body.get("status") == "not_ready" and "stopping" in body["error"]:
        return ""
    if resp.status_code == 503:
        m = re.search(r"(\d+) localizations running and (\d+) waiting", body.get("error", ""))
        if body.get("status") != "busy" or "retry-after" not in resp.headers or not m:
            return f"503 without the busy body: {body}"
        return "" if int(m[1]) + int(m[2]) == capacity else f"503 while the queue was not full: {body['error']}"
    if q.truth is None:
        return "" if resp.status_code == 400 and body.get("status") == "unreadable" else f"bad payload got {resp.status_code}"
    if resp.status_code != 200 or set(body) != JSON_KEYS:
        return f"HTTP {resp.status_code}: {str(body)[:200]}"
    return "" if _close_to(body, q.truth, 1.0) else f"wrong answer {body['x']}, {body['y']}, {body['yaw_deg']}"


def _load(url: str, queries: list[Query], clients: int, per_client: int, capacity: int) -> Tally:
    """``clients`` threads, each sending ``per_client`` requests one after the other (round robin on queries)."""
    tally = Tally()

    def client(c: int) -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            for i in range(per_client):
                q = queries[(c * per_client + i) % len(queries)]
                try:
                    resp, exc = http.post("/localize", content=q.data, headers={"X-Filename": q.name}), None
                except httpx.HTTPError as e:
                    resp, exc = None, e
                tally.add(q, resp, exc, capacity)

    threads = [threading.Thread(target=client, args=(c,)) for c in range(clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(300)
    return tally


def _load_queries(street: dict[str, Any]) -> tuple[Path, list[Query]]:
    """Real KITTI 00 scans and their map when ../shared/data is there, else the simulated street's."""
    kitti = shared_data_dir() / "kitti" / "sequences" / "00"
    bad = Query("broken.bin", b"\x00" * 20, None)
    if not (kitti / "velodyne").is_dir():
        files = street["files"]
        return street["map"], [Query(p.name, p.read_bytes(), street["truth"]) for p in files.values()] + [bad]
    from oreos.datasets.factory import open_dataset
    from oreos.geometry import yaw_deg_of
    from oreos.localization.localizer import load_model
    from oreos.map.place_map import PlaceMap

    ds = open_dataset(kitti)
    out = street["root"] / "kitti_map"
    if not out.exists():
        PlaceMap.build(ds, load_model(), every_m=None).save(out)
    queries = []
    for i in range(len(ds)):  # the files as on disk, answered by the pose of their own frame
        T = ds.poses[i]
        queries.append(Query(ds.paths[i].name, Path(ds.paths[i]).read_bytes(), (T[0, 3], T[1, 3], yaw_deg_of(T))))
    return out, queries + [bad]


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads the server's RSS from /proc (Linux)")
def test_load_against_an_oreos_serve_process(street):
    """2 workers, queue 2: 4 clients are never refused; 8 clients get only answers, 400s for the broken
    payloads and 503s when full; RSS stays flat over ~450 requests; SIGTERM under load ends the process."""
    map_dir, queries = _load_queries(street)
    good = [q for q in queries if q.truth is not None]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", "from oreos.cli.main import app; app()", "serve", str(map_dir), "--port", "0",
                             "--workers", "2", "--queue", "2", "--timeout-s", "60", "--threads"],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=env)
    lines: list[str] = []
    url_seen = threading.Event()

    def read_stderr() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if " on http://" in line:
                url_seen.set()
        url_seen.set()  # it ended: the assertion below shows why

    threading.Thread(target=read_stderr, daemon=True).start()
    try:
        assert url_seen.wait(120)
        found = re.search(r"on (http://127\.0\.0\.1:\d+)", "".join(lines))
        assert found, "".join(lines)
        url = found[1]
        OreosClient(url).wait_ready(120)

        calm = _load(url, good, clients=4, per_client=20, capacity=4)  # clients == workers + queue: never a 503
        assert not calm.problems, calm.problems[:5]
        assert calm.codes == {200: 80}
        rss = [_rss_mb(proc.pid)]

        codes = Counter(calm.codes)
        for _ in range(2):
            busy = _load(url, queries, clients=8, per_client=20, capacity=4)
            assert not busy.problems, busy.problems[:5]
            assert set(busy.codes) <= {200, 400, 503} and busy.codes[200] > 0
            codes.update(busy.codes)
            rss.append(_rss_mb(proc.pid))
        health = httpx.get(url + "/health").json()  # the server counted what the clients saw
        assert health["ready"] and (health["running"], health["waiting"]) == (0, 0)
        assert (health["completed"], health["failed"], health["rejected"]) == (codes[200], codes[400], codes[503])
        assert rss[-1] - rss[0] < 64, rss  # one leaked 2 MB scan a request would be 640 MB

        # SIGTERM while 4 clients keep sending: every answer is a localization or a 503, then the process ends
        stop = threading.Event()
        during = Tally()

        def hammer() -> None:
            with httpx.Client(base_url=url, timeout=60) as http:
                while not stop.is_set():
                    q = good[0]
                    try:
                        resp = http.post("/localize", content=q.data, headers={"X-Filename": q.name})
                    except httpx.HTTPError:
                        return  # the server closed: expected once it stops
                    during.add(q, resp, None, 4, stopping=True)

        hammers = [threading.Thread(target=hammer) for _ in range(4)]
        for t in hammers:
            t.start()
        _wait_for(lambda: sum(during.codes.values()) >= 8, "answers before SIGTERM")
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 0, "".join(lines)
        stop.set()
        for t in hammers:
            t.join(60)
        assert not during.problems, during.problems[:5]
        assert any("stopped (SIGTERM)" in line for line in lines), "".join(lines)
        assert not any("Traceback" in line for line in lines), "".join(lines)
        assert _scratch_of(proc.pid) == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
