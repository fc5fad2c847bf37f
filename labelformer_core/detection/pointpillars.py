"""A multi-frame PointPillars-style BEV vehicle detector in plain PyTorch.

Points of the current sweep and its 4 past / 4 future sweeps, all in the current ego frame, each
with its time offset ``dt`` (s) as a feature (paper supp. A), go through:

  pillar feature net  per point (x, y, z, intensity, dt, |dt|, dx_p, dy_p) -> Linear -> BN -> ReLU,
                      max over each pillar (scatter) -> BEV map (B, C, H, W); computed as
                      max(0, max_p BN(Linear(p))), the same value without a per-point ReLU
  backbone            three conv stages (stride 2, 2, 2), each a strided 3x3 conv + 3x3 convs
  neck                each stage upsampled to stride 2 and concatenated (as PointPillars' RPN)
  head                CenterPoint-style: a vehicle-centre heatmap and per-cell regression of
                      (dx, dy, z, log l, log w, log h) and the heading: ``yaw_head="axis_dir"``
                      regresses the box axis as (sin 2 yaw, cos 2 yaw), unambiguous for a
                      front-back symmetric shape, plus two direction logits (cos yaw > 0,
                      sin yaw > 0); ``"sincos"`` (the earlier checkpoints) regresses (sin, cos yaw),
                      which averages to nothing when headings come from the full circle

With ``ground_window_m`` > 0 (``ground_shift``), every height the network sees is relative to the
local ground, the lowest returns around each pillar (referred to the ego's own ground, so a level
scene reads as before): a car on a street that climbs or dips ahead looks as it would on level
ground, and the box's z is regressed above that ground and the ground added back.

Decoding takes heatmap peaks (3x3 max-pool), then rotated NMS. The BEV grid is x forward
(rows of W) and y left (rows of H) over ``roi_x_m`` x ``roi_y_m``.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from labelformer_core.geometry.nms import rotated_nms

# x, y, z, intensity, dt, |dt|, dx and dy to the pillar centre. |dt| lets the max over a pillar say how
# close to the current sweep its points are, which locates fast movers inside their 9-sweep streak.
POINT_FEATURES = 8
REG_CHANNELS = 8  # dx, dy, z, log l, log w, log h, and sin, cos of yaw ("sincos") or of 2 yaw ("axis_dir")
DIRECTION_CHANNELS = 2  # "axis_dir": logits of cos yaw > 0 and sin yaw > 0
EVAL_CHUNK_POINTS = 8192  # points per chunk of the inference pillar scatter (fits the features in L2)


@dataclass(frozen=True)
class DetectorConfig:
    roi_x_m: tuple[float, float] = (-60.0, 80.0)  # paper: (-125, 200); smaller on CPU
    roi_y_m: tuple[float, float] = (-40.0, 40.0)  # paper: (-50, 50)
    roi_z_m: tuple[float, float] = (-2.0, 4.0)
    pillar_m: float = 0.4
    pillar_channels: int = 32
    stage_channels: tuple[int, int, int] = (32, 64, 128)
    stage_depth: tuple[int, int, int] = (2, 3, 3)
    neck_channels: int = 64
    past_frames: int = 4
    future_frames: int = 4
    context_stride: int = 2  # keep every n-th point of the context (non-current) sweeps
    score_threshold: float = 0.1
    max_detections: int = 200
    nms_iou: float = 0.1
    yaw_head: str = "sincos"  # "axis_dir" for the shipped detectors; "sincos": earlier checkpoints
    # > 0: heights relative to the local ground (``ground_shift``): the lowest returns within this
    # square window (m) around each pillar; 0: the ego frame's z as it is (earlier checkpoints)
    ground_window_m: float = 0.0
    ground_ref_z_m: float = -0.37  # the ego frame's ground under the ego (AV2: below the rear axle)
    ground_max_shift_m: float = 3.0  # the local ground's shift from it is clamped to +- this

    def __post_init__(self) -> None:
        if self.yaw_head not in ("sincos", "axis_dir"):
            raise ValueError(f"yaw_head must be 'sincos' or 'axis_dir', got {self.yaw_head!r}")
        if not 0.0 <= self.ground_window_m <= 20.0 or not self.ground_max_shift_m > 0:
            raise ValueError(
                f"ground_window_m must be in [0, 20] and ground_max_shift_m > 0, got "
                f"{self.ground_window_m} and {self.ground_max_shift_m}"
            )

    @property
    def head_channels(self) -> int:
        return REG_CHANNELS + (DIRECTION_CHANNELS if self.yaw_head == "axis_dir" else 0)

    @property
    def grid_hw(self) -> tuple[int, int]:
        h = int(round((self.roi_y_m[1] - self.roi_y_m[0]) / self.pillar_m))
        w = int(round((self.roi_x_m[1] - self.roi_x_m[0]) / self.pillar_m))
        return h, w

    @property
    def out_stride(self) -> int:
        return 2


# The two first-stage detectors of every refinement table (the paper's PointPillars and VoxelNeXt roles).
# Weak: the CPU default, coarse grid, every 3rd point of the context sweeps (benchmarks/detector_speed.py).
# Both read heights above the local ground over 8.5 m (the knee of the recall on the procedural
# tuning snippets over windows of 3.5-12.5 m; docs/results.md).
WEAK = DetectorConfig(
    pillar_m=0.5,
    pillar_channels=24,
    stage_channels=(24, 48, 96),
    stage_depth=(1, 2, 2),
    neck_channels=32,
    context_stride=3,
    yaw_head="axis_dir",
    ground_window_m=8.5,
)
# Strong: finer grid, wider and deeper, denser context.
STRONG = DetectorConfig(
    pillar_m=0.4,
    pillar_channels=32,
    stage_channels=(32, 64, 128),
    stage_depth=(2, 2, 2),
    neck_channels=48,
    context_stride=2,
    yaw_head="axis_dir",
    ground_window_m=8.5,
)


def detector_config(name: str) -> DetectorConfig:
    """``weak`` or ``strong``: the two first-stage detectors of every refinement table."""
    if name == "weak":
        return WEAK
    if name == "strong":
        return STRONG
    raise ValueError(f"unknown detector config '{name}' (weak, strong)")


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


def _window(x: torch.Tensor, k: int, reduce: str) -> torch.Tensor:
    """(B, H, W) -> the ``reduce`` ("amax" or "amin") over the k x k window around each cell, what lies
    beyond the edges left out: a column pass, then a row pass over strided views (2k comparisons a
    cell; ``max_pool2d`` over one channel is several times slower on a CPU)."""
    fill = float("-inf") if reduce == "amax" else float("inf")
    p = k // 2
    cols = F.pad(x, (0, 0, p, p), value=fill).unfold(1, k, 1)  # (B, H, W, k)
    x = cols.amax(-1) if reduce == "amax" else cols.amin(-1)
    rows = F.pad(x, (p, p), value=fill).unfold(2, k, 1)  # (B, H, W, k)
    return rows.amax(-1) if reduce == "amax" else rows.amin(-1)


def ground_shift(
    z: torch.Tensor, cell: torch.Tensor, batch_size: int, cfg: DetectorConfig
) -> tuple[torch.Tensor, torch.Tensor]:
    """Points' z (P,) and pillars (P,) (``pillar_cells``) -> per pillar (B, 1, H, W) and per point
    (P,): the local ground's height above ``cfg.ground_ref_z_m`` (0 where no point lies within the
    window), clamped to +- ``cfg.ground_max_shift_m``.

    The local ground is the lowest return within ``cfg.ground_window_m`` (a square of pillars)
    around the pillar: wide enough to reach past a car's sides to the ground beside it, where the
    car hides the ground under itself. Each pillar's lowest return is first lifted to the highest
    of those in its 3 x 3 neighbourhood, so an isolated low return (a stray point below the
    ground) does not pull a whole window down.
    """
    h, w = cfg.grid_hw
    low = z.new_full((batch_size * h * w,), float("-inf"))  # empty: -inf, ignored by the max
    low.scatter_reduce_(0, cell, z, reduce="amin", include_self=False)
    lifted = _window(low.view(batch_size, h, w), 3, "amax")  # (B, H, W); -inf where the 3 x 3 is empty
    lifted.masked_fill_(lifted == float("-inf"), float("inf"))
    k = max(1, int(round(cfg.ground_window_m / cfg.pillar_m))) | 1  # pillars across, odd
    ground = _window(lifted, k, "amin")  # (B, H, W); +inf where the window is empty
    shift = (ground - cfg.ground_ref_z_m).masked_fill_(~torch.isfinite(ground), 0.0)
    shift = shift.clamp_(-cfg.ground_max_shift_m, cfg.ground_max_shift_m).unsqueeze(1)  # (B, 1, H, W)
    return shift, shift.reshape(-1)[cell]


def pillar_cells(points: torch.Tensor, batch_index: torch.Tensor, cfg: DetectorConfig) -> tuple:
    """Points (P, F), (P,) -> (points, batch_index, ix, iy, cell) of those inside the grid, each
    point's pillar column, row and flat index ``(b * H + iy) * W + ix``."""
    h, w = cfg.grid_hw
    ix = torch.floor((points[:, 0] - cfg.roi_x_m[0]) / cfg.pillar_m).long()
    iy = torch.floor((points[:, 1] - cfg.roi_y_m[0]) / cfg.pillar_m).long()
    inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)  # callers crop to the ROI; this guards the edges
    if not bool(inside.all()):
        points, ix, iy, batch_index = points[inside], ix[inside], iy[inside], batch_index[inside]
    return points, batch_index, ix, iy, (batch_index * h + iy) * w + ix


