"""Render a scenario into an AV2 log: one ray-cast sweep per timestamp, labelled cuboids with
``num_interior_pts`` counted from the simulated (float16-stored) points.

Per sweep: the world and the actors become raycast primitives in that sweep's ego frame
(:func:`world_parts`, :func:`actor_parts`), every sensor casts its rays (:mod:`raycast`), and the
return model (:func:`_returns`) decides which hits become points: dropout, material- and
range-dependent return probability, range noise; :func:`intensity` gives each return its
intensity by surface.
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.boxes import count_points_in_boxes_3d
from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.io.av2 import Calibration, Cuboids, EgoPoses, LogWriter, Sweep
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.sim import raycast as rc
from labelformer_core.sim.ground import EgoGround, city_plane_in_ego, fit_ground, map_ground, map_terrain
from labelformer_core.sim.scenario import Scenario
from labelformer_core.sim.sensor import IntensityModel, LidarRig, LidarSensor, SensorNoise

logger = logging.getLogger(__name__)

_CARLIKE = ("REGULAR_VEHICLE",)
# AV2's cuboids enclose mirrors and a rounded body: the outermost real returns of a vehicle lie
# inside its cuboid (median 0.14 m at the visible side, 0.11 m at the visible end, quartiles
# about 0.08-0.25 and 0.03-0.31, REGULAR_VEHICLEs within 30 m of the sample's real sweeps; the
# vehicle-returns table of ``benchmarks/realism.py``). Each simulated body is inset by a stable
# per-actor draw from these ranges.
BODY_INSET_SIDE_M = (0.05, 0.25)
BODY_INSET_END_M = (0.0, 0.2)
# Seen from its side, a real car's returns lie mostly 0.3-0.6 m inside the cuboid's visible side
# (44 % in that sixth of the width, 21 % in the outermost sixth; the side-profile table of
# ``benchmarks/realism.py``): the doors curve in below the belt line and the cabin is much
# narrower than the body. A car is a lower body tucked in by LOWER_BODY_TUCK_M up to
# LOWER_BODY_TOP_SHARE of its height, a full-width upper body up to its waist, and a cabin of
# CABIN_HALF_WIDTH_SHARE of the body's width.
LOWER_BODY_TUCK_M = 0.2
LOWER_BODY_TOP_SHARE = 0.4
CABIN_HALF_WIDTH_SHARE = 0.7


@dataclass(frozen=True)
class RigRays:
    """Each sensor's ray directions (ego frame), laser numbers and firing offsets, computed once."""

    dirs: tuple[np.ndarray, ...]
    lasers: tuple[np.ndarray, ...]
    offsets_ns: tuple[np.ndarray, ...]

    @classmethod
    def of(cls, rig: LidarRig) -> RigRays:
        rays = [s.rays() for s in rig.sensors]
        return cls(tuple(r[0] for r in rays), tuple(r[1] for r in rays), tuple(r[2] for r in rays))


def prim_rows(
    *, x, y, z_bottom, z_top, half_l, half_w, yaw, vx, vy, hit_prob, kind, reflectivity
) -> np.ndarray:
    """Stack per-primitive columns (scalars broadcast) into (K, 13) ``raycast.PRIM_FIELDS`` rows."""
    yaw = np.asarray(yaw, dtype=np.float64)
    cols = [
        x,
        y,
        z_bottom,
        z_top,
        half_l,
        half_w,
        np.cos(yaw),
        np.sin(yaw),
        vx,
        vy,
        hit_prob,
        kind,
        reflectivity,
    ]
    shape = np.broadcast_shapes(*(np.shape(c) for c in cols))
    shape = shape if len(shape) == 1 else (int(np.prod(shape)),)
    return np.stack([np.broadcast_to(np.asarray(c, dtype=np.float64), shape) for c in cols], axis=1)


def _ego_velocity(poses: EgoPoses, timestamp_ns: int) -> np.ndarray:
    """Ego velocity (m/s) at ``timestamp_ns`` expressed in that sweep's ego frame."""
    i = poses.index(timestamp_ns)
    lo, hi = max(0, i - 1), min(len(poses.timestamp_ns) - 1, i + 1)
    if hi == lo:
        return np.zeros(3)
    dt = (poses.timestamp_ns[hi] - poses.timestamp_ns[lo]) * 1e-9
    v_city = (poses.translation_m[hi] - poses.translation_m[lo]) / dt
    return poses.city_SE3_ego(timestamp_ns).rotation.T @ v_city


