"""Where a first stage's track mean IoU goes: per detection and per track, against the ground truth.

    python benchmarks/first_stage_errors.py LABELS TRUTH [--frame-step 3] [--min-points 20]
        [--against OTHER_LABELS]

LABELS: auto-labels (``labelformer first-stage`` or ``benchmarks/generalization.py``'s
``<work>/<column>-labels``); TRUTH: the labelled logs they were made from. Prints
- per detection (every ``--frame-step``-th sweep; ground-truth vehicles with >= ``--min-points``
  points, each label box matched to its best BEV-IoU vehicle at >= 0.3): the heading axis error
  percentiles (deg, modulo 180: BEV IoU does not see a flip) and the median BEV IoU;
- per label track associated with a vehicle (supp. C, as ``labelformer evaluate``): the number of
  tracks and their mean IoU by track length (every track weighs the same in the mean), the label
  tracks per tracked vehicle (an object cut into fragments counts each), and the tracks on a wrong
  axis (their median heading axis error over 20 deg: a parked car at an angle to the road given the
  road's axis), parked (the truth static) and moving apart, with what they cost the mean IoU;
- with ``--against`` (another first stage's labels of the same logs): both first stages' mean IoU
  over the label tracks of only the vehicles both track, so a first stage that also tracks hard
  vehicles the other misses is compared on equal terms.
"""

from __future__ import annotations

import argparse

import numpy as np

from labelformer_core.evaluation.metrics import is_static, track_iou
from labelformer_core.geometry.iou import bev_iou_matrix
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.tracking.association import GroundTruthFrames, associate
from labelformer_core.tracks import city_ground_truth

BEV = [0, 1, 3, 4, 6]
WRONG_AXIS_DEG = 20.0  # a track's median heading axis error beyond this: the wrong axis, not noise
LENGTH_BINS = ((1, 5), (6, 20), (21, 50), (51, 100), (101, 10**6))


def axis_error_deg(yaw_rad: np.ndarray, true_yaw_rad: np.ndarray) -> np.ndarray:
    """Heading axis errors in degrees, in [0, 90] (modulo 180 deg: BEV IoU does not see a flip)."""
    d = np.asarray(yaw_rad) - np.asarray(true_yaw_rad)
    return np.degrees(np.abs((d + np.pi / 2) % np.pi - np.pi / 2))


def detection_errors(labels: AV2Log, truth: AV2Log, frame_step: int, min_points: int) -> tuple[list, list]:
    """(heading axis errors in deg, best BEV IoUs) of the matched label boxes."""
    lab, gt = labels.annotations(), truth.annotations()
    errors, ious = [], []
    for ts in np.unique(lab.timestamp_ns)[::frame_step]:
        boxes = lab.at(int(ts)).ego_boxes
        at = gt.at(int(ts))
        vehicles = at.ego_boxes[
            np.isin(at.category, VEHICLE_CATEGORIES) & (at.num_interior_pts >= min_points)
        ]
        if not len(boxes) or not len(vehicles):
            continue
        iou = bev_iou_matrix(boxes[:, BEV], vehicles[:, BEV])
        best, matched = iou.argmax(axis=1), iou.max(axis=1) >= 0.3
        errors += list(axis_error_deg(boxes[matched, 6], vehicles[best[matched], 6]))
        ious += list(iou.max(axis=1)[matched])
    return errors, ious


