"""Detector inputs and targets: multi-frame points in the current ego frame, centre heatmaps.

Sweeps are read once per log and reused by every frame that needs them (``SweepCache``), so a
snippet of T frames reads T sweeps, not 9 T.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from labelformer_core.detection.pointpillars import REG_CHANNELS, DetectorConfig, crop_to_roi
from labelformer_core.io.av2 import AV2Log, Cuboids
from labelformer_core.io.schemas import AUTO_LABEL_CATEGORY, VEHICLE_CATEGORIES


class SweepCache:
    """A log's sweeps as (N, 5) float32 x, y, z, intensity / 255, offset_ns * 1e-9 (s) in their own
    ego frames, read lazily and kept until dropped."""

    def __init__(self, log: AV2Log) -> None:
        self.log = log
        self._sweeps: dict[int, np.ndarray] = {}

    def get(self, timestamp_ns: int) -> np.ndarray:
        if timestamp_ns not in self._sweeps:
            s = self.log.sweep(timestamp_ns)
            pts = np.empty((len(s.xyz_m), 5), dtype=np.float32)  # filled column by column: no temporaries
            pts[:, :3] = s.xyz_m
            pts[:, 3] = s.intensity.astype(np.float32) / 255.0
            pts[:, 4] = s.offset_ns.astype(np.float64) * 1e-9
            self._sweeps[timestamp_ns] = pts
        return self._sweeps[timestamp_ns]

    def drop_before(self, timestamp_ns: int) -> None:
        """Forget sweeps older than ``timestamp_ns`` (streaming through a log keeps memory flat)."""
        for t in [t for t in self._sweeps if t < timestamp_ns]:
            del self._sweeps[t]


def roi_reach_m(cfg: DetectorConfig) -> float:
    """The distance from the ego origin to the farthest corner of the detector's region."""
    return float(np.hypot(np.abs(cfg.roi_x_m).max(), np.abs(cfg.roi_y_m).max()))


def in_roi(boxes: np.ndarray, cfg: DetectorConfig) -> np.ndarray:
    """The boxes (N, 7) whose centres lie in the detector's region."""
    m = (
        (boxes[:, 0] >= cfg.roi_x_m[0])
        & (boxes[:, 0] < cfg.roi_x_m[1])
        & (boxes[:, 1] >= cfg.roi_y_m[0])
        & (boxes[:, 1] < cfg.roi_y_m[1])
    )
    return boxes[m]


def multi_frame_points(
    cache: SweepCache, frame: int, cfg: DetectorConfig, radius_m: float | None = None
) -> torch.Tensor:
    """(P, 5) x, y, z, intensity, dt of sweeps frame-past .. frame+future in frame's ego frame,
    cropped to the detector's region, or with ``radius_m`` to a disc around the ego (training
    samples, before a rotation brings any of it into the region)."""
    stamps = cache.log.lidar_timestamps_ns
    t0 = int(stamps[frame])
    ego_SE3_city = cache.log.poses.city_SE3_ego(t0).inverse()
    window = range(max(0, frame - cfg.past_frames), min(len(stamps), frame + cfg.future_frames + 1))
    sweeps = [cache.get(int(stamps[j]))[:: 1 if j == frame else cfg.context_stride] for j in window]
    out = np.empty((sum(len(s) for s in sweeps), 5), dtype=np.float32)  # written in place, part by part
    start = 0
    for j, pts in zip(window, sweeps):
        tj, part = int(stamps[j]), out[start : start + len(pts)]
        if j == frame:
            part[:, :3] = pts[:, :3]
        else:
            part[:, :3] = ego_SE3_city.compose(cache.log.poses.city_SE3_ego(tj)).transform_points(pts[:, :3])
        part[:, 3] = pts[:, 3]
        part[:, 4] = np.float32((tj - t0) * 1e-9)
        start += len(pts)
    if radius_m is not None:
        return torch.from_numpy(out[np.hypot(out[:, 0], out[:, 1]) < radius_m])
    return crop_to_roi(out, cfg)


@dataclass(frozen=True)
class Targets:
    heatmap: torch.Tensor  # (1, h, w) in [0, 1]
    regression: torch.Tensor  # (cfg.head_channels, h, w)
    mask: torch.Tensor  # (1, h, w) 1 at box centres


