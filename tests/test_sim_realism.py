"""Realism: the scan figures (hand-computed), the effects switch on and off, and simulated scans stay sane."""

from __future__ import annotations

import numpy as np
import pytest

from oreos.errors import ConfigError
from oreos.evaluation import realism as R
from oreos.sensors.projection import EMPTY
from oreos.sim.realism import EFFECTS, Realism
from oreos.sim.sessions import SessionRenderer, build_world, session_specs
from oreos.sim.trajectory import LoopSpec, loop, route_of


def _plane(pitch_deg: float, roll_deg: float, height_m: float, n: int = 4000) -> np.ndarray:
    rng = np.random.default_rng(0)
    xy = rng.uniform(-18, 18, (n, 2))
    # ground normal (tan p, tan r, 1): z = -h - x tan p - y tan r
    z = -height_m - xy[:, 0] * np.tan(np.radians(pitch_deg)) - xy[:, 1] * np.tan(np.radians(roll_deg))
    return np.c_[xy, z, np.full(n, 0.3)].astype(np.float32)


def test_ground_fit_recovers_a_known_plane():
    pts = _plane(1.0, -0.5, 1.7)
    # clutter above the road does not move the fit
    box = np.c_[np.random.default_rng(1).uniform(5, 8, (800, 2)), np.random.default_rng(2).uniform(-1, 1, 800),
                np.full(800, 0.3)].astype(np.float32)
    gp = R.fit_ground(np.vstack([pts, box]))
    assert gp.pitch_deg == pytest.approx(1.0, abs=0.02)
    assert gp.roll_deg == pytest.approx(-0.5, abs=0.02)
    assert gp.offset_m == pytest.approx(1.7, abs=0.01)


def test_mixed_edges_counts_returns_between_two_depths():
    img = np.full((1, 6), EMPTY, np.float32)
    img[0] = [5.0, 5.0, 7.5, 10.0, 10.0, 10.0]  # one edge 5 -> 10 with a return at 7.5 in between
    # triples (5, 5, 7.5), (5, 7.5, 10), (7.5, 10, 10) are edges (> 1 m end to end); only the middle one has a
    # return between its ends
    assert R.mixed_edge_share(img) == pytest.approx(1 / 3)
    img[0, 2] = 5.0  # a clean edge: no return between
    assert R.mixed_edge_share(img) == 0.0


def test_scan_figures_of_a_flat_road():
    f = R.scan_figures(_plane(0.0, 0.0, 1.73), "hdl64")
    assert f["ground"] == pytest.approx(1.0) and f["low_clutter"] == 0.0
    assert f["sensor_height_m"] == pytest.approx(1.73, abs=0.01)
    assert f["points"] == 4000
    assert sum(f[k] for k in R.FIGURES if k.startswith("range_")) == pytest.approx(1.0)


def test_scancontext_distance_same_and_other_place():
    a = _plane(0, 0, 1.7)
    rng = np.random.default_rng(3)
    b = a.copy()
    b[:500, 2] += rng.uniform(0, 6, 500).astype(np.float32)  # other objects
    assert R.scancontext_distance(a, a) == pytest.approx(0.0, abs=1e-9)
    assert R.scancontext_distance(a, b) > 0.0
    pairs = R.pair_figures([a, a, b], np.array([[0, 0], [1.0, 0], [50.0, 0]]))
    assert len(pairs["sc_near"]) == 1 and len(pairs["sc_far"]) == 2


def test_realism_parse():
    assert Realism.parse("") == Realism()
    assert not any(Realism.parse("all").as_dict().values())
    r = Realism.parse("attitude")
    assert r.attitude is False and r.repetition is True
    assert set(Realism().as_dict()) == set(EFFECTS)
    with pytest.raises(ConfigError, match="unknown realism effect"):
        Realism.parse("fog")


@pytest.fixture(scope="module")
def small_route():
    return loop(LoopSpec(length_m=300.0, laps=1), seed=5)


def test_repetition_builds_rows_of_house_types(small_route):
    w_rep = build_world(route_of(small_route), 5, repetition=True)
    w_one = build_world(route_of(small_route), 5, repetition=False)
    assert any(w_rep.catalogues) and not any(w_one.catalogues)
    # a repeating town has many buildings of exactly the same height; one-offs almost never repeat
    def repeated(world) -> float:
        b = world.static.material == 3  # building
        h = np.round(world.static.size[b, 2], 3)
        _, counts = np.unique(h, return_counts=True)
        return float(counts[counts > 1].sum() / max(len(h), 1))
    assert repeated(w_rep) > 0.2 and repeated(w_one) < 0.05


def test_attitude_pitches_the_simulated_road(small_route):
    world = build_world(route_of(small_route), 5)
    sub = small_route.subsample(40)
    level = session_specs(world, [sub], "hdl64", 0.0, 5, azimuth_samples=500, realism=Realism(attitude=False))[0]
    tilted = session_specs(world, [sub], "hdl64", 0.0, 5, azimuth_samples=500, realism=Realism())[0]
    assert level.params.mount_pitch_deg == 0.0
    assert tilted.params.mount_pitch_deg == pytest.approx(-0.5, abs=0.31)  # the HDL-64E's, +- 0.3 a session
    a = R.fit_ground(SessionRenderer(world, [level]).render(0, 1)).pitch_deg
    b = R.fit_ground(SessionRenderer(world, [tilted]).render(0, 1)).pitch_deg
    assert b - a == pytest.approx(tilted.params.mount_pitch_deg, abs=0.35)  # + 0.1 deg of suspension noise


