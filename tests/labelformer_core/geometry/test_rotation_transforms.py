import numpy as np
import pytest

from labelformer_core.geometry import (
    SE2,
    SE3,
    city_SE3_traj_from_boxes,
    quat_to_mat,
    quat_to_yaw,
    transform_boxes,
    wrap_angle,
    yaw_to_mat,
    yaw_to_quat,
)
from labelformer_core.geometry.rotation import mat_to_quat


def test_yaw_half_pi_quaternion_by_hand():
    q = yaw_to_quat(np.array([np.pi / 2]))[0]
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-15)
    np.testing.assert_allclose(quat_to_mat(q), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert quat_to_yaw(q) == pytest.approx(np.pi / 2)


def test_wrap_angle_range_is_half_open():
    assert wrap_angle(np.pi) == pytest.approx(np.pi)
    assert wrap_angle(-np.pi) == pytest.approx(np.pi)
    assert wrap_angle(3 * np.pi / 2) == pytest.approx(-np.pi / 2)


def test_quat_yaw_roundtrip_random():
    yaw = np.random.default_rng(0).uniform(-np.pi, np.pi, 1000)
    np.testing.assert_allclose(quat_to_yaw(yaw_to_quat(yaw)), yaw, atol=1e-12)
    np.testing.assert_allclose(quat_to_mat(yaw_to_quat(yaw)), yaw_to_mat(yaw), atol=1e-12)


def test_mat_to_quat_roundtrip_general_rotations():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.sign(q[:, :1])
    np.testing.assert_allclose(mat_to_quat(quat_to_mat(q)), q, atol=1e-10)


def test_se3_compose_inverse_by_hand():
    # ego at (10, 0, 0) facing +y: the ego-frame point (1, 0, 0) is the city point (10, 1, 0).
    city_SE3_ego = SE3.from_yaw_translation(np.pi / 2, [10.0, 0.0, 0.0])
    np.testing.assert_allclose(
        city_SE3_ego.transform_points([[1.0, 0.0, 0.0]]), [[10.0, 1.0, 0.0]], atol=1e-12
    )
    ident = city_SE3_ego.compose(city_SE3_ego.inverse())
    np.testing.assert_allclose(ident.as_matrix(), np.eye(4), atol=1e-12)
    assert city_SE3_ego.yaw_rad == pytest.approx(np.pi / 2)


def test_se2_compose_inverse():
    a = SE2(0.3, np.array([1.0, 2.0]))
    b = SE2(-1.2, np.array([-0.5, 4.0]))
    p = np.random.default_rng(2).normal(size=(10, 2))
    np.testing.assert_allclose(a.compose(b).transform_points(p), a.transform_points(b.transform_points(p)))
    np.testing.assert_allclose(a.inverse().transform_points(a.transform_points(p)), p, atol=1e-12)


def test_transform_boxes_city_ego_roundtrip():
    rng = np.random.default_rng(3)
    boxes = np.c_[rng.normal(size=(20, 3)) * 20, rng.uniform(1, 5, (20, 3)), rng.uniform(-np.pi, np.pi, 20)]
    city_SE3_ego = SE3.from_yaw_translation(2.5, [100.0, -40.0, 3.0])
    city = transform_boxes(city_SE3_ego, boxes)
    back = transform_boxes(city_SE3_ego.inverse(), city)
    np.testing.assert_allclose(back[:, :6], boxes[:, :6], atol=1e-9)
    np.testing.assert_allclose(np.cos(back[:, 6] - boxes[:, 6]), 1.0, atol=1e-12)


def test_trajectory_frame_centres_the_middle_box():
    city_boxes = np.array(
        [[0, 0, 0, 4, 2, 1.5, 0.0], [5, 5, 0.2, 4, 2, 1.5, np.pi / 2], [9, 9, 0.4, 4, 2, 1.5, 1.0]]
    )
    city_SE3_traj = city_SE3_traj_from_boxes(city_boxes)  # middle box index 3 // 2 = 1
    traj = transform_boxes(city_SE3_traj.inverse(), city_boxes)
    np.testing.assert_allclose(traj[1, [0, 1, 2, 6]], 0.0, atol=1e-12)
    # box 0 sits at (-5, -5) in the city; rotated by -pi/2 it is at (-5, +5) in the trajectory frame.
    np.testing.assert_allclose(traj[0, :2], [-5.0, 5.0], atol=1e-12)
    with pytest.raises(ValueError):
        city_SE3_traj_from_boxes(np.zeros((0, 7)))


def test_se3_rejects_nan():
    with pytest.raises(ValueError):
        SE3(np.eye(3), np.array([np.nan, 0, 0]))
