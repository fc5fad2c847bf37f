"""Run the detector over a log, streaming its sweeps (each read once, dropped when no longer needed)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from labelformer_core.assets import shipped_models_dir
from labelformer_core.checkpoints import build_error, read_checkpoint
from labelformer_core.detection.inputs import SweepCache, multi_frame_points
from labelformer_core.detection.pointpillars import PointPillars, config_from_dict, decode
from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.io.av2 import AV2Log
from labelformer_core.io.fs import join
from labelformer_core.tracking.tracker import FrameDetections


@dataclass(frozen=True)
class DetectorChoice:
    """Which detector a job runs: ``checkpoint``, or (empty) ``detector_<domain>.pt`` of ``models_dir``
    (empty: the shipped checkpoints)."""

    checkpoint: str = ""
    models_dir: str = ""

    def path(self, domain: str) -> str:
        return self.checkpoint or join(self.models_dir or str(shipped_models_dir()), f"detector_{domain}.pt")

    def load(self, domain: str) -> PointPillars:
        return load_detector(self.path(domain))


def load_detector(path: str | Path) -> PointPillars:
    """A shipped or exported detector for inference (BatchNorm folded), loaded with ``weights_only=True``."""
    state = read_checkpoint(path, "detector")
    try:
        model = PointPillars(config_from_dict(state["config"]))
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise build_error(path, "detector", err) from err
    return model.fused()


@torch.inference_mode()
def detect_frames(
    model: PointPillars, log: AV2Log, cache: SweepCache | None = None, frame_stride: int = 1
) -> Iterator[tuple[int, np.ndarray, np.ndarray]]:
    """Per sweep of ``log`` (every ``frame_stride``-th from the first), in time order: (timestamp_ns,
    ego-frame boxes (D, 7), scores (D,)). Every frame's input still holds its neighbouring sweeps."""
    if frame_stride < 1:
        raise ValueError(f"frame_stride must be >= 1, got {frame_stride}")
    model.eval()
    cfg = model.cfg
    cache = cache or SweepCache(log)
    stamps = log.lidar_timestamps_ns
    for f in range(0, len(stamps), frame_stride):
        ts = stamps[f]
        pts = multi_frame_points(cache, f, cfg)
        heat, reg = model(pts, torch.zeros(len(pts), dtype=torch.long), 1)
        ((ego_boxes, scores),) = decode(heat, reg, cfg)
        cache.drop_before(int(stamps[max(0, f - cfg.past_frames + 1)]))
        yield int(ts), ego_boxes, scores


def detect_log(model: PointPillars, log: AV2Log, cache: SweepCache | None = None) -> list[FrameDetections]:
    """Per sweep of ``log``: the detections in the city frame (for the tracker)."""
    return [
        FrameDetections(
            ts,
            transform_boxes(log.poses.city_SE3_ego(ts), ego_boxes) if len(ego_boxes) else np.zeros((0, 7)),
            scores,
        )
        for ts, ego_boxes, scores in detect_frames(model, log, cache)
    ]
