"""The Ray Train plumbing every trainer here shares: TorchTrainer, checkpoints, resume, export.

A training loop in core takes ``report(metrics, state_or_None)``; ``worker_report`` is that
function inside a Ray Train worker. Checkpoints are plain ``torch.save`` dicts of tensors and
numbers (``torch.load(weights_only=True)`` reads them); a rerun with the same ``name`` and
``storage`` resumes from the latest one. The exported file keeps only the weights, the model
config and the step.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import ray.train
import torch
from ray.train import Checkpoint, CheckpointConfig, RunConfig, ScalingConfig
from ray.train.torch import TorchTrainer

logger = logging.getLogger(__name__)
STATE_FILE = "state.pt"


@dataclass(frozen=True)
class TrainerResources:
    num_workers: int = 1
    use_gpu: bool = False
    cpus_per_worker: float = 1.0
    threads: int = 2  # torch threads per worker


def resume_state() -> dict | None:
    """Inside a worker: the latest checkpoint's state, or None on a fresh run."""
    ckpt = ray.train.get_checkpoint()
    if ckpt is None:
        return None
    with ckpt.as_directory() as d:
        state = torch.load(os.path.join(d, STATE_FILE), weights_only=True)
    logger.info("resuming from step %d", state["step"])
    return state


def worker_report(metrics: dict, state: dict | None) -> None:
    """Inside a worker: log progress, report metrics, and (rank 0) the checkpoint when given."""
    logger.info("step %d epoch %d loss %.4f", metrics["step"], metrics["epoch"], metrics["loss"])
    if state is None or ray.train.get_context().get_world_rank() != 0:
        ray.train.report(metrics)
        return
    with tempfile.TemporaryDirectory() as d:
        torch.save(state, os.path.join(d, STATE_FILE))
        ray.train.report(metrics, checkpoint=Checkpoint.from_directory(d))


def prepare(model: torch.nn.Module, staged: bool = False) -> torch.nn.Module:
    """Inside a worker: the model to train, DDP-wrapped when there are several workers (``staged``:
    some parameters get no gradient in a stage, which DDP must be told)."""
    if ray.train.get_context().get_world_size() > 1:
        return ray.train.torch.prepare_model(
            model, parallel_strategy_kwargs={"find_unused_parameters": True} if staged else None
        )
    return model


def fit_and_export(
    loop: Callable[[dict], None],
    loop_config: dict,
    *,
    resources: TrainerResources,
    name: str,
    storage: str,
    out: str | Path,
) -> Path:
    """Run ``loop`` under TorchTrainer, then write ``out`` (model, config, step) from the final checkpoint."""
    trainer = TorchTrainer(
        loop,
        train_loop_config={**loop_config, "threads": resources.threads},
        scaling_config=ScalingConfig(
            num_workers=resources.num_workers,
            use_gpu=resources.use_gpu,
            resources_per_worker={"CPU": resources.cpus_per_worker},
        ),
        run_config=RunConfig(
            name=name,
            storage_path=os.path.abspath(storage),
            checkpoint_config=CheckpointConfig(num_to_keep=2),
        ),
    )
    result = trainer.fit()
    if result.checkpoint is None:
        raise RuntimeError(f"training produced no checkpoint (error: {result.error})")
    with result.checkpoint.as_directory() as d:
        state = torch.load(os.path.join(d, STATE_FILE), weights_only=True)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    torch.save({"model": state["model"], "config": state["config"], "step": state["step"]}, tmp)
    tmp.replace(out)
    logger.info("exported %s (step %d, %.1f MB)", out, state["step"], out.stat().st_size / 1e6)
    return out
