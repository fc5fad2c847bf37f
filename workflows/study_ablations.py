"""``labelformer study-ablations``: the paper's LabelFormer ablations (Table 3, supp. Tables 6 and 7),
each row trained with the same short schedule, refined on the validation tracks and evaluated;
a markdown table in ``report``. The paper's rows keep its model's inputs (no ``motion_frames``); row
``VEL`` is its full model with the track's velocity, as the ``cpu`` config has it.

Composes the train-refiner, refine and evaluate workflows; no algorithm here. Each finished row
leaves ``<out>/<row>/result.json`` (its metrics and the exact settings it ran with); a rerun with
the same settings reuses it, so a study cut short resumes at the first unfinished row. The table is
rewritten after every row.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

from labelformer_core.config import to_dict
from labelformer_core.evaluation.evaluate import EvalConfig, evaluate
from labelformer_core.evaluation.metrics import RECALL_THRESHOLDS
from labelformer_core.evaluation.tables import table_header
from labelformer_core.io.fs import write_text_atomic
from labelformer_core.refinement.labelformer import CPU
from labelformer_core.refinement.methods import refiner_config
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.refinement.train import RefinerTrainConfig
from workflows.ray_env import RayConfig
from workflows.ray_train import TrainerResources
from workflows.refine import RefineConfig, run_refine
from workflows.study_results import store_report, stored_report
from workflows.train_refiner import Ablation, TrainRefinerConfig, run_train_refiner

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class AblationRow:
    ablation: Ablation
    perturb: bool  # the per-frame box perturbation augmentation
    what: str
    paper_mean_iou: float | None  # Highway, VoxelNeXt init (Table 3, supp. Tables 6-7); init 65.90
    seed_offset: int = 0  # > 0: the same model retrained with another seed (the noise floor)


def _paper(**changes) -> Ablation:
    """One of the paper's rows: its model's inputs, the 5 box parameters without the track's velocity."""
    return Ablation(motion_frames=(), **changes)


ROWS: dict[str, AblationRow] = {
    "M1": AblationRow(_paper(use_points=False), True, "box features only", 69.20),
    "M2": AblationRow(_paper(use_boxes=False), True, "point features only", 70.17),
    "M3": AblationRow(_paper(), False, "no per-frame perturbation", 70.97),
    "M4": AblationRow(_paper(n_blocks=1), True, "1 attention block", 71.59),
    "M5": AblationRow(_paper(n_blocks=3), True, "3 attention blocks", 72.11),
    "M6": AblationRow(_paper(window=5), True, "window 5", 71.18),
    "M7": AblationRow(_paper(window=10), True, "window 10", 71.72),
    "M8": AblationRow(_paper(window=20), True, "window 20", 71.92),
    "M9": AblationRow(_paper(), True, "the full model", 72.38),
    "M9-seed1": AblationRow(_paper(), True, "the full model, another training seed", None, 1),
    "MLP1": AblationRow(
        _paper(mixer="mlp", n_blocks=1), True, "pooled MLP (1 layer) instead of attention", 70.14
    ),
    "MLP3": AblationRow(
        _paper(mixer="mlp", n_blocks=3), True, "pooled MLP (3 layers) instead of attention", 70.50
    ),
    "MLP6": AblationRow(
        _paper(mixer="mlp", n_blocks=6), True, "pooled MLP (6 layers) instead of attention", 70.50
    ),
    "ABS": AblationRow(
        _paper(positions="absolute"), True, "absolute positional encoding instead of ALiBi", 71.71
    ),
    "VEL": AblationRow(
        Ablation(motion_frames=CPU.motion_frames), True, "the full model with the track's velocity", None
    ),
}
PAPER_INIT_MEAN_IOU = 65.90


