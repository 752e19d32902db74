"""The procedural town: deterministic from its seed, laid along the road, nothing on the road."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.errors import ConfigError
from oreos.sim.trajectory import MOUNT_HEIGHT_M, LoopSpec, loop
from oreos.sim.materials import MAT
from oreos.sim.parts import parts_to_mesh
from oreos.sim.world import World, WorldConfig


@pytest.fixture(scope="module")
def route():
    return loop(LoopSpec(length_m=260, laps=1, n_poses=40), seed=5).route_xyz


@pytest.fixture(scope="module")
def world(route):
    return World(route, WorldConfig(seed=1))


def test_same_seed_same_world_other_seed_other_world(route, world):
    again = World(route, WorldConfig(seed=1))
    assert np.array_equal(world.static.center, again.static.center)
    assert np.array_equal(world.parking, again.parking)
    other = World(route, WorldConfig(seed=2))
    assert len(other.static) != len(world.static) or not np.allclose(other.static.center, world.static.center)


def test_objects_stay_off_the_road(world):
    d, i = world.tree.query(world.static.center[:, :2])
    hw = world.half_width[i]
    ground = world.ground_height(world.static.center[:, :2])
    low = world.static.center[:, 2] < ground + 3.0  # lamp arms overhang the road high up
    solid = low & np.isin(world.static.material, [MAT["building"], MAT["wall"], MAT["pole"], MAT["fence"]])
    assert solid.sum() > 10
    # every solid object standing on the ground is off the carriageway (kerbs sit at its edge)
    assert np.all(d[solid] > hw[solid])
    # buildings are set back behind the sidewalk
    b = world.static.material == MAT["building"]
    assert b.sum() >= 5
    assert np.all(d[b] > hw[b] + world.sidewalk[i][b])
    # parked cars keep >= 2.3 m from the centre line of the drive
    if len(world.parking):
        dp, _ = world.tree.query(world.parking[:, :2])
        assert np.all(dp > 2.3)


def test_ground_is_under_the_route_and_not_flat(world, route):
    z = world.ground_height(route[:, :2])
    np.testing.assert_allclose(z, route[:, 2] - MOUNT_HEIGHT_M, atol=0.05)
    tile = world.tile_of(route[0, :2])
    g = world.ground_tile(int(tile[0]), int(tile[1]))
    assert len(g.faces) > 0 and g.vertices[:, 2].std() > 0.01
    mats = set(np.unique(g.material).tolist())
    assert MAT["road"] in mats


def test_buildings_vary_in_size(world):
    b = world.static.material == MAT["building"]
    h = world.static.size[b, 2]
    assert h.min() >= 2.5 and h.max() <= 31.0 and h.max() - h.min() > 3.0
    assert world.static.size[b, 0].std() > 1.0


def test_mesh_instancing_puts_triangles_where_the_parts_are(world):
    parts = world.static.select(np.arange(min(50, len(world.static))))
    mesh = parts_to_mesh(parts)
    assert len(mesh.faces) == len(mesh.material) == len(mesh.albedo)
    lo = (parts.center[:, :2] - parts.size[:, :2].max(1, keepdims=True)).min(0)
    hi = (parts.center[:, :2] + parts.size[:, :2].max(1, keepdims=True)).max(0)
    assert np.all(mesh.vertices[:, :2] >= lo - 1e-6) and np.all(mesh.vertices[:, :2] <= hi + 1e-6)


def test_session_change(world):
    s0 = world.session_parts(0, 0.5)
    again = world.session_parts(0, 0.5)
    assert np.array_equal(s0.center, again.center)
    # no change: a later session has the same parked cars and vegetation
    same = world.session_parts(1, 0.0)
    assert np.array_equal(same.center, s0.center) and np.array_equal(same.size, s0.size)
    # full change: parked cars differ, vegetation size differs, construction may appear
    big = world.session_parts(1, 1.0)
    cars0 = s0.center[s0.material == MAT["car"]]
    cars1 = big.center[big.material == MAT["car"]]
    assert len(cars0) != len(cars1) or not np.allclose(cars0, cars1)
    f0 = s0.size[s0.material == MAT["foliage"]]
    f1 = big.size[big.material == MAT["foliage"]]
    assert f0.shape == f1.shape and not np.allclose(f0, f1)


def test_bad_inputs(route):
    with pytest.raises(ConfigError, match="tile_m"):
        World(route, WorldConfig(tile_m=1.0))
    with pytest.raises(ConfigError, match="route"):
        World(np.zeros((1, 3)))
    w = World(route[:30], WorldConfig(seed=0))
    with pytest.raises(ConfigError, match="change"):
        w.session_parts(1, 1.5)