def _actor_velocities(scenario: Scenario, frame: int, present: np.ndarray, ego_SE3_city: SE3) -> np.ndarray:
    """(K, 2) BEV velocities of the present actors in the sweep's ego frame (central differences)."""
    acts, stamps = scenario.actors, scenario.timestamps_ns
    lo, hi = max(0, frame - 1), min(len(stamps) - 1, frame + 1)
    both = acts.present[lo, present] & acts.present[hi, present]
    dt = max((stamps[hi] - stamps[lo]) * 1e-9, 1e-3)
    v_city = np.where(
        both[:, None], (acts.city_boxes[hi, present, :2] - acts.city_boxes[lo, present, :2]) / dt, 0.0
    )
    return v_city @ ego_SE3_city.rotation[:2, :2].T


def actor_parts(
    ego_boxes: np.ndarray,
    categories: np.ndarray,
    ego_v_xy: np.ndarray,
    paint: np.ndarray | None = None,
    inset_m: np.ndarray | None = None,
    glass_hit_prob: float = 1.0,
) -> np.ndarray:
    """Raycast primitives of the actors: cars as a lower and an upper body plus a glassy cabin, other vehicles as a
    body with ground clearance, everything else as a slimmer solid. ``paint`` (K,) in [0, 1] is
    each actor's reflectivity (how light it is; default 1). ``inset_m`` (K, 2): how far a vehicle's
    body lies inside its cuboid at the sides and at the ends (default 0). A ray meets the cabin's
    glass with ``glass_hit_prob``; otherwise it passes through to the interior (the body's top
    under the cabin) or beyond the vehicle."""
    b = np.asarray(ego_boxes, dtype=np.float64).reshape(-1, 7)
    refl = np.ones(len(b)) if paint is None else np.asarray(paint, dtype=np.float64)
    inset = np.zeros((len(b), 2)) if inset_m is None else np.asarray(inset_m, dtype=np.float64).reshape(-1, 2)
    x, y, z, l, w, h, yaw = b.T
    body_hl = np.maximum(l / 2 - inset[:, 1], 0.25 * l)
    body_hw = np.maximum(w / 2 - inset[:, 0], 0.25 * w)
    vx, vy = np.asarray(ego_v_xy, dtype=np.float64).reshape(-1, 2).T
    bottom = z - h / 2
    car = np.isin(categories, _CARLIKE)
    veh = np.isin(categories, VEHICLE_CATEGORIES) & ~car
    other = ~car & ~veh
    belt = bottom + LOWER_BODY_TOP_SHARE * h
    waist = bottom + 0.55 * h
    lower_hw = np.maximum(body_hw - LOWER_BODY_TUCK_M, 0.25 * w)
    cab_x, cab_y = x - 0.08 * l * np.cos(yaw), y - 0.08 * l * np.sin(yaw)

    def part(m, px, py, z0, z1, half_l, half_w, weight, kind):  # the actors of mask m, one primitive each
        return prim_rows(
            x=px[m],
            y=py[m],
            z_bottom=z0[m],
            z_top=z1[m],
            half_l=half_l[m],
            half_w=half_w[m],
            yaw=yaw[m],
            vx=vx[m],
            vy=vy[m],
            hit_prob=weight,
            kind=kind,
            reflectivity=refl[m],
        )

    parts = [
        part(car, x, y, bottom + np.minimum(0.2, 0.12 * h), belt, body_hl, lower_hw, 1.0, rc.KIND_VEHICLE),
        part(car, x, y, belt, waist, body_hl, body_hw, 1.0, rc.KIND_VEHICLE),
        part(
            car,
            cab_x,
            cab_y,
            waist,
            bottom + h,
            0.64 * body_hl,
            CABIN_HALF_WIDTH_SHARE * body_hw,
            glass_hit_prob,
            rc.KIND_GLASS,
        ),
        part(
            veh, x, y, bottom + np.minimum(0.4, 0.12 * h), bottom + h, body_hl, body_hw, 1.0, rc.KIND_VEHICLE
        ),
        part(other, x, y, bottom, bottom + h, 0.4 * l, 0.4 * w, 0.9, rc.KIND_OTHER_ACTOR),
    ]
    return np.concatenate([p.reshape(-1, 13) for p in parts])


