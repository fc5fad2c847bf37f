"""Per-object track rows: the refiner's input, one record per tracked object.

A row holds, for a track of M frames (shapes as stored, flattened row-major in the Arrow schema):

    timestamps_ns   (M,)     int64    sweep times
    traj_boxes      (M, 7)   float64  boxes in the trajectory frame: box M // 2 at the origin, yaw 0
    city_SE3_traj   (4, 4)   float64  the trajectory frame in the city (ego: city_SE3_ego(t)^-1 of it)
    scores          (M,)     float64  the tracker's confidence per frame
    detection_scores (M,)    float64  the score of the detection each box came from, 0 where the
                                      tracker coasted or interpolated the frame
    points          (N, 4)   float32  x, y, z, t of each frame's points inside its box enlarged by
                                      10 % in BEV, trajectory frame; t in s relative to the end of the
                                      middle frame's sweep (paper supp. A)
    points_offsets  (M + 1,) int64    frame i's points are points[points_offsets[i]:points_offsets[i+1]]
    gt_uuid         str               associated ground truth ('' when unlabelled or a false positive)
    gt_traj_boxes   (M, 7)   float64  the associated ground truth in the trajectory frame, NaN rows
                                      where it does not exist (all NaN without ground truth)
"""

from __future__ import annotations

import posixpath
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from labelformer_core.detection.inputs import SweepCache
from labelformer_core.geometry.boxes import BEV_ENLARGE_FACTOR, points_in_bev_box
from labelformer_core.geometry.transforms import SE3, city_SE3_traj_from_boxes, transform_boxes
from labelformer_core.io.av2 import AV2Log, check_log_id
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.io.fs import join, read_feather, resolve, write_feather_atomic
from labelformer_core.io.schemas import TRACK_ROW_SCHEMA, TRACK_ROWS_FILE
from labelformer_core.tracking.association import GroundTruthFrames, associate
from labelformer_core.tracking.tracker import Track


@dataclass(frozen=True)
class TrackRow:
    log_id: str
    track_id: int
    timestamps_ns: np.ndarray
    traj_boxes: np.ndarray
    city_SE3_traj: np.ndarray
    scores: np.ndarray
    detection_scores: np.ndarray
    points: np.ndarray
    points_offsets: np.ndarray
    gt_uuid: str
    gt_traj_boxes: np.ndarray

    def __post_init__(self) -> None:
        m = len(self.timestamps_ns)
        boxes_ok = self.traj_boxes.shape == (m, 7) and self.gt_traj_boxes.shape == (m, 7)
        if not boxes_ok or len(self.scores) != m or len(self.detection_scores) != m:
            raise ValueError(f"track row {self.log_id}/{self.track_id}: inconsistent shapes for M = {m}")
        if (
            len(self.points_offsets) != m + 1
            or self.points_offsets[-1] != len(self.points)
            or self.points.shape[1:] != (4,)
        ):
            raise ValueError(f"track row {self.log_id}/{self.track_id}: points / offsets do not match")
        if m == 0:
            raise ValueError(f"track row {self.log_id}/{self.track_id}: a track needs at least one frame")
        if np.any(np.diff(self.timestamps_ns) <= 0) or np.any(np.diff(self.points_offsets) < 0):
            raise ValueError(
                f"track row {self.log_id}/{self.track_id}: timestamps or point offsets not increasing"
            )
        for name in ("traj_boxes", "city_SE3_traj", "scores", "detection_scores", "points"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"track row {self.log_id}/{self.track_id}: non-finite values in {name}")

    def frame_points(self, i: int) -> np.ndarray:
        return self.points[self.points_offsets[i] : self.points_offsets[i + 1]]


_LIST_COLUMNS = {  # column -> (dtype, per-row array shape after the first axis)
    "timestamps_ns": (np.int64, ()),
    "traj_boxes": (np.float64, (7,)),
    "city_SE3_traj": (np.float64, (4, 4)),
    "scores": (np.float64, ()),
    "detection_scores": (np.float64, ()),
    "points": (np.float32, (4,)),
    "points_offsets": (np.int64, ()),
    "gt_traj_boxes": (np.float64, (7,)),
}


def rows_to_table(rows: list[TrackRow]) -> pa.Table:
    """Track rows -> one Arrow table (list columns built from flat numpy buffers, no Python lists)."""
    columns: dict[str, pa.Array] = {
        "log_id": pa.array([r.log_id for r in rows], pa.string()),
        "track_id": pa.array([int(r.track_id) for r in rows], pa.int64()),
        "gt_uuid": pa.array([r.gt_uuid for r in rows], pa.string()),
    }
    for name, (dtype, _) in _LIST_COLUMNS.items():
        flat = [np.ascontiguousarray(getattr(r, name), dtype=dtype).reshape(-1) for r in rows]
        offsets = np.r_[0, np.cumsum([len(f) for f in flat])].astype(np.int32)
        values = np.concatenate(flat) if flat else np.zeros(0, dtype)
        columns[name] = pa.ListArray.from_arrays(pa.array(offsets), pa.array(values))
    return pa.table({f.name: columns[f.name] for f in TRACK_ROW_SCHEMA}, schema=TRACK_ROW_SCHEMA)