class PillarFeatureNet(nn.Module):
    """Per-point Linear + BN + ReLU, then a max over the points of each pillar, scattered to the BEV grid.

    ReLU is monotone, so ``max_p ReLU(y_p) = ReLU(max_p y_p)``; scattering into a zero-filled grid
    with ``include_self`` gives ``max(0, max_p y_p)``, i.e. the ReLU, for free and 0 for empty pillars.
    """

    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.linear = nn.Linear(POINT_FEATURES, cfg.pillar_channels, bias=False)
        self.norm = nn.BatchNorm1d(cfg.pillar_channels)
        # ``freeze``'s precomputed inference terms (not saved: they follow from the weights)
        self.register_buffer("frozen_w_p", None, persistent=False)
        self.register_buffer("frozen_centre_term", None, persistent=False)

    def forward(
        self, points: torch.Tensor, batch_index: torch.Tensor, batch_size: int
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """points (P, 5) x, y, z, intensity, dt; batch_index (P,) -> BEV (B, C, H, W) and, with
        ``cfg.ground_window_m``, the local ground its heights are taken above (``ground_shift``,
        (B, 1, H, W)), else None."""
        cfg = self.cfg
        h, w = cfg.grid_hw
        points, batch_index, ix, iy, cell = pillar_cells(points, batch_index, cfg)
        shift, z_shift = None, None
        if cfg.ground_window_m > 0:
            shift, z_shift = ground_shift(points[:, 2].contiguous(), cell, batch_size, cfg)
        if self.training:
            cx = cfg.roi_x_m[0] + (ix.to(points.dtype) + 0.5) * cfg.pillar_m
            cy = cfg.roi_y_m[0] + (iy.to(points.dtype) + 0.5) * cfg.pillar_m
            feats = torch.cat(
                [points, points[:, 4:5].abs(), (points[:, 0] - cx)[:, None], (points[:, 1] - cy)[:, None]],
                dim=1,
            )  # (P, 8)
            if z_shift is not None:
                feats[:, 2] -= z_shift
            f = self.norm(self.linear(feats))  # (P, C); the ReLU happens in the scatter below
            bev = f.new_zeros(batch_size * h * w, f.shape[1])
            bev.scatter_reduce_(0, cell[:, None].expand_as(f), f, reduce="amax", include_self=True)
        else:
            bev = self._eval_scatter(points, cell, batch_size * h * w, z_shift)
        bev = bev.view(batch_size, h, w, -1).permute(0, 3, 1, 2)  # (B, C, H, W), channels-last in memory
        return bev, shift

    def _eval_scatter(
        self, points: torch.Tensor, cell: torch.Tensor, n_cells: int, z_shift: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The same pillar features with BN folded into the linear and the pillar-centre terms moved out.

        With BN as ``a * y + b`` folded into ``W``: ``W [p, p_xy - c] = (W_p + W_xy) p - W_xy c``, and
        ``c`` is constant within a pillar, so the max over a pillar's points is taken of ``(W_p + W_xy) p``
        (6 inputs: p and |dt|) and ``b - W_xy c`` is added once per cell; empty cells stay at -inf until
        the final ReLU makes them 0. The points go through in chunks, so each chunk's features are
        scattered while they are still in cache (~30 % faster than one (P, C) pass, the same maxima).
        """
        frozen = self.frozen_w_p is not None
        w_p, centre_term = (self.frozen_w_p, self.frozen_centre_term) if frozen else self._terms()
        h, w = self.cfg.grid_hw
        bev = points.new_full((n_cells, w_p.shape[0]), float("-inf"))
        feats = torch.cat([points, points[:, 4:5].abs()], dim=1)  # (P, 6)
        if z_shift is not None:
            feats[:, 2] -= z_shift  # heights above the local ground
        for start in range(0, len(points), EVAL_CHUNK_POINTS):
            f = feats[start : start + EVAL_CHUNK_POINTS] @ w_p.t()  # (p, 6) @ (6, C) -> (p, C)
            idx = cell[start : start + EVAL_CHUNK_POINTS, None].expand_as(f)
            bev.scatter_reduce_(0, idx, f, reduce="amax", include_self=True)
        bev = bev.view(-1, h * w, w_p.shape[0]) + centre_term  # (B, H*W, C)
        return bev.clamp_min_(0.0).view(n_cells, -1)

    def _terms(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(C, 6) point weights with BN folded in, (H*W, C) each cell's bias minus its centre's term."""
        cfg = self.cfg
        h, w = cfg.grid_hw
        weight, bias = _folded_linear(self.linear, self.norm)  # (C, 8), (C,)
        w_xy = weight[:, 6:8]  # (C, 2)
        w_p = weight[:, :6].clone()
        w_p[:, :2] += w_xy
        cells = torch.arange(h * w, device=weight.device)
        cx = cfg.roi_x_m[0] + ((cells % w).to(weight.dtype) + 0.5) * cfg.pillar_m
        cy = cfg.roi_y_m[0] + ((cells // w).to(weight.dtype) + 0.5) * cfg.pillar_m
        return w_p, bias - torch.stack([cx, cy], dim=1) @ w_xy.t()  # (H*W, C)

    def freeze(self) -> None:
        """For an inference-only copy: compute ``_terms`` once (buffers, so ``.to(device)`` moves them);
        they would go stale if the weights were trained afterwards."""
        with torch.no_grad():
            self.frozen_w_p, self.frozen_centre_term = self._terms()


def _folded_linear(linear: nn.Linear, norm: nn.BatchNorm1d) -> tuple[torch.Tensor, torch.Tensor]:
    """Eval-mode ``norm(linear(x))`` as ``x @ W.T + b``."""
    scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)  # (C,)
    return linear.weight * scale[:, None], norm.bias - norm.running_mean * scale


class PointPillars(nn.Module):
    def __init__(self, cfg: DetectorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.pfn = PillarFeatureNet(cfg)
        stages, cin = [], cfg.pillar_channels
        for cout, depth in zip(cfg.stage_channels, cfg.stage_depth):
            stages.append(nn.Sequential(_conv(cin, cout, 2), *[_conv(cout, cout) for _ in range(depth)]))
            cin = cout
        self.stages = nn.ModuleList(stages)
        self.ups = nn.ModuleList(
            [
                nn.Sequential(
                    nn.ConvTranspose2d(c, cfg.neck_channels, 2**i, 2**i, bias=False),
                    nn.BatchNorm2d(cfg.neck_channels),
                    nn.ReLU(inplace=True),
                )
                if i > 0
                else nn.Sequential(
                    nn.Conv2d(c, cfg.neck_channels, 1, bias=False),
                    nn.BatchNorm2d(cfg.neck_channels),
                    nn.ReLU(inplace=True),
                )
                for i, c in enumerate(cfg.stage_channels)
            ]
        )
        neck = cfg.neck_channels * len(cfg.stage_channels)
        self.shared = _conv(neck, cfg.neck_channels)
        self.heatmap = nn.Conv2d(cfg.neck_channels, 1, 1)
        self.regression = nn.Conv2d(cfg.neck_channels, cfg.head_channels, 1)
        nn.init.constant_(self.heatmap.bias, -2.19)  # prior probability 0.1 (CenterNet)

    def forward(
        self, points: torch.Tensor, batch_index: torch.Tensor, batch_size: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """-> heatmap logits (B, 1, H/2, W/2), regression (B, cfg.head_channels, H/2, W/2).

        With ``cfg.ground_window_m``, the pillars see heights above the local ground and the z
        regressed is the box's above it, the local ground (at the output's stride) added back."""
        x, shift = self.pfn(points, batch_index, batch_size)  # (B, C, H, W), (B, 1, H, W) or None
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)  # strides 2, 4, 8
        size = feats[0].shape[-2:]
        neck = torch.cat(
            [up(f)[..., : size[0], : size[1]] for up, f in zip(self.ups, feats)], dim=1
        )  # (B, 3N, H/2, W/2)
        shared = self.shared(neck)
        reg = self.regression(shared)  # (B, head_channels, H/2, W/2)
        if shift is not None:
            s = F.avg_pool2d(shift, self.cfg.out_stride)  # (B, 1, H/2, W/2)
            s = s[..., : reg.shape[-2], : reg.shape[-1]]
            reg = torch.cat([reg[:, :2], reg[:, 2:3] + s, reg[:, 3:]], dim=1)
        return self.heatmap(shared), reg

    def fused(self) -> PointPillars:
        """An inference copy: every BatchNorm folded into the conv before it, channels-last convs (same outputs)."""
        model = copy.deepcopy(self).eval()
        for seq in model.modules():
            if isinstance(seq, nn.Sequential) and len(seq) == 3 and isinstance(seq[1], nn.BatchNorm2d):
                transpose = isinstance(seq[0], nn.ConvTranspose2d)
                seq[0] = fuse_conv_bn_eval(seq[0], seq[1], transpose=transpose)
                seq[1] = nn.Identity()
        model.pfn.freeze()
        return model.to(memory_format=torch.channels_last)  # the pillar scatter already yields NHWC


def crop_to_roi(points: np.ndarray, cfg: DetectorConfig) -> torch.Tensor:
    """(P, F) float32 points -> a tensor of those inside the region of interest (and strictly inside
    the grid), in their order. The mask is built in place and the rows gathered by index (about
    1.7x faster than a boolean mask over a (P, 5) tensor's strided columns)."""
    eps = 1e-4
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    m = x >= cfg.roi_x_m[0]
    m &= x < cfg.roi_x_m[1] - eps
    m &= y >= cfg.roi_y_m[0]
    m &= y < cfg.roi_y_m[1] - eps
    m &= z >= cfg.roi_z_m[0]
    m &= z <= cfg.roi_z_m[1]
    return torch.from_numpy(np.take(points, np.flatnonzero(m), axis=0))


def decode_yaw(r: torch.Tensor, cfg: DetectorConfig) -> torch.Tensor:
    """(C, N) regression at the peaks -> (N,) yaw. ``axis_dir``: the axis from (sin 2 yaw, cos 2 yaw),
    then of its two headings the one that agrees with the direction logits (each sign weighs by how
    far from 0 the heading's cos / sin is, so neither flips near its own boundary)."""
    if cfg.yaw_head == "sincos":
        return torch.atan2(r[6], r[7])
    axis = 0.5 * torch.atan2(r[6], r[7])  # (N,) in (-pi/2, pi/2]
    vote = torch.cos(axis) * torch.tanh(r[8] / 2) + torch.sin(axis) * torch.tanh(r[9] / 2)  # 2 sigmoid - 1
    yaw = torch.where(vote >= 0, axis, axis + torch.pi)
    return torch.atan2(torch.sin(yaw), torch.cos(yaw))  # in (-pi, pi]


def decode(
    heatmap: torch.Tensor, regression: torch.Tensor, cfg: DetectorConfig
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Heatmap peaks -> per batch item (boxes (N, 7) ego frame, scores (N,)) after rotated NMS."""
    prob = torch.sigmoid(heatmap)  # (B, 1, h, w)
    peaks = prob * (F.max_pool2d(prob, 3, 1, 1) == prob)
    out = []
    b, _, h, w = prob.shape
    cell = cfg.pillar_m * cfg.out_stride
    for i in range(b):
        flat = peaks[i, 0].reshape(-1)
        k = min(cfg.max_detections, flat.numel())
        scores, idx = torch.topk(flat, k)
        keep = scores >= cfg.score_threshold
        scores, idx = scores[keep], idx[keep]
        r = regression[i].reshape(cfg.head_channels, -1)[:, idx]  # (C, N)
        row, col = idx // w, idx % w
        x = cfg.roi_x_m[0] + (col.to(r.dtype) + r[0]) * cell
        y = cfg.roi_y_m[0] + (row.to(r.dtype) + r[1]) * cell
        size = torch.exp(r[3:6].clamp(-3.0, 3.5))
        yaw = decode_yaw(r, cfg)
        boxes = (
            torch.stack([x, y, r[2], size[0], size[1], size[2], yaw], dim=1)
            .detach()
            .cpu()
            .numpy()
            .astype(np.float64)
        )
        s = scores.detach().cpu().numpy().astype(np.float64)
        kept = rotated_nms(boxes[:, [0, 1, 3, 4, 6]], s, cfg.nms_iou)
        out.append((boxes[kept], s[kept]))
    return out


def config_to_dict(cfg: DetectorConfig) -> dict:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(cfg).items()}


def config_from_dict(d: dict) -> DetectorConfig:
    """A checkpoint's config; keys it predates take their defaults (``yaw_head``: "sincos")."""
    return DetectorConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
