"""Training cost per refiner and stage: seconds per optimizer step on real first-stage tracks, with the
shipped training settings (batch of 8 length-bucketed tracks, augmentation on), and each stage's
ratio to LabelFormer's step, measured in one run.

    python benchmarks/refiner_train_step.py out/fs/highway-train-weak [--steps 20] [--threads 2]
        [--methods labelformer labelformer-static-points labelformer-no-motion auto4d 3dal 3dal-dynamic-only]

(``labelformer-static-points``: LabelFormer with ``static_points_window=5``, a parked car's frames
seeing their neighbours' points; ``labelformer-no-motion``: with ``motion_frames=()``, the box
encoder without the track's velocity, as the paper.)

This is what sets the baselines' step counts so that every refiner of a domain trains for the same
wall time as LabelFormer did (the budget rule of the comparison, `docs/design.md`).
The first ``--warmup`` steps of each stage are not timed.
"""

from __future__ import annotations

import argparse
import dataclasses

import torch

from labelformer_core.config import to_dict
from labelformer_core.refinement.methods import build_refiner, refiner_config
from labelformer_core.refinement.train import (
    RefinerTrainConfig,
    train_refiner,
    training_stages,
    true_positive_tracks,
)
from labelformer_core.tracks import list_track_logs, read_track_rows
from labelformer_core.training import OptimSettings

VARIANTS = {  # benchmark name -> (method, its config's departures from the cpu config)
    "3dal-dynamic-only": ("3dal", {"dynamic_only": True}),
    "labelformer-static-points": ("labelformer", {"static_points_window": 5}),
    "labelformer-no-motion": ("labelformer", {"motion_frames": ()}),
}


def model_for(name: str) -> torch.nn.Module:
    method, changes = VARIANTS.get(name, (name, {}))
    cfg = dataclasses.replace(refiner_config(method, "cpu"), **changes)
    return build_refiner({"method": method, **to_dict(cfg)})


def stage_step_seconds(model: torch.nn.Module, rows: list, steps: int, warmup: int) -> dict[int, float]:
    """Seconds per step of each stage, from the elapsed times the training loop reports."""
    reports: dict[int, list[tuple[int, float]]] = {}

    def report(metrics: dict, state: dict | None) -> None:
        reports.setdefault(int(metrics["stage"]), []).append((int(metrics["step"]), metrics["elapsed_s"]))

    cfg = RefinerTrainConfig(
        max_steps=(steps + warmup) * len(training_stages(model)), lr=5e-4, warmup_steps=10
    )
    train_refiner(model, rows, cfg, report)
    out = {}
    for stage, points in reports.items():
        points = sorted(set(points))
        (s0, t0), (s1, t1) = min(points, key=lambda p: abs(p[0] - warmup)), points[-1]
        if s1 <= s0:  # one report only: nothing timed between two of them
            raise SystemExit(
                f"stage {stage}: the loop reports every {OptimSettings.report_every_steps} steps; "
                f"--warmup {warmup} and --steps {steps} must each be at least that"
            )
        out[stage] = (t1 - t0) / (s1 - s0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("tracks_dir")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--warmup", type=int, default=20)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--methods", nargs="+", default=["labelformer", "auto4d", "3dal", "3dal-dynamic-only"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rows = [r for lid in list_track_logs(args.tracks_dir) for r in read_track_rows(args.tracks_dir, lid)]
    rows = true_positive_tracks(rows)
    print(f"{len(rows)} true-positive tracks from {args.tracks_dir}, {args.threads} threads")
    base = None
    print("| method | stage | s per step | x LabelFormer |")
    print("|---|---|---|---|")
    for name in args.methods:
        model = model_for(name)
        stages = [s.name for s in training_stages(model)]
        per_stage = stage_step_seconds(model, rows, args.steps, args.warmup)
        for stage, sec in sorted(per_stage.items()):
            base = sec if name == "labelformer" and base is None else base
            ratio = f"{sec / base:.2f}" if base else ""
            print(f"| {name} | {stages[stage]} | {sec:.2f} | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
