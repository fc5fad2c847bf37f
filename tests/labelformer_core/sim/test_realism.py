"""The simulator against the real AV2 sample (benchmarks/realism.py prints the full tables)."""

import numpy as np
import pytest

from labelformer_core.io import AV2Log, list_logs
from labelformer_core.sim.realism import (
    binned_medians,
    compare_log,
    merge,
    rankdata,
    returns_above,
    side_profile,
    spearman_rho,
    vehicle_returns,
)
from labelformer_core.sim.sensor import av2_rig


def test_spearman_by_hand():
    np.testing.assert_array_equal(rankdata(np.array([10, 20, 20, 5])), [2.0, 3.5, 3.5, 1.0])
    assert spearman_rho(np.array([1, 2, 3, 4]), np.array([10, 20, 30, 40])) == 1.0
    assert spearman_rho(np.array([1, 2, 3, 4]), np.array([4, 3, 2, 1])) == -1.0


def test_replayed_vehicle_point_counts_match_real_av2(av2_sample):
    rig = av2_rig()
    parts = [
        compare_log(AV2Log.open(str(av2_sample), log_id), rig, seed=0, frame_step=10)[0]
        for log_id in list_logs(str(av2_sample))
    ]
    counts = merge(parts)
    assert len(counts.sim) > 1000
    assert spearman_rho(counts.sim, counts.real) >= 0.7
    for lo, hi, n, med_sim, med_real in binned_medians(counts):
        ratio = med_sim / max(med_real, 1.0)
        bounds = (0.67, 1.5) if 10 <= lo < 75 else (0.5, 2.0)
        assert bounds[0] <= ratio <= bounds[1], (lo, hi, n, med_sim, med_real)


def test_elevation_bands_and_intensity_by_surface_by_hand():
    from labelformer_core.io.av2 import Sweep
    from labelformer_core.sim.realism import elevation_bands, intensity_by_surface

    # lasers 0 (+7 deg), 4 (+15), 31 (-25), 63 (the down sensor's -25), 9 (0 deg)
    sweep = Sweep(
        0,
        np.zeros((5, 3), np.float32),
        np.zeros(5, np.uint8),
        np.array([0, 4, 31, 63, 9], np.uint8),
        np.zeros(5, np.int32),
    )
    np.testing.assert_array_equal(elevation_bands(sweep), [2, 0, 0, 1, 2])
    # 30 ground points (z = -0.4) at 10 m with intensity 7; 30 points inside a car box at 25 m with 40
    xyz = np.r_[np.tile([10.0, 0.0, -0.4], (30, 1)), np.tile([25.0, 0.0, 0.5], (30, 1))].astype(np.float32)
    inten = np.r_[np.full(30, 7), np.full(30, 40)].astype(np.uint8)
    s = Sweep(0, xyz, inten, np.zeros(60, np.uint8), np.zeros(60, np.int32))
    stats = intensity_by_surface(s, np.array([[25.0, 0.0, 0.75, 4.5, 2.0, 1.5, 0.0]]))
    assert tuple(stats[0, 1]) == (40.0, 40.0) and tuple(stats[1, 0]) == (
        7.0,
        7.0,
    )  # vehicle 20-40, ground 0-20
    assert np.isnan(stats[2]).all() and np.isnan(stats[0, 0]).all()  # nothing else, too few points


