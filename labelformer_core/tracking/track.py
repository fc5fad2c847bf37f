"""One tracked object, and the heading rules every tracker pass shares."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.rotation import wrap_angle


@dataclass(frozen=True)
class Track:
    """One tracked object: M consecutive frames."""

    track_id: int
    frame_index: np.ndarray  # (M,) indices into the input frames
    timestamps_ns: np.ndarray  # (M,)
    city_boxes: np.ndarray  # (M, 7)
    track_scores: np.ndarray  # (M,) tracklet confidence after each frame's update
    detection_scores: np.ndarray  # (M,) the matched detection's score, NaN where coasted
    observed: np.ndarray  # (M,) bool

    def __len__(self) -> int:
        return len(self.frame_index)


def along(box: np.ndarray, yaw_rad: float) -> np.ndarray:
    """``box`` turned by pi if its heading is more than 90 deg from ``yaw_rad`` (the same footprint:
    a detector's heading is surest about the axis, least about which end is the front)."""
    out = box.copy()
    if abs(wrap_angle(out[6] - yaw_rad)) > np.pi / 2:
        out[6] = wrap_angle(out[6] + np.pi)
    return out


def orient_track(city_boxes: np.ndarray, min_travel_m: float = 3.0) -> np.ndarray:
    """(M, 7) boxes of one track, their headings already consistent (``along``) -> all turned by pi
    when the track travels ``min_travel_m`` or more against its heading; a static track keeps the
    heading of its first box."""
    travel = city_boxes[-1, :2] - city_boxes[0, :2]
    if np.hypot(*travel) < min_travel_m:
        return city_boxes
    if np.mean(np.cos(city_boxes[:, 6] - np.arctan2(travel[1], travel[0]))) >= 0:
        return city_boxes
    out = city_boxes.copy()
    out[:, 6] = wrap_angle(out[:, 6] + np.pi)
    return out


def interpolate_boxes(boxes: np.ndarray, known: np.ndarray) -> np.ndarray:
    """(M, 7) boxes of one track, (K,) increasing indices of the rows that hold a box -> (M, 7):
    every other row linearly interpolated between the known rows on either side (centre and size;
    the heading unwrapped first), held constant beyond the first and last; the known rows kept."""
    out = boxes.copy()
    frames = np.arange(len(boxes))
    for c in range(6):
        out[:, c] = np.interp(frames, known, boxes[known, c])
    out[:, 6] = wrap_angle(np.interp(frames, known, np.unwrap(boxes[known, 6])))
    out[known] = boxes[known]
    return out


def track_piece(track: Track, rows: slice, track_id: int) -> Track:
    """The rows ``rows`` of ``track`` as a track of its own (headings turned along its travel), id
    ``track_id``; all rows: the track itself."""
    if rows == slice(0, len(track)):
        return track
    boxes = orient_track(track.city_boxes[rows])
    return Track(
        track_id=track_id,
        frame_index=track.frame_index[rows],
        timestamps_ns=track.timestamps_ns[rows],
        city_boxes=boxes,
        track_scores=track.track_scores[rows],
        detection_scores=track.detection_scores[rows],
        observed=track.observed[rows],
    )
