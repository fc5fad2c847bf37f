"""Reader/writer round trips and one test per bad input, each raising AV2FormatError naming the file."""

import logging
import uuid

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pytest

from labelformer_core.geometry.transforms import SE3
from labelformer_core.io import (
    AV2FormatError,
    AV2Log,
    Calibration,
    Cuboids,
    EgoPoses,
    LogWriter,
    Sweep,
    list_logs,
)
from labelformer_core.io.av2 import check_log_id
from labelformer_core.io.fs import resolve


def _sweep(ts, n=100, seed=0):
    rng = np.random.default_rng(seed)
    return Sweep(
        ts,
        rng.uniform(-50, 50, (n, 3)).astype(np.float32),
        rng.integers(0, 255, n).astype(np.uint8),
        rng.integers(0, 64, n).astype(np.uint8),
        np.sort(rng.integers(0, 10**8, n)).astype(np.int32),
    )


def _write_log(root, log_id="log-a", stamps=(100, 200, 300)):
    w = LogWriter(root, log_id)
    stamps = np.array(stamps, dtype=np.int64)
    w.write_poses(
        EgoPoses(
            stamps,
            np.tile([1.0, 0, 0, 0], (len(stamps), 1)),
            np.c_[stamps * 1e-3, np.zeros((len(stamps), 2))],
        )
    )
    for i, ts in enumerate(stamps):
        w.write_sweep(_sweep(int(ts), seed=i))
    boxes = np.array([[5.0, 1.0, 0.5, 4.0, 2.0, 1.5, 0.3], [10.0, -2.0, 0.6, 4.5, 1.9, 1.6, -1.0]])
    w.write_annotations(
        Cuboids(
            np.repeat(stamps, 2),
            np.array(["u1", "u2"] * len(stamps), dtype=object),
            np.array(["REGULAR_VEHICLE", "BUS"] * len(stamps), dtype=object),
            np.tile(boxes, (len(stamps), 1)),
            np.arange(2 * len(stamps)),
        )
    )
    w.write_calibration(Calibration(("up_lidar",), (SE3.from_yaw_translation(0.1, [1.0, 0.0, 1.6]),)))
    return log_id


@pytest.fixture(params=["local", "file", "memory"])
def root(request, tmp_path):
    if request.param == "local":
        return str(tmp_path)
    if request.param == "file":
        return f"file://{tmp_path}"
    return f"memory://test-{uuid.uuid4().hex}"


def test_roundtrip_every_file(root):
    log_id = _write_log(root)
    assert list_logs(root) == [log_id]
    log = AV2Log.open(root, log_id)
    np.testing.assert_array_equal(log.lidar_timestamps_ns, [100, 200, 300])
    s = log.sweep(200)
    ref = _sweep(200, seed=1)
    np.testing.assert_array_equal(s.xyz_m, ref.xyz_m.astype(np.float16).astype(np.float32))
    np.testing.assert_array_equal(s.offset_ns, ref.offset_ns)
    c = log.annotations()
    assert len(c) == 6 and len(c.at(300)) == 2
    np.testing.assert_allclose(c.at(300).ego_boxes[:, 6], [0.3, -1.0], atol=1e-12)
    assert log.poses.city_SE3_ego(200).translation[0] == pytest.approx(0.2)
    cal = log.calibration().ego_SE3_sensor("up_lidar")
    assert cal.yaw_rad == pytest.approx(0.1)
    with pytest.raises(KeyError):
        log.poses.city_SE3_ego(150)


def test_unsafe_log_ids_are_rejected(tmp_path):
    for bad in ["..", "../x", "/abs", "a/b", ""]:
        with pytest.raises(ValueError):
            LogWriter(str(tmp_path), bad)
    for bad in ["..", "../x", "/abs", "a/b", "", ".hidden", " padded"]:
        with pytest.raises(ValueError):
            check_log_id(bad)
    assert check_log_id("log-0001") == "log-0001"
    _write_log(str(tmp_path / "inner"), "log-0001")
    for bad in ["..", "../inner/log-0001", str(tmp_path / "inner" / "log-0001")]:  # never out of the root
        with pytest.raises(ValueError, match="invalid log id"):
            AV2Log.open(str(tmp_path / "inner"), bad)
    _write_log(str(tmp_path), ".tmp-log")  # a hidden (uncommitted) folder is not a log
    assert list_logs(str(tmp_path)) == []


