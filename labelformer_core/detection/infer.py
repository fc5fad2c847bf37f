"""Run the detector over a log, streaming its sweeps (each read once, dropped when no longer needed)."""

from __future__ import annotations

import numpy as np
import torch

from labelformer_core.detection.inputs import SweepCache, multi_frame_points
from labelformer_core.detection.pointpillars import PointPillars, decode
from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.io.av2 import AV2Log
from labelformer_core.tracking.tracker import FrameDetections


@torch.inference_mode()
def detect_log(model: PointPillars, log: AV2Log, cache: SweepCache | None = None) -> list[FrameDetections]:
    """Per sweep of ``log``: the detections in the city frame (for the tracker)."""
    model.eval()
    cfg = model.cfg
    cache = cache or SweepCache(log)
    out = []
    stamps = log.lidar_timestamps_ns
    for f, ts in enumerate(stamps):
        pts = multi_frame_points(cache, f, cfg)
        heat, reg = model(pts, torch.zeros(len(pts), dtype=torch.long), 1)
        ((ego_boxes, scores),) = decode(heat, reg, cfg)
        city = (
            transform_boxes(log.poses.city_SE3_ego(int(ts)), ego_boxes)
            if len(ego_boxes)
            else np.zeros((0, 7))
        )
        out.append(FrameDetections(int(ts), city, scores))
        cache.drop_before(int(stamps[max(0, f - cfg.past_frames + 1)]))
    return out
