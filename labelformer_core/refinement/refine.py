"""The refinement inference API: ``refine(model, rows) -> refined rows``, batched by track length.

Tracks are sorted by length and cut into batches of at most ``batch_size`` tracks and
``max_frames_per_batch`` padded frames, so padding stays small and memory bounded; the output
is in the input order. A refined row is the input row with its ``traj_boxes`` replaced.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from labelformer_core.refinement.batch import collate_rows
from labelformer_core.refinement.methods import build_refiner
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


@torch.inference_mode()
def refine(
    model: torch.nn.Module, rows: Sequence[TrackRow], batch_size: int = 16, max_frames_per_batch: int = 1200
) -> list[TrackRow]:
    """Refined copies of ``rows`` (trajectory-frame boxes replaced), in the input order."""
    model.eval()
    device = next(model.parameters()).device
    out: list[TrackRow | None] = [None] * len(rows)
    lengths = [len(r.timestamps_ns) for r in rows]
    for idx in length_sorted_batches(lengths, batch_size, max_frames_per_batch):
        batch = collate_rows([rows[i] for i in idx]).to(device)
        boxes = model(batch).boxes.float().cpu().numpy().astype(np.float64)  # (B, T, 7)
        for k, i in enumerate(idx):
            out[i] = dataclasses.replace(rows[i], traj_boxes=boxes[k, : lengths[i]])
    return out  # type: ignore[return-value]


def load_refiner(path: str | Path, device: str = "cpu") -> torch.nn.Module:
    """A shipped or exported refiner checkpoint (any method), loaded with ``weights_only=True``."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"refiner checkpoint not found: {path}")
    state = torch.load(path, weights_only=True, map_location=device)
    try:
        model = build_refiner(state["config"])
        model.load_state_dict(state["model"])
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise ValueError(f"{path}: not a refiner checkpoint of this code version: {err}") from err
    return model.to(device).eval()