def world_parts(scenario: Scenario, ego_SE3_city: SE3, ground: EgoGround, max_range: float) -> np.ndarray:
    """Raycast primitives of the static world within ``max_range``, standing on the ego-frame ground."""
    w = scenario.world
    flat = np.c_[w.city_boxes[:, :2], np.zeros(len(w.city_boxes)), w.city_boxes[:, 3:]]
    ego = transform_boxes(ego_SE3_city, flat)
    keep = np.hypot(ego[:, 0], ego[:, 1]) - np.hypot(ego[:, 3], ego[:, 4]) / 2 < max_range
    ego = ego[keep]
    z_bottom = ground.height_at(ego[:, 0], ego[:, 1]) + w.city_boxes[keep, 2]
    return prim_rows(
        x=ego[:, 0],
        y=ego[:, 1],
        z_bottom=z_bottom,
        z_top=z_bottom + ego[:, 5],
        half_l=ego[:, 3] / 2,
        half_w=ego[:, 4] / 2,
        yaw=ego[:, 6],
        vx=0.0,
        vy=0.0,
        hit_prob=w.hit_prob[keep],
        kind=w.kind[keep],
        reflectivity=w.reflectivity[keep],
    ).reshape(-1, 13)


def _ramp(r: np.ndarray, start_m: float, span_m: float, floor: float) -> np.ndarray:
    return np.clip(1 - (r - start_m) / span_m, floor, 1.0)


def _returns(
    noise: SensorNoise, sensor: LidarSensor, rng: np.random.Generator, r_m, hit, prims
) -> np.ndarray:
    """Which hits return a point: not the ego, beyond the minimum range, not dropped, and passing
    the material's range-dependent return probability."""
    idx = np.maximum(hit, 0)
    kind = np.where(hit >= 0, prims[idx, 11], -1.0)
    keep = (hit != rc.HIT_NONE) & (kind != rc.KIND_EGO) & (r_m >= sensor.min_range_m)
    keep &= rng.uniform(size=len(hit)) >= noise.dropout
    vehicle = _ramp(
        r_m, noise.vehicle_falloff_start_m, noise.vehicle_falloff_span_m, noise.vehicle_return_floor
    )
    reach = noise.static_max_range_m * np.sqrt(np.where(hit >= 0, prims[idx, 12], 1.0))
    p = np.ones(len(hit))
    p = np.where(kind == rc.KIND_VEHICLE, noise.vehicle_return * vehicle, p)
    p = np.where(kind == rc.KIND_GLASS, vehicle, p)  # the caster let 1 - glass_return pass through
    p = np.where(
        hit == rc.HIT_GROUND,
        _ramp(r_m, noise.ground_falloff_start_m, noise.ground_falloff_span_m, noise.ground_return_floor),
        p,
    )
    p = np.where(
        (kind == rc.KIND_SOLID) | (kind == rc.KIND_POROUS),
        np.clip((reach - r_m) / noise.static_fade_m, 0, 1),
        p,
    )
    return keep & (rng.uniform(size=len(hit)) < p)


def _actor_uniform(track_uuid: np.ndarray, salt: str = "") -> np.ndarray:
    """(K,) a stable per-actor value in [0, 1): a hash of its uuid (and ``salt``), the same every sweep."""
    return np.array([zlib.crc32(f"{u}{salt}".encode()) / 2**32 for u in track_uuid], dtype=np.float64)


def paint(track_uuid: np.ndarray) -> np.ndarray:
    """(K,) a stable per-actor value in [0, 1) from its uuid: how light its paint is."""
    return _actor_uniform(track_uuid)


