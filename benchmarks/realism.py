"""Realism of the simulator against real AV2: replay each real log, compare point counts.

    python benchmarks/realism.py [AV2_FOLDER] [--seeds 0 1 2] [--frame-step 1] [--no-world]

Prints, per range bin, the median simulated vs real ``num_interior_pts`` of REGULAR_VEHICLE
boxes and their ratio, Spearman's rho over all boxes, and per real sweep the points per sweep and
the range histogram, sim vs real. ``--no-world`` is the cuboids-only flat-ground baseline.
``--calibrate`` prints the per-laser elevations measured on the real sweeps (the sensor model).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.sim.realism import RANGE_BINS_M, binned_medians, compare_log, merge, spearman_rho
from labelformer_core.sim.sensor import VLP32C_ELEVATION_DEG, av2_rig

DEFAULT = os.environ.get("LABELFORMER_AV2_SAMPLE", str(Path(__file__).resolve().parents[2] / "shared/data/av2_sample"))


def _bin_name(lo: float, hi: float) -> str:
    return f"{lo:.0f}+ m" if np.isinf(hi) else f"{lo:.0f}-{hi:.0f} m"


def calibrate(root: str) -> None:
    rig = av2_rig()
    for log_id in list_logs(root):
        log = AV2Log.open(root, log_id)
        for ts in log.lidar_timestamps_ns:
            sweep = log.sweep(int(ts))
            print(f"{log_id} {int(ts)}: laser, measured elevation in the sensor frame (deg), VLP-32C table")
            for sensor in rig.sensors:
                q = (sweep.xyz_m - sensor.ego_SE3_sensor.translation) @ sensor.ego_SE3_sensor.rotation
                el = np.degrees(np.arctan2(q[:, 2], np.hypot(q[:, 0], q[:, 1])))
                for k in range(32):
                    m = sweep.laser_number == sensor.laser_number_offset + k
                    print(f"  {sensor.name} {sensor.laser_number_offset + k:2d} {np.median(el[m]):8.3f} {VLP32C_ELEVATION_DEG[k]:8.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("root", nargs="?", default=DEFAULT)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--frame-step", type=int, default=1)
    ap.add_argument("--no-world", action="store_true")
    ap.add_argument("--calibrate", action="store_true")
    args = ap.parse_args()
    if not Path(args.root).is_dir():
        print(f"no AV2 logs at {args.root}: pass a folder of AV2 logs", file=sys.stderr)
        return 2
    if args.calibrate:
        calibrate(args.root)
        return 0
    rig = av2_rig()
    for seed in args.seeds:
        counts, sweeps = [], []
        for log_id in list_logs(args.root):
            c, s = compare_log(AV2Log.open(args.root, log_id), rig, seed, args.frame_step, world=not args.no_world)
            counts.append(c)
            sweeps.extend(s)
        allc = merge(counts)
        print(f"\n## seed {seed}{' (no world: cuboids only, flat ground)' if args.no_world else ''}")
        print("\n| range | boxes | median sim | median real | sim/real |\n|---|---|---|---|---|")
        for lo, hi, n, ms, mr in binned_medians(allc):
            ratio = ms / mr if mr > 0 else float("nan")
            print(f"| {_bin_name(lo, hi)} | {n} | {ms:.1f} | {mr:.1f} | {ratio:.2f} |")
        print(f"\nSpearman rho over {len(allc.sim)} boxes: {spearman_rho(allc.sim, allc.real):.3f}")
        header = " | ".join(_bin_name(lo, hi) for lo, hi in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:]))
        print(f"\n| sweep | points sim / real | {header} |\n|---|---|" + "---|" * (len(RANGE_BINS_M) - 1))
        for s in sweeps:
            ratios = " | ".join(f"{a}/{b} ({a / max(b, 1):.2f})" for a, b in zip(s.sim_hist, s.real_hist))
            total = f"{s.sim_hist.sum()}/{s.real_hist.sum()} ({s.sim_hist.sum() / s.real_hist.sum():.2f})"
            print(f"| {s.log_id[:8]} {s.timestamp_ns} | {total} | {ratios} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
