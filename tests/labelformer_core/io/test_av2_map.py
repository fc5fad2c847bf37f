"""The AV2 map reader: the raster transform by hand, a synthetic map, the real sample maps."""

import json

import numpy as np
import pytest

from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.av2_map import read_log_map
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.sim import simulate_snippet


def _write_map(log_dir, heights, square=((0, 0), (20, 0), (20, 10), (0, 10)), sim2=None):
    m = log_dir / "map"
    m.mkdir()
    area = [{"x": float(x), "y": float(y), "z": 0.0} for x, y in square]
    (m / "log_map_archive_x____TST_city_1.json").write_text(
        json.dumps({"drivable_areas": {"7": {"id": 7, "area_boundary": area}}, "lane_segments": {}})
    )
    np.save(m / "x_ground_height_surface____TST.npy", heights.astype(np.float16))
    (m / "x___img_Sim2_city.json").write_text(
        json.dumps(sim2 or {"R": [1, 0, 0, 1], "t": [-100.0, -50.0], "s": 2.0})
    )


def test_a_synthetic_map_by_hand(tmp_path):
    simulate_snippet(str(tmp_path), "tiny", 1, duration_s=0.1)
    heights = np.full((40, 60), np.nan)
    heights[10, 20] = 3.5  # image (x=20, y=10) = 2 * (city - (100, 50)) -> city (110, 55)
    _write_map(tmp_path / "tiny", heights)
    m = read_log_map(AV2Log.open(str(tmp_path), "tiny"))
    h = m.ground_height_at(np.array([[110.0, 55.0], [110.2, 55.1], [0.0, 0.0], [111.0, 55.0]]))
    assert h[0] == h[1] == 3.5 and np.isnan(h[2]) and np.isnan(h[3])
    np.testing.assert_array_equal(
        m.in_drivable(np.array([[5.0, 5.0], [25.0, 5.0], [-1.0, 5.0]])), [True, False, False]
    )


def test_no_map_folder_is_none_and_bad_json_names_the_file(tmp_path):
    simulate_snippet(str(tmp_path), "tiny", 1, duration_s=0.1)
    log = AV2Log.open(str(tmp_path), "tiny")
    assert read_log_map(log) is None
    _write_map(tmp_path / "tiny", np.zeros((4, 4)))
    (tmp_path / "tiny/map/x___img_Sim2_city.json").write_text("{not json")
    with pytest.raises(AV2FormatError, match="x___img_Sim2_city.json.*not valid JSON"):
        read_log_map(log)


def test_the_sample_maps_put_the_ego_on_the_road_above_the_ground(av2_sample):
    for log_id in list_logs(str(av2_sample)):
        log = AV2Log.open(str(av2_sample), log_id)
        m = read_log_map(log)
        xyz = log.poses.translation_m
        gap = xyz[:, 2] - m.ground_height_at(xyz[:, :2])
        assert np.isfinite(gap).all() and 0.2 < np.median(gap) < 0.45  # the ego origin sits ~0.3 m up
        assert m.in_drivable(xyz[:, :2]).mean() > 0.99
