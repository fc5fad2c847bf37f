"""Detector training samples: boxes from a log's own annotations, or from auto-labels beside it."""

import numpy as np

from labelformer_core.detection.augment import NO_AUGMENTATION
from labelformer_core.detection.pointpillars import WEAK
from labelformer_core.detection.train import DetectorTrainConfig, TrainLog, iter_samples
from labelformer_core.first_stage import sweep_poses, write_auto_labels
from labelformer_core.io import AV2Log
from labelformer_core.io.av2 import Cuboids
from labelformer_core.io.schemas import AUTO_LABEL_CATEGORY
from labelformer_core.sim import simulate_snippet


def test_auto_labels_replace_the_logs_own_boxes(tmp_path):
    raw = str(tmp_path / "raw")
    simulate_snippet(raw, "tiny", 3, duration_s=0.3)
    log = AV2Log.open(raw, "tiny")
    stamps = log.lidar_timestamps_ns
    # one auto-label box per sweep, 10 m ahead; a second one with no points, which training skips
    n = len(stamps)
    labels = Cuboids(
        timestamp_ns=np.repeat(stamps, 2),
        track_uuid=np.array(["a", "b"] * n, dtype=object),
        category=np.full(2 * n, AUTO_LABEL_CATEGORY, dtype=object),
        ego_boxes=np.tile([[10.0, 0, 0, 4.5, 2, 1.6, 0], [-20.0, 5, 0, 4.5, 2, 1.6, 0]], (n, 1)),
        num_interior_pts=np.tile([12, 0], n),
        score=np.full(2 * n, 0.9),
        refiner=np.full(2 * n, "labelformer", dtype=object),
    )
    write_auto_labels(str(tmp_path / "labels"), "tiny", sweep_poses(log), labels)
    cfg = DetectorTrainConfig(frame_stride=1, augment=NO_AUGMENTATION)
    own = list(iter_samples([TrainLog(raw, "tiny")], WEAK, cfg, np.random.default_rng(0)))
    auto = list(
        iter_samples([TrainLog(raw, "tiny", str(tmp_path / "labels"))], WEAK, cfg, np.random.default_rng(0))
    )
    assert len(own) == len(auto) == n
    assert all(int(t.mask.sum()) == 1 for _, t in auto)  # the one box with points
    assert sum(int(t.mask.sum()) for _, t in own) != n  # the simulated scene's own vehicles differ
    for (p_own, _), (p_auto, _) in zip(own, auto):
        assert p_own.equal(p_auto)  # the same sweeps
