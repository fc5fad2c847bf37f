"""Render a scenario into an AV2 log: one ray-cast sweep per timestamp, labelled cuboids with
``num_interior_pts`` counted from the simulated (float16-stored) points."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.boxes import count_points_in_boxes_3d
from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.io.av2 import Calibration, Cuboids, EgoPoses, LogWriter, Sweep
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.sim import raycast as rc
from labelformer_core.sim.scenario import EGO_GROUND_Z_M, Scenario
from labelformer_core.sim.sensor import LidarRig

logger = logging.getLogger(__name__)

_CARLIKE = ("REGULAR_VEHICLE",)


@dataclass(frozen=True)
class _RigRays:
    dirs: tuple[np.ndarray, ...]
    lasers: tuple[np.ndarray, ...]
    offsets_ns: tuple[np.ndarray, ...]


def _rig_rays(rig: LidarRig) -> _RigRays:
    rays = [s.rays() for s in rig.sensors]
    return _RigRays(tuple(r[0] for r in rays), tuple(r[1] for r in rays), tuple(r[2] for r in rays))


def _ego_velocity(poses: EgoPoses, timestamp_ns: int) -> np.ndarray:
    """Ego velocity (m/s) at ``timestamp_ns`` expressed in that sweep's ego frame."""
    i = poses.index(timestamp_ns)
    lo, hi = max(0, i - 1), min(len(poses.timestamp_ns) - 1, i + 1)
    if hi == lo:
        return np.zeros(3)
    dt = (poses.timestamp_ns[hi] - poses.timestamp_ns[lo]) * 1e-9
    v_city = (poses.translation_m[hi] - poses.translation_m[lo]) / dt
    return poses.city_SE3_ego(timestamp_ns).rotation.T @ v_city


def fit_ground(ego_boxes: np.ndarray, prior_weight: float = 20.0, slope_scale_m: float = 50.0) -> np.ndarray:
    """Ground plane ``z = g0 + gx x + gy y`` in the ego frame from cuboid bottoms, pulled towards
    the flat ego-frame ground by a prior (so few or no cuboids still give a sane plane)."""
    w = np.sqrt(prior_weight)
    rows = [w * np.diag([1.0, slope_scale_m, slope_scale_m])]
    rhs = [w * np.array([EGO_GROUND_Z_M, 0.0, 0.0])]
    if len(ego_boxes):
        rows.append(np.c_[np.ones(len(ego_boxes)), ego_boxes[:, 0], ego_boxes[:, 1]])
        rhs.append(ego_boxes[:, 2] - ego_boxes[:, 5] / 2)
    g, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)
    return g