def test_vehicle_returns_by_hand():
    """A 4 x 2 x 1.5 m car at (0, 10) turned to yaw = pi/2 (its length along +y), seen from the ego
    origin: its rear end faces the ego. Returns on a plane 0.1 m inside that end, heights 0.3-1.5 m,
    and a few on the top of the body beyond its centre."""
    box = np.array([[0.0, 10.0, 0.75, 4.0, 2.0, 1.5, np.pi / 2]])
    xs, zs = np.meshgrid(np.linspace(-0.9, 0.9, 10), np.linspace(0.3, 1.5, 13))
    end = np.stack([xs.ravel(), np.full(xs.size, 8.1), zs.ravel()], axis=1)  # 130 returns, y = 10 - 2 + 0.1
    top = np.stack([np.linspace(-0.5, 0.5, 20), np.linspace(10.5, 11.5, 20), np.full(20, 0.8)], axis=1)
    rows = vehicle_returns(np.vstack([end, top]), box, np.array([150]))
    assert rows.shape == (1, 6)
    side, gap_end, far, p10, p50, p90 = rows[0]
    assert np.isnan(side)  # the ego sits within the car's width: no side face in view
    assert gap_end == pytest.approx(0.1, abs=1e-9)
    assert far == pytest.approx(20 / 150)
    heights = np.concatenate([zs.ravel(), np.full(20, 0.8)])
    np.testing.assert_allclose([p10, p50, p90], np.percentile(heights[heights > 0.25], [10, 50, 90]))
    # too few returns, too far, or no points: not measured
    assert vehicle_returns(end, box, np.array([99])).shape == (0, 6)
    assert vehicle_returns(end + [0, 30, 0], box + [0, 30, 0, 0, 0, 0, 0], np.array([150])).shape == (0, 6)
    assert vehicle_returns(np.zeros((0, 3)), box, np.array([150])).shape == (0, 6)
    assert vehicle_returns(end, np.zeros((0, 7)), np.zeros(0)).shape == (0, 6)


def test_returns_above_by_hand():
    """A 4 x 2 x 1.5 m car at (0, 10), yaw = pi/2 (its footprint x in [-1, 1], y in [8, 12], roof at
    1.5 m): the column 1.7-5.7 m over the roof holds 6 canopy returns at 3 m; returns higher up,
    beside the footprint or on the roof itself do not count."""
    box = np.array([[0.0, 10.0, 0.75, 4.0, 2.0, 1.5, np.pi / 2]])
    canopy = np.c_[np.linspace(-0.8, 0.8, 6), np.linspace(8.5, 11.5, 6), np.full(6, 3.0)]
    higher = np.c_[np.zeros(3), np.full(3, 10.0), np.full(3, 6.0)]
    beside = np.c_[np.full(4, 1.5), np.full(4, 10.0), np.full(4, 3.0)]
    roof = np.c_[np.zeros(5), np.linspace(9, 11, 5), np.full(5, 1.6)]
    rows = returns_above(np.vstack([canopy, higher, beside, roof]), box, np.array([50]))
    np.testing.assert_allclose(rows, [[10.0, 6.0]])
    assert returns_above(canopy, box, np.array([19])).shape == (0, 2)  # too few of its own returns
    assert returns_above(canopy, box + [0, 30, 0, 0, 0, 0, 0], np.array([50])).shape == (0, 2)  # 40 m: out
    assert returns_above(canopy, np.zeros((0, 7)), np.zeros(0)).shape == (0, 2)


def test_side_profile_by_hand():
    """A 4 x 2 x 1.5 m car at (0, 10), yaw = 0, seen from its side (the sensor at the origin, off its
    y = 9 face): 3 returns 0.1 m inside that face fall in the last (visible) sixth of the width, one
    0.5 m beyond the centre in the second sixth; a return outside the cuboid does not count."""
    box = np.array([[0.0, 10.0, 0.75, 4.0, 2.0, 1.5, 0.0]])
    near = np.c_[np.array([-1.0, 0.0, 1.0]), np.full(3, 9.1), np.full(3, 0.5)]
    far = np.array([[0.0, 10.5, 1.0]])
    outside = np.array([[0.0, 8.5, 0.5]])
    rows = side_profile(np.vstack([near, far, outside]), box, np.array([150]))
    np.testing.assert_allclose(rows, [[0.0, 0.25, 0.0, 0.0, 0.0, 0.75]])
    # the same car turned end-on to the sensor (yaw = pi/2) is not measured; nor too few returns,
    # beyond 15 m, nearer than 3 m, or no boxes
    assert side_profile(near, box + [0, 0, 0, 0, 0, 0, np.pi / 2], np.array([150])).shape == (0, 6)
    assert side_profile(near, box, np.array([99])).shape == (0, 6)
    assert side_profile(near + [0, 10, 0], box + [0, 10, 0, 0, 0, 0, 0], np.array([150])).shape == (0, 6)
    assert side_profile(near, box - [0, 8, 0, 0, 0, 0, 0], np.array([150])).shape == (0, 6)
    assert side_profile(near, np.zeros((0, 7)), np.zeros(0)).shape == (0, 6)
