"""Metrics, exactly as the paper's §4 (after Auto4D) and the usual detection AP.

- Track-level IoU ``S_k = 1/M_k sum_i IoU(B*_i, B^_i)`` over the track's M_k frames, BEV rotated IoU;
  a frame where the associated ground-truth object does not exist counts IoU 0.
- mean IoU ``1/N sum_k S_k``; ``RC@alpha = 1/N sum_k 1(S_k >= alpha)`` for alpha in 0.5 .. 0.8.
- static: the ground-truth object's largest displacement from its first position is at most 1.0 m
  in each of x, y and z (city frame, over its whole ground-truth trajectory); dynamic otherwise.
- Detection AP at a BEV IoU threshold: per frame, detections sorted by score are matched greedily
  to the unmatched ground-truth box of highest IoU >= threshold; precision/recall over all frames;
  AP is the all-point interpolated area (precision made monotone from the right, summed over every
  recall step), as in VOC 2010+ / COCO without the 101-point sampling.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from labelformer_core.geometry.iou import bev_iou_matrix, bev_iou_pairs

RECALL_THRESHOLDS = (0.5, 0.6, 0.7, 0.8)
AP_THRESHOLDS = (0.5, 0.7, 0.8)
STATIC_MAX_DISPLACEMENT_M = 1.0
_BEV = [0, 1, 3, 4, 6]


def track_iou(pred_boxes: np.ndarray, gt_boxes: np.ndarray) -> float:
    """S_k of one track: (M, 7) predictions, (M, 7) ground truth with NaN rows where it is absent."""
    pred = np.asarray(pred_boxes, dtype=np.float64).reshape(-1, 7)
    gt = np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 7)
    if len(pred) == 0:
        raise ValueError("track_iou of an empty track")
    ok = np.isfinite(gt).all(axis=1)
    iou = np.zeros(len(pred))
    if ok.any():
        iou[ok] = bev_iou_pairs(pred[ok][:, _BEV], gt[ok][:, _BEV])
    return float(iou.mean())


def is_static(gt_city_boxes: np.ndarray) -> bool:
    xyz = np.asarray(gt_city_boxes, dtype=np.float64).reshape(-1, 7)[:, :3]
    xyz = xyz[np.isfinite(xyz).all(axis=1)]
    return bool((np.abs(xyz - xyz[0]).max(axis=0) <= STATIC_MAX_DISPLACEMENT_M).all()) if len(xyz) else True


def summarize_tracks(track_ious: Sequence[float]) -> dict[str, float]:
    """{"mean_iou", "rc@0.5", ..., "rc@0.8", "n_tracks"} of a set of S_k (NaN metrics when empty)."""
    s = np.asarray(track_ious, dtype=np.float64)
    out: dict[str, float] = {"mean_iou": float(s.mean()) if len(s) else float("nan")}
    for a in RECALL_THRESHOLDS:
        out[f"rc@{a}"] = float((s >= a).mean()) if len(s) else float("nan")
    out["n_tracks"] = int(len(s))
    return out


def average_precision(scores: np.ndarray, is_tp: np.ndarray, num_gt: int) -> float:
    """All-point interpolated AP from per-detection scores and true-positive flags."""
    if num_gt == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    tp = np.asarray(is_tp, dtype=np.float64)[order]
    if len(tp) == 0:
        return 0.0
    ctp, cfp = np.cumsum(tp), np.cumsum(1 - tp)
    recall = ctp / num_gt
    precision = ctp / (ctp + cfp)
    # precision envelope, monotone non-increasing from the right
    precision = np.maximum.accumulate(precision[::-1])[::-1]
    prev_recall = np.r_[0.0, recall[:-1]]
    return float(np.sum((recall - prev_recall) * precision))


DUPLICATE_IOU = 0.9  # two ground-truth vehicles this close in BEV are one object annotated twice


def duplicate_boxes(boxes: np.ndarray, iou_min: float = DUPLICATE_IOU) -> np.ndarray:
    """(G,) True for each ground-truth box of one sweep (G, 7) whose BEV IoU with a box listed before
    it is >= ``iou_min``: two vehicles cannot share a footprint, so that is one object annotated
    twice (real logs hold such tracks: two track ids, the same cuboid), counted once."""
    dup = np.zeros(len(boxes), dtype=bool)
    if len(boxes) < 2:
        return dup
    bev = np.asarray(boxes)[:, [0, 1, 3, 4, 6]]
    iou = np.triu(bev_iou_matrix(bev, bev), k=1)  # (G, G), each pair once: i listed before j
    dup[(iou >= iou_min).any(axis=0)] = True
    return dup


def greedy_match(iou: np.ndarray, scores: np.ndarray, threshold: float) -> np.ndarray:
    """(D, G) IoU, (D,) scores -> (D,) matched ground-truth index or -1: detections by descending
    score (stable) take the free ground truth of highest IoU >= threshold."""
    det_gt = np.full(iou.shape[0], -1, dtype=np.int64)
    if iou.shape[0] == 0 or iou.shape[1] == 0:
        return det_gt
    free = np.ones(iou.shape[1], dtype=bool)
    for d in np.argsort(-np.asarray(scores), kind="stable"):
        cand = np.where(free, iou[d], -1.0)
        g = int(np.argmax(cand))
        if cand[g] >= threshold:
            det_gt[d] = g
            free[g] = False
    return det_gt


def match_detections(
    det_boxes: np.ndarray, det_scores: np.ndarray, gt_boxes: np.ndarray, threshold: float
) -> np.ndarray:
    """One frame: (D,) true-positive flags, detections by descending score taking the best free GT."""
    det = np.asarray(det_boxes, dtype=np.float64).reshape(-1, 7)
    gt = np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 7)
    if len(det) == 0 or len(gt) == 0:
        return np.zeros(len(det), dtype=bool)
    return greedy_match(bev_iou_matrix(det[:, _BEV], gt[:, _BEV]), det_scores, threshold) >= 0


def detection_ap(
    frames: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]], thresholds: Sequence[float] = AP_THRESHOLDS
) -> dict[str, float]:
    """frames: (det_boxes (D, 7), det_scores (D,), gt_boxes (G, 7)) per frame, one shared frame each.
    -> {"ap@0.5", "ap@0.7", "ap@0.8", "mean_ap"}."""
    out = {}
    num_gt = sum(len(g) for _, _, g in frames)
    for thr in thresholds:
        scores = (
            np.concatenate([np.asarray(s, dtype=np.float64).reshape(-1) for _, s, _ in frames])
            if frames
            else np.zeros(0)
        )
        tps = [match_detections(b, s, g, thr) for b, s, g in frames]
        out[f"ap@{thr}"] = average_precision(
            scores, np.concatenate(tps) if tps else np.zeros(0, bool), num_gt
        )
    out["mean_ap"] = float(np.mean([out[f"ap@{t}"] for t in thresholds]))
    return out


def best_ious(boxes: np.ndarray, gt_boxes: np.ndarray) -> np.ndarray:
    """One frame: (D,) each box's highest BEV IoU with any ground-truth box (0 with none)."""
    det = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    gt = np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 7)
    if len(det) == 0 or len(gt) == 0:
        return np.zeros(len(det))
    return bev_iou_matrix(det[:, _BEV], gt[:, _BEV]).max(axis=1)


