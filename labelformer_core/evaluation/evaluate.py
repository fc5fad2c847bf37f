"""The single evaluator: auto-label logs against ground-truth logs.

Labels are AV2 ``annotations.feather`` files (ego-frame boxes at sweep timestamps, ``track_uuid``,
``score``). Each label track is associated with the ground truth (supp. C, in the ego frame of each
timestamp: BEV IoU does not depend on the frame); false positives are left out of the track metrics
and counted. Detection AP treats every label box as a detection with its ``score``. The score's calibration: each
label box in the region against its best BEV IoU with any vehicle at its timestamp (expected
calibration error, reliability bins, and the boxes to review, least confident first, until 95 % are
at IoU >= 0.7). Identity: per sweep, label boxes paired with vehicles (BEV IoU >= 0.3, highest
first, one-to-one); a vehicle's ID switches are the sweeps where the label track covering it differs
from the last one that did, its fragments the distinct label tracks that ever covered it. Only
vehicles are evaluated: ground-truth categories in ``VEHICLE_CATEGORIES``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from labelformer_core.detection.infer import detect_frames
from labelformer_core.detection.pointpillars import PointPillars
from labelformer_core.evaluation.metrics import (
    RECALL_THRESHOLDS,
    best_ious,
    calibration_bins,
    detection_ap,
    duplicate_boxes,
    expected_calibration_error,
    identity_matches,
    identity_summary,
    is_static,
    review_cost,
    summarize_tracks,
    track_iou,
)
from labelformer_core.evaluation.tables import table_header, table_row
from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.io.av2 import AV2Log, Cuboids, list_logs
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.io.labelled_dataset import labelled_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.tracking.association import GroundTruthFrames, associate

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class EvalConfig:
    roi_x_m: tuple[float, float] = (-125.0, 200.0)  # ego frame, the paper's region of interest
    roi_y_m: tuple[float, float] = (-50.0, 50.0)
    min_gt_points: int = 1  # ground truth without any LiDAR point cannot be detected: not counted in AP


def _in_roi(boxes: np.ndarray, cfg: EvalConfig) -> np.ndarray:
    return (
        (boxes[:, 0] >= cfg.roi_x_m[0])
        & (boxes[:, 0] <= cfg.roi_x_m[1])
        & (boxes[:, 1] >= cfg.roi_y_m[0])
        & (boxes[:, 1] <= cfg.roi_y_m[1])
    )


@dataclass(frozen=True)
class LogResult:
    log_id: str
    track_ious: np.ndarray  # (K,) S_k of the associated tracks
    static: np.ndarray  # (K,) bool
    num_false_positive_tracks: int
    ap_frames: list  # (det_boxes, det_scores, gt_boxes) per truth frame
    box_scores: np.ndarray  # (N,) the score of each label box in the region
    box_ious: np.ndarray  # (N,) its best BEV IoU with a vehicle at its timestamp
    identity: dict  # ``identity_summary`` of the log: ID switches, label tracks per covered vehicle


def evaluate_log(labels: Cuboids, truth_log: AV2Log, cfg: EvalConfig) -> LogResult:
    if labels.score is None:
        raise ValueError(
            f"the labels of log {truth_log.log_id} have no 'score' column: auto-labels carry one, "
            "ground truth does not (is labels= a ground-truth folder?)"
        )
    gt_all = truth_log.annotations()
    gt = _vehicles(gt_all)
    truth = GroundTruthFrames(gt.timestamp_ns, gt.track_uuid.astype(str), gt.ego_boxes)
    # city-frame ground-truth trajectories for the static / dynamic split
    city_of: dict[str, list[np.ndarray]] = {}
    for ts in np.unique(gt.timestamp_ns):
        at = gt.at(int(ts))
        city = transform_boxes(truth_log.poses.city_SE3_ego(int(ts)), at.ego_boxes)
        for u, b in zip(at.track_uuid.astype(str), city):
            city_of.setdefault(u, []).append(b)

    ious, static, fps = [], [], 0
    uuids = labels.track_uuid.astype(str)
    for u in np.unique(uuids):
        rows = np.flatnonzero(uuids == u)
        ts, boxes = labels.timestamp_ns[rows], labels.ego_boxes[rows]
        assoc = associate(ts, boxes, truth)
        if assoc.gt_uuid is None:
            fps += 1
            continue
        ious.append(track_iou(boxes, truth.trajectory(assoc.gt_uuid, ts)))
        static.append(is_static(np.array(city_of[assoc.gt_uuid])))

    frames, box_scores, box_ious, identity = [], [], [], []
    for ts in np.unique(gt_all.timestamp_ns):
        d = labels.at(int(ts))
        at = _distinct_at(gt, int(ts))
        identity.append(identity_matches(d.track_uuid, d.ego_boxes, at.track_uuid, at.ego_boxes))
        d_keep = _in_roi(d.ego_boxes, cfg)
        frames.append((d.ego_boxes[d_keep], d.score[d_keep], _ap_truth(at, cfg)))
        box_scores.append(d.score[d_keep])
        box_ious.append(best_ious(d.ego_boxes[d_keep], at.ego_boxes))
    return LogResult(
        truth_log.log_id,
        np.array(ious),
        np.array(static, dtype=bool),
        fps,
        frames,
        np.concatenate(box_scores) if box_scores else np.zeros(0),
        np.concatenate(box_ious) if box_ious else np.zeros(0),
        identity_summary(identity),
    )


def _vehicles(gt_all: Cuboids) -> Cuboids:
    return gt_all.select(np.flatnonzero(np.isin(gt_all.category, VEHICLE_CATEGORIES)))


def _distinct_at(vehicles: Cuboids, timestamp_ns: int) -> Cuboids:
    """The vehicles of one timestamp, one annotated twice once (``duplicate_boxes``)."""
    at = vehicles.at(timestamp_ns)
    return at.select(np.flatnonzero(~duplicate_boxes(at.ego_boxes)))


def _ap_truth(at: Cuboids, cfg: EvalConfig) -> np.ndarray:
    """The ground-truth boxes AP counts among one timestamp's vehicles: those in the region with
    enough points."""
    return at.ego_boxes[_in_roi(at.ego_boxes, cfg) & (at.num_interior_pts >= cfg.min_gt_points)]


def evaluate_detector(
    detector: PointPillars, truth_root: str, cfg: EvalConfig = EvalConfig(), frame_stride: int = 1
) -> dict:
    """Detection AP of ``detector`` run on every (``frame_stride``-th) sweep of the labelled logs under
    ``truth_root`` (the downstream study's metric): {"ap@0.5", "ap@0.7", "ap@0.8", "mean_ap",
    "n_logs", "n_frames"}."""
    log_ids = list_logs(truth_root)
    if not log_ids:
        raise AV2FormatError(truth_root, "no labelled logs found")
    frames = []
    for log_id in log_ids:
        log = AV2Log.open(truth_root, log_id)
        vehicles = _vehicles(log.annotations())
        for ts, ego_boxes, scores in detect_frames(detector, log, frame_stride=frame_stride):
            keep = _in_roi(ego_boxes, cfg)
            frames.append((ego_boxes[keep], scores[keep], _ap_truth(_distinct_at(vehicles, ts), cfg)))
    logger.info("evaluated the detector on %d logs, %d frames", len(log_ids), len(frames))
    return {**detection_ap(frames), "n_logs": len(log_ids), "n_frames": len(frames)}


def _read_labels(labels_root: str, log_id: str) -> Cuboids:
    """An auto-label log needs only ``annotations.feather`` (+ poses, as every AV2 log)."""
    return AV2Log.open(labels_root, log_id).annotations()


def evaluate(labels_root: str, truth_root: str, cfg: EvalConfig = EvalConfig()) -> dict:
    """The evaluation report (the contract every later job relies on)."""
    labelled = labelled_logs(labels_root)  # an auto-labelled dataset: its manifest's ok logs
    label_logs = labelled.logs
    truth_logs = list_logs(truth_root)
    missing = sorted(set(label_logs) - set(truth_logs))
    if missing:
        raise AV2FormatError(truth_root, f"no ground truth for labelled logs {missing[:5]}")
    if not label_logs:
        raise AV2FormatError(labels_root, "no label logs found")
    unlabelled = sorted(set(truth_logs) - set(label_logs))
    if unlabelled:
        logger.warning(
            "%d of %d truth logs have no labels in %s (not evaluated): %s",
            len(unlabelled),
            len(truth_logs),
            labels_root,
            unlabelled[:10],
        )
    results = [
        evaluate_log(_read_labels(labels_root, lid), AV2Log.open(truth_root, lid), cfg) for lid in label_logs
    ]
    ious = np.concatenate([r.track_ious for r in results])
    static = np.concatenate([r.static for r in results])
    report = {
        "overall": summarize_tracks(ious),
        "static": summarize_tracks(ious[static]),
        "dynamic": summarize_tracks(ious[~static]),
        "detection_ap": detection_ap([f for r in results for f in r.ap_frames]),
        "n_false_positive_tracks": int(sum(r.num_false_positive_tracks for r in results)),
        "calibration": calibration_report(
            np.concatenate([r.box_scores for r in results]), np.concatenate([r.box_ious for r in results])
        ),
        "identity": pooled_identity([r.identity for r in results]),
        "n_logs": len(results),
        "coverage": {
            "n_truth_logs": len(truth_logs),
            "n_labelled_logs": len(label_logs),
            "unlabelled_truth_logs": unlabelled,
            "failed_logs": labelled.failed,  # the auto-labeller's failed snippets: log id -> error
        },
    }
    logger.info(
        "evaluated %d logs: %d tracks, mean IoU %.4f", len(results), len(ious), report["overall"]["mean_iou"]
    )
    return report


def pooled_identity(per_log: list[dict]) -> dict:
    """The logs' ``identity_summary`` pooled: switches summed, label tracks per vehicle over all."""
    n = sum(r["n_vehicles"] for r in per_log)
    fragments = sum(r["fragments_per_vehicle"] * r["n_vehicles"] for r in per_log if r["n_vehicles"])
    return {
        "id_switches": int(sum(r["id_switches"] for r in per_log)),
        "fragments_per_vehicle": fragments / n if n else float("nan"),
        "n_vehicles": n,
    }