def _ground_z(ground: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return ground[0] + ground[1] * x + ground[2] * y


def actor_parts(ego_boxes: np.ndarray, categories: np.ndarray, ego_v_xy: np.ndarray, noise) -> np.ndarray:
    """Raycast primitives of the actors: cars as a body plus a glassy cabin, other vehicles as a
    body with ground clearance, everything else as a slimmer solid."""
    rows = []
    for box, cat, v in zip(ego_boxes, categories, ego_v_xy):
        x, y, z, l, w, h, yaw = box
        c, s = np.cos(yaw), np.sin(yaw)
        bottom = z - h / 2
        if cat in _CARLIKE:
            clear = min(0.2, 0.12 * h)
            waist = bottom + 0.55 * h
            rows.append(
                [x, y, bottom + clear, waist, l / 2, w / 2, c, s, v[0], v[1], 1.0, rc.KIND_VEHICLE, 1.0]
            )
            cab_shift = -0.08 * l
            rows.append(
                [
                    x + c * cab_shift,
                    y + s * cab_shift,
                    waist,
                    bottom + h,
                    0.32 * l,
                    0.46 * w,
                    c,
                    s,
                    v[0],
                    v[1],
                    1.0,
                    rc.KIND_GLASS,
                    1.0,
                ]
            )
        elif cat in VEHICLE_CATEGORIES:
            rows.append(
                [
                    x,
                    y,
                    bottom + min(0.4, 0.12 * h),
                    bottom + h,
                    l / 2,
                    w / 2,
                    c,
                    s,
                    v[0],
                    v[1],
                    1.0,
                    rc.KIND_VEHICLE,
                    1.0,
                ]
            )
        else:
            rows.append(
                [x, y, bottom, bottom + h, 0.4 * l, 0.4 * w, c, s, v[0], v[1], 0.9, rc.KIND_OTHER_ACTOR, 1.0]
            )
    return np.asarray(rows, dtype=np.float64).reshape(-1, 13)


def world_parts(scenario: Scenario, ego_SE3_city: SE3, ground: np.ndarray, max_range: float) -> np.ndarray:
    w = scenario.world
    if len(w.city_boxes) == 0:
        return np.zeros((0, 13))
    ego = transform_boxes(
        ego_SE3_city, np.c_[w.city_boxes[:, :2], np.zeros(len(w.city_boxes)), w.city_boxes[:, 3:]]
    )
    reach = np.hypot(ego[:, 0], ego[:, 1]) - np.hypot(ego[:, 3], ego[:, 4]) / 2
    keep = reach < max_range
    ego, zrel, kind, prob, refl = (
        ego[keep],
        w.city_boxes[keep, 2],
        w.kind[keep],
        w.hit_prob[keep],
        w.reflectivity[keep],
    )
    zb = _ground_z(ground, ego[:, 0], ego[:, 1]) + zrel
    c, s = np.cos(ego[:, 6]), np.sin(ego[:, 6])
    zeros = np.zeros(len(ego))
    return np.stack(
        [
            ego[:, 0],
            ego[:, 1],
            zb,
            zb + ego[:, 5],
            ego[:, 3] / 2,
            ego[:, 4] / 2,
            c,
            s,
            zeros,
            zeros,
            prob,
            kind,
            refl,
        ],
        1,
    )


def render_sweep(scenario: Scenario, frame: int, rig: LidarRig, rays: _RigRays) -> tuple[Sweep, np.ndarray]:
    """Ray-cast one sweep. Returns it and the (K_t, 7) ego-frame boxes of the actors present."""
    ts = int(scenario.timestamps_ns[frame])
    poses = scenario.poses
    city_SE3_ego = poses.city_SE3_ego(ts)
    ego_SE3_city = city_SE3_ego.inverse()
    ego_v = _ego_velocity(poses, ts)
    acts = scenario.actors
    present = np.flatnonzero(acts.present[frame])
    ego_boxes = transform_boxes(ego_SE3_city, acts.city_boxes[frame, present])
    t_total = len(scenario.timestamps_ns)
    lo, hi = max(0, frame - 1), min(t_total - 1, frame + 1)
    both = acts.present[lo, present] & acts.present[hi, present]
    dt = max((scenario.timestamps_ns[hi] - scenario.timestamps_ns[lo]) * 1e-9, 1e-3)
    v_city = np.where(
        both[:, None], (acts.city_boxes[hi, present, :2] - acts.city_boxes[lo, present, :2]) / dt, 0.0
    )
    v_ego = v_city @ ego_SE3_city.rotation[:2, :2].T
    if scenario.world.city_ground is not None:
        g = scenario.world.city_ground
        r = city_SE3_ego.rotation
        t = city_SE3_ego.translation
        ground = np.array(
            [
                g[0] + g[1] * t[0] + g[2] * t[1] - t[2] + EGO_GROUND_Z_M,
                g[1] * r[0, 0] + g[2] * r[1, 0],
                g[1] * r[0, 1] + g[2] * r[1, 1],
            ]
        )
    else:
        veh = np.isin(acts.category[present], VEHICLE_CATEGORIES)
        ground = fit_ground(ego_boxes[veh])
    max_range = max(s.max_range_m for s in rig.sensors)
    ego_prim = np.array(
        [
            [
                rig.ego_center_x_m,
                0.0,
                -1.0,
                rig.ego_height_m,
                rig.ego_length_m / 2,
                rig.ego_width_m / 2,
                1.0,
                0.0,
                ego_v[0],
                ego_v[1],
                1.0,
                rc.KIND_EGO,
                1.0,
            ]
        ]
    )
    prims = np.ascontiguousarray(
        np.vstack(
            [
                world_parts(scenario, ego_SE3_city, ground, max_range),
                actor_parts(ego_boxes, acts.category[present], v_ego, rig.noise),
                ego_prim,
            ]
        )
    )
    noise = rig.noise
    pieces = []
    for k, sensor in enumerate(rig.sensors):
        rng = np.random.default_rng([scenario.seed, frame, k])
        origin = sensor.ego_SE3_sensor.translation.copy()
        dirs, lasers, offsets = rays.dirs[k], rays.lasers[k], rays.offsets_ns[k]
        t_s = offsets * 1e-9
        start, items = rc.build_bins(prims, origin, ego_v, sensor.sweep_period_ns * 1e-9, rc.N_BINS)
        seed = np.uint64((scenario.seed * 1_000_003 + frame * 101 + k) % (2**63))
        rng_m, hit = rc.cast_rays(
            origin, dirs, t_s, ego_v, prims, start, items, ground, sensor.max_range_m, seed
        )
        kind = np.where(hit >= 0, prims[np.maximum(hit, 0), 11], -1.0)
        keep = (hit != rc.HIT_NONE) & (kind != rc.KIND_EGO) & (rng_m >= sensor.min_range_m)
        keep &= rng.uniform(size=len(hit)) >= noise.dropout
        falloff = np.clip(
            1 - (rng_m - noise.vehicle_falloff_start_m) / noise.vehicle_falloff_span_m,
            noise.vehicle_return_floor,
            1.0,
        )
        p_ret = np.where(kind == rc.KIND_VEHICLE, noise.vehicle_return * falloff, 1.0)
        p_ret = np.where(kind == rc.KIND_GLASS, noise.glass_return * falloff, p_ret)
        ground_p = np.clip(
            1 - (rng_m - noise.ground_falloff_start_m) / noise.ground_falloff_span_m,
            noise.ground_return_floor,
            1.0,
        )
        p_ret = np.where(hit == rc.HIT_GROUND, ground_p, p_ret)
        reach = noise.static_max_range_m * np.sqrt(np.where(hit >= 0, prims[np.maximum(hit, 0), 12], 1.0))
        static_p = np.clip((reach - rng_m) / noise.static_fade_m, 0.0, 1.0)
        p_ret = np.where((kind == rc.KIND_SOLID) | (kind == rc.KIND_POROUS), static_p, p_ret)
        keep &= rng.uniform(size=len(hit)) < p_ret
        r_noisy = rng_m[keep] + rng.normal(0.0, noise.range_noise_m, int(keep.sum()))
        xyz = origin + ego_v * t_s[keep, None] + dirs[keep] * r_noisy[:, None]
        inten = np.where(
            hit[keep] == rc.HIT_GROUND,
            rng.integers(1, 30, int(keep.sum())),
            np.where(
                kind[keep] == rc.KIND_POROUS,
                rng.integers(2, 40, int(keep.sum())),
                rng.integers(2, 120, int(keep.sum())),
            ),
        )
        pieces.append((xyz, inten, lasers[keep], offsets[keep]))
    xyz = np.concatenate([p[0] for p in pieces]).astype(np.float16).astype(np.float32)
    sweep = Sweep(
        timestamp_ns=ts,
        xyz_m=xyz,
        intensity=np.concatenate([p[1] for p in pieces]).astype(np.uint8),
        laser_number=np.concatenate([p[2] for p in pieces]).astype(np.uint8),
        offset_ns=np.concatenate([p[3] for p in pieces]).astype(np.int32),
    )
    return sweep, ego_boxes


def simulate_log(scenario: Scenario, rig: LidarRig, out_url: str, folder: str | None = None) -> int:
    """Write ``scenario`` as a labelled AV2 log ``out_url/<folder or log_id>``; returns the number of points."""
    rays = _rig_rays(rig)
    writer = LogWriter(out_url, folder or scenario.log_id)
    acts = scenario.actors
    ann = []
    total = 0
    for frame, ts in enumerate(scenario.timestamps_ns):
        sweep, ego_boxes = render_sweep(scenario, frame, rig, rays)
        present = np.flatnonzero(acts.present[frame])
        counts = count_points_in_boxes_3d(sweep.xyz_m, ego_boxes)
        ann.append(
            (
                np.full(len(present), int(ts), np.int64),
                acts.track_uuid[present],
                acts.category[present],
                ego_boxes,
                counts,
            )
        )
        writer.write_sweep(sweep)
        total += len(sweep)
    poses = scenario.poses
    idx = np.array([poses.index(int(t)) for t in scenario.timestamps_ns])
    writer.write_poses(EgoPoses(poses.timestamp_ns[idx], poses.quat_wxyz[idx], poses.translation_m[idx]))
    cat = lambda i: np.concatenate([a[i] for a in ann]) if ann else np.zeros(0)  # noqa: E731
    cuboids = Cuboids(
        cat(0).astype(np.int64),
        cat(1).astype(object),
        cat(2).astype(object),
        np.concatenate([a[3] for a in ann]).reshape(-1, 7),
        cat(4).astype(np.int64),
    )
    writer.write_annotations(cuboids)
    writer.write_calibration(
        Calibration(tuple(s.name for s in rig.sensors), tuple(s.ego_SE3_sensor for s in rig.sensors))
    )
    return total
