"""A confidence per refined box that means something: its predicted BEV IoU with the truth.

Beyond the paper. The first stage's ``score`` is the tracklet confidence of the tracker (near 1 on
any long track), which says little about how good one box is. ``ConfidenceModel`` maps features of
each box (below) to a predicted IoU: a logistic model fitted to the boxes' IoUs as soft targets
(cross-entropy, so the mean prediction matches the mean IoU), then a monotone (isotonic) map of its
output fitted on the same boxes, so that among the boxes scored ~s the mean IoU is ~s. A team can
route the low-confidence boxes to humans.

Features of frame i of a track (``box_features``; the initial and the refined row of one track):
the tracker's score at i and its mean over the track; the score of the detection at i (0 where the
tracker coasted), its mean over the track's detected frames and the share of frames without one;
log(1 + points) in the frame's crop; log of the track's length; how far refinement moved the box
(centre m, heading rad mod pi, size m); how far the initial centre lies from the mean of its two
neighbours (a jittery first stage); where in the track the frame lies (0 the middle frame, 1 the
first or the last: refinement has context on one side only there).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.tracks import TrackRow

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
)


def box_features(initial: TrackRow, refined: TrackRow) -> np.ndarray:
    """(M, len(FEATURES)) features of each frame of one track (module docstring)."""
    if initial.traj_boxes.shape != refined.traj_boxes.shape:
        raise ValueError(
            f"track {initial.log_id}/{initial.track_id}: initial and refined rows differ in length"
        )
    a, b = initial.traj_boxes, refined.traj_boxes  # (M, 7) each, the same trajectory frame
    m = len(a)
    jitter = np.zeros(m)
    if m >= 3:
        jitter[1:-1] = np.hypot(*(a[1:-1, :2] - (a[:-2, :2] + a[2:, :2]) / 2).T)
    position = np.abs(np.linspace(-1.0, 1.0, m)) if m > 1 else np.zeros(1)
    detected = initial.detection_scores > 0  # (M,) frames the tracker did not coast
    mean_detection = initial.detection_scores[detected].mean() if detected.any() else 0.0
    return np.stack(
        [
            initial.scores,
            np.full(m, initial.scores.mean()),
            initial.detection_scores,
            np.full(m, mean_detection),
            np.full(m, 1.0 - detected.mean()),
            np.log1p(np.diff(initial.points_offsets)),
            np.full(m, np.log(m)),
            np.hypot(*(b[:, :2] - a[:, :2]).T),
            np.abs(wrap_angle(2 * (b[:, 6] - a[:, 6]))) / 2,
            np.abs(b[:, 3:5] - a[:, 3:5]).sum(axis=1),
            jitter,
            position,
        ],
        axis=1,
    )  # (M, F)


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
    features: np.ndarray, iou: np.ndarray, l2: float = 1e-3, steps: int = 50
) -> ConfidenceModel:
    """Fit on (N, F) features and (N,) IoUs in [0, 1]: the logistic by Newton's method on the
    cross-entropy with the IoUs as soft targets (+ ``l2`` on the weights), then the isotonic map
    (pool-adjacent-violators on the logistic outputs)."""
    x = np.asarray(features, dtype=np.float64)
    y = np.clip(np.asarray(iou, dtype=np.float64), 0.0, 1.0)
    if x.ndim != 2 or x.shape[1] != len(FEATURES) or len(x) != len(y) or len(y) < len(FEATURES) + 1:
        raise ValueError(f"fit_confidence needs (N, {len(FEATURES)}) features and N > {len(FEATURES)} IoUs")
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("fit_confidence: non-finite features or IoUs")
    mean, std = x.mean(axis=0), x.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    z = np.hstack([(x - mean) / std, np.ones((len(x), 1))])  # (N, F + 1)
    theta = np.zeros(z.shape[1])
    theta[-1] = np.log(y.mean() + 1e-6) - np.log(1 - y.mean() + 1e-6)
    reg = np.full(z.shape[1], l2 * len(y))
    reg[-1] = 0.0
    for _ in range(steps):
        p = 1.0 / (1.0 + np.exp(-(z @ theta)))
        grad = z.T @ (p - y) + reg * theta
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
