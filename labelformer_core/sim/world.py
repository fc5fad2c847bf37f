"""Static world along a road: building facades with gaps, kerbs, trees, poles, street furniture and
the clutter of the yards behind the frontages; highway barriers.

Generated in the city frame along a polyline (the ego path), away from a keep-out set of actor
footprints, deterministic for a given generator. Why it matters: a cuboids-only world on flat
ground returns ~55-60k points per AV2 sweep instead of ~100k and over-counts distant vehicle
points, because nothing else occludes them (benchmarks/realism.py measures this).
"""

from __future__ import annotations

from dataclasses import dataclass, field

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
    tree_spacing_m: tuple[float, float] = (3.0, 8.0)  # street trees (``tree_parts``)
    tree_prob: float = 0.9
    pole_spacing_m: tuple[float, float] = (15.0, 40.0)
    barrier_offset_m: float = 0.0  # > 0: highway jersey barriers at this lateral offset
    extend_m: float = 120.0  # world beyond the ends of the path
    block_density_per_km2: float = 2500.0  # buildings filling the land off the road (outside turns, corners)
    block_clearance_m: float = 7.0  # the nearest a block comes to the path
    block_size_m: tuple[float, float] = (8.0, 25.0)
    reflectivity: tuple[float, float] = (0.05, 1.0)  # uniform per element
    # on the sidewalk (kerb to frontage): bins, hydrants, benches, racks, planters, shelters
    furniture_spacing_m: tuple[float, float] = (3.0, 14.0)  # 0: none
    # behind the frontages (seen through their gaps): shrubs, sheds, fences, stacked goods
    yard_items_per_100m: float = 6.0
    yard_depth_m: tuple[float, float] = (2.0, 30.0)  # behind the facade line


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
    furniture_spacing_m=(0.0, 0.0),
    yard_items_per_100m=1.0,
    block_density_per_km2=60.0,
    block_clearance_m=35.0,
)


# Street trees (``tree_parts``): canopy bottoms as high above the ground as the lowest returns over
# the vehicles of the real AV2 sample's sweeps (2.2-4.6 m above its map's ground, median about 4 m)
TREE_TRUNK_RADIUS_M = 0.5  # its clearance from the keep-outs
TREE_TRUNK_WIDTH_M = 0.25
TREE_CANOPY_RADIUS_M = (1.5, 3.5)
TREE_CANOPY_HEIGHT_M = (2.5, 6.0)
TREE_CANOPY_BOTTOM_M = (2.5, 4.5)
TREE_CANOPY_CLEARANCE_M = 0.3
TREE_CANOPY_HIT_PROB = (0.25, 0.6)

# Sidewalk furniture: (share, length, width, height (m), kind, hit probability) ranges, drawn uniform
FURNITURE = (
    (0.45, (0.3, 0.9), (0.3, 0.8), (0.6, 1.4), KIND_SOLID, (1.0, 1.0)),  # bin, hydrant, box, meter
    (0.20, (1.2, 3.0), (0.3, 0.8), (0.5, 1.2), KIND_POROUS, (0.3, 0.7)),  # bench, bike rack, railing
    (0.20, (0.8, 3.0), (0.8, 2.0), (0.4, 1.6), KIND_POROUS, (0.3, 0.8)),  # planter, shrub
    (0.15, (2.0, 5.0), (1.0, 2.5), (1.8, 2.8), KIND_POROUS, (0.15, 0.5)),  # shelter, kiosk, stall
)
# Yard clutter behind the frontages, the same columns
YARD = (
    (0.5, (1.0, 6.0), (1.0, 5.0), (0.5, 4.0), KIND_POROUS, (0.15, 0.6)),  # shrubs, hedges, young trees
    (0.3, (1.5, 8.0), (0.2, 3.0), (1.0, 3.0), KIND_SOLID, (1.0, 1.0)),  # sheds, fences, walls
    (0.2, (0.5, 3.0), (0.5, 2.0), (0.5, 2.0), KIND_SOLID, (1.0, 1.0)),  # crates, dumpsters, goods
)


def draw_item(rng: np.random.Generator, table: tuple) -> tuple[float, float, float, int, float]:
    """One item of ``FURNITURE`` or ``YARD``: (length, width, height, kind, hit probability)."""
    shares = np.array([row[0] for row in table])
    _, l, w, h, kind, prob = table[int(rng.choice(len(table), p=shares / shares.sum()))]
    return rng.uniform(*l), rng.uniform(*w), rng.uniform(*h), kind, rng.uniform(*prob)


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


