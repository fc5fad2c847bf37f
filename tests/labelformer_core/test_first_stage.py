"""The first stage end to end on one tiny scene: a detector overfitted to it, the tracker, auto-labels, the evaluator."""

import dataclasses

import numpy as np
import torch

from labelformer_core.detection.inputs import (
    SweepCache,
    detection_loss,
    make_targets,
    multi_frame_points,
    vehicle_boxes,
)
from labelformer_core.detection.pointpillars import WEAK, PointPillars
from labelformer_core.evaluation.evaluate import EvalConfig, evaluate
from labelformer_core.first_stage import first_stage_tracks, sweep_poses, tracks_to_cuboids, write_auto_labels
from labelformer_core.io import AV2Log
from labelformer_core.sim import simulate_snippet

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