def table_to_rows(table: pa.Table) -> list[TrackRow]:
    table = table.combine_chunks()
    lists = {}
    for name, (dtype, shape) in _LIST_COLUMNS.items():
        col = table.column(name).chunk(0) if table.num_rows else None
        if col is None:
            continue
        offsets = col.offsets.to_numpy()
        values = col.values.to_numpy(zero_copy_only=False).astype(dtype, copy=False)
        lists[name] = [
            values[offsets[i] : offsets[i + 1]].reshape((-1, *shape)) for i in range(table.num_rows)
        ]
    log_ids, track_ids, gt_uuids = (table.column(c).to_pylist() for c in ("log_id", "track_id", "gt_uuid"))
    return [
        TrackRow(
            log_id=log_ids[i],
            track_id=int(track_ids[i]),
            timestamps_ns=lists["timestamps_ns"][i],
            traj_boxes=lists["traj_boxes"][i],
            city_SE3_traj=lists["city_SE3_traj"][i].reshape(4, 4),
            scores=lists["scores"][i],
            detection_scores=lists["detection_scores"][i],
            points=lists["points"][i],
            points_offsets=lists["points_offsets"][i],
            gt_uuid=gt_uuids[i],
            gt_traj_boxes=lists["gt_traj_boxes"][i],
        )
        for i in range(table.num_rows)
    ]


def write_track_rows(root_url: str, log_id: str, rows: list[TrackRow]) -> None:
    """``<root>/<log_id>/track_rows.feather``, written atomically."""
    fs, root = resolve(root_url)
    write_feather_atomic(fs, join(root, check_log_id(log_id), TRACK_ROWS_FILE), rows_to_table(rows))


def read_track_rows(root_url: str, log_id: str) -> list[TrackRow]:
    fs, root = resolve(root_url)
    path = join(root, check_log_id(log_id), TRACK_ROWS_FILE)
    table = read_feather(fs, path)
    missing = [f.name for f in TRACK_ROW_SCHEMA if f.name not in table.column_names]
    if missing or not table.select([f.name for f in TRACK_ROW_SCHEMA]).schema.equals(TRACK_ROW_SCHEMA):
        raise AV2FormatError(
            fs.unstrip_protocol(path),
            f"not a track-row table of this version (missing columns {missing} or wrong types); "
            "`labelformer first-stage ... track_rows=true` writes one",
        )
    try:
        return table_to_rows(table.select([f.name for f in TRACK_ROW_SCHEMA]))
    except ValueError as err:
        raise AV2FormatError(fs.unstrip_protocol(path), str(err)) from err


def list_track_logs(root_url: str) -> list[str]:
    """Log ids under ``root_url`` that hold a track-row file, sorted."""
    fs, root = resolve(root_url)
    if not fs.isdir(root):
        raise FileNotFoundError(f"track-row folder not found: {root_url}")
    return sorted(
        posixpath.basename(p.rstrip("/"))
        for p in fs.ls(root, detail=False)
        if fs.exists(join(p, TRACK_ROWS_FILE)) and not posixpath.basename(p.rstrip("/")).startswith(".")
    )


class _SweepIndex:
    """A sweep's points bucketed by 2 m x 2 m cells of ego x and y (cells past +-254 m clipped into
    the border ones), so a box's neighbourhood is a few runs of a sorted array, found without
    scanning the whole sweep (the same points, in the same order, as a full scan)."""

    CELL_M = 2.0
    HALF_CELLS = 127  # cell keys x * 256 + y fit int16: a stable argsort of them is a radix sort

    def __init__(self, sweep: np.ndarray) -> None:
        self.sweep = sweep
        cx, cy = (self._cells(sweep[:, k]) for k in (0, 1))
        keys = (cx * 256 + cy).astype(np.int16)
        self.order = np.argsort(keys, kind="stable")  # (N,)
        self.sorted_keys = keys[self.order]

    def _cells(self, v: np.ndarray | float) -> np.ndarray:
        return np.clip(np.floor(np.asarray(v) / self.CELL_M), -self.HALF_CELLS, self.HALF_CELLS).astype(
            np.int32
        )

    def near(self, x_m: float, y_m: float, radius_m: float) -> np.ndarray:
        """Indices (ascending) of the points with |x - x_m| <= r and |y - y_m| <= r."""
        x_lo, x_hi = self._cells([x_m - radius_m, x_m + radius_m])
        y_lo, y_hi = self._cells([y_m - radius_m, y_m + radius_m])
        rows = np.arange(x_lo, x_hi + 1) * 256  # one run of keys per row of cells
        lo = np.searchsorted(self.sorted_keys, rows + y_lo, side="left")
        hi = np.searchsorted(self.sorted_keys, rows + y_hi, side="right")
        cand = np.concatenate([self.order[a:b] for a, b in zip(lo.tolist(), hi.tolist())])
        pts = self.sweep[cand]
        keep = (np.abs(pts[:, 0] - x_m) <= radius_m) & (np.abs(pts[:, 1] - y_m) <= radius_m)
        return np.sort(cand[keep])


