"""The refinement inference API: ``refine(model, rows) -> refined rows``, batched by track length.

Tracks are sorted by length and cut into batches of at most ``batch_size`` tracks and
``max_frames_per_batch`` padded frames, so padding stays small and memory bounded; the output
is in the input order. A refined row is the input row with its ``traj_boxes`` replaced.

``RefinerChoice`` is how every job picks a refiner: ``refiner.method=none|labelformer|auto4d|3dal``
(``none`` keeps the first stage's boxes), from ``refiner.checkpoint`` or, by default, the shipped
``models/<method>_<domain>.pt`` of the job's ``domain``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from labelformer_core.assets import shipped_models_dir
from labelformer_core.checkpoints import build_error, read_checkpoint
from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.refinement.batch import collate_rows
from labelformer_core.refinement.confidence import ConfidenceModel, load_confidence
from labelformer_core.refinement.methods import build_refiner, check_method, method_of
from labelformer_core.tracking.smoothing import axial_mean, stays_put
from labelformer_core.tracks import TrackRow


def length_sorted_batches(
    lengths: Sequence[int], batch_size: int, max_frames_per_batch: int
) -> list[list[int]]:
    """Indices grouped by length (longest first), each batch's padded size within both limits."""
    order = sorted(range(len(lengths)), key=lambda i: -lengths[i])
    batches: list[list[int]] = []
    for i in order:
        if (
            batches
            and len(batches[-1]) < batch_size
            and lengths[batches[-1][0]] * (len(batches[-1]) + 1) <= max_frames_per_batch
        ):
            batches[-1].append(i)
        else:
            batches.append([i])
    return batches


def mirrored(row: TrackRow) -> TrackRow:
    """The track in the mirror of its trajectory frame (y -> -y): points, boxes and ground truth
    alike, as the training's mirror augmentation; its own inverse."""

    def boxes(b: np.ndarray) -> np.ndarray:
        out = b.copy()  # (M, 7)
        out[:, 1], out[:, 6] = -out[:, 1], wrap_angle(-out[:, 6])
        return out

    points = row.points.copy()  # (N, 4)
    points[:, 1] = -points[:, 1]
    return dataclasses.replace(
        row, traj_boxes=boxes(row.traj_boxes), points=points, gt_traj_boxes=boxes(row.gt_traj_boxes)
    )


