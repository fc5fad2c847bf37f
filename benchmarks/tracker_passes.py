"""What each offline tracker pass does, on one detector's detections (detected once, tracked per row).

    python benchmarks/tracker_passes.py DATA [--detector models/detector_urban_aug.pt] [--threads 2]

DATA: labelled logs (e.g. ``labelformer simulate output=DATA preset=urban num_snippets=3 seed=700``,
the snippets the defaults were chosen on; or the replay of the AV2 sample, to check them). Rows,
cumulative: the online tracker alone (supp. B), + fragments stitched, + nested tracks suppressed,
+ ``min_observed_frames`` (the default ``TrackerConfig``). Columns, for the label tracks associated
with a ground-truth vehicle (supp. C, as ``labelformer evaluate``): their number, mean IoU and
RC@0.7; the false-positive tracks; the vehicles with a track (recall of objects) and the label tracks
per such vehicle (1.0: every object one whole track); the tracker's seconds per log.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
import torch

from labelformer_core.detection.infer import detect_log, load_detector
from labelformer_core.evaluation.metrics import track_iou
from labelformer_core.evaluation.tables import table_header, table_row
from labelformer_core.first_stage import sweep_poses, tracks_to_cuboids
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.tracking.association import GroundTruthFrames, associate
from labelformer_core.tracking.offline import StitchConfig
from labelformer_core.tracking.tracker import TrackerConfig, track_objects

DEFAULT = TrackerConfig()
ROWS = {
    "online (supp. B)": replace(
        DEFAULT,
        stitch=StitchConfig(max_gap_frames=0, max_overlap_frames=0),
        nested_overlap=0.0,
        min_observed_frames=1,
    ),
    "+ stitched": replace(DEFAULT, nested_overlap=0.0, min_observed_frames=1),
    "+ nested suppressed": replace(DEFAULT, min_observed_frames=1),
    f"+ min_observed_frames {DEFAULT.min_observed_frames} (default)": DEFAULT,
}


def score_tracks(log: AV2Log, frames: list, cfg: TrackerConfig) -> tuple[list[str], list[float], int, float]:
    """(ground-truth uuid, S_k) of each associated label track, the false-positive tracks, and the
    seconds the tracker took."""
    gt = log.annotations()
    keep = np.isin(gt.category, VEHICLE_CATEGORIES)
    truth = GroundTruthFrames(gt.timestamp_ns[keep], gt.track_uuid[keep].astype(str), gt.ego_boxes[keep])
    start = time.perf_counter()
    tracks = track_objects(frames, cfg)
    seconds = time.perf_counter() - start
    labels = tracks_to_cuboids(tracks, sweep_poses(log))
    uuids, ious, false_positives = [], [], 0
    names = labels.track_uuid.astype(str)
    for name in np.unique(names):
        rows = np.flatnonzero(names == name)
        ts, boxes = labels.timestamp_ns[rows], labels.ego_boxes[rows]
        matched = associate(ts, boxes, truth).gt_uuid
        if matched is None:
            false_positives += 1
            continue
        uuids.append(f"{log.log_id}/{matched}")
        ious.append(track_iou(boxes, truth.trajectory(matched, ts)))
    return uuids, ious, false_positives, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data")
    parser.add_argument("--detector", default="models/detector_urban_aug.pt")
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load_detector(args.detector)
    start = time.perf_counter()
    logs = [AV2Log.open(args.data, log_id) for log_id in list_logs(args.data)]
    detections = [detect_log(model, log) for log in logs]
    print(
        f"{args.detector} on {len(logs)} logs of {args.data}: detected in {time.perf_counter() - start:.0f} s"
    )
    columns = ["tracker", "tracks", "mean IoU (%)", "RC@0.7 (%)", "false-positive tracks"]
    print("\n".join(table_header([*columns, "vehicles tracked", "tracks per vehicle", "tracker s per log"])))
    for name, cfg in ROWS.items():
        uuids, ious, fps, seconds = [], [], 0, 0.0
        for log, frames in zip(logs, detections):
            u, s, f, t = score_tracks(log, frames, cfg)
            uuids, ious, fps, seconds = uuids + u, ious + s, fps + f, seconds + t
        s = np.asarray(ious)
        vehicles = len(set(uuids))
        cells = [len(s), f"{100 * s.mean():.1f}", f"{100 * (s >= 0.7).mean():.1f}", fps, vehicles]
        per_log = f"{seconds / len(logs):.2f}"
        print(table_row([name, *cells, f"{len(s) / max(vehicles, 1):.2f}", per_log]), flush=True)


if __name__ == "__main__":
    main()
