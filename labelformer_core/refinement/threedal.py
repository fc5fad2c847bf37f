"""3DAL (Qi et al., CVPR 2021, "Offboard 3D object detection") as the LabelFormer paper re-implemented
it (§4 "Baselines"): a motion-state classifier routes each track to one of two networks.

    motion state    a logistic classifier on box-path features (spread of the centres, begin-to-end
                    distance, path length, mean step) -> static / dynamic
    static branch   all frames' points aggregated in the trajectory frame, seen from the track's
                    middle box -> point encoder -> one box (dx, dy, dyaw, dl, dw) for every frame
    dynamic branch  frame i from a box window of 101 frames (a PointNet over the boxes relative to
                    box i, with time) and a point window of 11 frames (at most 1024 points per
                    frame, in box i's frame) -> (dx, dy, dyaw, dl, dw) of frame i, sliding windows

``dynamic_only`` applies the dynamic branch to every track (the paper's highway setting).
``even_points``: a denser frame keeps 1024 points spread evenly over it (the named configs); without
it, its first 1024 in stored order, as the checkpoints trained before it did. A frame's points are
stored in the LiDAR's azimuth order, so the first ones can cover only one end of a near vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from labelformer_core.refinement.auto4d import _init_boxes
from labelformer_core.refinement.batch import (
    SWEEP_PERIOD_S,
    TrackBatch,
    centred_windows,
    even_per_frame,
    sample_per_frame,
    window_point_copies,
)
from labelformer_core.refinement.labelformer import Refinement, _mlp, to_object_frame
from labelformer_core.refinement.point_encoder import PointEncoder, PointEncoderConfig

MOTION_FEATURES = 4


@dataclass(frozen=True)
class ThreeDALConfig:
    box_window: int = 101
    point_window: int = 11  # the LabelFormer paper raised 3DAL's 5 to 11
    max_points_per_frame: int = 1024
    d_model: int = 128
    dynamic_only: bool = False  # highway: the dynamic branch alone
    even_points: bool = False  # the kept points of a dense frame spread evenly (else its first ones)
    points: PointEncoderConfig = field(default_factory=PointEncoderConfig)


def motion_features(boxes: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, T, 7), (B, T) -> (B, 4): max distance of a centre from the mean centre, begin-to-end
    distance, path length, mean step (metres)."""
    m = mask[..., None].to(boxes.dtype)
    n = m.sum(dim=1).clamp(min=1.0)  # (B, 1)
    xy = boxes[..., :2]
    mean = (xy * m).sum(dim=1) / n  # (B, 2)
    spread = ((xy - mean[:, None]).norm(dim=-1) * mask).amax(dim=1)  # (B,)
    last = (mask.sum(dim=1) - 1).clamp(min=0)
    end = xy.gather(1, last[:, None, None].expand(-1, 1, 2))[:, 0]  # (B, 2)
    begin_end = (end - xy[:, 0]).norm(dim=-1)
    steps = (xy[:, 1:] - xy[:, :-1]).norm(dim=-1) * (mask[:, 1:] & mask[:, :-1])  # (B, T-1)
    path = steps.sum(dim=1)
    return torch.stack([spread, begin_end, path, path / n[:, 0]], dim=1)


