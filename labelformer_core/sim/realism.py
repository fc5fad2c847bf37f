"""Realism measurements: simulated vs real AV2 by replaying real logs through the simulator.

Two comparisons, both on the same timestamps and the same cuboids:
- per box: ``num_interior_pts`` of each REGULAR_VEHICLE cuboid, simulated vs AV2's real count,
  binned by range (median ratio per bin) and ranked (Spearman's rho over all boxes);
- per sweep: points per sweep and the range histogram of all points, at the real sweeps' times;
- per sweep: the intensity distribution by surface (inside vehicle cuboids, ground, everything
  else) and range, the same classification for both;
- per sweep: the return pattern, points per laser elevation band (both sensors pooled);
- per vehicle at a real sweep: where its returns lie in its cuboid (:func:`vehicle_returns`) and
  whether structure (tree canopies) stands over it (:func:`returns_above`), and for a near vehicle
  seen from its side how its returns spread across its width (:func:`side_profile`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.boxes import count_points_in_boxes_3d, points_in_box_3d, to_box_frame
from labelformer_core.io.av2 import AV2Log, Sweep, list_logs
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.sim.replay import replay_scenario
from labelformer_core.sim.scenario import Scenario, StaticWorld
from labelformer_core.sim.sensor import VLP32C_ELEVATION_DEG, LidarRig
from labelformer_core.sim.simulate import RigRays, render_sweep

RANGE_BINS_M = (0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 75.0, 100.0, np.inf)
INTENSITY_RANGE_BINS_M = (0.0, 20.0, 40.0, np.inf)
SURFACES = ("vehicle", "ground", "other")
ELEVATION_BANDS_DEG = (-26.0, -10.0, -3.0, 0.0, 3.0, 16.0)
GROUND_BELOW_Z_M = -0.1  # ego frame: a point below this and outside every vehicle counts as ground
SHAPE_MIN_POINTS = 100  # vehicles measured by vehicle_returns: this many returns, within SHAPE_MAX_RANGE_M
SHAPE_MAX_RANGE_M = 30.0
ABOVE_MIN_POINTS = 20  # vehicles measured by returns_above: this many real returns, within ABOVE_RANGE_BINS_M
ABOVE_RANGE_BINS_M = (0.0, 15.0, 25.0, 40.0)
ABOVE_COLUMN_M = (0.2, 4.2)  # the column over the roof, metres above the cuboid's top
ABOVE_HIT = 5  # returns in that column that count as "structure above"
PROFILE_MIN_POINTS = 100  # vehicles measured by side_profile: this many real returns, within PROFILE_RANGE_M
PROFILE_RANGE_M = (3.0, 15.0)
PROFILE_BINS = 6  # equal slices of the width, the far side first
SHAPE_COLUMNS = (
    "gap at the visible side (m)",
    "gap at the visible end (m)",
    "share in the far half",
    "height above the bottom p10 (m)",
    "p50",
    "p90",
)


@dataclass(frozen=True)
class BoxCounts:
    """Matched per-box counts: one entry per (frame, REGULAR_VEHICLE cuboid)."""

    range_m: np.ndarray
    sim: np.ndarray
    real: np.ndarray


@dataclass(frozen=True)
class SweepCounts:
    timestamp_ns: int
    log_id: str
    sim_hist: np.ndarray  # points per RANGE_BINS_M bin
    real_hist: np.ndarray
    sim_intensity: np.ndarray  # (surface, INTENSITY_RANGE_BINS_M bin, [median, p90]); NaN: < 20 points
    real_intensity: np.ndarray
    sim_bands: np.ndarray  # points per ELEVATION_BANDS_DEG band
    real_bands: np.ndarray
    sim_shape: np.ndarray  # (V, len(SHAPE_COLUMNS)) vehicle_returns of the same cuboids
    real_shape: np.ndarray
    sim_above: np.ndarray  # (V, 2) returns_above of the same cuboids
    real_above: np.ndarray
    sim_profile: np.ndarray  # (V, PROFILE_BINS) side_profile of the same cuboids
    real_profile: np.ndarray


def vehicle_returns(xyz: np.ndarray, boxes: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(V, len(SHAPE_COLUMNS)): for each box (N, 7) with >= SHAPE_MIN_POINTS of ``counts`` within
    SHAPE_MAX_RANGE_M of the ego, where its returns above the lowest 0.25 m lie: how far the
    outermost (98th percentile) lies inside the face the sensor sees at the side and at the end
    (NaN where that face is not in view), the share beyond the centre along the line of sight,
    and the 10th / 50th / 90th percentile height above the cuboid's bottom."""
    rows = []
    for box, n in zip(np.asarray(boxes, dtype=np.float64).reshape(-1, 7), counts):
        if n < SHAPE_MIN_POINTS or np.hypot(box[0], box[1]) > SHAPE_MAX_RANGE_M:
            continue
        q = to_box_frame(xyz, box)
        lx, ly, lz = q[:, 0], q[:, 1], q[:, 2] + box[5] / 2  # height above the cuboid's bottom
        m = (np.abs(lx) <= box[3] / 2) & (np.abs(ly) <= box[4] / 2) & (lz > 0.25) & (lz <= box[5])
        if m.sum() < 20:
            continue
        ox, oy, _ = to_box_frame(np.zeros((1, 3)), box)[0]  # the ego origin in the box frame
        side = box[4] / 2 - np.percentile(np.sign(oy) * ly[m], 98) if abs(oy) > box[4] / 2 else np.nan
        end = box[3] / 2 - np.percentile(np.sign(ox) * lx[m], 98) if abs(ox) > box[3] / 2 else np.nan
        far = float(((lx[m] * ox + ly[m] * oy) < 0).mean())
        rows.append([side, end, far, *np.percentile(lz[m], [10, 50, 90])])
    return np.array(rows, dtype=np.float64).reshape(-1, len(SHAPE_COLUMNS))


