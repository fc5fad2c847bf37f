"""The Arrow schemas of the AV2 sensor-log layout, in one place.

<root>/<log_id>/sensors/lidar/<timestamp_ns>.feather   LIDAR_SWEEP
<root>/<log_id>/city_SE3_egovehicle.feather            EGO_POSES
<root>/<log_id>/annotations.feather                    ANNOTATIONS (+ optional ANNOTATION_EXTRAS)
<root>/<log_id>/calibration/egovehicle_SE3_sensor.feather  CALIBRATION

An auto-labelled dataset (``labelformer autolabel``'s output, ``labelled_dataset.py``) adds:
<root>/manifest.parquet                                MANIFEST (one row per input log)
<root>/_SUCCESS                                        empty: the run that wrote the manifest ended
<root>/_LEASE                                          while a run writes the folder (``lease.py``)
<root>/<log_id>/autolabel_commit.json                  the commit record of the log's labels

``labelformer first-stage track_rows=true`` adds per log:
<root>/<log_id>/track_rows.feather                     TRACK_ROW_SCHEMA (fields: ``tracks.py``)
"""

from __future__ import annotations

import pyarrow as pa

LIDAR_DIR = "sensors/lidar"
POSES_FILE = "city_SE3_egovehicle.feather"
ANNOTATIONS_FILE = "annotations.feather"
CALIBRATION_FILE = "calibration/egovehicle_SE3_sensor.feather"

MANIFEST_FILE = "manifest.parquet"
SUCCESS_FILE = "_SUCCESS"
LEASE_FILE = "_LEASE"
COMMIT_RECORD_FILE = "autolabel_commit.json"
TRACK_ROWS_FILE = "track_rows.feather"
RESERVED_LOG_IDS = (MANIFEST_FILE, SUCCESS_FILE, LEASE_FILE)  # and every hidden name

LIDAR_SWEEP = pa.schema(
    [
        ("x", pa.float16()),
        ("y", pa.float16()),
        ("z", pa.float16()),
        ("intensity", pa.uint8()),
        ("laser_number", pa.uint8()),
        ("offset_ns", pa.int32()),
    ]
)

_SE3_COLUMNS = [
    ("qw", pa.float64()),
    ("qx", pa.float64()),
    ("qy", pa.float64()),
    ("qz", pa.float64()),
    ("tx_m", pa.float64()),
    ("ty_m", pa.float64()),
    ("tz_m", pa.float64()),
]

EGO_POSES = pa.schema([("timestamp_ns", pa.int64()), *_SE3_COLUMNS])

ANNOTATIONS = pa.schema(
    [
        ("timestamp_ns", pa.int64()),
        ("track_uuid", pa.string()),
        ("category", pa.string()),
        ("length_m", pa.float64()),
        ("width_m", pa.float64()),
        ("height_m", pa.float64()),
        *_SE3_COLUMNS,
        ("num_interior_pts", pa.int64()),
    ]
)
# Columns an auto-labelled annotations file may add (written by the labelling job).
ANNOTATION_EXTRAS = pa.schema([("score", pa.float64()), ("refiner", pa.string())])

CALIBRATION = pa.schema([("sensor_name", pa.string()), *_SE3_COLUMNS])

# AV2 vehicle categories; the detector and refiners label these as "VEHICLE" (DESIGN.md, Classes).
VEHICLE_CATEGORIES = (
    "REGULAR_VEHICLE",
    "LARGE_VEHICLE",
    "BUS",
    "BOX_TRUCK",
    "TRUCK",
    "TRUCK_CAB",
    "VEHICULAR_TRAILER",
    "SCHOOL_BUS",
    "ARTICULATED_BUS",
    "MESSAGE_BOARD_TRAILER",
    "RAILED_VEHICLE",
)
AUTO_LABEL_CATEGORY = "VEHICLE"  # the category of every auto-label box: a vehicle of any of the above

MANIFEST = pa.schema(
    [
        ("log_id", pa.string()),
        ("status", pa.string()),  # ok | failed
        ("error", pa.string()),
        ("n_tracks", pa.int64()),
        ("n_boxes", pa.int64()),
        ("input_fingerprint", pa.string()),
        ("config_hash", pa.string()),
        ("code_version", pa.string()),
        ("seconds_detect", pa.float64()),
        ("seconds_refine", pa.float64()),
        ("seconds_write", pa.float64()),
    ]
)

# one record per tracked object, its arrays flattened row-major (shapes: ``tracks.py``)
TRACK_ROW_SCHEMA = pa.schema(
    [
        ("log_id", pa.string()),
        ("track_id", pa.int64()),
        ("timestamps_ns", pa.list_(pa.int64())),
        ("traj_boxes", pa.list_(pa.float64())),
        ("city_SE3_traj", pa.list_(pa.float64())),
        ("scores", pa.list_(pa.float64())),
        ("detection_scores", pa.list_(pa.float64())),
        ("points", pa.list_(pa.float32())),
        ("points_offsets", pa.list_(pa.int64())),
        ("gt_uuid", pa.string()),
        ("gt_traj_boxes", pa.list_(pa.float64())),
    ]
)
