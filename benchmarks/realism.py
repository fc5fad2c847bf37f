"""Realism of the simulator against real AV2: replay each real log, compare point counts.

    python benchmarks/realism.py [AV2_FOLDER] [--seeds 0 1 2] [--frame-step 1] [--no-world] [--calibrate]

Prints, per range bin, the median simulated vs real ``num_interior_pts`` of REGULAR_VEHICLE
boxes and their ratio, Spearman's rho over all boxes, and per real sweep the points per sweep and
the range histogram, sim vs real. ``--no-world`` is the cuboids-only flat-ground baseline;
``--calibrate`` prints the per-laser elevations measured on the real sweeps (the sensor model).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.sim.realism import realism_report
from labelformer_core.sim.sensor import VLP32C_ELEVATION_DEG, av2_rig

DEFAULT = os.environ.get(
    "LABELFORMER_AV2_SAMPLE", str(Path(__file__).resolve().parents[2] / "shared/data/av2_sample")
)


def calibrate(root: str) -> None:
    rig = av2_rig()
    for log_id in list_logs(root):
        log = AV2Log.open(root, log_id)
        for ts in log.lidar_timestamps_ns:
            sweep = log.sweep(int(ts))
            print(
                f"{log_id} {int(ts)}: laser, median elevation of its returns in the sensor frame (deg), VLP-32C table"
            )
            for sensor in rig.sensors:
                q = (sweep.xyz_m - sensor.ego_SE3_sensor.translation) @ sensor.ego_SE3_sensor.rotation
                el = np.degrees(np.arctan2(q[:, 2], np.hypot(q[:, 0], q[:, 1])))
                for k in range(32):
                    m = sweep.laser_number == sensor.laser_number_offset + k
                    print(
                        f"  {sensor.name:10s} {sensor.laser_number_offset + k:2d} {np.median(el[m]):8.3f} {VLP32C_ELEVATION_DEG[k]:8.3f}"
                    )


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
    for seed in args.seeds:
        print(realism_report(args.root, av2_rig(), seed, args.frame_step, world=not args.no_world))
    return 0


if __name__ == "__main__":
    sys.exit(main())