def vehicle_boxes(
    cuboids: Cuboids, timestamp_ns: int, cfg: DetectorConfig, radius_m: float | None = None
) -> np.ndarray:
    """Vehicle boxes (ego frame; ground truth or auto-labels) with at least one point, inside the
    region of interest (or with ``radius_m``, within that distance of the ego)."""
    at = cuboids.at(timestamp_ns)
    vehicle = np.isin(at.category, (*VEHICLE_CATEGORIES, AUTO_LABEL_CATEGORY))
    b = at.ego_boxes[vehicle & (at.num_interior_pts > 0)]
    if radius_m is not None:
        return b[np.hypot(b[:, 0], b[:, 1]) < radius_m]
    return in_roi(b, cfg)


def make_targets(boxes: np.ndarray, cfg: DetectorConfig) -> Targets:
    """CenterNet targets on the stride-2 grid: a Gaussian per box (sigma from its footprint)."""
    h, w = (n // cfg.out_stride for n in cfg.grid_hw)
    cell = cfg.pillar_m * cfg.out_stride
    heat = np.zeros((h, w), np.float32)
    reg = np.zeros((cfg.head_channels, h, w), np.float32)
    mask = np.zeros((h, w), np.float32)
    ys, xs = np.mgrid[0:h, 0:w]
    for x, y, z, l, wd, hh, yaw in boxes:
        fx, fy = (x - cfg.roi_x_m[0]) / cell, (y - cfg.roi_y_m[0]) / cell
        cx, cy = int(fx), int(fy)
        if not (0 <= cx < w and 0 <= cy < h):
            continue
        sigma = max(0.5, min(l, wd) / cell / 3.0)
        r = int(3 * sigma) + 1
        y0, y1, x0, x1 = max(0, cy - r), min(h, cy + r + 1), max(0, cx - r), min(w, cx + r + 1)
        g = np.exp(-((xs[y0:y1, x0:x1] - cx) ** 2 + (ys[y0:y1, x0:x1] - cy) ** 2) / (2 * sigma**2))
        heat[y0:y1, x0:x1] = np.maximum(heat[y0:y1, x0:x1], g)
        reg[:6, cy, cx] = [fx - cx, fy - cy, z, np.log(l), np.log(wd), np.log(hh)]
        if cfg.yaw_head == "sincos":
            reg[6:8, cy, cx] = [np.sin(yaw), np.cos(yaw)]
        else:  # the axis, and which way along it the vehicle heads
            reg[6:, cy, cx] = [
                np.sin(2 * yaw),
                np.cos(2 * yaw),
                float(np.cos(yaw) > 0),
                float(np.sin(yaw) > 0),
            ]
        mask[cy, cx] = 1.0
    return Targets(torch.from_numpy(heat)[None], torch.from_numpy(reg), torch.from_numpy(mask)[None])


def detection_loss(
    heatmap: torch.Tensor, regression: torch.Tensor, targets: list[Targets]
) -> tuple[torch.Tensor, dict]:
    """CenterNet focal loss on the heatmap + L1 on the regression at box centres, per positive, and
    (``axis_dir`` heads) the direction logits' cross-entropy."""
    heat_t = torch.stack([t.heatmap for t in targets])  # (B, 1, h, w)
    reg_t = torch.stack([t.regression for t in targets])  # (B, 8, h, w)
    mask = torch.stack([t.mask for t in targets])  # (B, 1, h, w)
    p = torch.sigmoid(heatmap).clamp(1e-4, 1 - 1e-4)
    pos = heat_t.eq(1.0).float()
    pos_loss = -(torch.log(p) * (1 - p) ** 2 * pos).sum()
    neg_loss = -(torch.log(1 - p) * p**2 * (1 - heat_t) ** 4 * (1 - pos)).sum()
    n_pos = pos.sum().clamp(min=1.0)
    focal = (pos_loss + neg_loss) / n_pos
    n_centres = mask.sum().clamp(min=1.0)
    l1 = (F.l1_loss(regression[:, :REG_CHANNELS], reg_t[:, :REG_CHANNELS], reduction="none") * mask).sum() / (
        n_centres * REG_CHANNELS
    )
    total = focal + 2.0 * l1
    parts = {"focal": float(focal.detach()), "l1": float(l1.detach())}
    if regression.shape[1] > REG_CHANNELS:  # direction logits, each weighed by |cos yaw|, |sin yaw|
        cos2 = reg_t[:, 7:8]
        weight = torch.cat([((1 + cos2) / 2).clamp(min=0).sqrt(), ((1 - cos2) / 2).clamp(min=0).sqrt()], 1)
        bce = F.binary_cross_entropy_with_logits(
            regression[:, REG_CHANNELS:], reg_t[:, REG_CHANNELS:], reduction="none"
        )
        direction = (bce * weight * mask).sum() / n_centres
        total = total + 0.2 * direction
        parts["direction"] = float(direction.detach())
    return total, parts
