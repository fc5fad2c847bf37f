"""The first stage as core functions: detect -> track -> auto-label cuboids (ego frame, AV2 schema)."""

from __future__ import annotations

import logging

import numpy as np

from labelformer_core.detection.infer import detect_log
from labelformer_core.detection.inputs import SweepCache
from labelformer_core.detection.pointpillars import PointPillars
from labelformer_core.geometry.boxes import points_in_box_3d
from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.io.av2 import AV2Log, Cuboids, EgoPoses, LogWriter
from labelformer_core.io.av2_map import RegionOfInterest, read_log_map
from labelformer_core.io.schemas import AUTO_LABEL_CATEGORY
from labelformer_core.tracking.tracker import FrameDetections, Track, TrackerConfig, track_objects
from labelformer_core.tracks import TrackRow

logger = logging.getLogger(__name__)


def first_stage_tracks(
    model: PointPillars, log: AV2Log, tracker: TrackerConfig | None = None, cache: SweepCache | None = None
) -> list[Track]:
    tracker = tracker or TrackerConfig()
    frames = in_map_roi(detect_log(model, log, cache), log, tracker.map_roi_m, tracker.map_roi_keep_unmapped)
    return track_objects(frames, tracker)


def map_region(log: AV2Log, map_roi_m: float, keep_unmapped: bool = False) -> RegionOfInterest | None:
    """The region of interest of the log's map (``map_roi_m`` around its drivable area, and with
    ``keep_unmapped`` the land off the map's extent); None where the log has no map or ``map_roi_m`` is 0."""
    log_map = read_log_map(log) if map_roi_m > 0 else None
    return None if log_map is None else RegionOfInterest.of(log_map, map_roi_m, keep_unmapped)


def in_map_roi(
    frames: list[FrameDetections], log: AV2Log, map_roi_m: float, keep_unmapped: bool = False
) -> list[FrameDetections]:
    """The detections (city frame) within ``map_region``; all of them where there is none."""
    roi = map_region(log, map_roi_m, keep_unmapped)
    if roi is None:
        return frames
    kept = [roi.contains(f.city_boxes[:, :2]) for f in frames]
    total, inside = sum(len(k) for k in kept), sum(int(k.sum()) for k in kept)
    logger.info(
        "%s: %d of %d detections off the map's region of interest dropped", log.log_id, total - inside, total
    )
    return [FrameDetections(f.timestamp_ns, f.city_boxes[k], f.scores[k]) for f, k in zip(frames, kept)]


def tracks_to_cuboids(
    tracks: list[Track], poses: EgoPoses, refiner: str = "none", boxes_city: list[np.ndarray] | None = None
) -> Cuboids:
    """Tracks (city frame) -> AV2 cuboids in the ego frame of each timestamp, sorted by time.
    ``boxes_city`` replaces each track's boxes (a refiner's output); ``score`` is the track score."""
    return _cuboids(
        [
            (
                t.track_id,
                t.timestamps_ns,
                t.city_boxes if boxes_city is None else boxes_city[k],
                t.track_scores,
            )
            for k, t in enumerate(tracks)
        ],
        poses,
        refiner,
    )


def interior_points(row: TrackRow) -> np.ndarray:
    """(M,) the number of the row's points of each frame inside that frame's (refined) 3D box. The
    row holds the points of the initial box enlarged by 10 % in BEV: a refined box reaching past it
    counts only those."""
    off = row.points_offsets
    return np.array(
        [
            points_in_box_3d(row.points[off[i] : off[i + 1], :3], row.traj_boxes[i]).sum()
            for i in range(len(row.traj_boxes))
        ],
        dtype=np.int64,
    )


def track_rows_to_cuboids(rows: list[TrackRow], poses: EgoPoses, refiner: str) -> Cuboids:
    """(Refined) track rows of one log -> AV2 cuboids, as ``tracks_to_cuboids``, with
    ``num_interior_pts`` from the rows' points (``interior_points``)."""
    return _cuboids(
        [
            (
                r.track_id,
                r.timestamps_ns,
                transform_boxes(SE3.from_matrix(r.city_SE3_traj), r.traj_boxes),
                r.scores,
            )
            for r in rows
        ],
        poses,
        refiner,
        [interior_points(r) for r in rows],
    )


def _cuboids(
    tracks: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]],
    poses: EgoPoses,
    refiner: str,
    interior: list[np.ndarray] | None = None,
) -> Cuboids:
    """(track id, timestamps (M,), city boxes (M, 7), scores (M,)) per track (and its (M,) interior
    point counts; 0 without) -> ego-frame cuboids by time."""
    rows_t, rows_u, rows_b, rows_s, rows_n = [], [], [], [], []
    for k, (track_id, stamps, boxes, scores) in enumerate(tracks):
        counts = np.zeros(len(stamps), np.int64) if interior is None else interior[k]
        for t, b, s, n in zip(stamps, boxes, scores, counts):
            rows_t.append(int(t))
            rows_u.append(f"track-{int(track_id):05d}")
            rows_b.append(transform_boxes(poses.city_SE3_ego(int(t)).inverse(), b[None])[0])
            rows_s.append(float(s))
            rows_n.append(int(n))
    order = np.argsort(np.asarray(rows_t, dtype=np.int64), kind="stable")
    n = len(rows_t)
    return Cuboids(
        timestamp_ns=np.asarray(rows_t, dtype=np.int64)[order],
        track_uuid=np.asarray(rows_u, dtype=object)[order],
        category=np.full(n, AUTO_LABEL_CATEGORY, dtype=object),
        ego_boxes=np.asarray(rows_b).reshape(-1, 7)[order],
        num_interior_pts=np.asarray(rows_n, dtype=np.int64)[order],
        score=np.asarray(rows_s, dtype=np.float64)[order],
        refiner=np.full(n, refiner, dtype=object),
    )


def sweep_poses(log: AV2Log) -> EgoPoses:
    """The ego poses at the log's sweep times (what an auto-label log carries)."""
    idx = np.array([log.poses.index(int(t)) for t in log.lidar_timestamps_ns], dtype=np.int64)
    return EgoPoses(log.poses.timestamp_ns[idx], log.poses.quat_wxyz[idx], log.poses.translation_m[idx])


def write_auto_labels(out_url: str, log_id: str, poses: EgoPoses, cuboids: Cuboids) -> None:
    """An auto-label log ``<out_url>/<log_id>``: the annotations and the ego poses."""
    w = LogWriter(out_url, log_id)
    w.write_poses(poses)
    w.write_annotations(cuboids)
