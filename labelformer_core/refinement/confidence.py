"""A confidence per refined box that means something: its predicted BEV IoU with the truth.

Beyond the paper. The first stage's ``score`` is the tracklet confidence of the tracker (near 1 on
any long track), which says little about how good one box is. ``ConfidenceModel`` maps features of
each box (below) to a predicted IoU: a logistic model of the odds that the box is good (IoU >=
GOOD_IOU, the bar a reviewer routes by), then a monotone (isotonic) map of its output to the
boxes' IoUs, fitted on the same boxes, so that among the boxes scored ~s the mean IoU is ~s. A team
can route the low-confidence boxes to humans.

Features of frame i of a track (``box_features``; the initial and the refined row of one track):
the tracker's score at i and its mean over the track; the score of the detection at i (0 where the
tracker coasted), its mean over the track's detected frames, the share of frames without one, the
lowest detection score over frames i-2..i+2 and log(1 + frames to the nearest detected frame);
log(1 + points) in the frame's crop and log(1 + the track's median points); log of the track's
length; how far refinement moved the box (centre m, heading rad mod pi, size m); how far the
initial and the refined centre lie from the mean of their two neighbours (a jittery track); where
in the track the frame lies (0 the middle frame, 1 the first or the last: refinement has context on
one side only there); log of the refined box's length and width; the track's speed (first to last
refined centre over its duration, m/s).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.tracks import TrackRow

# The logistic ranks boxes by their odds of IoU >= GOOD_IOU, the bar a reviewer routes by (review
# cost in ``evaluation/metrics.py``); its isotonic map then turns that rank into the expected IoU.
GOOD_IOU = 0.7

FEATURES = (
    "track score",
    "mean track score",
    "detection score",
    "mean detection score",
    "share of frames without a detection",
    "log points",
    "log track length",
    "refinement shift m",
    "refinement heading change rad",
    "refinement size change m",
    "initial jitter m",
    "track end",
    "log refined length",
    "log refined width",
    "log median points",
    "refined jitter m",
    "lowest detection score within 2 frames",
    "track speed m/s",
    "log frames to the nearest detection",
)


def box_features(initial: TrackRow, refined: TrackRow) -> np.ndarray:
    """(M, len(FEATURES)) features of each frame of one track (module docstring)."""
    if initial.traj_boxes.shape != refined.traj_boxes.shape:
        raise ValueError(
            f"track {initial.log_id}/{initial.track_id}: initial and refined rows differ in length"
        )
    a, b = initial.traj_boxes, refined.traj_boxes  # (M, 7) each, the same trajectory frame
    m = len(a)
    position = np.abs(np.linspace(-1.0, 1.0, m)) if m > 1 else np.zeros(1)
    det = initial.detection_scores  # (M,)
    detected = det > 0  # (M,) frames the tracker did not coast
    mean_detection = det[detected].mean() if detected.any() else 0.0
    nearest = np.flatnonzero(detected)
    to_detection = (
        np.abs(np.arange(m)[:, None] - nearest[None]).min(axis=1) if len(nearest) else np.full(m, m)
    )  # (M,) frames to the nearest frame with a detection
    window = np.pad(det, 2, mode="edge")
    lowest_near = np.stack([window[k : k + m] for k in range(5)]).min(axis=0)  # (M,) over frames i-2..i+2
    duration_s = max((initial.timestamps_ns[-1] - initial.timestamps_ns[0]) / 1e9, 0.1)
    points = np.diff(initial.points_offsets)  # (M,)
    return np.stack(
        [
            initial.scores,
            np.full(m, initial.scores.mean()),
            det,
            np.full(m, mean_detection),
            np.full(m, 1.0 - detected.mean()),
            np.log1p(points),
            np.full(m, np.log(m)),
            np.hypot(*(b[:, :2] - a[:, :2]).T),
            np.abs(wrap_angle(2 * (b[:, 6] - a[:, 6]))) / 2,
            np.abs(b[:, 3:5] - a[:, 3:5]).sum(axis=1),
            _jitter(a),
            position,
            np.log(np.maximum(b[:, 3], 1e-3)),
            np.log(np.maximum(b[:, 4], 1e-3)),
            np.full(m, np.log1p(np.median(points))),
            _jitter(b),
            lowest_near,
            np.full(m, np.hypot(*(b[-1, :2] - b[0, :2])) / duration_s),
            np.log1p(to_detection),
        ],
        axis=1,
    )  # (M, F)


def _jitter(boxes: np.ndarray) -> np.ndarray:
    """(M,) how far each centre lies from the mean of its two neighbours (0 at the ends)."""
    out = np.zeros(len(boxes))
    if len(boxes) >= 3:
        out[1:-1] = np.hypot(*(boxes[1:-1, :2] - (boxes[:-2, :2] + boxes[2:, :2]) / 2).T)
    return out


@dataclass(frozen=True)
class ConfidenceModel:
    """Standardised features -> logistic -> isotonic map; ``predict`` gives the IoU it expects."""

    mean: np.ndarray  # (F,)
    std: np.ndarray  # (F,)
    weights: np.ndarray  # (F,)
    bias: float
    iso_x: np.ndarray  # (K,) logistic outputs, increasing
    iso_y: np.ndarray  # (K,) the mean IoU there, non-decreasing

    def __post_init__(self) -> None:
        f = len(FEATURES)
        if self.mean.shape != (f,) or self.std.shape != (f,) or self.weights.shape != (f,):
            raise ValueError(f"a confidence model needs {f} features ({', '.join(FEATURES)})")
        if len(self.iso_x) != len(self.iso_y) or len(self.iso_x) < 1 or np.any(np.diff(self.iso_x) < 0):
            raise ValueError("a confidence model's isotonic map needs matching, increasing knots")

    def logistic(self, features: np.ndarray) -> np.ndarray:
        z = (np.asarray(features, dtype=np.float64) - self.mean) / self.std @ self.weights + self.bias
        return 1.0 / (1.0 + np.exp(-z))

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(N, F) -> (N,) the expected BEV IoU with the truth, in [0, 1]."""
        return np.clip(np.interp(self.logistic(features), self.iso_x, self.iso_y), 0.0, 1.0)

    def to_dict(self) -> dict:
        arrays = {k: getattr(self, k).tolist() for k in ("mean", "std", "weights", "iso_x", "iso_y")}
        return {"features": list(FEATURES), **arrays, "bias": self.bias}

    @classmethod
    def from_dict(cls, d: dict) -> ConfidenceModel:
        if list(d.get("features", [])) != list(FEATURES):
            raise ValueError(f"confidence model features {d.get('features')} are not {list(FEATURES)}")
        arrays = {k: np.asarray(d[k], dtype=np.float64) for k in ("mean", "std", "weights", "iso_x", "iso_y")}
        return cls(**arrays, bias=float(d["bias"]))


