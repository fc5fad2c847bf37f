"""Refinement speed: ms per track (150 frames) for the LabelFormer `cpu` and `paper` configs (and the
baselines' `cpu` configs), GFLOP per track, and the GFLOP/s achieved against this machine's measured
matmul and conv throughput.

    python benchmarks/refiner_speed.py [--threads 2] [--frames 150] [--points 300] [--repeats 3]
        [--models labelformer:cpu labelformer:paper auto4d:cpu 3dal:cpu] [--breakdown]

``--breakdown`` splits each model's time into its point encoders' points-to-pillars part (per point and
voxel: grows with the points each frame's window holds), their BEV CNN (per frame, nearly fixed), and the
rest (box encoders, attention, heads): where a windowed refiner's extra cost goes.

The track is a car driving past with points on its two visible sides (``--points`` per frame).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from labelformer_core.config import to_dict
from labelformer_core.refinement.batch import collate
from labelformer_core.refinement.methods import build_refiner, refiner_config
from labelformer_core.refinement.point_encoder import PointEncoder
from labelformer_core.refinement.refine import for_inference


def synthetic_track(m: int, n_points: int, rng: np.random.Generator) -> tuple[np.ndarray, list[np.ndarray]]:
    boxes = np.zeros((m, 7))
    boxes[:, 0] = np.linspace(-0.5 * m, 0.5 * m, m) * 0.2
    boxes[:, 2:6] = (0.75, 4.6, 1.9, 1.5)
    pts = []
    for i, b in enumerate(boxes):
        along = rng.uniform(-b[3] / 2, b[3] / 2, n_points)
        xyz = np.c_[b[0] + along, np.full(n_points, b[4] / 2), rng.uniform(0, b[5], n_points)]
        pts.append(np.c_[xyz, np.full(n_points, (i - m // 2) * 0.1)].astype(np.float32))
    return boxes, pts


def peak_gflops(repeats: int = 5) -> tuple[float, float]:
    """(matmul, 3x3 conv) GFLOP/s on this machine at the current thread count (the conv: the faster of
    the channels-first and channels-last layouts)."""
    a, b = torch.randn(2048, 2048), torch.randn(2048, 2048)
    with torch.inference_mode():
        a @ b
        t0 = time.perf_counter()
        for _ in range(repeats):
            a @ b
        mm = 2 * 2048**3 * repeats / (time.perf_counter() - t0) / 1e9
        cv = 0.0
        for layout in (torch.contiguous_format, torch.channels_last):
            conv = torch.nn.Conv2d(128, 128, 3, padding=1, bias=False).to(memory_format=layout).eval()
            x = torch.randn(8, 128, 64, 64).to(memory_format=layout)
            conv(x)
            t0 = time.perf_counter()
            for _ in range(repeats):
                conv(x)
            cv = max(cv, 2 * 8 * 128 * 128 * 9 * 64 * 64 * repeats / (time.perf_counter() - t0) / 1e9)
    return mm, cv


class EncoderTimer:
    """Wall time spent in every PointEncoder of ``model``: in total, and in its points -> pillars step."""

    def __init__(self, model: torch.nn.Module) -> None:
        self.encoder_s = self.pillars_s = 0.0
        for enc in (m for m in model.modules() if isinstance(m, PointEncoder)):
            enc.forward = self._timed(enc.forward, "encoder_s")
            enc.pillars = self._timed(enc.pillars, "pillars_s")

    def _timed(self, fn, attr: str):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            setattr(self, attr, getattr(self, attr) + time.perf_counter() - t0)
            return out

        return wrapper


def breakdown(model: torch.nn.Module, batch, repeats: int) -> str:
    timer = EncoderTimer(model)
    with torch.inference_mode():
        t0 = time.perf_counter()
        for _ in range(repeats):
            model(batch)
        total = (time.perf_counter() - t0) / repeats
    bev, enc = timer.pillars_s / repeats, timer.encoder_s / repeats
    return (
        f"    points -> pillars {1e3 * bev:7.1f} ms ({100 * bev / total:.0f} %), BEV CNN {1e3 * (enc - bev):7.1f} ms "
        f"({100 * (enc - bev) / total:.0f} %), rest {1e3 * (total - enc):7.1f} ms ({100 * (total - enc) / total:.0f} %)"
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--points", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--models", nargs="+", default=["labelformer:cpu", "labelformer:paper"])
    ap.add_argument("--breakdown", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    mm, cv = peak_gflops()
    print(f"machine ({args.threads} threads): matmul {mm:.1f} GFLOP/s, 3x3 conv {cv:.1f} GFLOP/s")
    boxes, pts = synthetic_track(args.frames, args.points, np.random.default_rng(0))
    batch = collate([boxes], [pts])
    for name in args.models:
        method, size = name.split(":")
        cfg = refiner_config(method, size)
        if method == "3dal":  # an untrained classifier routes at random: time the windowed dynamic branch
            cfg = dataclasses.replace(cfg, dynamic_only=True)
        model = for_inference(build_refiner({"method": method, **to_dict(cfg)}))  # as load_refiner serves it
        with torch.inference_mode(), FlopCounterMode(display=False) as fc:
            model(batch)
        gflop = fc.get_total_flops() / 1e9
        times = []
        with torch.inference_mode():
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                model(batch)
                times.append(time.perf_counter() - t0)
        t = float(np.median(times))
        params = sum(p.numel() for p in model.parameters()) / 1e6
        print(
            f"{name:18s}: {1e3 * t:8.1f} ms per {args.frames}-frame track, {gflop:7.1f} GFLOP per track, "
            f"{gflop / t:6.1f} GFLOP/s achieved ({100 * gflop / t / cv:.0f} % of conv peak), {params:.2f} M params"
        )
        if args.breakdown:
            print(breakdown(model, batch, args.repeats))


if __name__ == "__main__":
    main()
