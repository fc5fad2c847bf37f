"""Rotated BEV IoU throughput: this project's vectorised clipping vs shapely, on the same pairs.

    python benchmarks/iou.py [--pairs 100000] [--repeats 3]

Shapely is timed twice: intersection + areas on prebuilt polygons (its best case), and including
building the polygons (what a caller holding box arrays pays). Prints pairs/s and the ratios.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import shapely

from labelformer_core.geometry import bev_iou_pairs, box_corners_bev


def _best(fn, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)

    def boxes(n):
        return np.c_[rng.uniform(-3, 3, (n, 2)), rng.uniform(0.5, 6, (n, 2)), rng.uniform(-np.pi, np.pi, n)]

    a, b = boxes(args.pairs), boxes(args.pairs)
    bev_iou_pairs(a[:100], b[:100])  # warm-up
    t_ours, ours = _best(lambda: bev_iou_pairs(a, b), args.repeats)
    pa, pb = shapely.polygons(box_corners_bev(a)), shapely.polygons(box_corners_bev(b))
    area = a[:, 2] * a[:, 3] + b[:, 2] * b[:, 3]

    def shapely_prebuilt():
        inter = shapely.area(shapely.intersection(pa, pb))
        return inter / (area - inter)

    def shapely_full():
        qa, qb = shapely.polygons(box_corners_bev(a)), shapely.polygons(box_corners_bev(b))
        inter = shapely.area(shapely.intersection(qa, qb))
        return inter / (area - inter)

    t_sp, ref = _best(shapely_prebuilt, args.repeats)
    t_sf, _ = _best(shapely_full, args.repeats)
    print(
        f"pairs: {args.pairs}, overlapping: {(ref > 0).mean():.1%}, max |ours - shapely| = {np.abs(ours - ref).max():.2e}"
    )
    print(f"ours (torch, float64)           {args.pairs / t_ours:12,.0f} pairs/s")
    print(
        f"shapely, prebuilt polygons      {args.pairs / t_sp:12,.0f} pairs/s   ratio ours/shapely {t_sp / t_ours:.2f}x"
    )
    print(
        f"shapely, incl. building polygons {args.pairs / t_sf:11,.0f} pairs/s   ratio ours/shapely {t_sf / t_ours:.2f}x"
    )


if __name__ == "__main__":
    main()
