"""Static world along a road: building facades with gaps, kerbs, trees, poles; highway barriers.

Generated in the city frame along a polyline (the ego path), away from a keep-out set of actor
footprints, deterministic for a given generator. Why it matters: a cuboids-only world on flat
ground returns ~55-60k points per AV2 sweep instead of ~100k and over-counts distant vehicle
points, because nothing else occludes them (benchmarks/realism.py measures this).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelformer_core.sim.raycast import KIND_POROUS, KIND_SOLID
from labelformer_core.sim.scenario import StaticWorld


@dataclass(frozen=True)
class WorldStyle:
    """Parameters of the roadside world, per side of the road."""

    facade_offset_m: tuple[float, float] = (9.0, 13.0)  # lateral distance of building fronts from the path
    facade_length_m: tuple[float, float] = (10.0, 45.0)
    facade_gap_m: tuple[float, float] = (0.5, 4.0)
    facade_height_m: tuple[float, float] = (6.0, 25.0)
    facade_prob: float = 0.97  # chance a block frontage is built up (else an open lot)
    street_end_m: tuple[float, float] = (70.0, 160.0)  # the street bends: structure across it this far out
    kerb_offset_m: float = 6.5
    clutter_offset_m: tuple[float, float] = (7.0, 10.0)  # hedges, fences, low walls, shop fronts
    clutter_length_m: tuple[float, float] = (3.0, 15.0)
    clutter_gap_m: tuple[float, float] = (1.0, 8.0)
    clutter_height_m: tuple[float, float] = (0.8, 1.8)
    tree_spacing_m: tuple[float, float] = (7.0, 25.0)
    tree_prob: float = 0.6
    pole_spacing_m: tuple[float, float] = (15.0, 40.0)
    barrier_offset_m: float = 0.0  # > 0: highway jersey barriers at this lateral offset
    extend_m: float = 120.0  # world beyond the ends of the path
    block_density_per_km2: float = 2500.0  # buildings filling the land off the road (outside turns, corners)
    block_clearance_m: float = 7.0  # the nearest a block comes to the path
    block_size_m: tuple[float, float] = (8.0, 25.0)
    reflectivity: tuple[float, float] = (0.05, 1.0)  # uniform per element


URBAN_STYLE = WorldStyle()
HIGHWAY_STYLE = WorldStyle(
    facade_offset_m=(28.0, 70.0),
    facade_length_m=(15.0, 80.0),
    facade_gap_m=(10.0, 120.0),
    facade_height_m=(3.0, 8.0),
    facade_prob=0.35,
    kerb_offset_m=0.0,
    tree_spacing_m=(6.0, 30.0),
    tree_prob=0.5,
    pole_spacing_m=(40.0, 80.0),
    barrier_offset_m=1.0,
    street_end_m=(300.0, 400.0),
    clutter_length_m=(0.0, 0.0),
    block_density_per_km2=60.0,
    block_clearance_m=35.0,
)


def _resample_path(path_xy: np.ndarray, step_m: float, extend_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Points every ``step_m`` along the path (extended straight at both ends) and unit tangents."""
    pts = np.asarray(path_xy, dtype=np.float64)
    seg = np.diff(pts, axis=0)
    keep = np.r_[True, np.hypot(seg[:, 0], seg[:, 1]) > 0.05]
    pts = pts[keep]
    if len(pts) < 2:
        pts = np.array([pts[0], pts[0] + [1.0, 0.0]])
    t0 = pts[1] - pts[0]
    t1 = pts[-1] - pts[-2]
    t0 /= np.linalg.norm(t0)
    t1 /= np.linalg.norm(t1)
    pts = np.vstack([pts[0] - t0 * extend_m, pts, pts[-1] + t1 * extend_m])
    d = np.r_[0.0, np.cumsum(np.hypot(*np.diff(pts, axis=0).T))]
    s = np.arange(0.0, d[-1], step_m)
    xy = np.stack([np.interp(s, d, pts[:, 0]), np.interp(s, d, pts[:, 1])], axis=1)
    tan = np.gradient(xy, axis=0)
    tan /= np.maximum(np.linalg.norm(tan, axis=1, keepdims=True), 1e-9)
    return xy, tan


def _clear_of(xy: np.ndarray, radius: float, keepout_xy: np.ndarray, keepout_r: np.ndarray) -> bool:
    if len(keepout_xy) == 0:
        return True
    d = np.hypot(keepout_xy[:, 0] - xy[0], keepout_xy[:, 1] - xy[1])
    return bool((d > radius + keepout_r).all())


