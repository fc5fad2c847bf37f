import numpy as np
import pytest

from labelformer_core.geometry import (
    BEV_ENLARGE_FACTOR,
    box_corners_3d,
    box_corners_bev,
    count_points_in_boxes_3d,
    points_in_bev_box,
    points_in_box_3d,
)
from labelformer_core.geometry.boxes import check_boxes
from labelformer_core.io import AV2Log, list_logs


def test_corners_of_box_at_origin_yaw_half_pi():
    box = np.array([[0.0, 0.0, 0.0, 4.0, 2.0, 1.0, np.pi / 2]])
    corners = box_corners_3d(box)[0]
    # vertex 0 is (+l/2, +w/2, +h/2) in the box frame -> rotated by 90 degrees: (-w/2, +l/2, +h/2)
    np.testing.assert_allclose(corners[0], [-1.0, 2.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(corners[6], [1.0, -2.0, -0.5], atol=1e-12)
    bev = box_corners_bev(np.array([[0.0, 0.0, 4.0, 2.0, np.pi / 2]]))[0]
    np.testing.assert_allclose(bev, [[-1, 2], [-1, -2], [1, -2], [1, 2]], atol=1e-12)


def test_points_in_box_yaw_half_pi_by_hand():
    box = np.array([0.0, 0.0, 0.0, 4.0, 2.0, 1.0, np.pi / 2])  # long along y after rotation
    pts = np.array([[0, 1.9, 0], [1.9, 0, 0], [0, 0, 0.6], [0.99, -1.99, -0.49], [0, 2.0, 0.5]])
    np.testing.assert_array_equal(points_in_box_3d(pts, box), [True, False, False, True, True])


def test_bev_box_enlargement():
    box = np.array([0.0, 0.0, 4.0, 2.0, 0.0])
    pts = np.array([[2.15, 0.0], [2.25, 0.0], [0.0, 1.08]])
    np.testing.assert_array_equal(points_in_bev_box(pts, box), [False, False, False])
    np.testing.assert_array_equal(points_in_bev_box(pts, box, BEV_ENLARGE_FACTOR), [True, False, True])


def test_count_handles_zero_points_and_zero_boxes():
    assert count_points_in_boxes_3d(np.zeros((0, 3)), np.zeros((2, 7)) + 1).tolist() == [0, 0]
    assert count_points_in_boxes_3d(np.zeros((5, 3)), np.zeros((0, 7))).shape == (0,)


def test_check_boxes_rejects_nan_and_bad_sizes():
    with pytest.raises(ValueError, match="row 1 is not finite"):
        check_boxes(np.array([[0, 0, 0, 1, 1, 1, 0], [np.nan, 0, 0, 1, 1, 1, 0]]))
    with pytest.raises(ValueError, match="non-positive size"):
        check_boxes(np.array([[0, 0, 0, 1, 0, 1, 0]]))
    with pytest.raises(ValueError, match="shape"):
        check_boxes(np.zeros((3, 5)))


def test_golden_num_interior_pts_on_real_av2_sweeps(av2_sample):
    """Every annotated cuboid on every real sweep: our count equals AV2's num_interior_pts exactly."""
    checked = 0
    for log_id in list_logs(str(av2_sample)):
        log = AV2Log.open(str(av2_sample), log_id)
        cuboids = log.annotations()
        for ts in log.lidar_timestamps_ns:
            sweep = log.sweep(int(ts))
            at = cuboids.at(int(ts))
            assert len(at) > 0
            counts = count_points_in_boxes_3d(sweep.xyz_m, at.ego_boxes)
            np.testing.assert_array_equal(counts, at.num_interior_pts)
            checked += len(at)
    assert checked == 81 + 81 + 47
