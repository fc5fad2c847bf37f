"""AV2 replay: a real log's ground-truth trajectories and ego poses, re-sensed by the simulator.

Same timestamps (the annotation sweep times), same ``track_uuid``s, same ego-frame cuboids
(``EGO_VEHICLE`` rows skipped); a procedural static world is built along the real ego path,
clear of every annotated cuboid. Where the log has its AV2 map (``<log>/map/``), the ground of
every sweep comes from the map's ground-height raster, no structure stands on the drivable area,
kerbs and (behind a sidewalk) building frontages run along its boundary, with street furniture on
the sidewalk; without a map, the ground is fitted to the cuboids.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import shapely

from labelformer_core.geometry.boxes import box_corners_bev
from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.io.av2 import AV2Log
from labelformer_core.io.av2_map import LogMap, read_log_map
from labelformer_core.sim.raycast import KIND_SOLID
from labelformer_core.sim.scenario import Actors, Scenario, StaticWorld
from labelformer_core.sim.world import (
    FURNITURE,
    URBAN_STYLE,
    WorldStyle,
    build_world,
    clear_of,
    draw_item,
    tree_parts,
)

logger = logging.getLogger(__name__)
KERB_PIECE_M = 3.0
TREES_PER_KERB_PIECE = 0.6  # street trees on the sidewalk: one per 5 m of kerb before the keep-outs
CANOPY_BOTTOM_M = 2.0  # world elements this far above the ground (tree canopies) may overhang the road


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
    keep_top = city_boxes[present][:, 5]  # tree canopies may overhang them
    # the road itself: no structure within 4 m of the ego path, nothing over it
    keep_xy = np.vstack([keep_xy, ego_xy])
    keep_r = np.concatenate([keep_r, np.full(len(ego_xy), 4.0)])
    keep_top = np.concatenate([keep_top, np.full(len(ego_xy), np.inf)])
    rng = np.random.default_rng([seed, 7])
    log_map = read_log_map(log)
    if log_map is not None:  # street trees stand along the map's kerbs (fit_world_to_map)
        style = dataclasses.replace(style, tree_prob=0.0)
    world = build_world(rng, ego_xy, style, keep_xy, keep_r, keepout_top_m=keep_top)
    if log_map is not None:
        world = fit_world_to_map(world, log_map, ego_xy, rng, keep_xy, keep_r, keep_top)
    actors = Actors(uuids.astype(object), category, city_boxes, present)
    return Scenario(log_id or log.log_id, timestamps.astype(np.int64), log.poses, actors, world, seed)


def _boundary_pieces(log_map: LogMap, area: shapely.Geometry, piece_m: float) -> np.ndarray:
    """(N, 2, 2) the drivable-area boundary inside ``area`` cut into pieces of at most ``piece_m``."""
    edge = shapely.intersection(log_map.drivable.boundary, area)
    pieces = []
    for line in shapely.get_parts(shapely.line_merge(edge) if not edge.is_empty else edge):
        coords = shapely.get_coordinates(line)
        for a, b in zip(coords[:-1], coords[1:]):
            n = max(1, int(np.ceil(np.hypot(*(b - a)) / piece_m)))
            for k in range(n):
                pieces.append([a + (b - a) * k / n, a + (b - a) * (k + 1) / n])
    return np.asarray(pieces, dtype=np.float64).reshape(-1, 2, 2)


def fit_world_to_map(
    world: StaticWorld,
    log_map: LogMap,
    path_xy: np.ndarray,
    rng: np.random.Generator,
    keepout_xy: np.ndarray,
    keepout_r: np.ndarray,
    keepout_top_m: np.ndarray | None = None,
    reach_m: float = 150.0,
) -> StaticWorld:
    """The world on the real map: structure touching the drivable area removed (a tree canopy only
    where its centre is on it); kerbs along the drivable boundary within ``reach_m`` of the path
    and, behind a sidewalk, building frontages with gaps (clear of the keep-out discs), street
    furniture and street trees (``world.tree_parts``, canopies over the kerb lane clearing what is
    under them, ``keepout_top_m``); the map's ground."""
    if keepout_top_m is None:
        keepout_top_m = np.full(len(keepout_xy), np.inf)
    bev = world.city_boxes[:, [0, 1, 3, 4, 6]]
    corners = box_corners_bev(bev).reshape(-1, 2)  # (W * 4, 2)
    overhangs = world.city_boxes[:, 2] >= CANOPY_BOTTOM_M
    on_road = (log_map.in_drivable(corners).reshape(-1, 4).any(axis=1) & ~overhangs) | log_map.in_drivable(
        bev[:, :2]
    )
    line = shapely.LineString(path_xy) if len(path_xy) > 1 else shapely.Point(path_xy[0])
    pieces = _boundary_pieces(log_map, shapely.buffer(line, reach_m), KERB_PIECE_M)  # (N, 2, 2)
    mid = pieces.mean(axis=1)
    d = pieces[:, 1] - pieces[:, 0]
    length = np.hypot(d[:, 0], d[:, 1])
    yaw = np.arctan2(d[:, 1], d[:, 0])
    normal = np.c_[-d[:, 1], d[:, 0]] / np.maximum(length, 1e-9)[:, None]
    outward = np.where(log_map.in_drivable(mid + 0.5 * normal)[:, None], -normal, normal)  # off the road
    # where the map is cut off (its extent ends across a road) the boundary is no kerb
    mapped = np.isfinite(log_map.ground_height_at(mid + 2.0 * outward))
    mid, length, yaw, outward = mid[mapped], length[mapped], yaw[mapped], outward[mapped]
    rows = [
        np.c_[
            mid + 0.15 * outward,
            np.full(len(mid), -0.1),
            length,
            np.full(len(mid), 0.3),
            np.full(len(mid), 0.15),
            yaw,
        ]
    ]
    kinds = [np.full(len(mid), KIND_SOLID)]
    # frontages: runs along the boundary, set back by a sidewalk, built up or open per run
    built = np.zeros(len(mid), dtype=bool)
    setback = np.zeros(len(mid))
    i = 0
    while i < len(mid):
        run = int(rng.integers(3, 12))
        built[i : i + run] = rng.uniform() < 0.7
        setback[i : i + run] = rng.uniform(2.5, 6.0)
        i += run
    centre = mid + outward * (setback + 0.5)[:, None]
    clear = ~log_map.in_drivable(centre)
    if len(keepout_xy):
        for k in np.flatnonzero(built & clear):
            clear[k] = bool((np.hypot(*(keepout_xy - centre[k]).T) > keepout_r + 1.5).all())
    f = built & clear
    rows.append(
        np.c_[
            centre[f],
            np.full(f.sum(), -0.5),
            length[f] + 0.2,
            np.ones(f.sum()),
            rng.uniform(6.0, 25.0, f.sum()),
            yaw[f],
        ]
    )
    kinds.append(np.full(f.sum(), KIND_SOLID))
    added = np.vstack(rows)
    added_refl = rng.uniform(0.05, 1.0, len(added))
    kerb = _KerbPieces(mid, yaw, outward, setback)
    furniture = _sidewalk_furniture(rng, log_map, kerb, keepout_xy, keepout_r)
    trees = _sidewalk_trees(rng, log_map, kerb, (keepout_xy, keepout_r, keepout_top_m))
    keep = ~on_road
    logger.debug(
        "map: %d of %d world elements on the drivable area removed; %d kerb pieces, %d frontage pieces",
        (~keep).sum(),
        len(keep),
        len(mid),
        f.sum(),
    )
    return dataclasses.replace(
        world,
        city_boxes=np.vstack([world.city_boxes[keep], added, furniture.city_boxes, trees.city_boxes]),
        kind=np.r_[world.kind[keep], np.concatenate(kinds), furniture.kind, trees.kind],
        hit_prob=np.r_[world.hit_prob[keep], np.ones(len(added)), furniture.hit_prob, trees.hit_prob],
        reflectivity=np.r_[world.reflectivity[keep], added_refl, furniture.reflectivity, trees.reflectivity],
        ground_map=log_map,
    )


