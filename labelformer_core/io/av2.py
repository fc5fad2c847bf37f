"""Read and write AV2 sensor logs (layout in :mod:`labelformer_core.io.schemas`).

log = AV2Log.open("memory://data", "log-0001")
for ts in log.lidar_timestamps_ns:          # from file names; sweeps are read lazily
    sweep = log.sweep(ts)                   # (N, 3) float32 ego-frame points + attributes
    city_SE3_ego = log.poses.city_SE3_ego(ts)
cuboids = log.annotations()                 # validated ego-frame cuboids, all timestamps
"""

from __future__ import annotations

import logging
import posixpath
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import pyarrow as pa

from labelformer_core.geometry.boxes import check_boxes
from labelformer_core.geometry.rotation import mat_to_quat, quat_to_yaw, yaw_to_quat
from labelformer_core.geometry.transforms import SE3
from labelformer_core.io import schemas
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.io.fs import is_temp_name, join, read_feather, resolve, write_feather_atomic

logger = logging.getLogger(__name__)


def _check_schema(table: pa.Table, schema: pa.Schema, name: str, optional: pa.Schema | None = None) -> None:
    expected = {f.name: f.type for f in schema}
    allowed = dict(expected)
    if optional is not None:
        allowed.update({f.name: f.type for f in optional})
    missing = [c for c in expected if c not in table.column_names]
    if missing:
        raise AV2FormatError(name, f"missing columns {missing} (expected {list(expected)})")
    extra = [c for c in table.column_names if c not in allowed]
    if extra:
        raise AV2FormatError(name, f"unexpected columns {extra} (expected {list(allowed)})")
    for col in table.column_names:
        actual = table.schema.field(col).type
        if actual != allowed[col]:
            raise AV2FormatError(name, f"column '{col}' has dtype {actual}, expected {allowed[col]}")


