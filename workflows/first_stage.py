"""``labelformer first-stage``: detect + track every log of a folder (one Ray Data row per log) and
write the initial auto-labels (no refinement; each box with its interior point count, the same labels
as ``labelformer autolabel``'s ``initial_output``), the input of ``labelformer evaluate``.

With ``track_rows: true`` each log also gets ``track_rows.feather``: the per-object track rows
(trajectory-frame boxes and cropped points), associated with ground truth where the log is
labelled: the refiner's training set, and the input of ``labelformer refine``.

The detector is loaded once per actor; each actor streams its log's sweeps.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from labelformer_core.detection.infer import DetectorChoice
from labelformer_core.detection.inputs import SweepCache
from labelformer_core.first_stage import (
    first_stage_tracks,
    sweep_poses,
    track_rows_to_cuboids,
    write_auto_labels,
)
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.labelled_dataset import check_output_location
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.tracking.tracker import TrackerConfig
from labelformer_core.tracks import build_track_rows, city_ground_truth, write_track_rows
from workflows.ray_env import RayConfig, StageResources, map_rows_with_actors

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FirstStageConfig:
    """Detect and track AV2-layout logs; write initial auto-labels."""

    input: str = ""
    output: str = ""
    domain: Literal["urban", "highway"] = "urban"  # picks the shipped detector_<domain>.pt
    detector: DetectorChoice = field(default_factory=DetectorChoice)
    detect: StageResources = field(default_factory=lambda: StageResources(num_actors=2))
    track_rows: bool = False  # also write <output>/<log_id>/track_rows.feather
    associate: bool = True  # track rows of labelled logs carry their associated ground truth
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    ray: RayConfig = field(default_factory=RayConfig)


class DetectAndTrack:
    """Ray Data UDF: the detector is loaded once; one core call per log."""

    def __init__(self, cfg: FirstStageConfig) -> None:
        torch.set_num_threads(cfg.detect.threads_per_actor)
        self.cfg = cfg
        self.model = cfg.detector.load(cfg.domain)

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        n_tracks, n_boxes = [], []
        for log_id in batch["log_id"]:
            log = AV2Log.open(self.cfg.input, str(log_id))
            cache = SweepCache(log)
            tracks = first_stage_tracks(self.model, log, self.cfg.tracker, cache)
            labelled = self.cfg.track_rows and self.cfg.associate and log.has_annotations
            truth = city_ground_truth(log, VEHICLE_CATEGORIES) if labelled else None
            rows = build_track_rows(log, tracks, SweepCache(log), truth)  # the boxes' points
            cuboids = track_rows_to_cuboids(rows, log.poses, "none")  # as autolabel's initial_output
            write_auto_labels(self.cfg.output, log.log_id, sweep_poses(log), cuboids)
            if self.cfg.track_rows:
                write_track_rows(self.cfg.output, log.log_id, rows)
            n_tracks.append(len(tracks))
            n_boxes.append(len(cuboids))
        return {"log_id": batch["log_id"], "n_tracks": np.asarray(n_tracks), "n_boxes": np.asarray(n_boxes)}


def run_first_stage(cfg: FirstStageConfig) -> list[dict]:
    logs = list_logs(cfg.input)
    if not logs:
        raise ValueError(f"no AV2 logs in {cfg.input}")
    check_output_location(cfg.output, cfg.input, logs)  # it writes logs of the same ids
    cfg.detector.load(cfg.domain)  # fail here, clearly, rather than in every actor
    rows = map_rows_with_actors(
        [{"log_id": lid} for lid in logs], DetectAndTrack, {"cfg": cfg}, cfg.ray, cfg.detect
    )
    logger.info("first stage: %d logs, %d tracks", len(rows), sum(int(r["n_tracks"]) for r in rows))
    return rows
