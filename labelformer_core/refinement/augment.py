"""Training augmentations of paper §3.3: a random sub-sequence, then an independent perturbation of
every initial box. Ground truth is never perturbed.

A sub-sequence is re-expressed in its own trajectory frame (its middle initial box at the origin,
yaw 0, times relative to the end of its middle sweep), as the first stage would have produced it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.tracks import TrackRow

SWEEP_PERIOD_NS = 100_000_000


@dataclass(frozen=True)
class AugmentConfig:
    subsequence_prob: float = 0.5  # chance of cutting a random sub-sequence (else the whole track)
    perturb: bool = True
    xy_m: float = 0.25  # per-frame offsets, uniform in [-xy_m, xy_m]
    yaw_deg: float = 10.0
    length_m: float = 0.2  # within [max(-0.2, -l/2), min(0.2, l/2)]
    width_m: float = 0.1


@dataclass(frozen=True)
class TrainingTrack:
    """One track ready to collate: boxes (M, 7), per-frame points (n_i, 4), ground truth (M, 7)."""

    boxes: np.ndarray
    points: list[np.ndarray]
    gt_boxes: np.ndarray


def subsequence(row: TrackRow, start: int, stop: int) -> TrainingTrack:
    """Frames ``[start, stop)`` of ``row`` in their own trajectory frame."""
    boxes = row.traj_boxes[start:stop]
    mid = len(boxes) // 2
    new_SE3_old = SE3.from_yaw_translation(boxes[mid, 6], boxes[mid, :3]).inverse()
    shift_s = (
        int(row.timestamps_ns[start + mid]) - int(row.timestamps_ns[len(row.timestamps_ns) // 2])
    ) * 1e-9
    points = []
    for i in range(start, stop):
        p = row.frame_points(i).astype(np.float64)
        xyz = new_SE3_old.transform_points(p[:, :3])
        points.append(np.c_[xyz, p[:, 3] - shift_s].astype(np.float32))
    return TrainingTrack(
        transform_boxes(new_SE3_old, boxes),
        points,
        transform_boxes(new_SE3_old, row.gt_traj_boxes[start:stop]),
    )


def perturb_boxes(boxes: np.ndarray, rng: np.random.Generator, cfg: AugmentConfig) -> np.ndarray:
    """Independent per-frame offsets of x, y, yaw, length and width (paper §3.3)."""
    out = boxes.copy()
    m = len(out)
    out[:, :2] += rng.uniform(-cfg.xy_m, cfg.xy_m, (m, 2))
    out[:, 6] = wrap_angle(out[:, 6] + np.deg2rad(rng.uniform(-cfg.yaw_deg, cfg.yaw_deg, m)))
    for col, limit in ((3, cfg.length_m), (4, cfg.width_m)):
        half = out[:, col] / 2
        out[:, col] += rng.uniform(np.maximum(-limit, -half), np.minimum(limit, half))
    return out


def augment(row: TrackRow, rng: np.random.Generator, cfg: AugmentConfig) -> TrainingTrack:
    m = len(row.timestamps_ns)
    if m > 1 and rng.uniform() < cfg.subsequence_prob:
        length = int(rng.integers(1, m + 1))
        start = int(rng.integers(0, m - length + 1))
        track = subsequence(row, start, start + length)
    else:
        track = TrainingTrack(row.traj_boxes, [row.frame_points(i) for i in range(m)], row.gt_traj_boxes)
    if cfg.perturb:
        track = TrainingTrack(perturb_boxes(track.boxes, rng, cfg), track.points, track.gt_boxes)
    return track
