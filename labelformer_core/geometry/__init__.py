"""Geometry: rotations, rigid transforms, boxes, BEV IoU.

Box convention everywhere: ``(x, y, z, l, w, h, yaw)`` in metres / radians, yaw in (-pi, pi],
the frame in the variable's name (``city_``, ``ego_``, ``traj_``). BEV boxes are ``(x, y, l, w, yaw)``.
"""

from labelformer_core.geometry.boxes import (
    BEV_ENLARGE_FACTOR,
    box_corners_3d,
    box_corners_bev,
    count_points_in_boxes_3d,
    points_in_bev_box,
    points_in_box_3d,
)
from labelformer_core.geometry.iou import aligned_bev_iou, bev_iou_matrix, bev_iou_pairs
from labelformer_core.geometry.rotation import quat_to_mat, quat_to_yaw, wrap_angle, yaw_to_mat, yaw_to_quat
from labelformer_core.geometry.transforms import (
    SE2,
    SE3,
    city_SE3_traj_from_boxes,
    transform_boxes,
)

__all__ = [
    "BEV_ENLARGE_FACTOR",
    "SE2",
    "SE3",
    "aligned_bev_iou",
    "bev_iou_matrix",
    "bev_iou_pairs",
    "box_corners_3d",
    "box_corners_bev",
    "city_SE3_traj_from_boxes",
    "count_points_in_boxes_3d",
    "points_in_bev_box",
    "points_in_box_3d",
    "quat_to_mat",
    "quat_to_yaw",
    "transform_boxes",
    "wrap_angle",
    "yaw_to_mat",
    "yaw_to_quat",
]
