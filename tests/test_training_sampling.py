"""Triplet sampling: positives within 1.5 m, hard negatives from the 2-5 m ring, the yaw target."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import synthetic_scan
from oreos.errors import ConfigError
from oreos.geometry import relative_yaw_deg, rotate_points_yaw, se2_to_matrix
from oreos.sensors.projection import project, shift_to_yaw
from oreos.sensors import get_sensor
from oreos.training.sampling import (
    ScanPool,
    TripletSampler,
    augmented_yaw_deg,
    relative_yaw_batch_deg,
    roll_images,
)


def line_pool(step_m: float = 0.5, length_m: float = 30.0, worlds: int = 2) -> ScanPool:
    xs = np.arange(0.0, length_m, step_m)
    poses, group, session = [], [], []
    for g in range(worlds):
        for s, yaw in enumerate((0.0, 180.0)):
            for x in xs:
                poses.append(se2_to_matrix(x, 0.3 * s, yaw))
                group.append(g)
                session.append(2 * g + s)
    return ScanPool(np.array(poses), np.array(group), np.array(session))


def test_positives_within_radius_same_world():
    pool = line_pool()
    sampler = TripletSampler(pool, 1.5, (2.0, 5.0), cross_session_prob=0.5)
    t = sampler.sample(np.random.default_rng(0), 400, hard=False)
    d = np.linalg.norm(pool.xy[t.anchor] - pool.xy[t.positive], axis=1)
    assert (d <= 1.5).all() and (t.anchor != t.positive).all()
    assert (pool.group[t.anchor] == pool.group[t.positive]).all()
    # cross-session positives are drawn, some of the time
    cross = (pool.session[t.anchor] != pool.session[t.positive]).mean()
    assert 0.3 < cross < 0.9


def test_limited_field_positives_face_the_same_way():
    """Session 1 of line_pool drives the other way (yaw 180): with a 35 deg limit (a Livox Avia's half field)
    no positive is one of them; scans without a limit (a spinning LiDAR's) keep every positive."""
    pool = line_pool(worlds=1)
    free = TripletSampler(pool, 1.5, (2.0, 5.0), cross_session_prob=0.5)
    spinning = len(pool) // 4
    limit = np.full(len(pool), 35.0)
    limit[:spinning] = np.inf
    limited = TripletSampler(pool, 1.5, (2.0, 5.0), cross_session_prob=0.5, positive_max_yaw_deg=limit)
    yaw = pool.yaw_deg()
    for a in range(len(pool)):
        if a < spinning:
            assert np.array_equal(limited.positives[a], free.positives[a])
        else:
            turned = np.abs((yaw[free.positives[a]] - yaw[a] + 180.0) % 360.0 - 180.0) > 35.0
            assert turned.any()  # the other session passes within 0.3 m, facing the other way
            assert np.array_equal(limited.positives[a], free.positives[a][~turned])
    t = limited.sample(np.random.default_rng(1), 400, hard=False)
    late = t.anchor >= spinning
    assert late.any() and (pool.session[t.anchor][late] == pool.session[t.positive][late]).all()
    with pytest.raises(ConfigError, match="one value a scan"):
        TripletSampler(pool, 1.5, positive_max_yaw_deg=np.ones(3))


def test_stage1_negatives_outside_radius():
    pool = line_pool()
    sampler = TripletSampler(pool, 1.5)
    t = sampler.sample(np.random.default_rng(1), 500, hard=False)
    same = pool.group[t.anchor] == pool.group[t.negative]
    d = np.linalg.norm(pool.xy[t.anchor] - pool.xy[t.negative], axis=1)
    assert (d[same] > 1.5).all()
    assert not t.hard.any()
    assert (~same).any()  # other worlds are dissimilar too


def test_stage2_negatives_from_ring():
    pool = line_pool()
    sampler = TripletSampler(pool, 1.5, (2.0, 5.0))
    t = sampler.sample(np.random.default_rng(2), 500, hard=True)
    assert t.hard.all()  # every scan of this line has neighbours 2-5 m away
    d = np.linalg.norm(pool.xy[t.anchor] - pool.xy[t.negative], axis=1)
    assert (d >= 2.0).all() and (d <= 5.0).all()
    assert (pool.group[t.anchor] == pool.group[t.negative]).all()
    # and they are not just the ring's edge: both halves of the ring are used
    assert (d < 3.5).any() and (d > 3.5).any()


def test_same_world_negatives():
    pool = line_pool(worlds=4)
    t = TripletSampler(pool, 1.5, same_world_negative_prob=1.0).sample(np.random.default_rng(3), 400, hard=False)
    assert (pool.group[t.anchor] == pool.group[t.negative]).all()
    d = np.linalg.norm(pool.xy[t.anchor] - pool.xy[t.negative], axis=1)
    assert (d > 1.5).all()
    # uniform over the pool, 3 in 4 negatives come from another of the 4 worlds
    t = TripletSampler(pool, 1.5, same_world_negative_prob=0.0).sample(np.random.default_rng(3), 400, hard=False)
    assert 0.6 < (pool.group[t.anchor] != pool.group[t.negative]).mean() < 0.9
    with pytest.raises(ConfigError, match="same_world_negative_prob must be in"):
        TripletSampler(pool, 1.5, same_world_negative_prob=1.5)


def test_stage2_hard_fraction():
    pool = line_pool()
    sampler = TripletSampler(pool, 1.5, (2.0, 5.0))
    t = sampler.sample(np.random.default_rng(4), 10, hard=True, hard_fraction=0.3)
    assert t.hard.tolist() == [True] * 3 + [False] * 7
    d = np.linalg.norm(pool.xy[t.anchor] - pool.xy[t.negative], axis=1)
    assert ((d[:3] >= 2.0) & (d[:3] <= 5.0)).all()
    same = pool.group[t.anchor] == pool.group[t.negative]
    assert (d[3:][same[3:]] > 1.5).all()
    assert not sampler.sample(np.random.default_rng(4), 10, hard=False, hard_fraction=0.3).hard.any()
    with pytest.raises(ConfigError, match="hard_fraction must be in"):
        sampler.sample(np.random.default_rng(4), 10, hard=True, hard_fraction=-0.1)


def test_stage2_falls_back_when_ring_empty():
    poses = np.array([se2_to_matrix(0, 0, 0), se2_to_matrix(1.0, 0, 0), se2_to_matrix(50, 0, 0)])
    pool = ScanPool(poses, np.zeros(3, np.int64), np.zeros(3, np.int64))
    sampler = TripletSampler(pool, 1.5, (2.0, 5.0))
    t = sampler.sample(np.random.default_rng(0), 20, hard=True)
    assert not t.hard.any() and sampler.hard_fallbacks == 20
    assert (t.negative == 2).all()


def test_no_anchor_is_an_error():
    poses = np.array([se2_to_matrix(0, 0, 0), se2_to_matrix(10.0, 0, 0)])
    with pytest.raises(ConfigError, match="no training scan has another scan within 1.5 m"):
        TripletSampler(ScanPool(poses, np.zeros(2, np.int64), np.zeros(2, np.int64)))


def test_pool_shapes_checked():
    with pytest.raises(ConfigError, match="same N scans"):
        ScanPool(np.zeros((3, 4, 4)), np.zeros(2, np.int64), np.zeros(3, np.int64))


def test_relative_yaw_batch_matches_geometry():
    Tm = np.array([se2_to_matrix(1, 2, 170.0), se2_to_matrix(0, 0, -30.0)])
    Tq = np.array([se2_to_matrix(1.5, 2, -170.0), se2_to_matrix(0, 1, 100.0)])
    got = relative_yaw_batch_deg(Tm, Tq)
    assert got.tolist() == pytest.approx([relative_yaw_deg(Tm[0], Tq[0]), relative_yaw_deg(Tm[1], Tq[1])])
    assert got.tolist() == pytest.approx([20.0, 130.0])


def test_augmentation_yaw_hand_case():
    cols = 900  # 0.4 deg per column
    # query 10 deg from the map; query rolled by +25 columns (= its scan rotated by -10 deg) -> 20 deg
    assert float(augmented_yaw_deg(10.0, 25, 0, cols)) == pytest.approx(20.0)
    # map rolled by +25 columns (its scan rotated by -10 deg) -> 0 deg
    assert float(augmented_yaw_deg(10.0, 0, 25, cols)) == pytest.approx(0.0)
    # wraps into [-180, 180)
    assert float(augmented_yaw_deg(170.0, 50, 0, cols)) == pytest.approx(-170.0)
    assert shift_to_yaw(25, cols) == pytest.approx(-10.0)


def test_augmentation_yaw_enters_target_on_real_projection():
    """Poses + rolls -> target; the rolled images really are that rotation apart."""
    sensor = get_sensor("hdl64")
    cols = sensor.cols
    world = synthetic_scan(20000, seed=3)
    T_map = se2_to_matrix(0.0, 0.0, 0.0)
    T_query = se2_to_matrix(0.0, 0.0, 30.0)  # same place, turned 30 deg
    delta = relative_yaw_batch_deg(T_map[None], T_query[None])[0]
    assert delta == pytest.approx(30.0)
    map_img = project(world, sensor)
    query_img = project(rotate_points_yaw(world, -30.0), sensor)  # world seen from the query frame
    s_q, s_m = -25, 40
    q_rolled = roll_images(query_img[None], np.array([s_q]))[0]
    m_rolled = roll_images(map_img[None], np.array([s_m]))[0]
    target = float(augmented_yaw_deg(delta, s_q, s_m, cols))
    assert target == pytest.approx(30.0 - 10.0 - 16.0)  # -25 cols = +10 deg on the query, +40 cols = -16 deg on the map
    # contract: query_image == roll(map_image, delta / deg_per_col)
    k = int(round(target / sensor.deg_per_col))
    def agreement(a: np.ndarray, b: np.ndarray) -> float:
        hit = (a > 0) | (b > 0)  # pixels with a return in either image
        return float(np.isclose(a[hit], b[hit], atol=1e-3).mean())

    assert agreement(np.roll(m_rolled, k, axis=-1), q_rolled) > 0.98
    assert agreement(np.roll(m_rolled, -k, axis=-1), q_rolled) < 0.1  # the opposite sign is wrong


def test_roll_images_per_row():
    imgs = np.arange(2 * 1 * 5).reshape(2, 1, 5)
    out = roll_images(imgs, np.array([1, -2]))
    assert np.array_equal(out[0], np.roll(imgs[0], 1, axis=-1))
    assert np.array_equal(out[1], np.roll(imgs[1], -2, axis=-1))
