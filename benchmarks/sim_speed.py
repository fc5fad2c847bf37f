"""Simulator speed: ray casting one sweep per sensor, and a whole 15 s snippet.

    python benchmarks/sim_speed.py [--frames 20]

Prints the median time of one 32-beam VLP-32C sweep (one AV2 sensor: 57,600 rays) and of one
128-beam sweep, measured on an urban and a highway scene (the ray caster after JIT warm-up), and
the full render of an AV2 two-sensor sweep including noise and attributes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.sim import raycast as rc
from labelformer_core.sim.ground import EgoGround, fit_ground
from labelformer_core.sim.scenes import make_scenario
from labelformer_core.sim.sensor import av2_rig, highway128_rig
from labelformer_core.sim.simulate import RigRays, actor_parts, render_sweep, world_parts


def _cast_times(scenario, rig, frames):
    rays = RigRays.of(rig)
    per_sensor, full = [], []
    for f in range(frames):
        ts = int(scenario.timestamps_ns[f])
        ego_SE3_city = scenario.poses.city_SE3_ego(ts).inverse()
        present = np.flatnonzero(scenario.actors.present[f])
        boxes = transform_boxes(ego_SE3_city, scenario.actors.city_boxes[f, present])
        ground = EgoGround(fit_ground(boxes))
        prims = np.ascontiguousarray(
            np.vstack(
                [
                    world_parts(scenario, ego_SE3_city, ground, 250.0),
                    actor_parts(boxes, scenario.actors.category[present], np.zeros((len(boxes), 2))),
                ]
            )
        )
        sensor = rig.sensors[0]
        origin, ego_v = sensor.ego_SE3_sensor.translation.copy(), np.zeros(3)
        t0 = time.perf_counter()
        start, items = rc.build_bins(prims, origin, ego_v, 0.1, rc.N_BINS)
        rc.cast_rays(
            origin,
            rays.dirs[0],
            rays.offsets_ns[0] * 1e-9,
            ego_v,
            prims,
            start,
            items,
            ground.plane,
            ground.residual_m,
            ground.grid,
            sensor.max_range_m,
            np.uint64(f),
        )
        per_sensor.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        render_sweep(scenario, f, rig, rays)
        full.append(time.perf_counter() - t0)
    return np.median(per_sensor[1:]), np.median(full[1:]), len(rays.dirs[0])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    for preset, rig in (("urban", av2_rig()), ("highway", highway128_rig())):
        sc = make_scenario(preset, 0, args.frames / 10)
        cast, full, n_rays = _cast_times(sc, rig, args.frames)
        print(
            f"{preset:8s} {rig.name:10s}: ray cast one sensor ({n_rays:,} rays) {cast * 1e3:6.1f} ms; "
            f"full sweep, all sensors + noise {full * 1e3:6.1f} ms"
        )


if __name__ == "__main__":
    main()
