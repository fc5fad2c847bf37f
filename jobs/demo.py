"""``labelformer demo [out=DIR num_snippets=N ...]``: simulate a small labelled set on local Ray,
summarise it, and print the simulator's realism table against the real AV2 sample (when present).

Later issues extend this to the full auto-labelling job (simulate -> autolabel -> evaluate).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from jobs._entry import parse_job_args
from labelformer_core.io import AV2Log, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.sim.realism import realism_report
from labelformer_core.sim.sensor import av2_rig
from workflows.ray_env import RayConfig
from workflows.simulate import SimulateConfig, run_simulate

_SAMPLE = os.environ.get(
    "LABELFORMER_AV2_SAMPLE", str(Path(__file__).resolve().parents[2] / "shared/data/av2_sample")
)


@dataclass(frozen=True)
class DemoConfig:
    """Simulate a few snippets and print the realism table."""

    out: str = "demo_out"
    num_snippets: int = 4
    duration_s: float = 5.0
    seed: int = 0
    realism_from: str = _SAMPLE  # folder of real AV2 logs; skipped with a note when absent
    realism_frame_step: int = 3
    ray: RayConfig = field(default_factory=RayConfig)


def _summary(root: str) -> str:
    lines = [
        "| log | sweeps | points/sweep | vehicles | median vehicle pts 0-30 m | 30-75 m |",
        "|---|---|---|---|---|---|",
    ]
    for log_id in list_logs(root):
        log = AV2Log.open(root, log_id)
        cub = log.annotations()
        veh = np.isin(cub.category, VEHICLE_CATEGORIES)
        rng = np.hypot(cub.ego_boxes[:, 0], cub.ego_boxes[:, 1])
        pts = [
            len(log.sweep(int(t)))
            for t in log.lidar_timestamps_ns[:: max(1, len(log.lidar_timestamps_ns) // 5)]
        ]
        near, mid = (
            cub.num_interior_pts[veh & (rng < 30)],
            cub.num_interior_pts[veh & (rng >= 30) & (rng < 75)],
        )
        lines.append(
            f"| {log_id} | {len(log.lidar_timestamps_ns)} | {int(np.mean(pts))} | {len(np.unique(cub.track_uuid[veh]))} | "
            f"{np.median(near) if len(near) else float('nan'):.0f} | {np.median(mid) if len(mid) else float('nan'):.0f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("demo", DemoConfig, argv)
    out = Path(cfg.out)
    sim_dir = str(out / "sim")
    for preset in ("urban", "highway"):
        run_simulate(
            SimulateConfig(
                out=sim_dir,
                preset=preset,
                num_snippets=cfg.num_snippets // 2 or 1,
                seed=cfg.seed,
                duration_s=cfg.duration_s,
                ray=cfg.ray,
            )
        )
    report = ["## Simulated snippets", "", _summary(sim_dir)]
    if Path(cfg.realism_from).is_dir():
        report += [
            "## Realism: AV2 replay vs the real sample",
            "",
            realism_report(cfg.realism_from, av2_rig(), cfg.seed, cfg.realism_frame_step),
        ]
    else:
        report += [f"(no real AV2 logs at {cfg.realism_from}: set realism_from= to print the realism table)"]
    text = "\n".join(report)
    (out / "report.md").write_text(text)
    sys.stdout.write(text + f"\nwritten: {sim_dir} and {out / 'report.md'}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
