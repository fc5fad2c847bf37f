"""A backward pass over the sweeps that checks the forward tracker's links (beyond the paper's supp. B).

The online tracker links each detection to the next one its constant-velocity prediction lands
nearest to. Where two vehicles queue a car length apart, or a noisy detection throws the prediction,
a track jumps from one object to its neighbour and the object's own track is born again next to it:
one object becomes two fragments, and one fragment holds two objects. Offline the whole log is
known, so the same tracker also runs backwards in time, with other histories and so other
predictions, and a forward link is kept only where the backward pass made it too:

1. The online tracker runs over the frames in reverse order; ``reverse_track`` turns each of its
   tracks back into forward time (frame indices, boxes, scores; headings along the travel again),
   and ``backward_links`` says which detection follows which on them.
2. ``split_disputed``: each forward track is cut between two consecutive observed detections the
   backward pass did not link to each other (its track holding the later detection does not hold the
   earlier one as its next observation). The coasted frames between them go with neither piece. The
   stitching pass that follows (``tracking/offline.py``) joins pieces to the other fragments of
   their objects, with least-squares fits over both ends instead of the online tracker's two-frame
   prediction, and interpolates what lies between. Two pieces a cut parted it joins again only
   where both are long enough for that fit (``fit_frames`` observed frames each): it is then a
   third opinion, better informed than either pass; a shorter piece stays apart (chosen on
   procedural tuning snippets, ``benchmarks/tracker_passes.py``).

A detection is known by its frame and its BEV centre: both passes take the detections' boxes
as they are (a heading may be turned by pi, a centre never moves).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from labelformer_core.tracking.track import Track, along, orient_track, track_piece

DetectionKey = tuple[int, float, float]  # (frame index, x, y)


def observed_keys(track: Track) -> list[DetectionKey]:
    """The detections a track took, in time order: (frame, centre x, centre y) of each observed frame."""
    k = np.flatnonzero(track.observed)
    return [(int(f), float(x), float(y)) for f, x, y in zip(track.frame_index[k], *track.city_boxes[k, :2].T)]


def reverse_track(track: Track, num_frames: int, timestamps_ns: np.ndarray) -> Track:
    """A track of the tracker run over the ``num_frames`` frames in reverse order -> the same track in
    forward time (``timestamps_ns``: (F,) of the frames in forward order)."""
    frame_index = (num_frames - 1 - track.frame_index)[::-1].astype(np.int64)
    boxes = track.city_boxes[::-1].copy()
    for i in range(1, len(boxes)):  # headings consistent, then along the forward travel
        boxes[i] = along(boxes[i], boxes[i - 1, 6])
    return Track(
        track_id=track.track_id,
        frame_index=frame_index,
        timestamps_ns=np.asarray(timestamps_ns, dtype=np.int64)[frame_index],
        city_boxes=orient_track(boxes),
        track_scores=track.track_scores[::-1].copy(),
        detection_scores=track.detection_scores[::-1].copy(),
        observed=track.observed[::-1].copy(),
    )


def backward_links(backward: Sequence[Track]) -> dict[DetectionKey, DetectionKey]:
    """{detection: the next detection (in forward time) on its backward track}."""
    nxt: dict[DetectionKey, DetectionKey] = {}
    for track in backward:
        keys = observed_keys(track)
        nxt.update(zip(keys, keys[1:]))
    return nxt


def split_disputed(
    forward: Sequence[Track], links: dict[DetectionKey, DetectionKey], first_new_id: int, min_fit_frames: int
) -> tuple[list[Track], frozenset[tuple[int, int]]]:
    """Forward tracks cut where the backward pass disagrees (module docstring, 2.): the pieces
    (sorted by id; a track's first piece keeps its id, later pieces take new ids from
    ``first_new_id`` on, in order) and the (earlier, later) id pairs of the pieces a cut parted
    where one of the two has fewer than ``min_fit_frames`` observed frames (to be kept apart)."""
    out: list[Track] = []
    cut_pairs: set[tuple[int, int]] = set()
    next_id = first_new_id
    for track in forward:
        keys = observed_keys(track)
        obs = np.flatnonzero(track.observed)  # (K,) rows of the observed frames
        cuts = [k for k in range(len(keys) - 1) if links.get(keys[k]) != keys[k + 1]]
        starts = [0, *(k + 1 for k in cuts)]
        ends = [*cuts, len(keys) - 1]
        for n, (s, e) in enumerate(zip(starts, ends)):
            rows = slice(obs[s], obs[e] + 1)
            if n == 0:
                out.append(track_piece(track, rows, track.track_id))
                continue
            piece, next_id = track_piece(track, rows, next_id), next_id + 1
            if min(int(out[-1].observed.sum()), int(piece.observed.sum())) < min_fit_frames:
                cut_pairs.add((out[-1].track_id, piece.track_id))
            out.append(piece)
    return sorted(out, key=lambda t: t.track_id), frozenset(cut_pairs)
