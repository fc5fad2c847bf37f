"""LabelFormer training, framework-free (paper §3.3, supp. A): the loop, its schedule and checkpoints.

The Ray Train job (``workflows/train_refiner.py``) supplies ``report``; the same loop runs in one
process in tests. The training set is first-stage tracks of labelled logs associated with ground
truth (false positives, ``gt_uuid == ''``, are excluded, as supp. C says). Each epoch visits every
track once in a random order, in batches of tracks of similar length (little padding).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from labelformer_core.geometry.iou import bev_iou_pairs_torch
from labelformer_core.refinement.augment import AugmentConfig, augment
from labelformer_core.refinement.batch import collate
from labelformer_core.refinement.labelformer import LabelFormer, refinement_loss
from labelformer_core.refinement.methods import model_config_dict
from labelformer_core.tracks import TrackRow
from labelformer_core.training import OptimSettings, TrainingRun

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RefinerTrainConfig:
    epochs: int = 50
    max_steps: int = 0  # > 0: stop after this many optimizer steps
    time_budget_s: float = 0.0  # > 0: stop (and checkpoint) when the wall time is spent
    batch_size: int = 8  # tracks per step
    lr: float = 5e-5  # AdamW, paper supp. A
    weight_decay: float = 1e-5
    warmup_steps: int = 100
    grad_clip: float = 5.0
    reg_weight: float = 0.1  # lambda of the x, y, l, w smooth-L1 terms
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    checkpoint_every_steps: int = 200
    seed: int = 0


def true_positive_tracks(rows: Sequence[TrackRow]) -> list[TrackRow]:
    """The tracks associated with ground truth; the rest are first-stage false positives."""
    return [r for r in rows if r.gt_uuid and np.isfinite(r.gt_traj_boxes).all(axis=1).any()]


def length_batches(lengths: np.ndarray, batch_size: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Indices in batches of similar length: shuffle, sort within chunks of 8 batches, shuffle the batches."""
    order = rng.permutation(len(lengths))
    chunk = batch_size * 8
    batches = []
    for s in range(0, len(order), chunk):
        part = order[s : s + chunk]
        part = part[np.argsort(lengths[part], kind="stable")]
        batches += [part[i : i + batch_size] for i in range(0, len(part), batch_size)]
    return [batches[i] for i in rng.permutation(len(batches))]


def train_refiner(
    model: LabelFormer,
    rows: Sequence[TrackRow],
    cfg: RefinerTrainConfig,
    report: Callable[[dict, dict | None], None],
    state: dict | None = None,
) -> dict:
    """Train ``model`` on associated track rows (``report`` and ``state`` as in ``TrainingRun``)."""
    rows = true_positive_tracks(rows)
    if not rows:
        raise ValueError("no track associated with ground truth: nothing to train the refiner on")
    lengths = np.array([len(r.timestamps_ns) for r in rows])
    steps_per_epoch = int(np.ceil(len(rows) / cfg.batch_size))
    total = cfg.max_steps or cfg.epochs * steps_per_epoch
    logger.info(
        "refiner training: %d tracks, %d steps per epoch, %d steps", len(rows), steps_per_epoch, total
    )
    settings = OptimSettings.of(cfg)
    run = TrainingRun(model, settings, total, report, model_config_dict(model), state)
    while run.epoch < cfg.epochs and not run.done:
        rng = np.random.default_rng([cfg.seed, run.epoch])
        for idx in length_batches(lengths, cfg.batch_size, rng):
            tracks = [augment(rows[i], rng, cfg.augment) for i in idx]
            batch = collate(
                [t.boxes for t in tracks], [t.points for t in tracks], [t.gt_boxes for t in tracks]
            )
            out = model(batch)
            loss = refinement_loss(out, batch.gt_boxes, batch.mask, cfg.reg_weight)
            if run.optimize(loss, {"train_iou": _batch_iou(out.boxes.detach(), batch.gt_boxes, batch.mask)}):
                break
        run.end_epoch()
    return run.finish()


def _batch_iou(boxes: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> float:
    """Mean rotated BEV IoU of the refined boxes over the frames with ground truth (for progress only)."""
    valid = mask & torch.isfinite(gt).all(dim=-1)
    if not bool(valid.any()):
        return float("nan")
    cols = [0, 1, 3, 4, 6]
    return float(bev_iou_pairs_torch(boxes[valid][:, cols].double(), gt[valid][:, cols].double()).mean())
