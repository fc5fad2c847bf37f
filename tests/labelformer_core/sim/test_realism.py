"""The simulator against the real AV2 sample (benchmarks/realism.py prints the full tables)."""

import numpy as np

from labelformer_core.io import AV2Log, list_logs
from labelformer_core.sim.realism import binned_medians, compare_log, merge, rankdata, spearman_rho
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
