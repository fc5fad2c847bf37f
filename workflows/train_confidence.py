"""``labelformer train-confidence "train_data=[DIR,...]" output=models/labelformer_urban_confidence.json``:
fit the per-box confidence (``refinement/confidence.py``) of one detector + tracker + refiner.

Per labelled log of ``train_data``, in this process, one after the other: the first stage
(as ``labelformer autolabel`` runs it), the refiner, each box's features and
its best BEV IoU with a ground-truth vehicle at its timestamp; then one fit over all boxes, written
as JSON with what made it (the checkpoints' digests, the logs, the tracker, the in-sample error).
Fit it on labelled logs the validation does not hold: the boxes of the logs it is measured on
would make its calibration look better than it is.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import torch

from labelformer_core.autolabel import detect_and_group
from labelformer_core.config import to_dict
from labelformer_core.detection.infer import DetectorChoice
from labelformer_core.evaluation.metrics import best_ious, expected_calibration_error
from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.provenance import code_version, file_digest
from labelformer_core.refinement.confidence import FEATURES, box_features, fit_confidence, save_confidence
from labelformer_core.refinement.refine import RefinerChoice, refine_or_keep
from labelformer_core.tracking.association import GroundTruthFrames
from labelformer_core.tracking.tracker import TrackerConfig
from labelformer_core.tracks import TrackRow, city_ground_truth

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrainConfidenceConfig:
    train_data: tuple[str, ...] = ()  # folders of labelled logs
    output: str = ""  # the model's JSON
    domain: str = "urban"
    detector: DetectorChoice = field(default_factory=DetectorChoice)
    refiner: RefinerChoice = field(default_factory=RefinerChoice)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    threads: int = 2


@dataclass(frozen=True)
class BoxSamples:
    """Every box of some logs: its features and its best IoU with the truth."""

    features: np.ndarray  # (N, F)
    iou: np.ndarray  # (N,)
    tracker_score: np.ndarray  # (N,) the score the box would carry without a confidence model
    detector_score: np.ndarray  # (N,) the score of the detection the box came from (0: coasted)


def row_ious(row: TrackRow, truth_city: GroundTruthFrames) -> np.ndarray:
    """(M,) each frame's box (city frame) against the vehicles at its timestamp: the best BEV IoU."""
    city = transform_boxes(SE3.from_matrix(row.city_SE3_traj), row.traj_boxes)  # (M, 7)
    return np.array(
        [
            best_ious(b[None], truth_city.boxes[truth_city.at(int(t))])[0]
            for t, b in zip(row.timestamps_ns, city)
        ]
    )


def log_samples(detector, refiner, log: AV2Log, tracker: TrackerConfig, choice: RefinerChoice) -> BoxSamples:
    """The first stage and the refiner (with ``choice``'s gates, as autolabel runs it) on one
    labelled log -> its boxes' samples."""
    rows = detect_and_group(detector, log, tracker)
    refined = refine_or_keep(
        refiner,
        rows,
        min_track_frames=choice.min_track_frames,
        static_max_travel_m=choice.static_max_travel_m,
        mirror_average=choice.mirror_average,
    )
    truth = city_ground_truth(log, VEHICLE_CATEGORIES)
    if not rows:
        return BoxSamples(np.zeros((0, len(FEATURES))), np.zeros(0), np.zeros(0), np.zeros(0))
    return BoxSamples(
        np.concatenate([box_features(a, r) for a, r in zip(rows, refined)]),
        np.concatenate([row_ious(r, truth) for r in refined]),
        np.concatenate([a.scores for a in rows]),
        np.concatenate([a.detection_scores for a in rows]),
    )


def collect_samples(cfg: TrainConfidenceConfig, roots: tuple[str, ...]) -> tuple[BoxSamples, list[str]]:
    """The samples of every log under ``roots`` (progress logged per log), and the logs' ids."""
    torch.set_num_threads(cfg.threads)
    detector = cfg.detector.load(cfg.domain)
    refiner = cfg.refiner.load(cfg.domain)
    logs = [(root, log_id) for root in roots for log_id in list_logs(root)]
    if not logs:
        raise ValueError(f"no labelled logs in {list(roots)}")
    parts, start = [], time.perf_counter()
    for k, (root, log_id) in enumerate(logs):
        parts.append(log_samples(detector, refiner, AV2Log.open(root, log_id), cfg.tracker, cfg.refiner))
        logger.info(
            "confidence samples: log %d / %d (%s), %d boxes, %.0f s",
            k + 1,
            len(logs),
            log_id,
            len(parts[-1].iou),
            time.perf_counter() - start,
        )
    samples = BoxSamples(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(BoxSamples)))
    return samples, [f"{root}/{log_id}" for root, log_id in logs]


def run_train_confidence(cfg: TrainConfidenceConfig) -> dict:
    if not cfg.train_data or not cfg.output:
        raise ValueError(
            "train-confidence needs train_data=[<folder of labelled logs>, ...] and output=<file.json>"
        )
    samples, logs = collect_samples(cfg, cfg.train_data)
    model = fit_confidence(samples.features, samples.iou)
    ece = expected_calibration_error(model.predict(samples.features), samples.iou)
    provenance = {
        "command": "labelformer train-confidence",
        "config": to_dict(cfg),
        "detector": file_digest(cfg.detector.path(cfg.domain)),
        "refiner": None if cfg.refiner.method == "none" else file_digest(cfg.refiner.path(cfg.domain)),
        "logs": logs,
        "n_boxes": int(len(samples.iou)),
        "in_sample_ece": ece,
        "code_version": code_version(),
    }
    Path(cfg.output).parent.mkdir(parents=True, exist_ok=True)
    save_confidence(model, cfg.output, provenance)
    logger.info(
        "confidence model of %d boxes written to %s (in-sample ECE %.3f)", len(samples.iou), cfg.output, ece
    )
    return provenance