def body_inset(track_uuid: np.ndarray) -> np.ndarray:
    """(K, 2) a stable per-actor side and end inset (m) of the body inside its cuboid, uniform in
    ``BODY_INSET_SIDE_M`` x ``BODY_INSET_END_M``."""
    u = np.stack([_actor_uniform(track_uuid, "/side"), _actor_uniform(track_uuid, "/end")], axis=1)  # (K, 2)
    lo = np.array([BODY_INSET_SIDE_M[0], BODY_INSET_END_M[0]])
    hi = np.array([BODY_INSET_SIDE_M[1], BODY_INSET_END_M[1]])
    return lo + (hi - lo) * u


def intensity(
    model: IntensityModel, rng: np.random.Generator, hit: np.ndarray, prims: np.ndarray
) -> np.ndarray:
    """(N,) uint8 intensities of the returns ``hit`` (primitive index or HIT_GROUND)."""
    n = len(hit)
    idx = np.maximum(hit, 0)
    kind = np.where(hit >= 0, prims[idx, 11], -1.0)
    refl = np.where(hit >= 0, prims[idx, 12], 0.0)
    lo, hi = np.log(model.paint_median[0]), np.log(model.paint_median[1])
    median = np.full(n, model.actor_median)
    sigma = np.full(n, model.structure_sigma)
    median = np.where(hit == rc.HIT_GROUND, model.ground_median, median)
    sigma = np.where(hit == rc.HIT_GROUND, model.ground_sigma, sigma)
    is_paint = kind == rc.KIND_VEHICLE
    median = np.where(is_paint, np.exp(lo + (hi - lo) * refl), median)
    sigma = np.where(is_paint | (kind == rc.KIND_GLASS), model.paint_sigma, sigma)
    median = np.where(kind == rc.KIND_GLASS, model.glass_median, median)
    s_lo, s_span = model.structure_median
    median = np.where(kind == rc.KIND_SOLID, s_lo + s_span * refl**1.5, median)
    v_lo, v_span = model.vegetation_median
    median = np.where(kind == rc.KIND_POROUS, v_lo + v_span * refl, median)
    value = median * np.exp(sigma * rng.standard_normal(n))
    retro = (is_paint | (kind == rc.KIND_SOLID)) & (rng.uniform(size=n) < model.retro_share)
    value = np.where(retro, rng.uniform(*model.retro_range, n), value)
    return np.clip(np.rint(value), 0, 255).astype(np.uint8)


def _sweep_ground(scenario: Scenario, city_SE3_ego: SE3, vehicle_ego_boxes: np.ndarray) -> EgoGround:
    """The ground of one sweep (``sim/ground.py``): the procedural plane; a mapped replay's terrain;
    without a map, the plane through where the vehicles stand."""
    if scenario.world.city_ground is not None:
        return EgoGround(city_plane_in_ego(scenario.world.city_ground, city_SE3_ego))
    if scenario.world.ground_map is not None:
        plane = map_ground(scenario.world.ground_map, city_SE3_ego)
        if plane is not None:
            return map_terrain(scenario.world.ground_map, city_SE3_ego, plane)
    return EgoGround(fit_ground(vehicle_ego_boxes))