@dataclass(frozen=True)
class StudyAblationsConfig:
    """Train, refine and evaluate the paper's LabelFormer ablations with one short schedule."""

    train_data: tuple[str, ...] = ()  # first-stage track rows of labelled training logs
    val_tracks: str = ""  # first-stage output (track_rows=true) of the validation logs
    truth: str = ""  # the validation logs
    model: Literal["cpu", "paper"] = "cpu"
    rows: tuple[str, ...] = tuple(ROWS)
    output: str = "out/ablations"
    moved_keys: ClassVar[dict[str, str]] = {"out": "output"}
    report: str = "reports/ablations.md"
    train: RefinerTrainConfig = field(default_factory=lambda: RefinerTrainConfig(max_steps=300))
    resources: TrainerResources = field(default_factory=TrainerResources)
    ray: RayConfig = field(default_factory=RayConfig)


def _cells(report: dict) -> str:
    s = report["overall"]
    return f"{100 * s['mean_iou']:.2f} | " + " | ".join(
        f"{100 * s[f'rc@{a}']:.2f}" for a in RECALL_THRESHOLDS
    )


def _run_row(cfg: StudyAblationsConfig, name: str, row: AblationRow) -> dict:
    """Train, refine and evaluate one row, or reuse its result when it ran with the same settings."""
    train = dataclasses.replace(
        cfg.train,
        seed=cfg.train.seed + row.seed_offset,
        augment=dataclasses.replace(cfg.train.augment, perturb=row.perturb),
    )
    settings = {
        "train_data": list(cfg.train_data),
        "val_tracks": cfg.val_tracks,
        "truth": cfg.truth,
        "model": cfg.model,
        "ablation": to_dict(row.ablation),
        "train": to_dict(train),
    }
    row_dir = Path(cfg.output) / name
    result_path = row_dir / "result.json"
    done = stored_report(result_path, settings)
    if done is not None:
        logger.info("ablation %s: reusing %s", name, result_path)
        return done
    if result_path.exists():
        logger.info("ablation %s: %s ran with other settings; retraining", name, result_path)
    shutil.rmtree(row_dir, ignore_errors=True)
    shutil.rmtree(Path(cfg.output) / "runs" / f"ablation-{name}", ignore_errors=True)
    checkpoint = row_dir / "refiner.pt"
    run_train_refiner(
        TrainRefinerConfig(
            train_data=cfg.train_data,
            model=cfg.model,
            ablation=row.ablation,
            output=str(checkpoint),
            name=f"ablation-{name}",
            storage=str(Path(cfg.output) / "runs"),
            resources=cfg.resources,
            train=train,
            ray=cfg.ray,
        )
    )
    labels = row_dir / "labels"
    run_refine(
        RefineConfig(
            input=cfg.val_tracks,
            output=str(labels),
            refiner=RefinerChoice(checkpoint=str(checkpoint), confidence="none"),
            ray=cfg.ray,
        )
    )
    report = evaluate(str(labels), cfg.truth, EvalConfig())
    store_report(result_path, settings, report)
    return report


def _line(name: str, row: AblationRow, report: dict, base_blocks: int) -> str:
    a = row.ablation
    blocks = f"{a.n_blocks or base_blocks}" + (" (MLP)" if a.mixer == "mlp" else "")
    paper = "" if row.paper_mean_iou is None else f"{row.paper_mean_iou:.2f}"
    return (
        f"| {name} | {row.what} | {'x' if a.use_boxes else ''} | {'x' if a.use_points else ''} | "
        f"{'x' if row.perturb else ''} | {a.window or 'all'} | {blocks} | {a.positions} | {_cells(report)} | {paper} |"
    )


