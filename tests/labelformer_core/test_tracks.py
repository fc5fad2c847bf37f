"""Track rows: trajectory frame, cropped points, association, Arrow round trip."""

import dataclasses

import numpy as np
import pytest
from pyarrow import feather

from labelformer_core.detection.inputs import SweepCache
from labelformer_core.geometry.boxes import BEV_ENLARGE_FACTOR, points_in_bev_box
from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.io import AV2Log
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.sim import simulate_snippet
from labelformer_core.tracking.tracker import Track
from labelformer_core.tracks import (
    _SweepIndex,
    build_track_rows,
    city_ground_truth,
    list_track_logs,
    read_track_rows,
    rows_to_table,
    table_to_rows,
    write_track_rows,
)


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("rows"))
    simulate_snippet(root, "rows", 4, duration_s=0.5)
    return AV2Log.open(root, "rows")


def _gt_track(log, uuid):
    truth = city_ground_truth(log, VEHICLE_CATEGORIES)
    boxes = truth.trajectory(uuid, log.lidar_timestamps_ns)
    m = len(boxes)
    return truth, Track(
        7,
        np.arange(m),
        log.lidar_timestamps_ns.copy(),
        boxes,
        np.linspace(0.5, 0.9, m),
        np.ones(m),
        np.ones(m, bool),
    )


