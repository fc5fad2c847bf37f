"""The AV2 map reader: the raster transform by hand, a synthetic map, its region of interest, the
copy a replay keeps, the real sample maps."""

import dataclasses

import numpy as np
import pytest

from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.av2_map import RegionOfInterest, copy_log_map, map_files, read_log_map
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.sim import simulate_snippet
from tests.av2_maps import write_map


def test_a_synthetic_map_by_hand(tmp_path):
    simulate_snippet(str(tmp_path), "tiny", 1, duration_s=0.1)
    heights = np.full((40, 60), np.nan)
    heights[10, 20] = 3.5  # image (x=20, y=10) = 2 * (city - (100, 50)) -> city (110, 55)
    write_map(tmp_path / "tiny", heights)
    m = read_log_map(AV2Log.open(str(tmp_path), "tiny"))
    h = m.ground_height_at(np.array([[110.0, 55.0], [110.2, 55.1], [0.0, 0.0], [111.0, 55.0]]))
    assert h[0] == h[1] == 3.5 and np.isnan(h[2]) and np.isnan(h[3])
    np.testing.assert_array_equal(
        m.in_drivable(np.array([[5.0, 5.0], [25.0, 5.0], [-1.0, 5.0]])), [True, False, False]
    )


def test_region_of_interest_by_hand(tmp_path):
    """The drivable square (0..20, 0..10) dilated by 5 m; the raster covers city -10..90 in x and y
    (image = city + (10, 10), 100 x 100 cells): AV2's region drops what lies off it, ``keep_unmapped``
    keeps it (the map cannot say)."""
    simulate_snippet(str(tmp_path), "tiny", 1, duration_s=0.1)
    write_map(tmp_path / "tiny", np.zeros((100, 100)), sim2={"R": [1, 0, 0, 1], "t": [10.0, 10.0], "s": 1.0})
    m = read_log_map(AV2Log.open(str(tmp_path), "tiny"))
    xy = np.array(
        [[10.0, 5.0], [24.0, 5.0], [26.0, 5.0], [10.0, -4.5], [10.0, -5.5], [60.0, 30.0], [200.0, 0.0]]
    )
    #         on it, 4 m off, 6 m off, 4.5 m, 5.5 m, mapped land, off the map
    np.testing.assert_array_equal(RegionOfInterest.of(m, 5.0).contains(xy), [1, 1, 0, 1, 0, 0, 0])
    roi = RegionOfInterest.of(m, 5.0, keep_unmapped=True)
    np.testing.assert_array_equal(roi.contains(xy), [1, 1, 0, 1, 0, 0, 1])
    unmapped = RegionOfInterest(
        roi.area, dataclasses.replace(m, ground_height_m=np.full((1, 1), np.nan)), 5.0, True
    )
    assert unmapped.contains(xy).all()
    assert RegionOfInterest.of(m, 1.0).contains(np.array([[24.0, 5.0]])).tolist() == [False]
    with pytest.raises(ValueError, match="dilation_m must be > 0"):
        RegionOfInterest.of(m, 0.0)


def test_copy_log_map_keeps_the_three_files(tmp_path):
    simulate_snippet(str(tmp_path / "src"), "tiny", 1, duration_s=0.1)
    log = AV2Log.open(str(tmp_path / "src"), "tiny")
    assert copy_log_map(log, str(tmp_path / "dst"), "copy") == 0 and not (tmp_path / "dst").exists()
    write_map(tmp_path / "src/tiny", np.zeros((4, 4)))
    assert copy_log_map(log, str(tmp_path / "dst"), "copy") == 3
    for path in map_files(log):
        name = path.rsplit("/", 1)[-1]
        assert (tmp_path / "dst/copy/map" / name).read_bytes() == (
            tmp_path / "src/tiny/map" / name
        ).read_bytes()


def test_no_map_folder_is_none_and_bad_json_names_the_file(tmp_path):
    simulate_snippet(str(tmp_path), "tiny", 1, duration_s=0.1)
    log = AV2Log.open(str(tmp_path), "tiny")
    assert read_log_map(log) is None
    write_map(tmp_path / "tiny", np.zeros((4, 4)))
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