def clear_of(xy: np.ndarray, radius: float, keepout_xy: np.ndarray, keepout_r: np.ndarray) -> bool:
    if len(keepout_xy) == 0:
        return True
    d = np.hypot(keepout_xy[:, 0] - xy[0], keepout_xy[:, 1] - xy[1])
    return bool((d > radius + keepout_r).all())


@dataclass
class _Parts:
    """The static boxes being laid out, with what every section needs: the path (resampled, its
    tangents, normals and headings), the style, the keep-out discs and the generator."""

    rng: np.random.Generator
    style: WorldStyle
    xy: np.ndarray  # (n, 2) the path every ``step`` m
    tan: np.ndarray  # (n, 2)
    normal: np.ndarray  # (n, 2)
    heading: np.ndarray  # (n,)
    keepout_xy: np.ndarray
    keepout_radius_m: np.ndarray
    keepout_top_m: np.ndarray  # the keep-outs' tops above the ground (inf: nothing may overhang)
    step: float = 1.0
    boxes: list = field(default_factory=list)
    kinds: list = field(default_factory=list)
    probs: list = field(default_factory=list)
    refl: list = field(default_factory=list)

    def add(self, center, yaw, l, w, h, z_rel, kind, prob) -> None:
        self.boxes.append([center[0], center[1], z_rel, l, w, h, yaw])
        self.kinds.append(kind)
        self.probs.append(prob)
        self.refl.append(self.rng.uniform(*self.style.reflectivity))

    def add_segment(self, a, b, w, h, z_rel, kind, prob) -> None:
        """A box from ``a`` to ``b`` (its length and yaw), ``w`` wide."""
        self.add(
            (a + b) / 2,
            float(np.arctan2(b[1] - a[1], b[0] - a[0])),
            float(np.hypot(*(b - a))),
            w,
            h,
            z_rel,
            kind,
            prob,
        )

    def side_point(self, i: int, side: float, offset_m: float) -> np.ndarray:
        return self.xy[i] + side * self.normal[i] * offset_m

    def clear(self, a, b, half_width_m: float) -> bool:
        return _segment_clear(a, b, half_width_m, self.keepout_xy, self.keepout_radius_m)


def _facades(w: _Parts, side: float) -> None:
    """Runs of wall segments with gaps, stepping back from whatever stands in front (parked cars, people)."""
    s, n, i = w.style, len(w.xy), int(w.rng.integers(0, 10))
    while i < n:
        length = w.rng.uniform(*s.facade_length_m)
        j = min(n - 1, i + int(length / w.step))
        if j - i >= 3 and w.rng.uniform() < s.facade_prob:
            offset = w.rng.uniform(*s.facade_offset_m)
            height = w.rng.uniform(*s.facade_height_m)
            depth = 3.0
            for _ in range(12):
                a, b = w.side_point(i, side, offset + depth / 2), w.side_point(j, side, offset + depth / 2)
                if w.clear(a, b, depth / 2):
                    w.add_segment(a, b, depth, height, -0.5, KIND_SOLID, 1.0)
                    break
                offset += 1.5
        i = j + int(w.rng.uniform(*s.facade_gap_m) / w.step) + 1


def _street_clutter(w: _Parts, side: float) -> None:
    """Hedges (porous) and fences / low walls (solid) at the street side, stepping back from actors."""
    s, n, i = w.style, len(w.xy), int(w.rng.integers(0, 5))
    while i < n and s.clutter_length_m[1] > 0:
        j = min(n - 1, i + int(w.rng.uniform(*s.clutter_length_m) / w.step))
        offset = w.rng.uniform(*s.clutter_offset_m)
        porous = w.rng.uniform() < 0.5
        for _ in range(4):
            a, b = w.side_point(i, side, offset + 0.4), w.side_point(j, side, offset + 0.4)
            if j - i >= 2 and w.clear(a, b, 0.4):
                height = w.rng.uniform(*s.clutter_height_m)
                prob = w.rng.uniform(0.5, 0.8) if porous else 1.0
                w.add_segment(a, b, 0.8, height, -0.2, KIND_POROUS if porous else KIND_SOLID, prob)
                break
            offset += 1.0
        i = j + int(w.rng.uniform(*s.clutter_gap_m) / w.step) + 1


def _edge_strips(w: _Parts, side: float) -> None:
    """The kerb (a low strip at the road edge) and, on highways, the barrier, in 10 m pieces."""
    n = len(w.xy)
    for offset_m, width_m, height_m in (
        (w.style.kerb_offset_m, 0.3, 0.15),
        (w.style.barrier_offset_m, 0.5, 0.9),
    ):
        if offset_m > 0:
            for i in range(0, n - 10, 10):
                a, b = w.side_point(i, side, offset_m), w.side_point(i + 10, side, offset_m)
                w.add_segment(a, b, width_m, height_m, -0.1, KIND_SOLID, 1.0)


