"""Golden cases of the generalization benchmark's scoring, computed by hand (4 x 2 m boxes)."""

import json
import math

import numpy as np
import pytest

from labelformer_core.evaluation.generalization import (
    GeneralizationConfig,
    greedy_match,
    score_frame,
    summarize,
)
from labelformer_core.evaluation.metrics import match_detections
from labelformer_core.geometry.iou import bev_iou_matrix
from labelformer_core.io.av2 import Cuboids


def _box(x, y, yaw=0.0, l=4.0, w=2.0):
    return [x, y, 0.8, l, w, 1.6, yaw]


def _truth(boxes, points, categories=None):
    n = len(boxes)
    return Cuboids(
        timestamp_ns=np.zeros(n, np.int64),
        track_uuid=np.array([f"t{i}" for i in range(n)], dtype=object),
        category=np.array(categories or ["REGULAR_VEHICLE"] * n, dtype=object),
        ego_boxes=np.array(boxes, dtype=np.float64).reshape(-1, 7),
        num_interior_pts=np.array(points, dtype=np.int64),
    )


def _score(dets, scores, truth):
    return summarize([score_frame(np.array(dets, dtype=np.float64).reshape(-1, 7), np.array(scores), truth)])


def _recalls(res):
    return [r.recall for r in res.recall_by_range]


def test_perfect_detection_at_10_m():
    res = _score([_box(10, 0)], [0.9], _truth([_box(10, 0)], [100]))
    assert res.recall_by_range[0].recall == 1.0 and res.recall_by_range[0].count == 1
    assert all(math.isnan(r) for r in _recalls(res)[1:])
    assert [r.count for r in res.recall_by_range[1:]] == [0, 0, 0]
    assert res.ap_at(0.5) == 1.0 and res.ap_at(0.7) == 1.0
    assert res.false_positives_per_sweep == 0.0
    assert (res.num_sweeps, res.num_vehicles, res.num_ap_gt) == (1, 1, 1)


def test_shifted_1m_along_length_is_tp_at_05_fp_at_07():
    # overlap 3 x 2 = 6, union 8 + 8 - 6 = 10: IoU 0.6
    truth = _truth([_box(10, 0)], [100])
    iou = bev_iou_matrix(np.array([[11, 0, 4, 2, 0]]), np.array([[10, 0, 4, 2, 0]]))[0, 0]
    assert iou == pytest.approx(0.6)
    res = _score([_box(11, 0)], [0.9], truth)
    assert res.recall_by_range[0].recall == 1.0
    assert res.ap_at(0.5) == 1.0
    assert res.ap_at(0.7) == 0.0
    assert res.false_positives_per_sweep == 0.0  # IoU 0.6 >= 0.1


def test_a_vehicle_annotated_twice_counts_once():
    # two track ids, the same cuboid 1 cm apart (as in a real AV2 log), and a car beside them
    truth = _truth([_box(10, 0), _box(10.01, 0), _box(10, 3)], [100, 100, 100])
    res = _score([_box(10, 0), _box(10, 3)], [0.9, 0.8], truth)
    assert res.recall_by_range[0].count == 2 and res.recall_by_range[0].recall == 1.0
    assert res.num_ap_gt == 2 and res.ap_at(0.5) == 1.0
    every = summarize(
        [
            score_frame(
                np.array([_box(10, 0)]), np.array([0.9]), truth, GeneralizationConfig(duplicate_iou=1.01)
            )
        ]
    )
    assert every.recall_by_range[0].count == 3 and every.recall_by_range[0].recall == pytest.approx(1 / 3)


