"""Shared by the localization tests: a synthetic street world and a hand-made yaw-equivariant model.

``ProfileModel`` is a tiny, untrained but exact :class:`DescriptorModel`:
``v`` = per-row-band range histograms pooled over azimuth (yaw invariant),
``w`` = the per-column mean range (rolls with the scan), yaw = argmax of the
circular cross-correlation. It makes the localizer testable before (and
independently of) any trained weights.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from oreos.datasets.base import ScanDataset
from oreos.geometry import invert, se2_to_matrix, transform_points
from oreos.models.base import DescriptorModel, ModelConfig


class ProfileModel(DescriptorModel):
    has_yaw = True

    def __init__(self, config: ModelConfig | None = None, bands: int = 8, bins: int = 16) -> None:
        super().__init__()
        self.config = config or ModelConfig(arch="oreos-eq", place_dim=bands * bins, orient_dim=1)
        self.bands, self.bins = bands, bins
        self.register_buffer("edges", torch.linspace(0.0, 0.5, bins + 1))

    def forward(self, images):
        b, _, rows, cols = images.shape
        x = images[:, 0]
        bands = x.reshape(b, self.bands, rows // self.bands, cols)
        hist = []
        for j in range(self.bins):
            lo, hi = self.edges[j], self.edges[j + 1]
            hist.append(((bands > lo) & (bands <= hi)).float().mean(dim=(2, 3)))
        v = torch.stack(hist, dim=2).reshape(b, -1)
        v = v / v.norm(dim=1, keepdim=True).clamp_min(1e-9)
        w = x.mean(dim=1)
        w = w - w.mean(dim=1, keepdim=True)
        w = w / w.norm(dim=1, keepdim=True).clamp_min(1e-9)
        return v, w[:, None, :]

    def estimate_yaw(self, w_query, w_map):
        q = torch.fft.rfft(w_query[:, 0].double(), dim=-1)
        m = torch.fft.rfft(w_map[:, 0].double(), dim=-1)
        n = w_query.shape[-1]
        corr = torch.fft.irfft(q * m.conj(), n=n, dim=-1)  # corr[s] = sum_c q[c] m[c - s]
        s = corr.argmax(dim=1)
        ar = torch.arange(len(s))
        c0, cm, cp = corr[ar, s], corr[ar, (s - 1) % n], corr[ar, (s + 1) % n]
        den = cm - 2 * c0 + cp
        frac = torch.where(den.abs() > 1e-12, 0.5 * (cm - cp) / den, torch.zeros_like(den))
        delta = (s.double() + frac) * 360.0 / n
        delta = (delta + 180.0) % 360.0 - 180.0
        return delta.float(), c0.clamp(0, 1).float()

    def yaw_loss(self, w_query, w_map, delta_deg):  # pragma: no cover - not trained
        raise NotImplementedError


def street_world(seed: int = 0, length_m: float = 120.0) -> np.ndarray:
    """An L-free street: ground, building facades at irregular spacing on both sides, poles, a few cars."""
    g = np.random.default_rng(seed)
    parts = []
    gx = g.uniform(-20, length_m + 20, 60000)
    gy = g.uniform(-14, 14, 60000)
    parts.append(np.c_[gx, gy, g.normal(0, 0.01, len(gx))])
    for side in (-1, 1):
        x = -20.0
        while x < length_m + 20:
            w = g.uniform(6, 18)
            depth = g.uniform(7, 11) * side
            h = g.uniform(4, 12)
            n = int(150 * w)
            t = g.uniform(x, x + w, n)
            parts.append(np.c_[t, np.full(n, depth) + g.normal(0, 0.02, n), g.uniform(0, h, n)])
            for xe in (x, x + w):  # side walls of the block
                m = 400
                parts.append(np.c_[np.full(m, xe), depth + side * g.uniform(0, 4, m), g.uniform(0, h, m)])
            x += w + g.uniform(1, 6)
    for _ in range(int(length_m / 6)):
        cx, cy = g.uniform(-10, length_m + 10), g.choice([-6.0, 6.0]) + g.normal(0, 0.3)
        a = g.uniform(0, 2 * np.pi, 300)
        parts.append(np.c_[cx + 0.15 * np.cos(a), cy + 0.15 * np.sin(a), g.uniform(0, 5, 300)])
    for _ in range(int(length_m / 15)):
        cx, cy = g.uniform(0, length_m), g.choice([-3.5, 3.5])
        n = 1500
        parts.append(np.c_[cx + g.uniform(-2.2, 2.2, n), cy + g.uniform(-0.9, 0.9, n), g.uniform(0.3, 1.5, n)])
    world = np.concatenate(parts)
    return np.c_[world, g.random(len(world))].astype(np.float32)


def scan_at(world: np.ndarray, x_m: float, y_m: float, yaw_deg: float, max_range_m: float = 60.0,
            mount_m: float = 1.73) -> np.ndarray:
    """The world's points in the frame of a sensor at (x, y, yaw), mounted ``mount_m`` above ground."""
    T = se2_to_matrix(x_m, y_m, yaw_deg, mount_m)
    pts = transform_points(world, invert(T))
    r = np.linalg.norm(pts[:, :3], axis=1)
    elev = np.degrees(np.arcsin(np.clip(pts[:, 2] / np.maximum(r, 1e-6), -1, 1)))
    fov = (elev <= 2.0) & (elev >= -24.8)  # what an HDL-64E sees
    return pts[(r < max_range_m) & (r > 1.0) & fov]


