import numpy as np
import pytest
import shapely
import torch

from labelformer_core.geometry import aligned_bev_iou, bev_iou_matrix, bev_iou_pairs, box_corners_bev
from labelformer_core.geometry.iou import bev_iou_pairs_torch


def _random_boxes(rng, n):
    return np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(0.3, 6, (n, 2)), rng.uniform(-np.pi, np.pi, n)]


def _shapely_iou(a, b):
    pa, pb = shapely.polygons(box_corners_bev(a)), shapely.polygons(box_corners_bev(b))
    inter = shapely.area(shapely.intersection(pa, pb))
    return inter / (a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter)


def test_agrees_with_shapely_on_random_boxes():
    rng = np.random.default_rng(0)
    a, b = _random_boxes(rng, 20000), _random_boxes(rng, 20000)
    np.testing.assert_allclose(bev_iou_pairs(a, b), _shapely_iou(a, b), atol=1e-9, rtol=0)


def test_degenerate_cases_shared_edges_and_identical_boxes():
    a = np.array(
        [[0, 0, 4, 2, 0.0], [0, 0, 4, 2, 0.0], [0, 0, 4, 2, 0.0], [0, 0, 2, 2, 0.0], [1, 1, 2, 2, 0.3]]
    )
    b = np.array(
        [
            [0, 0, 4, 2, 0.0],
            [4, 0, 4, 2, 0.0],
            [2, 0, 4, 2, 0.0],
            [0, 0, 2, 2, np.pi / 4],
            [1, 1, 2, 2, 0.3 + np.pi],
        ]
    )
    np.testing.assert_allclose(bev_iou_pairs(a, b), _shapely_iou(a, b), atol=1e-9)
    assert bev_iou_pairs(a, b)[0] == pytest.approx(1.0)
    assert bev_iou_pairs(a, b)[1] == pytest.approx(0.0)
    assert bev_iou_pairs(a, b)[2] == pytest.approx(1 / 3)


def test_yaw_half_pi_cross_by_hand():
    # a 4x2 box and the same box rotated 90 degrees overlap in a 2x2 square: IoU = 4 / (8 + 8 - 4).
    iou = bev_iou_pairs(np.array([[0, 0, 4, 2, 0.0]]), np.array([[0, 0, 4, 2, np.pi / 2]]))
    assert iou[0] == pytest.approx(1 / 3, abs=1e-12)


def test_matrix_matches_pairs_and_empty_inputs():
    rng = np.random.default_rng(1)
    a, b = _random_boxes(rng, 30), _random_boxes(rng, 40)
    a[:, :2] *= 10
    b[:, :2] *= 10
    m = bev_iou_matrix(a, b)
    ii, jj = np.meshgrid(np.arange(30), np.arange(40), indexing="ij")
    np.testing.assert_allclose(m, bev_iou_pairs(a[ii.ravel()], b[jj.ravel()]).reshape(30, 40), atol=1e-12)
    assert bev_iou_matrix(np.zeros((0, 5)), b).shape == (0, 40)
    assert bev_iou_pairs(np.zeros((0, 5)), np.zeros((0, 5))).shape == (0,)


def test_rotated_iou_is_differentiable():
    a = torch.tensor([[0.0, 0.0, 4.0, 2.0, 0.1]], dtype=torch.float64, requires_grad=True)
    b = torch.tensor([[0.5, 0.2, 4.0, 2.0, 0.0]], dtype=torch.float64)
    bev_iou_pairs_torch(a, b).sum().backward()
    assert torch.isfinite(a.grad).all() and a.grad[0, 0] > 0  # moving a towards b (+x) raises IoU


def test_aligned_iou_by_hand_and_gradient():
    a = torch.tensor([[0.0, 0.0, 2.0, 2.0]], requires_grad=True)
    b = torch.tensor([[1.0, 0.0, 2.0, 2.0]])
    iou = aligned_bev_iou(a, b)
    assert iou.item() == pytest.approx(2 / 6, abs=1e-6)
    (1 - iou).sum().backward()
    assert a.grad[0, 0] < 0  # moving a towards b (+x) lowers the loss
