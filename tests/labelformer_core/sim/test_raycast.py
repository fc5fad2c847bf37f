"""The ray caster against hand-computed hits."""

import numpy as np
import pytest

from labelformer_core.sim import raycast as rc
from labelformer_core.sim.ground import EgoGround


def _prim(cx, cy, zb, zt, l, w, yaw=0.0, vx=0.0, vy=0.0, p=1.0, kind=rc.KIND_SOLID):
    return [cx, cy, zb, zt, l / 2, w / 2, np.cos(yaw), np.sin(yaw), vx, vy, p, kind, 1.0]


def _cast(
    prims,
    dirs,
    t_s=None,
    origin=(0.0, 0.0, 0.0),
    ground=(-100.0, 0.0, 0.0),
    ego_v=(0.0, 0.0, 0.0),
    terrain=None,
):
    """``terrain``: an ``EgoGround`` (plane and residual) in place of ``ground``'s plane."""
    prims = np.asarray(prims, dtype=np.float64).reshape(-1, 13)
    dirs = np.asarray(dirs, dtype=np.float64).reshape(-1, 3)
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    t_s = np.zeros(len(dirs)) if t_s is None else np.asarray(t_s, dtype=np.float64)
    origin, ego_v = np.asarray(origin, dtype=np.float64), np.asarray(ego_v, dtype=np.float64)
    start, items = rc.build_bins(prims, origin, ego_v, 0.1, rc.N_BINS)
    terrain = EgoGround(np.asarray(ground, dtype=np.float64)) if terrain is None else terrain
    return rc.cast_rays(
        origin,
        dirs,
        t_s,
        ego_v,
        prims,
        start,
        items,
        terrain.plane,
        terrain.residual_m,
        terrain.grid,
        200.0,
        np.uint64(1),
    )


def test_box_ahead_hit_at_its_near_face():
    r, hit = _cast([_prim(10, 0, -1, 1, 4, 2)], [[1, 0, 0]])
    assert hit[0] == 0 and r[0] == pytest.approx(8.0)


def test_box_rotated_half_pi_presents_its_side():
    # a 4 x 2 box at x = 10 turned 90 degrees: its near face is 1 m (w/2) in front of the centre
    r, hit = _cast([_prim(10, 0, -1, 1, 4, 2, yaw=np.pi / 2)], [[1, 0, 0]])
    assert r[0] == pytest.approx(9.0)


def test_ground_hit_by_hand():
    # from 1 m above flat ground z = 0, 45 degrees down: range sqrt(2)
    r, hit = _cast(np.zeros((0, 13)), [[1, 0, -1]], origin=(0, 0, 1), ground=(0.0, 0.0, 0.0))
    assert hit[0] == rc.HIT_GROUND and r[0] == pytest.approx(np.sqrt(2))


def test_sloped_ground():
    # ground rising 10 % along +x from z = 0 at the origin; a level ray at z = 1 meets it at x = 10
    r, hit = _cast(np.zeros((0, 13)), [[1, 0, 0]], origin=(0, 0, 1), ground=(0.0, 0.1, 0.0))
    assert hit[0] == rc.HIT_GROUND and r[0] == pytest.approx(10.0)


def _ramp_terrain(rise_per_m: float, half_width_m: float = 20.0, cell_m: float = 0.5) -> EgoGround:
    """A flat plane z = 0 plus a residual rising ``rise_per_m`` along +x over |x| <= half_width_m
    (its edge values beyond)."""
    g = np.arange(-half_width_m, half_width_m + cell_m / 2, cell_m)
    return EgoGround(np.zeros(3), np.tile(rise_per_m * g, (len(g), 1)), origin_m=-half_width_m, cell_m=cell_m)


def test_terrain_residual_hit_by_hand():
    # a 10 % ramp in the residual over a flat plane is the sloped plane above: hit at x = 10;
    # bilinear interpolation is exact on it
    r, hit = _cast(np.zeros((0, 13)), [[1, 0, 0]], origin=(0, 0, 1), terrain=_ramp_terrain(0.1))
    assert hit[0] == rc.HIT_GROUND and r[0] == pytest.approx(10.0, abs=1e-9)
    # 45 degrees down from z = 3 onto it: z = 3 - x = 0.1 x at x = 3 / 1.1
    r, hit = _cast(np.zeros((0, 13)), [[1, 0, -1]], origin=(0, 0, 3), terrain=_ramp_terrain(0.1))
    assert hit[0] == rc.HIT_GROUND and r[0] == pytest.approx(np.sqrt(2) * 3 / 1.1, abs=1e-9)


