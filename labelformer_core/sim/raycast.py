"""The ray caster: nearest hit of each LiDAR ray against the ground and upright oriented boxes
(world structure and actors), all in the ego frame of one sweep, with motion during the sweep
(rolling shutter) and porous volumes (vegetation).

The ground is a sloped plane, plus, where a map gives the terrain, a height field above it (the
residual, bilinear on a square grid, its edge values beyond it): a ray is then marched cell by
cell through the band of heights the residual spans, and its hit interpolated within the cell
where it first passes below the terrain. Without a residual the plane's hit is exact.

Boxes are rows of ``PRIM_FIELDS``; rays are culled through azimuth bins built per sensor origin,
so each ray tests only the boxes whose azimuth span covers it. Numba-compiled, parallel over rays,
deterministic: every random draw is a hash of (seed, ray, box), independent of threading.
"""

from __future__ import annotations

import numba as nb
import numpy as np

# Columns of a primitive (one upright box) row.
# ``reflectivity`` is not used by the caster; the return model reads it for the primitive hit.
PRIM_FIELDS = (
    "cx",
    "cy",
    "z_bottom",
    "z_top",
    "half_l",
    "half_w",
    "cos",
    "sin",
    "vx",
    "vy",
    "hit_prob",
    "kind",
    "reflectivity",
)
KIND_SOLID, KIND_POROUS, KIND_VEHICLE, KIND_GLASS, KIND_OTHER_ACTOR, KIND_EGO = 0, 1, 2, 3, 4, 5
HIT_GROUND, HIT_NONE = -1, -2
N_BINS = 1440


@nb.njit(cache=True)
def _mix(seed: np.uint64, a: np.uint64, b: np.uint64) -> float:
    """splitmix64 of (seed, a, b) -> uniform [0, 1)."""
    z = seed ^ (a * np.uint64(0x9E3779B97F4A7C15)) ^ (b * np.uint64(0xBF58476D1CE4E5B9))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return float(z >> np.uint64(11)) / 9007199254740992.0


@nb.njit(cache=True)
def build_bins(prims: np.ndarray, origin: np.ndarray, ego_v: np.ndarray, duration_s: float, n_bins: int):
    """CSR lists of the primitives whose azimuth span (seen from ``origin``, over the sweep) covers each bin."""
    k = prims.shape[0]
    lo_bin = np.empty(k, np.int64)
    n_span = np.empty(k, np.int64)
    bw = 2 * np.pi / n_bins
    for i in range(k):
        cx, cy, hl, hw, c, s = prims[i, 0], prims[i, 1], prims[i, 4], prims[i, 5], prims[i, 6], prims[i, 7]
        dx_m = (prims[i, 8] - ego_v[0]) * duration_s
        dy_m = (prims[i, 9] - ego_v[1]) * duration_s
        ox, oy = cx - origin[0], cy - origin[1]
        radius = np.sqrt(hl * hl + hw * hw) + np.sqrt(dx_m * dx_m + dy_m * dy_m)
        if ox * ox + oy * oy <= radius * radius * 1.0001:
            lo_bin[i] = 0
            n_span[i] = n_bins
            continue
        ac = np.arctan2(oy, ox)
        dmin, dmax = 1e9, -1e9
        for step in range(2):
            sx, sy = ox + step * dx_m, oy + step * dy_m
            for cl in (-1.0, 1.0):
                for cw in (-1.0, 1.0):
                    px = sx + cl * hl * c - cw * hw * s
                    py = sy + cl * hl * s + cw * hw * c
                    d = np.arctan2(py, px) - ac
                    d = (d + np.pi) % (2 * np.pi) - np.pi
                    dmin = min(dmin, d)
                    dmax = max(dmax, d)
        b0 = int(np.floor((ac + dmin + np.pi) / bw))
        b1 = int(np.floor((ac + dmax + np.pi) / bw))
        lo_bin[i] = b0
        n_span[i] = min(b1 - b0 + 1, n_bins)
    counts = np.zeros(n_bins + 1, np.int64)
    for i in range(k):
        for j in range(n_span[i]):
            counts[(lo_bin[i] + j) % n_bins + 1] += 1
    start = np.cumsum(counts)
    items = np.empty(start[-1], np.int64)
    fill = start[:-1].copy()
    for i in range(k):
        for j in range(n_span[i]):
            b = (lo_bin[i] + j) % n_bins
            items[fill[b]] = i
            fill[b] += 1
    return start, items


