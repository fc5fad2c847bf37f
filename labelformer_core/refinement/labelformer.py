"""LabelFormer (paper §3.2, supp. A): refine a whole object trajectory with one transformer.

    flip vote        headings inconsistent with the majority are turned by 180 deg
    box encoder      a_i = Linear(x, y, l, w, yaw)                                 (D,)
                     (``motion_frames``: also the track's velocity about frame i, in box i's frame)
    point encoder    object-frame points of frame i -> p_i (point_encoder.py)       (D',)
                     (``static_points_window``: a parked car's frame i also sees its neighbours')
    fusion           f_i = a_i + MLP(p_i)                                           (D,)
    L blocks         pre-norm: h' = g + MHA(LN(g)) with ALiBi bias -m|i - j|, key padding mask
                     g  = h' + FFN(LN(h')), FFN 256 -> 512 -> 256, dropout 0.1
                     (``residual="normed"``: the paper's equations as printed, h' = LN(g) + MHA(LN(g)),
                     which put a LayerNorm on the residual stream itself; see ``Block``)
    decoders         per frame (dx, dy, dyaw) = MLP(g_i); (dl, dw) = MLP(mean_i g_i)
    output           x + dx, y + dy, yaw + dyaw; one size mean(l) + dl, mean(w) + dw for all frames;
                     z per frame and h = mean(h) are kept from the initialisation

Every frame is encoded on its own and attention is masked to the track's real frames, so a track
gives the same output alone or in a padded batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import torch
import torch.nn.functional as F
from torch import nn

from labelformer_core.geometry.iou import aligned_bev_iou
from labelformer_core.refinement.batch import SWEEP_PERIOD_S, TrackBatch, centred_windows
from labelformer_core.refinement.point_encoder import PointEncoder, PointEncoderConfig
from labelformer_core.tracking.smoothing import SmoothConfig

STATIC_TRAVEL_M, STATIC_END_FRAMES = SmoothConfig().static_max_travel_m, SmoothConfig().end_frames


@dataclass(frozen=True)
class LabelFormerConfig:
    d_model: int = 256
    n_heads: int = 4
    n_blocks: int = 6
    ffn_dim: int = 512
    dropout: float = 0.1
    points: PointEncoderConfig = field(default_factory=PointEncoderConfig)
    # ablations (paper Table 3, supp. Tables 6-7); the defaults are the paper's model
    use_boxes: bool = True
    use_points: bool = True
    mixer: str = "attention"  # "attention" | "mlp" (supp. Table 6: f_i + MLP(mean_j f_j), n_blocks layers)
    positions: str = "alibi"  # "alibi" | "absolute" (sinusoidal frame-index embedding)
    window: int = 0  # > 0: the windowed ablation, each frame refined from the `window` frames around it
    residual: str = "identity"  # "identity" (pre-norm, g + f(LN g)) | "normed" (LN(g) + f(LN g), as printed)
    # > 0: each frame of a static track also sees the points of the frames this far either side
    # (``pool_static_points``); 0: every frame its own sweep's points, as the paper
    static_points_window: int = 0
    static_points_max: int = 2048  # a pooled frame's points, evenly thinned to at most this many
    # each k: the box encoder also sees the velocity from frame i - k to frame i + k (``box_motion``);
    # (): the 5 box parameters alone, as the paper (the ``cpu`` config: gaps 2, 5, 10, 20)
    motion_frames: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.d_model % self.n_heads:
            raise ValueError(f"d_model {self.d_model} is not divisible by n_heads {self.n_heads}")
        if self.mixer not in ("attention", "mlp") or self.positions not in ("alibi", "absolute"):
            raise ValueError(
                f"mixer must be attention|mlp and positions alibi|absolute, got {self.mixer}, {self.positions}"
            )
        if self.residual not in ("identity", "normed"):
            raise ValueError(f"residual must be identity|normed, got {self.residual}")
        if not (self.use_boxes or self.use_points):
            raise ValueError("LabelFormer needs box or point features (or both)")
        if self.static_points_window < 0:
            raise ValueError(f"static_points_window must be >= 0, got {self.static_points_window}")
        if self.static_points_max < 1:
            raise ValueError(f"static_points_max must be >= 1, got {self.static_points_max}")
        if any(int(k) < 1 for k in self.motion_frames):
            raise ValueError(f"motion_frames must be >= 1 each, got {self.motion_frames}")
        if self.window > 0 and self.motion_frames:
            raise ValueError(
                f"motion_frames {self.motion_frames} with window {self.window}: a windowed model refines each "
                "frame from its window alone, and the velocity of a frame near the window's edge would see past it"
            )


PAPER = LabelFormerConfig()
CPU = LabelFormerConfig(
    d_model=128,
    n_heads=4,
    n_blocks=6,
    ffn_dim=256,
    points=PointEncoderConfig(
        voxel_m=0.2,
        stem_channels=(32, 32, 32),
        stage_blocks=(1, 1, 1),
        stage_channels=(48, 64, 96),
        fpn_channels=64,
    ),
    motion_frames=(2, 5, 10, 20),
)


def flip_vote(yaw: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, T) headings -> the same with those against each track's majority direction turned by pi.

    The majority is taken over the sign of cos(yaw_i - yaw_ref), yaw_ref the track's middle frame;
    a tie keeps the middle frame's direction.
    """
    mid = (mask.sum(dim=1) // 2).clamp(min=0)  # (B,)
    ref = yaw.gather(1, mid[:, None])  # (B, 1)
    agree = torch.cos(yaw - ref) >= 0  # (B, T)
    votes = torch.where(mask, torch.where(agree, 1, -1), 0).sum(dim=1, keepdim=True)  # (B, 1)
    majority_agrees = votes >= 0
    flip = (agree != majority_agrees) & mask
    out = torch.where(flip, yaw + math.pi, yaw)
    return torch.atan2(torch.sin(out), torch.cos(out))


def stays_put(xy: torch.Tensor, mask: torch.Tensor, max_travel_m: float, end_frames: int) -> torch.Tensor:
    """(B, T, 2) centres, (B, T) mask -> (B,) bool: the mean centre of a track's first ``end_frames``
    real frames lies less than ``max_travel_m`` from that of its last ones (the tracker's static rule,
    ``tracking/smoothing.py``, on padded tracks)."""
    length = mask.sum(dim=1, keepdim=True)  # (B, 1)
    k = length.clamp(max=end_frames)  # (B, 1)
    idx = torch.arange(mask.shape[1], device=mask.device)[None]  # (1, T)
    first, last = (idx < k).to(xy.dtype), ((idx >= length - k) & (idx < length)).to(xy.dtype)  # (B, T)
    n = k.clamp(min=1).to(xy.dtype)  # (B, 1)
    travel = ((xy * last[..., None]).sum(dim=1) - (xy * first[..., None]).sum(dim=1)) / n  # (B, 2)
    return (travel.norm(dim=-1) < max_travel_m) & (length[:, 0] > 0)


def box_motion(
    boxes: torch.Tensor, mask: torch.Tensor, frames: tuple[int, ...], sweep_period_s: float = SWEEP_PERIOD_S
) -> torch.Tensor:
    """(B, T, 7) boxes, (B, T) mask -> (B, T, 2K): for each k of ``frames``, the velocity (m/s) from
    frame i - k to frame i + k (both clamped to the track's real frames), along and across box i's
    heading; 0 where the clamped frames coincide (a one-frame track).

    ALiBi's bias -m|i - j| is the same for a frame's past and future neighbours, and the box encoding
    is linear in absolute positions, so the direction of travel, which gives a moving car's heading
    and its across-heading offset better than one sweep's points, is left for attention to find from
    content alone; 3DAL's dynamic branch sees its window's boxes relative to the frame it refines."""
    b, t = mask.shape
    last = (mask.sum(dim=1, keepdim=True) - 1).clamp(min=0)  # (B, 1)
    idx = torch.arange(t, device=mask.device)[None]  # (1, T)
    xy = boxes[..., :2]  # (B, T, 2)
    c, s = torch.cos(boxes[..., 6]), torch.sin(boxes[..., 6])  # (B, T)
    out = []
    for k in frames:
        fwd = torch.minimum(idx + k, last).expand(b, t)  # (B, T)
        bwd = torch.minimum((idx - k).clamp(min=0), last).expand(b, t)
        span_s = ((fwd - bwd) * sweep_period_s).to(xy.dtype)  # (B, T)
        d = xy.gather(1, fwd[..., None].expand(b, t, 2)) - xy.gather(1, bwd[..., None].expand(b, t, 2))
        v = torch.where(
            span_s[..., None] > 0, d / span_s.clamp(min=sweep_period_s)[..., None], 0.0
        )  # (B, T, 2)
        out += [c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]]
    return torch.stack(out, dim=-1)  # (B, T, 2K)


