"""The greedy online tracker of the paper's supp. B (after Auto4D / 3DAL, inspired by AB3DMOT).

Per frame t, in the city frame (so ego motion does not look like object motion):

1. NMS at BEV IoU 0.1 on the detections, then drop detections scoring below ``score_threshold``.
2. Predict every tracklet's centre: ``2 p[t-1] - p[t-2]`` with two or more past frames (constant
   velocity), else ``p[t-1]``.
3. Greedy matching on centroid distance: pairs are taken nearest first, each tracklet and each
   detection at most once; a tracklet whose nearest free detection is farther than 5.0 m has no match.
4. A matched tracklet takes the detection and its score becomes ``c = (w c_prev + 1) / (w + 1)`` with
   ``w = sum_{i=1..n} 0.9^i``, ``n`` the tracklet's number of tracking steps so far (detection confidence
   is set to 1.0 for every matched detection). The detection's heading is turned by pi when it points
   more than 90 deg away from the tracklet's last one (the same footprint; beyond the paper).
5. An unmatched tracklet is extrapolated (centre and heading at constant rate, size kept) and its
   score decays: ``c = 0.9 c_prev``.
6. An unmatched detection starts a tracklet whose score is the detection's confidence.
7. Tracklets scoring below 0.1 end; then NMS at BEV IoU 0.1 over all live tracklets in the frame
   (by tracklet score) ends the suppressed ones.

Frames a track coasted through after its last detection (step 5 until it ended) are trimmed from
the returned track: they carry no observation. Coasted frames between detections are kept and
marked ``observed = False``. A finished track that travels 3 m or more heads along its travel.

``track_objects`` runs this online pass, then the offline passes: the same tracker backwards in
time, each forward track cut where the two disagree (``tracking/bidirectional.py``), then those of
``tracking/offline.py`` (fragments stitched, before the filters and again after them; nested
tracks, tracks with few observed frames and tracks with a low mean detection score dropped), then
``tracking/smoothing.py`` (one size per track, one box per static track, moving centres and
headings smoothed, coasted frames re-interpolated).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from labelformer_core.geometry.boxes import check_boxes
from labelformer_core.geometry.nms import rotated_nms
from labelformer_core.geometry.rotation import wrap_angle
from labelformer_core.tracking.bidirectional import backward_links, reverse_track, split_disputed
from labelformer_core.tracking.offline import StitchConfig, filter_tracks, stitch_fragments, suppress_nested
from labelformer_core.tracking.smoothing import SmoothConfig, smooth_track
from labelformer_core.tracking.track import Track, along, orient_track

__all__ = ["FrameDetections", "Track", "TrackerConfig", "along", "orient_track", "track_objects"]

_BEV = [0, 1, 3, 4, 6]


@dataclass(frozen=True)
class TrackerConfig:
    # before tracking (``first_stage_tracks``), where the log has its AV2 map: detections whose
    # centre lies farther than this from the drivable area are dropped (AV2's region of interest,
    # which its map API dilates by 5 m); 0 keeps them all
    map_roi_m: float = 5.0
    # off the map's extent (no ground height there): dropped too, as AV2's own region of interest
    # does; true keeps them (vehicles beyond the mapped streets, and more false positives)
    map_roi_keep_unmapped: bool = False
    nms_iou: float = 0.1  # on each frame's detections
    tracklet_nms_iou: float = 0.1  # over the live tracklets at the end of each frame
    score_threshold: float = 0.3
    match_distance_m: float = 5.0
    decay: float = 0.9  # both the score decay of a coasting tracklet and the base of w
    min_score: float = 0.1
    # the offline passes over the online tracks, in this order: the backward pass's check
    # (``tracking/bidirectional.py``; chosen on procedural tuning snippets: fewer ID switches,
    # tracks cut where it disagrees and stitched again), then ``tracking/offline.py``
    backward_check: bool = True
    stitch: StitchConfig = field(default_factory=StitchConfig)
    min_observed_frames: int = 3  # chosen on procedural tuning snippets: halves false-positive tracks
    nested_overlap: float = 0.2  # chosen on the same snippets: 0.1 starts dropping neighbours
    # on the same snippets, tracks whose detections average below 0.4 are false positives more
    # often than vehicles (``benchmarks/tracker_passes.py --score-bins``)
    min_mean_score: float = 0.4
    smooth: SmoothConfig = field(default_factory=SmoothConfig)  # last: one consistent box per object

    def __post_init__(self) -> None:
        if not self.map_roi_m >= 0:
            raise ValueError(f"tracker.map_roi_m must be >= 0 (0: off), got {self.map_roi_m}")
        if self.min_observed_frames < 1:
            raise ValueError(f"tracker.min_observed_frames must be >= 1, got {self.min_observed_frames}")
        if not 0.0 <= self.min_mean_score <= 1.0:
            raise ValueError(f"tracker.min_mean_score must be in [0, 1], got {self.min_mean_score}")


@dataclass(frozen=True)
class FrameDetections:
    """One frame's detections in the city frame."""

    timestamp_ns: int
    city_boxes: np.ndarray  # (N, 7)
    scores: np.ndarray  # (N,)

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "city_boxes", check_boxes(np.asarray(self.city_boxes).reshape(-1, 7), name="detections")
        )
        s = np.asarray(self.scores, dtype=np.float64).reshape(-1)
        if len(s) != len(self.city_boxes) or not np.isfinite(s).all():
            raise ValueError(
                f"detections: {len(s)} scores for {len(self.city_boxes)} boxes, all must be finite"
            )
        object.__setattr__(self, "scores", s)