@nb.njit(cache=True)
def _residual_at(terrain: np.ndarray, origin_m: float, cell_m: float, x: float, y: float) -> float:
    """Bilinear height of the residual grid at ego-frame (x, y); cell (i, j) sits at
    (origin + j cell, origin + i cell); beyond the grid, its edge values."""
    h, w = terrain.shape
    fx = min(max((x - origin_m) / cell_m, 0.0), w - 1.0)
    fy = min(max((y - origin_m) / cell_m, 0.0), h - 1.0)
    j, i = min(int(fx), w - 2), min(int(fy), h - 2)
    ax, ay = fx - j, fy - i
    top = terrain[i, j] * (1 - ax) + terrain[i, j + 1] * ax
    bottom = terrain[i + 1, j] * (1 - ax) + terrain[i + 1, j + 1] * ax
    return top * (1 - ay) + bottom * ay


@nb.njit(cache=True)
def residual_heights(terrain: np.ndarray, origin_m: float, cell_m: float, x: np.ndarray, y: np.ndarray):
    """(N,) ``_residual_at`` at each of the ego-frame points (x, y) (N,): the surface rays meet."""
    out = np.empty(x.shape[0])
    for k in range(x.shape[0]):
        out[k] = _residual_at(terrain, origin_m, cell_m, x[k], y[k])
    return out


@nb.njit(cache=True)
def _terrain_hit(ox, oy, dx, dy, above0, den, terrain, grid, t_max) -> float:
    """Ray parameter of the first hit on plane + residual (inf: none before ``t_max``).
    ``above0``: the ray origin's height above the plane; ``den``: its rate along the ray."""
    origin_m, cell_m, r_min, r_max = grid[0], grid[1], grid[2], grid[3]
    t_end = np.inf  # where the ray is surely below the terrain
    if den < -1e-12:  # falling: above the highest residual before t_a, below the lowest from t_end
        t_a = max((r_max - above0) / den, 0.0)
        t_end = (r_min - above0) / den
        t_b = min(t_end, t_max)
    elif above0 <= r_max:  # level or rising, still below the highest residual (terrain ahead rises)
        t_a = 0.0
        t_b = t_max if den <= 1e-12 else min((r_max - above0) / den, t_max)
    else:
        return np.inf
    if t_a >= t_b:
        return np.inf
    step = cell_m / max(np.sqrt(dx * dx + dy * dy), 1e-6)
    t_prev = t_a
    f_prev = above0 + t_a * den - _residual_at(terrain, origin_m, cell_m, ox + t_a * dx, oy + t_a * dy)
    if f_prev <= 0.0:
        return t_a
    t = t_a
    while t < t_b:
        t = min(t + step, t_b)
        f = above0 + t * den - _residual_at(terrain, origin_m, cell_m, ox + t * dx, oy + t * dy)
        if f <= 0.0:
            return t_prev + (t - t_prev) * f_prev / (f_prev - f)
        t_prev, f_prev = t, f
    return t_end if t_end <= t_max else np.inf  # met at t_end itself (up to rounding)