def pool_static_points(
    points: torch.Tensor,
    slot: torch.Tensor,
    boxes: torch.Tensor,
    mask: torch.Tensor,
    half_window: int,
    max_points: int,
    sweep_period_s: float = SWEEP_PERIOD_S,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Trajectory-frame points (P, 4) of slots b * T + t -> (P', 4), (P',): on the tracks whose
    initial boxes (B, T, 7) stay put, every point also joins the ``half_window`` frames either side
    of its own, re-timed to that frame's sweep (t + k * sweep period, k frames on). So that a frame
    holds at most ``max_points``, each of those tracks' frames first gives at most
    ``max_points // (2 * half_window + 1)`` of its points, evenly over its list.

    A parked car does not move in the trajectory frame, so its neighbouring sweeps' returns fall on
    the same surfaces and fill in one sweep's sparse view: 3DAL's static branch aggregates all
    frames' points the same way. Moving tracks keep their points as they are."""
    b, t = mask.shape
    static = stays_put(boxes[..., :2], mask, STATIC_TRAVEL_M, STATIC_END_FRAMES)  # (B,)
    if len(slot) > 1 and not bool((slot[1:] >= slot[:-1]).all()):  # collate writes them in slot order
        order = torch.argsort(slot, stable=True)
        points, slot = points[order], slot[order]
    share = max(1, max_points // (2 * half_window + 1))
    counts = torch.bincount(slot, minlength=b * t)  # (B*T,)
    rank = torch.arange(len(slot), device=slot.device) - (counts.cumsum(0) - counts)[slot]  # (P,)
    n = counts[slot]
    thin = static[slot // t] & (n > share)
    keep = ~thin | ((rank * share) // n != ((rank - 1) * share) // n)  # evenly spaced, ``share`` of them
    points, slot = points[keep], slot[keep]
    on_static = static[slot // t]  # (P,)
    src_points, src_slot = points[on_static], slot[on_static]  # only a static track's points are copied
    pt_t, length = src_slot % t, mask.sum(dim=1)[src_slot // t]  # (S,) each
    out_points, out_slot = [points], [slot]
    for k in (*range(-half_window, 0), *range(1, half_window + 1)):
        dest = pt_t + k
        join = (dest >= 0) & (dest < length)  # (S,)
        moved = src_points[join].clone()
        moved[:, 3] += k * sweep_period_s
        out_points.append(moved)
        out_slot.append(src_slot[join] + k)
    return torch.cat(out_points), torch.cat(out_slot)


def alibi_slopes(n_heads: int) -> torch.Tensor:
    """ALiBi's geometric per-head slopes 2^(-8 h / H), h = 1..H (Press et al. 2022)."""
    return torch.tensor([2.0 ** (-8.0 * (h + 1) / n_heads) for h in range(n_heads)])


def to_object_frame(points: torch.Tensor, slot: torch.Tensor, boxes: torch.Tensor) -> torch.Tensor:
    """Trajectory-frame points (P, 4) -> each one's frame's box frame: x along the box, z from its bottom."""
    b = boxes.reshape(-1, 7)[slot]  # (P, 7)
    c, s = torch.cos(b[:, 6]), torch.sin(b[:, 6])
    dx, dy = points[:, 0] - b[:, 0], points[:, 1] - b[:, 1]
    return torch.stack(
        [c * dx + s * dy, -s * dx + c * dy, points[:, 2] - (b[:, 2] - b[:, 5] / 2), points[:, 3]], dim=1
    )


class Block(nn.Module):
    """One pre-norm attention block.

    The paper calls its blocks pre-norm but prints h' = LN(g) + MHA(LN(g)): the residual stream is
    itself normalised, so no identity path runs from the fused box + point features to the heads.
    With that form LabelFormer learns slowly (``python benchmarks/refiner_overfit.py
    out/fs/urban-train-weak --residual normed|identity``, 32 real tracks at lr 1e-3: IoU 0.590 ->
    0.622 after 120 steps printed-form, 0.590 -> 0.705 after 100 with the identity path), so the
    default is the usual pre-norm block
    (Xiong et al. 2020), h' = g + MHA(LN(g)); ``residual="normed"`` keeps the printed form.
    """

    def __init__(self, cfg: LabelFormerConfig) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.qkv = nn.Linear(d, 3 * d)
        self.proj = nn.Linear(d, d)
        self.ffn = nn.Sequential(
            nn.Linear(d, cfg.ffn_dim),
            nn.ReLU(inplace=True),
            nn.Dropout(cfg.dropout),
            nn.Linear(cfg.ffn_dim, d),
            nn.Dropout(cfg.dropout),
        )

    def forward(self, g: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """g (B, T, D), bias (B, H, T, T) additive (ALiBi + key padding) -> (B, T, D)."""
        x = self.norm1(g)
        stream = x if self.cfg.residual == "normed" else g
        b, t, d = x.shape
        q, k, v = (
            self.qkv(x).view(b, t, 3, self.cfg.n_heads, d // self.cfg.n_heads).permute(2, 0, 3, 1, 4)
        )  # 3 x (B, H, T, d/H)
        drop = self.cfg.dropout if self.training else 0.0
        h = F.scaled_dot_product_attention(q, k, v, attn_mask=bias, dropout_p=drop)  # (B, H, T, d/H)
        h = stream + self.proj(h.transpose(1, 2).reshape(b, t, d))  # (B, T, D)
        x = self.norm2(h)
        return (x if self.cfg.residual == "normed" else h) + self.ffn(x)


class PooledMLP(nn.Module):
    """Supp. Table 6's replacement of the attention module: ``f_i + MLP(mean_j f_j)``, each MLP layer
    Linear -> LN -> ReLU; the only cross-frame path is the mean."""

    def __init__(self, cfg: LabelFormerConfig) -> None:
        super().__init__()
        d = cfg.d_model
        self.mlp = nn.Sequential(
            *[
                nn.Sequential(nn.Linear(d, d), nn.LayerNorm(d), nn.ReLU(inplace=True))
                for _ in range(cfg.n_blocks)
            ]
        )

    def forward(self, f: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """f (B, T, D), mask (B, T) -> (B, T, D)."""
        m = mask[..., None].to(f.dtype)  # (B, T, 1)
        pooled = (f * m).sum(dim=1) / m.sum(dim=1).clamp(min=1.0)  # (B, D)
        return f + self.mlp(pooled)[:, None]


def _mlp(cin: int, hidden: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(cin, hidden), nn.ReLU(inplace=True), nn.Linear(hidden, cout))


@dataclass(frozen=True)
class Refinement:
    boxes: torch.Tensor  # (B, T, 7) refined, trajectory frame (padded slots hold the initial boxes)
    init_boxes: torch.Tensor  # (B, T, 7) the initialisation after the flip vote


def residual_refinement(
    init: torch.Tensor, pose: torch.Tensor, lw: torch.Tensor, h: torch.Tensor, mask: torch.Tensor
) -> Refinement:
    """Initial boxes (B, T, 7) + pose residuals (B, T, 3) with sizes (B, T, 2) and heights (B, T);
    z kept per frame; padded slots keep the initial boxes."""
    refined = torch.stack(
        [
            init[..., 0] + pose[..., 0],
            init[..., 1] + pose[..., 1],
            init[..., 2],
            lw[..., 0],
            lw[..., 1],
            h,
            init[..., 6] + pose[..., 2],
        ],
        dim=-1,
    )  # (B, T, 7)
    return Refinement(torch.where(mask[..., None], refined, init), init)


class LabelFormer(nn.Module):
    def __init__(self, cfg: LabelFormerConfig, point_encoder: PointEncoder | None = None) -> None:
        super().__init__()
        self.cfg = cfg
        d = cfg.d_model
        self.box_encoder = nn.Linear(5 + 2 * len(cfg.motion_frames), d)
        self.point_encoder = point_encoder or PointEncoder(cfg.points)
        self.point_fusion = _mlp(cfg.points.fpn_channels, d, d)
        self.blocks = nn.ModuleList(
            [Block(cfg) for _ in range(cfg.n_blocks)] if cfg.mixer == "attention" else []
        )
        self.pooled_mlp = PooledMLP(cfg) if cfg.mixer == "mlp" else None
        self.norm = nn.LayerNorm(d)
        self.pose_head = _mlp(d, d, 3)
        self.size_head = _mlp(d, d, 2)
        self.register_buffer("slopes", alibi_slopes(cfg.n_heads), persistent=False)
        for head in (self.pose_head, self.size_head):  # start at the initialisation
            nn.init.zeros_(head[-1].weight)
            nn.init.zeros_(head[-1].bias)

    def _bias(self, mask: torch.Tensor) -> torch.Tensor:
        """(B, T) -> (B, H, T, T): ALiBi -m|i - j| (when enabled) plus -inf on padded keys."""
        t = mask.shape[1]
        pos = torch.arange(t, device=mask.device, dtype=torch.float32)
        dist = (pos[None, :] - pos[:, None]).abs()  # (T, T)
        bias = (
            -self.slopes[:, None, None] * dist
            if self.cfg.positions == "alibi"
            else torch.zeros(1, t, t, device=mask.device)
        )
        keys = torch.where(mask, 0.0, float("-inf"))[:, None, None, :]  # (B, 1, 1, T)
        return bias[None] + keys  # (B, H, T, T)

    def _absolute_positions(self, t: int, device: torch.device) -> torch.Tensor:
        d = self.cfg.d_model
        pos = torch.arange(t, device=device, dtype=torch.float32)[:, None]  # (T, 1)
        freq = torch.exp(torch.arange(0, d, 2, device=device, dtype=torch.float32) * (-math.log(10000.0) / d))
        return torch.cat([torch.sin(pos * freq), torch.cos(pos * freq)], dim=1)  # (T, D)

    def forward(self, batch: TrackBatch) -> Refinement:
        cfg, mask = self.cfg, batch.mask
        b, t = mask.shape
        yaw = flip_vote(batch.boxes[..., 6], mask)
        init = torch.cat([batch.boxes[..., :6], yaw[..., None]], dim=-1)  # (B, T, 7)
        tokens = init.new_zeros(b, t, cfg.d_model)
        if cfg.use_boxes:
            box = init[..., [0, 1, 3, 4, 6]]  # (B, T, 5)
            if cfg.motion_frames:
                box = torch.cat([box, box_motion(init, mask, cfg.motion_frames)], dim=-1)  # (B, T, 5 + 2K)
            tokens = tokens + self.box_encoder(box)  # (B, T, D)
        if cfg.use_points:
            points, slot = batch.points, batch.point_frame  # (P, 4), (P,)
            if cfg.static_points_window > 0:
                points, slot = pool_static_points(
                    points, slot, init, mask, cfg.static_points_window, cfg.static_points_max
                )
            real = mask.reshape(-1).nonzero().squeeze(1)  # (F,) slots of the real frames
            compact = torch.full((b * t,), -1, dtype=torch.long, device=mask.device)
            compact[real] = torch.arange(len(real), device=mask.device)
            keep = compact[slot] >= 0
            slot = slot[keep]
            obj = to_object_frame(points[keep], slot, init)  # (P, 4)
            p = self.point_encoder(obj, compact[slot], len(real))  # (F, D')
            fused = tokens.new_zeros(b * t, cfg.d_model)
            fused[real] = self.point_fusion(p)
            tokens = tokens + fused.view(b, t, -1)  # (B, T, D)
        if cfg.positions == "absolute":
            tokens = tokens + self._absolute_positions(t, tokens.device)
        if cfg.window > 0:
            pose, lw, h = self._windowed(tokens, mask, init)
        else:
            pose, lw, h = self._decode(tokens, mask, init[..., 3:6])
            lw, h = lw[:, None].expand(b, t, 2), h[:, None].expand(b, t)
        return residual_refinement(init, pose, lw, h, mask)

    def _decode(
        self, tokens: torch.Tensor, mask: torch.Tensor, lwh: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """tokens (N, T, D), mask (N, T), initial sizes (N, T, 3) -> pose residuals (N, T, 3),
        refined (l, w) (N, 2), mean initial h (N,)."""
        g = tokens
        if self.pooled_mlp is not None:
            g = self.pooled_mlp(g, mask)
        else:
            bias = self._bias(mask)
            for block in self.blocks:
                g = block(g, bias)
        g = self.norm(g)  # (N, T, D)
        pose = self.pose_head(g)  # (N, T, 3)
        m = mask[..., None].to(g.dtype)  # (N, T, 1)
        n = m.sum(dim=1).clamp(min=1.0)  # (N, 1)
        size = self.size_head((g * m).sum(dim=1) / n)  # (N, 2)
        mean_lwh = (lwh * m).sum(dim=1) / n  # (N, 3)
        return pose, (mean_lwh[:, :2] + size).clamp(min=0.1), mean_lwh[:, 2]

    def _windowed(
        self, tokens: torch.Tensor, mask: torch.Tensor, init: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The windowed ablation: every frame refined from the ``window`` frames centred on it only
        (per-frame features computed once); pose, size and h of the window's centre frame."""
        b, t, d = tokens.shape
        w = self.cfg.window
        idx, inside, half = centred_windows(t, w, mask.device)  # (T, w), (T, w)
        win_mask = mask[:, idx] & inside  # (B, T, w)
        win_mask[..., half] = True  # the centre itself, so a window on a padded slot is never empty
        win_tokens = tokens[:, idx].reshape(b * t, w, d)  # (B*T, w, D)
        lwh = init[..., 3:6][:, idx].reshape(b * t, w, 3)  # (B*T, w, 3)
        pose, lw, h = self._decode(win_tokens, win_mask.reshape(b * t, w), lwh)
        return pose[:, half].view(b, t, 3), lw.view(b, t, 2), h.view(b, t)  # centre frames


def refinement_loss(
    out: Refinement, gt: torch.Tensor, mask: torch.Tensor, reg_weight: float = 0.1
) -> torch.Tensor:
    """Supp. A: lambda * smoothL1(x, y, l, w) + smoothL1(sin 2yaw, cos 2yaw) + (1 - IoU) of the axis-aligned boxes.

    Each track's loss is the mean over its frames that have ground truth (``gt`` rows are NaN
    elsewhere), as the paper's 1/M sums; the batch loss is the mean over tracks. The paper writes
    the IoU term as IoU; minimising it needs 1 - IoU.
    """
    valid = mask & torch.isfinite(gt).all(dim=-1)  # (B, T)
    has_gt = valid.any(dim=1)  # (B,)
    if not bool(has_gt.any()):
        return out.boxes.sum() * 0.0
    g = torch.where(valid[..., None], gt, out.boxes.detach())  # (B, T, 7), no NaN anywhere
    p = out.boxes
    reg = F.smooth_l1_loss(p[..., [0, 1, 3, 4]], g[..., [0, 1, 3, 4]], reduction="none").sum(dim=-1)  # (B, T)
    two_p, two_g = 2 * p[..., 6], 2 * g[..., 6]
    ang = F.smooth_l1_loss(
        torch.stack([torch.sin(two_p), torch.cos(two_p)], dim=-1),
        torch.stack([torch.sin(two_g), torch.cos(two_g)], dim=-1),
        reduction="none",
    ).sum(dim=-1)  # (B, T)
    iou = aligned_bev_iou(p[..., [0, 1, 3, 4]], g[..., [0, 1, 3, 4]])  # (B, T)
    per_frame = (reg_weight * reg + ang + (1.0 - iou)) * valid
    per_track = per_frame.sum(dim=1) / valid.sum(dim=1).clamp(min=1)  # (B,)
    return per_track[has_gt].mean()
