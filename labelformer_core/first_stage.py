"""The first stage as core functions: detect -> track -> auto-label cuboids (ego frame, AV2 schema)."""

from __future__ import annotations

import numpy as np

from labelformer_core.detection.infer import detect_log
from labelformer_core.detection.pointpillars import PointPillars
from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.io.av2 import AV2Log, Cuboids, EgoPoses, LogWriter
from labelformer_core.tracking.tracker import Track, TrackerConfig, track_objects

AUTO_LABEL_CATEGORY = "VEHICLE"


def first_stage_tracks(model: PointPillars, log: AV2Log, tracker: TrackerConfig | None = None) -> list[Track]:
    return track_objects(detect_log(model, log), tracker or TrackerConfig())


def tracks_to_cuboids(
    tracks: list[Track], poses: EgoPoses, refiner: str = "none", boxes_city: list[np.ndarray] | None = None
) -> Cuboids:
    """Tracks (city frame) -> AV2 cuboids in the ego frame of each timestamp, sorted by time.
    ``boxes_city`` replaces each track's boxes (a refiner's output); ``score`` is the track score."""
    rows_t, rows_u, rows_b, rows_s = [], [], [], []
    for k, trk in enumerate(tracks):
        boxes = trk.city_boxes if boxes_city is None else boxes_city[k]
        for t, b, s in zip(trk.timestamps_ns, boxes, trk.track_scores):
            rows_t.append(int(t))
            rows_u.append(f"track-{trk.track_id:05d}")
            rows_b.append(transform_boxes(poses.city_SE3_ego(int(t)).inverse(), b[None])[0])
            rows_s.append(float(s))
    order = np.argsort(np.asarray(rows_t, dtype=np.int64), kind="stable")
    n = len(rows_t)
    return Cuboids(
        timestamp_ns=np.asarray(rows_t, dtype=np.int64)[order],
        track_uuid=np.asarray(rows_u, dtype=object)[order],
        category=np.full(n, AUTO_LABEL_CATEGORY, dtype=object),
        ego_boxes=np.asarray(rows_b).reshape(-1, 7)[order],
        num_interior_pts=np.zeros(n, dtype=np.int64),
        score=np.asarray(rows_s, dtype=np.float64)[order],
        refiner=np.full(n, refiner, dtype=object),
    )


def write_auto_labels(out_url: str, log: AV2Log, cuboids: Cuboids) -> None:
    """An auto-label log: the annotations and the ego poses at the sweep times."""
    w = LogWriter(out_url, log.log_id)
    idx = np.array([log.poses.index(int(t)) for t in log.lidar_timestamps_ns])
    w.write_poses(
        EgoPoses(log.poses.timestamp_ns[idx], log.poses.quat_wxyz[idx], log.poses.translation_m[idx])
    )
    w.write_annotations(cuboids)