# The paper's conclusions (Table 3, supp. Tables 6-7): each a list of (worse, better) row pairs.
CLAIMS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("box features help (box+points beats points only)", (("M2", "M9"),)),
    ("point features help (box+points beats box only)", (("M1", "M9"),)),
    ("the per-frame perturbation helps", (("M3", "M9"),)),
    ("accuracy grows with more attention blocks (1 < 3 < 6)", (("M4", "M5"), ("M5", "M9"))),
    (
        "accuracy grows with more temporal context (5 < 10 < 20 < all)",
        (("M6", "M7"), ("M7", "M8"), ("M8", "M9")),
    ),
    (
        "attention beats a pooled MLP of 1, 3 and 6 layers",
        (("MLP1", "M9"), ("MLP3", "M9"), ("MLP6", "M9")),
    ),
    ("ALiBi beats absolute positional encoding", (("ABS", "M9"),)),
)


def check_claims(mean_iou: dict[str, float], noise: float | None) -> list[str]:
    """One markdown bullet per paper conclusion whose rows ran: each (worse, better) pair is an
    increase in mean IoU beyond ``noise`` (holds), a decrease beyond it (fails), or within it."""
    out = []
    for claim, pairs in CLAIMS:
        if not all(r in mean_iou for pair in pairs for r in pair):
            continue
        steps = []
        for lo, hi in pairs:
            d = mean_iou[hi] - mean_iou[lo]
            verdict = (
                "within the seed noise"
                if noise is not None and abs(d) <= noise
                else ("holds" if d > 0 else "fails")
            )
            steps.append(f"{hi} - {lo} = {d:+.2f}: {verdict}")
        out.append(f"- {claim}: " + "; ".join(steps))
    return out


def run_study_ablations(cfg: StudyAblationsConfig) -> Path:
    unknown = [r for r in cfg.rows if r not in ROWS]
    if unknown:
        raise ValueError(f"unknown ablation rows {unknown} (known: {', '.join(ROWS)})")
    header = [
        f"# LabelFormer ablations ({cfg.model} config; every row {cfg.train.max_steps} steps, batch {cfg.train.batch_size}, lr {cfg.train.lr:g}, seed {cfg.train.seed} unless stated)",
        "",
        f"Training tracks: {', '.join(f'`{d}`' for d in cfg.train_data)}; validation: `{cfg.truth}`, first stage "
        f"`{cfg.val_tracks}`. Reproduce: `labelformer study-ablations` with `configs/study_ablations.yaml` and these paths. "
        f"The last column is the paper's mean IoU for the same row (Highway, VoxelNeXt init {PAPER_INIT_MEAN_IOU:.2f}; "
        "Table 3, supp. Tables 6-7).",
        "",
        *table_header(
            ["row", "tested", "box", "points", "perturb", "window", "blocks", "positions", "mean IoU"]
            + [f"RC@{a}" for a in RECALL_THRESHOLDS]
            + ["paper mean IoU"]
        ),
        f"| init | first stage | | | | | | | {_cells(evaluate(cfg.val_tracks, cfg.truth, EvalConfig()))} | {PAPER_INIT_MEAN_IOU:.2f} |",
    ]
    path = Path(cfg.report)
    path.parent.mkdir(parents=True, exist_ok=True)
    table, mean_iou = list(header), {}
    base_blocks = refiner_config("labelformer", cfg.model).n_blocks
    for i, name in enumerate(cfg.rows):
        report = _run_row(cfg, name, ROWS[name])
        mean_iou[name] = 100 * report["overall"]["mean_iou"]
        table.append(_line(name, ROWS[name], report, base_blocks))
        logger.info("ablation %d/%d %s: %s", i + 1, len(cfg.rows), name, table[-1])
        noise = abs(mean_iou["M9"] - mean_iou["M9-seed1"]) if {"M9", "M9-seed1"} <= mean_iou.keys() else None
        claims = check_claims(mean_iou, noise)
        if claims:
            noise_line = (
                f"the seed noise is |M9 - M9-seed1| = {noise:.2f} mean IoU"
                if noise is not None
                else "no seed-noise estimate (M9-seed1 not run)"
            )
            claims = ["", f"## The paper's conclusions, checked ({noise_line})", "", *claims]
        write_text_atomic(str(path), "\n".join(table + claims) + "\n")
    return path