def build_world(
    rng: np.random.Generator,
    path_xy: np.ndarray,
    style: WorldStyle,
    keepout_xy: np.ndarray,
    keepout_radius_m: np.ndarray,
    city_ground: np.ndarray | None = None,
) -> StaticWorld:
    """Roadside structure along ``path_xy`` (N, 2), avoiding discs (keepout_xy, keepout_radius_m)."""
    step = 1.0
    xy, tan = _resample_path(path_xy, step, style.extend_m)
    normal = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
    heading = np.arctan2(tan[:, 1], tan[:, 0])
    boxes, kinds, probs, refl = [], [], [], []

    def add(center, yaw, l, w, h, z_rel, kind, prob):
        boxes.append([center[0], center[1], z_rel, l, w, h, yaw])
        kinds.append(kind)
        probs.append(prob)
        refl.append(rng.uniform(*style.reflectivity))

    n = len(xy)
    for side in (-1.0, 1.0):
        # facades: runs of wall segments with gaps
        i = int(rng.integers(0, 10))
        while i < n:
            length = rng.uniform(*style.facade_length_m)
            j = min(n - 1, i + int(length / step))
            if j - i >= 3 and rng.uniform() < style.facade_prob:
                offset = rng.uniform(*style.facade_offset_m)
                height = rng.uniform(*style.facade_height_m)
                depth = 3.0
                for _ in range(12):  # step back from whatever stands in front (parked cars, people)
                    a = xy[i] + side * normal[i] * (offset + depth / 2)
                    b = xy[j] + side * normal[j] * (offset + depth / 2)
                    if _segment_clear(a, b, depth / 2, keepout_xy, keepout_radius_m):
                        add(
                            (a + b) / 2,
                            float(np.arctan2(b[1] - a[1], b[0] - a[0])),
                            float(np.hypot(*(b - a))),
                            depth,
                            height,
                            -0.5,
                            KIND_SOLID,
                            1.0,
                        )
                        break
                    offset += 1.5
            i = j + int(rng.uniform(*style.facade_gap_m) / step) + 1
        # street-side clutter: hedges (porous) and fences / low walls (solid), stepping back from actors
        i = int(rng.integers(0, 5))
        while i < n and style.clutter_length_m[1] > 0:
            j = min(n - 1, i + int(rng.uniform(*style.clutter_length_m) / step))
            offset = rng.uniform(*style.clutter_offset_m)
            porous = rng.uniform() < 0.5
            for _ in range(4):
                a, b = xy[i] + side * normal[i] * (offset + 0.4), xy[j] + side * normal[j] * (offset + 0.4)
                if j - i >= 2 and _segment_clear(a, b, 0.4, keepout_xy, keepout_radius_m):
                    add(
                        (a + b) / 2,
                        float(np.arctan2(b[1] - a[1], b[0] - a[0])),
                        float(np.hypot(*(b - a))),
                        0.8,
                        rng.uniform(*style.clutter_height_m),
                        -0.2,
                        KIND_POROUS if porous else KIND_SOLID,
                        rng.uniform(0.5, 0.8) if porous else 1.0,
                    )
                    break
                offset += 1.0
            i = j + int(rng.uniform(*style.clutter_gap_m) / step) + 1
        # kerb: a low continuous strip at the road edge
        if style.kerb_offset_m > 0:
            for i in range(0, n - 10, 10):
                a, b = (
                    xy[i] + side * normal[i] * style.kerb_offset_m,
                    xy[i + 10] + side * normal[i + 10] * style.kerb_offset_m,
                )
                add(
                    (a + b) / 2,
                    float(np.arctan2(b[1] - a[1], b[0] - a[0])),
                    float(np.hypot(*(b - a))),
                    0.3,
                    0.15,
                    -0.1,
                    KIND_SOLID,
                    1.0,
                )
        if style.barrier_offset_m > 0:
            for i in range(0, n - 10, 10):
                off = style.barrier_offset_m
                a, b = xy[i] + side * normal[i] * off, xy[i + 10] + side * normal[i + 10] * off
                add(
                    (a + b) / 2,
                    float(np.arctan2(b[1] - a[1], b[0] - a[0])),
                    float(np.hypot(*(b - a))),
                    0.5,
                    0.9,
                    -0.1,
                    KIND_SOLID,
                    1.0,
                )
        # trees: trunk + porous canopy
        i = int(rng.integers(0, 10))
        while i < n:
            if rng.uniform() < style.tree_prob:
                off = (style.kerb_offset_m if style.kerb_offset_m > 0 else 12.0) + rng.uniform(0.8, 3.0)
                c = xy[i] + side * normal[i] * off
                r = rng.uniform(1.5, 3.5)
                if _clear_of(c, r, keepout_xy, keepout_radius_m):
                    add(c, float(heading[i]), 0.35, 0.35, rng.uniform(2.5, 4.0), -0.2, KIND_SOLID, 1.0)
                    add(
                        c,
                        float(rng.uniform(-np.pi, np.pi)),
                        2 * r,
                        2 * r,
                        rng.uniform(2.5, 6.0),
                        rng.uniform(2.3, 3.5),
                        KIND_POROUS,
                        rng.uniform(0.25, 0.6),
                    )
            i += int(rng.uniform(*style.tree_spacing_m) / step)
        # poles (lights, signs)
        i = int(rng.integers(0, 20))
        while i < n:
            off = (
                style.kerb_offset_m if style.kerb_offset_m > 0 else style.barrier_offset_m + 3.0
            ) + rng.uniform(0.3, 1.0)
            c = xy[i] + side * normal[i] * off
            if _clear_of(c, 0.3, keepout_xy, keepout_radius_m):
                add(c, float(heading[i]), 0.25, 0.25, rng.uniform(4.0, 9.0), -0.2, KIND_SOLID, 1.0)
            i += int(rng.uniform(*style.pole_spacing_m) / step)
    # buildings on the land off the road: fill the outside of turns and corners the frontages miss
    lo, hi = xy.min(axis=0) - 60.0, xy.max(axis=0) + 60.0
    n_blocks = rng.poisson(style.block_density_per_km2 * float(np.prod(hi - lo)) / 1e6)
    for _ in range(n_blocks):
        c = rng.uniform(lo, hi)
        size = rng.uniform(*style.block_size_m, 2)
        nearest = int(np.argmin(np.hypot(*(xy - c).T)))
        yaw = float(heading[nearest])
        if _rect_distances(xy, c, yaw, size).min() < style.block_clearance_m:
            continue
        if len(keepout_xy) == 0 or (_rect_distances(keepout_xy, c, yaw, size) > keepout_radius_m).all():
            add(c, yaw, size[0], size[1], rng.uniform(*style.facade_height_m), -0.5, KIND_SOLID, 1.0)
    # where the street bends or ends: a frontage across the path beyond each end
    ext = int(style.extend_m / step)
    for idx, sign in ((min(ext, n - 1), -1.0), (max(n - 1 - ext, 0), 1.0)):
        c = xy[idx] + sign * tan[idx] * rng.uniform(*style.street_end_m)
        if _clear_of(c, 30.0, keepout_xy, keepout_radius_m):
            add(
                c,
                float(heading[idx]) + np.pi / 2,
                80.0,
                6.0,
                rng.uniform(*style.facade_height_m),
                -0.5,
                KIND_SOLID,
                1.0,
            )
    arr = np.asarray(boxes, dtype=np.float64).reshape(-1, 7)
    return StaticWorld(
        arr,
        np.asarray(kinds, dtype=np.int64),
        np.asarray(probs, dtype=np.float64),
        np.asarray(refl),
        city_ground,
    )


def _rect_distances(points: np.ndarray, center: np.ndarray, yaw: float, size: np.ndarray) -> np.ndarray:
    """Distance from each of (N, 2) points to a rectangle (centre, yaw, (l, w)); 0 inside."""
    d = points - center
    c, s = np.cos(yaw), np.sin(yaw)
    u, v = np.abs(c * d[:, 0] + s * d[:, 1]) - size[0] / 2, np.abs(-s * d[:, 0] + c * d[:, 1]) - size[1] / 2
    return np.hypot(np.maximum(u, 0), np.maximum(v, 0))


def _segment_clear(
    a: np.ndarray, b: np.ndarray, half_width: float, keep_xy: np.ndarray, keep_r: np.ndarray
) -> bool:
    """True when no keep-out disc comes within ``half_width`` of the segment a-b."""
    if len(keep_xy) == 0:
        return True
    ab = b - a
    t = np.clip(((keep_xy - a) @ ab) / max(float(ab @ ab), 1e-9), 0.0, 1.0)
    closest = a + t[:, None] * ab
    d = np.hypot(*(keep_xy - closest).T)
    return bool((d > keep_r + half_width).all())
