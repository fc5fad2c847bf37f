"""``labelformer train-refiner method=labelformer|auto4d|3dal``: a refiner's training stages under Ray
Train's TorchTrainer (``labelformer_core/refinement/train.py``).

The training set is the track rows that ``labelformer first-stage track_rows=true`` wrote for
labelled logs. Each worker reads its shard of the logs' track-row files (``logs[rank::world_size]``),
so the driver never holds the points. Checkpoints and resume as in ``workflows/ray_train.py``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import ray.train
import torch

from labelformer_core.checkpoints import read_checkpoint
from labelformer_core.config import to_dict
from labelformer_core.refinement.labelformer import LabelFormerConfig
from labelformer_core.refinement.methods import build_refiner, check_method, refiner_config
from labelformer_core.refinement.train import RefinerTrainConfig, train_refiner
from labelformer_core.tracks import list_track_logs, read_track_rows
from workflows.ray_env import RayConfig, absolute_url, init_ray
from workflows.ray_train import TrainerResources, fit_and_export, prepare, resume_state, worker_report

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Ablation:
    """Departures from the base model for the ablation study (the defaults change nothing)."""

    use_boxes: bool = True
    use_points: bool = True
    n_blocks: int = 0  # 0: the base config's
    mixer: str = "attention"  # attention | mlp
    positions: str = "alibi"  # alibi | absolute
    window: int = 0  # > 0: windowed
    static_points_window: int = 0  # > 0: a static track's frames see their neighbours' points too
    # the box encoder also sees the velocity over these frame gaps; []: none; None: the base config's
    # (none in a windowed model, whose frames would see past their window through it)
    motion_frames: tuple[int, ...] | None = None

    def apply(self, cfg: LabelFormerConfig) -> LabelFormerConfig:
        motion = self.motion_frames
        if motion is None:
            motion = () if self.window > 0 else cfg.motion_frames
        return dataclasses.replace(
            cfg,
            use_boxes=self.use_boxes,
            use_points=self.use_points,
            n_blocks=self.n_blocks or cfg.n_blocks,
            mixer=self.mixer,
            positions=self.positions,
            window=self.window,
            static_points_window=self.static_points_window,
            motion_frames=tuple(motion),
        )


@dataclass(frozen=True)
class RefinerSetup:
    """Optionally an exported refiner whose weights start the run (fine-tuning, on a schedule of its
    own; a resumed run keeps its own weights). It must be the refiner the run's ``method``, ``model``
    and ``ablation`` settings build."""

    checkpoint: str = ""


@dataclass(frozen=True)
class TrainRefinerConfig:
    """Train a trajectory refiner on first-stage track rows of labelled logs."""

    train_data: tuple[str, ...] = ()  # folders written by `labelformer first-stage track_rows=true`
    method: Literal["labelformer", "auto4d", "3dal"] = "labelformer"
    model: Literal["cpu", "paper"] = "cpu"
    ablation: Ablation = field(default_factory=Ablation)  # labelformer only
    dynamic_only: bool = False  # 3dal: the dynamic branch alone, on every track (the paper's highway setting)
    refiner: RefinerSetup = field(default_factory=RefinerSetup)
    output: str = "models/labelformer.pt"
    moved_keys: ClassVar[dict[str, str]] = {
        "out": "output",
        "data": "train_data",
        "init_from": "refiner.checkpoint",
    }
    name: str = "train-refiner"
    storage: str = "out/ray_train"
    resources: TrainerResources = field(default_factory=TrainerResources)
    train: RefinerTrainConfig = field(default_factory=RefinerTrainConfig)
    ray: RayConfig = field(default_factory=RayConfig)


def _train_loop(config: dict) -> None:
    torch.set_num_threads(int(config["threads"]))
    torch.manual_seed(int(config["train"].seed))
    ctx = ray.train.get_context()
    rows = [
        row
        for root, log_id in config["logs"][ctx.get_world_rank() :: ctx.get_world_size()]
        for row in read_track_rows(root, log_id)
    ]
    state = resume_state()
    model = build_refiner(config["model"])
    if state is None and config["init_from"]:
        model.load_state_dict(read_checkpoint(config["init_from"], "refiner")["model"])
    model = prepare(model, staged=config["model"]["method"] != "labelformer")
    train_refiner(model, rows, config["train"], worker_report, state)


def model_config(cfg: TrainRefinerConfig) -> dict:
    """The refiner to build, as a checkpoint names it."""
    if check_method(cfg.method) == "none":
        raise ValueError("refiner method 'none' has nothing to train (labelformer, auto4d, 3dal)")
    if cfg.method != "labelformer" and cfg.ablation != Ablation():
        raise ValueError(f"ablation settings apply to labelformer only, not {cfg.method}")
    if cfg.dynamic_only and cfg.method != "3dal":
        raise ValueError(f"dynamic_only applies to 3dal only, not {cfg.method}")
    base = refiner_config(cfg.method, cfg.model)
    if cfg.method == "labelformer":
        base = cfg.ablation.apply(base)
    elif cfg.method == "3dal":
        base = dataclasses.replace(base, dynamic_only=cfg.dynamic_only)
    return {"method": cfg.method, **to_dict(base)}


def _require_same_model(path: str, have: dict, want: dict) -> None:
    """``refiner.checkpoint`` must be the refiner this run would build (method, size and ablation
    settings). Settings the checkpoint predates (absent from its config) take this run's values,
    with a warning: the run trains, and exports, the refiner ``want`` names."""
    have = {"method": "labelformer", **have}  # a config without ``method`` is LabelFormer's
    diff = {k: (v, want.get(k)) for k, v in sorted(have.items()) if v != want.get(k)}
    if diff:
        raise ValueError(
            f"refiner.checkpoint={path} is another refiner than this run's method / model / ablation settings "
            f"(theirs, ours): {diff}"
        )
    newer = {k: want[k] for k in sorted(set(want) - set(have))}
    if newer:
        logger.warning(
            "refiner.checkpoint=%s predates the settings %s; this run trains with these values", path, newer
        )


def run_train_refiner(cfg: TrainRefinerConfig) -> Path:
    model = model_config(cfg)
    if not cfg.train_data:
        raise ValueError("train-refiner needs train_data=[<folder of first-stage track rows>, ...]")
    logs = [(root, log_id) for root in map(absolute_url, cfg.train_data) for log_id in list_track_logs(root)]
    if not logs:
        raise ValueError(
            f"no track_rows.feather under {list(cfg.train_data)} (run `labelformer first-stage track_rows=true`)"
        )
    init_from = absolute_url(cfg.refiner.checkpoint) if cfg.refiner.checkpoint else ""
    if init_from:
        _require_same_model(init_from, read_checkpoint(init_from, "refiner")["config"], model)
    init_ray(cfg.ray)
    loop_config = {
        "logs": logs,
        "model": model,
        "init_from": init_from,
        "train": cfg.train,
    }
    return fit_and_export(
        _train_loop, loop_config, resources=cfg.resources, name=cfg.name, storage=cfg.storage, out=cfg.output
    )