def _finite_rows(values: np.ndarray, name: str, what: str) -> None:
    bad = ~np.isfinite(values).all(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise AV2FormatError(name, f"{int(bad.sum())} rows with NaN/inf {what}, first at row {row}")


def _se3_arrays(table: pa.Table, name: str) -> tuple[np.ndarray, np.ndarray]:
    quat = np.stack([table[c].to_numpy() for c in ("qw", "qx", "qy", "qz")], axis=1)
    trans = np.stack([table[c].to_numpy() for c in ("tx_m", "ty_m", "tz_m")], axis=1)
    _finite_rows(np.concatenate([quat, trans], axis=1), name, "pose values")
    norm = np.linalg.norm(quat, axis=1)
    if len(norm) and (np.abs(norm - 1.0) > 1e-3).any():
        row = int(np.flatnonzero(np.abs(norm - 1.0) > 1e-3)[0])
        raise AV2FormatError(name, f"quaternion at row {row} is not unit length (|q| = {norm[row]:.6f})")
    return quat, trans


@dataclass(frozen=True)
class Sweep:
    """One LiDAR sweep in the ego frame at ``timestamp_ns``."""

    timestamp_ns: int
    xyz_m: np.ndarray  # (N, 3) float32
    intensity: np.ndarray  # (N,) uint8
    laser_number: np.ndarray  # (N,) uint8
    offset_ns: np.ndarray  # (N,) int32
    num_dropped_nonfinite: int = 0

    def __len__(self) -> int:
        return len(self.xyz_m)

    def to_table(self) -> pa.Table:
        xyz16 = self.xyz_m.astype(np.float16)
        return pa.table(
            {
                "x": pa.array(xyz16[:, 0], pa.float16()),
                "y": pa.array(xyz16[:, 1], pa.float16()),
                "z": pa.array(xyz16[:, 2], pa.float16()),
                "intensity": pa.array(self.intensity.astype(np.uint8), pa.uint8()),
                "laser_number": pa.array(self.laser_number.astype(np.uint8), pa.uint8()),
                "offset_ns": pa.array(self.offset_ns.astype(np.int32), pa.int32()),
            },
            schema=schemas.LIDAR_SWEEP,
        )


@dataclass(frozen=True)
class EgoPoses:
    """``city_SE3_egovehicle`` at strictly increasing timestamps."""

    timestamp_ns: np.ndarray  # (T,) int64
    quat_wxyz: np.ndarray  # (T, 4)
    translation_m: np.ndarray  # (T, 3)

    def __post_init__(self) -> None:
        if len(self.timestamp_ns) > 1 and (np.diff(self.timestamp_ns) <= 0).any():
            raise ValueError("EgoPoses timestamps must be strictly increasing")
        object.__setattr__(self, "_se3", {})  # index -> SE3, built on first use (poses are read-only)

    def index(self, timestamp_ns: int) -> int | None:
        i = int(np.searchsorted(self.timestamp_ns, timestamp_ns))
        return i if i < len(self.timestamp_ns) and self.timestamp_ns[i] == timestamp_ns else None

    def city_SE3_ego(self, timestamp_ns: int) -> SE3:
        i = self.index(timestamp_ns)
        if i is None:
            raise KeyError(f"no ego pose at timestamp_ns={timestamp_ns}")
        if i not in self._se3:
            pose = SE3.from_quat_translation(self.quat_wxyz[i], self.translation_m[i])
            pose.rotation.setflags(write=False)  # shared by every caller: read-only
            pose.translation.setflags(write=False)
            self._se3[i] = pose
        return self._se3[i]

    def to_table(self) -> pa.Table:
        cols = {"timestamp_ns": pa.array(self.timestamp_ns.astype(np.int64), pa.int64())}
        for k, c in enumerate(("qw", "qx", "qy", "qz")):
            cols[c] = pa.array(self.quat_wxyz[:, k].astype(np.float64))
        for k, c in enumerate(("tx_m", "ty_m", "tz_m")):
            cols[c] = pa.array(self.translation_m[:, k].astype(np.float64))
        return pa.table(cols, schema=schemas.EGO_POSES)


@dataclass(frozen=True)
class Cuboids:
    """Ego-frame cuboids of a log, validated once: the one box container of the data layer.

    ``ego_boxes`` rows are ``(x, y, z, l, w, h, yaw)`` in the ego frame at the row's timestamp.
    ``score`` and ``refiner`` are only present in auto-labels.
    """

    timestamp_ns: np.ndarray  # (N,) int64
    track_uuid: np.ndarray  # (N,) str
    category: np.ndarray  # (N,) str
    ego_boxes: np.ndarray  # (N, 7) float64
    num_interior_pts: np.ndarray  # (N,) int64
    score: np.ndarray | None = None  # (N,) float64
    refiner: np.ndarray | None = None  # (N,) str

    def __post_init__(self) -> None:
        n = len(self.timestamp_ns)
        object.__setattr__(self, "ego_boxes", check_boxes(np.asarray(self.ego_boxes).reshape(-1, 7)))
        for name in ("track_uuid", "category", "ego_boxes", "num_interior_pts"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"Cuboids.{name} has {len(getattr(self, name))} rows, expected {n}")
        if n > 1 and (np.diff(self.timestamp_ns) < 0).any():
            raise ValueError("Cuboids must be sorted by timestamp_ns")

    def __len__(self) -> int:
        return len(self.timestamp_ns)

    def at(self, timestamp_ns: int) -> Cuboids:
        lo, hi = np.searchsorted(self.timestamp_ns, [timestamp_ns, timestamp_ns + 1])
        return self.select(np.arange(lo, hi))

    def select(self, index: np.ndarray) -> Cuboids:
        return Cuboids(
            self.timestamp_ns[index],
            self.track_uuid[index],
            self.category[index],
            self.ego_boxes[index],
            self.num_interior_pts[index],
            None if self.score is None else self.score[index],
            None if self.refiner is None else self.refiner[index],
        )

    def to_table(self) -> pa.Table:
        b = self.ego_boxes
        quat = yaw_to_quat(b[:, 6])
        cols = {
            "timestamp_ns": pa.array(self.timestamp_ns.astype(np.int64), pa.int64()),
            "track_uuid": pa.array(self.track_uuid.astype(str).tolist(), pa.string()),
            "category": pa.array(self.category.astype(str).tolist(), pa.string()),
            "length_m": pa.array(b[:, 3]),
            "width_m": pa.array(b[:, 4]),
            "height_m": pa.array(b[:, 5]),
            "qw": pa.array(quat[:, 0]),
            "qx": pa.array(quat[:, 1]),
            "qy": pa.array(quat[:, 2]),
            "qz": pa.array(quat[:, 3]),
            "tx_m": pa.array(b[:, 0]),
            "ty_m": pa.array(b[:, 1]),
            "tz_m": pa.array(b[:, 2]),
            "num_interior_pts": pa.array(self.num_interior_pts.astype(np.int64), pa.int64()),
        }
        if self.score is not None:
            cols["score"] = pa.array(self.score.astype(np.float64))
        if self.refiner is not None:
            cols["refiner"] = pa.array(self.refiner.astype(str).tolist(), pa.string())
        return pa.table(cols)


@dataclass(frozen=True)
class Calibration:
    """``egovehicle_SE3_sensor`` for each named sensor."""

    sensor_names: tuple[str, ...]
    ego_SE3_sensors: tuple[SE3, ...]

    def ego_SE3_sensor(self, name: str) -> SE3:
        if name not in self.sensor_names:
            raise KeyError(f"no sensor '{name}' in calibration (have {list(self.sensor_names)})")
        return self.ego_SE3_sensors[self.sensor_names.index(name)]

    def to_table(self) -> pa.Table:
        rows = {c: [] for c in schemas.CALIBRATION.names}
        for name, pose in zip(self.sensor_names, self.ego_SE3_sensors):
            q = mat_to_quat(pose.rotation)
            rows["sensor_name"].append(name)
            for k, c in enumerate(("qw", "qx", "qy", "qz")):
                rows[c].append(float(q[k]))
            for k, c in enumerate(("tx_m", "ty_m", "tz_m")):
                rows[c].append(float(pose.translation[k]))
        return pa.table(rows, schema=schemas.CALIBRATION)


@dataclass(frozen=True)
class LogListing:
    """The log folders under a dataset root."""

    logs: list[str]  # sorted ids of the folders that hold ego poses (they open as logs)
    rejected: dict[str, str]  # folders that look like logs but cannot be one: id -> why, naming the path


def discover_logs(root_url: str) -> LogListing:
    """Every visible sub-folder (or symlink to one) that looks like a log (has ego poses,
    ``sensors/lidar/`` or ``annotations.feather``): a log when it has ego poses and a plain name,
    rejected with its reason otherwise. Temporary folders of writes in progress are passed over."""
    fs, root = resolve(root_url)
    if not fs.isdir(root):
        raise AV2FormatError(root_url, "dataset root is not a folder")
    logs, rejected = [], {}
    for entry in fs.ls(root, detail=True):
        path = entry["name"].rstrip("/")
        name = posixpath.basename(path)
        is_dir = entry["type"] == "directory" or (entry.get("islink") and fs.isdir(path))
        if not is_dir or is_temp_name(name):
            continue
        has_poses = fs.exists(join(path, schemas.POSES_FILE))
        if not (
            has_poses
            or fs.isdir(join(path, schemas.LIDAR_DIR))
            or fs.exists(join(path, schemas.ANNOTATIONS_FILE))
        ):
            continue
        url = fs.unstrip_protocol(path)
        if name in schemas.RESERVED_LOG_IDS or name.startswith("."):
            reserved = ", ".join(schemas.RESERVED_LOG_IDS)
            rejected[name] = f"{url}: '{name}' cannot be a log id (reserved: {reserved} and hidden names)"
        elif not has_poses:
            rejected[name] = (
                f"{url}: not a readable log: no {schemas.POSES_FILE} (every log needs its ego poses)"
            )
        else:
            logs.append(name)
    return LogListing(sorted(logs), dict(sorted(rejected.items())))


def list_logs(root_url: str) -> list[str]:
    """Log ids under a dataset root (``discover_logs``); a folder that looks like a log but is not
    one is logged as a warning and left out."""
    listing = discover_logs(root_url)
    for reason in listing.rejected.values():
        logger.warning("skipped %s", reason)
    return listing.logs


class AV2Log:
    """One AV2 sensor log. Poses and the sweep listing are read and validated at open; sweeps,
    annotations and calibration are read on demand."""

    def __init__(self, root_url: str, log_id: str) -> None:
        self.fs, root = resolve(root_url)
        self.log_id = check_log_id(log_id)  # never a path out of the dataset root
        self.path = join(root, log_id)
        self.url = self.fs.unstrip_protocol(self.path)
        if not self.fs.isdir(self.path):
            raise AV2FormatError(self.url, "log folder not found")
        self.poses = self._read_poses()
        self.lidar_timestamps_ns = self._list_sweeps()

    @classmethod
    def open(cls, root_url: str, log_id: str) -> AV2Log:
        return cls(root_url, log_id)

    def _file(self, rel: str) -> str:
        return join(self.path, rel)

    def _read(self, rel: str, schema: pa.Schema, optional: pa.Schema | None = None) -> tuple[pa.Table, str]:
        """Read and schema-check one file of the log; returns the table and the file's display name."""
        path = self._file(rel)
        name = self.fs.unstrip_protocol(path)
        table = read_feather(self.fs, path, name)
        _check_schema(table, schema, name, optional)
        return table, name

    def _read_poses(self) -> EgoPoses:
        table, name = self._read(schemas.POSES_FILE, schemas.EGO_POSES)
        ts = table["timestamp_ns"].to_numpy()
        if len(ts) == 0:
            raise AV2FormatError(name, "no ego poses")
        d = np.diff(ts)
        if (d == 0).any():
            raise AV2FormatError(name, f"duplicate timestamp_ns {int(ts[np.flatnonzero(d == 0)[0]])}")
        if (d < 0).any():
            raise AV2FormatError(name, f"timestamps not sorted at row {int(np.flatnonzero(d < 0)[0]) + 1}")
        quat, trans = _se3_arrays(table, name)
        return EgoPoses(ts.astype(np.int64), quat, trans)

    def _list_sweeps(self) -> np.ndarray:
        lidar = self._file(schemas.LIDAR_DIR)
        if not self.fs.isdir(lidar):
            return np.zeros(0, dtype=np.int64)
        stamps = []
        for p in self.fs.ls(lidar, detail=False):
            base = posixpath.basename(p)
            if not base.endswith(".feather") or base.startswith("."):
                continue
            stem = base[: -len(".feather")]
            if not stem.isdigit():
                raise AV2FormatError(
                    self.fs.unstrip_protocol(p), "sweep file name is not <timestamp_ns>.feather"
                )
            stamps.append(int(stem))
        stamps_arr = np.array(sorted(stamps), dtype=np.int64)
        for ts in stamps_arr:
            if self.poses.index(int(ts)) is None:
                raise AV2FormatError(
                    self.fs.unstrip_protocol(self._sweep_path(int(ts))),
                    f"sweep has no ego pose at timestamp_ns={int(ts)} in {schemas.POSES_FILE}",
                )
        return stamps_arr

    def _sweep_path(self, timestamp_ns: int) -> str:
        return self._file(f"{schemas.LIDAR_DIR}/{timestamp_ns}.feather")

    def sweep(self, timestamp_ns: int) -> Sweep:
        table, name = self._read(f"{schemas.LIDAR_DIR}/{int(timestamp_ns)}.feather", schemas.LIDAR_SWEEP)
        if table.num_rows == 0:
            raise AV2FormatError(name, "empty sweep (0 points)")
        xyz = np.empty((table.num_rows, 3), dtype=np.float32)  # filled column by column: no temporaries
        for k, c in enumerate(("x", "y", "z")):
            xyz[:, k] = table[c].to_numpy()
        keep = np.isfinite(xyz).all(axis=1)
        dropped = int(len(keep) - np.count_nonzero(keep))
        if dropped:
            if dropped == len(keep):
                raise AV2FormatError(name, f"all {dropped} points are NaN/inf")
            logger.warning("%s: dropped %d of %d points with NaN/inf coordinates", name, dropped, len(keep))
        rows = keep if dropped else slice(None)  # a slice is a view: no copies when every point is finite
        return Sweep(
            timestamp_ns=int(timestamp_ns),
            xyz_m=xyz[rows],
            intensity=table["intensity"].to_numpy()[rows],
            laser_number=table["laser_number"].to_numpy()[rows],
            offset_ns=table["offset_ns"].to_numpy()[rows],
            num_dropped_nonfinite=dropped,
        )

    @cached_property
    def has_annotations(self) -> bool:
        return self.fs.exists(self._file(schemas.ANNOTATIONS_FILE))

    def annotations(self) -> Cuboids:
        table, name = self._read(schemas.ANNOTATIONS_FILE, schemas.ANNOTATIONS, schemas.ANNOTATION_EXTRAS)
        ts = table["timestamp_ns"].to_numpy().astype(np.int64)
        d = np.diff(ts)
        if (d < 0).any():
            raise AV2FormatError(
                name, f"rows not sorted by timestamp_ns at row {int(np.flatnonzero(d < 0)[0]) + 1}"
            )
        quat, trans = _se3_arrays(table, name)
        size = np.stack([table[c].to_numpy() for c in ("length_m", "width_m", "height_m")], axis=1)
        _finite_rows(size, name, "sizes")
        if (size <= 0).any():
            raise AV2FormatError(
                name, f"non-positive size at row {int(np.flatnonzero((size <= 0).any(1))[0])}"
            )
        uuids = np.asarray(table["track_uuid"].to_pylist(), dtype=object)
        keys = np.char.add(ts.astype(str), uuids.astype(str))
        uniq, counts = np.unique(keys, return_counts=True)
        if (counts > 1).any():
            raise AV2FormatError(name, f"duplicate (timestamp_ns, track_uuid) row: {uniq[counts > 1][0]}")
        boxes = np.concatenate([trans, size, quat_to_yaw(quat)[:, None]], axis=1)
        has = set(table.column_names)
        return Cuboids(
            timestamp_ns=ts,
            track_uuid=uuids,
            category=np.asarray(table["category"].to_pylist(), dtype=object),
            ego_boxes=boxes,
            num_interior_pts=table["num_interior_pts"].to_numpy().astype(np.int64),
            score=table["score"].to_numpy() if "score" in has else None,
            refiner=np.asarray(table["refiner"].to_pylist(), dtype=object) if "refiner" in has else None,
        )

    @cached_property
    def has_calibration(self) -> bool:
        return self.fs.exists(self._file(schemas.CALIBRATION_FILE))

    def calibration(self) -> Calibration:
        table, name = self._read(schemas.CALIBRATION_FILE, schemas.CALIBRATION)
        quat, trans = _se3_arrays(table, name)
        names = tuple(table["sensor_name"].to_pylist())
        poses = tuple(SE3.from_quat_translation(q, t) for q, t in zip(quat, trans))
        return Calibration(names, poses)


def check_log_id(log_id: str) -> str:
    """A log id is a plain, visible folder name: no separators, no '..', no leading dot."""
    if not log_id or "/" in log_id or "\\" in log_id or log_id.startswith(".") or log_id != log_id.strip():
        raise ValueError(f"invalid log id {log_id!r}: must be a plain folder name (no '/', no leading '.')")
    return log_id


class LogWriter:
    """Writes one AV2 log into ``root_url/folder``, each file atomically (temporary file + rename).
    ``folder`` is a log id, or a hidden temporary folder that the caller commits later."""

    def __init__(self, root_url: str, folder: str) -> None:
        if not folder or "/" in folder or "\\" in folder or folder in (".", ".."):
            raise ValueError(f"invalid log folder {folder!r}: must be a plain folder name")
        self.fs, root = resolve(root_url)
        self.path = join(root, folder)

    def write_sweep(self, sweep: Sweep) -> None:
        write_feather_atomic(
            self.fs, join(self.path, schemas.LIDAR_DIR, f"{sweep.timestamp_ns}.feather"), sweep.to_table()
        )

    def write_poses(self, poses: EgoPoses) -> None:
        write_feather_atomic(self.fs, join(self.path, schemas.POSES_FILE), poses.to_table())

    def write_annotations(self, cuboids: Cuboids) -> None:
        write_feather_atomic(self.fs, join(self.path, schemas.ANNOTATIONS_FILE), cuboids.to_table())

    def write_calibration(self, calibration: Calibration) -> None:
        write_feather_atomic(self.fs, join(self.path, schemas.CALIBRATION_FILE), calibration.to_table())
