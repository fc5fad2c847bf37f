"""Rotated non-maximum suppression in BEV."""

from __future__ import annotations

import numpy as np

from labelformer_core.geometry.iou import bev_iou_matrix


def rotated_nms(bev_boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    """Greedy NMS: visit boxes by descending score, drop every later box whose rotated BEV IoU with
    a kept one exceeds ``iou_threshold``. (N, 5) ``(x, y, l, w, yaw)``, (N,) -> kept indices, by score."""
    boxes = np.asarray(bev_boxes, dtype=np.float64).reshape(-1, 5)
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    if len(order) == 0:
        return order.astype(np.int64)
    iou = bev_iou_matrix(boxes[order], boxes[order])
    suppressed = np.zeros(len(order), dtype=bool)
    keep = []
    for i in range(len(order)):
        if suppressed[i]:
            continue
        keep.append(order[i])
        suppressed |= iou[i] > iou_threshold
    return np.asarray(keep, dtype=np.int64)