def calibration_report(score: np.ndarray, iou: np.ndarray) -> dict:
    """How well the boxes' ``score`` predicts their IoU (module docstring)."""
    return {
        "n_boxes": int(len(score)),
        "ece": expected_calibration_error(score, iou),
        "bins": [{"mean_score": s, "mean_iou": i, "n_boxes": n} for s, i, n in calibration_bins(score, iou)],
        "review_for_95_at_0.7": review_cost(score, iou),
        "share_at_0.7": float((iou >= 0.7).mean()) if len(iou) else float("nan"),
    }


def format_report(report: dict, name: str = "labels") -> str:
    """A paper-style markdown table (Table 1 / supp. Table 2 columns) plus detection AP."""
    head = "\n".join(
        table_header(["", "split", "tracks", "mean IoU", *(f"RC@{a}" for a in RECALL_THRESHOLDS)])
    )
    rows = ""
    for split in ("overall", "static", "dynamic"):
        s = report[split]
        rc = [f"{100 * s[f'rc@{a}']:.2f}" for a in RECALL_THRESHOLDS]
        rows += table_row([name, split, s["n_tracks"], f"{100 * s['mean_iou']:.2f}", *rc]) + "\n"
    ap = report["detection_ap"]
    det = f"\nDetection AP (BEV IoU): @0.5 {100 * ap['ap@0.5']:.2f}, @0.7 {100 * ap['ap@0.7']:.2f}, @0.8 {100 * ap['ap@0.8']:.2f}, mean {100 * ap['mean_ap']:.2f}"
    text = head + "\n" + rows + det + f"; false-positive tracks: {report['n_false_positive_tracks']}\n"
    cal = report.get("calibration")
    if cal and cal["n_boxes"]:
        text += (
            f"Score vs IoU: expected calibration error {cal['ece']:.3f}; {cal['share_at_0.7']:.1%} of "
            f"{cal['n_boxes']} boxes at IoU >= 0.7, {cal['review_for_95_at_0.7']} to review "
            "(least confident first) for 95 %\n"
        )
    ident = report.get("identity")
    if ident and ident["n_vehicles"]:
        text += (
            f"Identity (label box on a vehicle at BEV IoU >= 0.3): {ident['n_vehicles']} vehicles, "
            f"{ident['fragments_per_vehicle']:.2f} label tracks each, {ident['id_switches']} ID switches\n"
        )
    cov = report.get("coverage")
    if cov and cov["unlabelled_truth_logs"]:
        shown = ", ".join(cov["unlabelled_truth_logs"][:5])
        text += f"Coverage: {cov['n_labelled_logs']} of {cov['n_truth_logs']} truth logs labelled; not evaluated: {shown}\n"
    return text