def test_yaw_quarter_turn():
    truth = _truth([_box(10, 0, yaw=np.pi / 2)], [100])  # 4 m along y
    # shifted 1 m along y, its length: IoU 0.6
    res = _score([_box(10, 1, yaw=np.pi / 2)], [0.9], truth)
    assert (res.ap_at(0.5), res.ap_at(0.7)) == (1.0, 0.0)
    # shifted 1 m along x, its width: overlap 1 x 4 = 4, union 12: IoU 1/3 -> a recall hit, an AP miss
    res = _score([_box(11, 0, yaw=np.pi / 2)], [0.9], truth)
    assert res.recall_by_range[0].recall == 1.0
    assert res.ap_at(0.5) == 0.0
    # the same place with yaw 0: overlap 2 x 2 = 4, union 12: IoU 1/3
    res = _score([_box(10, 0, yaw=0.0)], [0.9], truth)
    assert res.recall_by_range[0].recall == 1.0 and res.ap_at(0.5) == 0.0
    # yaw pi/2 + pi is the same footprint
    assert _score([_box(10, 0, yaw=-np.pi / 2)], [0.9], truth).ap_at(0.7) == 1.0


def test_zero_detections():
    res = _score(np.zeros((0, 7)), [], _truth([_box(10, 0), _box(25, 0)], [100, 100]))
    assert _recalls(res)[:2] == [0.0, 0.0]
    assert res.ap_at(0.5) == 0.0 and res.ap_at(0.7) == 0.0
    assert res.false_positives_per_sweep == 0.0


def test_zero_ground_truth_and_false_positives_per_sweep():
    empty = _truth([], [])
    frames = [  # score 0.2 < 0.3: not counted
        score_frame(np.array([_box(10, 0), _box(20, 5)]), np.array([0.5, 0.2]), empty),
        score_frame(np.zeros((0, 7)), np.zeros(0), empty),
    ]
    res = summarize(frames)
    assert all(math.isnan(r) for r in _recalls(res))
    assert all(math.isnan(a) for a in res.ap)
    assert res.false_positives_per_sweep == 0.5
    assert summarize([]).num_sweeps == 0 and math.isnan(summarize([]).false_positives_per_sweep)


def test_dont_care_vehicle_is_neither_tp_nor_fp():
    truth = _truth([_box(10, 0), _box(30, 10)], [50, 3])  # the second: 3 points, "don't care"
    res = _score([_box(30, 10), _box(10, 0)], [0.9, 0.5], truth)
    assert res.ap_at(0.5) == 1.0  # without the don't-care rule: FP then TP, AP 0.5
    assert res.num_ap_gt == 1
    assert res.false_positives_per_sweep == 0.0  # a vehicle of any point count is no FP per sweep
    assert [r.count for r in res.recall_by_range] == [1, 0, 0, 0]  # 3 points: not in the recall either
    # a vehicle with 0 points is no don't-care: a detection on it is an AP false positive
    res = _score([_box(30, 10), _box(10, 0)], [0.9, 0.5], _truth([_box(10, 0), _box(30, 10)], [50, 0]))
    assert res.ap_at(0.5) == pytest.approx(0.5)
    assert res.false_positives_per_sweep == 0.0


def test_out_of_region_boxes_are_ignored():
    truth = _truth([_box(10, 0), _box(85, 0), _box(0, 41), _box(-60, 0)], [100, 100, 100, 100])
    res = _score([_box(10, 0), _box(85, 0), _box(0, -41), _box(-60, 0)], [0.9, 0.9, 0.9, 0.9], truth)
    assert res.num_vehicles == 2 and res.num_ap_gt == 2  # (10, 0) and (-60, 0) on the region's edge
    assert res.ap_at(0.5) == 1.0
    assert res.false_positives_per_sweep == 0.0  # the detection at y = -41 is out of the region
    assert [r.count for r in res.recall_by_range] == [1, 0, 0, 0]  # (-60, 0) is 60 m away: past the bins


