"""Why a detector misses the vehicles the generalization benchmark's recall counts: per vehicle and
sweep, recalled, suppressed by the NMS, found at a low score, or not found at all.

    python benchmarks/detector_misses.py DATA [DATA ...] [--detector models/detector_urban.pt]
        [--range-m 20 60] [--frame-step 3] [--nms-iou 0.1 0.2 0.3] [--threads 2]

DATA: labelled logs. Vehicles as ``benchmarks/generalization.py``'s recall counts them (the
detector's region, >= ``recall_min_points`` interior points; but one annotated twice counts twice
here), those ``--range-m`` away. The
detector's peaks are decoded once without NMS; then, per ``--nms-iou``, a vehicle is
- recalled: a detection kept by the NMS, of score >= ``recall_min_score``, at BEV IoU >= ``recall_iou``;
- suppressed by the NMS: not recalled, but a peak of such a score and IoU existed before it;
- low score: only peaks below that score reach that IoU;
- not found: no peak does.
A vehicle may share a detection with a neighbour here (no one-to-one matching, unlike the
benchmark's recall), and the map's region of interest is not applied: the shares say where the
misses come from, the benchmark says how many there are. For the detector's own NMS, the shares are
also broken down by range, by the lateral offset, by the vehicle's heading to the line of sight (0 deg: seen end-on), by the
height of its cuboid's bottom and of its top in the ego frame (the ego's ground is at -0.37 m in AV2;
the detector's region ends at ``roi_z_m``) and by category.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
from collections import Counter

import numpy as np
import torch

from labelformer_core.detection.infer import detect_frames, load_detector
from labelformer_core.evaluation.generalization import GeneralizationConfig, in_region
from labelformer_core.geometry.iou import bev_iou_matrix
from labelformer_core.geometry.nms import rotated_nms
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES

_BEV = [0, 1, 3, 4, 6]
KINDS = ("recalled", "suppressed by the NMS", "low score", "not found")
BREAKDOWN = {  # name -> bin edges of the per-vehicle value
    "range (m)": (0.0, 20.0, 30.0, 40.0, 60.0, 300.0),
    "lateral |y|, ego frame (m)": (0.0, 10.0, 20.0, 30.0, 35.0, 40.01),  # the region ends at 40 m
    "heading to the line of sight (deg)": (0.0, 20.0, 45.0, 70.0, 90.01),
    "cuboid bottom z, ego frame (m)": (-9.0, -1.2, -0.7, -0.1, 0.3, 9.0),
    "cuboid top z, ego frame (m)": (-9.0, 2.0, 3.0, 4.0, 99.0),  # the detector's region ends at 4 m
}


def classify(
    boxes: np.ndarray, scores: np.ndarray, gt: np.ndarray, nms_iou: float, cfg: GeneralizationConfig
) -> list[str]:
    """Peaks (D, 7), (D,) before NMS and vehicles (G, 7), ego frame -> each vehicle's kind."""
    if len(gt) == 0:
        return []
    if len(boxes) == 0:
        return ["not found"] * len(gt)
    iou = bev_iou_matrix(boxes[:, _BEV], gt[:, _BEV]) >= cfg.recall_iou  # (D, G)
    confident = scores >= cfg.recall_min_score  # (D,)
    kept = np.zeros(len(boxes), dtype=bool)
    kept[rotated_nms(boxes[:, _BEV], scores, nms_iou)] = True
    recalled = (iou & (kept & confident)[:, None]).any(axis=0)
    suppressed = (iou & confident[:, None]).any(axis=0)
    low = iou.any(axis=0)
    return [
        KINDS[0] if r else KINDS[1] if s else KINDS[2] if lo else KINDS[3]
        for r, s, lo in zip(recalled, suppressed, low)
    ]


