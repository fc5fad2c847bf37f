"""Where refinement helps and where it harms: track mean IoU before and after refinement, by track
length and points per frame (the paper's stated failure mode: short tracks with few points), and,
refiner against refiner, by length, points, occlusion and speed.

    python benchmarks/refinement_buckets.py INITIAL LABELS TRUTH [INITIAL LABELS TRUTH ...]
    python benchmarks/refinement_buckets.py --refiners INITIAL TRUTH NAME=LABELS [NAME=LABELS ...] [--plot PNG]

INITIAL / LABELS: the same tracks before and after refinement, by ``track_uuid`` (the
``initial_output`` and ``output`` of one ``labelformer autolabel`` run, or ``labelformer refine``
outputs of one first stage); TRUTH: the labelled logs.

The first form: each label track associated with a vehicle (supp. C, on the refined boxes) falls in
a bucket of its length (frames) and of the median of its initial boxes' interior points; per bucket:
tracks, mean S_k of the first stage and of the refiner, and how many tracks refinement made worse.

The second form compares refiners on one set of tracks: each first-stage track associated with a
vehicle (on its initial boxes, so that every refiner is scored on the same tracks against the same
vehicle) is bucketed by each of four properties in turn: length, median interior points of its
initial boxes, occlusion (the share of its frames whose true box holds fewer than
``OCCLUDED_POINTS`` points) and the vehicle's true median speed. Per bucket: tracks, the first
stage's mean S_k and each refiner's gain over it. ``--plot`` draws the gains as bars.
"""

from __future__ import annotations

import argparse

import numpy as np

from labelformer_core.evaluation.metrics import track_iou
from labelformer_core.evaluation.tables import table_header, table_row
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.tracking.association import GroundTruthFrames, associate
from labelformer_core.tracks import city_ground_truth

LENGTHS = (("1-9", 1, 10), ("10-29", 10, 30), ("30-79", 30, 80), (">= 80", 80, np.inf))  # frames, [lo, hi)
POINTS = (("0-19", 0, 20), ("20-99", 20, 100), (">= 100", 100, np.inf))  # median interior points per frame
OCCLUDED_POINTS = 5  # a frame whose true box holds fewer LiDAR points counts as occluded
BUCKETS = {  # property (a column of track_table's properties) -> its buckets (label, lo, hi)
    "frames": LENGTHS,
    "points per frame": POINTS,
    "occluded frames": (
        ("none", 0, 1e-9),
        ("0-25 %", 1e-9, 25),
        ("25-50 %", 25, 50),
        (">= 50 %", 50, np.inf),
    ),
    "true speed": (
        ("< 0.5 m/s", 0, 0.5),
        ("0.5-5 m/s", 0.5, 5),
        ("5-10 m/s", 5, 10),
        (">= 10 m/s", 10, np.inf),
    ),
}


def _truth(log: AV2Log) -> tuple[GroundTruthFrames, GroundTruthFrames, dict]:
    """The vehicles' ground truth in the ego frame (association) and the city frame (speed), and
    each (uuid, timestamp)'s interior point count."""
    gt = log.annotations()
    keep = np.flatnonzero(np.isin(gt.category, VEHICLE_CATEGORIES))
    uuid = gt.track_uuid[keep].astype(str)
    ego = GroundTruthFrames(gt.timestamp_ns[keep], uuid, gt.ego_boxes[keep])
    points = dict(zip(zip(uuid, gt.timestamp_ns[keep].tolist()), gt.num_interior_pts[keep].tolist()))
    return ego, city_ground_truth(log, VEHICLE_CATEGORIES), points


