import dataclasses

import numpy as np

from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.sim.scenes import make_scenario
from labelformer_core.sim.sensor import VLP32C_ELEVATION_DEG, av2_rig, highway128_rig
from labelformer_core.sim.world import URBAN_STYLE, build_world


def test_av2_rig_rays():
    rig = av2_rig()
    assert [s.name for s in rig.sensors] == ["up_lidar", "down_lidar"]
    up, down = rig.sensors
    d, lasers, off = up.rays()
    assert d.shape == (32 * 1800, 3) and lasers.min() == 0 and lasers.max() == 31
    assert (off >= 0).all() and (off < 100_000_000).all() and (np.diff(off) >= 0).all()
    el = np.degrees(np.arcsin(d[:, 2]))
    for k in (4, 17, 31):  # +15, -15.639, -25 degrees, within the up sensor's small yaw/tilt
        np.testing.assert_allclose(el[lasers == k], VLP32C_ELEVATION_DEG[k], atol=0.05)
    d2, lasers2, _ = down.rays()
    assert lasers2.min() == 32 and lasers2.max() == 63
    # the down sensor is mounted upside down: its +15 deg laser looks 15 deg down
    el2 = np.degrees(np.arcsin(d2[:, 2]))
    assert abs(np.median(el2[lasers2 == 36]) + 15.0) < 0.7


def test_highway_rig_has_128_beams():
    (s,) = highway128_rig().sensors
    assert s.num_beams == 128 and min(s.elevation_deg) == -25.0 and max(s.elevation_deg) == 15.0


def _speeds(sc):
    xy = sc.actors.city_boxes[:, :, :2]
    return np.hypot(*(xy[-1] - xy[0]).T) / (sc.timestamps_ns[-1] - sc.timestamps_ns[0]) * 1e9


def test_urban_scene_about_half_parked_and_deterministic():
    a, b = make_scenario("urban", 11, 3.0), make_scenario("urban", 11, 3.0)
    np.testing.assert_array_equal(a.actors.city_boxes, b.actors.city_boxes)
    np.testing.assert_array_equal(a.actors.track_uuid, b.actors.track_uuid)
    parked, moving = 0, 0
    for seed in range(6):
        sc = make_scenario("urban", seed, 3.0)
        veh = np.isin(sc.actors.category, VEHICLE_CATEGORIES)
        v = _speeds(sc)[veh]
        parked += int((v < 0.1).sum())
        moving += int((v >= 0.1).sum())
    assert 0.35 < parked / (parked + moving) < 0.65
    assert len(np.unique(a.timestamps_ns)) == 30 and (np.diff(a.timestamps_ns) == 100_000_000).all()


def test_highway_scene_fast_and_few_static():
    sc = make_scenario("highway", 3, 3.0)
    veh = np.isin(sc.actors.category, VEHICLE_CATEGORIES)
    v = _speeds(sc)[veh]
    assert (v < 0.1).sum() <= 1
    assert (v[v >= 0.1] >= 19.0).all() and (v <= 36.0).all()
    assert np.isin(sc.actors.category, ["TRUCK", "BOX_TRUCK", "LARGE_VEHICLE", "TRUCK_CAB", "BUS"]).any()


def test_vehicles_never_overlap_in_bev():
    from labelformer_core.geometry.iou import bev_iou_matrix

    for preset in ("urban", "highway"):
        sc = make_scenario(preset, 5, 2.0)
        veh = np.flatnonzero(np.isin(sc.actors.category, VEHICLE_CATEGORIES))
        for t in (0, 10, 19):
            b = sc.actors.city_boxes[t, veh][:, [0, 1, 3, 4, 6]]
            iou = bev_iou_matrix(b, b)
            np.fill_diagonal(iou, 0.0)
            assert iou.max() < 1e-6, (preset, t)


def test_large_seeds_give_valid_timestamps():
    sc = make_scenario("urban", 90_000_999, 0.2)
    assert sc.timestamps_ns.dtype == np.int64 and (sc.timestamps_ns > 0).all()


def test_street_furniture_on_the_sidewalk_and_yard_clutter_behind_the_frontages():
    path = np.c_[np.linspace(0.0, 200.0, 50), np.zeros(50)]  # a straight street along x
    keep_xy, keep_r = np.array([[100.0, 8.0], [60.0, -8.0]]), np.array([3.0, 3.0])
    none = dataclasses.replace(URBAN_STYLE, furniture_spacing_m=(0.0, 0.0), yard_items_per_100m=0.0)
    bare = build_world(np.random.default_rng(3), path, none, keep_xy, keep_r)
    full = build_world(np.random.default_rng(3), path, URBAN_STYLE, keep_xy, keep_r)
    n = len(bare.city_boxes)  # the two sections draw last: the rest of the world is unchanged
    np.testing.assert_array_equal(full.city_boxes[:n], bare.city_boxes)
    extra = full.city_boxes[n:]
    lateral = np.abs(extra[:, 1])
    furniture, yards = extra[lateral < 12.0], extra[lateral >= 12.0]
    assert len(furniture) > 40 and len(yards) > 10  # ~2 x 440 m / 8.5 m and ~2 x 4.4 x 6
    assert (np.abs(furniture[:, 1]) > URBAN_STYLE.kerb_offset_m).all()  # off the road, behind the kerb
    assert (furniture[:, 5] <= 2.8).all() and (np.abs(yards[:, 1]) > URBAN_STYLE.facade_offset_m[1] + 3).all()
    for c, r in zip(keep_xy, keep_r):  # clear of the actors
        assert (np.hypot(*(extra[:, :2] - c).T) > r).all()
