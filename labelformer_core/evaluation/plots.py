"""BEV plots like the paper's qualitative figures (ego frame, metres): one whole sweep with every
ground-truth vehicle and every label set's boxes (``plot_scene_bev``), and close-ups of a few tracks,
the LiDAR points around the object at one sweep with each label set's box (``plot_tracks_bev``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from labelformer_core.geometry.boxes import box_corners_bev
from labelformer_core.io.av2 import AV2Log
from labelformer_core.io.schemas import VEHICLE_CATEGORIES

STYLES = {"ground truth": ("tab:green", "-"), "initial": ("tab:orange", "--"), "refined": ("tab:blue", "-")}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_box(ax, box: np.ndarray, name: str, lw: float = 1.5, label: str | None = None) -> None:
    """One (7,) box's outline and a heading tick from its centre to its front."""
    color, style = STYLES.get(name, ("tab:red", ":"))
    c = box_corners_bev(box[None, [0, 1, 3, 4, 6]])[0]
    c = np.r_[c, c[:1]]
    ax.plot(c[:, 0], c[:, 1], style, color=color, lw=lw, label=label)
    front = box[:2] + 0.5 * box[3] * np.array([np.cos(box[6]), np.sin(box[6])])
    ax.plot([box[0], front[0]], [box[1], front[1]], style, color=color, lw=lw * 2 / 3)


def _save(fig, out_png: str | Path) -> Path:
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    _pyplot().close(fig)
    return out


def plot_scene_bev(
    truth_root: str,
    labels: dict[str, str],
    log_id: str,
    out_png: str | Path,
    extent_m: tuple[float, float, float, float] = (-60.0, 80.0, -40.0, 40.0),
    max_points: int = 60_000,
) -> Path:
    """The log's middle sweep from above: its points (every n-th, at most ``max_points``, shaded by
    height), every ground-truth vehicle and every box of each label set (name -> auto-label root)
    at that sweep, within ``extent_m`` (x min, x max, y min, y max). Returns the written PNG."""
    plt = _pyplot()
    truth = AV2Log.open(truth_root, log_id)
    stamps = truth.lidar_timestamps_ns
    ts = int(stamps[len(stamps) // 2])
    pts = truth.sweep(ts).xyz_m
    x0, x1, y0, y1 = extent_m
    inside = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    pts = pts[inside][:: max(1, int(inside.sum()) // max_points)]
    fig, ax = plt.subplots(figsize=(14, 8))
    ax.scatter(
        pts[:, 0], pts[:, 1], s=0.2, c=np.clip(pts[:, 2], -1.0, 3.0), cmap="Greys", vmin=-2.0, vmax=3.0
    )
    sets: dict[str, np.ndarray] = {}
    if truth.has_annotations:
        at = truth.annotations().at(ts)
        sets["ground truth"] = at.ego_boxes[np.isin(at.category, VEHICLE_CATEGORIES)]
    for name, root in labels.items():
        sets[name] = AV2Log.open(root, log_id).annotations().at(ts).ego_boxes
    for name, boxes in sets.items():
        for i, box in enumerate(boxes):
            _draw_box(ax, box, name, lw=1.0, label=f"{name} ({len(boxes)})" if i == 0 else None)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_title(f"{log_id} @ {ts} (ego frame, m)", fontsize=9)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return _save(fig, out_png)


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
    plt = _pyplot()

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
            _draw_box(ax, box, name, label=name)
        ax.set_xlim(centre[0] - crop_m, centre[0] + crop_m)
        ax.set_ylim(centre[1] - crop_m, centre[1] + crop_m)
        ax.set_aspect("equal")
        ax.set_title(f"{uuid} @ {ts}", fontsize=8)
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _save(fig, out_png)
