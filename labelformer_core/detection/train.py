"""Detector training, framework-free: the loop, its schedule and checkpoints as plain state.

The Ray Train job (``workflows/train_detector.py``) supplies ``report``; the same loop runs in one
process in tests. Samples stream log by log (each log's sweeps read once per epoch), frames
shuffled within the log and logs shuffled per epoch.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
import torch

from labelformer_core.detection.augment import DetectorAugmentConfig, ObjectDatabase, augment_sample
from labelformer_core.detection.inputs import (
    SweepCache,
    Targets,
    detection_loss,
    in_roi,
    make_targets,
    multi_frame_points,
    roi_reach_m,
    vehicle_boxes,
)
from labelformer_core.detection.pointpillars import DetectorConfig, PointPillars, config_to_dict, crop_to_roi
from labelformer_core.io.av2 import AV2Log
from labelformer_core.training import OptimSettings, TrainingRun

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DetectorTrainConfig:
    epochs: int = 2
    max_steps: int = 0  # > 0: stop after this many optimizer steps
    time_budget_s: float = 0.0  # > 0: stop (and checkpoint) when the wall time is spent
    batch_size: int = 2
    lr: float = 2e-3
    weight_decay: float = 1e-2
    warmup_steps: int = 50
    frame_stride: int = 2  # train on every n-th frame of each log
    grad_clip: float = 10.0
    checkpoint_every_steps: int = 200
    seed: int = 0
    augment: DetectorAugmentConfig = field(default_factory=DetectorAugmentConfig)
    database_size: int = 4000  # ground-truth copy-paste: vehicles kept from the samples seen so far
    database_add_prob: float = 0.3  # the share of samples whose vehicles enter the database

    moved_keys: ClassVar[dict[str, str]] = {"flip_prob": "augment.flip_y_prob"}


@dataclass(frozen=True)
class TrainLog:
    """One training log: its sweeps from ``root``; its boxes from its own annotations, or from the
    same log id under ``labels_root`` (auto-labels: ``labelformer autolabel`` output)."""

    root: str
    log_id: str
    labels_root: str = ""


def iter_samples(
    logs: Sequence[TrainLog],
    det: DetectorConfig,
    cfg: DetectorTrainConfig,
    rng: np.random.Generator,
    database: ObjectDatabase | None = None,
) -> Iterator[tuple[torch.Tensor, Targets]]:
    """Augmented samples: multi-frame points (cropped to the region) and their targets. Vehicles of
    the samples seen so far feed ``database`` (copy-paste), up to ``cfg.database_size`` of them."""
    for i in rng.permutation(len(logs)):
        src = logs[i]
        log = AV2Log.open(src.root, src.log_id)
        cuboids = (
            AV2Log.open(src.labels_root, src.log_id).annotations() if src.labels_root else log.annotations()
        )
        cache = SweepCache(log)
        reach_m = roi_reach_m(det) + 2.0  # every point the rotated, translated region can hold
        frames = np.arange(0, len(log.lidar_timestamps_ns), cfg.frame_stride)
        for f in rng.permutation(frames):
            points = multi_frame_points(cache, int(f), det, radius_m=reach_m).numpy()
            boxes = vehicle_boxes(cuboids, int(log.lidar_timestamps_ns[f]), det, radius_m=reach_m)
            aug_points, aug_boxes = augment_sample(points, boxes, rng, cfg.augment, database)
            if database is not None and rng.uniform() < cfg.database_add_prob:
                database.add(points, boxes)
            yield crop_to_roi(aug_points, det), make_targets(in_roi(aug_boxes, det), det)


def train_detector(
    model: PointPillars,
    logs: Sequence[TrainLog],
    cfg: DetectorTrainConfig,
    report: Callable[[dict, dict | None], None],
    state: dict | None = None,
) -> dict:
    """Train ``model`` (``report`` and ``state`` as in ``labelformer_core.training.TrainingRun``)."""
    det = getattr(model, "module", model).cfg
    frames_per_epoch = sum(
        math.ceil(len(AV2Log.open(src.root, src.log_id).lidar_timestamps_ns) / cfg.frame_stride)
        for src in logs
    )
    settings = OptimSettings.of(cfg)
    total = cfg.max_steps or cfg.epochs * frames_per_epoch // cfg.batch_size
    run = TrainingRun(
        model,
        settings=settings,
        total_steps=total,
        report=report,
        model_config=config_to_dict(det),
        state=state,
    )
    database = (
        ObjectDatabase(cfg.augment.paste_min_points, cfg.database_size)
        if cfg.augment.paste_max_objects > 0
        else None
    )
    while run.epoch < cfg.epochs and not run.done:
        batch: list[tuple[torch.Tensor, Targets]] = []
        for sample in iter_samples(logs, det, cfg, np.random.default_rng([cfg.seed, run.epoch]), database):
            batch.append(sample)
            if len(batch) < cfg.batch_size:
                continue
            points = torch.cat([p for p, _ in batch])
            index = torch.cat([torch.full((len(p),), i, dtype=torch.long) for i, (p, _) in enumerate(batch)])
            heat, reg = model(points, index, len(batch))
            loss, parts = detection_loss(heat, reg, [t for _, t in batch])
            batch = []
            if run.optimize(loss, parts):
                break
        run.end_epoch()
    return run.finish()
