"""BEV IoU: exact rotated-rectangle IoU (vectorised polygon clipping) and a differentiable
axis-aligned IoU for the training loss.

The rotated IoU is computed once, in torch (float64), and serves numpy callers too: the
intersection of two convex quadrilaterals is the convex hull of (corners of A inside B) ∪
(corners of B inside A) ∪ (edge-edge crossings), at most 8 of 24 candidates. Candidates are
ordered by angle about their centroid and the area is the shoelace sum; padded candidates
repeat the first vertex, so they add zero area. Agrees with shapely to 1e-9
(``tests/labelformer_core/geometry/test_iou.py``); speed vs shapely in ``benchmarks/iou.py``.
"""

from __future__ import annotations

import numpy as np
import torch

_INSIDE_EPS = 1e-9
_UNIT_BEV = torch.tensor([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]], dtype=torch.float64)


def _corners(boxes: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(N, 5) -> x, y of the (N, 4) counter-clockwise corners."""
    hl, hw = boxes[:, 2:3] / 2.0, boxes[:, 3:4] / 2.0  # (N, 1)
    c, s = torch.cos(boxes[:, 4:5]), torch.sin(boxes[:, 4:5])
    ux = _UNIT_BEV[:, 0].to(boxes) * hl  # (N, 4) local corners
    uy = _UNIT_BEV[:, 1].to(boxes) * hw
    return c * ux - s * uy + boxes[:, 0:1], s * ux + c * uy + boxes[:, 1:2]


def _inside(px: torch.Tensor, py: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """(N, K) point coordinates, (N, 5) boxes -> (N, K) bool, boundary inclusive."""
    dx, dy = px - boxes[:, 0:1], py - boxes[:, 1:2]
    c, s = torch.cos(boxes[:, 4:5]), torch.sin(boxes[:, 4:5])
    u = c * dx + s * dy
    v = c * dy - s * dx
    return (u.abs() <= boxes[:, 2:3] / 2 + _INSIDE_EPS) & (v.abs() <= boxes[:, 3:4] / 2 + _INSIDE_EPS)


def _intersection_area(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(N, 5), (N, 5) -> (N,) area of the intersection of paired rotated rectangles."""
    ax, ay = _corners(a)  # (N, 4) each
    bx, by = _corners(b)
    in_a = _inside(ax, ay, b)  # corners of A inside B, (N, 4)
    in_b = _inside(bx, by, a)

    # Edge i of A: p + t r, edge j of B: q + u s, for all (i, j) pairs.
    px, py = ax[:, :, None], ay[:, :, None]  # (N, 4, 1)
    rx, ry = (torch.roll(ax, -1, 1) - ax)[:, :, None], (torch.roll(ay, -1, 1) - ay)[:, :, None]
    qx, qy = bx[:, None, :], by[:, None, :]  # (N, 1, 4)
    sx, sy = (torch.roll(bx, -1, 1) - bx)[:, None, :], (torch.roll(by, -1, 1) - by)[:, None, :]
    denom = rx * sy - ry * sx  # (N, 4, 4)
    qpx, qpy = qx - px, qy - py
    nonparallel = denom.abs() > 1e-15
    safe = torch.where(nonparallel, denom, torch.ones_like(denom))
    t = (qpx * sy - qpy * sx) / safe
    u = (qpx * ry - qpy * rx) / safe
    hit = nonparallel & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)  # (N, 4, 4)
    n = a.shape[0]
    cand_x = torch.cat([ax, bx, (px + t * rx).reshape(n, 16)], dim=1)  # (N, 24)
    cand_y = torch.cat([ay, by, (py + t * ry).reshape(n, 16)], dim=1)
    valid = torch.cat([in_a, in_b, hit.reshape(n, 16)], dim=1)  # (N, 24)

    w = valid.to(cand_x.dtype)
    n_valid = w.sum(dim=1, keepdim=True)  # (N, 1)
    cx = (cand_x * w).sum(1, keepdim=True) / n_valid.clamp(min=1)
    cy = (cand_y * w).sum(1, keepdim=True) / n_valid.clamp(min=1)
    angle = torch.atan2(cand_y - cy, cand_x - cx)
    angle = torch.where(valid, angle, torch.full_like(angle, 10.0))  # padded candidates sort last
    order = torch.argsort(angle, dim=1)
    xs, ys = torch.gather(cand_x, 1, order), torch.gather(cand_y, 1, order)  # (N, 24)
    valid_sorted = torch.gather(valid, 1, order)
    xs = torch.where(valid_sorted, xs, xs[:, :1])  # pad with the first vertex: zero-area segments
    ys = torch.where(valid_sorted, ys, ys[:, :1])
    area = 0.5 * (xs * torch.roll(ys, -1, 1) - ys * torch.roll(xs, -1, 1)).sum(dim=1)
    return torch.where(n_valid[:, 0] >= 3, area.abs(), torch.zeros_like(area))


def bev_iou_pairs_torch(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Element-wise rotated BEV IoU of (N, 5) and (N, 5) boxes ``(x, y, l, w, yaw)`` -> (N,)."""
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 5:
        raise ValueError(f"bev_iou_pairs needs two (N, 5) arrays of equal shape, got {a.shape}, {b.shape}")
    if a.shape[0] == 0:
        return a.new_zeros(0)
    inter = _intersection_area(a, b)
    union = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3] - inter
    return inter / union.clamp(min=1e-12)


def bev_iou_pairs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """numpy front-end of :func:`bev_iou_pairs_torch`: (N, 5), (N, 5) -> (N,) float64."""
    ta = torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64))
    tb = torch.from_numpy(np.ascontiguousarray(b, dtype=np.float64))
    with torch.no_grad():
        return bev_iou_pairs_torch(ta, tb).numpy()


def bev_iou_matrix(a: np.ndarray, b: np.ndarray, chunk_pairs: int = 1 << 18) -> np.ndarray:
    """(N, 5) x (M, 5) -> (N, M) rotated BEV IoU. Pairs whose bounding circles cannot overlap are 0
    without clipping, so sparse scenes (NMS, association) cost little."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 5)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 5)
    out = np.zeros((len(a), len(b)), dtype=np.float64)
    if len(a) == 0 or len(b) == 0:
        return out
    ra = np.hypot(a[:, 2], a[:, 3]) / 2
    rb = np.hypot(b[:, 2], b[:, 3]) / 2
    dist = np.hypot(a[:, None, 0] - b[None, :, 0], a[:, None, 1] - b[None, :, 1])
    ii, jj = np.nonzero(dist <= ra[:, None] + rb[None, :])
    for start in range(0, len(ii), chunk_pairs):
        i, j = ii[start : start + chunk_pairs], jj[start : start + chunk_pairs]
        out[i, j] = bev_iou_pairs(a[i], b[j])
    return out


def aligned_bev_iou(a: torch.Tensor, b: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Differentiable IoU of axis-aligned BEV boxes ``(x, y, l, w)``: (..., 4), (..., 4) -> (...)."""
    a_min, a_max = a[..., :2] - a[..., 2:4] / 2, a[..., :2] + a[..., 2:4] / 2
    b_min, b_max = b[..., :2] - b[..., 2:4] / 2, b[..., :2] + b[..., 2:4] / 2
    overlap = (torch.minimum(a_max, b_max) - torch.maximum(a_min, b_min)).clamp(min=0)
    inter = overlap[..., 0] * overlap[..., 1]
    union = a[..., 2] * a[..., 3] + b[..., 2] * b[..., 3] - inter
    return inter / (union + eps)
