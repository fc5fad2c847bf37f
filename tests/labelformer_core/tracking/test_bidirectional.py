"""The backward pass's check of the forward tracker's links, on hand-built detections and tracks."""

from dataclasses import replace

import numpy as np

from labelformer_core.tracking import FrameDetections, TrackerConfig, track_objects
from labelformer_core.tracking.bidirectional import backward_links, reverse_track, split_disputed
from labelformer_core.tracking.smoothing import SmoothConfig
from labelformer_core.tracking.track import Track
from labelformer_core.tracking.tracker import online_tracks

STAMPS = np.arange(30, dtype=np.int64) * 100_000_000


def track(track_id, frames, xy, observed=None):
    """A track over ``frames`` with (M, 2) centres ``xy``, heading +x, every frame observed unless
    ``observed`` says otherwise."""
    frames = np.asarray(frames, dtype=np.int64)
    boxes = np.tile([0.0, 0.0, 0.8, 4.5, 2.0, 1.6, 0.0], (len(frames), 1))  # (M, 7)
    boxes[:, :2] = xy
    obs = np.ones(len(frames), bool) if observed is None else np.asarray(observed, bool)
    return Track(
        track_id, frames, STAMPS[frames], boxes, np.full(len(frames), 0.9), np.where(obs, 0.8, np.nan), obs
    )


def line(frames, x0, dx, y=0.0):
    return np.stack([x0 + dx * np.arange(len(frames)), np.full(len(frames), y)], axis=1)


def test_reverse_track_puts_frames_and_headings_back_in_forward_time():
    # what the tracker run over 20 frames backwards holds for a car at x = t (t = 5..9): it sees it
    # at x = 9, 8, ..., 5 and heads it along -x, its travel in reversed time
    backwards = track(3, range(10, 15), line(range(5), 9.0, -1.0))
    backwards = Track(
        **{**backwards.__dict__, "city_boxes": backwards.city_boxes + [0, 0, 0, 0, 0, 0, np.pi]}
    )
    forward = reverse_track(backwards, 20, STAMPS[:20])
    assert forward.track_id == 3 and forward.frame_index.tolist() == [5, 6, 7, 8, 9]
    np.testing.assert_allclose(forward.city_boxes[:, 0], [5, 6, 7, 8, 9])
    np.testing.assert_allclose(np.cos(forward.city_boxes[:, 6]), 1.0)  # along +x again
    np.testing.assert_array_equal(forward.timestamps_ns, STAMPS[5:10])


def test_a_link_both_passes_made_is_kept_one_only_the_forward_made_is_cut():
    # forward: one track over frames 0-7, coasting at frame 4; backward: the same detections in two
    # tracks, 0-3 and 5-7 (it did not link frame 3's detection to frame 5's)
    xy = line(range(8), 0.0, 1.0)
    observed = [True] * 4 + [False] + [True] * 3
    forward = track(0, range(8), xy, observed)
    agree = backward_links([track(9, range(8), xy, observed)])
    assert split_disputed([forward], agree, first_new_id=1, min_fit_frames=5) == ([forward], frozenset())
    disagree = backward_links([track(5, range(4), xy[:4]), track(6, range(5, 8), xy[5:])])
    (first, second), apart = split_disputed([forward], disagree, first_new_id=1, min_fit_frames=5)
    assert (first.track_id, second.track_id) == (0, 1) and apart == {(0, 1)}
    assert first.frame_index.tolist() == [0, 1, 2, 3] and second.frame_index.tolist() == [5, 6, 7]
    assert first.observed.all() and second.observed.all()  # the coasted frame goes with neither
    # pieces of 4 and 3 detections: long enough for a 3-frame fit, the stitching may join them again
    assert split_disputed([forward], disagree, first_new_id=1, min_fit_frames=3)[1] == frozenset()


def test_zero_tracks_and_a_one_detection_track():
    assert split_disputed([], {}, first_new_id=0, min_fit_frames=5) == ([], frozenset())
    single = track(0, [4], [[1.0, 2.0]])
    assert split_disputed([single], {}, first_new_id=1, min_fit_frames=5) == ([single], frozenset())


def frames_of(per_frame):
    return [
        FrameDetections(
            int(STAMPS[i]),
            np.array([[x, y, 0.8, 4.5, 2.0, 1.6, 0.0] for x, y in d]).reshape(-1, 7),
            np.full(len(d), 0.9),
        )
        for i, d in enumerate(per_frame)
    ]


def test_a_forward_jump_onto_a_crossing_car_is_undone():
    # car P drives +x at 3 m per frame, seen in frames 0-5 and then no more; car Q crosses at x = 18
    # along +y at 5 m per frame from frame 6 on. The forward prediction of P for frame 6, (18, 0), is
    # exactly where Q is: the online tracker hands Q's first detection to P. Backwards, Q's track
    # predicts (18, -5) for frame 5, 5.8 m from P's last detection: it does not make that link.
    p = [(3.0 * t, 0.0) for t in range(6)]
    q = [(18.0, 5.0 * (t - 6)) for t in range(6, 12)]
    frames = frames_of([[p[t]] if t < 6 else [q[t - 6]] for t in range(12)])
    forward = online_tracks(frames)
    assert any(5 in t.frame_index[t.observed] and 6 in t.frame_index[t.observed] for t in forward)
    # as detected (no smoothing), so that each box says which car it is: P at x < 18, Q at x = 18
    loose = TrackerConfig(min_observed_frames=1, min_mean_score=0.0, smooth=SmoothConfig(enabled=False))

    def cars(t):
        return set(np.where(t.city_boxes[t.observed, 0] < 18, "P", "Q"))

    assert all(len(cars(t)) == 1 for t in track_objects(frames, loose))
    assert any(len(cars(t)) == 2 for t in track_objects(frames, replace(loose, backward_check=False)))
