"""Training augmentations of paper §3.3: a random sub-sequence, then an independent perturbation of
every initial box. Ground truth is never perturbed. Beyond the paper: the whole trajectory frame
is turned by a small angle and mirrored (points, initial boxes and ground truth alike: the frame is
only as well aligned as the first stage's middle box), and a random share of every frame's points
is dropped (sparser scans than the training world's).

Also beyond the paper, a wrong box axis: a first-stage detector that sees a distant angled or
perpendicular parked car as a few points often gives it the road's axis, 20 to 90 degrees off, and
the tracker's smoothing keeps that axis for the whole track (``docs/results.md``), far beyond the
per-frame perturbation of +-10 degrees. With
``axis_error_prob`` every initial box of a track is turned by one angle about its own centre, and its
points are cut again to the turned box enlarged as the first stage crops (the car's part outside it
is lost, as it is in such a track), then the track is re-expressed in its turned middle box's frame,
where the first stage would have put it. Measured at ``axis_error_prob=0.2`` it did not teach LabelFormer
to find the right axis and cost it most of its gain elsewhere (``docs/results.md``): off by default.

A sub-sequence is re-expressed in its own trajectory frame (its middle initial box at the origin,
yaw 0, times relative to the end of its middle sweep), as the first stage would have produced it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.boxes import BEV_ENLARGE_FACTOR, points_in_bev_box
from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.tracks import TrackRow


@dataclass(frozen=True)
class AugmentConfig:
    subsequence_prob: float = 0.5  # chance of cutting a random sub-sequence (else the whole track)
    perturb: bool = True
    xy_m: float = 0.25  # per-frame offsets, uniform in [-xy_m, xy_m]
    yaw_deg: float = 10.0
    length_m: float = 0.2  # within [max(-0.2, -l/2), min(0.2, l/2)]
    width_m: float = 0.1
    frame_rotation_deg: float = 15.0  # the trajectory frame turned uniformly in [-r, r]
    mirror_prob: float = 0.5  # y -> -y in the trajectory frame
    point_dropout: tuple[float, float] = (0.0, 0.3)  # share of each frame's points dropped, uniform per track
    axis_error_prob: float = 0.0  # chance the track's initial boxes all get one wrong axis (off: at 0.2
    # LabelFormer refined worse, docs/results.md)
    axis_error_deg: tuple[float, float] = (20.0, 90.0)  # its size, uniform, either sign

    def __post_init__(self) -> None:
        if not 0.0 <= self.axis_error_prob <= 1.0:
            raise ValueError(f"axis_error_prob must be in [0, 1], got {self.axis_error_prob}")
        if not 0.0 <= self.axis_error_deg[0] <= self.axis_error_deg[1] <= 90.0:
            raise ValueError(f"axis_error_deg must be 0 <= low <= high <= 90, got {self.axis_error_deg}")
        if not 0.0 <= self.frame_rotation_deg <= 180.0:
            raise ValueError(f"frame_rotation_deg must be in [0, 180], got {self.frame_rotation_deg}")
        if not 0.0 <= self.mirror_prob <= 1.0:
            raise ValueError(f"mirror_prob must be in [0, 1], got {self.mirror_prob}")
        if not 0.0 <= self.point_dropout[0] <= self.point_dropout[1] < 1.0:
            raise ValueError(f"point_dropout must be 0 <= low <= high < 1, got {self.point_dropout}")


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
    if rng.uniform() < cfg.axis_error_prob:
        size = np.radians(rng.uniform(*cfg.axis_error_deg))
        track = wrong_axis(track, size if rng.uniform() < 0.5 else -size)
    track = transform_frame(track, rng, cfg)
    if cfg.perturb:
        track = TrainingTrack(perturb_boxes(track.boxes, rng, cfg), track.points, track.gt_boxes)
    return track


def transform_frame(track: TrainingTrack, rng: np.random.Generator, cfg: AugmentConfig) -> TrainingTrack:
    """Turn and mirror the trajectory frame, drop a share of the points (boxes follow exactly)."""
    angle = np.radians(rng.uniform(-cfg.frame_rotation_deg, cfg.frame_rotation_deg))
    mirror = rng.uniform() < cfg.mirror_prob
    keep_share = 1.0 - rng.uniform(*cfg.point_dropout)
    c, s = np.cos(angle), np.sin(angle)

    def boxes(b: np.ndarray) -> np.ndarray:
        out = b.copy()
        if mirror:
            out[:, 1], out[:, 6] = -out[:, 1], -out[:, 6]
        out[:, 0], out[:, 1] = c * out[:, 0] - s * out[:, 1], s * out[:, 0] + c * out[:, 1]
        out[:, 6] = wrap_angle(out[:, 6] + angle)
        return out

    points = []
    for p in track.points:
        q = p[rng.uniform(size=len(p)) < keep_share] if keep_share < 1.0 else p.copy()
        if mirror:
            q[:, 1] = -q[:, 1]
        x, y = q[:, 0].copy(), q[:, 1].copy()
        q[:, 0], q[:, 1] = c * x - s * y, s * x + c * y
        points.append(q)
    return TrainingTrack(boxes(track.boxes), points, boxes(track.gt_boxes))


def wrong_axis(track: TrainingTrack, angle_rad: float) -> TrainingTrack:
    """Every initial box turned by ``angle_rad`` about its own centre, each frame's points cut to its
    turned box enlarged by ``BEV_ENLARGE_FACTOR``; then everything turned by ``-angle_rad`` about the
    middle box's centre, so that the turned middle box keeps the old one's heading in the trajectory
    frame (ground truth untouched but for that common turn)."""
    boxes = track.boxes.copy()  # (M, 7)
    boxes[:, 6] = wrap_angle(boxes[:, 6] + angle_rad)
    centre = boxes[len(boxes) // 2, :3]
    turn = SE3.from_yaw_translation(-angle_rad, np.zeros(3))
    to_frame = SE3.from_yaw_translation(-angle_rad, centre - turn.rotation @ centre)  # about the centre
    moved = []
    for p, b in zip(track.points, boxes):
        q = p[points_in_bev_box(p[:, :3], b[[0, 1, 3, 4, 6]], BEV_ENLARGE_FACTOR)].astype(np.float64)
        moved.append(np.c_[to_frame.transform_points(q[:, :3]), q[:, 3]].astype(p.dtype))
    return TrainingTrack(transform_boxes(to_frame, boxes), moved, transform_boxes(to_frame, track.gt_boxes))
