"""The offline passes over online tracks, on hand-built tracks and detections."""

import numpy as np
import pytest

from labelformer_core.tracking import FrameDetections, TrackerConfig, track_objects
from labelformer_core.tracking.offline import (
    StitchConfig,
    filter_tracks,
    junction_cost,
    mean_detection_score,
    merge_fragments,
    stitch_fragments,
    suppress_nested,
    trimmed_junction,
)
from labelformer_core.tracking.track import Track

STAMPS = np.arange(40, dtype=np.int64) * 100_000_000


def track(track_id, frames, x, y=0.0, yaw=0.0, l=4.5, w=2.0, observed=None, score=0.8):
    """A track over ``frames`` with centres ``x`` (per frame) and ``y``; every frame observed, each
    detection scoring ``score`` (one value or one per frame)."""
    frames = np.asarray(frames, dtype=np.int64)
    x = np.broadcast_to(np.asarray(x, dtype=np.float64), frames.shape)
    boxes = np.tile([0.0, y, 0.8, l, w, 1.6, yaw], (len(frames), 1))  # (M, 7)
    boxes[:, 0] = x
    obs = np.ones(len(frames), bool) if observed is None else np.asarray(observed, bool)
    det_scores = np.where(obs, np.broadcast_to(np.asarray(score, dtype=np.float64), frames.shape), np.nan)
    return Track(track_id, frames, STAMPS[frames], boxes, np.full(len(frames), 0.9), det_scores, obs)


def test_a_moving_object_cut_in_two_is_stitched_and_its_gap_interpolated():
    # +1 m per frame; frames 5-7 missed, the second fragment born 3 frames later where the car is
    a = track(0, range(0, 5), np.arange(0, 5.0))
    b = track(7, range(8, 15), np.arange(8, 15.0))
    assert junction_cost(a, b, StitchConfig()) <= 1
    (merged,) = stitch_fragments([a, b], STAMPS, StitchConfig())
    assert merged.track_id == 0 and merged.frame_index.tolist() == list(range(15))
    np.testing.assert_allclose(merged.city_boxes[:, 0], np.arange(15.0))
    assert merged.observed.tolist() == [True] * 5 + [False] * 3 + [True] * 7
    assert np.isnan(merged.detection_scores[5:8]).all()
    np.testing.assert_array_equal(merged.timestamps_ns, STAMPS[:15])


def test_two_parked_cars_in_a_row_are_not_one_object():
    # a parked car seen until frame 9, the next one 5 m behind it seen from frame 12
    a = track(0, range(0, 10), 0.0)
    b = track(1, range(12, 30), -5.0)
    assert junction_cost(a, b, StitchConfig()) > 1
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig())) == 2


def test_objects_observed_apart_at_the_same_time_are_not_stitched():
    a = track(0, range(0, 10), 0.0)
    b = track(1, range(8, 20), 3.0)  # both observed in frames 8, 9, 3 m apart
    assert junction_cost(a, b, StitchConfig()) == np.inf


def test_beyond_the_gap_or_disabled_nothing_is_stitched():
    a = track(0, range(0, 5), 0.0)
    b = track(1, range(15, 20), 0.0)  # 10 frames between them: max_gap_frames 10 allows it
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig())) == 1
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig(max_gap_frames=9, max_static_gap_frames=0))) == 2
    off = StitchConfig(max_gap_frames=0, max_overlap_frames=0, max_static_gap_frames=0)
    assert len(stitch_fragments([a, b], STAMPS, off)) == 2


def test_a_parked_car_hidden_for_long_is_one_track_a_moving_one_or_its_neighbour_is_not():
    a = track(0, range(0, 5), 0.0)
    b = track(1, range(35, 40), 0.3)  # 30 frames hidden, 0.3 m from where it was
    (merged,) = stitch_fragments([a, b], STAMPS, StitchConfig())
    assert merged.frame_index.tolist() == list(range(40)) and merged.observed.sum() == 10
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig(max_static_gap_frames=29))) == 2
    neighbour = track(1, range(35, 40), -5.0)  # the next parked car in the row
    assert len(stitch_fragments([a, neighbour], STAMPS, StitchConfig())) == 2
    # a car creeping at 0.15 m per frame (1.5 m/s) into b's place is not parked
    creeping = track(0, range(0, 5), 0.15 * np.arange(5.0))
    assert junction_cost(creeping, b, StitchConfig()) == np.inf


