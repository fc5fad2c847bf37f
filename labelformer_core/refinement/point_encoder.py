"""LabelFormer's object-frame point encoder (paper §3.2 "Point Cloud Encoding", supp. A "Point Encoder").

Per frame, the object points (already in that frame's object frame: x forward along the initial
box, z up from the initial box's bottom) go through

  voxelise    10 cm voxels over [-12, 12] x [-4, 4] x [-0.2, 3.0] m -> N_x x N_y x N_z
  PointNet    (dx, dy, dz, dt) to the voxel centre -> Linear 16 -> LN -> ReLU -> Linear 16,
              summed per voxel, then LN
  pillars     each non-empty voxel concatenated with a learnable z-embedding (N_z x 16) ->
              Linear 16 -> LN -> ReLU -> Linear 32 -> LN, summed along z -> BEV (N_x x N_y x 32)
  CNN         3 stem convs (first stride 2), 3 ResNet bottleneck stages (stride 2 each), an FPN
              back to 4x downsampling, a 3x3 conv to ``fpn_channels``
  readout     the feature at the map's spatial centre (the mean of the central cells)

Two computations skip work whose result is known (the values are the dense ones, to float rounding):
the first conv is computed from the non-empty pillars only (``first_conv``: an object's points fill
a few percent of the map, the rest is zero), and the last conv only at the central cells it is read at.

Frames are independent: a frame's feature depends on its points only, so batching never changes it.
The BEV map is indexed (frame, channel, x, y); x (length direction) is the long axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

# Frames per first conv + BEV-CNN pass at inference on CPU: a chunk's maps (32 x 32 x 60 x 20 floats
# at the `cpu` config, 4.9 MB) stay in cache between the memory-bound GroupNorm / ReLU / add passes,
# where a batch of 1,200 frames (184 MB) would go to memory each time; frames are independent, so
# the values are the same (``python benchmarks/refiner_speed.py`` times it).
CPU_CHUNK_FRAMES = 32


@dataclass(frozen=True)
class PointEncoderConfig:
    voxel_m: float = 0.1
    roi_x_m: tuple[float, float] = (-12.0, 12.0)
    roi_y_m: tuple[float, float] = (-4.0, 4.0)
    roi_z_m: tuple[float, float] = (-0.2, 3.0)
    point_channels: int = 16
    pillar_channels: tuple[int, int] = (16, 32)
    stem_channels: tuple[int, int, int] = (120, 96, 96)
    stage_blocks: tuple[int, int, int] = (6, 6, 4)
    stage_channels: tuple[int, int, int] = (288, 384, 576)
    bottleneck_ratio: int = 4  # ResNet bottleneck width = out_channels / ratio (not stated in the paper)
    fpn_channels: int = 256
    gn_groups: int = 8  # GroupNorm groups (not stated in the paper)

    @property
    def grid_xyz(self) -> tuple[int, int, int]:
        """(N_x, N_y, N_z); the paper's 10 cm grid is 240 x 80 x 32 (its text says N_z = 320, a typo for 3.2 m / 10 cm)."""
        return tuple(
            int(round((hi - lo) / self.voxel_m)) for lo, hi in (self.roi_x_m, self.roi_y_m, self.roi_z_m)
        )


def _gn(cfg: PointEncoderConfig, channels: int) -> nn.GroupNorm:
    return nn.GroupNorm(math.gcd(cfg.gn_groups, channels), channels)


