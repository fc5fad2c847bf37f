import numpy as np
import pytest

from labelformer_core.evaluation import (
    average_precision,
    detection_ap,
    is_static,
    summarize_tracks,
    track_iou,
)
from labelformer_core.evaluation.metrics import duplicate_boxes, identity_matches, identity_summary
from labelformer_core.tracking.association import GroundTruthFrames, associate


def _traj(n, dx=0.0):
    return np.array([[i * 1.0 + dx, 0.0, 0.8, 4.0, 2.0, 1.6, 0.0] for i in range(n)])


def test_perfect_track_scores_one_and_shifted_track_by_hand():
    gt = _traj(5)
    assert track_iou(gt, gt) == pytest.approx(1.0)
    # shifted 1 m along its 4 m length: overlap 3 x 2 = 6, union 8 + 8 - 6 = 10
    assert track_iou(_traj(5, dx=1.0), gt) == pytest.approx(0.6)
    # ground truth missing on 2 of 5 frames counts 0 there
    gt_missing = gt.copy()
    gt_missing[[0, 4]] = np.nan
    assert track_iou(gt, gt_missing) == pytest.approx(0.6)


def test_summary_recall_thresholds():
    s = summarize_tracks([1.0, 0.75, 0.55, 0.2])
    assert s["mean_iou"] == pytest.approx(0.625)
    assert (s["rc@0.5"], s["rc@0.6"], s["rc@0.7"], s["rc@0.8"]) == (0.75, 0.5, 0.5, 0.25)
    assert s["n_tracks"] == 4
    assert np.isnan(summarize_tracks([])["mean_iou"])


def test_static_is_at_most_one_metre_in_each_axis():
    assert is_static(_traj(2))  # moved exactly 1.0 m
    assert not is_static(_traj(3))  # 2 m
    b = _traj(1).repeat(3, 0)
    b[1, 2] += 1.2  # 1.2 m in z
    assert not is_static(b)


def test_average_precision_by_hand():
    # 3 GT; detections by score: TP, FP, TP -> precision 1, 1/2, 2/3 at recall 1/3, 1/3, 2/3
    # envelope: 1, 2/3, 2/3 -> AP = 1/3 * 1 + 0 + 1/3 * 2/3 = 5/9
    assert average_precision(np.array([0.9, 0.8, 0.7]), np.array([1, 0, 1]), 3) == pytest.approx(5 / 9)
    assert average_precision(np.zeros(0), np.zeros(0), 2) == 0.0
    assert np.isnan(average_precision(np.array([0.5]), np.array([0]), 0))


def test_detection_ap_matching_one_to_one():
    gt = _traj(1)
    dets = np.vstack([gt, gt + [[0.3, 0, 0, 0, 0, 0, 0]], _traj(1, dx=20.0)])
    ap = detection_ap([(dets, np.array([0.9, 0.95, 0.5]), gt)])
    # at 0.5: the 0.95 box (IoU 3.7/4.3) takes the GT, the exact one is a duplicate FP -> AP 1.0
    assert ap["ap@0.5"] == pytest.approx(1.0)
    # at 0.8: 0.95 box IoU = 7.4 / 8.6 = 0.86 -> still TP
    assert ap["ap@0.8"] == pytest.approx(1.0)
    assert ap["mean_ap"] == pytest.approx(1.0)
    miss = detection_ap([(np.zeros((0, 7)), np.zeros(0), gt)])
    assert miss["ap@0.5"] == 0.0


def test_association_majority_and_false_positive():
    ts = np.arange(4) * 100
    a, b = _traj(4), _traj(4, dx=0.0) + [[0, 10.0, 0, 0, 0, 0, 0]]
    truth = GroundTruthFrames(
        np.repeat(ts, 2), np.array(["A", "B"] * 4, dtype=object), np.stack([a, b], 1).reshape(-1, 7)
    )
    # a track on A for 3 frames, jumping onto B for one frame -> A
    track = a.copy()
    track[2] = b[2]
    res = associate(ts, track, truth)
    assert res.gt_uuid == "A" and list(res.frame_gt_uuid) == ["A", "A", "B", "A"]
    np.testing.assert_allclose(res.frame_iou, 1.0)
    # far from everything: < 10 % IoU on every frame -> false positive
    fp = associate(ts, a + [[0, 30.0, 0, 0, 0, 0, 0]], truth)
    assert fp.gt_uuid is None and (fp.frame_iou == 0).all()
    # 9 % IoU is no match: shift by 3.67 m along a 4 m box -> 0.33*2 / (16 - 0.66) < 0.1
    weak = associate(ts[:1], a[:1] + [[3.67, 0, 0, 0, 0, 0, 0]], truth)
    assert weak.gt_uuid is None
    np.testing.assert_allclose(truth.trajectory("B", np.array([0, 100, 999]))[:2], b[:2])
    assert np.isnan(truth.trajectory("B", np.array([999]))).all()