def attributes(gt: np.ndarray) -> dict[str, np.ndarray]:
    """Vehicles (G, 7), ego frame -> the values ``BREAKDOWN`` bins, each (G,)."""
    bearing = np.arctan2(gt[:, 1], gt[:, 0])
    to_sight = np.abs((gt[:, 6] - bearing + np.pi / 2) % np.pi - np.pi / 2)  # 0: seen end-on
    return {
        "range (m)": np.hypot(gt[:, 0], gt[:, 1]),
        "lateral |y|, ego frame (m)": np.abs(gt[:, 1]),
        "heading to the line of sight (deg)": np.degrees(to_sight),
        "cuboid bottom z, ego frame (m)": gt[:, 2] - gt[:, 5] / 2,
        "cuboid top z, ego frame (m)": gt[:, 2] + gt[:, 5] / 2,
    }


def print_breakdown(kinds: list[str], values: dict[str, np.ndarray], categories: list[str]) -> None:
    """Shares of each kind per bin of ``BREAKDOWN`` and per category."""
    kinds_a = np.array(kinds, dtype=object)
    groups = []
    for name, edges in BREAKDOWN.items():
        v = np.concatenate(values[name]) if values[name] else np.zeros(0)
        for lo, hi in zip(edges[:-1], edges[1:]):
            groups.append((f"{name} {lo:g} to {hi:g}", (v >= lo) & (v < hi)))
    cats = np.array(categories, dtype=object)
    groups += [(f"category {c}", cats == c) for c in sorted(set(categories))]
    print(f"{'':48s} {'n':>6s} " + " ".join(f"{k:>10.10s}" for k in KINDS))
    for label, sel in groups:
        n = int(sel.sum())
        if n:
            print(f"{label:48s} {n:6d} " + " ".join(f"{(kinds_a[sel] == k).mean():10.3f}" for k in KINDS))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("data", nargs="+")
    ap.add_argument("--detector", default="models/detector_urban.pt")
    ap.add_argument("--range-m", type=float, nargs=2, default=(20.0, 60.0))
    ap.add_argument("--frame-step", type=int, default=3)
    ap.add_argument("--nms-iou", type=float, nargs="+", default=None, help="default: the detector's")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(args.threads)
    cfg = GeneralizationConfig()
    model = load_detector(args.detector)
    model_nms_iou = model.cfg.nms_iou
    thresholds = args.nms_iou or [model_nms_iou]
    model.cfg = model.pfn.cfg = dataclasses.replace(model.cfg, nms_iou=1.0 + 1e-9)  # every peak kept
    counts = {t: Counter() for t in thresholds}
    own_kinds, own_values, own_categories = [], {name: [] for name in BREAKDOWN}, []
    for root in args.data:
        for log_id in list_logs(root):
            log = AV2Log.open(root, log_id)
            truth = log.annotations()
            for ts, boxes, scores in detect_frames(model, log, frame_stride=args.frame_step):
                at = truth.at(ts)
                vehicle = np.isin(at.category.astype(str), VEHICLE_CATEGORIES) & in_region(at.ego_boxes, cfg)
                range_m = np.hypot(at.ego_boxes[:, 0], at.ego_boxes[:, 1])
                counted = (
                    vehicle
                    & (at.num_interior_pts >= cfg.recall_min_points)
                    & (range_m >= args.range_m[0])
                    & (range_m < args.range_m[1])
                )
                own = classify(boxes, scores, at.ego_boxes[counted], model_nms_iou, cfg)
                for t in thresholds:
                    counts[t].update(
                        own if t == model_nms_iou else classify(boxes, scores, at.ego_boxes[counted], t, cfg)
                    )
                own_kinds += own
                for name, v in attributes(at.ego_boxes[counted]).items():
                    own_values[name].append(v)
                own_categories += list(at.category[counted].astype(str))
    lo, hi = args.range_m
    for t, c in counts.items():
        n = max(sum(c.values()), 1)
        print(
            f"nms_iou {t:g}: {sum(c.values())} vehicle-sweeps {lo:g}-{hi:g} m; "
            + ", ".join(f"{k} {c[k] / n:.3f}" for k in KINDS)
        )
    print(f"\nat the detector's nms_iou {model_nms_iou:g}, by vehicle:")
    print_breakdown(own_kinds, own_values, own_categories)


if __name__ == "__main__":
    main()
