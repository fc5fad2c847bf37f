"""Replay on a real map: nothing stands on the drivable area, kerbs line it, the ground follows the raster."""

import numpy as np
import shapely

from labelformer_core.geometry.transforms import SE3
from labelformer_core.io.av2_map import LogMap
from labelformer_core.sim.ground import map_ground, map_terrain
from labelformer_core.sim.raycast import KIND_POROUS, KIND_SOLID
from labelformer_core.sim.replay import fit_world_to_map
from labelformer_core.sim.scenario import StaticWorld
from labelformer_core.sim.world import TREE_TRUNK_WIDTH_M


def _square_map(heights: np.ndarray | None = None) -> LogMap:
    road = shapely.Polygon([(-50, -5), (50, -5), (50, 5), (-50, 5)])  # a straight 10 m road along x
    return LogMap(
        road,
        np.zeros((200, 200), np.float32) if heights is None else heights,
        np.eye(2),
        np.array([100.0, 100.0]),
        1.0,
    )


def test_structure_on_the_road_goes_and_kerbs_line_it():
    world = StaticWorld(
        np.array(
            [
                [0.0, 0.0, 0.0, 4.0, 1.0, 5.0, 0.0],
                [0.0, 20.0, 0.0, 4.0, 1.0, 5.0, 0.0],
                [0.0, 5.5, 0, 4, 2, 5, 0],
            ]
        ),
        np.array([KIND_SOLID] * 3),
        np.ones(3),
        np.ones(3),
    )
    path = np.c_[np.linspace(-30, 30, 20), np.zeros(20)]
    out = fit_world_to_map(
        world, _square_map(), path, np.random.default_rng(0), np.zeros((0, 2)), np.zeros(0)
    )
    assert out.ground_map is not None
    xy = out.city_boxes[:, :2]
    assert not ((np.abs(xy[:, 1]) < 5.0) & (np.abs(xy[:, 0]) < 50)).any()  # nothing on the road
    assert [0.0, 20.0] in xy.tolist()  # the box beside the road stays
    kerbs = out.city_boxes[np.isclose(out.city_boxes[:, 5], 0.15)]
    along = kerbs[np.abs(kerbs[:, 0]) < 45]
    assert len(along) > 40 and np.allclose(np.abs(along[:, 1]), 5.15)  # just outside both edges
    frontages = out.city_boxes[(out.city_boxes[:, 5] >= 6.0) & (np.abs(out.city_boxes[:, 0]) < 45)]
    assert len(frontages) and (np.abs(frontages[:, 1]) >= 5.0 + 2.5).all()  # behind a sidewalk
    furniture = out.city_boxes[np.isclose(out.city_boxes[:, 2], -0.2) & (np.abs(out.city_boxes[:, 0]) < 45)]
    assert len(furniture) > 10
    assert ((np.abs(furniture[:, 1]) > 5.0) & (np.abs(furniture[:, 1]) < 5.0 + 6.0 + 1.3)).all()


def test_map_ground_plane_by_hand():
    # ground rising 1 m per 10 m along city x: z = 0.1 (x_city); the ego at city (0, 0), yawed 90 deg
    gx = np.arange(200) - 100.0  # image column -> city x = col - 100
    heights = np.tile(0.1 * gx, (200, 1)).astype(np.float32)
    ego = SE3.from_yaw_translation(np.pi / 2, np.array([0.0, 0.0, 0.3]))
    g = map_ground(_square_map(heights), ego)
    # ego x is city y (flat), ego y is city -x: z_ego = -0.3 + 0.1 * (-y_ego)
    np.testing.assert_allclose(g, [-0.3, 0.0, -0.1], atol=2e-3)


def test_map_terrain_follows_the_raster_where_the_plane_cannot():
    # flat city ground z = 0 with a 2 m plateau at city x in [20, 40) and nothing mapped at x >= 60;
    # the ego at the city origin, its frame level and 0.3 m above that ground
    heights = np.zeros((200, 200), np.float32)
    heights[:, 120:140] = 2.0  # image column -> city x = col - 100
    heights[:, 160:] = np.nan
    ego = SE3.from_yaw_translation(0.0, np.array([0.0, 0.0, 0.3]))
    log_map = _square_map(heights)
    ground = map_terrain(log_map, ego, map_ground(log_map, ego), radius_m=80.0)
    x = np.array([-30.0, 10.0, 25.0, 35.0, 50.0])
    np.testing.assert_allclose(ground.height_at(x, np.zeros(5)), [-0.3, -0.3, 1.7, 1.7, -0.3], atol=1e-9)
    # off the raster the residual is zero: the plane fitted to the mapped land (tilted by the plateau)
    plane = ground.plane
    assert ground.height_at(70.0, 5.0) == plane[0] + plane[1] * 70.0 + plane[2] * 5.0
    assert ground.grid[3] > 1.0 and ground.grid[2] < 0.0  # the band a ray is marched through


def test_canopies_overhang_the_road_and_street_trees_line_the_kerbs():
    world = StaticWorld(
        np.array(
            [
                [0.0, 6.5, 3.0, 5.0, 5.0, 3.0, 0.0],  # a canopy over the road edge, its tree beside it
                [20.0, 6.5, -0.2, 5.0, 5.0, 3.0, 0.0],  # a shed the same size on the ground
            ]
        ),
        np.array([KIND_POROUS, KIND_SOLID]),
        np.ones(2),
        np.ones(2),
    )
    path = np.c_[np.linspace(-30, 30, 20), np.zeros(20)]
    none = np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    out = fit_world_to_map(world, _square_map(), path, np.random.default_rng(0), *none)
    boxes = out.city_boxes.tolist()
    assert world.city_boxes[0].tolist() in boxes and world.city_boxes[1].tolist() not in boxes
    trunks = out.city_boxes[
        np.isclose(out.city_boxes[:, 3], TREE_TRUNK_WIDTH_M) & (np.abs(out.city_boxes[:, 0]) < 45)
    ]
    assert len(trunks) > 20  # ~0.6 per 3 m kerb piece, both sides of 90 m
    assert ((np.abs(trunks[:, 1]) >= 5.0 + 0.6) & (np.abs(trunks[:, 1]) <= 5.0 + 2.0)).all()
    canopies = out.city_boxes[out.city_boxes[:, 2] >= 2.0]
    assert (canopies[:, 4] / 2 > np.abs(canopies[:, 1]) - 5.0).any()  # some reach over the road