def returns_above(xyz: np.ndarray, boxes: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(V, 2) range (m) and the number of returns in the column ABOVE_COLUMN_M over the roof (the
    cuboid's footprint) of each box (N, 7) with >= ABOVE_MIN_POINTS of ``counts`` within the last
    ABOVE_RANGE_BINS_M bin: tree canopies and other structure overhanging the vehicles."""
    rows = []
    for box, n in zip(np.asarray(boxes, dtype=np.float64).reshape(-1, 7), counts):
        r = float(np.hypot(box[0], box[1]))
        if n < ABOVE_MIN_POINTS or r >= ABOVE_RANGE_BINS_M[-1]:
            continue
        lo, hi = ABOVE_COLUMN_M
        column = box.copy()
        column[2] = box[2] + box[5] / 2 + (lo + hi) / 2
        column[5] = hi - lo
        rows.append([r, int(points_in_box_3d(xyz, column).sum())])
    return np.array(rows, dtype=np.float64).reshape(-1, 2)


def side_profile(xyz: np.ndarray, boxes: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """(V, PROFILE_BINS): for each box (N, 7) with >= PROFILE_MIN_POINTS of ``counts`` at a range in
    PROFILE_RANGE_M whose side faces the sensor (the ego origin lies further off the side face than
    off the end face, relative to the box's width and length), the share of its returns in each
    equal slice of its width, from the far side to the side the sensor sees. Where a body's flanks
    and cabin lie, inside its cuboid."""
    rows = []
    edges = np.linspace(-1.0, 1.0, PROFILE_BINS + 1)
    for box, n in zip(np.asarray(boxes, dtype=np.float64).reshape(-1, 7), counts):
        r = float(np.hypot(box[0], box[1]))
        if n < PROFILE_MIN_POINTS or not PROFILE_RANGE_M[0] <= r < PROFILE_RANGE_M[1]:
            continue
        ox, oy, _ = to_box_frame(np.zeros((1, 3)), box)[0]  # the ego origin in the box frame
        if abs(oy) / box[4] < abs(ox) / box[3]:
            continue  # seen end-on
        inside = points_in_box_3d(xyz, box)
        if not inside.any():
            continue
        across = np.sign(oy) * to_box_frame(xyz[inside], box)[:, 1] / (box[4] / 2)  # +1: the visible side
        hist = np.histogram(np.clip(across, -1.0, np.nextafter(1.0, 0.0)), edges)[0]
        rows.append(hist / hist.sum())
    return np.array(rows, dtype=np.float64).reshape(-1, PROFILE_BINS)


def elevation_bands(sweep: Sweep) -> np.ndarray:
    """Points per laser elevation band; laser ``k`` (mod 32) has the VLP-32C elevation of ``k``."""
    elev = np.asarray(VLP32C_ELEVATION_DEG)[sweep.laser_number.astype(np.int64) % 32]
    return np.histogram(elev, bins=np.array(ELEVATION_BANDS_DEG))[0]


def intensity_by_surface(sweep: Sweep, vehicle_boxes: np.ndarray) -> np.ndarray:
    """Median and 90th percentile intensity per (surface, range bin) of one sweep."""
    xyz = sweep.xyz_m.astype(np.float64)
    vehicle = np.zeros(len(xyz), bool)
    for box in vehicle_boxes:
        vehicle |= points_in_box_3d(xyz, box)
    ground = ~vehicle & (xyz[:, 2] < GROUND_BELOW_Z_M)
    r = np.hypot(xyz[:, 0], xyz[:, 1])
    out = np.full((len(SURFACES), len(INTENSITY_RANGE_BINS_M) - 1, 2), np.nan)
    for i, m in enumerate((vehicle, ground, ~vehicle & ~ground)):
        for j, (lo, hi) in enumerate(zip(INTENSITY_RANGE_BINS_M[:-1], INTENSITY_RANGE_BINS_M[1:])):
            v = sweep.intensity[m & (r >= lo) & (r < hi)]
            if len(v) >= 20:
                out[i, j] = np.percentile(v, [50, 90])
    return out


def rankdata(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n with ties given their average rank."""
    x = np.asarray(x)
    order = np.argsort(x, kind="mergesort")
    ranks = np.empty(len(x), dtype=np.float64)
    ranks[order] = np.arange(1, len(x) + 1)
    uniq, inverse, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(inverse, weights=ranks)
    return (sums / counts)[inverse]


def spearman_rho(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = rankdata(a), rankdata(b)
    ra, rb = ra - ra.mean(), rb - rb.mean()
    return float((ra @ rb) / np.sqrt((ra @ ra) * (rb @ rb)))


def range_histogram(xyz: np.ndarray) -> np.ndarray:
    return np.histogram(np.hypot(xyz[:, 0], xyz[:, 1]), bins=np.array(RANGE_BINS_M))[0]


def without_world(scenario: Scenario) -> Scenario:
    """The same scenario with an empty static world: the cuboids-only, flat-ground baseline."""
    empty = StaticWorld(np.zeros((0, 7)), np.zeros(0, np.int64), np.zeros(0), np.zeros(0), None)
    return Scenario(
        scenario.log_id, scenario.timestamps_ns, scenario.poses, scenario.actors, empty, scenario.seed
    )


def compare_log(
    log: AV2Log,
    rig: LidarRig,
    seed: int,
    frame_step: int = 1,
    category: str = "REGULAR_VEHICLE",
    world: bool = True,
) -> tuple[BoxCounts, list[SweepCounts]]:
    scenario = replay_scenario(log, seed)
    if not world:
        scenario = without_world(scenario)
    rays = RigRays.of(rig)
    real = log.annotations()
    frames = set(range(0, len(scenario.timestamps_ns), frame_step))
    sweep_frames = {
        int(np.searchsorted(scenario.timestamps_ns, ts)): int(ts) for ts in log.lidar_timestamps_ns
    }
    frames |= set(sweep_frames)
    rng_m, sim_c, real_c, sweeps = [], [], [], []
    for f in sorted(frames):
        sweep, ego_boxes = render_sweep(scenario, f, rig, rays)
        present = np.flatnonzero(scenario.actors.present[f])
        ts = int(scenario.timestamps_ns[f])
        at = real.at(ts)
        row_of = {str(u): i for i, u in enumerate(at.track_uuid)}
        sel = np.flatnonzero(scenario.actors.category[present] == category)
        counts = count_points_in_boxes_3d(sweep.xyz_m, ego_boxes[sel])
        for j, c in zip(sel, counts):
            rng_m.append(float(np.hypot(*ego_boxes[j, :2])))
            sim_c.append(int(c))
            real_c.append(int(at.num_interior_pts[row_of[str(scenario.actors.track_uuid[present[j]])]]))
        if f in sweep_frames:
            real_sweep = log.sweep(sweep_frames[f])
            is_vehicle = np.isin(at.category, VEHICLE_CATEGORIES)
            vehicles, vehicle_counts = at.ego_boxes[is_vehicle], at.num_interior_pts[is_vehicle]
            cars = at.ego_boxes[at.category == category]
            real_counts = at.num_interior_pts[at.category == category]
            sweeps.append(
                SweepCounts(
                    ts,
                    log.log_id,
                    range_histogram(sweep.xyz_m),
                    range_histogram(real_sweep.xyz_m),
                    intensity_by_surface(sweep, vehicles),
                    intensity_by_surface(real_sweep, vehicles),
                    elevation_bands(sweep),
                    elevation_bands(real_sweep),
                    vehicle_returns(sweep.xyz_m, cars, real_counts),
                    vehicle_returns(real_sweep.xyz_m, cars, real_counts),
                    returns_above(sweep.xyz_m, vehicles, vehicle_counts),
                    returns_above(real_sweep.xyz_m, vehicles, vehicle_counts),
                    side_profile(sweep.xyz_m, cars, real_counts),
                    side_profile(real_sweep.xyz_m, cars, real_counts),
                )
            )
    return BoxCounts(np.array(rng_m), np.array(sim_c), np.array(real_c)), sweeps


def merge(counts: list[BoxCounts]) -> BoxCounts:
    return BoxCounts(*(np.concatenate([getattr(c, f) for c in counts]) for f in ("range_m", "sim", "real")))


def binned_medians(counts: BoxCounts) -> list[tuple[float, float, int, float, float]]:
    """Per range bin: (lo, hi, n, median sim, median real)."""
    rows = []
    for lo, hi in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:]):
        m = (counts.range_m >= lo) & (counts.range_m < hi)
        if m.any():
            rows.append(
                (lo, hi, int(m.sum()), float(np.median(counts.sim[m])), float(np.median(counts.real[m])))
            )
    return rows


def _bin_name(lo: float, hi: float) -> str:
    return f"{lo:.0f}+ m" if np.isinf(hi) else f"{lo:.0f}-{hi:.0f} m"


def realism_report(
    root_url: str, rig: LidarRig, seed: int = 0, frame_step: int = 1, world: bool = True
) -> str:
    """Markdown tables: per-range-bin vehicle point counts sim vs real, Spearman's rho, and per real
    sweep the points per sweep and the range histogram, sim vs real."""
    counts, sweeps = [], []
    for log_id in list_logs(root_url):
        c, s = compare_log(AV2Log.open(root_url, log_id), rig, seed, frame_step, world=world)
        counts.append(c)
        sweeps.extend(s)
    allc = merge(counts)
    lines = [f"### seed {seed}{'' if world else ' (no static world: cuboids only, flat ground)'}", ""]
    lines += ["| range | boxes | median sim | median real | sim/real |", "|---|---|---|---|---|"]
    for lo, hi, n, ms, mr in binned_medians(allc):
        ratio = f"{ms / mr:.2f}" if mr > 0 else "n/a"
        lines.append(f"| {_bin_name(lo, hi)} | {n} | {ms:.1f} | {mr:.1f} | {ratio} |")
    lines += [
        "",
        f"Spearman rho over {len(allc.sim)} REGULAR_VEHICLE boxes: {spearman_rho(allc.sim, allc.real):.3f}",
        "",
    ]
    header = " | ".join(_bin_name(lo, hi) for lo, hi in zip(RANGE_BINS_M[:-1], RANGE_BINS_M[1:]))
    lines += [f"| sweep | points sim/real | {header} |", "|---|---|" + "---|" * (len(RANGE_BINS_M) - 1)]
    for s in sweeps:
        cells = " | ".join(f"{a / max(b, 1):.2f}" for a, b in zip(s.sim_hist, s.real_hist))
        total = f"{s.sim_hist.sum()}/{s.real_hist.sum()} = {s.sim_hist.sum() / s.real_hist.sum():.2f}"
        lines.append(f"| {s.log_id[:8]} {s.timestamp_ns} | {total} | {cells} |")
    lines.append("")
    lines.append("(range-histogram cells are sim/real point counts per bin)")
    lines += [
        "",
        _intensity_table(sweeps),
        "",
        _bands_table(sweeps),
        "",
        _shape_table(sweeps),
        "",
        _above_table(sweeps),
        "",
        _profile_table(sweeps),
    ]
    return "\n".join(lines) + "\n"


def _intensity_table(sweeps: list[SweepCounts]) -> str:
    bins = [_bin_name(lo, hi) for lo, hi in zip(INTENSITY_RANGE_BINS_M[:-1], INTENSITY_RANGE_BINS_M[1:])]
    lines = [
        "| sweep | surface | " + " | ".join(bins) + " |",
        "|---|---|" + "---|" * len(bins),
    ]

    def cell(v: np.ndarray) -> str:
        return "-" if np.isnan(v).any() else f"{v[0]:.0f} / {v[1]:.0f}"

    for s in sweeps:
        for i, name in enumerate(SURFACES):
            cells = " | ".join(
                f"{cell(s.sim_intensity[i, j])} vs {cell(s.real_intensity[i, j])}" for j in range(len(bins))
            )
            lines.append(f"| {s.log_id[:8]} {s.timestamp_ns} | {name} | {cells} |")
    lines.append("")
    lines.append("(intensity cells: median / 90th percentile, simulated vs real)")
    return "\n".join(lines)


def _bands_table(sweeps: list[SweepCounts]) -> str:
    bands = [f"{lo:+.0f}..{hi:+.0f} deg" for lo, hi in zip(ELEVATION_BANDS_DEG[:-1], ELEVATION_BANDS_DEG[1:])]
    lines = ["| sweep | " + " | ".join(bands) + " |", "|---|" + "---|" * len(bands)]
    for s in sweeps:
        cells = " | ".join(f"{a / max(b, 1):.2f}" for a, b in zip(s.sim_bands, s.real_bands))
        lines.append(f"| {s.log_id[:8]} {s.timestamp_ns} | {cells} |")
    lines.append("")
    lines.append("(return pattern: sim/real points per laser elevation band)")
    return "\n".join(lines)


def _shape_table(sweeps: list[SweepCounts]) -> str:
    sim = np.concatenate([s.sim_shape for s in sweeps]) if sweeps else np.zeros((0, len(SHAPE_COLUMNS)))
    real = np.concatenate([s.real_shape for s in sweeps]) if sweeps else np.zeros((0, len(SHAPE_COLUMNS)))

    def cell(v: np.ndarray) -> str:
        return f"{np.nanmedian(v):.2f} ({int(np.isfinite(v).sum())})" if np.isfinite(v).any() else "-"

    lines = ["| vehicle returns (median over vehicles) | sim | real |", "|---|---|---|"]
    for k, name in enumerate(SHAPE_COLUMNS):
        lines.append(f"| {name} | {cell(sim[:, k])} | {cell(real[:, k])} |")
    lines.append("")
    lines.append(
        f"(REGULAR_VEHICLE cuboids with >= {SHAPE_MIN_POINTS} real returns within {SHAPE_MAX_RANGE_M:.0f} m"
        " at the real sweeps, the same cuboids in both; returns above their lowest 0.25 m; (n) vehicles)"
    )
    return "\n".join(lines)


def _above_table(sweeps: list[SweepCounts]) -> str:
    def cells(key: str) -> list[str]:
        a = np.concatenate([getattr(s, key) for s in sweeps]) if sweeps else np.zeros((0, 2))
        out = []
        for lo, hi in zip(ABOVE_RANGE_BINS_M[:-1], ABOVE_RANGE_BINS_M[1:]):
            k = (a[:, 0] >= lo) & (a[:, 0] < hi)
            out.append(f"{(a[k, 1] >= ABOVE_HIT).mean():.2f} ({int(k.sum())})" if k.any() else "-")
        return out

    bins = [_bin_name(lo, hi) for lo, hi in zip(ABOVE_RANGE_BINS_M[:-1], ABOVE_RANGE_BINS_M[1:])]
    lines = ["| vehicles with structure above | " + " | ".join(bins) + " |", "|---|" + "---|" * len(bins)]
    lines.append("| sim | " + " | ".join(cells("sim_above")) + " |")
    lines.append("| real | " + " | ".join(cells("real_above")) + " |")
    lines.append("")
    lines.append(
        f"(share of vehicle cuboids with >= {ABOVE_MIN_POINTS} real returns that have >= {ABOVE_HIT} returns"
        f" {ABOVE_COLUMN_M[0]:.1f}-{ABOVE_COLUMN_M[1]:.1f} m over their roof, at the real sweeps; (n) vehicles)"
    )
    return "\n".join(lines)


def _profile_table(sweeps: list[SweepCounts]) -> str:
    lines = [
        "| returns across a side-on vehicle's width | "
        + " | ".join(f"{k + 1}/{PROFILE_BINS}" for k in range(PROFILE_BINS))
        + " | vehicles |",
        "|---|" + "---|" * (PROFILE_BINS + 1),
    ]
    for name, key in (("sim", "sim_profile"), ("real", "real_profile")):
        a = np.concatenate([getattr(s, key) for s in sweeps]) if sweeps else np.zeros((0, PROFILE_BINS))
        cells = [f"{v:.2f}" for v in a.mean(axis=0)] if len(a) else ["-"] * PROFILE_BINS
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {len(a)} |")
    lines.append("")
    lines.append(
        f"(REGULAR_VEHICLE cuboids with >= {PROFILE_MIN_POINTS} real returns {PROFILE_RANGE_M[0]:.0f}-"
        f"{PROFILE_RANGE_M[1]:.0f} m away, seen from the side, at the real sweeps: the mean share of a"
        " vehicle's returns in each slice of its width, the far side first, the visible side last)"
    )
    return "\n".join(lines)
