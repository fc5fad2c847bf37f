"""Per-frame scoring of one detector across data domains (``benchmarks/generalization.py``).

All boxes are ``(x, y, z, l, w, h, yaw)`` in the ego frame of the frame's sweep; IoU is the rotated
BEV IoU. Only the detector's region counts: box centres with x in [-60, 80] m and |y| <= 40 m, for
ground truth and detections alike. Vehicles are ground-truth categories in ``VEHICLE_CATEGORIES``;
one annotated twice in a sweep (two vehicles at BEV IoU >= ``duplicate_iou``,
``metrics.duplicate_boxes``) counts once.

- recall by range: vehicles with >= 20 interior points, matched one-to-one (detections by
  descending score take the free vehicle of highest IoU) by detections of score >= 0.3 at IoU >= 0.3,
  binned by the centre's BEV range from the ego origin, [lo, hi) m.
- AP@0.5 / AP@0.7: the ground truth is vehicles with >= 5 interior points, matched the same way
  by every detection; a detection left unmatched whose IoU with a 1-4 point vehicle ("don't care")
  is >= 0.5 counts neither as TP nor as FP. Other detections are FP (also on 0-point vehicles).
- false positives per sweep: detections of score >= 0.3 whose IoU with every vehicle in the region
  (any point count) is < 0.1, over the number of frames.
- offset along the line of sight: for the recall vehicles within ``offset_max_range_m`` that are
  matched, how far the matched detection's centre lies beyond the vehicle's (m, positive: farther
  from the ego origin); the summary holds the median.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labelformer_core.evaluation.metrics import (
    DUPLICATE_IOU,
    average_precision,
    duplicate_boxes,
    greedy_match,
)
from labelformer_core.geometry.iou import bev_iou_matrix
from labelformer_core.io.av2 import Cuboids
from labelformer_core.io.schemas import VEHICLE_CATEGORIES

logger = logging.getLogger(__name__)

_BEV = [0, 1, 3, 4, 6]  # x, y, l, w, yaw of a (N, 7) box


@dataclass(frozen=True)
class GeneralizationConfig:
    region_x_m: tuple[float, float] = (-60.0, 80.0)  # the detector's region, ego frame, inclusive
    region_abs_y_m: float = 40.0
    range_bins_m: tuple[tuple[float, float], ...] = ((0.0, 20.0), (20.0, 30.0), (30.0, 40.0), (40.0, 60.0))
    recall_min_points: int = 20
    recall_min_score: float = 0.3
    recall_iou: float = 0.3
    ap_ious: tuple[float, ...] = (0.5, 0.7)
    ap_min_points: int = 5
    dont_care_min_points: int = 1  # vehicles with dont_care_min_points .. ap_min_points - 1 points
    dont_care_iou: float = 0.5
    fp_min_score: float = 0.3
    fp_iou: float = 0.1
    offset_max_range_m: float = 30.0
    duplicate_iou: float = DUPLICATE_IOU  # > 1: every annotation counts, duplicates too


@dataclass(frozen=True)
class FrameScore:
    """What one frame adds to the summary."""

    recall_matched: np.ndarray  # (B,) int: matched recall vehicles per range bin
    recall_total: np.ndarray  # (B,) int: recall vehicles per range bin
    ap_scores: tuple[np.ndarray, ...]  # per AP IoU: (K,) scores of the counted detections
    ap_tp: tuple[np.ndarray, ...]  # per AP IoU: (K,) bool
    ap_num_gt: int  # vehicles with >= ap_min_points points
    num_false_positives: int
    num_vehicles: int  # vehicles in the region, any point count
    line_of_sight_offset_m: np.ndarray  # (M,) matched near recall vehicles: detection centre beyond theirs


@dataclass(frozen=True)
class RangeRecall:
    lo_m: float
    hi_m: float
    recall: float  # NaN for an empty bin
    count: int


@dataclass(frozen=True)
class GeneralizationResult:
    recall_by_range: tuple[RangeRecall, ...]
    ap_ious: tuple[float, ...]
    ap: tuple[float, ...]  # per AP IoU; NaN without ground truth
    false_positives_per_sweep: float  # NaN without frames
    line_of_sight_offset_m: float  # median over matched near vehicles; NaN without any
    num_sweeps: int
    num_vehicles: int
    num_ap_gt: int

    def ap_at(self, iou: float) -> float:
        return self.ap[self.ap_ious.index(iou)]

    def to_dict(self) -> dict:
        """JSON-able; NaN as None."""

        def num(v: float) -> float | None:
            return None if math.isnan(v) else float(v)

        return {
            "recall_by_range": [
                {"range_m": [r.lo_m, r.hi_m], "recall": num(r.recall), "count": r.count}
                for r in self.recall_by_range
            ],
            **{f"ap@{t}": num(a) for t, a in zip(self.ap_ious, self.ap)},
            "false_positives_per_sweep": num(self.false_positives_per_sweep),
            "line_of_sight_offset_m": num(self.line_of_sight_offset_m),
            "num_sweeps": self.num_sweeps,
            "num_vehicles": self.num_vehicles,
            "num_ap_gt": self.num_ap_gt,
        }


def in_region(boxes: np.ndarray, cfg: GeneralizationConfig) -> np.ndarray:
    """(N, 7) -> (N,) bool: the centre lies in the detector's region."""
    x, y = boxes[:, 0], boxes[:, 1]
    return (x >= cfg.region_x_m[0]) & (x <= cfg.region_x_m[1]) & (np.abs(y) <= cfg.region_abs_y_m)