def render_sweep(scenario: Scenario, frame: int, rig: LidarRig, rays: RigRays) -> tuple[Sweep, np.ndarray]:
    """Ray-cast one sweep. Returns it and the (K_t, 7) ego-frame boxes of the actors present."""
    ts = int(scenario.timestamps_ns[frame])
    city_SE3_ego = scenario.poses.city_SE3_ego(ts)
    ego_SE3_city = city_SE3_ego.inverse()
    ego_v = _ego_velocity(scenario.poses, ts)
    acts = scenario.actors
    present = np.flatnonzero(acts.present[frame])
    ego_boxes = transform_boxes(ego_SE3_city, acts.city_boxes[frame, present])
    ground = _sweep_ground(
        scenario, city_SE3_ego, ego_boxes[np.isin(acts.category[present], VEHICLE_CATEGORIES)]
    )
    ego_body = prim_rows(
        x=rig.ego_center_x_m,
        y=0.0,
        z_bottom=-1.0,
        z_top=rig.ego_height_m,
        half_l=rig.ego_length_m / 2,
        half_w=rig.ego_width_m / 2,
        yaw=0.0,
        vx=ego_v[0],
        vy=ego_v[1],
        hit_prob=1.0,
        kind=rc.KIND_EGO,
        reflectivity=1.0,
    )
    prims = np.ascontiguousarray(
        np.vstack(
            [
                world_parts(scenario, ego_SE3_city, ground, max(s.max_range_m for s in rig.sensors)),
                actor_parts(
                    ego_boxes,
                    acts.category[present],
                    _actor_velocities(scenario, frame, present, ego_SE3_city),
                    paint(acts.track_uuid[present]),
                    body_inset(acts.track_uuid[present]),
                    rig.noise.glass_return,
                ),
                ego_body,
            ]
        )
    )
    xyz, inten, lasers, offsets = [], [], [], []
    for k, sensor in enumerate(rig.sensors):
        rng = np.random.default_rng([scenario.seed, frame, k])
        origin = sensor.ego_SE3_sensor.translation.copy()
        t_s = rays.offsets_ns[k] * 1e-9
        start, items = rc.build_bins(prims, origin, ego_v, sensor.sweep_period_ns * 1e-9, rc.N_BINS)
        seed = np.uint64((scenario.seed * 1_000_003 + frame * 101 + k) % (2**63))
        r_m, hit = rc.cast_rays(
            origin,
            rays.dirs[k],
            t_s,
            ego_v,
            prims,
            start,
            items,
            ground.plane,
            ground.residual_m,
            ground.grid,
            sensor.max_range_m,
            seed,
        )
        keep = _returns(rig.noise, sensor, rng, r_m, hit, prims)
        n = int(keep.sum())
        r_noisy = r_m[keep] + rng.normal(0.0, rig.noise.range_noise_m, n)
        xyz.append(origin + ego_v * t_s[keep, None] + rays.dirs[k][keep] * r_noisy[:, None])
        inten.append(intensity(rig.intensity, rng, hit[keep], prims))
        lasers.append(rays.lasers[k][keep])
        offsets.append(rays.offsets_ns[k][keep])
    sweep = Sweep(
        timestamp_ns=ts,
        xyz_m=np.concatenate(xyz).astype(np.float16).astype(np.float32),  # as stored
        intensity=np.concatenate(inten).astype(np.uint8),
        laser_number=np.concatenate(lasers).astype(np.uint8),
        offset_ns=np.concatenate(offsets).astype(np.int32),
    )
    return sweep, ego_boxes


def simulate_log(scenario: Scenario, rig: LidarRig, out_url: str, folder: str | None = None) -> int:
    """Write ``scenario`` as a labelled AV2 log ``out_url/<folder or log_id>``; returns the number of points."""
    rays = RigRays.of(rig)
    writer = LogWriter(out_url, folder or scenario.log_id)
    acts = scenario.actors
    stamps, uuids, cats, boxes, counts = [], [], [], [], []
    total = 0
    for frame, ts in enumerate(scenario.timestamps_ns):
        sweep, ego_boxes = render_sweep(scenario, frame, rig, rays)
        present = np.flatnonzero(acts.present[frame])
        stamps.append(np.full(len(present), int(ts), np.int64))
        uuids.append(acts.track_uuid[present])
        cats.append(acts.category[present])
        boxes.append(ego_boxes)
        counts.append(count_points_in_boxes_3d(sweep.xyz_m, ego_boxes))
        writer.write_sweep(sweep)
        total += len(sweep)
    poses = scenario.poses
    idx = np.array([poses.index(int(t)) for t in scenario.timestamps_ns])
    writer.write_poses(EgoPoses(poses.timestamp_ns[idx], poses.quat_wxyz[idx], poses.translation_m[idx]))
    writer.write_annotations(
        Cuboids(
            np.concatenate(stamps),
            np.concatenate(uuids).astype(object),
            np.concatenate(cats).astype(object),
            np.concatenate(boxes).reshape(-1, 7),
            np.concatenate(counts).astype(np.int64),
        )
    )
    names = tuple(s.name for s in rig.sensors)
    writer.write_calibration(Calibration(names, tuple(s.ego_SE3_sensor for s in rig.sensors)))
    logger.debug("%s: %d sweeps, %d points", scenario.log_id, len(scenario.timestamps_ns), total)
    return total