class StreetDataset(ScanDataset):
    """Scans along the street, every ``step_m`` metres, heading along +x."""

    def __init__(self, world: np.ndarray, n: int = 8, step_m: float = 12.0, sensor: str = "hdl64") -> None:
        self.world = world
        self.name = "street"
        self.sensor = sensor
        self.frame_ids = list(range(n))
        self.paths = [Path(f"street/{i:06d}.bin") for i in range(n)]
        self.poses = np.stack([se2_to_matrix(10.0 + step_m * i, 0.0, 0.0, 1.73) for i in range(n)])
        self.times_s = np.arange(n, dtype=np.float64)

    def read_points(self, index: int) -> np.ndarray:
        T = self.poses[index]
        return scan_at(self.world, T[0, 3], T[1, 3], 0.0)


def street_kitti_and_tiny_eq(root: Path) -> tuple[StreetDataset, Path, Path]:
    """A 4-place street written in KITTI layout under ``root/kitti`` and an untrained tiny oreos-eq saved beside it.

    Returns the dataset, the sequence folder and the weights file (CLI tests build maps from them).
    """
    from oreos.datasets.kitti import write_kitti_poses_text
    from oreos.models.registry import build_model
    from oreos.models.weights import save_weights

    ds = StreetDataset(street_world(), n=4, step_m=15.0)
    seq = root / "kitti" / "sequences" / "00"
    (seq / "velodyne").mkdir(parents=True)
    for i in range(len(ds)):
        ds.read_points(i).astype(np.float32).tofile(seq / "velodyne" / f"{i:06d}.bin")
    (seq / "calib.txt").write_text("Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    (seq / "times.txt").write_text("".join(f"{t:.6e}\n" for t in ds.times_s))
    (root / "kitti" / "poses").mkdir()
    (root / "kitti" / "poses" / "00.txt").write_text(write_kitti_poses_text(ds.poses, np.eye(4)))
    torch.manual_seed(0)
    cfg = ModelConfig(arch="oreos-eq", place_dim=32, orient_dim=8,
                      extra={"trunk_channels": [4, 8, 8, 8, 8], "place_hidden": 32, "orient_hidden": 8})
    weights, _ = save_weights(build_model(cfg), root / "tiny_eq")
    return ds, seq, weights


def street_kitti_map(root: Path) -> tuple[StreetDataset, Path, Path]:
    """:func:`street_kitti_and_tiny_eq` and its map, built by ``oreos build-map`` (every scan a place):
    (the dataset, the sequence folder, the map folder)."""
    from typer.testing import CliRunner

    from oreos.cli.main import app

    ds, seq, weights = street_kitti_and_tiny_eq(root)
    out = root / "map"
    r = CliRunner().invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights", str(weights), "--out", str(out)])
    assert r.exit_code == 0, r.output
    return ds, seq, out


def street_map_with_queries(root: Path) -> dict[str, Path]:
    """A map of the street (tiny oreos-eq weights, built by ``oreos build-map``) and a folder of two queries:
    ``a_turned.bin`` (scan 2 turned by 90 deg) and ``b_broken.bin`` (not a scan)."""
    from typer.testing import CliRunner

    from oreos.cli.main import app
    from oreos.geometry import rotate_points_yaw

    ds, seq, weights = street_kitti_and_tiny_eq(root)
    queries = root / "queries"
    queries.mkdir()
    rotate_points_yaw(ds.read_points(2), 90.0).astype(np.float32).tofile(queries / "a_turned.bin")
    (queries / "b_broken.bin").write_bytes(b"\x01\x02\x03")
    out = root / "map"
    r = CliRunner().invoke(app, ["build-map", str(seq), "--every-m", "0", "--weights", str(weights), "--out", str(out)])
    assert r.exit_code == 0, r.output
    return {"root": root, "seq": seq, "map": out, "queries": queries}