def track_scores(labels: AV2Log, truth: AV2Log) -> list[tuple[str, int, float, float, bool]]:
    """(ground-truth uuid, frames, S_k, median heading axis error in deg, whether the truth is static)
    of every label track associated with a ground-truth vehicle."""
    gt = truth.annotations()
    keep = np.isin(gt.category, VEHICLE_CATEGORIES)
    frames = GroundTruthFrames(gt.timestamp_ns[keep], gt.track_uuid[keep].astype(str), gt.ego_boxes[keep])
    city_truth = city_ground_truth(truth, VEHICLE_CATEGORIES)
    lab = labels.annotations()
    uuids = lab.track_uuid.astype(str)
    out = []
    for u in np.unique(uuids):
        rows = np.flatnonzero(uuids == u)
        ts, boxes = lab.timestamp_ns[rows], lab.ego_boxes[rows]
        matched = associate(ts, boxes, frames).gt_uuid
        if matched is not None:
            gt_boxes = frames.trajectory(matched, ts)  # (M, 7), NaN where the truth is absent
            ok = np.isfinite(gt_boxes).all(axis=1)
            axis = float(np.median(axis_error_deg(boxes[ok, 6], gt_boxes[ok, 6]))) if ok.any() else np.nan
            static = is_static(city_truth.trajectory(matched, ts))
            out.append((f"{labels.log_id}/{matched}", len(rows), track_iou(boxes, gt_boxes), axis, static))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("labels")
    parser.add_argument("truth")
    parser.add_argument("--frame-step", type=int, default=3)
    parser.add_argument("--min-points", type=int, default=20)
    parser.add_argument("--against", help="another first stage's labels: compare on the vehicles both track")
    args = parser.parse_args()
    errors, ious, tracks = [], [], []
    for log_id in list_logs(args.labels):
        labels, truth = AV2Log.open(args.labels, log_id), AV2Log.open(args.truth, log_id)
        e, i = detection_errors(labels, truth, args.frame_step, args.min_points)
        errors, ious, tracks = errors + e, ious + i, tracks + track_scores(labels, truth)
    e = np.asarray(errors)
    pct = ", ".join(
        f"{q}th {v:.1f}" for q, v in zip((25, 50, 75, 90, 95), np.percentile(e, [25, 50, 75, 90, 95]))
    )
    print(
        f"per detection ({len(e)} matched): heading axis error deg {pct}; > 20 deg {100 * (e > 20).mean():.1f} %"
    )
    print(f"  median BEV IoU {np.median(ious):.3f}")
    n = np.array([t[1] for t in tracks])
    s = np.array([t[2] for t in tracks])
    _, per_vehicle = np.unique([t[0] for t in tracks], return_counts=True)
    print(f"per track ({len(s)} associated): mean IoU {100 * s.mean():.1f}")
    print(
        f"  {len(per_vehicle)} vehicles tracked, {per_vehicle.mean():.2f} label tracks per vehicle, "
        f"{(per_vehicle > 1).mean():.2f} of them in more than one"
    )
    print("| frames | tracks | mean IoU (%) | share of the tracks |\n|---|---|---|---|")
    for lo, hi in LENGTH_BINS:
        m = (n >= lo) & (n <= hi)
        if m.any():
            print(
                f"| {lo}-{hi if hi < 10**6 else ''} | {m.sum()} | {100 * s[m].mean():.1f} | {m.sum() / len(s):.2f} |"
            )
    axis = np.array([t[3] for t in tracks])
    static = np.array([t[4] for t in tracks])
    wrong = axis > WRONG_AXIS_DEG
    for name, m in (("parked", static), ("moving", ~static)):
        w = wrong & m
        mean = f", their mean IoU {100 * s[w].mean():.1f}" if w.any() else ""
        print(
            f"  {name}: {w.sum()} of {m.sum()} tracks on a wrong axis (median error > {WRONG_AXIS_DEG:.0f} deg){mean}"
        )
    if wrong.any():
        print(
            f"  the wrong-axis tracks at the others' mean IoU ({100 * s[~wrong].mean():.1f}) would lift the "
            f"mean by {100 * (s[~wrong].mean() - s[wrong]).sum() / len(s):.2f}"
        )
    if args.against:
        compare_on_common_vehicles(tracks, args.against, args.truth)


def compare_on_common_vehicles(tracks: list, other_labels: str, truth: str) -> None:
    """Both first stages' mean IoU over the label tracks of the vehicles both track."""
    other = []
    for log_id in list_logs(other_labels):
        other += track_scores(AV2Log.open(other_labels, log_id), AV2Log.open(truth, log_id))
    common = {t[0] for t in tracks} & {t[0] for t in other}
    print(
        f"on the {len(common)} vehicles both track (of {len({t[0] for t in tracks})} / {len({t[0] for t in other})}):"
    )
    for name, rows in (("these labels", tracks), (other_labels, other)):
        s = np.array([t[2] for t in rows if t[0] in common])
        print(f"  {name}: {len(s)} label tracks, mean IoU {100 * s.mean():.1f}")


if __name__ == "__main__":
    main()
