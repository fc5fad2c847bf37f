"""The ground one sweep is cast against, in that sweep's ego frame.

Procedural scenes stand on a city-frame plane (``city_plane_in_ego``). A replay whose log has its AV2
map stands on the map's ground-height raster: a plane fitted to it (``map_ground``) plus the
terrain's residual above that plane on a square grid (``map_terrain``), so vehicles annotated on a
crest or in a dip stand on the ground rendered under them. A replay without a map has only the
plane through where its vehicles stand (``fit_ground``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labelformer_core.geometry.transforms import SE3
from labelformer_core.io.av2_map import LogMap
from labelformer_core.sim import raycast as rc
from labelformer_core.sim.scenario import EGO_GROUND_Z_M

# the residual grid of a mapped replay: cells of TERRAIN_CELL_M out to TERRAIN_RADIUS_M from the
# ego (its edge values beyond; ground returns past it are rare and far from any scored vehicle)
TERRAIN_CELL_M = 0.5
TERRAIN_RADIUS_M = 100.0


@dataclass(frozen=True)
class EgoGround:
    """``z = plane[0] + plane[1] x + plane[2] y + residual(x, y)`` in the ego frame; the residual
    is bilinear on a square grid (``raycast._residual_at``, the surface the rays meet) (cell (i, j) at x = origin + j cell, y = origin + i cell), zero
    everywhere when ``residual_m`` is all zeros (the plane alone)."""

    plane: np.ndarray  # (3,)
    residual_m: np.ndarray = field(default_factory=lambda: np.zeros((2, 2)))  # (H, W), H, W >= 2
    origin_m: float = 0.0
    cell_m: float = 1.0

    def __post_init__(self) -> None:
        plane = np.asarray(self.plane, dtype=np.float64).reshape(3)
        residual = np.ascontiguousarray(self.residual_m, dtype=np.float64)
        if residual.ndim != 2 or min(residual.shape) < 2 or not np.isfinite(residual).all():
            raise ValueError(f"ground residual must be a finite (H, W) grid, H, W >= 2; got {residual.shape}")
        if not np.isfinite(plane).all() or not self.cell_m > 0:
            raise ValueError(f"ground plane {plane} must be finite and cell_m {self.cell_m} > 0")
        object.__setattr__(self, "plane", plane)
        object.__setattr__(self, "residual_m", residual)

    @property
    def grid(self) -> np.ndarray:
        """(4,) as the ray caster takes it: origin, cell, residual min and max (equal: no residual)."""
        r = self.residual_m
        return np.array([self.origin_m, self.cell_m, min(r.min(), 0.0), max(r.max(), 0.0)])

    def height_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Ground z (m) under ego-frame (x, y), same shapes; exactly the plane without a residual."""
        x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        z = self.plane[0] + self.plane[1] * x + self.plane[2] * y
        if not self.residual_m.any():
            return z
        shape = np.broadcast(x, y).shape
        xs, ys = (np.ascontiguousarray(np.broadcast_to(v, shape), dtype=np.float64).ravel() for v in (x, y))
        r = rc.residual_heights(self.residual_m, float(self.origin_m), float(self.cell_m), xs, ys)
        return z + r.reshape(shape)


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


def _map_heights(log_map: LogMap, city_SE3_ego: SE3, ego_xy: np.ndarray) -> np.ndarray:
    """(N, 3) ego-frame points of the map's ground under ego-frame ``ego_xy`` (N, 2); z NaN off the
    raster."""
    city_xy = transform_points_xy(city_SE3_ego, ego_xy)
    h = log_map.ground_height_at(city_xy)
    ego_pts = np.full((len(ego_xy), 3), np.nan)
    ok = np.isfinite(h)
    ego_pts[ok] = city_SE3_ego.inverse().transform_points(np.c_[city_xy[ok], h[ok]])
    return ego_pts


def map_ground(
    log_map: LogMap, city_SE3_ego: SE3, radius_m: float = 60.0, step_m: float = 2.0
) -> np.ndarray | None:
    """The ego-frame ground plane ``z = g0 + gx x + gy y`` fitted to the map's ground heights
    within ``radius_m`` of the ego (nearer cells weigh more); None with too few mapped cells."""
    g = np.arange(-radius_m, radius_m + step_m / 2, step_m)
    gx, gy = np.meshgrid(g, g)
    near = np.hypot(gx, gy) <= radius_m
    ego_pts = _map_heights(log_map, city_SE3_ego, np.c_[gx[near], gy[near]])
    ego_pts = ego_pts[np.isfinite(ego_pts[:, 2])]  # (M, 3)
    if len(ego_pts) < 10:
        return None
    w = 1.0 / (1.0 + np.hypot(ego_pts[:, 0], ego_pts[:, 1]) / 20.0)
    a = np.c_[np.ones(len(ego_pts)), ego_pts[:, 0], ego_pts[:, 1]] * w[:, None]
    plane, *_ = np.linalg.lstsq(a, ego_pts[:, 2] * w, rcond=None)
    return plane


def map_terrain(
    log_map: LogMap,
    city_SE3_ego: SE3,
    plane: np.ndarray,
    radius_m: float = TERRAIN_RADIUS_M,
    cell_m: float = TERRAIN_CELL_M,
) -> EgoGround:
    """``plane`` plus the map's terrain above it on a grid out to ``radius_m``; the residual is
    zero off the raster (the plane stands in for the unmapped land)."""
    n = int(round(2 * radius_m / cell_m)) + 1
    g = -radius_m + cell_m * np.arange(n)
    gx, gy = np.meshgrid(g, g)  # (n, n): row i at y = g[i], column j at x = g[j]
    ego_pts = _map_heights(log_map, city_SE3_ego, np.c_[gx.ravel(), gy.ravel()])
    z_plane = plane[0] + plane[1] * gx.ravel() + plane[2] * gy.ravel()
    residual = np.nan_to_num(ego_pts[:, 2] - z_plane, nan=0.0).reshape(n, n)
    return EgoGround(plane, residual, origin_m=float(g[0]), cell_m=cell_m)


def transform_points_xy(dst_SE3_src: SE3, xy: np.ndarray) -> np.ndarray:
    """(N, 2) xy on the source frame's z = 0 plane -> (N, 2) xy in the destination frame."""
    return dst_SE3_src.transform_points(np.c_[xy, np.zeros(len(xy))])[:, :2]


def city_plane_in_ego(city_ground: np.ndarray, city_SE3_ego: SE3) -> np.ndarray:
    """A city-frame ground plane ``z = g0 + gx x + gy y`` seen from a yaw-only ego frame."""
    g, r, t = city_ground, city_SE3_ego.rotation, city_SE3_ego.translation
    return np.array(
        [
            g[0] + g[1] * t[0] + g[2] * t[1] - t[2],
            g[1] * r[0, 0] + g[2] * r[1, 0],
            g[1] * r[0, 1] + g[2] * r[1, 1],
        ]
    )
