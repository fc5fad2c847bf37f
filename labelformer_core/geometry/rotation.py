"""Rotations: quaternions (scalar-first ``(qw, qx, qy, qz)``, as AV2 stores them), yaw, matrices."""

from __future__ import annotations

import numpy as np


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray:
    """Map angles to (-pi, pi]."""
    a = np.asarray(angle_rad, dtype=np.float64)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    return wrapped


def quat_to_mat(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) unit quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def mat_to_quat(rotation: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) quaternions (w, x, y, z) with w >= 0."""
    R = np.asarray(rotation, dtype=np.float64)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # Shepperd's method via the four candidate magnitudes; pick the largest for stability.
    qw2 = np.maximum(0.0, 1 + m00 + m11 + m22)
    qx2 = np.maximum(0.0, 1 + m00 - m11 - m22)
    qy2 = np.maximum(0.0, 1 - m00 + m11 - m22)
    qz2 = np.maximum(0.0, 1 - m00 - m11 + m22)
    cand = np.stack([qw2, qx2, qy2, qz2], axis=-1)
    best = np.argmax(cand, axis=-1)
    s = np.sqrt(np.take_along_axis(cand, best[..., None], axis=-1)[..., 0]) * 2.0  # 4 * |q_best|
    d21, d02, d10 = R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]
    s01, s02, s12 = R[..., 0, 1] + R[..., 1, 0], R[..., 0, 2] + R[..., 2, 0], R[..., 1, 2] + R[..., 2, 1]
    q = np.where(
        (best == 0)[..., None],
        np.stack([s / 4, d21 / s, d02 / s, d10 / s], -1),
        np.where(
            (best == 1)[..., None],
            np.stack([d21 / s, s / 4, s01 / s, s02 / s], -1),
            np.where(
                (best == 2)[..., None],
                np.stack([d02 / s, s01 / s, s / 4, s12 / s], -1),
                np.stack([d10 / s, s02 / s, s12 / s, s / 4], -1),
            ),
        ),
    )
    q = q * np.where(q[..., :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_yaw(quat_wxyz: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z) -> (...,) yaw (rotation about +z) in (-pi, pi]."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return wrap_angle(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))


def yaw_to_quat(yaw_rad: np.ndarray) -> np.ndarray:
    """(...,) yaw -> (..., 4) quaternions (w, x, y, z) of a pure rotation about +z, w >= 0."""
    half = wrap_angle(yaw_rad) / 2.0
    zeros = np.zeros_like(half)
    return np.stack([np.cos(half), zeros, zeros, np.sin(half)], axis=-1)


def yaw_to_mat(yaw_rad: np.ndarray) -> np.ndarray:
    """(...,) yaw -> (..., 3, 3) rotation about +z."""
    yaw = np.asarray(yaw_rad, dtype=np.float64)
    c, s = np.cos(yaw), np.sin(yaw)
    zeros, ones = np.zeros_like(yaw), np.ones_like(yaw)
    return np.stack(
        [np.stack([c, -s, zeros], -1), np.stack([s, c, zeros], -1), np.stack([zeros, zeros, ones], -1)], -2
    )