def tree_parts(
    rng: np.random.Generator,
    c: np.ndarray,
    trunk_yaw: float,
    keepout_xy: np.ndarray,
    keepout_r: np.ndarray,
    keepout_top_m: np.ndarray,
) -> list[tuple[list[float], int, float]]:
    """A street tree at ``c``: (box [x, y, z_rel, l, w, h, yaw], kind, hit probability) rows for a
    trunk and a porous canopy, or none where the trunk is not clear of the keep-out discs. The
    canopy may overhang what stands near (parked cars, the sidewalk, the kerb lane): its bottom,
    ``TREE_CANOPY_BOTTOM_M`` above the ground, rises to clear the tallest keep-out under it by
    ``TREE_CANOPY_CLEARANCE_M``; a tree with a disc of unbounded top (the ego's carriageway) under
    its canopy is not planted."""
    if not clear_of(c, TREE_TRUNK_RADIUS_M, keepout_xy, keepout_r):
        return []
    r = rng.uniform(*TREE_CANOPY_RADIUS_M)
    yaw, h, z = (
        float(rng.uniform(-np.pi, np.pi)),
        rng.uniform(*TREE_CANOPY_HEIGHT_M),
        rng.uniform(*TREE_CANOPY_BOTTOM_M),
    )
    prob = rng.uniform(*TREE_CANOPY_HIT_PROB)
    trunk_h = rng.uniform(2.5, 4.0)
    if len(keepout_xy):
        under = np.hypot(keepout_xy[:, 0] - c[0], keepout_xy[:, 1] - c[1]) < r + keepout_r
        if under.any():
            z = max(z, float(keepout_top_m[under].max()) + TREE_CANOPY_CLEARANCE_M)
    if not np.isfinite(z):
        return []
    return [
        (
            [c[0], c[1], -0.2, TREE_TRUNK_WIDTH_M, TREE_TRUNK_WIDTH_M, max(trunk_h, z + 0.5), trunk_yaw],
            KIND_SOLID,
            1.0,
        ),
        ([c[0], c[1], z, 2 * r, 2 * r, h, yaw], KIND_POROUS, prob),
    ]


def _trees(w: _Parts, side: float) -> None:
    """Street trees behind the kerb (``tree_parts``), their canopies over the sidewalk and kerb lane."""
    s, n, i = w.style, len(w.xy), int(w.rng.integers(0, 10))
    while i < n:
        if w.rng.uniform() < s.tree_prob:
            off = (s.kerb_offset_m if s.kerb_offset_m > 0 else 12.0) + w.rng.uniform(0.8, 3.0)
            c = w.side_point(i, side, off)
            for box, kind, prob in tree_parts(
                w.rng, c, float(w.heading[i]), w.keepout_xy, w.keepout_radius_m, w.keepout_top_m
            ):
                w.add(box[:2], box[6], *box[3:6], box[2], kind, prob)
        i += int(w.rng.uniform(*s.tree_spacing_m) / w.step)


def _poles(w: _Parts, side: float) -> None:
    """Lights and signs at the kerb (beyond the barrier on highways)."""
    s, n, i = w.style, len(w.xy), int(w.rng.integers(0, 20))
    while i < n:
        off = (s.kerb_offset_m if s.kerb_offset_m > 0 else s.barrier_offset_m + 3.0) + w.rng.uniform(0.3, 1.0)
        c = w.side_point(i, side, off)
        if clear_of(c, 0.3, w.keepout_xy, w.keepout_radius_m):
            w.add(c, float(w.heading[i]), 0.25, 0.25, w.rng.uniform(4.0, 9.0), -0.2, KIND_SOLID, 1.0)
        i += int(w.rng.uniform(*s.pole_spacing_m) / w.step)


def _street_furniture(w: _Parts, side: float) -> None:
    """Small structure on the sidewalk between the kerb and the facades, clear of actors."""
    s, n = w.style, len(w.xy)
    if s.furniture_spacing_m[1] <= 0 or s.kerb_offset_m <= 0:
        return
    i = int(w.rng.integers(0, 5))
    while i < n:
        l, wd, h, kind, prob = draw_item(w.rng, FURNITURE)
        off = s.kerb_offset_m + w.rng.uniform(0.3, max(0.4, s.facade_offset_m[0] - s.kerb_offset_m - 0.5))
        c = w.side_point(i, side, off + wd / 2)
        yaw = float(w.heading[i]) + (np.pi / 2 if w.rng.uniform() < 0.2 else 0.0)
        if clear_of(c, np.hypot(l, wd) / 2, w.keepout_xy, w.keepout_radius_m):
            w.add(c, yaw, l, wd, h, -0.2, kind, prob)
        i += max(1, int(w.rng.uniform(*s.furniture_spacing_m) / w.step))