def test_a_parked_car_whose_last_detections_wander_is_still_parked():
    # 10 frames in place, then 5 detections drifting 0.15 m a frame (the viewpoint changes as the
    # ego passes), then hidden for 12 frames: a 5-frame fit says 1.5 m/s, the whole fragment 0.5
    x = np.r_[np.zeros(10), 0.15 * np.arange(1, 6)]
    a = track(0, range(0, 15), x)
    b = track(1, range(27, 40), 0.2)
    assert np.hypot(*np.polyfit(np.arange(5.0), np.c_[x[-5:], np.zeros(5)], 1)[0]) > 0.1
    (merged,) = stitch_fragments([a, b], STAMPS, StitchConfig())
    assert merged.frame_index.tolist() == list(range(40))


def test_a_fragment_whose_end_snapped_onto_a_neighbour_is_cut_there_and_stitched():
    # a car at +1 m per frame; from frame 16 its track took the boxes of the car in the next lane
    # (3.5 m to the side) while the car's own detection came back at frame 17 as a new fragment
    y = np.where(np.arange(20) < 16, 0.0, 3.5)
    a = track(0, range(0, 20), np.arange(20.0))
    a.city_boxes[:, 1] = y
    b = track(1, range(17, 31), np.arange(17, 31.0))
    assert junction_cost(a, b, StitchConfig()) == np.inf  # observed 3.5 m apart in frames 17-19
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig(max_trim_frames=0))) == 2
    cfg = StitchConfig(max_trim_frames=5)
    cost, cut_a, cut_b = trimmed_junction(a, b, cfg)
    assert (cut_a, cut_b) == (4, 0) and cost <= 1  # the 4 frames on the neighbour, no fewer
    (merged,) = stitch_fragments([a, b], STAMPS, cfg)
    assert merged.frame_index.tolist() == list(range(31))
    np.testing.assert_allclose(merged.city_boxes[:, :2], np.c_[np.arange(31.0), np.zeros(31)])
    assert merged.observed.tolist() == [True] * 16 + [False] + [True] * 14  # frame 16 interpolated
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig(max_trim_frames=3))) == 2


def test_cutting_ends_does_not_join_two_cars_in_a_queue():
    a = track(0, range(0, 20), np.arange(20.0))
    b = track(1, range(15, 31), np.arange(15, 31.0) - 6.0)  # the car 6 m behind, from frame 15
    cfg = StitchConfig(max_trim_frames=10)
    assert trimmed_junction(a, b, cfg)[0] == np.inf
    assert len(stitch_fragments([a, b], STAMPS, cfg)) == 2


def test_pairs_kept_apart_are_not_stitched():
    a = track(0, range(0, 5), np.arange(0, 5.0))
    b = track(7, range(8, 15), np.arange(8, 15.0))
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig(), apart=frozenset({(0, 7)}))) == 2
    assert len(stitch_fragments([a, b], STAMPS, StitchConfig(), apart=frozenset({(7, 0)}))) == 1


def test_overlapping_fragments_keep_the_observed_box_of_each_frame():
    # a coasts through frames 5-6 (its prediction drifted to x = 3), b observes the car there
    a = track(0, range(0, 7), [0, 0, 0, 0, 0, 3, 3], observed=[1, 1, 1, 1, 1, 0, 0])
    b = track(1, range(5, 12), 0.2)
    (merged,) = stitch_fragments([a, b], STAMPS, StitchConfig())
    np.testing.assert_allclose(merged.city_boxes[5:7, 0], 0.2)
    assert merged.observed.all()


def test_three_fragments_chain_into_one_and_headings_agree():
    # the middle fragment's detector heading points backwards (pi): the same footprint
    a = track(0, range(0, 5), np.arange(0, 5.0))
    b = track(1, range(6, 10), np.arange(6, 10.0), yaw=np.pi)
    c = track(2, range(11, 20), np.arange(11, 20.0))
    (merged,) = stitch_fragments([c, a, b], STAMPS, StitchConfig())
    assert len(merged) == 20
    np.testing.assert_allclose(np.cos(merged.city_boxes[:, 6]), 1.0, atol=1e-9)  # along the +x travel


def test_merge_of_one_fragment_is_that_fragment():
    a = track(3, range(2, 6), 1.0)
    m = merge_fragments([a], STAMPS)
    np.testing.assert_allclose(m.city_boxes, a.city_boxes)
    assert m.track_id == 3 and m.frame_index.tolist() == [2, 3, 4, 5]


