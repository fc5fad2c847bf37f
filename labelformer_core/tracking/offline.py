"""Offline passes over the online tracker's output (beyond the paper's supp. B): whole-object tracks.

An online tracker cuts one object into fragments: a missed detection or a noisy one throws the
constant-velocity prediction past the 5 m gate, a new tracklet is born next to the coasting one, and
the tracklet NMS later ends the older. Offline the whole log is known, so:

1. ``stitch_fragments`` joins fragment pairs (A, B), B starting at most ``max_gap_frames``
   after A's last frame (or up to ``max_overlap_frames`` before it), when A's centre
   extrapolated forward to B's first observed frame and B's centre extrapolated backward to A's last
   observed frame both land near the other's box: constant-velocity least-squares fits over at most
   ``fit_frames`` observed frames at each end (or, where it misses less, a static object: the two
   ends' mean centres), mean of the two misses <= ``gate_m`` + ``gate_per_frame_m`` per frame
   between them. Where both fragments observed the same frame, their centres must agree within
   ``gate_m`` (two objects side by side are not one). A parked object hidden for longer (traffic
   passing in front of it) joins across up to ``max_static_gap_frames``: both fragments slower
   than ``static_max_speed_m_per_frame`` (a fit over all of each one's observed frames) and the two
   ends' mean centres within ``gate_m``. Where no pair joins as it is, a fragment's end may have
   slid off its object (for a few frames the detector's box of it drifted onto a neighbour, then
   the object's own box came back and began the next fragment): up to ``max_trim_frames`` observed
   frames cut off the earlier fragment's end and / or the later one's start, fewest first, join
   them; the cut frames are dropped, and such a pair joins as a static object only if both are
   slow. Pairs by frames cut, miss over gate, then gap, each end used once, none of the ``apart``
   pairs; chains merge. In a merged track every frame takes its observed box (of two: the
   higher detection score), the frames between fragments are interpolated (``observed = False``),
   the headings are made consistent and point along the travel again.
2. ``suppress_nested`` drops a track lying inside one observed more often (a large vehicle's end
   detected as a car of its own next to the whole-vehicle box, at a BEV IoU the NMS lets through).
3. ``filter_tracks`` drops tracks with fewer than ``min_observed_frames`` observed frames and
   tracks whose mean detection score over their observed frames is below ``min_mean_score`` (a
   detector fires on a sign or a hedge for a whole log at scores just above its threshold; a
   vehicle it sees scores higher on most frames).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from labelformer_core.geometry.iou import bev_iou_pairs
from labelformer_core.tracking.track import Track, along, interpolate_boxes, orient_track, track_piece

_BEV = [0, 1, 3, 4, 6]
MAX_SPEED_M_PER_FRAME = 5.0  # 180 km/h at 10 Hz: fragments farther apart are not one object


@dataclass(frozen=True)
class StitchConfig:
    # max_gap_frames, max_overlap_frames and max_static_gap_frames all 0: no stitching
    max_gap_frames: int = 10
    max_overlap_frames: int = 10
    gate_m: float = 2.0
    gate_per_frame_m: float = 0.2
    fit_frames: int = 5
    # a parked object hidden for longer (a car passing in front of it) stays where it was: two static
    # fragments join across up to this many frames when their mean centres agree within gate_m
    max_static_gap_frames: int = 50
    static_max_speed_m_per_frame: float = 0.1  # 1 m/s: what "static" means for both fragments
    # a fragment's end that wandered off its object (for a few frames the detector's box of it slid
    # toward a neighbour, then the object's own box came back and started the next fragment): where
    # no pair joins as it is, up to this many observed frames cut off the end of the earlier fragment
    # and / or the start of the later one, fewest first, to join them; the cut frames are dropped
    # (boxes off the object). 0: nothing cut
    max_trim_frames: int = 10

    def __post_init__(self) -> None:
        if (
            min(
                self.max_gap_frames, self.max_overlap_frames, self.max_static_gap_frames, self.max_trim_frames
            )
            < 0
            or self.fit_frames < 1
        ):
            raise ValueError(
                "tracker.stitch: max_gap_frames, max_overlap_frames, max_static_gap_frames and "
                f"max_trim_frames must be >= 0, fit_frames >= 1, got {self.max_gap_frames}, "
                f"{self.max_overlap_frames}, {self.max_static_gap_frames}, {self.max_trim_frames}, {self.fit_frames}"
            )
        if self.static_max_speed_m_per_frame < 0:
            raise ValueError(
                f"tracker.stitch.static_max_speed_m_per_frame must be >= 0, got {self.static_max_speed_m_per_frame}"
            )
        if self.gate_m <= 0 or self.gate_per_frame_m < 0:
            raise ValueError(
                f"tracker.stitch: gate_m must be > 0 and gate_per_frame_m >= 0, got {self.gate_m}, {self.gate_per_frame_m}"
            )


def _velocity(obs: Sequence[int], x: Sequence[float], y: Sequence[float]) -> tuple[float, float]:
    """(m per frame in x, in y) of a constant-velocity least-squares fit to centres (x, y) observed
    at frames ``obs``; one frame: zero. Plain floats: the fits run on 1-10 points, where numpy's
    per-call cost is most of the time (the stitching's pairs run into the tens of thousands)."""
    n = len(obs)
    if n == 1:
        return 0.0, 0.0
    mean = sum(obs) / n
    t = [f - mean for f in obs]  # centred times
    tt = sum(v * v for v in t)
    return sum(a * b for a, b in zip(t, x)) / tt, sum(a * b for a, b in zip(t, y)) / tt


def _centre_at(obs: Sequence[int], x: Sequence[float], y: Sequence[float], at: int) -> tuple[float, float]:
    """The centre at frame ``at`` of a constant-velocity least-squares fit to centres (x, y) observed
    at frames ``obs``; one frame: that centre."""
    n = len(obs)
    vx, vy = _velocity(obs, x, y)
    dt = at - sum(obs) / n
    return sum(x) / n + vx * dt, sum(y) / n + vy * dt


def junction_cost(a: Track, b: Track, cfg: StitchConfig) -> float:
    """How far apart fragment ``a`` (starting first) and ``b`` are where one would hand over to the
    other: the mean of the misses (m) of a's last ``fit_frames`` observed centres extrapolated to b's
    first observed frame and of b's first ones extrapolated back to a's last (constant velocity,
    least squares; a static object when that misses less), over the gate (<= 1: stitchable);
    ``inf`` where they cannot be one object."""
    return _junction(_Ends.of(a), _Ends.of(b), cfg)


@dataclass(frozen=True)
class _Ends:
    """What a junction needs of a fragment: its first and last frame, its K observed frames and
    their centres' x and y (lists of K). Its cut versions and their speeds are made once: one
    fragment meets many partners."""

    first: int
    last: int
    obs: list[int]
    x: list[float]
    y: list[float]
    _cuts: dict[tuple[int, int], _Ends] = field(default_factory=dict, compare=False, repr=False)

    @staticmethod
    def of(track: Track) -> _Ends:
        obs = track.frame_index[track.observed]
        xy = _centres(track, obs)
        first, last = int(track.frame_index[0]), int(track.frame_index[-1])
        return _Ends(first, last, obs.tolist(), xy[:, 0].tolist(), xy[:, 1].tolist())

    def cut(self, head: int, tail: int) -> _Ends:
        """Without the first ``head`` and last ``tail`` observed frames (at least one left)."""
        if not head and not tail:
            return self
        if (head, tail) not in self._cuts:
            k = slice(head, len(self.obs) - tail)
            obs = self.obs[k]
            self._cuts[head, tail] = _Ends(
                obs[0] if head else self.first, obs[-1] if tail else self.last, obs, self.x[k], self.y[k]
            )
        return self._cuts[head, tail]

    @cached_property
    def speed_m_per_frame(self) -> float:
        """From a constant-velocity fit over all its observed frames."""
        return math.hypot(*_velocity(self.obs, self.x, self.y))

    @cached_property
    def index(self) -> dict[int, int]:
        """Observed frame -> its position in ``obs``."""
        return {f: k for k, f in enumerate(self.obs)}


def _junction(a: _Ends, b: _Ends, cfg: StitchConfig, cut: bool = False) -> float:
    """``junction_cost`` of two fragments' ends; ``cut``: ends cut off, so where the fragments
    were observed together no longer tells two objects apart, and only a slow pair may join as a
    static object (two cars of a queue, one behind the other, have nearby mean centres)."""
    gap = b.first - a.last - 1  # < 0: frames both hold
    longest = max(cfg.max_gap_frames, cfg.max_static_gap_frames)
    if b.last <= a.last or not -cfg.max_overlap_frames <= gap <= longest:
        return math.inf
    na = bisect.bisect_left(a.obs, b.obs[0])  # a's observed frames before b's first
    if na == 0:
        return math.inf
    # a's other frames, those b may also have observed: observed apart at the same time, two objects
    b_at = b.index
    apart = [
        math.hypot(a.x[i] - b.x[k], a.y[i] - b.y[k])
        for i in range(na, len(a.obs))
        if (k := b_at.get(a.obs[i])) is not None
    ]
    if apart and sum(apart) / len(apart) > cfg.gate_m:
        return math.inf
    k = slice(max(0, na - cfg.fit_frames), na)
    a_fit, a_x, a_y = a.obs[k], a.x[k], a.y[k]  # a's last fit_frames observed before b starts
    nb = bisect.bisect_right(b.obs, a_fit[-1])  # b's first observed frames after those
    k = slice(nb, nb + cfg.fit_frames)
    b_fit, b_x, b_y = b.obs[k], b.x[k], b.y[k]
    fa, fb = a_fit[-1], b_fit[0]
    fx, fy = _centre_at(a_fit, a_x, a_y, fb)
    forward = math.hypot(fx - b_x[0], fy - b_y[0])  # a carried on to b's first frame
    bx, by = _centre_at(b_fit, b_x, b_y, fa)
    backward = math.hypot(bx - a_x[-1], by - a_y[-1])  # b carried back to a's last
    static = math.hypot(sum(a_x) / len(a_x) - sum(b_x) / len(b_x), sum(a_y) / len(a_y) - sum(b_y) / len(b_y))
    if gap > cfg.max_gap_frames or cut:
        # its speed from all of each fragment's observed frames: a 5-frame fit of noisy detections
        # is too unsure to tell 1 m/s from standing still
        slow = max(a.speed_m_per_frame, b.speed_m_per_frame)
        if gap > cfg.max_gap_frames:  # only a parked object waits this long
            return static / cfg.gate_m if slow <= cfg.static_max_speed_m_per_frame else math.inf
        if slow > cfg.static_max_speed_m_per_frame:
            static = math.inf
    return min(0.5 * (forward + backward), static) / (cfg.gate_m + cfg.gate_per_frame_m * (fb - fa - 1))


def _centres(track: Track, frame_index: np.ndarray) -> np.ndarray:
    """(K, 2) BEV centres of ``track`` at (K,) of its frames."""
    return track.city_boxes[np.searchsorted(track.frame_index, frame_index), :2]


def merge_fragments(fragments: Sequence[Track], timestamps_ns: np.ndarray) -> Track:
    """One track from fragments of one object (ordered by start; ``timestamps_ns``: (F,) of every
    input frame). The first fragment's id."""
    first, last = (
        min(int(t.frame_index[0]) for t in fragments),
        max(int(t.frame_index[-1]) for t in fragments),
    )
    n = last - first + 1
    boxes = np.full((n, 7), np.nan)
    track_scores, det_scores = np.full(n, np.nan), np.full(n, np.nan)
    observed = np.zeros(n, dtype=bool)
    for t in fragments:
        k = t.frame_index - first
        held = np.where(observed[k], det_scores[k], -np.inf)  # the detection score a frame holds so far
        better = t.observed & (np.nan_to_num(t.detection_scores, nan=-np.inf) > held)
        take = np.isnan(boxes[k, 0]) | better
        boxes[k[take]] = t.city_boxes[take]
        track_scores[k[take]], det_scores[k[take]] = t.track_scores[take], t.detection_scores[take]
        observed[k[take]] = t.observed[take]
    have = np.flatnonzero(~np.isnan(boxes[:, 0]))
    for i in range(1, len(have)):  # headings consistent along the track before interpolating
        boxes[have[i]] = along(boxes[have[i]], boxes[have[i - 1], 6])
    boxes = interpolate_boxes(boxes, have)
    track_scores = np.interp(np.arange(n), have, track_scores[have])
    return Track(
        track_id=fragments[0].track_id,
        frame_index=np.arange(first, last + 1, dtype=np.int64),
        timestamps_ns=np.asarray(timestamps_ns, dtype=np.int64)[first : last + 1],
        city_boxes=orient_track(boxes),
        track_scores=track_scores,
        detection_scores=det_scores,
        observed=observed,
    )


def trimmed(track: Track, head: int, tail: int) -> Track | None:
    """``track`` without its first ``head`` and last ``tail`` observed frames (and the coasted frames
    they bound); None where fewer than one observed frame would be left."""
    obs = np.flatnonzero(track.observed)
    if head + tail >= len(obs):
        return None
    return track_piece(track, slice(int(obs[head]), int(obs[len(obs) - 1 - tail]) + 1), track.track_id)


def trimmed_junction(a: Track, b: Track, cfg: StitchConfig) -> tuple[float, int, int]:
    """The fewest observed frames cut off the end of ``a`` and the start of ``b``, at most
    ``max_trim_frames`` in all and leaving each ``fit_frames``, for which the two join
    (``junction_cost`` <= 1): (that cost, cut from a, cut from b); (inf, 0, 0) where none does.
    Of equal cuts, the lowest cost."""
    return _trimmed_junction(_Ends.of(a), _Ends.of(b), cfg)


def _trimmed_junction(a: _Ends, b: _Ends, cfg: StitchConfig) -> tuple[float, int, int]:
    """``trimmed_junction`` of two fragments' ends."""
    spare_a, spare_b = len(a.obs) - cfg.fit_frames, len(b.obs) - cfg.fit_frames  # frames each may lose
    if min(spare_a, spare_b) < 0 or spare_a + spare_b < 1:
        return (math.inf, 0, 0)  # too short to lose a frame and still be fitted
    for total in range(1, min(cfg.max_trim_frames, spare_a + spare_b) + 1):
        best = (math.inf, 0, 0)
        for cut_a in range(max(0, total - spare_b), min(total, spare_a) + 1):
            cut_b = total - cut_a
            cost = _junction(a.cut(0, cut_a), b.cut(cut_b, 0), cfg, cut=True)
            if cost < best[0]:
                best = (cost, cut_a, cut_b)
        if best[0] <= 1:
            return best
    return (math.inf, 0, 0)


def stitch_fragments(
    tracks: Sequence[Track],
    timestamps_ns: np.ndarray,
    cfg: StitchConfig,
    apart: frozenset[tuple[int, int]] = frozenset(),
) -> list[Track]:
    """Join fragments of one object (module docstring, 1.); ``apart``: (earlier, later) track ids
    never joined (the backward pass's disputed links). Pairs that join as they are go first; then,
    with ``max_trim_frames``, pairs that join once a wandered end is cut off, fewest frames cut
    first; the frames cut off are dropped. Returns tracks sorted by id."""
    if cfg.max_gap_frames == 0 and cfg.max_overlap_frames == 0 and cfg.max_static_gap_frames == 0:
        return sorted(tracks, key=lambda t: t.track_id)
    order = sorted(tracks, key=lambda t: (int(t.frame_index[0]), t.track_id))
    starts = np.array([int(t.frame_index[0]) for t in order])
    ends = np.array([int(t.frame_index[-1]) for t in order])
    first_xy = np.array([t.city_boxes[0, :2] for t in order]).reshape(-1, 2)  # (N, 2)
    last_xy = np.array([t.city_boxes[-1, :2] for t in order]).reshape(-1, 2)
    track_ends = [_Ends.of(t) for t in order]
    pairs = []
    for i, a in enumerate(order):
        lo, hi = (
            ends[i] + 1 - cfg.max_overlap_frames,
            ends[i] + 1 + max(cfg.max_gap_frames, cfg.max_static_gap_frames),
        )
        # across a gap, no faster than MAX_SPEED_M_PER_FRAME from a's last box to b's first: worth a fit
        reach = cfg.gate_m + (cfg.gate_per_frame_m + MAX_SPEED_M_PER_FRAME) * (np.abs(starts - ends[i]) + 1)
        # past max_gap_frames only a parked object joins: its boxes end about where they start
        reach = np.where(starts - ends[i] - 1 > cfg.max_gap_frames, 2 * cfg.gate_m, reach)
        near = np.linalg.norm(first_xy - last_xy[i], axis=1) <= reach
        close = near | (starts <= ends[i])  # overlaps: all
        for j in np.flatnonzero((starts >= max(lo, starts[i])) & (starts <= hi) & close):
            if j != i and (a.track_id, order[j].track_id) not in apart:
                cost, cut_a, cut_b = _junction(track_ends[i], track_ends[j], cfg), 0, 0
                if cost > 1 and cfg.max_trim_frames and near[j]:
                    cost, cut_a, cut_b = _trimmed_junction(track_ends[i], track_ends[j], cfg)
                if cost <= 1:  # ties: the shorter gap
                    pairs.append((cut_a + cut_b, cost, starts[j] - ends[i], i, int(j), cut_a, cut_b))
    successor, predecessor = {}, {}
    cut_head, cut_tail = np.zeros(len(order), dtype=int), np.zeros(len(order), dtype=int)
    n_observed = np.array([int(t.observed.sum()) for t in order])
    for *_, i, j, cut_a, cut_b in sorted(pairs):
        if i in successor or j in predecessor:
            continue
        if (cut_a and cut_head[i] + cut_a + cfg.fit_frames > n_observed[i]) or (
            cut_b and cut_tail[j] + cut_b + cfg.fit_frames > n_observed[j]
        ):
            continue  # the fragment's other end already cut: too little left to fit
        successor[i], predecessor[j] = j, i
        cut_tail[i], cut_head[j] = cut_a, cut_b
    out = []
    for i in range(len(order)):
        if i in predecessor:
            continue
        chain = [i]
        while chain[-1] in successor:
            chain.append(successor[chain[-1]])
        kept = [
            trimmed(order[k], cut_head[k], cut_tail[k]) if cut_head[k] or cut_tail[k] else order[k]
            for k in chain
        ]
        out.append(kept[0] if len(chain) == 1 else merge_fragments(kept, timestamps_ns))
    return sorted(out, key=lambda t: t.track_id)


def suppress_nested(tracks: Sequence[Track], min_overlap: float) -> list[Track]:
    """Drop each track that lies inside a track with more observed frames (module docstring, 2.):
    over the frames both hold, covering at least half of its observed frames, the mean share of its
    BEV area inside the other's box is ``min_overlap`` or more. 0 (or >= 1 with no such pair):
    every track kept."""
    if min_overlap <= 0:
        return list(tracks)
    order = sorted(tracks, key=lambda t: -int(t.observed.sum()))
    region = {id(t): _swept_region(t) for t in order}
    kept: list[Track] = []
    for b in order:
        rb = region[id(b)]
        if not any(_inside_share(b, a) >= min_overlap for a in kept if _may_meet(region[id(a)], rb)):
            kept.append(b)
    return sorted(kept, key=lambda t: t.track_id)


def _swept_region(t: Track) -> tuple[int, int, np.ndarray, np.ndarray]:
    """(first frame, last frame, (2,) low and (2,) high corner) of the BEV region a track's boxes
    sweep: its centres' bounds grown by half its largest box diagonal."""
    grow = 0.5 * np.hypot(t.city_boxes[:, 3], t.city_boxes[:, 4]).max()
    xy = t.city_boxes[:, :2]
    return int(t.frame_index[0]), int(t.frame_index[-1]), xy.min(axis=0) - grow, xy.max(axis=0) + grow


def _may_meet(a: tuple, b: tuple) -> bool:
    """Whether two tracks' ``_swept_region``s share a frame and overlap: the pairs worth the
    per-frame overlap."""
    (first_a, last_a, lo_a, hi_a), (first_b, last_b, lo_b, hi_b) = a, b
    if first_a > last_b or first_b > last_a:
        return False
    return bool((lo_a <= hi_b).all() and (lo_b <= hi_a).all())


def _inside_share(b: Track, a: Track) -> float:
    """The mean share of ``b``'s BEV area inside ``a``'s box over the frames both hold; 0 where those
    frames cover less than half of b's observed frames."""
    both = np.intersect1d(a.frame_index, b.frame_index)
    if 2 * len(both) < int(b.observed.sum()) or not len(both):
        return 0.0
    ba = a.city_boxes[np.searchsorted(a.frame_index, both)][:, _BEV]  # (K, 5)
    bb = b.city_boxes[np.searchsorted(b.frame_index, both)][:, _BEV]
    near = np.linalg.norm(ba[:, :2] - bb[:, :2], axis=1) < 0.5 * (
        np.hypot(ba[:, 2], ba[:, 3]) + np.hypot(bb[:, 2], bb[:, 3])
    )
    if not near.any():
        return 0.0
    iou = np.zeros(len(both))
    iou[near] = bev_iou_pairs(ba[near], bb[near])
    area_a, area_b = ba[:, 2] * ba[:, 3], bb[:, 2] * bb[:, 3]
    intersection = iou * (area_a + area_b) / (1 + iou)  # IoU = I / (A + B - I)
    return float((intersection / area_b).mean())


def filter_tracks(
    tracks: Sequence[Track], min_observed_frames: int, min_mean_score: float = 0.0
) -> list[Track]:
    """The tracks with at least ``min_observed_frames`` observed frames and a mean detection score
    over them of at least ``min_mean_score`` (module docstring, 3.)."""
    return [
        t
        for t in tracks
        if int(t.observed.sum()) >= min_observed_frames and mean_detection_score(t) >= min_mean_score
    ]


def mean_detection_score(track: Track) -> float:
    """The mean score of the detections a track took (its observed frames); 0 with none."""
    scores = track.detection_scores[track.observed]
    return float(scores.mean()) if len(scores) else 0.0