class _DecaySums:
    """``upto(n) = sum_{i=1..n} decay^i``, summed in that order once for every n (a tracklet's
    weight is asked for at every step of every tracklet)."""

    def __init__(self, decay: float) -> None:
        self.decay = decay
        self.sums = [0.0]

    def upto(self, n: int) -> float:
        while len(self.sums) <= n:
            self.sums.append(self.sums[-1] + self.decay ** len(self.sums))
        return self.sums[n]


class _Tracklet:
    def __init__(self, tid: int, frame: int, box: np.ndarray, score: float) -> None:
        self.tid = tid
        self.frames = [frame]
        self.boxes = [box]
        self.scores = [score]
        self.det_scores = [score]
        self.observed = [True]

    @property
    def steps(self) -> int:
        return len(self.frames)

    def predict(self) -> np.ndarray:
        """Constant-velocity prediction of the next box (centre, z and heading), size kept."""
        last = self.boxes[-1].copy()
        if len(self.boxes) >= 2:
            prev = self.boxes[-2]
            last[:3] = 2 * self.boxes[-1][:3] - prev[:3]
            last[6] = wrap_angle(self.boxes[-1][6] + wrap_angle(self.boxes[-1][6] - prev[6]))
        return last


def track_objects(frames: Sequence[FrameDetections], cfg: TrackerConfig = TrackerConfig()) -> list[Track]:
    """The online tracker over consecutive frames, then the offline passes (links the backward pass
    disputes cut, fragments stitched, nested, short and low-scoring tracks dropped, fragments
    stitched again, boxes made consistent along each track); returns tracks sorted by id."""
    stamps = np.array([f.timestamp_ns for f in frames], dtype=np.int64)
    tracks, apart = online_tracks(frames, cfg), frozenset()
    if cfg.backward_check:
        backward = [reverse_track(t, len(frames), stamps) for t in online_tracks(list(frames)[::-1], cfg)]
        first_new_id = max((t.track_id for t in tracks), default=-1) + 1
        links = backward_links(backward)
        tracks, apart = split_disputed(tracks, links, first_new_id, cfg.stitch.fit_frames)
    tracks = stitch_fragments(tracks, stamps, cfg.stitch, apart)
    tracks = suppress_nested(tracks, cfg.nested_overlap)
    tracks = filter_tracks(tracks, cfg.min_observed_frames, cfg.min_mean_score)
    # again: a fragment whose end went to a piece the filters then dropped
    tracks = stitch_fragments(tracks, stamps, cfg.stitch, apart)
    return [smooth_track(t, cfg.smooth) for t in tracks]


