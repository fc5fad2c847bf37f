"""What each offline tracker pass does, on one detector's detections (detected once, tracked per row).

    python benchmarks/tracker_passes.py DATA [--detector models/detector_urban.pt] [--threads 2]
        [--score-bins]

DATA: labelled logs (e.g. ``labelformer simulate output=DATA preset=urban num_snippets=3 seed=700``,
the snippets the defaults were chosen on; or the replay of the AV2 sample, to check them). Rows,
cumulative: the online tracker alone (supp. B), + its tracks cut where the same tracker run
backwards disagrees, + fragments stitched, + nested tracks suppressed,
+ ``min_observed_frames``, + ``min_mean_score``, + boxes smoothed along each track (the default
``TrackerConfig``); last, the default without the backward check, and without cutting the
wandered ends of fragments before stitching (``tracker.stitch.max_trim_frames=0``). Columns, for the
label tracks associated with a ground-truth vehicle (supp. C, as ``labelformer evaluate``): their
number, mean IoU and RC@0.7; the false-positive tracks; the vehicles with a track (recall of
objects) and the label tracks per such vehicle (1.0: every object one whole track); identity as
``labelformer evaluate`` counts it (per sweep, label boxes paired with vehicles at BEV IoU >= 0.3):
ID switches and the label tracks that ever covered a vehicle, per covered vehicle; the detection
AP of the first-stage labels (``labelformer evaluate``'s, which counts the vehicles a filter loses);
the tracker's seconds per log. ``--score-bins`` adds, for the tracks before the score filter, the share associated
with a vehicle per bin of their mean detection score (where that share passes one half is the
threshold above which a track is more often a vehicle than not).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field, replace

import numpy as np
import torch

from labelformer_core.detection.infer import detect_log, load_detector
from labelformer_core.evaluation.evaluate import EvalConfig, evaluate_log, pooled_identity
from labelformer_core.evaluation.metrics import detection_ap, track_iou
from labelformer_core.evaluation.tables import table_header, table_row
from labelformer_core.first_stage import sweep_poses, tracks_to_cuboids
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.tracking.association import GroundTruthFrames, associate
from labelformer_core.tracking.offline import StitchConfig, mean_detection_score
from labelformer_core.tracking.smoothing import SmoothConfig
from labelformer_core.tracking.tracker import Track, TrackerConfig, track_objects

DEFAULT = TrackerConfig()
UNSMOOTHED = replace(DEFAULT, smooth=SmoothConfig(enabled=False))
UNSCORED = replace(UNSMOOTHED, min_mean_score=0.0)
ONLINE = replace(
    UNSCORED,
    backward_check=False,
    stitch=StitchConfig(max_gap_frames=0, max_overlap_frames=0, max_static_gap_frames=0),
    nested_overlap=0.0,
    min_observed_frames=1,
)
ROWS = {
    "online (supp. B)": ONLINE,
    "+ backward check": replace(ONLINE, backward_check=True),
    "+ stitched": replace(UNSCORED, nested_overlap=0.0, min_observed_frames=1),
    "+ nested suppressed": replace(UNSCORED, min_observed_frames=1),
    f"+ min_observed_frames {DEFAULT.min_observed_frames}": UNSCORED,
    f"+ min_mean_score {DEFAULT.min_mean_score}": UNSMOOTHED,
    "+ smoothed (default)": DEFAULT,
    "the default without the backward check": replace(DEFAULT, backward_check=False),
    "the default without cutting wandered ends": replace(
        DEFAULT, stitch=replace(DEFAULT.stitch, max_trim_frames=0)
    ),
}
SCORE_BIN = 0.025


def vehicle_truth(log: AV2Log) -> GroundTruthFrames:
    gt = log.annotations()
    keep = np.isin(gt.category, VEHICLE_CATEGORIES)
    return GroundTruthFrames(gt.timestamp_ns[keep], gt.track_uuid[keep].astype(str), gt.ego_boxes[keep])


def associated(log: AV2Log, tracks: list[Track]) -> list[tuple[str | None, float]]:
    """Per track: its ground-truth vehicle's ``log_id/uuid`` (None: a false positive) and S_k."""
    truth = vehicle_truth(log)
    labels = tracks_to_cuboids(tracks, sweep_poses(log))
    names = labels.track_uuid.astype(str)
    out = []
    for track in tracks:
        rows = np.flatnonzero(names == f"track-{track.track_id:05d}")
        ts, boxes = labels.timestamp_ns[rows], labels.ego_boxes[rows]
        matched = associate(ts, boxes, truth).gt_uuid
        iou = np.nan if matched is None else track_iou(boxes, truth.trajectory(matched, ts))
        out.append((None if matched is None else f"{log.log_id}/{matched}", iou))
    return out