@dataclasses.dataclass(frozen=True)
class _KerbPieces:
    """The kerb pieces along a map's drivable boundary and the sidewalk behind each."""

    mid: np.ndarray  # (N, 2) centres
    yaw: np.ndarray  # (N,)
    outward: np.ndarray  # (N, 2) unit normals off the road
    setback: np.ndarray  # (N,) how far behind the kerb the frontage stands


def _static_world(rng: np.random.Generator, boxes: list, kinds: list, probs: list) -> StaticWorld:
    """Rows (box, kind, hit probability) as a ``StaticWorld``, each with a reflectivity drawn."""
    return StaticWorld(
        np.asarray(boxes, dtype=np.float64).reshape(-1, 7),
        np.asarray(kinds, dtype=np.int64),
        np.asarray(probs, dtype=np.float64),
        rng.uniform(0.05, 1.0, len(boxes)),
        None,
    )


def _sidewalk_furniture(
    rng: np.random.Generator,
    log_map: LogMap,
    kerb: _KerbPieces,
    keepout_xy: np.ndarray,
    keepout_r: np.ndarray,
    per_piece: float = 0.35,
) -> StaticWorld:
    """Street furniture (``world.FURNITURE``) on the sidewalk between the kerb pieces and the
    frontage, off the drivable area and clear of the keep-out discs; on average ``per_piece`` items
    per kerb piece."""
    boxes, kinds, probs = [], [], []
    for k in np.flatnonzero(rng.uniform(size=len(kerb.mid)) < per_piece):
        l, w, h, kind, prob = draw_item(rng, FURNITURE)
        c = kerb.mid[k] + kerb.outward[k] * (rng.uniform(0.4, max(0.5, kerb.setback[k] - 0.4)) + w / 2)
        r = np.hypot(l, w) / 2
        if log_map.in_drivable(c)[0] or not clear_of(c, r, keepout_xy, keepout_r):
            continue
        boxes.append([c[0], c[1], -0.2, l, w, h, kerb.yaw[k]])
        kinds.append(kind)
        probs.append(prob)
    return _static_world(rng, boxes, kinds, probs)


def _sidewalk_trees(
    rng: np.random.Generator,
    log_map: LogMap,
    kerb: _KerbPieces,
    keepout: tuple[np.ndarray, np.ndarray, np.ndarray],
    per_piece: float = TREES_PER_KERB_PIECE,
) -> StaticWorld:
    """Street trees 0.6-2 m behind the kerb pieces (within the sidewalk), trunks off the drivable
    area; on average ``per_piece`` per kerb piece before the keep-out check (``keepout``: the discs'
    centres, radii and tops, ``world.tree_parts``)."""
    boxes, kinds, probs = [], [], []
    for k in np.flatnonzero(rng.uniform(size=len(kerb.mid)) < per_piece):
        c = kerb.mid[k] + kerb.outward[k] * min(rng.uniform(0.6, 2.0), max(0.6, kerb.setback[k] - 0.5))
        if log_map.in_drivable(c)[0]:
            continue
        for box, kind, prob in tree_parts(rng, c, float(kerb.yaw[k]), *keepout):
            boxes.append(box)
            kinds.append(kind)
            probs.append(prob)
    return _static_world(rng, boxes, kinds, probs)