def _check_detections(det_boxes: np.ndarray, det_scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    boxes = np.asarray(det_boxes, dtype=np.float64).reshape(-1, 7)
    scores = np.asarray(det_scores, dtype=np.float64).reshape(-1)
    if len(scores) != len(boxes):
        raise ValueError(f"{len(boxes)} detection boxes but {len(scores)} scores")
    if not np.isfinite(scores).all():
        raise ValueError(f"detection scores must be finite, got {int((~np.isfinite(scores)).sum())} NaN/inf")
    if not np.isfinite(boxes).all():
        raise ValueError("detection boxes must be finite")
    return boxes, scores


def score_frame(
    det_boxes: np.ndarray,
    det_scores: np.ndarray,
    truth: Cuboids,
    cfg: GeneralizationConfig = GeneralizationConfig(),
) -> FrameScore:
    """One frame: detections (D, 7), (D,) against the ground-truth cuboids at that sweep (ego frame)."""
    det, scores = _check_detections(det_boxes, det_scores)
    keep = in_region(det, cfg)
    det, scores = det[keep], scores[keep]
    vehicle = np.isin(truth.category.astype(str), VEHICLE_CATEGORIES) & in_region(truth.ego_boxes, cfg)
    vehicle[vehicle] = ~duplicate_boxes(truth.ego_boxes[vehicle], cfg.duplicate_iou)
    gt = truth.ego_boxes[vehicle]  # (G, 7)
    pts = truth.num_interior_pts[vehicle]  # (G,)
    iou = bev_iou_matrix(det[:, _BEV], gt[:, _BEV])  # (D, G)

    # recall by range
    rec_gt = pts >= cfg.recall_min_points
    rec_det = scores >= cfg.recall_min_score
    det_gt = greedy_match(iou[np.ix_(rec_det, rec_gt)], scores[rec_det], cfg.recall_iou)
    det_of_gt = np.full(len(gt), -1, dtype=np.int64)  # the recall detection matched to each vehicle
    det_of_gt[np.flatnonzero(rec_gt)[det_gt[det_gt >= 0]]] = np.flatnonzero(rec_det)[det_gt >= 0]
    matched = det_of_gt >= 0
    range_m = np.hypot(gt[:, 0], gt[:, 1])
    bins = [(range_m >= lo) & (range_m < hi) & rec_gt for lo, hi in cfg.range_bins_m]
    recall_total = np.array([b.sum() for b in bins], dtype=np.int64)
    recall_matched = np.array([(b & matched).sum() for b in bins], dtype=np.int64)
    near = matched & (range_m > 0) & (range_m <= cfg.offset_max_range_m)
    sight = gt[near, :2] / range_m[near, None]  # (M, 2) unit vectors from the ego origin
    offset = np.einsum("md,md->m", det[det_of_gt[near], :2] - gt[near, :2], sight)

    # AP with don't-care vehicles
    ap_gt = pts >= cfg.ap_min_points
    dont_care = (pts >= cfg.dont_care_min_points) & ~ap_gt
    near_dont_care = (iou[:, dont_care] >= cfg.dont_care_iou).any(axis=1)  # (D,)
    ap_scores, ap_tp = [], []
    for thr in cfg.ap_ious:
        tp = greedy_match(iou[:, ap_gt], scores, thr) >= 0
        counted = tp | ~near_dont_care
        ap_scores.append(scores[counted])
        ap_tp.append(tp[counted])

    fp = (scores >= cfg.fp_min_score) & ~(iou >= cfg.fp_iou).any(axis=1)
    return FrameScore(
        recall_matched=recall_matched,
        recall_total=recall_total,
        ap_scores=tuple(ap_scores),
        ap_tp=tuple(ap_tp),
        ap_num_gt=int(ap_gt.sum()),
        num_false_positives=int(fp.sum()),
        num_vehicles=len(gt),
        line_of_sight_offset_m=offset,
    )


def summarize(
    frames: Sequence[FrameScore], cfg: GeneralizationConfig = GeneralizationConfig()
) -> GeneralizationResult:
    """Pool per-frame scores: recall per bin, AP over all frames (``average_precision``), FP per sweep."""
    n_bins = len(cfg.range_bins_m)
    matched = sum((f.recall_matched for f in frames), np.zeros(n_bins, np.int64))
    total = sum((f.recall_total for f in frames), np.zeros(n_bins, np.int64))
    recall = tuple(
        RangeRecall(lo, hi, float(m / t) if t else float("nan"), int(t))
        for (lo, hi), m, t in zip(cfg.range_bins_m, matched, total)
    )
    num_ap_gt = sum(f.ap_num_gt for f in frames)
    ap = []
    for k in range(len(cfg.ap_ious)):
        s = np.concatenate([f.ap_scores[k] for f in frames]) if frames else np.zeros(0)
        tp = np.concatenate([f.ap_tp[k] for f in frames]) if frames else np.zeros(0, bool)
        ap.append(average_precision(s, tp, num_ap_gt))
    n = len(frames)
    fps = sum(f.num_false_positives for f in frames) / n if n else float("nan")
    offsets = np.concatenate([f.line_of_sight_offset_m for f in frames]) if frames else np.zeros(0)
    logger.info(
        "scored %d frames: %d vehicles, %d AP ground truth", n, sum(f.num_vehicles for f in frames), num_ap_gt
    )
    return GeneralizationResult(
        recall_by_range=recall,
        ap_ious=tuple(cfg.ap_ious),
        ap=tuple(ap),
        false_positives_per_sweep=float(fps),
        line_of_sight_offset_m=float(np.median(offsets)) if len(offsets) else float("nan"),
        num_sweeps=n,
        num_vehicles=int(sum(f.num_vehicles for f in frames)),
        num_ap_gt=int(num_ap_gt),
    )