def average_boxes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, 7) the mean of two box sequences: centres and sizes averaged, headings by their unit vectors."""
    out = (a + b) / 2
    out[:, 6] = np.arctan2(np.sin(a[:, 6]) + np.sin(b[:, 6]), np.cos(a[:, 6]) + np.cos(b[:, 6]))
    return out


@torch.inference_mode()
def refine(
    model: torch.nn.Module,
    rows: Sequence[TrackRow],
    batch_size: int = 16,
    max_frames_per_batch: int = 1200,
    mirror_average: bool = False,
) -> list[TrackRow]:
    """Refined copies of ``rows`` (trajectory-frame boxes replaced), in the input order. With
    ``mirror_average`` each track is refined as it is and in its mirror (``mirrored``), and the
    boxes are the mean of the two (test-time augmentation, twice the cost)."""
    model.eval()
    device = next(model.parameters()).device
    out: list[TrackRow | None] = [None] * len(rows)
    lengths = [len(r.timestamps_ns) for r in rows]
    for idx in length_sorted_batches(lengths, batch_size, max_frames_per_batch):
        batch = collate_rows([rows[i] for i in idx]).to(device)
        boxes = model(batch).boxes.float().cpu().numpy().astype(np.float64)  # (B, T, 7)
        if mirror_average:
            batch = collate_rows([mirrored(rows[i]) for i in idx]).to(device)
            seen = model(batch).boxes.float().cpu().numpy().astype(np.float64)  # (B, T, 7), mirrored
            seen[..., 1], seen[..., 6] = -seen[..., 1], -seen[..., 6]
        for k, i in enumerate(idx):
            m = lengths[i]
            b = average_boxes(boxes[k, :m], seen[k, :m]) if mirror_average else boxes[k, :m]
            out[i] = dataclasses.replace(rows[i], traj_boxes=b)
    return out  # type: ignore[return-value]


def load_refiner(path: str | Path, device: str = "cpu") -> torch.nn.Module:
    """A shipped or exported refiner checkpoint (any method), loaded with ``weights_only=True``, for
    inference."""
    state = read_checkpoint(path, "refiner", map_location=device)
    try:
        model = build_refiner(state["config"])
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise build_error(path, "refiner", err) from err
    return for_inference(model, device)


def for_inference(model: torch.nn.Module, device: str = "cpu") -> torch.nn.Module:
    """``model`` on ``device`` in eval mode with channels-last conv weights: the BEV maps are
    channels-last already (scattered from pillars), and oneDNN's channels-last convs and GroupNorms
    are the fast ones on CPU (the same values)."""
    return model.to(device, memory_format=torch.channels_last).eval()


@dataclass(frozen=True)
class RefinerChoice:
    method: str = "labelformer"  # none | labelformer | auto4d | 3dal
    checkpoint: str = ""  # "": <models_dir>/<method>_<domain>.pt of the job's domain
    models_dir: str = ""  # "": the shipped checkpoints (labelformer_core.assets)
    # each box's score: "auto" = <models_dir>/<method>_<domain>_confidence.json where there is one
    # and the refiner is that folder's too (the predicted IoU, ``confidence.py``), else the
    # tracker's score; "none" = the tracker's score; or a confidence model's path
    confidence: str = "auto"
    # a track of fewer frames keeps its first-stage boxes (the paper's failure mode, short tracks);
    # 0 refines every track: with the defaults, tracks of 1-9 frames gain on both validation sets
    # (docs/results.md, "Where refinement helps")
    min_track_frames: int = 0
    # a track whose first-stage boxes travel less (``one_pose_if_static``) keeps one pose after
    # refinement; 0 lets every frame keep its own refined pose. 2 m (the tracker's static rule):
    # procedural mean IoU +0.45 (tuning) / +0.46 (validation) for LabelFormer, the replay -0.03
    # (docs/results.md, "One pose for a parked car")
    static_max_travel_m: float = 2.0
    # refine each track as it is and mirrored, and average the boxes (``refine``)
    mirror_average: bool = False

    def __post_init__(self) -> None:
        check_method(self.method)
        if self.min_track_frames < 0:
            raise ValueError(f"refiner.min_track_frames must be >= 0, got {self.min_track_frames}")
        if not self.static_max_travel_m >= 0:  # NaN too
            raise ValueError(f"refiner.static_max_travel_m must be >= 0, got {self.static_max_travel_m}")

    def confidence_path(self, domain: str) -> str | None:
        """The confidence model's file, or None where the boxes keep the tracker's score."""
        if self.confidence == "none":
            return None
        if self.confidence != "auto":
            return self.confidence
        if self.checkpoint:  # a refiner of its own: a confidence fitted for another would mislead
            return None
        path = Path(self.models_dir or shipped_models_dir()) / f"{self.method}_{domain}_confidence.json"
        return str(path) if path.is_file() else None

    def load_confidence(self, domain: str) -> ConfidenceModel | None:
        path = self.confidence_path(domain)
        return None if path is None else load_confidence(path)

    def path(self, domain: str) -> str:
        return self.checkpoint or str(
            Path(self.models_dir or shipped_models_dir()) / f"{self.method}_{domain}.pt"
        )

    def load(self, domain: str, device: str = "cpu") -> torch.nn.Module | None:
        """The refiner (None for ``none``); its checkpoint must hold the chosen method."""
        if self.method == "none":
            return None
        model = load_refiner(self.path(domain), device)
        if method_of(model) != self.method:
            raise ValueError(
                f"{self.path(domain)} holds method {method_of(model)}, not the chosen {self.method}"
            )
        return model


def one_pose_if_static(
    initial: TrackRow, refined: TrackRow, max_travel_m: float, end_frames: int = 5
) -> TrackRow:
    """``refined`` with one pose in every frame where the initial track is static: its mean centre
    over the first ``end_frames`` frames lies less than ``max_travel_m`` from that over the last ones
    (the tracker's smoothing rule, ``tracking/smoothing.py``). The pose: the median refined centre
    and the axial mean of the refined headings, pointing the way most frames point. A parked car
    has one pose; a refiner's per-frame poses of it are only noise about that."""
    if not stays_put(initial.traj_boxes[:, :2], max_travel_m, end_frames):
        return refined
    boxes = refined.traj_boxes.copy()  # (M, 7)
    boxes[:, :3] = np.median(boxes[:, :3], axis=0)
    yaw = boxes[:, 6]
    axis = axial_mean(yaw, np.ones(len(yaw)))
    boxes[:, 6] = wrap_angle(axis + (np.pi if np.cos(yaw - axis).sum() < 0 else 0.0))
    return dataclasses.replace(refined, traj_boxes=boxes)


def refine_or_keep(
    model: torch.nn.Module | None,
    rows: Sequence[TrackRow],
    *,
    min_track_frames: int = 0,
    static_max_travel_m: float = 0.0,
    mirror_average: bool = False,
    **batching,
) -> list[TrackRow]:
    """``refine`` with a model, in the input order; the first stage's rows unchanged with ``None``
    (method ``none``) and for the tracks of fewer than ``min_track_frames`` frames; with
    ``static_max_travel_m`` > 0, one pose per refined static track (``one_pose_if_static``);
    ``mirror_average`` as ``refine``'s."""
    if model is None:
        return list(rows)
    kept = [len(r.timestamps_ns) < min_track_frames for r in rows]
    todo = [r for r, k in zip(rows, kept) if not k]
    refined = iter(refine(model, todo, mirror_average=mirror_average, **batching))
    out = [r if k else next(refined) for r, k in zip(rows, kept)]
    if static_max_travel_m > 0:
        out = [r if k else one_pose_if_static(a, r, static_max_travel_m) for a, r, k in zip(rows, out, kept)]
    return out


@torch.inference_mode()
def time_per_track_ms(model: torch.nn.Module, rows: Sequence[TrackRow], warmup: int = 2) -> float:
    """Mean wall time (ms) to refine one track alone (batch of one), over ``rows``, after ``warmup``
    untimed tracks: the per-track refinement time of the paper's Fig. 3."""
    if not rows:
        raise ValueError("time_per_track_ms needs at least one track")
    model.eval()
    device = next(model.parameters()).device
    for row in list(rows)[:warmup]:
        model(collate_rows([row]).to(device))
    times = []
    for row in rows:
        batch = collate_rows([row]).to(device)
        t0 = time.perf_counter()
        model(batch).boxes.cpu()
        times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.mean(times))