def test_range_bins_points_score_and_category():
    truth = _truth(
        [_box(25, 0), _box(0, 35), _box(45, 0), _box(70, 0), _box(12, 0), _box(5, 5)],
        [100, 100, 100, 100, 10, 100],
        ["REGULAR_VEHICLE", "BUS", "TRUCK", "REGULAR_VEHICLE", "REGULAR_VEHICLE", "PEDESTRIAN"],
    )
    dets = [_box(25, 0), _box(0, 35), _box(45, 0), _box(12, 0), _box(5, 5)]
    res = _score(dets, [0.9, 0.2, 0.9, 0.9, 0.9], truth)
    assert [r.count for r in res.recall_by_range] == [0, 1, 1, 1]  # 10 points: not in the recall
    assert _recalls(res) == [pytest.approx(np.nan, nan_ok=True), 1.0, 0.0, 1.0]  # score 0.2 < 0.3 at 35 m
    assert res.num_vehicles == 5 and res.num_ap_gt == 5  # the pedestrian is no vehicle
    assert res.false_positives_per_sweep == 1.0  # the detection on the pedestrian
    # AP: scores 0.9 x 4 (3 TP, the pedestrian FP, stable order puts it last), then 0.2 TP; 5 GT
    assert res.ap_at(0.5) == pytest.approx(3 / 5 * 1.0 + 1 / 5 * 4 / 5)


def test_nan_score_is_rejected():
    with pytest.raises(ValueError, match="finite"):
        score_frame(np.array([_box(10, 0)]), np.array([np.nan]), _truth([_box(10, 0)], [100]))
    with pytest.raises(ValueError, match="scores"):
        score_frame(np.array([_box(10, 0)]), np.array([0.5, 0.6]), _truth([], []))


def test_greedy_match_agrees_with_match_detections():
    rng = np.random.default_rng(0)
    gt = np.array([_box(*rng.uniform(0, 20, 2), yaw=rng.uniform(-3, 3)) for _ in range(12)])
    det = gt + np.c_[rng.normal(0, 1.0, (12, 2)), np.zeros((12, 4)), rng.normal(0, 0.3, 12)]
    scores = rng.uniform(0, 1, 12)
    iou = bev_iou_matrix(det[:, [0, 1, 3, 4, 6]], gt[:, [0, 1, 3, 4, 6]])
    for thr in (0.3, 0.5, 0.7):
        np.testing.assert_array_equal(
            greedy_match(iou, scores, thr) >= 0, match_detections(det, scores, gt, thr)
        )


def test_to_dict_is_strict_json():
    res = _score([_box(10, 0)], [0.9], _truth([_box(10, 0)], [100]))
    d = json.loads(json.dumps(res.to_dict(), allow_nan=False))
    assert d["ap@0.5"] == 1.0 and d["recall_by_range"][1]["recall"] is None
    assert GeneralizationConfig().range_bins_m[-1] == (40.0, 60.0)


def test_line_of_sight_offset_by_hand():
    """A car at (10, 0) boxed 1 m farther (x = 11): +1 m; one at (0, -10) turned yaw = pi/2 boxed
    0.5 m nearer the ego (y = -9.5): -0.5 m; one at (40, 0) beyond 30 m and one missed: not counted.
    Median of (+1, -0.5): +0.25."""
    truth = _truth([_box(10, 0), _box(0, -10, np.pi / 2), _box(40, 0), _box(-20, 0)], [100, 100, 100, 100])
    dets = [_box(11, 0), _box(0, -9.5, np.pi / 2), _box(41, 0)]
    frame = score_frame(np.array(dets, dtype=np.float64), np.array([0.9, 0.8, 0.7]), truth)
    np.testing.assert_allclose(np.sort(frame.line_of_sight_offset_m), [-0.5, 1.0], atol=1e-12)
    assert summarize([frame]).line_of_sight_offset_m == pytest.approx(0.25)
    empty = summarize([score_frame(np.zeros((0, 7)), np.zeros(0), truth)])
    assert math.isnan(empty.line_of_sight_offset_m)
    assert json.loads(json.dumps(empty.to_dict()))["line_of_sight_offset_m"] is None