class ConvGNReLU(nn.Sequential):
    def __init__(self, cfg: PointEncoderConfig, cin: int, cout: int, k: int = 3, stride: int = 1) -> None:
        super().__init__(
            nn.Conv2d(cin, cout, k, stride, k // 2, bias=False), _gn(cfg, cout), nn.ReLU(inplace=True)
        )


class Bottleneck(nn.Module):
    """1x1 conv-GN-ReLU, 3x3 conv (stride)-GN-ReLU, 1x1 conv-GN-ReLU, added to the (projected) input."""

    def __init__(self, cfg: PointEncoderConfig, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        mid = max(cfg.gn_groups, cout // cfg.bottleneck_ratio)
        self.residual = nn.Sequential(
            ConvGNReLU(cfg, cin, mid, 1), ConvGNReLU(cfg, mid, mid, 3, stride), ConvGNReLU(cfg, mid, cout, 1)
        )
        self.shortcut = (
            nn.Identity()
            if stride == 1 and cin == cout
            else nn.Sequential(nn.Conv2d(cin, cout, 1, stride, bias=False), _gn(cfg, cout))
        )
        # oneDNN's x64 backward-weights of a strided 1x1 conv on a channels-last input with fewer
        # than 16 channels writes past its workspace (heap corruption, oneDNN issue #6035); a
        # channels-first input takes another kernel. Only tiny test configs have so few channels.
        self.nchw_shortcut = stride > 1 and cin < 16

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x.contiguous() if self.nchw_shortcut and x.is_cpu and torch.is_grad_enabled() else x
        return self.shortcut(s) + self.residual(x)


class PointEncoder(nn.Module):
    def __init__(self, cfg: PointEncoderConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c_pt, (c_p1, c_p2) = cfg.point_channels, cfg.pillar_channels
        self.point_mlp = nn.Sequential(
            nn.Linear(4, c_pt), nn.LayerNorm(c_pt), nn.ReLU(inplace=True), nn.Linear(c_pt, c_pt)
        )
        self.voxel_norm = nn.LayerNorm(c_pt)
        self.z_embedding = nn.Parameter(torch.randn(cfg.grid_xyz[2], c_pt) * 0.02)  # (N_z, 16)
        self.pillar_mlp = nn.Sequential(
            nn.Linear(2 * c_pt, c_p1),
            nn.LayerNorm(c_p1),
            nn.ReLU(inplace=True),
            nn.Linear(c_p1, c_p2),
            nn.LayerNorm(c_p2),
        )
        s1, s2, s3 = cfg.stem_channels
        self.stem = nn.Sequential(
            ConvGNReLU(cfg, c_p2, s1, stride=2), ConvGNReLU(cfg, s1, s2), ConvGNReLU(cfg, s2, s3)
        )
        stages, cin = [], s3
        for n, cout in zip(cfg.stage_blocks, cfg.stage_channels):
            stages.append(
                nn.Sequential(
                    *[Bottleneck(cfg, cin if i == 0 else cout, cout, 2 if i == 0 else 1) for i in range(n)]
                )
            )
            cin = cout
        self.stages = nn.ModuleList(stages)
        c4, c8, c16 = cfg.stage_channels
        # FPN as supp. A: 1x1 conv + GN on the coarser map, bilinear 2x up, added to the finer one
        self.lateral16 = nn.Sequential(nn.Conv2d(c16, c8, 1, bias=False), _gn(cfg, c8))
        self.lateral8 = nn.Sequential(nn.Conv2d(c8, c4, 1, bias=False), _gn(cfg, c4))
        self.out_conv = nn.Conv2d(c4, cfg.fpn_channels, 3, 1, 1)

    def pillars(
        self, points: torch.Tensor, frame: torch.Tensor, n_frames: int
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """points (P, 4) object frame x, y, z, t; frame (P,) in [0, n_frames) -> the non-empty pillars:
        their cells (V,) ``(frame * N_x + i) * N_y + j``, ascending, and features (V, C)."""
        cfg = self.cfg
        nx, ny, nz = cfg.grid_xyz
        lo = points.new_tensor([cfg.roi_x_m[0], cfg.roi_y_m[0], cfg.roi_z_m[0]])
        ijk = torch.floor((points[:, :3] - lo) / cfg.voxel_m).long()  # (P, 3)
        inside = ((ijk >= 0) & (ijk < torch.tensor([nx, ny, nz], device=points.device))).all(dim=1)
        points, ijk, frame = points[inside], ijk[inside], frame[inside]
        centre = lo + (ijk.to(points.dtype) + 0.5) * cfg.voxel_m
        feats = torch.cat([points[:, :3] - centre, points[:, 3:4]], dim=1)  # (P, 4) dx, dy, dz, dt
        voxel_key = ((frame * nx + ijk[:, 0]) * ny + ijk[:, 1]) * nz + ijk[:, 2]  # (P,)
        voxels, point_voxel = torch.unique(voxel_key, return_inverse=True)  # (V,), (P,)
        f = self.point_mlp(feats)  # (P, 16)
        v = self.voxel_norm(f.new_zeros(len(voxels), f.shape[1]).index_add_(0, point_voxel, f))  # (V, 16)
        v = torch.cat([v, self.z_embedding[voxels % nz]], dim=1)  # (V, 32)
        v = self.pillar_mlp(v)  # (V, C)
        cells, voxel_cell = torch.unique_consecutive(voxels // nz, return_inverse=True)  # voxels are sorted
        return cells, v.new_zeros(len(cells), v.shape[1]).index_add_(0, voxel_cell, v)  # (V',), (V', C)

    def bev(self, points: torch.Tensor, frame: torch.Tensor, n_frames: int) -> torch.Tensor:
        """The dense BEV map (F, C, N_x, N_y) of ``pillars`` (zero where no point falls)."""
        nx, ny, _ = self.cfg.grid_xyz
        cells, feats = self.pillars(points, frame, n_frames)
        bev = feats.new_zeros(n_frames * nx * ny, feats.shape[1]).index_copy_(
            0, cells, feats
        )  # (F*N_x*N_y, C)
        return bev.view(n_frames, nx, ny, -1).permute(0, 3, 1, 2)  # (F, C, N_x, N_y)

    def first_conv(self, cells: torch.Tensor, feats: torch.Tensor, n_frames: int) -> torch.Tensor:
        """The stem's first conv (3x3, stride 2, padding 1, no bias) of the BEV map, computed from its
        non-empty pillars only: pillar (i, j) adds ``W[:, :, a, b] @ f`` to output cell ((i + 1 - a) / 2,
        (j + 1 - b) / 2) where both are whole. The same values as the dense conv (to float rounding)
        at a fraction of its cost: an object's points fill a few percent of the map."""
        conv = self.stem[0][0]
        nx, ny, _ = self.cfg.grid_xyz
        ox, oy = (nx + 1) // 2, (ny + 1) // 2
        frame, i, j = cells // (nx * ny), (cells // ny) % nx, cells % ny
        out = feats.new_zeros(n_frames * ox * oy, conv.out_channels)  # (F*O_x*O_y, C')
        for a in range(3):
            for b in range(3):
                pi, pj = i + 1 - a, j + 1 - b
                sel = (
                    ((pi % 2 == 0) & (pj % 2 == 0) & (pi >= 0) & (pj >= 0) & (pi < 2 * ox) & (pj < 2 * oy))
                    .nonzero()
                    .squeeze(1)
                )
                o = (frame[sel] * ox + pi[sel] // 2) * oy + pj[sel] // 2
                out.index_add_(0, o, feats[sel] @ conv.weight[:, :, a, b].t())  # (V_ab, C) @ (C, C')
        return out.view(n_frames, ox, oy, -1).permute(0, 3, 1, 2)  # (F, C', O_x, O_y)

    def forward(self, points: torch.Tensor, frame: torch.Tensor, n_frames: int) -> torch.Tensor:
        """-> per-frame point feature (F, fpn_channels)."""
        cells, feats = self.pillars(points, frame, n_frames)
        chunk = CPU_CHUNK_FRAMES if points.device.type == "cpu" and not self.training else n_frames
        if n_frames <= chunk:
            return self.cnn(self.first_conv(cells, feats, n_frames))
        nx, ny, _ = self.cfg.grid_xyz
        starts = list(range(0, n_frames, chunk))
        # cells ascend, frame-major: each chunk's pillars are one slice
        bounds = torch.searchsorted(cells, torch.tensor([*starts, n_frames], device=cells.device) * nx * ny)
        return torch.cat(
            [
                self.cnn(self.first_conv(cells[lo:hi] - s * nx * ny, feats[lo:hi], min(chunk, n_frames - s)))
                for s, lo, hi in zip(starts, bounds[:-1].tolist(), bounds[1:].tolist())
            ]
        )  # (F, D')

    def cnn(self, x: torch.Tensor) -> torch.Tensor:
        """The first conv's output (F, s1, N_x/2, N_y/2) -> per-frame feature (F, fpn_channels)."""
        _, norm, relu = self.stem[0]
        x = self.stem[1:](relu(norm(x)))  # (F, s3, N_x/2, N_y/2)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)  # 4x, 8x, 16x
        f4, f8, f16 = feats
        f8 = f8 + F.interpolate(self.lateral16(f16), size=f8.shape[-2:], mode="bilinear", align_corners=False)
        f4 = f4 + F.interpolate(self.lateral8(f8), size=f4.shape[-2:], mode="bilinear", align_corners=False)
        return centre_conv_feature(self.out_conv, f4)  # (F, D'): out_conv(f4) read at the centre


def _centre_slices(h: int, w: int) -> tuple[slice, slice]:
    """The 1 or 2 central rows and columns of an (h, w) map."""
    return slice((h - 1) // 2, h // 2 + 1), slice((w - 1) // 2, w // 2 + 1)


def centre_feature(fmap: torch.Tensor) -> torch.Tensor:
    """(F, C, H, W) -> (F, C): the value at the exact spatial centre (mean of the 1, 2 or 4 central cells)."""
    rows, cols = _centre_slices(*fmap.shape[-2:])
    return fmap[:, :, rows, cols].mean(dim=(2, 3))


def centre_conv_feature(conv: nn.Conv2d, fmap: torch.Tensor) -> torch.Tensor:
    """``centre_feature(conv(fmap))`` for a stride-1 'same' conv, computed on the central cells only:
    the conv runs on the (zero-padded) patch those cells see, not on the whole map."""
    k, p = conv.kernel_size[0], conv.padding[0]
    rows, cols = _centre_slices(*fmap.shape[-2:])
    patch = F.pad(fmap, (p, p, p, p))[:, :, rows.start : rows.stop - 1 + k, cols.start : cols.stop - 1 + k]
    return F.conv2d(patch, conv.weight, conv.bias).mean(dim=(2, 3))  # (F, C', 1|2, 1|2) -> (F, C')
