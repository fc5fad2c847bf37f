"""Can the refiner fit a few real first-stage tracks? A learning-capacity probe (no augmentation).

    python benchmarks/refiner_overfit.py out/fs/urban-train-weak [--tracks 32] [--steps 120] [--lr 1e-3]
        [--variant full|points|boxes] [--residual identity|normed]

Prints the mean rotated BEV IoU of the initial boxes and of the refined boxes on those tracks.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch

from labelformer_core.refinement.batch import collate_rows
from labelformer_core.refinement.labelformer import CPU, LabelFormer, refinement_loss
from labelformer_core.refinement.train import _batch_iou, true_positive_tracks
from labelformer_core.tracks import list_track_logs, read_track_rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("tracks_dir")
    ap.add_argument("--tracks", type=int, default=32)
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--variant", choices=["full", "points", "boxes"], default="full")
    ap.add_argument("--residual", choices=["identity", "normed"], default="identity")
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = []
    for log_id in list_track_logs(args.tracks_dir):
        rows += [
            r
            for r in true_positive_tracks(read_track_rows(args.tracks_dir, log_id))
            if 10 <= len(r.timestamps_ns) <= 60
        ]
        if len(rows) >= args.tracks:
            break
    rows = rows[: args.tracks]
    batches = [collate_rows(rows[i : i + 8], with_gt=True) for i in range(0, len(rows), 8)]
    variant = {"points": {"use_boxes": False}, "boxes": {"use_points": False}, "full": {}}[args.variant]
    model = LabelFormer(dataclasses.replace(CPU, dropout=0.0, residual=args.residual, **variant))
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr)
    init = np.mean([_batch_iou(b.boxes, b.gt_boxes, b.mask) for b in batches])
    t0 = time.perf_counter()
    for step in range(args.steps):
        b = batches[step % len(batches)]
        loss = refinement_loss(model(b), b.gt_boxes, b.mask)
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
    model.eval()
    with torch.no_grad():
        final = np.mean([_batch_iou(model(b).boxes, b.gt_boxes, b.mask) for b in batches])
    print(
        f"{args.variant} ({args.residual} residual): {len(rows)} tracks, {args.steps} steps at lr {args.lr:g}: "
        f"IoU init {init:.4f} -> refined {final:.4f} ({time.perf_counter() - t0:.0f} s)"
    )


if __name__ == "__main__":
    main()