@dataclass
class Scored:
    """One row's tracks over the logs so far."""

    uuids: list[str] = field(default_factory=list)  # the vehicle of each associated track
    ious: list[float] = field(default_factory=list)  # its S_k
    false_positives: int = 0
    seconds: float = 0.0  # in the tracker
    ap_frames: list = field(default_factory=list)  # (label boxes, scores, truth boxes) per sweep
    identity: list = field(default_factory=list)  # ``identity_summary`` per log

    def add(self, log: AV2Log, frames: list, cfg: TrackerConfig) -> None:
        start = time.perf_counter()
        tracks = track_objects(frames, cfg)
        self.seconds += time.perf_counter() - start
        for uuid, iou in associated(log, tracks):
            if uuid is None:
                self.false_positives += 1
            else:
                self.uuids.append(uuid)
                self.ious.append(iou)
        labels = tracks_to_cuboids(tracks, sweep_poses(log))
        result = evaluate_log(labels, log, EvalConfig())
        self.ap_frames += result.ap_frames
        self.identity.append(result.identity)

    def identity_cells(self) -> list[str]:
        """ID switches and label tracks per covered vehicle, over the logs (``labelformer evaluate``'s)."""
        pooled = pooled_identity(self.identity)
        return [str(pooled["id_switches"]), f"{pooled['fragments_per_vehicle']:.2f}"]


def print_score_bins(logs: list[AV2Log], detections: list[list]) -> None:
    """Tracks before the score filter, by mean detection score: how many, and the share that are
    vehicles."""
    scores, is_vehicle = [], []
    for log, frames in zip(logs, detections):
        tracks = track_objects(frames, UNSCORED)
        scores += [mean_detection_score(t) for t in tracks]
        is_vehicle += [u is not None for u, _ in associated(log, tracks)]
    s, v = np.asarray(scores), np.asarray(is_vehicle, dtype=bool)
    print("\n".join(table_header(["mean detection score", "tracks", "share with a vehicle"])))
    for lo in np.arange(np.floor(s.min() / SCORE_BIN) * SCORE_BIN, s.max(), SCORE_BIN):
        k = (s >= lo) & (s < lo + SCORE_BIN)
        if k.any():
            print(table_row([f"[{lo:.3f}, {lo + SCORE_BIN:.3f})", int(k.sum()), f"{v[k].mean():.2f}"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("data")
    parser.add_argument("--detector", default="models/detector_urban.pt")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--score-bins", action="store_true", help="the share of vehicles by track score")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load_detector(args.detector)
    start = time.perf_counter()
    logs = [AV2Log.open(args.data, log_id) for log_id in list_logs(args.data)]
    detections = [detect_log(model, log) for log in logs]
    print(
        f"{args.detector} on {len(logs)} logs of {args.data}: detected in {time.perf_counter() - start:.0f} s"
    )
    columns = ["tracker", "tracks", "mean IoU (%)", "RC@0.7 (%)", "false-positive tracks", "vehicles tracked"]
    columns += ["tracks per vehicle", "ID switches", "label tracks per covered vehicle"]
    columns += ["labels AP@0.5 / AP@0.7 (%)", "tracker s per log"]
    print("\n".join(table_header(columns)))
    for name, cfg in ROWS.items():
        row = Scored()
        for log, frames in zip(logs, detections):
            row.add(log, frames, cfg)
        s = np.asarray(row.ious)
        vehicles = len(set(row.uuids))
        ap = detection_ap(row.ap_frames, thresholds=(0.5, 0.7))
        cells = [len(s), f"{100 * s.mean():.1f}", f"{100 * (s >= 0.7).mean():.1f}", row.false_positives]
        cells += [
            vehicles,
            f"{len(s) / max(vehicles, 1):.2f}",
            *row.identity_cells(),
            f"{100 * ap['ap@0.5']:.1f} / {100 * ap['ap@0.7']:.1f}",
        ]
        print(table_row([name, *cells, f"{row.seconds / len(logs):.2f}"]), flush=True)
    if args.score_bins:
        print_score_bins(logs, detections)


if __name__ == "__main__":
    main()
