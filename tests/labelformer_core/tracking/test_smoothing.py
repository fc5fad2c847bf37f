"""One consistent box per object along its track, on hand-built tracks (values worked by hand)."""

import numpy as np
import pytest

from labelformer_core.tracking import FrameDetections, TrackerConfig, track_objects
from labelformer_core.tracking.smoothing import (
    SmoothConfig,
    axial_mean,
    interpolate_coasted,
    is_static,
    local_line,
    smooth_track,
    weighted_median,
)
from labelformer_core.tracking.track import Track

STAMPS = np.arange(40, dtype=np.int64) * 100_000_000


def track(x, y=0.0, yaw=0.0, l=4.5, observed=None, score=0.8):
    """Frames 0..M-1 with centres ``x`` and ``y``, headings ``yaw``, lengths ``l`` (each one value
    or one per frame)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1)
    m = len(x)
    boxes = np.tile([0.0, 0.0, 0.8, 4.5, 2.0, 1.6, 0.0], (m, 1))  # (M, 7)
    boxes[:, 0], boxes[:, 1], boxes[:, 3], boxes[:, 6] = x, y, l, yaw
    obs = np.ones(m, bool) if observed is None else np.asarray(observed, bool)
    det = np.where(obs, np.broadcast_to(np.asarray(score, dtype=np.float64), (m,)), np.nan)
    return Track(0, np.arange(m), STAMPS[:m], boxes, np.full(m, 0.9), det, obs)


def test_weighted_median_by_hand():
    # cumulative weights 0.9, 1.4, 1.9 of 4.0, 4.5, 4.6: half the total (0.95) is reached at 4.5
    assert weighted_median(np.array([4.6, 4.0, 4.5]), np.array([0.5, 0.9, 0.5])) == 4.5
    assert weighted_median(np.array([3.0]), np.array([1.0])) == 3.0


def test_axial_mean_ignores_flips_and_wraps():
    assert axial_mean(np.array([np.pi / 2 - 0.1, np.pi / 2, np.pi / 2 + 0.1]), np.ones(3)) == pytest.approx(
        np.pi / 2
    )
    # the axis 0.1 seen twice (once flipped) and -0.1: doubled 0.2, 0.2, -0.2, so the mean of their
    # sines is sin(0.2) / 3 and of their cosines cos(0.2): atan(tan(0.2) / 3) / 2
    assert axial_mean(np.array([0.1, 0.1 + np.pi, -0.1]), np.ones(3)) == pytest.approx(
        np.arctan(np.tan(0.2) / 3) / 2
    )


def test_a_parked_car_gets_one_box_with_one_size():
    # centre jitters by +-0.3 m, heading by +-0.1 rad about pi/2, length 4.0 (a partial view) to 4.6
    x = np.array([10.3, 9.7, 10.0, 10.3, 9.7])
    yaw = np.pi / 2 + np.array([0.1, -0.1, 0.0, 0.1, -0.1])
    t = track(x, y=5.0, yaw=yaw, l=[4.0, 4.6, 4.5, 4.5, 4.6])
    assert is_static(t, SmoothConfig())
    out = smooth_track(t).city_boxes
    np.testing.assert_allclose(out[:, 0], 10.0)  # the median of the centres
    np.testing.assert_allclose(out[:, 1], 5.0)
    np.testing.assert_allclose(out[:, 6], np.pi / 2, atol=1e-12)
    np.testing.assert_allclose(out[:, 3], 4.5)  # the median length
    np.testing.assert_allclose(out[:, 4:6], [[2.0, 1.6]] * 5)


def test_a_static_car_facing_minus_x_keeps_its_front_across_the_wrap():
    t = track(np.zeros(4), yaw=[np.pi - 0.05, -np.pi + 0.05, np.pi - 0.05, -np.pi + 0.05])
    out = smooth_track(t).city_boxes[:, 6]
    np.testing.assert_allclose(np.abs(out), np.pi, atol=1e-9)


def test_a_moving_car_keeps_its_motion_and_loses_its_jitter():
    # +1 m per frame over 20 frames, the centre of frame 10 detected 0.6 m off the line
    x = np.arange(20.0)
    x[10] += 0.6
    t = track(x, y=0.5 * np.arange(20.0))
    assert not is_static(t, SmoothConfig())
    out = smooth_track(t).city_boxes
    assert abs(out[10, 0] - 10.0) < 0.6 / 5  # 11 frames share the outlier
    np.testing.assert_allclose(out[[0, 19], 0], [0.0, 19.0], atol=0.6 / 5)
    np.testing.assert_allclose(out[:, 1], 0.5 * np.arange(20.0), atol=1e-9)  # a line fits itself


def test_local_line_by_hand():
    # points (0, 0), (1, 1), (2, 5): the line through all three is y = 2.5 x - 0.5, at x = 1: 2
    y = np.array([[0.0], [1.0], [5.0]])
    out = local_line(np.array([0, 1, 2]), y, np.ones(3), half_window=1)
    # at 0: the line through (0, 0), (1, 1) -> 0; at 1: 2.0; at 2: the line through (1, 1), (2, 5) -> 5
    np.testing.assert_allclose(out[:, 0], [0.0, 2.0, 5.0])


def test_a_heading_outlier_of_a_moving_car_is_replaced_by_its_neighbours():
    yaw = np.full(20, 0.2)
    yaw[7] = 0.6
    out = smooth_track(track(np.arange(20.0), yaw=yaw)).city_boxes[:, 6]
    np.testing.assert_allclose(out, 0.2)


def test_coasted_frames_are_reinterpolated_between_both_sides():
    # +1 m per frame; the online tracker coasted frames 5-7 at the old velocity of 2 m per frame
    x = np.arange(11.0)
    x[5:8] = [6.0, 8.0, 10.0]
    observed = [True] * 5 + [False] * 3 + [True] * 3
    t = track(x, observed=observed)
    np.testing.assert_allclose(interpolate_coasted(t).city_boxes[:, 0], np.arange(11.0))
    out = smooth_track(t)
    np.testing.assert_allclose(out.city_boxes[:, 0], np.arange(11.0), atol=1e-9)
    np.testing.assert_array_equal(out.observed, observed)  # flags and scores as they were
    np.testing.assert_array_equal(out.detection_scores, t.detection_scores)


def test_one_frame_and_disabled_tracks():
    one = track([3.0])
    np.testing.assert_array_equal(smooth_track(one).city_boxes, one.city_boxes)
    t = track(np.array([0.0, 0.3, -0.2]), l=[4.0, 4.5, 4.6])
    np.testing.assert_array_equal(smooth_track(t, SmoothConfig(enabled=False)).city_boxes, t.city_boxes)


def test_track_objects_gives_a_parked_car_one_box():
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.1, (30, 7)) * [1, 1, 0, 1, 0, 0, 0.5]  # centre, length and heading jitter
    boxes = np.array([20.0, 4.0, 0.8, 4.5, 2.0, 1.6, 1.0]) + noise  # (30, 7)
    frames = [FrameDetections(int(STAMPS[i]), boxes[i : i + 1], np.array([0.8])) for i in range(30)]
    (smooth,) = track_objects(frames)
    (raw,) = track_objects(frames, TrackerConfig(smooth=SmoothConfig(enabled=False)))
    assert np.ptp(smooth.city_boxes, axis=0).max() == 0.0
    assert (
        np.abs(smooth.city_boxes[0, :2] - [20.0, 4.0]).max()
        < np.abs(raw.city_boxes[:, :2] - [20.0, 4.0]).mean()
    )


@pytest.mark.parametrize(
    "kwargs",
    [
        {"static_max_travel_m": -1.0},
        {"end_frames": 0},
        {"centre_half_window": -1},
        {"heading_half_window": -2},
    ],
)
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(ValueError, match="tracker.smooth"):
        SmoothConfig(**kwargs)
