"""Association of first-stage tracks with ground-truth trajectories (paper supp. C).

For each frame of a track, the ground-truth box of maximum BEV IoU with the track's box is that
frame's match, unless the IoU is below 10 %. The track's ground truth is the most common matched
track id (ties: the one matched first); a track without any matched frame is a false positive and
is left out of refinement training and evaluation.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.iou import bev_iou_matrix

MIN_IOU = 0.1
_BEV = [0, 1, 3, 4, 6]


@dataclass(frozen=True)
class GroundTruthFrames:
    """Ground-truth boxes per timestamp, all in one frame (ego or city) shared with the tracks."""

    timestamp_ns: np.ndarray  # (N,) sorted
    track_uuid: np.ndarray  # (N,) str
    boxes: np.ndarray  # (N, 7)

    def at(self, timestamp_ns: int) -> slice:
        lo, hi = np.searchsorted(self.timestamp_ns, [timestamp_ns, timestamp_ns + 1])
        return slice(int(lo), int(hi))

    def trajectory(self, uuid: str, timestamps_ns: np.ndarray) -> np.ndarray:
        """(M, 7) boxes of ``uuid`` at the given timestamps, NaN rows where it does not exist."""
        out = np.full((len(timestamps_ns), 7), np.nan)
        mine = np.flatnonzero(self.track_uuid == uuid)
        pos = {int(t): i for t, i in zip(self.timestamp_ns[mine], mine)}
        for k, t in enumerate(timestamps_ns):
            if int(t) in pos:
                out[k] = self.boxes[pos[int(t)]]
        return out


@dataclass(frozen=True)
class Association:
    gt_uuid: str | None  # None: a false positive
    frame_gt_uuid: np.ndarray  # (M,) per-frame max-IoU match ('' where IoU < MIN_IOU)
    frame_iou: np.ndarray  # (M,) that match's IoU (0 where none)


def associate(timestamps_ns: np.ndarray, boxes: np.ndarray, truth: GroundTruthFrames) -> Association:
    """Associate one track, (M,) timestamps and (M, 7) boxes, with the ground truth."""
    m = len(timestamps_ns)
    frame_uuid = np.full(m, "", dtype=object)
    frame_iou = np.zeros(m)
    for k, (t, b) in enumerate(zip(timestamps_ns, np.asarray(boxes).reshape(-1, 7))):
        sl = truth.at(int(t))
        if sl.stop == sl.start:
            continue
        iou = bev_iou_matrix(b[None, _BEV], truth.boxes[sl][:, _BEV])[0]
        best = int(np.argmax(iou))
        if iou[best] >= MIN_IOU:
            frame_uuid[k] = truth.track_uuid[sl][best]
            frame_iou[k] = iou[best]
    matched = [u for u in frame_uuid if u]
    gt = Counter(matched).most_common(1)[0][0] if matched else None  # Counter keeps first-seen order on ties
    return Association(gt, frame_uuid, frame_iou)
