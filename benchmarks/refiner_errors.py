"""Where a refiner's remaining box error is: per-frame errors of the initial and the refined boxes
against the associated ground truth, in each ground-truth box's frame, on first-stage track rows.

    python benchmarks/refiner_errors.py out/fs/urban-val-default models/labelformer_urban.pt [more checkpoints]
        [--split] [--static-max-travel-m 2] [--threads 2]

``--split``: static and moving tracks apart (the tracker's static rule on the initial boxes);
``--static-max-travel-m 2``: one pose per refined static track, as ``labelformer autolabel`` refines
(the default 0: every frame its own refined pose).

Columns: along-heading and across-heading offset (m), length and width error (m), heading error
(deg, modulo 180: the metric's IoU does not see a flip). "mean" is signed (a bias), "mean abs" the mean
absolute error, "jitter" the within-track standard deviation averaged over tracks (frame-to-frame
noise a whole-track model should remove). Only frames where the ground truth exists count.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.refinement.refine import load_refiner, refine_or_keep
from labelformer_core.refinement.train import true_positive_tracks
from labelformer_core.tracking.smoothing import SmoothConfig, stays_put
from labelformer_core.tracks import TrackRow, list_track_logs, read_track_rows

COLUMNS = ("along m", "across m", "length m", "width m", "heading deg")


def box_errors(boxes: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(M, 7) boxes and ground truth (no NaN) -> (M, 5) errors in the ground truth's box frame."""
    c, s = np.cos(gt[:, 6]), np.sin(gt[:, 6])
    dx, dy = boxes[:, 0] - gt[:, 0], boxes[:, 1] - gt[:, 1]
    heading = wrap_angle(2 * (boxes[:, 6] - gt[:, 6])) / 2  # modulo pi
    return np.c_[
        c * dx + s * dy, -s * dx + c * dy, boxes[:, 3] - gt[:, 3], boxes[:, 4] - gt[:, 4], np.degrees(heading)
    ]


def print_errors(name: str, rows: list[TrackRow], boxes_of: list[TrackRow]) -> None:
    """Rows of the table for ``boxes_of`` (the same tracks as ``rows``, which hold the ground truth)."""
    per_track = []
    for row, out in zip(rows, boxes_of):
        ok = np.isfinite(row.gt_traj_boxes).all(axis=1)
        if ok.any():
            per_track.append(box_errors(out.traj_boxes[ok], row.gt_traj_boxes[ok]))
    frames = np.concatenate(per_track)
    jitter = np.mean([e.std(axis=0) for e in per_track], axis=0)
    for stat, values in (("mean", frames.mean(0)), ("mean abs", np.abs(frames).mean(0)), ("jitter", jitter)):
        print(f"| {name} | {stat} | " + " | ".join(f"{v:.3f}" for v in values) + " |")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("tracks_dir")
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--split", action="store_true", help="static and moving tracks apart")
    ap.add_argument("--static-max-travel-m", type=float, default=0.0, help="2: one pose per static track")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = true_positive_tracks(
        [r for lid in list_track_logs(args.tracks_dir) for r in read_track_rows(args.tracks_dir, lid)]
    )
    rule = SmoothConfig()
    static = np.array(
        [stays_put(r.traj_boxes[:, :2], rule.static_max_travel_m, rule.end_frames) for r in rows]
    )
    groups = [("static", static), ("moving", ~static)] if args.split else [("all", np.ones(len(rows), bool))]
    labels = [("init", rows)] + [
        (ck, refine_or_keep(load_refiner(ck), rows, static_max_travel_m=args.static_max_travel_m))
        for ck in args.checkpoints
    ]
    print(f"{len(rows)} true-positive tracks from {args.tracks_dir} ({static.sum()} static)")
    print("| boxes | statistic | " + " | ".join(COLUMNS) + " |")
    print("|---|---|" + "---|" * len(COLUMNS))
    for group, sel in groups:
        for name, boxes_of in labels:
            keep = np.flatnonzero(sel)
            label = name if group == "all" else f"{name}, {group} ({len(keep)})"
            print_errors(label, [rows[i] for i in keep], [boxes_of[i] for i in keep])


if __name__ == "__main__":
    main()
