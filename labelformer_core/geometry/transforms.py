"""Rigid transforms and the frames of the system: city <-> ego <-> trajectory.

Naming follows av2-api: ``city_SE3_ego`` maps points in the ego frame to the city frame,
``city_SE3_ego.transform_points(ego_xyz) -> city_xyz``. The trajectory frame of an object track
(paper §3.1) is centred on the track's middle box ``m = M // 2`` with that box's heading as +x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.rotation import quat_to_mat, wrap_angle, yaw_to_mat


@dataclass(frozen=True)
class SE3:
    """A rigid transform in 3D: ``p_dst = rotation @ p_src + translation``."""

    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)

    def __post_init__(self) -> None:
        r = np.asarray(self.rotation, dtype=np.float64)
        t = np.asarray(self.translation, dtype=np.float64)
        if r.shape != (3, 3) or t.shape != (3,):
            raise ValueError(f"SE3 needs rotation (3, 3) and translation (3,), got {r.shape} and {t.shape}")
        if not (np.isfinite(r).all() and np.isfinite(t).all()):
            raise ValueError("SE3 rotation/translation must be finite")
        object.__setattr__(self, "rotation", r)
        object.__setattr__(self, "translation", t)

    @classmethod
    def _unchecked(cls, rotation: np.ndarray, translation: np.ndarray) -> SE3:
        """An SE3 of arrays already float64 (3, 3) and (3,), built from valid transforms (``compose``,
        ``inverse``): skips the checks, which cost more than the product itself in per-frame loops."""
        se3 = object.__new__(cls)
        object.__setattr__(se3, "rotation", rotation)
        object.__setattr__(se3, "translation", translation)
        return se3

    @classmethod
    def identity(cls) -> SE3:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_quat_translation(cls, quat_wxyz: np.ndarray, translation: np.ndarray) -> SE3:
        return cls(quat_to_mat(np.asarray(quat_wxyz, dtype=np.float64)), np.asarray(translation))

    @classmethod
    def from_yaw_translation(cls, yaw_rad: float, translation: np.ndarray) -> SE3:
        return cls(yaw_to_mat(np.float64(yaw_rad)), np.asarray(translation))

    @classmethod
    def from_matrix(cls, matrix: np.ndarray) -> SE3:
        m = np.asarray(matrix, dtype=np.float64)
        return cls(m[:3, :3], m[:3, 3])

    def as_matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation
        return m

    @property
    def yaw_rad(self) -> float:
        """Heading of this transform's x-axis projected to the ground plane."""
        return float(np.arctan2(self.rotation[1, 0], self.rotation[0, 0]))

    def compose(self, other: SE3) -> SE3:
        """``self ∘ other``: ``a_SE3_b.compose(b_SE3_c) == a_SE3_c``."""
        return SE3._unchecked(
            self.rotation @ other.rotation, self.rotation @ other.translation + self.translation
        )

    def inverse(self) -> SE3:
        r_t = self.rotation.T
        return SE3._unchecked(r_t, -r_t @ self.translation)

    def transform_points(self, points_xyz: np.ndarray) -> np.ndarray:
        """(N, 3) -> (N, 3)."""
        pts = np.asarray(points_xyz, dtype=np.float64)
        return pts @ self.rotation.T + self.translation


@dataclass(frozen=True)
class SE2:
    """A rigid transform in the ground plane: ``p_dst = R(theta) @ p_src + translation``."""

    theta_rad: float
    translation: np.ndarray  # (2,)

    def __post_init__(self) -> None:
        t = np.asarray(self.translation, dtype=np.float64)
        if t.shape != (2,) or not np.isfinite(t).all() or not np.isfinite(self.theta_rad):
            raise ValueError(f"SE2 needs a finite angle and translation (2,), got {self.theta_rad}, {t}")
        object.__setattr__(self, "translation", t)
        object.__setattr__(self, "theta_rad", float(wrap_angle(self.theta_rad)))

    @property
    def rotation(self) -> np.ndarray:
        c, s = np.cos(self.theta_rad), np.sin(self.theta_rad)
        return np.array([[c, -s], [s, c]])

    def compose(self, other: SE2) -> SE2:
        return SE2(self.theta_rad + other.theta_rad, self.rotation @ other.translation + self.translation)

    def inverse(self) -> SE2:
        return SE2(-self.theta_rad, -self.rotation.T @ self.translation)

    def transform_points(self, points_xy: np.ndarray) -> np.ndarray:
        """(N, 2) -> (N, 2)."""
        return np.asarray(points_xy, dtype=np.float64) @ self.rotation.T + self.translation


def transform_boxes(dst_SE3_src: SE3, src_boxes: np.ndarray) -> np.ndarray:
    """Move (N, 7) boxes ``(x, y, z, l, w, h, yaw)`` from frame src to frame dst.

    Boxes are yaw-only, so the transform's roll and pitch move the centre but are not kept in the
    heading (the same approximation AV2 makes for its upright cuboids).
    """
    boxes = np.asarray(src_boxes, dtype=np.float64).reshape(-1, 7)
    out = boxes.copy()
    out[:, :3] = dst_SE3_src.transform_points(boxes[:, :3])
    out[:, 6] = wrap_angle(boxes[:, 6] + dst_SE3_src.yaw_rad)
    return out


def city_SE3_traj_from_boxes(city_boxes: np.ndarray) -> SE3:
    """The trajectory frame of a track of (M, 7) city boxes: origin at box ``M // 2``, +x its heading."""
    boxes = np.asarray(city_boxes, dtype=np.float64).reshape(-1, 7)
    if len(boxes) == 0:
        raise ValueError("a trajectory frame needs at least one box")
    mid = boxes[len(boxes) // 2]
    return SE3.from_yaw_translation(mid[6], mid[:3])