class MotionClassifier(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(MOTION_FEATURES, 1)

    def forward(self, boxes: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """-> logit of 'dynamic' (B,)."""
        return self.linear(torch.log1p(motion_features(boxes, mask)))[:, 0]


class StaticBranch(nn.Module):
    def __init__(self, cfg: ThreeDALConfig) -> None:
        super().__init__()
        self.encoder = PointEncoder(cfg.points)
        self.head = _mlp(cfg.points.fpn_channels, cfg.d_model, 5)
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def forward(self, batch: TrackBatch, init: torch.Tensor) -> torch.Tensor:
        """-> one box delta (dx, dy, dyaw, dl, dw) per track (B, 5), relative to its middle box."""
        b, t = batch.mask.shape
        mid = (batch.lengths // 2).clamp(min=0)  # (B,)
        track = batch.point_frame // t
        ref_slot = track * t + mid[track]  # every point seen from its track's middle box
        obj = to_object_frame(batch.points, ref_slot, init)
        return self.head(self.encoder(obj, track, b))


class DynamicBranch(nn.Module):
    def __init__(self, cfg: ThreeDALConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.encoder = PointEncoder(cfg.points)
        self.box_pointnet = _mlp(7, d, d)  # per box of the window, then a max over the window
        self.head = _mlp(cfg.points.fpn_channels + d, d, 5)
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def _box_features(self, init: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        b, t, _ = init.shape
        idx, inside, centre = centred_windows(t, self.cfg.box_window, init.device)  # (T, W)
        win, ctr = init[:, idx], init[:, :, None]  # (B, T, W, 7), (B, T, 1, 7)
        c, s = torch.cos(ctr[..., 6]), torch.sin(ctr[..., 6])
        dx, dy, dyaw = win[..., 0] - ctr[..., 0], win[..., 1] - ctr[..., 1], win[..., 6] - ctr[..., 6]
        dt = (torch.arange(self.cfg.box_window, device=init.device) - centre).to(init.dtype).expand_as(
            dx
        ) * SWEEP_PERIOD_S
        feats = torch.stack(
            [
                c * dx + s * dy,
                -s * dx + c * dy,
                torch.cos(dyaw),
                torch.sin(dyaw),
                win[..., 3],
                win[..., 4],
                dt,
            ],
            -1,
        )
        f = self.box_pointnet(feats)  # (B, T, W, D)
        ok = inside[None] & mask[:, idx]  # (B, T, W)
        pooled = f.masked_fill(~ok[..., None], float("-inf")).amax(dim=2)  # (B, T, D)
        # a padded frame more than half a window past its track's end sees no box: zeros, not -inf
        # (an -inf there, though never selected, turns the weight gradients into NaN)
        return torch.where(ok.any(dim=2)[..., None], pooled, torch.zeros_like(pooled))

    def forward(
        self, batch: TrackBatch, init: torch.Tensor, generator: torch.Generator | None = None
    ) -> torch.Tensor:
        """-> per-frame box deltas (dx, dy, dyaw, dl, dw) (B, T, 5)."""
        b, t = batch.mask.shape
        if self.cfg.even_points and generator is None:
            keep = even_per_frame(batch.point_frame, self.cfg.max_points_per_frame)
        else:
            keep = sample_per_frame(batch.point_frame, self.cfg.max_points_per_frame, generator)
        win_pts, win_slot = window_point_copies(
            batch.points[keep], batch.point_frame[keep], batch.mask, self.cfg.point_window, SWEEP_PERIOD_S
        )
        feat = self.encoder(to_object_frame(win_pts, win_slot, init), win_slot, b * t).view(
            b, t, -1
        )  # (B, T, D')
        return self.head(torch.cat([feat, self._box_features(init, batch.mask)], dim=-1))


class ThreeDAL(nn.Module):
    def __init__(self, cfg: ThreeDALConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.classifier = MotionClassifier()
        self.static = StaticBranch(cfg)
        self.dynamic = DynamicBranch(cfg)

    def is_dynamic(self, batch: TrackBatch, init: torch.Tensor) -> torch.Tensor:
        if self.cfg.dynamic_only:
            return torch.ones(len(init), dtype=torch.bool, device=init.device)
        return self.classifier(init, batch.mask) > 0

    def forward(
        self, batch: TrackBatch, branch: str = "auto", generator: torch.Generator | None = None
    ) -> Refinement:
        """``branch``: ``auto`` (the classifier decides per track), ``static`` or ``dynamic`` (training)."""
        init = _init_boxes(batch)
        b, t = batch.mask.shape
        if branch == "auto":
            dynamic = self.is_dynamic(batch, init)
        else:
            dynamic = torch.full((b,), branch == "dynamic", dtype=torch.bool, device=init.device)
        delta = init.new_zeros(b, t, 5)
        if bool((~dynamic).any()):
            delta = torch.where(
                (~dynamic)[:, None, None], self.static(batch, init)[:, None].expand(b, t, 5), delta
            )
        if bool(dynamic.any()):
            delta = torch.where(dynamic[:, None, None], self.dynamic(batch, init, generator), delta)
        m = batch.mask[..., None].to(init.dtype)
        n = m.sum(dim=1).clamp(min=1.0)
        mean = (init * m).sum(dim=1) / n  # (B, 7): the static branch's reference size
        lw_static = mean[:, None, 3:5].expand(b, t, 2)
        lw = torch.where(dynamic[:, None, None], init[..., 3:5], lw_static) + delta[..., 3:5]
        mid = (batch.lengths // 2).clamp(min=0)
        ref = init[torch.arange(b), mid][:, None].expand(b, t, 7)  # the static box is the middle box moved
        base = torch.where(dynamic[:, None, None], init, ref)
        refined = torch.stack(
            [
                base[..., 0] + delta[..., 0],
                base[..., 1] + delta[..., 1],
                init[..., 2],
                lw[..., 0].clamp(min=0.1),
                lw[..., 1].clamp(min=0.1),
                (mean[:, 5:6]).expand(b, t),
                base[..., 6] + delta[..., 2],
            ],
            dim=-1,
        )
        return Refinement(torch.where(batch.mask[..., None], refined, init), init)
