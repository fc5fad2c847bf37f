"""Detector speed: ms per frame (forward + decode) and GFLOP per frame for the weak and strong configs,
each with its heights above the local ground (``ground_window_m``, the configs' default) and without.

    python benchmarks/detector_speed.py [--threads 2] [--frames 10]

Runs on a simulated urban snippet (9-frame input as in training); GFLOP counted by
torch.utils.flop_counter over one forward pass.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from labelformer_core.detection.inputs import SweepCache, multi_frame_points
from labelformer_core.detection.pointpillars import PointPillars, decode, detector_config
from labelformer_core.io import AV2Log
from labelformer_core.sim import simulate_snippet


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    with tempfile.TemporaryDirectory() as d:
        simulate_snippet(d, "bench", 0, duration_s=(args.frames + 8) / 10)
        log = AV2Log.open(d, "bench")
        runs = [(n, w) for n in ("weak", "strong") for w in (detector_config(n).ground_window_m, 0.0)]
        ms = {}
        for name, window in runs:
            cfg = dataclasses.replace(detector_config(name), ground_window_m=window)
            model = PointPillars(cfg).fused()  # the inference path: BN folded, as load_detector returns it
            cache = SweepCache(log)
            inputs = [multi_frame_points(cache, f, cfg) for f in range(4, 4 + args.frames)]
            with torch.no_grad(), FlopCounterMode(display=False) as fc:
                model(inputs[0], torch.zeros(len(inputs[0]), dtype=torch.long), 1)
            gflop = fc.get_total_flops() / 1e9
            times = []
            with torch.inference_mode():
                for pts in inputs:
                    t0 = time.perf_counter()
                    heat, reg = model(pts, torch.zeros(len(pts), dtype=torch.long), 1)
                    decode(heat, reg, cfg)
                    times.append(time.perf_counter() - t0)
            t_in = time.perf_counter()
            cache2 = SweepCache(log)
            for f in range(4, 4 + args.frames):
                multi_frame_points(cache2, f, cfg)
            t_in = (time.perf_counter() - t_in) / args.frames
            ms[name, window] = 1e3 * np.median(times[1:])
            print(
                f"{name:6s} (ground window {window:g} m): grid {cfg.grid_hw[1]}x{cfg.grid_hw[0]} @ {cfg.pillar_m} m, {np.mean([len(p) for p in inputs]):,.0f} points/frame, "
                f"{gflop:.2f} GFLOP/frame, forward+decode {1e3 * np.median(times[1:]):.1f} ms/frame, input assembly {1e3 * t_in:.1f} ms/frame "
                f"({args.threads} threads), {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M params"
            )
        for name in ("weak", "strong"):
            w = detector_config(name).ground_window_m
            print(f"{name}: forward+decode with / without the local ground {ms[name, w] / ms[name, 0.0]:.3f}")


if __name__ == "__main__":
    main()
