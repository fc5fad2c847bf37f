"""``labelformer train-detector``: the detector's training loop under Ray Train's TorchTrainer.

One CPU worker locally, N workers (or GPUs) on a cluster, the same code: each worker trains on its
shard of the logs (``logs[rank::world_size]``), DDP averages the gradients. Checkpoints are plain
``torch.save`` dicts of tensors and numbers (``torch.load(weights_only=True)`` reads them) reported
with ``ray.train.report``; a rerun with the same ``name`` and ``storage`` resumes from the latest.
"""

from __future__ import annotations

import logging
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import ray
import ray.train
import torch
from ray.train import Checkpoint, CheckpointConfig, RunConfig, ScalingConfig
from ray.train.torch import TorchTrainer

from labelformer_core.detection.pointpillars import (
    PointPillars,
    config_from_dict,
    config_to_dict,
    detector_config,
)
from labelformer_core.detection.train import DetectorTrainConfig, train_detector
from labelformer_core.io.av2 import list_logs
from workflows.ray_env import RayConfig, init_ray

logger = logging.getLogger(__name__)
STATE_FILE = "state.pt"


@dataclass(frozen=True)
class TrainDetectorConfig:
    """Train the multi-frame PointPillars detector on labelled AV2-layout logs."""

    data: tuple[str, ...] = ()  # folders of labelled logs
    detector: str = "weak"  # weak | strong
    out: str = "models/detector.pt"  # the exported weights (model + config only)
    name: str = "train-detector"
    storage: str = "out/ray_train"  # Ray Train run storage (checkpoints)
    num_workers: int = 1
    use_gpu: bool = False
    cpus_per_worker: float = 1.0
    threads: int = 2
    train: DetectorTrainConfig = field(default_factory=DetectorTrainConfig)
    ray: RayConfig = field(default_factory=RayConfig)


def _train_loop(config: dict) -> None:
    torch.set_num_threads(int(config["threads"]))
    torch.manual_seed(int(config["train"].seed))
    ctx = ray.train.get_context()
    logs = config["logs"][ctx.get_world_rank() :: ctx.get_world_size()]
    det_cfg = config_from_dict(config["detector"])
    model = PointPillars(det_cfg)
    state = None
    ckpt = ray.train.get_checkpoint()
    if ckpt is not None:
        with ckpt.as_directory() as d:
            state = torch.load(os.path.join(d, STATE_FILE), weights_only=True)
        logger.info("resuming from step %d", state["step"])
    model = ray.train.torch.prepare_model(model) if ctx.get_world_size() > 1 else model
    core = model.module if hasattr(model, "module") else model

    def report(metrics: dict, checkpoint_state: dict | None) -> None:
        logger.info("step %(step)d epoch %(epoch)d loss %(loss).4f", metrics)
        if checkpoint_state is None or ctx.get_world_rank() != 0:
            ray.train.report(metrics)
            return
        with tempfile.TemporaryDirectory() as d:
            torch.save(checkpoint_state, os.path.join(d, STATE_FILE))
            ray.train.report(metrics, checkpoint=Checkpoint.from_directory(d))

    core.train()
    train_detector(core, logs, config["train"], report, state)


def run_train_detector(cfg: TrainDetectorConfig) -> Path:
    """Train, then export ``cfg.out`` (weights + config) from the final checkpoint."""
    if not cfg.data:
        raise ValueError("train-detector needs data=[<folder of labelled logs>, ...]")
    logs = [(root, log_id) for root in cfg.data for log_id in list_logs(root)]
    if not logs:
        raise ValueError(f"no logs found in {list(cfg.data)}")
    init_ray(cfg.ray)
    trainer = TorchTrainer(
        _train_loop,
        train_loop_config={
            "logs": logs,
            "detector": config_to_dict(detector_config(cfg.detector)),
            "train": cfg.train,
            "threads": cfg.threads,
        },
        scaling_config=ScalingConfig(
            num_workers=cfg.num_workers,
            use_gpu=cfg.use_gpu,
            resources_per_worker={"CPU": cfg.cpus_per_worker},
        ),
        run_config=RunConfig(
            name=cfg.name,
            storage_path=os.path.abspath(cfg.storage),
            checkpoint_config=CheckpointConfig(num_to_keep=2),
        ),
    )
    result = trainer.fit()
    if result.checkpoint is None:
        raise RuntimeError(f"training produced no checkpoint (error: {result.error})")
    with result.checkpoint.as_directory() as d:
        state = torch.load(os.path.join(d, STATE_FILE), weights_only=True)
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    torch.save({"model": state["model"], "config": state["config"], "step": state["step"]}, tmp)
    tmp.replace(out)
    logger.info("exported %s (step %d, %.1f MB)", out, state["step"], out.stat().st_size / 1e6)
    return out


def load_detector(path: str | Path) -> PointPillars:
    """A shipped or exported detector for inference (BatchNorm folded), loaded with ``weights_only=True``."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"detector checkpoint not found: {path}")
    state = torch.load(path, weights_only=True, map_location="cpu")
    try:
        model = PointPillars(config_from_dict(state["config"]))
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, RuntimeError) as err:
        raise ValueError(f"{path}: not a detector checkpoint of this code version: {err}") from err
    return model.fused()
