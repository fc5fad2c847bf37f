"""``labelformer refine``: refine the first stage's track rows of every log (one Ray Data row per log)
and write the refined auto-label logs, the input of ``labelformer evaluate``.

The refiner is loaded once per actor; tracks are batched by length inside each log. Each box's
``score`` follows ``refiner.confidence`` as in ``labelformer autolabel`` (the studies set it to
``none``: they compare the refiners' boxes, each scored by the tracker).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
import torch

from labelformer_core.autolabel import refined_cuboids
from labelformer_core.first_stage import write_auto_labels
from labelformer_core.io.av2 import AV2Log, Cuboids
from labelformer_core.io.labelled_dataset import check_output_location
from labelformer_core.refinement.confidence import ConfidenceModel
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.tracks import TrackRow, list_track_logs, read_track_rows
from workflows.ray_env import RayConfig, StageResources, map_rows_with_actors

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RefineConfig:
    """Refine first-stage track rows; write auto-label logs."""

    input: str = ""  # a folder written by `labelformer first-stage track_rows=true`
    output: str = ""
    domain: Literal["urban", "highway"] = "urban"  # the shipped checkpoint when refiner.checkpoint is empty
    refiner: RefinerChoice = field(default_factory=RefinerChoice)
    batch_size: int = 16
    max_frames_per_batch: int = 1200
    refine: StageResources = field(default_factory=lambda: StageResources(num_actors=2))
    ray: RayConfig = field(default_factory=RayConfig)


class RefinesTracks(Protocol):
    """A job config that refines track rows (``labelformer refine``, ``labelformer autolabel``)."""

    refiner: RefinerChoice
    batch_size: int
    max_frames_per_batch: int


def refine_log(
    cfg: RefinesTracks,
    model: torch.nn.Module | None,
    confidence: ConfidenceModel | None,
    rows: Sequence[TrackRow],
    log: AV2Log,
) -> Cuboids:
    """One log's refined boxes with a job's refiner settings and batching (``model`` and
    ``confidence`` are what ``cfg.refiner`` loaded)."""
    return refined_cuboids(
        model,
        rows,
        log,
        method=cfg.refiner.method,
        confidence=confidence,
        min_track_frames=cfg.refiner.min_track_frames,
        static_max_travel_m=cfg.refiner.static_max_travel_m,
        mirror_average=cfg.refiner.mirror_average,
        batch_size=cfg.batch_size,
        max_frames_per_batch=cfg.max_frames_per_batch,
    )


class RefineLogs:
    """Ray Data UDF: the refiner is loaded once; one core call per log."""

    def __init__(self, cfg: RefineConfig) -> None:
        torch.set_num_threads(cfg.refine.threads_per_actor)
        self.cfg = cfg
        self.model = cfg.refiner.load(cfg.domain)
        self.confidence = cfg.refiner.load_confidence(cfg.domain)

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        n_tracks = []
        for log_id in batch["log_id"]:
            rows = read_track_rows(self.cfg.input, str(log_id))
            log = AV2Log.open(self.cfg.input, str(log_id))
            cuboids = refine_log(self.cfg, self.model, self.confidence, rows, log)
            write_auto_labels(self.cfg.output, str(log_id), log.poses, cuboids)
            n_tracks.append(len(rows))
        return {"log_id": batch["log_id"], "n_tracks": np.asarray(n_tracks)}


def run_refine(cfg: RefineConfig) -> list[dict]:
    logs = list_track_logs(cfg.input)
    if not logs:
        raise ValueError(
            f"no track_rows.feather under {cfg.input} (run `labelformer first-stage track_rows=true`)"
        )
    check_output_location(cfg.output, cfg.input, logs)  # it writes logs of the same ids
    cfg.refiner.load(cfg.domain)  # fail here, clearly, rather than in every actor
    cfg.refiner.load_confidence(cfg.domain)
    rows = map_rows_with_actors(
        [{"log_id": lid} for lid in logs], RefineLogs, {"cfg": cfg}, cfg.ray, cfg.refine
    )
    logger.info("refine: %d logs, %d tracks", len(rows), sum(int(r["n_tracks"]) for r in rows))
    return rows
