"""Detector training, framework-free: the loop, its schedule and checkpoints as plain state.

The Ray Train job (``workflows/train_detector.py``) supplies ``report``; the same loop runs in one
process in tests. Samples stream log by log (each log's sweeps read once per epoch), frames
shuffled within the log and logs shuffled per epoch.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from labelformer_core.detection.inputs import (
    SweepCache,
    Targets,
    detection_loss,
    make_targets,
    multi_frame_points,
    vehicle_boxes,
)
from labelformer_core.detection.pointpillars import DetectorConfig, PointPillars, config_to_dict, crop_to_roi
from labelformer_core.io.av2 import AV2Log
from labelformer_core.schedule import warmup_cosine_lr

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
    flip_prob: float = 0.5  # mirror y -> -y
    grad_clip: float = 10.0
    checkpoint_every_steps: int = 200
    seed: int = 0


def _flip(points: torch.Tensor, boxes: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
    p = points.clone()
    p[:, 1] = -p[:, 1]
    b = boxes.copy()
    b[:, 1] = -b[:, 1]
    b[:, 6] = -b[:, 6]
    return p, b


def iter_samples(
    roots_and_logs: Sequence[tuple[str, str]],
    det: DetectorConfig,
    cfg: DetectorTrainConfig,
    rng: np.random.Generator,
) -> Iterator[tuple[torch.Tensor, Targets]]:
    for i in rng.permutation(len(roots_and_logs)):
        root, log_id = roots_and_logs[i]
        log = AV2Log.open(root, log_id)
        cuboids = log.annotations()
        cache = SweepCache(log)
        frames = np.arange(0, len(log.lidar_timestamps_ns), cfg.frame_stride)
        for f in rng.permutation(frames):
            points = multi_frame_points(cache, int(f), det)
            boxes = vehicle_boxes(cuboids, int(log.lidar_timestamps_ns[f]), det)
            if rng.uniform() < cfg.flip_prob:
                points, boxes = _flip(points, boxes)
                points = crop_to_roi(points, det)  # the ROI need not be symmetric in y
            yield points, make_targets(boxes, det)


def lr_at(step: int, total: int, cfg: DetectorTrainConfig) -> float:
    return warmup_cosine_lr(step, total, cfg.lr, cfg.warmup_steps)


def train_detector(
    model: PointPillars,
    roots_and_logs: Sequence[tuple[str, str]],
    cfg: DetectorTrainConfig,
    report: Callable[[dict, dict | None], None],
    state: dict | None = None,
) -> dict:
    """Train ``model``; ``report(metrics, checkpoint_state_or_None)`` is called every 20 steps and
    with a checkpoint every ``checkpoint_every_steps`` and at the end. ``state`` resumes.
    ``model`` may be DDP-wrapped: forward goes through the wrapper, state through the module."""
    core = getattr(model, "module", model)
    det = core.cfg
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    step, epoch = 0, 0
    if state is not None:
        core.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        step, epoch = int(state["step"]), int(state["epoch"])
    frames_per_epoch = sum(
        math.ceil(len(AV2Log.open(r, lid).lidar_timestamps_ns) / cfg.frame_stride)
        for r, lid in roots_and_logs
    )
    total = cfg.max_steps or max(1, cfg.epochs * frames_per_epoch // cfg.batch_size)
    t0 = time.monotonic()
    model.train()

    def checkpoint() -> dict:
        return {
            "model": core.state_dict(),
            "optimizer": opt.state_dict(),
            "step": step,
            "epoch": epoch,
            "config": config_to_dict(det),
        }

    done = False
    last: dict = {"step": step, "epoch": epoch, "loss": float("nan")}
    while epoch < cfg.epochs and not done:
        rng = np.random.default_rng([cfg.seed, epoch])
        batch: list[tuple[torch.Tensor, Targets]] = []
        running = []
        for sample in iter_samples(roots_and_logs, det, cfg, rng):
            batch.append(sample)
            if len(batch) < cfg.batch_size:
                continue
            points = torch.cat([p for p, _ in batch])
            index = torch.cat([torch.full((len(p),), i, dtype=torch.long) for i, (p, _) in enumerate(batch)])
            for g in opt.param_groups:
                g["lr"] = lr_at(step, total, cfg)
            heat, reg = model(points, index, len(batch))
            loss, parts = detection_loss(heat, reg, [t for _, t in batch])
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            step += 1
            running.append(float(loss.detach()))
            batch = []
            out_of_time = cfg.time_budget_s > 0 and time.monotonic() - t0 > cfg.time_budget_s
            done = step >= total or out_of_time
            if step % 20 == 0 or done:
                last = {
                    "step": step,
                    "epoch": epoch,
                    "loss": float(np.mean(running)),
                    "lr": lr_at(step, total, cfg),
                    **parts,
                }
                running = []
                report(last, checkpoint() if (step % cfg.checkpoint_every_steps == 0 or done) else None)
            if done:
                break
        epoch += 1
    if not done:  # every epoch ran: the final checkpoint
        report({**last, "epoch": epoch}, checkpoint())
    return checkpoint()