def _overwrite(root, rel, table):
    fs, base = resolve(root)
    with fs.open(f"{base}/log-a/{rel}", "wb") as f:
        feather.write_feather(table, f, compression="uncompressed")


def _sweep_table(**changes):
    t = _sweep(200).to_table()
    for k, v in changes.items():
        t = t.set_column(t.schema.get_field_index(k), k, v) if k in t.column_names else t.append_column(k, v)
    return t


def test_zero_byte_feather(tmp_path):
    _write_log(str(tmp_path))
    (tmp_path / "log-a/sensors/lidar/200.feather").write_bytes(b"")
    with pytest.raises(AV2FormatError, match=r"200\.feather: empty file \(0 bytes\)"):
        AV2Log.open(str(tmp_path), "log-a").sweep(200)


def test_truncated_feather(tmp_path):
    _write_log(str(tmp_path))
    p = tmp_path / "log-a/annotations.feather"
    p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])
    with pytest.raises(AV2FormatError, match=r"annotations\.feather: not a readable Feather file"):
        AV2Log.open(str(tmp_path), "log-a").annotations()


def test_missing_column(tmp_path):
    _write_log(str(tmp_path))
    _overwrite(str(tmp_path), "sensors/lidar/200.feather", _sweep(200).to_table().drop(["offset_ns"]))
    with pytest.raises(AV2FormatError, match=r"200\.feather: missing columns \['offset_ns'\]"):
        AV2Log.open(str(tmp_path), "log-a").sweep(200)


def test_extra_column(tmp_path):
    _write_log(str(tmp_path))
    _overwrite(
        str(tmp_path), "sensors/lidar/200.feather", _sweep_table(ring=pa.array(np.zeros(100, np.uint8)))
    )
    with pytest.raises(AV2FormatError, match=r"unexpected columns \['ring'\]"):
        AV2Log.open(str(tmp_path), "log-a").sweep(200)


def test_wrong_dtype(tmp_path):
    _write_log(str(tmp_path))
    _overwrite(
        str(tmp_path), "sensors/lidar/200.feather", _sweep_table(x=pa.array(np.zeros(100, np.float32)))
    )
    with pytest.raises(AV2FormatError, match=r"column 'x' has dtype float, expected halffloat"):
        AV2Log.open(str(tmp_path), "log-a").sweep(200)


def test_nan_points_are_dropped_and_counted(tmp_path, caplog):
    _write_log(str(tmp_path))
    x = _sweep(200).xyz_m[:, 0].astype(np.float16)
    x[[3, 7]] = np.nan
    x[9] = np.inf
    _overwrite(str(tmp_path), "sensors/lidar/200.feather", _sweep_table(x=pa.array(x, pa.float16())))
    with caplog.at_level(logging.WARNING):
        s = AV2Log.open(str(tmp_path), "log-a").sweep(200)
    assert len(s) == 97 and s.num_dropped_nonfinite == 3
    assert "dropped 3 of 100 points" in caplog.text


def test_all_nan_sweep_raises(tmp_path):
    _write_log(str(tmp_path))
    x = np.full(100, np.nan, np.float16)
    _overwrite(str(tmp_path), "sensors/lidar/200.feather", _sweep_table(x=pa.array(x, pa.float16())))
    with pytest.raises(AV2FormatError, match="all 100 points are NaN/inf"):
        AV2Log.open(str(tmp_path), "log-a").sweep(200)


