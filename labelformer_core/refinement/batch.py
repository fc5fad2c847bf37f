"""A padded batch of tracks for the refiners: tracks of different lengths, one tensor set.

Tracks are padded at the end to the longest one; ``mask`` marks the real frames. Points are not
padded: all frames' points are concatenated and ``point_frame`` says which (track, frame) slot,
as ``b * T + t``, each point belongs to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from labelformer_core.tracks import TrackRow

SWEEP_PERIOD_S = 0.1  # the tracker's tracks hold consecutive 10 Hz sweeps


@dataclass(frozen=True)
class TrackBatch:
    boxes: torch.Tensor  # (B, T, 7) trajectory frame x, y, z, l, w, h, yaw; zeros where padded
    mask: torch.Tensor  # (B, T) bool, True on real frames
    points: torch.Tensor  # (P, 4) trajectory frame x, y, z, t
    point_frame: torch.Tensor  # (P,) int64 slot b * T + t
    gt_boxes: torch.Tensor | None = None  # (B, T, 7), NaN rows where there is no ground truth

    def __post_init__(self) -> None:
        b, t = self.mask.shape
        if (
            self.boxes.shape != (b, t, 7)
            or self.points.shape[1:] != (4,)
            or len(self.point_frame) != len(self.points)
        ):
            raise ValueError(
                f"TrackBatch: boxes {tuple(self.boxes.shape)}, mask {(b, t)}, points {tuple(self.points.shape)}, "
                f"point_frame {tuple(self.point_frame.shape)} do not agree"
            )
        if self.gt_boxes is not None and self.gt_boxes.shape != (b, t, 7):
            raise ValueError(f"TrackBatch: gt_boxes {tuple(self.gt_boxes.shape)} != {(b, t, 7)}")

    @property
    def lengths(self) -> torch.Tensor:
        return self.mask.sum(dim=1)

    def to(self, device: torch.device | str) -> TrackBatch:
        move = lambda x: None if x is None else x.to(device)  # noqa: E731
        return TrackBatch(
            move(self.boxes), move(self.mask), move(self.points), move(self.point_frame), move(self.gt_boxes)
        )


def collate(
    boxes: list[np.ndarray],
    points: list[list[np.ndarray]],
    gt_boxes: list[np.ndarray] | None = None,
) -> TrackBatch:
    """Per track: boxes (M, 7), each frame's points (n_i, 4), optionally ground truth (M, 7)."""
    if not boxes:
        raise ValueError("collate: no tracks")
    t_max = max(len(b) for b in boxes)
    b_n = len(boxes)
    out_boxes = np.zeros((b_n, t_max, 7), np.float32)
    out_gt = np.full((b_n, t_max, 7), np.nan, np.float32)
    mask = np.zeros((b_n, t_max), bool)
    pts, slots = [], []
    for i, (bx, frames) in enumerate(zip(boxes, points)):
        m = len(bx)
        if m == 0 or len(frames) != m:
            raise ValueError(f"collate: track {i} has {m} boxes and {len(frames)} point frames")
        out_boxes[i, :m] = bx
        mask[i, :m] = True
        if gt_boxes is not None:
            out_gt[i, :m] = gt_boxes[i]
        for t, p in enumerate(frames):
            pts.append(p)
            slots.append(np.full(len(p), i * t_max + t, np.int64))
    return TrackBatch(
        boxes=torch.from_numpy(out_boxes),
        mask=torch.from_numpy(mask),
        points=torch.from_numpy(
            np.concatenate(pts).astype(np.float32) if pts else np.zeros((0, 4), np.float32)
        ),
        point_frame=torch.from_numpy(np.concatenate(slots) if slots else np.zeros(0, np.int64)),
        gt_boxes=torch.from_numpy(out_gt) if gt_boxes is not None else None,
    )


