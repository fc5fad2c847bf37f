"""Refiner training, framework-free (paper §3.3, supp. A): the loop, its stages, schedule and checkpoints.

The Ray Train job (``workflows/train_refiner.py``) supplies ``report``; the same loop runs in one
process in tests. The training set is first-stage tracks of labelled logs associated with ground
truth (false positives, ``gt_uuid == ''``, are excluded, as supp. C says). Each epoch visits every
track once in a random order, in batches of tracks of similar length (little padding).

LabelFormer trains in one stage. The baselines train their networks one after the other, as the
LabelFormer paper did (§4): Auto4D its size branch, then its motion branch with the size frozen;
3DAL its motion-state classifier (a logistic fit on the box-path features), then its static branch
on static tracks and its dynamic branch on dynamic ones (on all tracks with ``dynamic_only``).
The step and time budgets are split evenly across the stages; a checkpoint names its stage, so a
resumed run continues where it stopped.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from labelformer_core.evaluation.metrics import is_static
from labelformer_core.geometry.iou import bev_iou_pairs_torch
from labelformer_core.refinement.augment import AugmentConfig, augment
from labelformer_core.refinement.batch import TrackBatch, collate, collate_rows
from labelformer_core.refinement.labelformer import Refinement, refinement_loss
from labelformer_core.refinement.methods import method_of, model_config_dict
from labelformer_core.refinement.threedal import motion_features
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


@dataclass(frozen=True)
class Stage:
    """One training stage: the sub-module that learns, how the model is run, on which tracks."""

    name: str
    module: torch.nn.Module
    run: Callable[[torch.nn.Module, TrackBatch], Refinement]
    keep: Callable[[TrackRow], bool] = lambda row: True


def _gt_static(row: TrackRow) -> bool:
    return is_static(row.gt_traj_boxes)  # displacements are the same in the trajectory frame


def training_stages(model: torch.nn.Module) -> list[Stage]:
    """The stages of a refiner, in training order (``model`` may be DDP-wrapped)."""
    core = getattr(model, "module", model)
    method = method_of(core)
    if method == "labelformer":
        return [Stage("labelformer", core, lambda m, b: m(b))]
    if method == "auto4d":
        return [
            Stage("size", core.size, lambda m, b: m(b, size_only=True)),
            Stage("motion", core.motion, lambda m, b: m(b)),
        ]
    dynamic = Stage(
        "dynamic",
        core.dynamic,
        lambda m, b: m(b, branch="dynamic"),
        (lambda row: True) if core.cfg.dynamic_only else (lambda row: not _gt_static(row)),
    )
    if core.cfg.dynamic_only:
        return [dynamic]
    return [Stage("static", core.static, lambda m, b: m(b, branch="static"), _gt_static), dynamic]


def fit_motion_classifier(classifier: torch.nn.Module, rows: Sequence[TrackRow], iters: int = 200) -> float:
    """3DAL's motion-state classifier fitted (L-BFGS, logistic loss) to the ground-truth static/dynamic
    split of the tracks, from their first-stage boxes; returns the training accuracy."""
    feats, labels = [], []
    for start in range(0, len(rows), 64):
        part = rows[start : start + 64]
        batch = collate_rows(list(part))
        with torch.no_grad():
            feats.append(torch.log1p(motion_features(batch.boxes, batch.mask)))  # (B, 4)
        labels += [0.0 if _gt_static(r) else 1.0 for r in part]
    x, y = torch.cat(feats), torch.tensor(labels, dtype=feats[0].dtype)
    opt = torch.optim.LBFGS(classifier.parameters(), max_iter=iters, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = torch.nn.functional.binary_cross_entropy_with_logits(classifier.linear(x)[:, 0], y)
        loss.backward()
        return loss

    opt.step(closure)
    with torch.no_grad():
        return float(((classifier.linear(x)[:, 0] > 0).to(y.dtype) == y).to(torch.float64).mean())


def train_refiner(
    model: torch.nn.Module,
    rows: Sequence[TrackRow],
    cfg: RefinerTrainConfig,
    report: Callable[[dict, dict | None], None],
    state: dict | None = None,
) -> dict:
    """Train ``model``'s stages on associated track rows (``report`` and ``state`` as in ``TrainingRun``;
    a checkpoint's ``stage`` is the index of the stage it was taken in)."""
    rows = true_positive_tracks(rows)
    if not rows:
        raise ValueError("no track associated with ground truth: nothing to train the refiner on")
    core = getattr(model, "module", model)
    stages = training_stages(model)
    first = int(state.get("stage", 0)) if state is not None else 0
    if first == 0 and method_of(core) == "3dal" and not core.cfg.dynamic_only:
        logger.info(
            "3DAL motion-state classifier: training accuracy %.3f",
            fit_motion_classifier(core.classifier, rows),
        )
    share = dataclasses.replace(
        cfg, max_steps=cfg.max_steps // len(stages), time_budget_s=cfg.time_budget_s / len(stages)
    )
    final: dict = {}
    for k in range(first, len(stages)):
        final = _train_stage(model, stages[k], k, rows, share, report, state if k == first else None)
    return final