def test_rows_of_a_ground_truth_track(log):
    cub = log.annotations().at(int(log.lidar_timestamps_ns[0]))
    veh = np.isin(cub.category, VEHICLE_CATEGORIES) & (cub.num_interior_pts > 50)
    uuid = str(cub.track_uuid[veh][0])
    truth, trk = _gt_track(log, uuid)
    (row,) = build_track_rows(log, [trk], SweepCache(log), truth)
    m = len(trk)
    assert row.gt_uuid == uuid and row.traj_boxes.shape == (m, 7)
    np.testing.assert_allclose(
        row.traj_boxes[m // 2, [0, 1, 2, 6]], 0.0, atol=1e-9
    )  # middle box at the origin
    np.testing.assert_allclose(
        row.gt_traj_boxes, row.traj_boxes, atol=1e-9
    )  # the track *is* the ground truth
    # back to the city frame through city_SE3_traj
    np.testing.assert_allclose(
        transform_boxes(SE3.from_matrix(row.city_SE3_traj), row.traj_boxes)[:, :3],
        trk.city_boxes[:, :3],
        atol=1e-9,
    )
    for i in range(m):
        pts = row.frame_points(i)
        assert len(pts) >= 50
        assert points_in_bev_box(pts, row.traj_boxes[i, [0, 1, 3, 4, 6]], BEV_ENLARGE_FACTOR).all()
        # t relative to the end of the middle sweep: frame i's points lie within its 100 ms sweep
        t_lo = (i - m // 2) * 0.1 - 0.1 - 0.005
        assert (pts[:, 3] >= t_lo).all() and (pts[:, 3] <= t_lo + 0.115).all()
    back = table_to_rows(rows_to_table([row]))[0]
    np.testing.assert_array_equal(back.points, row.points)
    np.testing.assert_array_equal(back.traj_boxes, row.traj_boxes)


def test_coasted_frames_carry_no_detection_score(log):
    truth, trk = _gt_track(log, str(log.annotations().track_uuid[0]))
    detection_scores = np.linspace(0.5, 0.9, len(trk))
    detection_scores[1] = np.nan  # the tracker coasted there
    (row,) = build_track_rows(log, [dataclasses.replace(trk, detection_scores=detection_scores)], truth=truth)
    np.testing.assert_allclose(row.detection_scores, np.r_[0.5, 0.0, detection_scores[2:]])


def test_false_positive_and_unlabelled_rows(log):
    truth, trk = _gt_track(log, str(log.annotations().track_uuid[0]))
    far = Track(
        1,
        trk.frame_index,
        trk.timestamps_ns,
        trk.city_boxes + [500.0, 0, 0, 0, 0, 0, 0],
        trk.track_scores,
        trk.detection_scores,
        trk.observed,
    )
    (fp,) = build_track_rows(log, [far], SweepCache(log), truth)
    assert fp.gt_uuid == "" and np.isnan(fp.gt_traj_boxes).all() and len(fp.points) == 0
    (unl,) = build_track_rows(log, [trk], SweepCache(log), None)
    assert unl.gt_uuid == "" and np.isnan(unl.gt_traj_boxes).all()


def test_track_row_file_round_trip_and_bad_file(log, tmp_path):
    truth, trk = _gt_track(log, str(log.annotations().track_uuid[0]))
    rows = build_track_rows(log, [trk], truth=truth)
    write_track_rows(str(tmp_path), log.log_id, rows)
    write_track_rows(str(tmp_path), "empty-log", [])
    assert list_track_logs(str(tmp_path)) == sorted([log.log_id, "empty-log"])
    (back,) = read_track_rows(str(tmp_path), log.log_id)
    for name in (
        "timestamps_ns",
        "traj_boxes",
        "city_SE3_traj",
        "scores",
        "detection_scores",
        "points",
        "points_offsets",
        "gt_traj_boxes",
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(rows[0], name))
    assert back.gt_uuid == rows[0].gt_uuid and read_track_rows(str(tmp_path), "empty-log") == []
    path = tmp_path / log.log_id / "track_rows.feather"
    older = feather.read_table(path).drop_columns(["detection_scores"])  # a file of an older version
    feather.write_feather(older, path)
    with pytest.raises(
        AV2FormatError, match=r"missing columns \['detection_scores'\].*labelformer first-stage"
    ):
        read_track_rows(str(tmp_path), log.log_id)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(AV2FormatError, match="track_rows.feather"):
        read_track_rows(str(tmp_path), log.log_id)


def test_track_row_validation(log):
    truth, trk = _gt_track(log, str(log.annotations().track_uuid[0]))
    (row,) = build_track_rows(log, [trk], truth=truth)
    bad_boxes = row.traj_boxes.copy()
    bad_boxes[1, 0] = np.nan
    fields = row.__dict__
    with pytest.raises(ValueError, match="non-finite values in traj_boxes"):
        type(row)(**{**fields, "traj_boxes": bad_boxes})
    with pytest.raises(ValueError, match="not increasing"):
        type(row)(**{**fields, "timestamps_ns": row.timestamps_ns[::-1].copy()})
    with pytest.raises(ValueError, match="points / offsets"):
        type(row)(**{**fields, "points": row.points[:-1]})


def test_sweep_index_finds_what_a_full_scan_finds():
    # points on cell borders (multiples of 2 m), a box straddling them, and points past the clipped
    # border cells (+-254 m): the same indices, ascending, as scanning every point
    rng = np.random.default_rng(0)
    pts = np.zeros((2000, 5), np.float32)
    pts[:, :2] = rng.uniform(-60, 60, (2000, 2)).round(0)  # many exactly on a cell border
    pts[:5, :2] = [[300.0, 0.0], [-1000.0, 3.0], [0.0, 400.0], [255.0, -255.0], [2.0, -2.0]]
    index = _SweepIndex(pts)
    for x, y, r in [
        (0.0, 0.0, 2.0),
        (1.9, -2.1, 0.5),
        (300.0, 0.0, 1.0),
        (-1000.0, 3.0, 0.1),
        (0.0, 400.0, 60.0),
        (254.5, -254.5, 1.0),
        (10.0, 10.0, 0.0),
        (500.0, 500.0, 3.0),
    ]:
        full = np.flatnonzero((np.abs(pts[:, 0] - x) <= r) & (np.abs(pts[:, 1] - y) <= r))
        np.testing.assert_array_equal(index.near(x, y, r), full)
    assert len(_SweepIndex(np.zeros((0, 5), np.float32)).near(0.0, 0.0, 5.0)) == 0
