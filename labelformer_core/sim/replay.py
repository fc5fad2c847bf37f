"""AV2 replay: a real log's ground-truth trajectories and ego poses, re-sensed by the simulator.

Same timestamps (the annotation sweep times), same ``track_uuid``s, same ego-frame cuboids
(``EGO_VEHICLE`` rows skipped); a procedural static world is built along the real ego path,
clear of every annotated cuboid.
"""

from __future__ import annotations

import numpy as np

from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.io.av2 import AV2Log
from labelformer_core.sim.scenario import Actors, Scenario
from labelformer_core.sim.world import URBAN_STYLE, WorldStyle, build_world


def replay_scenario(
    log: AV2Log, seed: int, style: WorldStyle = URBAN_STYLE, log_id: str | None = None
) -> Scenario:
    cuboids = log.annotations()
    keep = cuboids.category != "EGO_VEHICLE"
    cuboids = cuboids.select(np.flatnonzero(keep))
    timestamps = np.unique(cuboids.timestamp_ns)
    missing = [int(t) for t in timestamps if log.poses.index(int(t)) is None]
    if missing:
        raise ValueError(
            f"{log.url}: annotations at {len(missing)} timestamps without an ego pose, first {missing[0]}"
        )
    uuids, inverse = np.unique(cuboids.track_uuid.astype(str), return_inverse=True)
    frame_of = np.searchsorted(timestamps, cuboids.timestamp_ns)
    t, k = len(timestamps), len(uuids)
    city_boxes = np.zeros((t, k, 7))
    present = np.zeros((t, k), dtype=bool)
    category = np.empty(k, dtype=object)
    for f, ts in enumerate(timestamps):
        rows = np.flatnonzero(frame_of == f)
        city_boxes[f, inverse[rows]] = transform_boxes(
            log.poses.city_SE3_ego(int(ts)), cuboids.ego_boxes[rows]
        )
        present[f, inverse[rows]] = True
    category[inverse] = cuboids.category
    ego_xy = np.array([log.poses.city_SE3_ego(int(ts)).translation[:2] for ts in timestamps])
    keep_xy = city_boxes[present][:, :2]
    keep_r = np.hypot(city_boxes[present][:, 3], city_boxes[present][:, 4]) / 2 + 0.3
    # the road itself: no structure within 4 m of the ego path
    keep_xy = np.vstack([keep_xy, ego_xy])
    keep_r = np.concatenate([keep_r, np.full(len(ego_xy), 4.0)])
    rng = np.random.default_rng([seed, 7])
    world = build_world(rng, ego_xy, style, keep_xy, keep_r)
    actors = Actors(uuids.astype(object), category, city_boxes, present)
    return Scenario(log_id or log.log_id, timestamps.astype(np.int64), log.poses, actors, world, seed)
