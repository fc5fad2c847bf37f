"""The first stage end to end on one tiny scene: a detector overfitted to it, the tracker, auto-labels, the evaluator."""

import dataclasses

import numpy as np
import pytest
import torch

from labelformer_core.detection.infer import detect_frames
from labelformer_core.detection.inputs import (
    SweepCache,
    detection_loss,
    make_targets,
    multi_frame_points,
    vehicle_boxes,
)
from labelformer_core.detection.pointpillars import WEAK, PointPillars
from labelformer_core.evaluation.evaluate import EvalConfig, evaluate, evaluate_detector
from labelformer_core.first_stage import (
    first_stage_tracks,
    in_map_roi,
    interior_points,
    sweep_poses,
    track_rows_to_cuboids,
    tracks_to_cuboids,
    write_auto_labels,
)
from labelformer_core.io import AV2Log
from labelformer_core.io.av2 import EgoPoses
from labelformer_core.io.schemas import AUTO_LABEL_CATEGORY
from labelformer_core.sim import simulate_snippet
from labelformer_core.tracking.tracker import FrameDetections
from labelformer_core.tracks import TrackRow
from tests.av2_maps import write_map

SMALL = dataclasses.replace(WEAK, roi_x_m=(-30.0, 30.0), roi_y_m=(-20.0, 20.0))


def test_overfitted_detector_tracks_and_evaluates(tmp_path):
    truth = str(tmp_path / "truth")
    simulate_snippet(truth, "tiny", 3, duration_s=0.8)
    log = AV2Log.open(truth, "tiny")
    cub, cache = log.annotations(), SweepCache(log)
    frames = range(len(log.lidar_timestamps_ns))
    samples = [
        (
            multi_frame_points(cache, f, SMALL),
            make_targets(vehicle_boxes(cub, int(log.lidar_timestamps_ns[f]), SMALL), SMALL),
        )
        for f in frames
    ]
    torch.manual_seed(0)
    model = PointPillars(SMALL)
    opt = torch.optim.AdamW(model.parameters(), 3e-3)
    for step in range(60):
        pts, tgt = samples[step % len(samples)]
        loss, _ = detection_loss(*model(pts, torch.zeros(len(pts), dtype=torch.long), 1), [tgt])
        opt.zero_grad()
        loss.backward()
        opt.step()
    tracks = first_stage_tracks(model, log)
    assert len(tracks) > 0
    labels = str(tmp_path / "labels")
    cuboids = tracks_to_cuboids(tracks, log.poses)
    assert set(cuboids.category) == {"VEHICLE"} and (cuboids.refiner == "none").all()
    write_auto_labels(labels, log.log_id, sweep_poses(log), cuboids)
    report = evaluate(labels, truth, EvalConfig(roi_x_m=SMALL.roi_x_m, roi_y_m=SMALL.roi_y_m))
    assert report["overall"]["n_tracks"] >= 3
    assert report["overall"]["mean_iou"] > 0.4
    assert report["detection_ap"]["ap@0.5"] > 0.4
    assert np.isfinite(report["static"]["mean_iou"]) or report["static"]["n_tracks"] == 0
    # the detector's own AP (every sweep, no tracker): what the downstream study measures
    ap = evaluate_detector(model, truth, EvalConfig(roi_x_m=SMALL.roi_x_m, roi_y_m=SMALL.roi_y_m))
    assert ap["n_logs"] == 1 and ap["n_frames"] == len(log.lidar_timestamps_ns)
    assert ap["ap@0.5"] > 0.4 and ap["ap@0.5"] >= ap["ap@0.7"] >= ap["ap@0.8"]
    # every 2nd sweep: the same detections at those sweeps (each input still holds its neighbours)
    every2 = list(detect_frames(model, log, frame_stride=2))
    for (ts, boxes, scores), (ts2, boxes2, scores2) in zip(
        list(detect_frames(model, log))[::2], every2, strict=True
    ):
        assert ts == ts2 and np.array_equal(boxes, boxes2) and np.array_equal(scores, scores2)
    cfg2 = EvalConfig(roi_x_m=SMALL.roi_x_m, roi_y_m=SMALL.roi_y_m)
    assert evaluate_detector(model, truth, cfg2, frame_stride=2)["n_frames"] == len(every2)
    with pytest.raises(ValueError, match="frame_stride"):
        next(detect_frames(model, log, frame_stride=0))
    untrained = evaluate_detector(
        PointPillars(SMALL), truth, EvalConfig(roi_x_m=SMALL.roi_x_m, roi_y_m=SMALL.roi_y_m)
    )
    assert untrained["mean_ap"] < ap["mean_ap"]


