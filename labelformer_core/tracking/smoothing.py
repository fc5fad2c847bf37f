"""One box per object, consistent along its track: the last offline pass over the tracker's output
(beyond the paper's supp. B; after the static/dynamic split of 3DAL and the track-level box
consistency of offline trackers such as CTRL).

A detector estimates every sweep's box on its own: the size of a rigid object changes from sweep to
sweep (a partial view gives a short box), a parked car's centre and heading wander with the
viewpoint, and coasted frames continue the last velocity past where the object reappears. Offline
the whole track is known, so ``smooth_track``:

1. gives every frame one size: the score-weighted median of the observed frames' length, width and
   height;
2. a static track (its mean centre over the first ``end_frames`` observed frames and over the last
   ones less than ``static_max_travel_m`` apart) gets one box: the score-weighted median centre and
   the score-weighted mean heading axis (modulo pi; the track keeps its front);
3. a moving track keeps its motion: each observed centre is the value at that frame of a
   score-weighted straight-line fit over the observed frames within ``centre_half_window`` frames,
   each heading the median of the observed headings within ``heading_half_window`` frames;
4. the coasted frames between observed ones are re-interpolated (centre, size and heading between
   the observed frames on either side) instead of the online tracker's extrapolation from one side.

Detection scores weigh the frames (a confident detection sees the object better); the observed
flags, frame indices, timestamps and scores stay as they are.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.tracking.track import Track, along, interpolate_boxes


@dataclass(frozen=True)
class SmoothConfig:
    """``enabled=False``: tracks as the tracker made them. Defaults chosen on procedural tuning
    snippets (``benchmarks/tracker_passes.py``)."""

    enabled: bool = True
    static_max_travel_m: float = 2.0
    end_frames: int = 5
    centre_half_window: int = 5  # 0: moving centres as detected
    heading_half_window: int = 2  # 0: moving headings as detected

    def __post_init__(self) -> None:
        if self.static_max_travel_m < 0 or self.end_frames < 1:
            raise ValueError(
                "tracker.smooth: static_max_travel_m must be >= 0 and end_frames >= 1, got "
                f"{self.static_max_travel_m}, {self.end_frames}"
            )
        if self.centre_half_window < 0 or self.heading_half_window < 0:
            raise ValueError(
                "tracker.smooth: centre_half_window and heading_half_window must be >= 0, got "
                f"{self.centre_half_window}, {self.heading_half_window}"
            )


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The smallest value at which the cumulative weight reaches half the total (weights > 0)."""
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def axial_mean(yaw_rad: np.ndarray, weights: np.ndarray) -> float:
    """Weighted mean heading axis in (-pi/2, pi/2]: the mean of the doubled angles, halved."""
    doubled = 2.0 * yaw_rad
    return float(np.arctan2(weights @ np.sin(doubled), weights @ np.cos(doubled)) / 2.0)


def stays_put(xy: np.ndarray, max_travel_m: float, end_frames: int) -> bool:
    """Whether (K, 2) centres' mean over the first ``end_frames`` lies less than ``max_travel_m``
    from their mean over the last ones: the static rule."""
    k = min(end_frames, len(xy))
    return bool(np.hypot(*(xy[-k:].mean(axis=0) - xy[:k].mean(axis=0))) < max_travel_m)


def is_static(track: Track, cfg: SmoothConfig) -> bool:
    """Whether the track's mean observed centre moves less than ``static_max_travel_m`` from its
    first ``end_frames`` observed frames to its last ones."""
    return stays_put(track.city_boxes[track.observed, :2], cfg.static_max_travel_m, cfg.end_frames)


def local_line(x: np.ndarray, y: np.ndarray, w: np.ndarray, half_window: int) -> np.ndarray:
    """(K,) increasing frame numbers, (K, C) values, (K,) weights -> (K, C): at each x, the weighted
    least-squares line through the points within ``half_window`` frames, evaluated there (the
    weighted mean where those points share one x). Window sums from prefix sums: O(K)."""
    y0 = y.mean(axis=0)  # city coordinates are large: sums of offsets keep the precision
    y = y - y0
    xf = x.astype(np.float64) - x.mean()
    lo = np.searchsorted(x, x - half_window, side="left")  # (K,) each window [lo, hi)
    hi = np.searchsorted(x, x + half_window, side="right")

    def window_sum(v: np.ndarray) -> np.ndarray:  # (K, ...) -> (K, ...) sums over each window
        c = np.concatenate([np.zeros((1, *v.shape[1:])), np.cumsum(v, axis=0)])
        return c[hi] - c[lo]

    s0, sx, sxx = window_sum(w), window_sum(w * xf), window_sum(w * xf**2)  # (K,) each
    sy, sxy = window_sum(w[:, None] * y), window_sum((w * xf)[:, None] * y)  # (K, C) each
    # about each window's own frame xi: s1 = sum w dx, s2 = sum w dx^2, t1 = sum w dx y
    s1, s2 = sx - xf * s0, sxx - 2 * xf * sx + xf**2 * s0
    t1 = sxy - xf[:, None] * sy
    det = s0 * s2 - s1**2
    line = det > 1e-9 * np.maximum(s0 * s2, 1e-12)
    safe = np.where(line, det, 1.0)[:, None]
    # the line's value at dx = 0: (s2 t0 - s1 t1) / det; the weighted mean where the x are all one
    return y0 + np.where(line[:, None], (s2[:, None] * sy - s1[:, None] * t1) / safe, sy / s0[:, None])


def running_median(x: np.ndarray, y: np.ndarray, half_window: int) -> np.ndarray:
    """(K,) frame numbers, (K,) values -> (K,) the median of the values within ``half_window`` frames."""
    return np.array([np.median(y[np.abs(x - xi) <= half_window]) for xi in x])


def interpolate_coasted(track: Track) -> Track:
    """Coasted frames between observed ones: centre, size and heading interpolated linearly between
    the observed frames on either side (headings unwrapped first)."""
    obs = np.flatnonzero(track.observed)
    if len(obs) == len(track) or len(obs) < 2:
        return track
    return replace(track, city_boxes=interpolate_boxes(track.city_boxes, obs))


def smooth_track(track: Track, cfg: SmoothConfig = SmoothConfig()) -> Track:
    """One track's boxes made consistent (module docstring); a track is returned as it is when
    ``cfg.enabled`` is off or it has no observed frame."""
    obs = np.flatnonzero(track.observed)
    if not cfg.enabled or len(obs) == 0:
        return track
    boxes = track.city_boxes.copy()  # (M, 7)
    w = np.nan_to_num(track.detection_scores[obs], nan=0.0) + 1e-6  # (K,) every frame counts a little
    for c in (3, 4, 5):
        boxes[:, c] = weighted_median(boxes[obs, c], w)
    if is_static(track, cfg):
        for c in (0, 1, 2):
            boxes[:, c] = weighted_median(boxes[obs, c], w)
        boxes[:, 6] = along(np.r_[np.zeros(6), axial_mean(boxes[obs, 6], w)], boxes[obs[0], 6])[6]
        return replace(track, city_boxes=boxes)
    if cfg.centre_half_window > 0:
        boxes[obs, :3] = local_line(obs, boxes[obs, :3], w, cfg.centre_half_window)
    if cfg.heading_half_window > 0:
        boxes[obs, 6] = wrap_angle(running_median(obs, np.unwrap(boxes[obs, 6]), cfg.heading_half_window))
    return interpolate_coasted(replace(track, city_boxes=boxes))
