"""BEV plots like the paper's qualitative figures: for a few tracks, the LiDAR points around the
object at one sweep with each label set's box and the ground truth (ego frame, metres)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from labelformer_core.geometry.boxes import box_corners_bev
from labelformer_core.io.av2 import AV2Log
from labelformer_core.io.schemas import VEHICLE_CATEGORIES

STYLES = {"ground truth": ("tab:green", "-"), "initial": ("tab:orange", "--"), "refined": ("tab:blue", "-")}


def plot_tracks_bev(
    truth_root: str,
    labels: dict[str, str],
    log_id: str,
    out_png: str | Path,
    n_tracks: int = 4,
    crop_m: float = 7.0,
) -> Path:
    """``labels``: name -> auto-label root (e.g. {"initial": ..., "refined": ...}); the tracks are the
    longest of the last label set, each drawn at its middle sweep. Returns the written PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth = AV2Log.open(truth_root, log_id)
    sets = {name: AV2Log.open(root, log_id).annotations() for name, root in labels.items()}
    ref = list(sets.values())[-1]
    uuids, counts = np.unique(ref.track_uuid.astype(str), return_counts=True)
    chosen = uuids[np.argsort(-counts, kind="stable")[:n_tracks]]
    gt = truth.annotations() if truth.has_annotations else None
    fig, axes = plt.subplots(1, max(1, len(chosen)), figsize=(4 * max(1, len(chosen)), 4), squeeze=False)
    for ax, uuid in zip(axes[0], chosen):
        rows = np.flatnonzero(ref.track_uuid.astype(str) == uuid)
        k = rows[len(rows) // 2]
        ts, centre = int(ref.timestamp_ns[k]), ref.ego_boxes[k, :2]
        pts = truth.sweep(ts).xyz_m
        near = (np.abs(pts[:, :2] - centre) <= crop_m).all(axis=1) & (pts[:, 2] > 0.3)
        ax.scatter(pts[near, 0], pts[near, 1], s=1, c="0.4")
        boxes = {}
        if gt is not None:
            at = np.flatnonzero((gt.timestamp_ns == ts) & np.isin(gt.category, VEHICLE_CATEGORIES))
            if len(at):
                j = at[np.argmin(np.linalg.norm(gt.ego_boxes[at, :2] - centre, axis=1))]
                boxes["ground truth"] = gt.ego_boxes[j]
        for name, cub in sets.items():
            same = np.flatnonzero((cub.track_uuid.astype(str) == uuid) & (cub.timestamp_ns == ts))
            if len(same):
                boxes[name] = cub.ego_boxes[same[0]]
        for name, box in boxes.items():
            color, style = STYLES.get(name, ("tab:red", ":"))
            c = box_corners_bev(box[None, [0, 1, 3, 4, 6]])[0]
            c = np.r_[c, c[:1]]
            ax.plot(c[:, 0], c[:, 1], style, color=color, lw=1.5, label=name)
            ax.plot([box[0], box[0] + 0.5 * box[3] * np.cos(box[6])], [box[1], box[1] + 0.5 * box[3] * np.sin(box[6])], style, color=color, lw=1)  # fmt: skip
        ax.set_xlim(centre[0] - crop_m, centre[0] + crop_m)
        ax.set_ylim(centre[1] - crop_m, centre[1] + crop_m)
        ax.set_aspect("equal")
        ax.set_title(f"{uuid} @ {ts}", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