def test_best_ious_zero_boxes_and_a_box_at_the_origin():
    from labelformer_core.evaluation.metrics import best_ious

    car = np.array([[0.0, 0, 0, 4, 2, 1.5, np.pi / 2]])
    half = car + [0, 1.0, 0, 0, 0, 0, 0]  # along its heading (y) by 1 m: 3 of 4 m overlap
    np.testing.assert_allclose(best_ious(np.vstack([car, half]), car), [1.0, 6 / 10])
    assert best_ious(np.zeros((0, 7)), car).shape == (0,)
    np.testing.assert_allclose(best_ious(car, np.zeros((0, 7))), [0.0])


def test_calibration_error_and_review_cost_by_hand():
    from labelformer_core.evaluation.metrics import calibration_bins, expected_calibration_error, review_cost

    score = np.array([0.05, 0.05, 0.95, 0.95])
    iou = np.array([0.0, 0.1, 0.9, 1.0])
    assert calibration_bins(score, iou) == [(0.05, 0.05, 2), (0.95, 0.95, 2)]
    assert expected_calibration_error(score, iou) == pytest.approx(0.0)
    assert expected_calibration_error(np.full(4, 0.5), iou) == pytest.approx(abs(0.5 - 0.5))
    assert expected_calibration_error(np.full(4, 0.9), iou) == pytest.approx(0.4)
    # 2 of 4 bad: ranking the bad ones first, 2 reviews reach 100 %; ranking them last needs all 4
    assert review_cost(score, iou, good_iou=0.7, target=0.95) == 2
    assert review_cost(1 - score, iou, good_iou=0.7, target=0.95) == 4
    assert review_cost(score, np.ones(4)) == 0 and review_cost(np.zeros(0), np.zeros(0)) == 0


def test_identity_matches_pair_highest_iou_first_one_to_one():
    car = np.array([[0.0, 0.0, 0.8, 4.5, 2.0, 1.6, np.pi / 2]])
    near = car + [0.2, 0.0, 0, 0, 0, 0, 0]  # 0.2 m across the car's width: IoU 0.8
    far = car + [1.0, 0.0, 0, 0, 0, 0, 0]  # 1 m across: IoU 1 / 3
    boxes = np.concatenate([far, near])
    assert identity_matches(np.array(["t-far", "t-near"]), boxes, np.array(["v"]), car) == {"v": "t-near"}
    # the near box taken by the first car, the far one still covers a second car beside it
    beside = car + [1.2, 0.0, 0, 0, 0, 0, 0]
    out = identity_matches(
        np.array(["a", "b"]), np.concatenate([near, far]), np.array(["v", "w"]), np.concatenate([car, beside])
    )
    assert out == {"v": "a", "w": "b"}
    assert identity_matches(np.array([]), np.zeros((0, 7)), np.array(["v"]), car) == {}
    # 2 m across a 2 m wide car: no overlap, no match
    assert identity_matches(np.array(["x"]), car + [2.0, 0, 0, 0, 0, 0, 0], np.array(["v"]), car) == {}


def test_identity_summary_counts_switches_and_fragments():
    # vehicle v: track a, a, (missed), b, a -> 2 switches (a -> b, b -> a), 2 fragments; w: c throughout
    frames = [{"v": "a", "w": "c"}, {"v": "a", "w": "c"}, {"w": "c"}, {"v": "b"}, {"v": "a", "w": "c"}]
    assert identity_summary(frames) == {"id_switches": 2, "fragments_per_vehicle": 1.5, "n_vehicles": 2}
    empty = identity_summary([])
    assert empty["id_switches"] == 0 and empty["n_vehicles"] == 0 and np.isnan(empty["fragments_per_vehicle"])


def test_duplicate_boxes_by_hand():
    car = [0.0, 0.0, 0.8, 4.0, 2.0, 1.6, 0.0]
    boxes = np.array(
        [
            car,
            [0.01, 0.0, 0.8, 4.0, 2.0, 1.6, 0.0],  # the same car annotated again
            [3.0, 0.0, 0.8, 4.0, 2.0, 1.6, 0.0],  # its neighbour, 1 m of overlap: IoU 1/7
            [0.0, 0.0, 0.8, 4.0, 2.0, 1.6, np.pi / 2],  # crossing it: IoU 4/12
        ]
    )
    np.testing.assert_array_equal(duplicate_boxes(boxes), [False, True, False, False])
    assert duplicate_boxes(boxes[:0]).shape == (0,) and not duplicate_boxes(boxes[:1]).any()
