"""Each rule of the supp. B tracker on hand-built detections."""

import numpy as np
import pytest

from labelformer_core.geometry.nms import rotated_nms
from labelformer_core.tracking import FrameDetections, TrackerConfig
from labelformer_core.tracking.tracker import online_tracks


def box(x, y=0.0, yaw=0.0, l=4.0, w=2.0):
    return [x, y, 0.8, l, w, 1.6, yaw]


def frames(*per_frame):
    """per_frame: lists of (box, score)."""
    return [
        FrameDetections(
            i * 100_000_000, np.array([b for b, _ in dets]).reshape(-1, 7), np.array([s for _, s in dets])
        )
        for i, dets in enumerate(per_frame)
    ]


def test_rotated_nms_by_hand():
    b = np.array([[0, 0, 4, 2, 0.0], [0.5, 0, 4, 2, 0.0], [10, 0, 4, 2, 0.0]])
    assert rotated_nms(b, np.array([0.5, 0.9, 0.7]), 0.1).tolist() == [1, 2]
    assert rotated_nms(np.zeros((0, 5)), np.zeros(0), 0.1).tolist() == []


def test_detections_are_nms_filtered_then_score_filtered():
    tracks = online_tracks(frames([(box(0), 0.9), (box(0.5), 0.8), (box(20), 0.2), (box(40), 0.5)]))
    assert [t.city_boxes[0, 0] for t in tracks] == [0.0, 40.0]  # the overlapping 0.8 and the 0.2 are gone


def test_constant_velocity_prediction_and_5m_gate():
    # moving +1 m per frame: the prediction for frame 2 is x = 2, so x = 6.9 (4.9 m away) still matches
    tracks = online_tracks(frames([(box(0), 0.9)], [(box(1), 0.9)], [(box(6.9), 0.9)]))
    assert len(tracks) == 1 and len(tracks[0]) == 3
    # 5.1 m from the prediction: no match, a new track starts (the old one coasts)
    tracks = online_tracks(frames([(box(0), 0.9)], [(box(1), 0.9)], [(box(7.1), 0.9)]))
    assert len(tracks) == 2 and tracks[1].frame_index.tolist() == [2]


def test_first_prediction_is_the_last_position():
    # a single past frame: predicted at x = 0, so x = 4.9 matches and x = 5.1 would not
    assert len(online_tracks(frames([(box(0), 0.9)], [(box(4.9), 0.9)]))) == 1
    assert len(online_tracks(frames([(box(0), 0.9)], [(box(5.1), 0.9)]))) == 2


def test_greedy_matching_takes_the_nearest_pair_first():
    # tracklets at x = 0 and x = 3; one detection at x = 2.5 goes to the tracklet 0.5 m away
    tracks = online_tracks(
        frames([(box(0, yaw=np.pi / 2), 0.9), (box(3, yaw=np.pi / 2), 0.8)], [(box(2.5, yaw=np.pi / 2), 0.9)])
    )
    by_start = {t.city_boxes[0, 0]: t for t in tracks}
    assert by_start[3.0].observed.tolist() == [True, True]
    assert len(by_start[0.0]) == 1  # it only coasted afterwards, trimmed


def test_score_update_rule_by_hand():
    tracks = online_tracks(frames([(box(0), 0.8)], [(box(1), 0.6)], [(box(2), 0.7)]))
    s = tracks[0].track_scores
    c1 = 0.8
    c2 = (0.9 * c1 + 1) / (0.9 + 1)
    c3 = (1.71 * c2 + 1) / (1.71 + 1)  # w = 0.9 + 0.81
    np.testing.assert_allclose(s, [c1, c2, c3])
    np.testing.assert_allclose(tracks[0].detection_scores, [0.8, 0.6, 0.7])


