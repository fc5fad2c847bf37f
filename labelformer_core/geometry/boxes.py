"""Oriented boxes: corners, point-in-box tests, validation.

Boxes are ``(N, 7)`` arrays ``(x, y, z, l, w, h, yaw)`` with (x, y, z) the box centre; BEV boxes are
``(N, 5)`` arrays ``(x, y, l, w, yaw)``. Point-in-box is inclusive on the faces, which reproduces
AV2's ``num_interior_pts`` exactly on the real sample sweeps (``tests/labelformer_core/geometry``).
"""

from __future__ import annotations

import numpy as np

from labelformer_core.geometry.rotation import yaw_to_mat

BEV_ENLARGE_FACTOR = 1.1  # paper §3.2: the point-filtering region is the initial box enlarged by 10 %

# AV2's cuboid vertex order (av2.structures.cuboid): 0-3 front face (+x), 4-7 rear face.
_UNIT_VERTICES = np.array(
    [[1, 1, 1], [1, -1, 1], [1, -1, -1], [1, 1, -1], [-1, 1, 1], [-1, -1, 1], [-1, -1, -1], [-1, 1, -1]],
    dtype=np.float64,
)
# BEV corners counter-clockwise: front-left, rear-left, rear-right, front-right.
_UNIT_BEV = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)


def check_boxes(boxes: np.ndarray, dims: int = 7, name: str = "boxes") -> np.ndarray:
    """Validate and return a float64 ``(N, dims)`` box array: finite values, positive sizes."""
    arr = np.asarray(boxes, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != dims:
        raise ValueError(f"{name}: expected shape (N, {dims}), got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise ValueError(f"{name}: row {bad} is not finite: {arr[bad].tolist()}")
    size_cols = [3, 4, 5] if dims == 7 else [2, 3]
    if (arr[:, size_cols] <= 0).any():
        bad = int(np.flatnonzero((arr[:, size_cols] <= 0).any(axis=1))[0])
        raise ValueError(f"{name}: row {bad} has a non-positive size: {arr[bad].tolist()}")
    return arr


def box_corners_3d(boxes: np.ndarray) -> np.ndarray:
    """(N, 7) boxes -> (N, 8, 3) corners in AV2's vertex order."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    half = b[:, None, 3:6] / 2.0  # (N, 1, 3)
    local = _UNIT_VERTICES[None] * half  # (N, 8, 3)
    rot = yaw_to_mat(b[:, 6])  # (N, 3, 3)
    return np.einsum("nij,nkj->nki", rot, local) + b[:, None, :3]


def box_corners_bev(bev_boxes: np.ndarray) -> np.ndarray:
    """(N, 5) BEV boxes -> (N, 4, 2) corners, counter-clockwise."""
    b = np.asarray(bev_boxes, dtype=np.float64).reshape(-1, 5)
    local = _UNIT_BEV[None] * (b[:, None, 2:4] / 2.0)  # (N, 4, 2)
    c, s = np.cos(b[:, 4])[:, None], np.sin(b[:, 4])[:, None]
    x = c * local[..., 0] - s * local[..., 1] + b[:, None, 0]
    y = s * local[..., 0] + c * local[..., 1] + b[:, None, 1]
    return np.stack([x, y], axis=-1)


def to_box_frame(points_xyz: np.ndarray, box: np.ndarray) -> np.ndarray:
    """(P, 3) points -> (P, 3) in the frame of one (7,) box: origin at its centre, x along its heading."""
    b = np.asarray(box, dtype=np.float64).reshape(7)
    d = np.asarray(points_xyz, dtype=np.float64)[:, :3] - b[:3]
    c, s = np.cos(b[6]), np.sin(b[6])
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]], axis=1)


def points_in_box_3d(points_xyz: np.ndarray, box: np.ndarray) -> np.ndarray:
    """(P, 3) points, one (7,) box -> (P,) bool, faces inclusive."""
    b = np.asarray(box, dtype=np.float64).reshape(7)
    q = to_box_frame(points_xyz, b)
    return (np.abs(q[:, 0]) <= b[3] / 2) & (np.abs(q[:, 1]) <= b[4] / 2) & (np.abs(q[:, 2]) <= b[5] / 2)


def points_in_bev_box(points_xy: np.ndarray, bev_box: np.ndarray, enlarge: float = 1.0) -> np.ndarray:
    """(P, >=2) points, one (5,) BEV box -> (P,) bool; ``enlarge`` scales length and width
    (``BEV_ENLARGE_FACTOR`` for the paper's 10 % enlargement)."""
    b = np.asarray(bev_box, dtype=np.float64).reshape(5)
    d = np.asarray(points_xy, dtype=np.float64)[:, :2] - b[:2]
    c, s = np.cos(b[4]), np.sin(b[4])
    u = c * d[:, 0] + s * d[:, 1]
    v = -s * d[:, 0] + c * d[:, 1]
    return (np.abs(u) <= enlarge * b[2] / 2) & (np.abs(v) <= enlarge * b[3] / 2)


def count_points_in_boxes_3d(points_xyz: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """(P, 3) points, (N, 7) boxes -> (N,) int64 number of points inside each box.

    Culls by each box's bounding circle before the exact test, so it stays linear in P per box.
    """
    pts = np.asarray(points_xyz, dtype=np.float64)[:, :3]
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    counts = np.zeros(len(b), dtype=np.int64)
    if len(pts) == 0:
        return counts
    radius = np.hypot(b[:, 3], b[:, 4]) / 2.0
    for i in range(len(b)):
        near = np.flatnonzero(
            (np.abs(pts[:, 0] - b[i, 0]) <= radius[i]) & (np.abs(pts[:, 1] - b[i, 1]) <= radius[i])
        )
        if len(near):
            counts[i] = int(points_in_box_3d(pts[near], b[i]).sum())
    return counts