def calibration_bins(score: np.ndarray, iou: np.ndarray, bins: int = 10) -> list[tuple[float, float, int]]:
    """Reliability diagram of a confidence against IoU: per score bin of width 1 / ``bins``, the
    (mean score, mean IoU, boxes) of its boxes; empty bins left out."""
    s, y = np.asarray(score, np.float64), np.asarray(iou, np.float64)
    which = np.minimum((s * bins).astype(np.int64), bins - 1)
    return [
        (float(s[which == b].mean()), float(y[which == b].mean()), int((which == b).sum()))
        for b in range(bins)
        if (which == b).any()
    ]


def expected_calibration_error(score: np.ndarray, iou: np.ndarray, bins: int = 10) -> float:
    """Sum over score bins of (share of boxes) x |mean score - mean IoU| (NaN without boxes)."""
    n = len(np.asarray(score))
    if n == 0:
        return float("nan")
    return float(sum(c / n * abs(ms - mi) for ms, mi, c in calibration_bins(score, iou, bins)))


def review_cost(score: np.ndarray, iou: np.ndarray, good_iou: float = 0.7, target: float = 0.95) -> int:
    """Boxes a reviewer must fix, least confident first, until ``target`` of all boxes are good
    (IoU >= ``good_iou``; a reviewed box counts as good): the cost of routing by this score."""
    s, y = np.asarray(score, np.float64), np.asarray(iou, np.float64)
    n = len(s)
    if n == 0:
        return 0
    bad_left = np.concatenate([[0], np.cumsum(y[np.argsort(s, kind="stable")] < good_iou)])  # (n + 1,)
    bad_left = int(bad_left[-1]) - bad_left  # bad boxes not yet reviewed after k reviews
    good_share = 1.0 - bad_left / n
    return int(np.flatnonzero(good_share >= target - 1e-12)[0])


IDENTITY_IOU = 0.3


def identity_matches(
    track_ids: np.ndarray, boxes: np.ndarray, gt_uuids: np.ndarray, gt_boxes: np.ndarray
) -> dict[str, str]:
    """One frame: {ground-truth uuid: the label track whose box covers it}, pairs by BEV IoU,
    highest first, one-to-one, at IoU >= ``IDENTITY_IOU``."""
    det = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    gt = np.asarray(gt_boxes, dtype=np.float64).reshape(-1, 7)
    if len(det) == 0 or len(gt) == 0:
        return {}
    iou = bev_iou_matrix(gt[:, _BEV], det[:, _BEV])  # (G, D)
    out: dict[str, str] = {}
    used = set()
    for flat in np.argsort(-iou, axis=None, kind="stable"):
        g, d = divmod(int(flat), iou.shape[1])
        if iou[g, d] < IDENTITY_IOU:
            break
        if str(gt_uuids[g]) not in out and d not in used:
            out[str(gt_uuids[g])] = str(track_ids[d])
            used.add(d)
    return out


def identity_summary(frames: Sequence[dict]) -> dict[str, float]:
    """Frames in time order, each {ground-truth uuid: label track} (``identity_matches``) ->
    {"id_switches": times a vehicle's covering track changes from the last one that covered it,
    "fragments_per_vehicle": distinct label tracks per covered vehicle, "n_vehicles": covered
    vehicles} (CLEAR-MOT's identity switches, with IoU as the match)."""
    last: dict[str, str] = {}
    seen: dict[str, set] = {}
    switches = 0
    for frame in frames:
        for uuid, track in frame.items():
            switches += uuid in last and last[uuid] != track
            last[uuid] = track
            seen.setdefault(uuid, set()).add(track)
    n = len(seen)
    return {
        "id_switches": int(switches),
        "fragments_per_vehicle": float(np.mean([len(t) for t in seen.values()])) if n else float("nan"),
        "n_vehicles": n,
    }
