"""Auto-labelling throughput: N simulated snippets end to end, the Ray pipeline against the same
stages in one process (no Ray), on the same input and checkpoints.

    python benchmarks/autolabel_throughput.py [--snippets 20] [--duration-s 15] [--data out/bench/snippets]
        [--detect-actors 1] [--refine-actors 1] [--threads 1] [--refine-threads N] [--max-trim-frames N]
        [--mirror-average] [--detector CHECKPOINT]

Prints seconds per snippet per stage (from the manifests), the wall time of each run and the ratio
Ray / in-process; for the Ray run also the steady rate, the time between the first and the last
snippet's commit record over the snippets between them (what a long job sees: a short run's wall
time holds the pipeline's fill, the first snippet detected before any refinement starts, and its
drain). Both runs give each stage ``--threads`` torch threads (the refine stage
``--refine-threads``, where given); the Ray run overlaps the
stages across its actor pools, the in-process run does one snippet after the other.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import shutil
import time
from pathlib import Path

import numpy as np

from labelformer_core.detection.infer import DetectorChoice
from labelformer_core.io import list_logs
from labelformer_core.io.labelled_dataset import ManifestRow
from labelformer_core.io.schemas import COMMIT_RECORD_FILE
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.tracking.tracker import TrackerConfig
from workflows.autolabel import AutolabelConfig, autolabel_in_process, run_autolabel
from workflows.ray_env import RayConfig, StageResources, init_ray
from workflows.simulate import SimulateConfig, run_simulate


def per_stage(manifest: list[ManifestRow]) -> str:
    ok = [r for r in manifest if r.ok]
    return (
        ", ".join(
            f"{k.removeprefix('seconds_')} {np.mean([getattr(r, k) for r in ok]):.2f} s"
            for k in ("seconds_detect", "seconds_refine", "seconds_write")
        )
        + f" per snippet ({len(ok)}/{len(manifest)} ok, {sum(r.n_tracks for r in ok)} tracks)"
    )


def steady_seconds_per_snippet(output: str, log_ids: list[str]) -> float | None:
    """(last - first commit record time) / (snippets - 1), from the records' modification times."""
    stamps = sorted(os.path.getmtime(Path(output) / log_id / COMMIT_RECORD_FILE) for log_id in log_ids)
    return (stamps[-1] - stamps[0]) / (len(stamps) - 1) if len(stamps) > 1 else None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--snippets", type=int, default=20)
    ap.add_argument("--duration-s", type=float, default=15.0)
    ap.add_argument("--data", default="out/bench/snippets")
    ap.add_argument("--out", default="out/bench")
    ap.add_argument("--seed", type=int, default=8000)
    ap.add_argument("--detect-actors", type=int, default=1)
    ap.add_argument("--refine-actors", type=int, default=1)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--refine-threads", type=int, default=None, help="the refine actors' threads (default: --threads)"
    )
    ap.add_argument("--ray-only", action="store_true", help="skip the in-process reference run")
    ap.add_argument(
        "--max-trim-frames",
        type=int,
        default=None,
        help="tracker.stitch.max_trim_frames (default: the tracker's)",
    )
    ap.add_argument(
        "--mirror-average", action="store_true", help="refiner.mirror_average=true (each track refined twice)"
    )
    ap.add_argument("--detector", default="", help="detector.checkpoint (default: the shipped one)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    ray_cfg = RayConfig()
    if not Path(args.data).is_dir() or len(list_logs(args.data)) < args.snippets:
        run_simulate(
            SimulateConfig(
                output=args.data,
                num_snippets=args.snippets,
                seed=args.seed,
                duration_s=args.duration_s,
                ray=ray_cfg,
            )
        )
    tracker = TrackerConfig()
    if args.max_trim_frames is not None:
        tracker = dataclasses.replace(
            tracker, stitch=dataclasses.replace(tracker.stitch, max_trim_frames=args.max_trim_frames)
        )
    base = AutolabelConfig(
        input=args.data,
        tracker=tracker,
        detect=StageResources(num_actors=args.detect_actors, threads_per_actor=args.threads),
        refine=StageResources(
            num_actors=args.refine_actors, threads_per_actor=args.refine_threads or args.threads
        ),
        detector=DetectorChoice(checkpoint=args.detector),
        refiner=RefinerChoice(mirror_average=args.mirror_average),
        ray=ray_cfg,
    )
    for run in ("in_process", "ray"):  # fresh outputs: a rerun must not skip committed snippets
        shutil.rmtree(f"{args.out}/{run}", ignore_errors=True)
    t0 = time.perf_counter()
    ref = (
        []
        if args.ray_only
        else autolabel_in_process(dataclasses.replace(base, output=f"{args.out}/in_process"))
    )
    t_ref = time.perf_counter() - t0
    t0 = time.perf_counter()
    init_ray(ray_cfg)  # started before the timed run; its start-up is reported on its own
    t_start = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = run_autolabel(dataclasses.replace(base, output=f"{args.out}/ray"))
    t_ray = time.perf_counter() - t0
    print(f"{len(got)} snippets of {args.duration_s:g} s")
    if ref:
        print(f"in-process: {t_ref:.1f} s wall ({t_ref / len(ref):.2f} s per snippet); {per_stage(ref)}")
    print(
        f"ray ({args.detect_actors} detect + {args.refine_actors} refine actors): {t_ray:.1f} s wall "
        f"({t_ray / len(got):.2f} s per snippet; Ray start-up {t_start:.1f} s more); {per_stage(got)}"
    )
    steady = steady_seconds_per_snippet(f"{args.out}/ray", [r.log_id for r in got if r.ok])
    if steady is not None:
        print(f"ray steady rate: {steady:.2f} s per snippet (first to last commit record)")
    if ref:
        print(f"ratio ray / in-process wall: {t_ray / t_ref:.3f}")
        stage = {
            k: np.mean([getattr(r, k) for r in got]) / np.mean([getattr(r, k) for r in ref])
            for k in ("seconds_detect", "seconds_refine")
        }
        print(
            "ratio ray / in-process per stage (the cost of running a stage in an actor beside the other): "
            + ", ".join(f"{k.removeprefix('seconds_')} {v:.3f}" for k, v in stage.items())
        )


if __name__ == "__main__":
    main()