def save_confidence(model: ConfidenceModel, path: str | Path, provenance: dict) -> None:
    Path(path).write_text(json.dumps({**model.to_dict(), "provenance": provenance}, indent=1) + "\n")


def load_confidence(path: str | Path) -> ConfidenceModel:
    try:
        return ConfidenceModel.from_dict(json.loads(Path(path).read_text()))
    except (OSError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path}: not a confidence model ({err})") from err


def fit_confidence(
    features: np.ndarray,
    iou: np.ndarray,
    good_iou: float | None = GOOD_IOU,
    l2: float = 1e-3,
    steps: int = 50,
) -> ConfidenceModel:
    """Fit on (N, F) features and (N,) IoUs in [0, 1]: the logistic by Newton's method on the
    cross-entropy (+ ``l2`` on the weights) with the targets IoU >= ``good_iou`` (None: the IoUs
    themselves as soft targets), then the isotonic map of its outputs to the mean IoU
    (pool-adjacent-violators), so the model predicts the IoU whatever its logistic was fitted to."""
    x = np.asarray(features, dtype=np.float64)
    y = np.clip(np.asarray(iou, dtype=np.float64), 0.0, 1.0)
    if x.ndim != 2 or x.shape[1] != len(FEATURES) or len(x) != len(y) or len(y) < len(FEATURES) + 1:
        raise ValueError(f"fit_confidence needs (N, {len(FEATURES)}) features and N > {len(FEATURES)} IoUs")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("fit_confidence: non-finite features or IoUs")
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    z = np.hstack([(x - mean) / std, np.ones((len(x), 1))])  # (N, F + 1)
    t = y if good_iou is None else (y >= good_iou).astype(np.float64)  # (N,) the logistic's targets
    if t.min() == t.max():
        t = y  # every box on one side of the bar: rank by the IoUs themselves
    theta = np.zeros(z.shape[1])
    theta[-1] = np.log(t.mean() + 1e-6) - np.log(1 - t.mean() + 1e-6)
    reg = np.full(z.shape[1], l2 * len(y))
    reg[-1] = 0.0
    for _ in range(steps):
        p = 1.0 / (1.0 + np.exp(-(z @ theta)))
        grad = z.T @ (p - t) + reg * theta
        hess = (z * (p * (1 - p))[:, None]).T @ z + np.diag(reg) + 1e-9 * np.eye(len(theta))
        step = np.linalg.solve(hess, grad)
        theta -= step
        if np.abs(step).max() < 1e-8:
            break
    p = 1.0 / (1.0 + np.exp(-(z @ theta)))
    iso_x, iso_y = isotonic(p, y)
    return ConfidenceModel(mean, std, theta[:-1], float(theta[-1]), iso_x, iso_y)


def isotonic(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pool-adjacent-violators: the non-decreasing step fit of y on x, as knots (block means of x,
    block means of y) for ``np.interp``."""
    order = np.argsort(x, kind="stable")
    xs, ys = np.asarray(x, np.float64)[order], np.asarray(y, np.float64)[order]
    sums_x, sums_y, counts = [], [], []
    for xi, yi in zip(xs, ys):
        sums_x.append(xi)
        sums_y.append(yi)
        counts.append(1)
        while len(counts) > 1 and sums_y[-2] / counts[-2] >= sums_y[-1] / counts[-1]:
            sx, sy, c = sums_x.pop(), sums_y.pop(), counts.pop()
            sums_x[-1] += sx
            sums_y[-1] += sy
            counts[-1] += c
    c = np.asarray(counts, np.float64)
    return np.asarray(sums_x) / c, np.asarray(sums_y) / c