def _yards(w: _Parts, side: float) -> None:
    """Clutter behind the facade line (yards, lots, back alleys), seen through the gaps."""
    s, n = w.style, len(w.xy)
    for _ in range(w.rng.poisson(s.yard_items_per_100m * n * w.step / 100.0)):
        i = int(w.rng.integers(0, n))
        l, wd, h, kind, prob = draw_item(w.rng, YARD)
        c = w.side_point(i, side, s.facade_offset_m[1] + 3.0 + w.rng.uniform(*s.yard_depth_m))
        if clear_of(c, np.hypot(l, wd) / 2, w.keepout_xy, w.keepout_radius_m):
            w.add(c, float(w.rng.uniform(-np.pi, np.pi)), l, wd, h, -0.3, kind, prob)


def _blocks(w: _Parts) -> None:
    """Buildings on the land off the road: the outside of turns and the corners the frontages miss."""
    s = w.style
    lo, hi = w.xy.min(axis=0) - 60.0, w.xy.max(axis=0) + 60.0
    for _ in range(w.rng.poisson(s.block_density_per_km2 * float(np.prod(hi - lo)) / 1e6)):
        c = w.rng.uniform(lo, hi)
        size = w.rng.uniform(*s.block_size_m, 2)
        yaw = float(w.heading[int(np.argmin(np.hypot(*(w.xy - c).T)))])
        if _rect_distances(w.xy, c, yaw, size).min() < s.block_clearance_m:
            continue
        if len(w.keepout_xy) == 0 or (_rect_distances(w.keepout_xy, c, yaw, size) > w.keepout_radius_m).all():
            w.add(c, yaw, size[0], size[1], w.rng.uniform(*s.facade_height_m), -0.5, KIND_SOLID, 1.0)


def _street_ends(w: _Parts) -> None:
    """Where the street bends or ends: a frontage across the path beyond each end."""
    n, ext = len(w.xy), int(w.style.extend_m / w.step)
    for idx, sign in ((min(ext, n - 1), -1.0), (max(n - 1 - ext, 0), 1.0)):
        c = w.xy[idx] + sign * w.tan[idx] * w.rng.uniform(*w.style.street_end_m)
        if clear_of(c, 30.0, w.keepout_xy, w.keepout_radius_m):
            height = w.rng.uniform(*w.style.facade_height_m)
            w.add(c, float(w.heading[idx]) + np.pi / 2, 80.0, 6.0, height, -0.5, KIND_SOLID, 1.0)


def build_world(
    rng: np.random.Generator,
    path_xy: np.ndarray,
    style: WorldStyle,
    keepout_xy: np.ndarray,
    keepout_radius_m: np.ndarray,
    city_ground: np.ndarray | None = None,
    keepout_top_m: np.ndarray | None = None,
) -> StaticWorld:
    """Roadside structure along ``path_xy`` (N, 2), avoiding discs (keepout_xy, keepout_radius_m);
    tree canopies overhang the discs whose tops (``keepout_top_m`` above the ground, default
    unbounded) they clear:
    per side of the road facades, street clutter, kerb / barrier, trees and poles; then blocks off the
    road and frontages across the street's ends; then per side street furniture and yard clutter
    (this order fixes the generator's draws)."""
    xy, tan = _resample_path(path_xy, 1.0, style.extend_m)
    normal = np.stack([-tan[:, 1], tan[:, 0]], axis=1)
    heading = np.arctan2(tan[:, 1], tan[:, 0])
    if keepout_top_m is None:
        keepout_top_m = np.full(len(keepout_xy), np.inf)
    w = _Parts(rng, style, xy, tan, normal, heading, keepout_xy, keepout_radius_m, keepout_top_m)
    for side in (-1.0, 1.0):
        for section in (_facades, _street_clutter, _edge_strips, _trees, _poles):
            section(w, side)
    _blocks(w)
    _street_ends(w)
    for side in (-1.0, 1.0):
        _street_furniture(w, side)
        _yards(w, side)
    return StaticWorld(
        np.asarray(w.boxes, dtype=np.float64).reshape(-1, 7),
        np.asarray(w.kinds, dtype=np.int64),
        np.asarray(w.probs, dtype=np.float64),
        np.asarray(w.refl),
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
