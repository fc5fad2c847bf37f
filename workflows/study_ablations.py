"""``labelformer study-ablations``: the paper's LabelFormer ablations (Table 3, supp. Tables 6 and 7),
each row trained with the same short schedule, refined on the validation tracks and evaluated;
a markdown table in ``report``.

Composes the train-refiner, refine and evaluate workflows; no algorithm here.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path

from labelformer_core.evaluation.evaluate import EvalConfig, evaluate
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.refinement.train import RefinerTrainConfig
from workflows.ray_env import RayConfig
from workflows.ray_train import TrainerResources
from workflows.refine import RefineConfig, run_refine
from workflows.train_refiner import Ablation, TrainRefinerConfig, run_train_refiner

logger = logging.getLogger(__name__)

# name -> (box enc., point enc., perturb, window, blocks / MLP layers, what it tests)
ROWS: dict[str, tuple[Ablation, bool, str]] = {
    "M1": (Ablation(use_points=False), True, "box features only"),
    "M2": (Ablation(use_boxes=False), True, "point features only"),
    "M3": (Ablation(), False, "no per-frame perturbation"),
    "M4": (Ablation(n_blocks=1), True, "1 attention block"),
    "M5": (Ablation(n_blocks=3), True, "3 attention blocks"),
    "M6": (Ablation(window=5), True, "window 5"),
    "M7": (Ablation(window=10), True, "window 10"),
    "M8": (Ablation(window=20), True, "window 20"),
    "M9": (Ablation(), True, "the full model"),
    "MLP1": (Ablation(mixer="mlp", n_blocks=1), True, "pooled MLP (1 layer) instead of attention"),
    "MLP3": (Ablation(mixer="mlp", n_blocks=3), True, "pooled MLP (3 layers) instead of attention"),
    "MLP6": (Ablation(mixer="mlp", n_blocks=6), True, "pooled MLP (6 layers) instead of attention"),
    "ABS": (Ablation(positions="absolute"), True, "absolute positional encoding instead of ALiBi"),
}


@dataclass(frozen=True)
class StudyAblationsConfig:
    """Train, refine and evaluate the paper's LabelFormer ablations with one short schedule."""

    train_data: tuple[str, ...] = ()  # first-stage track rows of labelled training logs
    val_tracks: str = ""  # first-stage output (track_rows=true) of the validation logs
    truth: str = ""  # the validation logs
    model: str = "cpu"
    rows: tuple[str, ...] = tuple(ROWS)
    out: str = "out/ablations"
    report: str = "reports/ablations.md"
    train: RefinerTrainConfig = field(default_factory=lambda: RefinerTrainConfig(max_steps=300))
    resources: TrainerResources = field(default_factory=TrainerResources)
    ray: RayConfig = field(default_factory=RayConfig)


def _cells(report: dict) -> str:
    s = report["overall"]
    return f"{100 * s['mean_iou']:.2f} | " + " | ".join(
        f"{100 * s[f'rc@{a}']:.2f}" for a in (0.5, 0.6, 0.7, 0.8)
    )


def run_study_ablations(cfg: StudyAblationsConfig) -> Path:
    unknown = [r for r in cfg.rows if r not in ROWS]
    if unknown:
        raise ValueError(f"unknown ablation rows {unknown} (known: {', '.join(ROWS)})")
    out = Path(cfg.out)
    lines = [
        f"# LabelFormer ablations ({cfg.model} config; every row {cfg.train.max_steps} steps, batch {cfg.train.batch_size}, lr {cfg.train.lr:g})",
        "",
        f"Validation: `{cfg.truth}`; first stage: `{cfg.val_tracks}`. Reproduce: `labelformer study-ablations` with `configs/study_ablations.yaml`.",
        "",
        "| row | tested | box | points | perturb | window | blocks | mean IoU | RC@0.5 | RC@0.6 | RC@0.7 | RC@0.8 |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        f"| init | first stage | | | | | | {_cells(evaluate(cfg.val_tracks, cfg.truth, EvalConfig()))} |",
    ]
    for name in cfg.rows:
        ablation, perturb, what = ROWS[name]
        train = dataclasses.replace(
            cfg.train, augment=dataclasses.replace(cfg.train.augment, perturb=perturb)
        )
        checkpoint = out / name / "refiner.pt"
        run_train_refiner(
            TrainRefinerConfig(
                data=cfg.train_data,
                model=cfg.model,
                ablation=ablation,
                out=str(checkpoint),
                name=f"ablation-{name}",
                storage=str(out / "runs"),
                resources=cfg.resources,
                train=train,
                ray=cfg.ray,
            )
        )
        labels = out / name / "labels"
        run_refine(
            RefineConfig(
                input=cfg.val_tracks,
                output=str(labels),
                refiner=RefinerChoice(checkpoint=str(checkpoint)),
                ray=cfg.ray,
            )
        )
        report = evaluate(str(labels), cfg.truth, EvalConfig())
        blocks = f"{ablation.n_blocks or 'base'}" + (" (MLP)" if ablation.mixer == "mlp" else "")
        lines.append(
            f"| {name} | {what} | {'x' if ablation.use_boxes else ''} | {'x' if ablation.use_points else ''} | "
            f"{'x' if perturb else ''} | {ablation.window or 'all'} | {blocks} | {_cells(report)} |"
        )
        logger.info("ablation %s: %s", name, lines[-1])
    path = Path(cfg.report)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    return path