def _crop(
    index: _SweepIndex, log: AV2Log, ts: int, traj_SE3_city: SE3, traj_box: np.ndarray, t_ref_ns: int
) -> np.ndarray:
    """Points of the sweep at ``ts`` inside the enlarged BEV box, as (n, 4) x, y, z, t in the trajectory frame."""
    sweep = index.sweep
    traj_SE3_ego = traj_SE3_city.compose(log.poses.city_SE3_ego(ts))
    ego_box = transform_boxes(traj_SE3_ego.inverse(), traj_box[None])[0]
    radius = BEV_ENLARGE_FACTOR * np.hypot(ego_box[3], ego_box[4]) / 2
    near = index.near(ego_box[0], ego_box[1], radius)
    xyz = traj_SE3_ego.transform_points(sweep[near, :3])
    inside = points_in_bev_box(xyz, traj_box[[0, 1, 3, 4, 6]], BEV_ENLARGE_FACTOR)
    t = (ts - t_ref_ns) * 1e-9 + sweep[near[inside], 4].astype(np.float64)
    return np.c_[xyz[inside], t].astype(np.float32)


def build_track_rows(
    log: AV2Log,
    tracks: list[Track],
    cache: SweepCache | None = None,
    truth: GroundTruthFrames | None = None,
    sweep_period_ns: int = 100_000_000,
) -> list[TrackRow]:
    """One row per track. ``truth`` (city-frame ground truth) adds the association; false positives
    get ``gt_uuid = ''`` and all-NaN ground truth.

    Sweeps are visited once each, in time order, and dropped after every track's points of that
    sweep are cropped: memory holds one sweep and the cropped points, not the log."""
    cache = cache or SweepCache(log)
    frames = []  # per track: city_SE3_traj, traj_SE3_city, trajectory-frame boxes, reference time
    for trk in tracks:
        city_SE3_traj = city_SE3_traj_from_boxes(trk.city_boxes)
        traj_SE3_city = city_SE3_traj.inverse()
        t_ref = int(trk.timestamps_ns[len(trk) // 2]) + sweep_period_ns
        frames.append((city_SE3_traj, traj_SE3_city, transform_boxes(traj_SE3_city, trk.city_boxes), t_ref))
    pts: list[list[np.ndarray | None]] = [[None] * len(trk) for trk in tracks]
    by_time: dict[int, list[tuple[int, int]]] = {}
    for k, trk in enumerate(tracks):
        for i, ts in enumerate(trk.timestamps_ns):
            by_time.setdefault(int(ts), []).append((k, i))
    for ts in sorted(by_time):
        index = _SweepIndex(cache.get(ts))
        for k, i in by_time[ts]:
            _, traj_SE3_city, traj_boxes, t_ref = frames[k]
            pts[k][i] = _crop(index, log, ts, traj_SE3_city, traj_boxes[i], t_ref)
        cache.drop_before(ts + 1)
    rows = []
    for trk, (city_SE3_traj, traj_SE3_city, traj_boxes, _), track_pts in zip(tracks, frames, pts):
        offsets = np.r_[0, np.cumsum([len(p) for p in track_pts])].astype(np.int64)
        gt_uuid, gt_boxes = "", np.full((len(trk), 7), np.nan)
        if truth is not None:
            assoc = associate(trk.timestamps_ns, trk.city_boxes, truth)
            if assoc.gt_uuid is not None:
                gt_uuid = assoc.gt_uuid
                city_gt = truth.trajectory(gt_uuid, trk.timestamps_ns)
                ok = np.isfinite(city_gt).all(axis=1)
                gt_boxes[ok] = transform_boxes(traj_SE3_city, city_gt[ok])
        rows.append(
            TrackRow(
                log_id=log.log_id,
                track_id=trk.track_id,
                timestamps_ns=trk.timestamps_ns.copy(),
                traj_boxes=traj_boxes,
                city_SE3_traj=city_SE3_traj.as_matrix(),
                scores=trk.track_scores.copy(),
                detection_scores=np.nan_to_num(trk.detection_scores, nan=0.0),
                points=np.concatenate(track_pts) if track_pts else np.zeros((0, 4), np.float32),
                points_offsets=offsets,
                gt_uuid=gt_uuid,
                gt_traj_boxes=gt_boxes,
            )
        )
    return rows


def city_ground_truth(log: AV2Log, categories: tuple[str, ...]) -> GroundTruthFrames:
    """A labelled log's ground truth of ``categories`` in the city frame (for track association)."""
    cub = log.annotations()
    cub = cub.select(np.flatnonzero(np.isin(cub.category, categories)))
    boxes = np.zeros_like(cub.ego_boxes)
    for ts in np.unique(cub.timestamp_ns):
        sl = np.flatnonzero(cub.timestamp_ns == ts)
        boxes[sl] = transform_boxes(log.poses.city_SE3_ego(int(ts)), cub.ego_boxes[sl])
    return GroundTruthFrames(cub.timestamp_ns, cub.track_uuid.astype(str), boxes)
