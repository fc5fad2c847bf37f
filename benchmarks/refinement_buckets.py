"""Where refinement helps and where it harms: track mean IoU before and after, by track length and
points per frame (the paper's stated failure mode: short tracks with few points).

    python benchmarks/refinement_buckets.py INITIAL LABELS TRUTH [INITIAL LABELS TRUTH ...]

INITIAL / LABELS: the ``initial_output`` and ``output`` of one ``labelformer autolabel`` run (the same
tracks before and after refinement, by ``track_uuid``); TRUTH: the labelled logs. Each label track
associated with a vehicle (supp. C, on the refined boxes) falls in a bucket of its length (frames)
and of the median of its initial boxes' interior points; per bucket: tracks, mean S_k of the first
stage and of the refiner, and how many tracks refinement made worse.
"""

from __future__ import annotations

import argparse

import numpy as np

from labelformer_core.evaluation.metrics import track_iou
from labelformer_core.evaluation.tables import table_header, table_row
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.tracking.association import GroundTruthFrames, associate

LENGTHS = ((1, 10), (10, 30), (30, 80), (80, 10_000))  # frames, [lo, hi)
POINTS = ((0, 20), (20, 100), (100, 10**9))  # median interior points per frame, [lo, hi)


def track_pairs(
    initial_root: str, labels_root: str, truth_root: str
) -> list[tuple[int, float, float, float]]:
    """(frames, median interior points, S_k initial, S_k refined) per associated track."""
    out = []
    for log_id in list_logs(labels_root):
        gt = AV2Log.open(truth_root, log_id).annotations()
        keep = np.isin(gt.category, VEHICLE_CATEGORIES)
        truth = GroundTruthFrames(gt.timestamp_ns[keep], gt.track_uuid[keep].astype(str), gt.ego_boxes[keep])
        refined, initial = (
            AV2Log.open(labels_root, log_id).annotations(),
            AV2Log.open(initial_root, log_id).annotations(),
        )
        for uuid in np.unique(refined.track_uuid.astype(str)):
            r = np.flatnonzero(refined.track_uuid.astype(str) == uuid)
            i = np.flatnonzero(initial.track_uuid.astype(str) == uuid)
            ts = refined.timestamp_ns[r]
            if len(i) != len(r) or (initial.timestamp_ns[i] != ts).any():
                raise ValueError(f"{log_id}/{uuid}: the initial and refined tracks differ")
            matched = associate(ts, refined.ego_boxes[r], truth).gt_uuid
            if matched is None:
                continue
            gt_boxes = truth.trajectory(matched, ts)
            points = float(np.median(initial.num_interior_pts[i]))
            out.append(
                (
                    len(r),
                    points,
                    track_iou(initial.ego_boxes[i], gt_boxes),
                    track_iou(refined.ego_boxes[r], gt_boxes),
                )
            )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="INITIAL LABELS TRUTH, one triple per run")
    args = parser.parse_args()
    if len(args.runs) % 3:
        parser.error("give INITIAL LABELS TRUTH triples")
    for k in range(0, len(args.runs), 3):
        initial, labels, truth = args.runs[k : k + 3]
        pairs = np.asarray(track_pairs(initial, labels, truth), dtype=np.float64).reshape(-1, 4)
        print(f"\n{labels} (first stage {initial}) against {truth}: {len(pairs)} tracks")
        print(
            "\n".join(
                table_header(
                    [
                        "frames",
                        "points per frame",
                        "tracks",
                        "mean IoU first stage -> refined (%)",
                        "made worse",
                    ]
                )
            )
        )
        for lo, hi in LENGTHS:
            for plo, phi in POINTS:
                m = (pairs[:, 0] >= lo) & (pairs[:, 0] < hi) & (pairs[:, 1] >= plo) & (pairs[:, 1] < phi)
                if not m.any():
                    continue
                a, b = pairs[m, 2], pairs[m, 3]
                cells = [
                    f"{lo}-{hi - 1}" if hi < 10_000 else f">= {lo}",
                    f"{plo}-{phi - 1}" if phi < 10**9 else f">= {plo}",
                ]
                print(
                    table_row(
                        [
                            *cells,
                            int(m.sum()),
                            f"{100 * a.mean():.1f} -> {100 * b.mean():.1f}",
                            int((b < a).sum()),
                        ]
                    )
                )


if __name__ == "__main__":
    main()