def test_nan_annotation_raises(tmp_path):
    _write_log(str(tmp_path))
    t = AV2Log.open(str(tmp_path), "log-a").annotations().to_table()
    tx = t["tx_m"].to_numpy().copy()
    tx[4] = np.nan
    _overwrite(
        str(tmp_path),
        "annotations.feather",
        t.set_column(t.schema.get_field_index("tx_m"), "tx_m", pa.array(tx)),
    )
    with pytest.raises(
        AV2FormatError, match=r"annotations\.feather: 1 rows with NaN/inf pose values, first at row 4"
    ):
        AV2Log.open(str(tmp_path), "log-a").annotations()


def test_empty_sweep(tmp_path):
    _write_log(str(tmp_path))
    _overwrite(str(tmp_path), "sensors/lidar/200.feather", _sweep(200).to_table().slice(0, 0))
    with pytest.raises(AV2FormatError, match=r"200\.feather: empty sweep"):
        AV2Log.open(str(tmp_path), "log-a").sweep(200)


def test_sweep_without_pose(tmp_path):
    _write_log(str(tmp_path))
    LogWriter(str(tmp_path), "log-a").write_sweep(_sweep(250))
    with pytest.raises(AV2FormatError, match=r"250\.feather: sweep has no ego pose at timestamp_ns=250"):
        AV2Log.open(str(tmp_path), "log-a")


def test_unsorted_pose_timestamps(tmp_path):
    _write_log(str(tmp_path))
    poses = EgoPoses(np.array([100, 200, 300]), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 3))).to_table()
    _overwrite(str(tmp_path), "city_SE3_egovehicle.feather", poses.take([0, 2, 1]))
    with pytest.raises(AV2FormatError, match=r"city_SE3_egovehicle\.feather: timestamps not sorted at row 2"):
        AV2Log.open(str(tmp_path), "log-a")


def test_duplicate_pose_timestamps(tmp_path):
    _write_log(str(tmp_path))
    poses = EgoPoses(np.array([100, 200, 300]), np.tile([1.0, 0, 0, 0], (3, 1)), np.zeros((3, 3))).to_table()
    _overwrite(str(tmp_path), "city_SE3_egovehicle.feather", poses.take([0, 1, 1, 2]))
    with pytest.raises(AV2FormatError, match="duplicate timestamp_ns 200"):
        AV2Log.open(str(tmp_path), "log-a")


def test_unsorted_annotations(tmp_path):
    _write_log(str(tmp_path))
    t = AV2Log.open(str(tmp_path), "log-a").annotations().to_table()
    _overwrite(str(tmp_path), "annotations.feather", t.take([2, 3, 0, 1, 4, 5]))
    with pytest.raises(AV2FormatError, match="rows not sorted by timestamp_ns at row 2"):
        AV2Log.open(str(tmp_path), "log-a").annotations()


def test_duplicate_annotation_rows(tmp_path):
    _write_log(str(tmp_path))
    t = AV2Log.open(str(tmp_path), "log-a").annotations().to_table()
    _overwrite(str(tmp_path), "annotations.feather", t.take([0, 0, 1, 2, 3, 4, 5]))
    with pytest.raises(AV2FormatError, match="duplicate"):
        AV2Log.open(str(tmp_path), "log-a").annotations()


def test_missing_log_and_bad_sweep_name(tmp_path):
    with pytest.raises(AV2FormatError, match="log folder not found"):
        AV2Log.open(str(tmp_path), "nope")
    _write_log(str(tmp_path))
    (tmp_path / "log-a/sensors/lidar/abc.feather").write_bytes(b"x")
    with pytest.raises(AV2FormatError, match="not <timestamp_ns>.feather"):
        AV2Log.open(str(tmp_path), "log-a")


def test_reads_real_av2_sample(av2_sample):
    logs = list_logs(str(av2_sample))
    assert len(logs) == 2
    for log_id in logs:
        log = AV2Log.open(str(av2_sample), log_id)
        cub = log.annotations()
        assert len(np.unique(cub.timestamp_ns)) == 156
        for ts in log.lidar_timestamps_ns:
            assert 99_000 < len(log.sweep(int(ts))) < 101_000