def test_unmatched_tracklets_are_extrapolated_with_decayed_score():
    tracks = online_tracks(
        frames([(box(0, yaw=0.0), 0.9)], [(box(1, yaw=0.1), 0.9)], [], [(box(3, yaw=0.3), 0.9)])
    )
    (t,) = tracks
    assert t.observed.tolist() == [True, True, False, True]
    np.testing.assert_allclose(t.city_boxes[2, [0, 6]], [2.0, 0.2])  # coasted at constant rate
    c2 = (0.9 * 0.9 + 1) / 1.9
    assert t.track_scores[2] == pytest.approx(0.9 * c2)
    assert np.isnan(t.detection_scores[2])


def test_termination_below_min_score_and_trailing_coast_trimmed():
    # 0.8 * 0.9^k < 0.1 first at k = 20 missed frames: a detection after 19 misses still continues the track
    seq = [[(box(0), 0.8)]] + [[] for _ in range(19)] + [[(box(0), 0.8)]]
    assert len(online_tracks(frames(*seq))) == 1
    seq = [[(box(0), 0.8)]] + [[] for _ in range(20)] + [[(box(0), 0.8)]]
    tracks = online_tracks(frames(*seq))
    assert len(tracks) == 2 and len(tracks[0]) == 1  # coasting frames after the last detection trimmed


def test_nms_across_tracklets_ends_the_weaker():
    # B drives towards A (y = 6 -> 3), then is missed: extrapolated to y = 0 it overlaps A, which
    # scores higher (0.970 vs 0.9 * 0.763), so B ends. In frame 3 a detection lies on B's
    # extrapolated path (y = -3): it must start a new track, not revive B.
    a = [(box(0, 0.0), 0.9)]
    seq = [a + [(box(0, 6.0), 0.5)], a + [(box(0, 3.0), 0.5)], a, a + [(box(0, -3.0), 0.5)]]
    tracks = online_tracks(frames(*seq))
    assert [t.frame_index.tolist() for t in tracks] == [[0, 1, 2, 3], [0, 1], [3]]
    # without the cross-tracklet NMS, B coasts through frame 2 and takes the frame-3 detection
    tracks = online_tracks(frames(*seq), TrackerConfig(tracklet_nms_iou=1.0))
    assert [t.frame_index.tolist() for t in tracks] == [[0, 1, 2, 3], [0, 1, 2, 3]]
    assert tracks[1].observed.tolist() == [True, True, False, True]


def test_zero_detections_and_one_frame():
    assert online_tracks(frames([], [], [])) == []
    (t,) = online_tracks(frames([(box(5), 0.9)]))
    assert t.frame_index.tolist() == [0] and t.timestamps_ns.tolist() == [0]


def test_nan_detection_rejected():
    with pytest.raises(ValueError):
        FrameDetections(0, np.array([[np.nan, 0, 0, 4, 2, 1.5, 0]]), np.array([0.9]))


@pytest.mark.parametrize("flips", [(0, 1, 0, 1, 1, 0), (1, 1, 1, 1, 1, 1)])
def test_headings_are_made_consistent_and_point_along_the_travel(flips):
    # a car driving +x at 1 m per frame; the detector's heading is 0 or pi, per frame
    frames = [
        FrameDetections(
            i * 100_000_000, np.array([[float(i), 0.0, 0.0, 4.5, 2.0, 1.6, np.pi * f]]), np.array([0.9])
        )
        for i, f in enumerate(flips)
    ]
    (track,) = online_tracks(frames, TrackerConfig())
    np.testing.assert_allclose(track.city_boxes[:, 6], 0.0, atol=1e-12)


def test_a_static_track_keeps_its_first_heading():
    flips = (1, 0, 0, 1, 0)
    frames = [
        FrameDetections(
            i * 100_000_000,
            np.array([[5.0, 2.0, 0.0, 4.5, 2.0, 1.6, np.pi / 2 + np.pi * f]]),
            np.array([0.9]),
        )
        for i, f in enumerate(flips)
    ]
    (track,) = online_tracks(frames, TrackerConfig())
    np.testing.assert_allclose(np.cos(track.city_boxes[:, 6] - (-np.pi / 2)), 1.0, atol=1e-12)