def test_auto_labels_count_the_points_inside_each_frames_box():
    """By hand: frame 0's box at the origin (4 x 2 x 1.5 m, yaw = pi/2: 4 m along y) holds 2 of its 3
    points; frame 1's box, 10 m ahead, holds its only point; frame 2 has no points."""
    boxes = np.array(
        [[0, 0, 0, 4, 2, 1.5, np.pi / 2], [10, 0, 0, 4, 2, 1.5, np.pi / 2], [20, 0, 0, 4, 2, 1.5, 0]]
    )
    points = np.array(
        [[0.0, 1.9, 0.0, 0], [0.9, 0.0, 0.7, 0], [1.5, 0.0, 0.0, 0], [10.0, -1.9, -0.7, 0]], np.float32
    )  # (0, 1.9) inside along y; (0.9, 0) inside across; (1.5, 0) outside the 2 m width
    row = TrackRow(
        log_id="log",
        track_id=7,
        timestamps_ns=np.array([0, 100, 200]),
        traj_boxes=boxes,
        city_SE3_traj=np.eye(4),
        scores=np.ones(3),
        detection_scores=np.ones(3),
        points=points,
        points_offsets=np.array([0, 3, 4, 4]),
        gt_uuid="",
        gt_traj_boxes=np.full((3, 7), np.nan),
    )
    np.testing.assert_array_equal(interior_points(row), [2, 1, 0])
    poses = EgoPoses(np.array([0, 100, 200]), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 3)))
    cub = track_rows_to_cuboids([row], poses, "labelformer")
    np.testing.assert_array_equal(cub.num_interior_pts, [2, 1, 0])
    assert set(cub.category) == {AUTO_LABEL_CATEGORY}


def test_detections_off_the_map_region_are_dropped_before_tracking(tmp_path):
    """A map whose drivable area is the square (0..20, 0..10): a detection 3 m off it stays, one
    8 m off goes; without a map, or with ``map_roi_m=0``, all stay."""
    simulate_snippet(str(tmp_path), "tiny", 1, duration_s=0.1)
    log = AV2Log.open(str(tmp_path), "tiny")
    boxes = np.array(
        [
            [10.0, 5.0, 0.0, 4.5, 1.9, 1.6, 0.0],
            [23.0, 5.0, 0, 4.5, 1.9, 1.6, 0],
            [28.0, 5, 0, 4.5, 1.9, 1.6, 0],
        ]
    )
    frames = [
        FrameDetections(1, boxes, np.array([0.9, 0.8, 0.7])),
        FrameDetections(2, boxes[:0], np.zeros(0)),
    ]
    assert in_map_roi(frames, log, 5.0) is frames  # no map yet
    write_map(tmp_path / "tiny", np.zeros((100, 100)), sim2={"R": [1, 0, 0, 1], "t": [10.0, 10.0], "s": 1.0})
    kept = in_map_roi(frames, log, 5.0)
    assert [len(f.scores) for f in kept] == [2, 0]
    np.testing.assert_array_equal(kept[0].scores, [0.9, 0.8])
    assert in_map_roi(frames, log, 0.0) is frames
