"""Auto4D (Yang et al., CVPR 2021) as the LabelFormer paper re-implemented it (§4 "Baselines"):
two networks trained one after the other.

    size branch     every frame's points, moved into that frame's initial box frame, aggregated
                    into one object cloud -> point encoder -> MLP -> (dl, dw) added to the mean
                    initial size: one size for the whole track (full temporal context)
    motion branch   with that size frozen, frame i is refined from a window of 10 frames centred
                    on it: the window's points aggregated in frame i's initial box frame (time
                    relative to frame i) -> point encoder; the window's boxes relative to box i
                    -> MLP; fused -> (dx, dy, dyaw) of frame i. Applied to every frame in sliding
                    windows, so each frame's points are encoded once per window that holds them.

The size branch uses all points. The motion branch uses all points too with ``max_points_per_frame = 0``
(the paper config); the ``cpu`` config keeps at most 1,024 per frame (3DAL's cap), spread evenly over
them, before the window copies: a truck beside the ego gives up to 45,000 points a frame, and 10
copies of such frames in a batch of 8 long tracks took training past this machine's 24 GB.
The point encoder is LabelFormer's (same BEV encoder, own weights).
Frame times assume consecutive 10 Hz sweeps, as the tracker's tracks are.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from labelformer_core.refinement.batch import (
    SWEEP_PERIOD_S,
    TrackBatch,
    centred_windows,
    even_per_frame,
    window_point_copies,
)
from labelformer_core.refinement.labelformer import (
    Refinement,
    _mlp,
    flip_vote,
    residual_refinement,
    to_object_frame,
)
from labelformer_core.refinement.point_encoder import PointEncoder, PointEncoderConfig


@dataclass(frozen=True)
class Auto4DConfig:
    window: int = 10  # the motion branch's temporal window (Auto4D's original setting)
    d_model: int = 128
    points: PointEncoderConfig = field(default_factory=PointEncoderConfig)
    max_points_per_frame: int = 0  # the motion branch's points per frame, evenly kept; 0: all


def _init_boxes(batch: TrackBatch) -> torch.Tensor:
    yaw = flip_vote(batch.boxes[..., 6], batch.mask)
    return torch.cat([batch.boxes[..., :6], yaw[..., None]], dim=-1)  # (B, T, 7)


class SizeBranch(nn.Module):
    def __init__(self, cfg: Auto4DConfig) -> None:
        super().__init__()
        self.encoder = PointEncoder(cfg.points)
        self.head = _mlp(cfg.points.fpn_channels, cfg.d_model, 2)
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def forward(self, batch: TrackBatch, init: torch.Tensor) -> torch.Tensor:
        """-> one refined (l, w) per track (B, 2)."""
        b, t = batch.mask.shape
        obj = to_object_frame(
            batch.points, batch.point_frame, init
        )  # (P, 4), each in its own frame's box frame
        feat = self.encoder(obj, batch.point_frame // t, b)  # (B, D'): one aggregated cloud per track
        m = batch.mask[..., None].to(init.dtype)
        mean_lw = (init[..., 3:5] * m).sum(dim=1) / m.sum(dim=1).clamp(min=1.0)  # (B, 2)
        return (mean_lw + self.head(feat)).clamp(min=0.1)


class MotionBranch(nn.Module):
    def __init__(self, cfg: Auto4DConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = PointEncoder(cfg.points)
        self.path = _mlp(5 * cfg.window, cfg.d_model, cfg.d_model)
        self.fuse = _mlp(cfg.points.fpn_channels + cfg.d_model, cfg.d_model, 3)
        nn.init.zeros_(self.fuse[-1].weight)
        nn.init.zeros_(self.fuse[-1].bias)

    def forward(self, batch: TrackBatch, init: torch.Tensor) -> torch.Tensor:
        """-> pose residuals (dx, dy, dyaw) per frame (B, T, 3), frame i from the window centred on it."""
        b, t = batch.mask.shape
        idx, inside, centre = centred_windows(t, self.cfg.window, init.device)  # (T, w)
        # box path: the window's boxes relative to the centre box, zeros where the window is empty
        win = init[:, idx]  # (B, T, w, 7)
        ok = (inside[None] & batch.mask[:, idx]).to(init.dtype)  # (B, T, w)
        ctr = init[:, :, None]  # (B, T, 1, 7)
        c, s = torch.cos(ctr[..., 6]), torch.sin(ctr[..., 6])
        dx, dy = win[..., 0] - ctr[..., 0], win[..., 1] - ctr[..., 1]
        dyaw = win[..., 6] - ctr[..., 6]
        rel = torch.stack(
            [c * dx + s * dy, -s * dx + c * dy, torch.cos(dyaw), torch.sin(dyaw), torch.ones_like(dx)], -1
        )
        path = self.path((rel * ok[..., None]).flatten(2))  # (B, T, 5w) -> (B, T, D)
        # points: every point once per window holding its frame, in the window centre's box frame
        keep = even_per_frame(batch.point_frame, self.cfg.max_points_per_frame)
        pts, win_slot = window_point_copies(
            batch.points[keep], batch.point_frame[keep], batch.mask, self.cfg.window, SWEEP_PERIOD_S
        )
        obj = to_object_frame(pts, win_slot, init)
        feat = self.encoder(obj, win_slot, b * t).view(b, t, -1)  # (B, T, D')
        return self.fuse(torch.cat([feat, path], dim=-1))  # (B, T, 3)


class Auto4D(nn.Module):
    """``size_only=True`` runs the size branch alone (its training stage); otherwise size then motion."""

    def __init__(self, cfg: Auto4DConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.size = SizeBranch(cfg)
        self.motion = MotionBranch(cfg)

    def forward(self, batch: TrackBatch, size_only: bool = False) -> Refinement:
        init = _init_boxes(batch)
        b, t = batch.mask.shape
        lw = self.size(batch, init)[:, None].expand(b, t, 2)  # (B, T, 2): one size per track
        pose = init.new_zeros(b, t, 3) if size_only else self.motion(batch, init)
        m = batch.mask[..., None].to(init.dtype)
        h = ((init[..., 5:6] * m).sum(dim=1) / m.sum(dim=1).clamp(min=1.0)).expand(b, t)  # (B, T)
        return residual_refinement(init, pose, lw, h, batch.mask)