def _train_stage(
    model: torch.nn.Module,
    stage: Stage,
    k: int,
    rows: Sequence[TrackRow],
    cfg: RefinerTrainConfig,
    report: Callable[[dict, dict | None], None],
    state: dict | None,
) -> dict:
    core = getattr(model, "module", model)
    rows = [r for r in rows if stage.keep(r)]
    if not rows:
        raise ValueError(f"refiner stage '{stage.name}': no training track qualifies")
    for p in core.parameters():  # only this stage's module learns (and gets gradients)
        p.requires_grad_(False)
    for p in stage.module.parameters():
        p.requires_grad_(True)
    lengths = np.array([len(r.timestamps_ns) for r in rows])
    steps_per_epoch = int(np.ceil(len(rows) / cfg.batch_size))
    total = cfg.max_steps or cfg.epochs * steps_per_epoch
    logger.info(
        "refiner stage %s: %d tracks, %d steps per epoch, %d steps",
        stage.name,
        len(rows),
        steps_per_epoch,
        total,
    )

    def stage_report(metrics: dict, st: dict | None) -> None:
        report({**metrics, "stage": k}, None if st is None else {**st, "stage": k})

    run = TrainingRun(
        model,
        settings=OptimSettings.of(cfg),
        total_steps=total,
        report=stage_report,
        model_config=model_config_dict(model),
        state=state,
        params=stage.module.parameters(),
    )
    while run.epoch < cfg.epochs and not run.done:
        rng = np.random.default_rng([cfg.seed, k, run.epoch])
        for idx in length_batches(lengths, cfg.batch_size, rng):
            tracks = [augment(rows[i], rng, cfg.augment) for i in idx]
            batch = collate(
                [t.boxes for t in tracks], [t.points for t in tracks], [t.gt_boxes for t in tracks]
            )
            out = stage.run(model, batch)
            loss = refinement_loss(out, batch.gt_boxes, batch.mask, cfg.reg_weight)
            ious = {  # the refined and the (augmented) initial boxes of this batch: the gain so far
                "train_iou": _batch_iou(out.boxes.detach(), batch.gt_boxes, batch.mask),
                "init_iou": _batch_iou(batch.boxes, batch.gt_boxes, batch.mask),
            }
            if run.optimize(loss, ious):
                break
        run.end_epoch()
    for p in core.parameters():
        p.requires_grad_(True)
    return {**run.finish(), "stage": k}


def _batch_iou(boxes: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> float:
    """Mean rotated BEV IoU of the refined boxes over the frames with ground truth (for progress only)."""
    valid = mask & torch.isfinite(gt).all(dim=-1)
    if not bool(valid.any()):
        return float("nan")
    cols = [0, 1, 3, 4, 6]
    return float(bev_iou_pairs_torch(boxes[valid][:, cols].double(), gt[valid][:, cols].double()).mean())