def online_tracks(frames: Sequence[FrameDetections], cfg: TrackerConfig = TrackerConfig()) -> list[Track]:
    """The supp. B tracker (module docstring) over consecutive frames; tracks sorted by id."""
    live: list[_Tracklet] = []
    done: list[_Tracklet] = []
    next_id = 0
    weights = _DecaySums(cfg.decay)
    for t, det in enumerate(frames):
        keep = rotated_nms(det.city_boxes[:, _BEV], det.scores, cfg.nms_iou)
        keep = keep[det.scores[keep] >= cfg.score_threshold]
        boxes, scores = det.city_boxes[keep], det.scores[keep]

        predicted = np.array([trk.predict() for trk in live]).reshape(-1, 7)
        dist = np.hypot(predicted[:, None, 0] - boxes[None, :, 0], predicted[:, None, 1] - boxes[None, :, 1])
        match = _greedy_match(dist, cfg.match_distance_m)

        taken = set()
        for j, trk in enumerate(live):
            l = match[j]
            if l >= 0:
                w = weights.upto(trk.steps)
                trk.scores.append((w * trk.scores[-1] + 1.0) / (w + 1.0))
                trk.boxes.append(along(boxes[l], trk.boxes[-1][6]))
                trk.det_scores.append(float(scores[l]))
                trk.observed.append(True)
                taken.add(l)
            else:
                trk.scores.append(cfg.decay * trk.scores[-1])
                trk.boxes.append(predicted[j])
                trk.det_scores.append(np.nan)
                trk.observed.append(False)
            trk.frames.append(t)
        for l in range(len(boxes)):
            if l not in taken:
                live.append(_Tracklet(next_id, t, boxes[l].copy(), float(scores[l])))
                next_id += 1

        survivors = [trk for trk in live if trk.scores[-1] >= cfg.min_score]
        done.extend(trk for trk in live if trk.scores[-1] < cfg.min_score)
        if survivors:
            current = np.array([trk.boxes[-1] for trk in survivors])
            kept = set(
                rotated_nms(
                    current[:, _BEV], np.array([trk.scores[-1] for trk in survivors]), cfg.tracklet_nms_iou
                ).tolist()
            )
            done.extend(trk for i, trk in enumerate(survivors) if i not in kept)
            survivors = [trk for i, trk in enumerate(survivors) if i in kept]
        live = survivors
    done.extend(live)
    return [_finish(trk, frames) for trk in sorted(done, key=lambda trk: trk.tid)]


def _greedy_match(dist: np.ndarray, gate_m: float) -> np.ndarray:
    """(T, D) distances -> (T,) matched detection per tracklet or -1; nearest pairs first, one-to-one."""
    match = np.full(dist.shape[0], -1, dtype=np.int64)
    if dist.size == 0:
        return match
    used_t, used_d = np.zeros(dist.shape[0], bool), np.zeros(dist.shape[1], bool)
    for flat in np.argsort(dist, axis=None, kind="stable"):
        j, l = divmod(int(flat), dist.shape[1])
        if dist[j, l] > gate_m:
            break
        if not used_t[j] and not used_d[l]:
            match[j] = l
            used_t[j] = used_d[l] = True
    return match


def _finish(trk: _Tracklet, frames: Sequence[FrameDetections]) -> Track:
    last_obs = max(i for i, o in enumerate(trk.observed) if o)
    n = last_obs + 1
    fidx = np.asarray(trk.frames[:n], dtype=np.int64)
    return Track(
        track_id=trk.tid,
        frame_index=fidx,
        timestamps_ns=np.array([frames[i].timestamp_ns for i in fidx], dtype=np.int64),
        city_boxes=orient_track(np.asarray(trk.boxes[:n])),
        track_scores=np.asarray(trk.scores[:n]),
        detection_scores=np.asarray(trk.det_scores[:n]),
        observed=np.asarray(trk.observed[:n]),
    )