def collate_rows(rows: list[TrackRow], with_gt: bool = False) -> TrackBatch:
    """Track rows (trajectory frame already) -> one padded batch."""
    return collate(
        [r.traj_boxes for r in rows],
        [[r.frame_points(i) for i in range(len(r.timestamps_ns))] for r in rows],
        [r.gt_traj_boxes for r in rows] if with_gt else None,
    )


def centred_windows(
    t: int, window: int, device: torch.device | str = "cpu"
) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Sliding windows of ``window`` frames centred on each of ``t`` frames (truncated at the ends).

    -> (index (T, w) into the frames, clamped; inside (T, w) bool, False where the window runs past
    an end; the centre position ``c``, so ``index[i, c] == i``: every frame is the centre of exactly
    one window, so a windowed refiner refines every frame exactly once).
    """
    half = window // 2
    idx = torch.arange(t, device=device)[:, None] + torch.arange(
        -half, window - half, device=device
    )  # (T, w)
    inside = (idx >= 0) & (idx < t)
    return idx.clamp(0, t - 1), inside, half


def window_point_copies(
    points: torch.Tensor,
    slot: torch.Tensor,
    mask: torch.Tensor,
    window: int,
    sweep_period_s: float = SWEEP_PERIOD_S,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Every point once per centred window holding its frame (``centred_windows``), for windowed refiners.

    points (P, 4) with times relative to their track's middle frame, slot (P,) = b * T + t, mask (B, T)
    -> (copies (P', 4) with times relative to the window's centre frame, the centre slot of each (P',)).
    Frame times assume consecutive sweeps ``sweep_period_s`` apart, as the tracker's tracks are.
    """
    _, t = mask.shape
    centre = window // 2
    pt_b, pt_t = slot // t, slot % t
    pt_mid = (mask.sum(dim=1) // 2)[pt_b]
    copies, centres = [], []
    for k in range(window):
        centre_t = pt_t - (k - centre)  # the window in which this point sits at position k
        valid = (centre_t >= 0) & (centre_t < t)
        valid &= mask.reshape(-1)[pt_b * t + centre_t.clamp(0, t - 1)]
        p = points[valid].clone()
        p[:, 3] -= (centre_t[valid] - pt_mid[valid]).to(p.dtype) * sweep_period_s
        copies.append(p)
        centres.append(pt_b[valid] * t + centre_t[valid])
    return torch.cat(copies), torch.cat(centres)


def _rank_in_slot(sorted_slot: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """For slots sorted ascending: each point's rank within its slot and its slot's number of points."""
    first = torch.searchsorted(sorted_slot, sorted_slot, right=False)  # its slot's first position
    count = torch.searchsorted(sorted_slot, sorted_slot, right=True) - first
    return torch.arange(len(sorted_slot), device=sorted_slot.device) - first, count


def sample_per_frame(
    slot: torch.Tensor, max_per_frame: int, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Indices of at most ``max_per_frame`` points per slot: random with a generator, else the first ones."""
    key = (
        torch.rand(len(slot), generator=generator)
        if generator is not None
        else torch.arange(len(slot), dtype=torch.float64) / max(1, len(slot))
    )
    order = torch.argsort(slot.to(torch.float64) * 2.0 + key.to(torch.float64))  # by slot, then key
    rank, _ = _rank_in_slot(slot[order])
    return order[rank < max_per_frame].sort().values


def even_per_frame(slot: torch.Tensor, max_per_frame: int) -> torch.Tensor:
    """Indices (ascending) of at most ``max_per_frame`` points per slot, spread evenly over each slot's
    points in their stored order: a slot of n > m points keeps m of them, one every n / m; a slot of
    at most m keeps all. ``max_per_frame = 0`` keeps every point."""
    if max_per_frame <= 0:
        return torch.arange(len(slot), device=slot.device)
    order = torch.argsort(slot, stable=True)
    rank, count = _rank_in_slot(slot[order])
    keep = (rank * max_per_frame) // count < ((rank + 1) * max_per_frame) // count
    return order[keep].sort().values