def test_a_car_box_inside_a_bus_track_is_suppressed_a_neighbour_is_not():
    bus = track(0, range(0, 20), 0.0, l=12.0, w=2.6)
    inside = track(1, range(3, 8), 3.5, l=4.5, w=2.0)  # the bus's rear half, detected as a car
    beside = track(2, range(3, 8), 0.0, y=3.0, l=4.5, w=2.0)  # the next lane
    kept = suppress_nested([bus, inside, beside], 0.3)
    assert [t.track_id for t in kept] == [0, 2]
    assert len(suppress_nested([bus, inside, beside], 0.0)) == 3


def test_min_observed_frames_drops_short_tracks():
    tracks = [
        track(0, [4], 0.0),
        track(1, range(0, 6), 10.0, observed=[1, 0, 0, 0, 0, 1]),
        track(2, range(3), 20.0),
    ]
    assert [t.track_id for t in filter_tracks(tracks, 3)] == [2]
    assert len(filter_tracks(tracks, 1)) == 3


def test_min_mean_score_drops_tracks_the_detector_was_unsure_of_throughout():
    sign = track(0, range(30), 0.0, score=0.35)  # a whole log just above the detector's threshold
    car = track(1, range(30), 10.0, score=np.tile([0.35, 0.6], 15))  # unsure on every other frame
    coasting = track(2, range(6), 20.0, observed=[1, 0, 0, 1, 1, 1], score=[0.5, 0.1, 0.1, 0.5, 0.5, 0.5])
    assert mean_detection_score(car) == pytest.approx(0.475)
    assert mean_detection_score(coasting) == pytest.approx(0.5)  # coasted frames hold no detection
    assert [t.track_id for t in filter_tracks([sign, car, coasting], 1, 0.4)] == [1, 2]
    assert len(filter_tracks([sign, car, coasting], 1, 0.0)) == 3


def test_track_objects_drops_a_track_of_low_scoring_detections():
    frames = [
        FrameDetections(int(STAMPS[i]), np.array([[float(i), 0, 0.8, 4.5, 2.0, 1.6, 0.0]]), np.array([0.35]))
        for i in range(20)
    ]
    assert track_objects(frames, TrackerConfig()) == []
    (t,) = track_objects(frames, TrackerConfig(min_mean_score=0.0))
    assert len(t) == 20


def test_zero_tracks_and_one_frame():
    assert stitch_fragments([], STAMPS, StitchConfig()) == []
    assert suppress_nested([], 0.3) == [] and filter_tracks([], 3) == []
    frames = [FrameDetections(0, np.array([[5.0, 0, 0.8, 4.5, 2.0, 1.6, 0.0]]), np.array([0.9]))]
    (t,) = track_objects(frames, TrackerConfig(min_observed_frames=1))
    assert t.frame_index.tolist() == [0]
    assert track_objects(frames, TrackerConfig(min_observed_frames=2)) == []


def test_track_objects_stitches_a_missed_stretch():
    # +1 m per frame, no detection in frames 10-34: the online tracklet's score decays below 0.1 and
    # it ends, a second one starts at frame 35; stitched, the 25 frames between are interpolated
    def dets(missing):
        return [
            FrameDetections(
                int(STAMPS[i]), np.array([[float(i), 0, 0.8, 4.5, 2.0, 1.6, 0.0]]), np.array([0.9])
            )
            if i not in missing
            else FrameDetections(int(STAMPS[i]), np.zeros((0, 7)), np.zeros(0))
            for i in range(40)
        ]

    online = TrackerConfig(
        stitch=StitchConfig(max_gap_frames=0, max_overlap_frames=0, max_static_gap_frames=0)
    )
    assert len(track_objects(dets(range(10, 35)), online)) == 2
    long_gap = TrackerConfig(stitch=StitchConfig(max_gap_frames=30, gate_per_frame_m=0.2))
    (t,) = track_objects(dets(range(10, 35)), long_gap)
    np.testing.assert_allclose(t.city_boxes[:, 0], np.arange(40.0), atol=1e-9)


@pytest.mark.parametrize(
    "bad",
    [
        dict(max_gap_frames=-1),
        dict(fit_frames=0),
        dict(gate_m=0.0),
        dict(gate_per_frame_m=-0.1),
        dict(max_static_gap_frames=-1),
        dict(static_max_speed_m_per_frame=-0.1),
        dict(max_trim_frames=-1),
    ],
)
def test_bad_stitch_settings_are_refused(bad):
    with pytest.raises(ValueError, match="tracker.stitch"):
        StitchConfig(**bad)


def test_bad_min_observed_frames_is_refused():
    with pytest.raises(ValueError, match="min_observed_frames"):
        TrackerConfig(min_observed_frames=0)


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_bad_min_mean_score_is_refused(bad):
    with pytest.raises(ValueError, match="min_mean_score"):
        TrackerConfig(min_mean_score=bad)