@nb.njit(parallel=True, cache=True)
def cast_rays(
    origin: np.ndarray,  # (3,) sensor origin at the sweep start, ego frame
    dirs: np.ndarray,  # (R, 3) unit directions, ego frame
    t_s: np.ndarray,  # (R,) firing time since the sweep start
    ego_v: np.ndarray,  # (3,) ego velocity in the sweep's ego frame
    prims: np.ndarray,  # (K, 13) PRIM_FIELDS rows
    bin_start: np.ndarray,
    bin_items: np.ndarray,
    ground: np.ndarray,  # (3,) ground plane z = g0 + gx * x + gy * y
    terrain: np.ndarray,  # (H, W) residual heights above the plane (m), >= 2 x 2
    terrain_grid: np.ndarray,  # (4,) grid origin (m), cell (m), residual min, max; min == max: none
    max_range: float,
    seed: np.uint64,
):
    """-> (range_m (R,), hit (R,)): ``hit`` is a primitive index, HIT_GROUND or HIT_NONE."""
    n = dirs.shape[0]
    n_bins = bin_start.shape[0] - 1
    bw = 2 * np.pi / n_bins
    out_t = np.full(n, np.inf)
    out_id = np.full(n, HIT_NONE, np.int64)
    for r in nb.prange(n):
        dx, dy, dz = dirs[r, 0], dirs[r, 1], dirs[r, 2]
        ox = origin[0] + ego_v[0] * t_s[r]
        oy = origin[1] + ego_v[1] * t_s[r]
        oz = origin[2] + ego_v[2] * t_s[r]
        best = max_range
        best_id = HIT_NONE
        den = dz - ground[1] * dx - ground[2] * dy
        if terrain_grid[3] > terrain_grid[2]:
            above0 = oz - (ground[0] + ground[1] * ox + ground[2] * oy)
            tg = _terrain_hit(ox, oy, dx, dy, above0, den, terrain, terrain_grid, best)
            if 0.0 < tg < best:
                best = tg
                best_id = HIT_GROUND
        elif den < -1e-12:
            tg = (ground[0] + ground[1] * ox + ground[2] * oy - oz) / den
            if 0.0 < tg < best:
                best = tg
                best_id = HIT_GROUND
        b = int(np.floor((np.arctan2(dy, dx) + np.pi) / bw)) % n_bins
        for q in range(bin_start[b], bin_start[b + 1]):
            i = bin_items[q]
            cx = prims[i, 0] + prims[i, 8] * t_s[r] - ox
            cy = prims[i, 1] + prims[i, 9] * t_s[r] - oy
            c, s = prims[i, 6], prims[i, 7]
            # ray in the box frame (origin relative to the box centre)
            lx, ly = -(c * cx + s * cy), -(-s * cx + c * cy)
            ldx, ldy = c * dx + s * dy, -s * dx + c * dy
            tmin, tmax = 0.0, best
            hl, hw = prims[i, 4], prims[i, 5]
            if abs(ldx) < 1e-12:
                if abs(lx) > hl:
                    continue
            else:
                t1, t2 = (-hl - lx) / ldx, (hl - lx) / ldx
                if t1 > t2:
                    t1, t2 = t2, t1
                tmin, tmax = max(tmin, t1), min(tmax, t2)
            if abs(ldy) < 1e-12:
                if abs(ly) > hw:
                    continue
            else:
                t1, t2 = (-hw - ly) / ldy, (hw - ly) / ldy
                if t1 > t2:
                    t1, t2 = t2, t1
                tmin, tmax = max(tmin, t1), min(tmax, t2)
            zb, zt = prims[i, 2], prims[i, 3]
            if abs(dz) < 1e-12:
                if oz < zb or oz > zt:
                    continue
            else:
                t1, t2 = (zb - oz) / dz, (zt - oz) / dz
                if t1 > t2:
                    t1, t2 = t2, t1
                tmin, tmax = max(tmin, t1), min(tmax, t2)
            if tmin > tmax or tmin <= 0.0:
                continue
            p = prims[i, 10]
            if p < 1.0:
                u = _mix(seed, np.uint64(r), np.uint64(i))
                if u >= p:
                    continue
                if prims[i, 11] == KIND_POROUS:  # a return from inside the canopy, not its hull
                    tmin = tmin + (tmax - tmin) * _mix(seed, np.uint64(r), np.uint64(i + 7919))
            if tmin < best:
                best = tmin
                best_id = i
        if best_id != HIT_NONE:
            out_t[r] = best
            out_id[r] = best_id
    return out_t, out_id