def test_terrain_ends_at_its_edge_height_and_occludes_what_is_behind_it():
    ramp = _ramp_terrain(0.1)  # 2 m high from x = 20 on
    r, hit = _cast(np.zeros((0, 13)), [[1, 0, 0]], origin=(0, 0, 2.5), terrain=ramp)
    assert hit[0] == rc.HIT_NONE  # level above the plateau: never meets it
    # a box beyond a crest: the ray rising into the ramp meets the ground first
    r, hit = _cast([_prim(30, 0, 0, 5, 2, 2)], [[1, 0, 0.02]], origin=(0, 0, 1), terrain=ramp)
    assert hit[0] == rc.HIT_GROUND and r[0] * 0.02 / np.sqrt(1 + 0.02**2) == pytest.approx(0.25, abs=1e-9)
    # falling towards a dip below the plane: z = -0.1 x for x > 0 (the ramp turned over)
    dip = _ramp_terrain(-0.1)
    r, hit = _cast(np.zeros((0, 13)), [[1, 0, -0.1]], origin=(0, 0, 1), terrain=dip)
    # parallel to the falling ground 1 m above it, then onto the level beyond its edge (z = -2)
    assert hit[0] == rc.HIT_GROUND and r[0] / np.sqrt(1 + 0.1**2) == pytest.approx(30.0, abs=1e-9)
    r, hit = _cast(np.zeros((0, 13)), [[1, 0, -0.15]], origin=(0, 0, 1), terrain=dip)
    assert hit[0] == rc.HIT_GROUND and r[0] / np.sqrt(1 + 0.15**2) == pytest.approx(20.0, abs=1e-9)


def test_ground_height_at_by_hand():
    ramp = _ramp_terrain(0.1)
    np.testing.assert_allclose(
        ramp.height_at(np.array([-30.0, 0.0, 7.25, 30.0]), np.zeros(4)), [-2, 0, 0.725, 2]
    )
    flat = EgoGround(np.array([1.0, 0.1, -0.2]))  # the plane alone, exactly
    assert flat.height_at(2.0, 3.0) == 1.0 + 0.1 * 2.0 - 0.2 * 3.0
    assert (flat.grid[2], flat.grid[3]) == (0.0, 0.0)
    with pytest.raises(ValueError, match="finite"):
        EgoGround(np.zeros(3), np.full((3, 3), np.nan))


def test_nearest_hit_wins_and_occludes():
    prims = [_prim(30, 0, -1, 1, 4, 2), _prim(10, 0, -1, 1, 4, 2)]
    r, hit = _cast(prims, [[1, 0, 0], [1, 0.5, 0]])
    assert hit[0] == 1 and r[0] == pytest.approx(8.0)
    assert hit[1] == rc.HIT_NONE  # passes beside both


def test_ray_over_a_low_box_misses_it():
    r, hit = _cast([_prim(10, 0, -1, 0.5, 4, 2)], [[1, 0, 0.2]], origin=(0, 0, 1))
    assert hit[0] == rc.HIT_NONE


def test_box_moving_during_the_sweep():
    # the box drives away at 10 m/s; a ray fired 0.05 s into the sweep sees it 0.5 m further
    r, hit = _cast([_prim(10, 0, -1, 1, 4, 2, vx=10.0)], [[1, 0, 0], [1, 0, 0]], t_s=[0.0, 0.05])
    assert r[0] == pytest.approx(8.0) and r[1] == pytest.approx(8.5)


def test_ego_motion_moves_the_ray_origin():
    r, hit = _cast([_prim(10, 0, -1, 1, 4, 2)], [[1, 0, 0]], t_s=[0.05], ego_v=(10.0, 0.0, 0.0))
    assert r[0] == pytest.approx(7.5)


def test_azimuth_culling_wraps_around_pi():
    # a box straddling the -x axis (azimuth +-pi) is found from both sides
    r, hit = _cast([_prim(-10, 0, -1, 1, 2, 6)], [[-1, 0.2, 0], [-1, -0.2, 0]])
    assert (hit == 0).all()


def test_porous_volume_returns_a_fraction_deterministically():
    dirs = np.c_[np.ones(2000), np.linspace(-0.05, 0.05, 2000), np.zeros(2000)]
    prim = [_prim(10, 0, -1, 1, 2, 4, p=0.3, kind=rc.KIND_POROUS)]
    r1, hit1 = _cast(prim, dirs)
    r2, hit2 = _cast(prim, dirs)
    frac = (hit1 == 0).mean()
    assert 0.25 < frac < 0.35
    np.testing.assert_array_equal(hit1, hit2)
    x = r1[hit1 == 0] / np.hypot(1.0, dirs[hit1 == 0, 1])  # the hit's x: inside the canopy, not on its hull
    assert ((x >= 9.0 - 1e-9) & (x <= 11.0 + 1e-9)).all() and x.std() > 0.3
