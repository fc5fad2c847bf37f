"""``labelformer train-detector``: the detector's training loop under Ray Train's TorchTrainer.

One CPU worker locally, N workers (or GPUs) on a cluster, the same code: each worker trains on its
shard of the logs (``logs[rank::world_size]``), DDP averages the gradients. Checkpoints and resume
as in ``workflows/ray_train.py``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import ClassVar, Literal

import ray.train
import torch

from labelformer_core.checkpoints import read_checkpoint
from labelformer_core.detection.pointpillars import (
    PointPillars,
    config_from_dict,
    config_to_dict,
    detector_config,
)
from labelformer_core.detection.train import DetectorTrainConfig, TrainLog, train_detector
from labelformer_core.io.av2 import list_logs
from labelformer_core.io.labelled_dataset import labelled_logs
from workflows.ray_env import RayConfig, absolute_url, init_ray
from workflows.ray_train import TrainerResources, fit_and_export, prepare, resume_state, worker_report

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class AutoLabelled:
    """Unlabelled logs and their auto-labels, to train on as if they were labelled."""

    logs: str = ""  # the raw logs (their sweeps)
    labels: str = ""  # `labelformer autolabel` output for them (its annotations); its logs are used


@dataclass(frozen=True)
class DetectorSetup:
    """The detector a run trains: its config, and optionally an exported detector of that config whose
    weights start the run (fine-tuning; a resumed run keeps its own)."""

    config: Literal["weak", "strong"] | None = None  # None: weak, or the checkpoint's own config
    checkpoint: str = ""
    # set: the input's heights relative to the local ground over this window (m; 0: off), in place
    # of the config's or the checkpoint's own (the weights keep their shapes, so a run can start
    # from a checkpoint of either)
    ground_window_m: float | None = None

    @property
    def preset(self) -> str:
        """The config a new detector gets."""
        return self.config or "weak"


@dataclass(frozen=True)
class TrainDetectorConfig:
    """Train the multi-frame PointPillars detector on labelled AV2-layout logs (and auto-labelled ones)."""

    train_data: tuple[str, ...] = ()  # folders of labelled logs
    auto_labelled: tuple[AutoLabelled, ...] = ()
    detector: DetectorSetup = field(default_factory=DetectorSetup)
    output: str = "models/detector.pt"  # the exported weights (model + config only)
    moved_keys: ClassVar[dict[str, str]] = {
        "out": "output",
        "data": "train_data",
        "init_from": "detector.checkpoint",
    }
    name: str = "train-detector"
    storage: str = "out/ray_train"  # Ray Train run storage (checkpoints)
    resources: TrainerResources = field(default_factory=TrainerResources)
    train: DetectorTrainConfig = field(default_factory=DetectorTrainConfig)
    ray: RayConfig = field(default_factory=RayConfig)


def _train_loop(config: dict) -> None:
    torch.set_num_threads(int(config["threads"]))
    torch.manual_seed(int(config["train"].seed))
    ctx = ray.train.get_context()
    logs = config["logs"][ctx.get_world_rank() :: ctx.get_world_size()]
    state = resume_state()
    model = PointPillars(config_from_dict(config["detector"]))
    if state is None and config["init_from"]:  # a resumed run has its own; config["detector"] is theirs
        model.load_state_dict(read_checkpoint(config["init_from"], "detector")["model"])
    model = prepare(model)
    model.train()
    train_detector(model, logs, config["train"], worker_report, state)


def _require_same_config(path: str, have: dict, want: dict) -> None:
    """The checkpoint's config must be ``want`` but for how the input reads the ground (``ground_*``:
    the same weights either way; the checkpoint's own, unless ``detector.ground_window_m`` is set)."""
    diff = {k: (have.get(k), v) for k, v in want.items() if have.get(k) != v and not k.startswith("ground_")}
    if diff:
        raise ValueError(f"detector.checkpoint={path} is another detector config (theirs, ours): {diff}")


def run_train_detector(cfg: TrainDetectorConfig) -> Path:
    """Train, then export ``cfg.output`` (weights + config) from the final checkpoint."""
    if not cfg.train_data and not cfg.auto_labelled:
        raise ValueError(
            "train-detector needs train_data=[<folder of labelled logs>, ...] (or auto_labelled=...)"
        )
    logs = [
        TrainLog(root, log_id) for root in map(absolute_url, cfg.train_data) for log_id in list_logs(root)
    ]
    for auto in cfg.auto_labelled:
        raw, labels = absolute_url(auto.logs), absolute_url(auto.labels)
        have = set(list_logs(raw))
        ok_logs = labelled_logs(labels).logs  # the manifest's ok logs
        labelled = [log_id for log_id in ok_logs if log_id in have]
        if not labelled:
            raise ValueError(f"no auto-labelled logs of {auto.logs} in {auto.labels}")
        logs += [TrainLog(raw, log_id, labels) for log_id in labelled]
    if not logs:
        raise ValueError(f"no logs found in {list(cfg.train_data)}")
    init_from = absolute_url(cfg.detector.checkpoint) if cfg.detector.checkpoint else ""
    if init_from:  # the checkpoint's own config, which an explicit detector.config must match
        detector = config_to_dict(config_from_dict(read_checkpoint(init_from, "detector")["config"]))
        if cfg.detector.config is not None:
            _require_same_config(init_from, detector, config_to_dict(detector_config(cfg.detector.config)))
    else:
        detector = config_to_dict(detector_config(cfg.detector.preset))
    if cfg.detector.ground_window_m is not None:
        detector = config_to_dict(
            replace(config_from_dict(detector), ground_window_m=cfg.detector.ground_window_m)
        )
    init_ray(cfg.ray)
    loop_config = {"logs": logs, "detector": detector, "train": cfg.train, "init_from": init_from}
    return fit_and_export(
        _train_loop, loop_config, resources=cfg.resources, name=cfg.name, storage=cfg.storage, out=cfg.output
    )