def track_table(
    initial_root: str, labels_roots: list[str], truth_root: str, associate_on: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per associated track: (N, 4) properties (frames, median initial interior points, occluded
    share in %, true median speed m/s) and (N, 1 + R) S_k of the initial boxes and of each labels
    root. ``associate_on``: the labels root whose boxes pick the vehicle (None: the initial boxes)."""
    props, ious = [], []
    for log_id in list_logs(labels_roots[0]):
        log = AV2Log.open(truth_root, log_id)
        truth, city, gt_points = _truth(log)
        initial = AV2Log.open(initial_root, log_id).annotations()
        refined = [AV2Log.open(root, log_id).annotations() for root in labels_roots]
        init_uuid = initial.track_uuid.astype(str)
        for uuid in np.unique(init_uuid):
            i = np.flatnonzero(init_uuid == uuid)
            ts = initial.timestamp_ns[i]
            rows = [np.flatnonzero(r.track_uuid.astype(str) == uuid) for r in refined]
            for root, r, sel in zip(labels_roots, refined, rows):
                if len(sel) != len(i) or (r.timestamp_ns[sel] != ts).any():
                    raise ValueError(f"{root}/{log_id}/{uuid}: the initial and refined tracks differ")
            boxes = (
                initial.ego_boxes[i]
                if associate_on is None
                else refined[associate_on].ego_boxes[rows[associate_on]]
            )
            matched = associate(ts, boxes, truth).gt_uuid
            if matched is None:
                continue
            gt_boxes = truth.trajectory(matched, ts)
            centres = city.trajectory(matched, ts)[:, :2]  # (M, 2)
            ok = np.isfinite(centres).all(axis=1)
            step_m = np.linalg.norm(np.diff(centres[ok], axis=0), axis=1)
            step_s = np.diff(ts[ok]) * 1e-9
            speed = float(np.median(step_m / step_s)) if len(step_m) else 0.0
            occluded = np.mean([gt_points.get((matched, int(t)), 0) < OCCLUDED_POINTS for t in ts])
            props.append((len(i), float(np.median(initial.num_interior_pts[i])), 100 * occluded, speed))
            ious.append(
                [track_iou(initial.ego_boxes[i], gt_boxes)]
                + [track_iou(r.ego_boxes[sel], gt_boxes) for r, sel in zip(refined, rows)]
            )
    return np.asarray(props, np.float64).reshape(-1, 4), np.asarray(ious, np.float64).reshape(
        -1, 1 + len(labels_roots)
    )


def length_by_points(initial: str, labels: str, truth: str) -> list[str]:
    """The first form's table: length x points buckets, first stage -> refined, tracks made worse."""
    props, ious = track_table(initial, [labels], truth, associate_on=0)
    lines = [f"\n{labels} (first stage {initial}) against {truth}: {len(props)} tracks"]
    cols = ["frames", "points per frame", "tracks", "mean IoU first stage -> refined (%)", "made worse"]
    lines += table_header(cols)
    for label, lo, hi in LENGTHS:
        for plabel, plo, phi in POINTS:
            m = (props[:, 0] >= lo) & (props[:, 0] < hi) & (props[:, 1] >= plo) & (props[:, 1] < phi)
            if m.any():
                a, b = ious[m, 0], ious[m, 1]
                cells = [label, plabel, int(m.sum())]
                lines.append(
                    table_row([*cells, f"{100 * a.mean():.1f} -> {100 * b.mean():.1f}", int((b < a).sum())])
                )
    return lines


def by_property(props: np.ndarray, ious: np.ndarray, names: list[str]) -> dict[str, list[tuple]]:
    """property -> [(bucket label, tracks, initial mean S_k, each refiner's mean gain)] (points)."""
    out = {}
    for col, (prop, buckets) in enumerate(BUCKETS.items()):
        out[prop] = []
        for label, lo, hi in buckets:
            m = (props[:, col] >= lo) & (props[:, col] < hi)
            if m.any():
                gains = [100 * (ious[m, 1 + k] - ious[m, 0]).mean() for k in range(len(names))]
                out[prop].append((label, int(m.sum()), 100 * ious[m, 0].mean(), gains))
    return out


def paired(ious: np.ndarray, names: list[str], resamples: int = 2000) -> list[str]:
    """The last-named refiner against each other one, track by track: the mean difference of S_k with
    a 95 % bootstrap interval over the tracks (the test set's own sampling noise, which training
    seeds do not show), and on how many tracks it is ahead."""
    rng = np.random.default_rng(0)
    picks = rng.integers(0, len(ious), size=(resamples, len(ious)))  # (R, N)
    last, out = ious[:, -1], []
    for k, name in enumerate(names[:-1]):
        diff = 100 * (last - ious[:, 1 + k])  # (N,)
        lo, hi = np.percentile(diff[picks].mean(axis=1), [2.5, 97.5])
        out.append(
            f"{names[-1]} - {name}: {diff.mean():+.2f} points per track (95 % bootstrap over tracks "
            f"{lo:+.2f} to {hi:+.2f}), ahead on {int((diff > 0).sum())} of {len(diff)} tracks"
        )
    return out


def refiners_table(initial: str, truth: str, named: list[tuple[str, str]]) -> tuple[list[str], dict]:
    props, ious = track_table(initial, [root for _, root in named], truth)
    names = [name for name, _ in named]
    buckets = by_property(props, ious, names)
    overall = [f"{n} {100 * (ious[:, 1 + k] - ious[:, 0]).mean():+.2f}" for k, n in enumerate(names)]
    lines = [
        f"\n{truth}: {len(props)} tracks, first stage {100 * ious[:, 0].mean():.2f}; gains "
        + ", ".join(overall)
    ]
    lines += paired(ious, names)
    for prop, rows in buckets.items():
        lines += ["", *table_header([prop, "tracks", "first stage", *(f"{n} gain" for n in names), "best"])]
        for label, n, init, gains in rows:
            best = names[int(np.argmax(gains))]
            lines.append(table_row([label, n, f"{init:.1f}", *(f"{g:+.2f}" for g in gains), best]))
    return lines, buckets


def plot(path: str, panels: list[tuple[str, dict]], names: list[str]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        len(panels), len(BUCKETS), figsize=(4 * len(BUCKETS), 3.2 * len(panels)), squeeze=False
    )
    width = 0.8 / len(names)
    for r, (title, buckets) in enumerate(panels):
        for c, (prop, rows) in enumerate(buckets.items()):
            ax = axes[r, c]
            x = np.arange(len(rows))
            for k, name in enumerate(names):
                ax.bar(x + (k - (len(names) - 1) / 2) * width, [row[3][k] for row in rows], width, label=name)
            ax.set_xticks(x, [f"{row[0]}\n({row[1]})" for row in rows], fontsize=8)
            ax.axhline(0, color="k", lw=0.5)
            ax.set_title(f"{title}: {prop}", fontsize=9)
            if c == 0:
                ax.set_ylabel("mean IoU gain over the first stage (points)", fontsize=8)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _groups(tokens: list[str]) -> list[tuple[str, str, list[tuple[str, str]]]]:
    """INITIAL TRUTH NAME=LABELS ... [INITIAL TRUTH NAME=LABELS ...] -> (initial, truth, [(name, labels)])."""
    groups, k = [], 0
    while k < len(tokens):
        if "=" in tokens[k] or k + 1 >= len(tokens) or "=" in tokens[k + 1]:
            raise ValueError(f"expected INITIAL TRUTH before {tokens[k:]}")
        initial, truth, k = tokens[k], tokens[k + 1], k + 2
        named = []
        while k < len(tokens) and "=" in tokens[k]:
            named.append(tuple(tokens[k].split("=", 1)))
            k += 1
        if not named:
            raise ValueError(f"{initial} {truth}: no NAME=LABELS after them")
        groups.append((initial, truth, named))
    return groups


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "runs", nargs="+", help="INITIAL LABELS TRUTH triples; with --refiners: INITIAL TRUTH NAME=LABELS ..."
    )
    parser.add_argument(
        "--refiners", action="store_true", help="compare refiners on one set of tracks per group"
    )
    parser.add_argument(
        "--plot", default="", help="with --refiners: draw the gains as bars (PNG), a row per group"
    )
    args = parser.parse_args()
    if not args.refiners:
        if len(args.runs) % 3:
            parser.error("give INITIAL LABELS TRUTH triples")
        for k in range(0, len(args.runs), 3):
            print("\n".join(length_by_points(*args.runs[k : k + 3])))
        return
    try:
        groups = _groups(args.runs)
    except ValueError as e:
        parser.error(str(e))
    panels = []
    for initial, truth, named in groups:
        lines, buckets = refiners_table(initial, truth, named)
        print("\n".join(lines))
        panels.append((truth, buckets))
    if args.plot:
        plot(args.plot, panels, [n for n, _ in groups[0][2]])


if __name__ == "__main__":
    main()
