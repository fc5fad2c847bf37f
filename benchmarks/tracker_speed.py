"""Tracker speed: seconds of ``track_objects`` (online tracker + offline passes, the default
``TrackerConfig``) per log, on detections made once and cached, and a digest of the tracks it made.

    python benchmarks/tracker_speed.py LOG_DIR [LOG_DIR ...] [--detector models/detector_urban.pt]
        [--cache out/bench/tracker_dets]

Each LOG_DIR is one AV2 log folder (``DATA/<log_id>``). The detections (the first stage's: the
detector over every sweep, then the map's region of interest where the log has a map) are cached
as ``<cache>/<log_id>.pkl``, so a second checkout of the code, run with the same ``--cache``,
times its own tracker on the very same input: equal digests mean the same tracks, box for box.
One thread, as each actor of ``labelformer autolabel`` runs.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import pickle
import time
from pathlib import Path

import numpy as np
import torch

from labelformer_core.detection.infer import detect_log, load_detector
from labelformer_core.first_stage import in_map_roi
from labelformer_core.io import AV2Log
from labelformer_core.tracking.tracker import TrackerConfig, track_objects


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("logs", nargs="+", help="AV2 log folders")
    ap.add_argument("--detector", default="models/detector_urban.pt")
    ap.add_argument("--cache", default="out/bench/tracker_dets")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(1)
    cfg, detector = TrackerConfig(), None
    Path(args.cache).mkdir(parents=True, exist_ok=True)
    digest, total = hashlib.sha256(), 0.0
    for folder in args.logs:
        root, log_id = str(Path(folder).parent), Path(folder).name
        log = AV2Log.open(root, log_id)
        cached = Path(args.cache) / f"{log_id}.pkl"
        if not cached.exists():
            detector = detector or load_detector(args.detector)
            frames = in_map_roi(detect_log(detector, log), log, cfg.map_roi_m, cfg.map_roi_keep_unmapped)
            cached.write_bytes(pickle.dumps(frames))
        frames = pickle.loads(cached.read_bytes())
        t0 = time.perf_counter()
        tracks = track_objects(frames, cfg)
        seconds = time.perf_counter() - t0
        total += seconds
        for t in tracks:
            digest.update(str(t.track_id).encode())
            for a in (t.frame_index, t.city_boxes, t.observed, t.track_scores, t.detection_scores):
                digest.update(np.ascontiguousarray(a).tobytes())
        print(f"{log_id}: {len(tracks)} tracks, {seconds:.2f} s")
    print(
        f"{len(args.logs)} logs: tracker {total:.2f} s in all, {total / len(args.logs):.2f} s a log; "
        f"tracks digest {digest.hexdigest()[:16]}"
    )


if __name__ == "__main__":
    main()
