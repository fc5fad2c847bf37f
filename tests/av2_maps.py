"""A hand-made AV2 map folder for tests: one drivable polygon, a ground-height raster, its Sim2."""

import json

import numpy as np


def write_map(log_dir, heights, square=((0, 0), (20, 0), (20, 10), (0, 10)), sim2=None) -> None:
    """``<log_dir>/map/`` in the AV2 layout: the drivable area ``square`` (city xy), ``heights`` as the
    raster, ``sim2`` the city -> image transform (default: image = 2 * (city - (100, 50)))."""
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
