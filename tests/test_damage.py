"""Damage of scans (benchmark conditions) and of cached range images (training augmentation)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.errors import ConfigError
from oreos.evaluation.damage import (
    CONDITIONS,
    azimuth_deg,
    crop_range,
    drop_points,
    get_conditions,
    occlude_sector,
    range_noise,
    remove_rings,
    ring_of,
)
from oreos.sensors.projection import project, to_uint16
from oreos.sensors import get_sensor
from oreos.training.augment import DamageAugment, beam_rows

HDL64 = get_sensor("hdl64")


def beam_scan(n_az: int = 360, r: float = 15.0) -> tuple[np.ndarray, np.ndarray]:
    """Points exactly on every HDL-64E beam, ``n_az`` azimuths each; returns points and beam index."""
    elev = np.radians(HDL64.beam_elevations().astype(np.float64))
    az = np.radians((np.arange(n_az) + 0.5) * 360.0 / n_az)  # column centres, off the pixel borders
    E, A = np.meshgrid(elev, az, indexing="ij")
    pts = np.stack([r * np.cos(E) * np.cos(A), r * np.cos(E) * np.sin(A), r * np.sin(E), np.ones_like(E)], -1)
    return pts.reshape(-1, 4).astype(np.float32), np.repeat(np.arange(len(elev)), n_az)


def test_drop_share_and_input_untouched():
    pts = synthetic_scan(20000, seed=1)
    before = pts.copy()
    out = drop_points(pts, np.random.default_rng(0), 0.3)
    assert np.array_equal(pts, before)
    assert abs(len(out) / len(pts) - 0.7) < 0.02
    with pytest.raises(ConfigError):
        drop_points(pts, np.random.default_rng(0), 1.0)


def test_sector_removes_exactly_one_sector():
    pts = synthetic_scan(20000, seed=2)
    out = occlude_sector(pts, np.random.default_rng(5), 90.0)
    start = np.random.default_rng(5).uniform(0.0, 360.0)  # the same draw
    rel = np.mod(azimuth_deg(out) - start, 360.0)
    assert rel.min() >= 90.0  # nothing left inside the sector
    assert abs(len(out) / len(pts) - 0.75) < 0.02  # uniform azimuths: a quarter removed


def test_ring_of_finds_each_beam_and_half_the_rings_go():
    pts, beam = beam_scan()
    assert np.array_equal(ring_of(pts, HDL64.beam_elevations()), beam)
    out = remove_rings(pts, np.random.default_rng(0), HDL64.beam_elevations())
    kept = np.unique(ring_of(out, HDL64.beam_elevations()))
    assert len(kept) == 32 and len(set(kept % 2)) == 1  # one parity of beams, all of it
    assert len(out) == len(pts) // 2


def test_range_noise_moves_points_along_their_ray():
    pts = synthetic_scan(20000, seed=3)
    out = range_noise(pts, np.random.default_rng(0), 0.03)
    r0, r1 = np.linalg.norm(pts[:, :3], axis=1), np.linalg.norm(out[:, :3], axis=1)
    assert np.std(r1 - r0) == pytest.approx(0.03, rel=0.05)
    cos = np.sum(pts[:, :3] * out[:, :3], axis=1) / (r0 * r1)
    assert cos.min() > 1 - 1e-6  # direction unchanged
    assert np.array_equal(out[:, 3], pts[:, 3])


def test_crop_and_conditions():
    pts = synthetic_scan(5000, seed=4)
    out = crop_range(pts, np.random.default_rng(0), 30.0)
    assert np.linalg.norm(out[:, :3], axis=1).max() <= 30.0
    assert (np.linalg.norm(pts[:, :3], axis=1) <= 30.0).sum() == len(out)
    assert [c.name for c in get_conditions(None)] == list(CONDITIONS)
    with pytest.raises(ConfigError, match="unknown condition"):
        get_conditions(["clean", "fog"])


# ----------------------------------------------------------------------------- image space


def test_beam_rows_follow_the_projection():
    rows = beam_rows(HDL64)
    assert len(rows) == 64 and rows.min() >= 0 and rows.max() <= 63
    assert np.all(np.diff(rows) >= 0)  # top beam first, row 0 at the top
    pts, beam = beam_scan()
    img = project(pts, HDL64)
    for b in (0, 20, 63):
        assert (img[rows[b]] > 0).any()


def test_image_rings_match_the_point_damage():
    """Zeroing the rows of odd beams equals projecting the scan without its odd beams."""
    pts, beam = beam_scan(n_az=900)
    aug = DamageAugment.for_sensor(HDL64, 1.0, ("rings",))
    img = to_uint16(project(pts, HDL64), HDL64.max_range_m)
    rng = np.random.default_rng(3)
    offset = int(np.random.default_rng(3).integers(2))
    damaged = aug.apply_one(img, "rings", rng)
    want = to_uint16(project(pts[beam % 2 == offset], HDL64), HDL64.max_range_m)
    assert np.array_equal(damaged, want)


def test_another_lidars_rings_in_the_model_image():
    """A VLP-16 seen through the HDL-64E image (the shipped models' input): zeroing the model-image rows of the
    VLP-16's odd beams equals projecting the VLP-16 scan without them; the HDL-64E's own rows would not."""
    vlp = get_sensor("vlp16")
    elev = np.radians(vlp.beam_elevations().astype(np.float64))
    az = np.radians((np.arange(900) + 0.5) * 0.4)
    E, A = np.meshgrid(elev, az, indexing="ij")
    r = 15.0
    pts = np.stack([r * np.cos(E) * np.cos(A), r * np.cos(E) * np.sin(A), r * np.sin(E), np.ones_like(E)], -1)
    pts, beam = pts.reshape(-1, 4).astype(np.float32), np.repeat(np.arange(len(elev)), 900)
    rows = beam_rows(vlp, HDL64)
    assert len(rows) == 16 and np.all(np.diff(rows) >= 0) and rows.max() <= 63
    img = to_uint16(project(pts, HDL64), HDL64.max_range_m)
    aug = DamageAugment.for_sensor(HDL64, 1.0, ("rings",))
    offset = int(np.random.default_rng(4).integers(2))
    want = to_uint16(project(pts[beam % 2 == offset], HDL64), HDL64.max_range_m)
    assert np.array_equal(aug.apply_one(img, "rings", np.random.default_rng(4), rows), want)
    assert not np.array_equal(aug.apply_one(img, "rings", np.random.default_rng(4)), want)
    batch, kinds = aug(np.stack([img, img]), np.random.default_rng(5), [rows, beam_rows(HDL64)])
    assert (kinds == 0).all() and not np.array_equal(batch[0], batch[1])


def test_image_damage_kinds():
    img = to_uint16(project(synthetic_scan(60000, seed=5), HDL64), HDL64.max_range_m)
    aug = DamageAugment.for_sensor(HDL64, 1.0)
    rng = np.random.default_rng(0)
    sector = aug.apply_one(img, "sector", rng)
    empty_cols = np.flatnonzero((sector == 0).all(axis=0) & ~(img == 0).all(axis=0))
    assert len(np.flatnonzero((sector == 0).all(axis=0))) >= 225
    assert np.array_equal(sector[:, (sector != 0).any(axis=0)], img[:, (sector != 0).any(axis=0)])
    assert len(empty_cols) <= 225
    crop = aug.apply_one(img, "crop", rng)
    assert crop.max() <= round(30.0 / 80.0 * 65535)
    drop = aug.apply_one(img, "drop", rng)
    hit = img > 0
    assert abs((drop[hit] == 0).mean() - 0.3) < 0.02
    noise = aug.apply_one(img, "noise", rng)
    d_m = (noise[hit].astype(float) - img[hit].astype(float)) * 80.0 / 65535
    assert np.std(d_m) == pytest.approx(0.03, rel=0.1)
    assert (noise[~hit] == 0).all()


def test_augment_probability():
    imgs = np.stack([to_uint16(project(synthetic_scan(20000, seed=s), HDL64), 80.0) for s in range(6)])
    none, kinds = DamageAugment.for_sensor(HDL64, 0.0)(imgs, np.random.default_rng(0))
    assert np.array_equal(none, imgs) and (kinds == -1).all()
    all_, kinds = DamageAugment.for_sensor(HDL64, 1.0, ("sector",))(imgs, np.random.default_rng(0))
    assert (kinds == 0).all() and all(not np.array_equal(a, b) for a, b in zip(all_, imgs))
    with pytest.raises(ConfigError):
        DamageAugment.for_sensor(HDL64, 0.5, ("fog",))