def _az_el_deg(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.linalg.norm(pts[:, :3], axis=1)
    return np.degrees(np.arctan2(pts[:, 1], pts[:, 0])), np.degrees(np.arcsin(pts[:, 2] / r))


def test_rig_blocks_the_presets_field_and_nothing_else(small_route):
    world = build_world(route_of(small_route), 5)
    sub = small_route.subsample(40)
    on, off = (session_specs(world, [sub], "os1-64-mulran", 0.0, 5, azimuth_samples=512, realism=r)[0]
               for r in (Realism(), Realism(rig=False)))
    assert off.params.blocked_fov_deg == () and on.params.blocked_fov_deg[0] == (-33.0, 38.0, -90.0, 90.0)
    a, b = SessionRenderer(world, [on]).render(0, 1), SessionRenderer(world, [off]).render(0, 1)
    az_a, el_a = _az_el_deg(a)
    az_b, el_b = _az_el_deg(b)
    ahead = (az_b > -32) & (az_b < 37)  # inside the first blocked range, at every elevation
    low_front = (el_b < -9.5) & (np.abs(az_b) < 85)  # the roof ahead of MulRan's LiDAR
    assert ahead.mean() > 0.1 and low_front.sum() > 100
    assert not ((az_a > -32) & (az_a < 37)).any() and not ((el_a < -9.5) & (np.abs(az_a) < 85)).any()
    # the rest of the scan is the same scan: the rig removes returns, it draws nothing
    from oreos.sim.beams import blocked_rays

    d = b[:, :3] / np.linalg.norm(b[:, :3], axis=1, keepdims=True)
    kept = b[~blocked_rays(d, on.params.blocked_fov_deg)]
    assert len(kept) == pytest.approx(len(a), abs=0.01 * len(a))
    assert len(a) < 0.8 * len(b)


def test_simulate_help_names_every_effect():
    from typer.testing import CliRunner

    from oreos.cli.main import app

    out = CliRunner().invoke(app, ["simulate", "--help"], terminal_width=200).output
    assert all(name in out for name in EFFECTS), out


def test_side_far_counts_the_bins_beside_the_sensor_20_to_40_m_away():
    # Scan Context: 20 rings of 4 m, 60 sectors of 6 deg; beside = sectors 10-19 and 40-49, rings 5-9
    one = np.array([[0.0, 30.0, 0.0, 0.1]], np.float32)  # 30 m to the left: ring 7, sector 15
    assert R.side_far_share(one) == pytest.approx(1 / 100)
    ahead = np.array([[30.0, 0.0, 0.0, 0.1]], np.float32)  # ahead: not beside
    assert R.side_far_share(ahead) == 0.0
    az = np.radians((np.arange(60) + 0.5) * 6)
    ring = np.concatenate([np.c_[r * np.cos(az), r * np.sin(az)] for r in (22.0, 26.0, 30.0, 34.0, 38.0)])
    full = np.c_[ring, np.zeros((len(ring), 2))].astype(np.float32)
    assert R.side_far_share(full) == 1.0


def test_gap_fill_closes_gaps_of_built_up_districts_only_and_keeps_its_stream_aligned():
    from oreos.sim.gardens import gap_fill

    t, nrm = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    assert gap_fill("park", np.zeros(2), t, nrm, 8.0, 4.0, 2.0, a) is None
    gap_fill("residential", np.zeros(2), t, nrm, 8.0, 4.0, 2.0, b)
    assert a.uniform() == b.uniform()  # the same draws whatever the lot
    fills = [gap_fill("residential", np.array([5.0, 0.0]), t, nrm, 8.0, 4.0, 2.0, np.random.default_rng(s))
             for s in range(200)]
    made = [f for f in fills if f is not None]
    assert 0.75 < len(made) / len(fills) < 0.95
    for f in made:
        assert f.center_xy[0] == 5.0 and f.yaw == 0.0  # at the lot boundary, along the street
        L, D, H = f.size_m
        front = f.center_xy[1] - (D / 2 if f.kind == "garage" else 0.0)
        assert L <= 4.0 and front == pytest.approx(8.0 + 1.2 + 2.0, abs=0.31)  # level with the house fronts
        assert H >= 1.8 if f.kind != "garage" else H >= 2.5
    assert {f.kind for f in made} == {"garage", "hedge", "wall"}
    assert gap_fill("residential", np.zeros(2), t, nrm, 8.0, 0.5, 2.0, np.random.default_rng(0)) is None


def test_gardens_add_gap_fills_and_leave_the_rest_of_the_town_as_it_was(small_route):
    off = build_world(route_of(small_route), 5, gardens=False)
    on = build_world(route_of(small_route), 5, gardens=True)

    def rows(parts) -> set[tuple]:
        return {tuple(np.round(np.r_[parts.center[i], parts.size[i], parts.yaw[i], parts.material[i]], 4))
                for i in range(len(parts))}

    s_off, s_on = rows(off.static), rows(on.static)
    assert s_off <= s_on and len(s_on) > len(s_off)
    extra = s_on - s_off
    assert all(r[7] in (3, 4) for r in extra)  # material 3: building (garages), 4: wall
    b_off = {tuple(np.round(b, 4)) for b in off.bushes}
    b_on = {tuple(np.round(b, 4)) for b in on.bushes}
    assert b_off <= b_on and len(b_on) - len(b_off) > 10  # the tall hedges
    assert np.array_equal(off.parking, on.parking) and np.array_equal(off.trees, on.trees)
