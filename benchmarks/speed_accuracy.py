"""Speed against accuracy of auto-labelling configurations, measured in one run.

    python benchmarks/speed_accuracy.py [--data data/urban-val] [--snippets 6] [--threads 1]
        [--setup NAME DETECTOR_CKPT REFINER_METHOD REFINER_CKPT ...]

Each setup labels the same labelled snippets (their annotations are not read to label them) with
`labelformer autolabel`'s stages in one process, one snippet after the other, ``--threads`` torch
threads. Prints per snippet the seconds of each stage (from the manifest), the core-seconds in all,
what the default pipeline of two detect actors and one refine actor gives at best on two cores (the
larger of total / 2, both cores busy all the time, and the refine stage alone), and the labels'
accuracy against the truth (mean IoU, RC@0.8, AP@0.7). ``benchmarks/autolabel_throughput.py``
measures the pipeline's wall time itself. Without ``--setup``: the shipped urban default (``detector_urban.pt`` +
LabelFormer) and the strong detector + LabelFormer.
"""

from __future__ import annotations

import argparse
import logging
import shutil
from pathlib import Path

import numpy as np
import torch

from labelformer_core.detection.infer import DetectorChoice
from labelformer_core.evaluation.evaluate import evaluate
from labelformer_core.io import list_logs
from labelformer_core.refinement.refine import RefinerChoice
from workflows.autolabel import AutolabelConfig, autolabel_in_process
from workflows.ray_env import StageResources

DEFAULT_SETUPS = [
    [
        "default detector + LabelFormer cpu",
        "models/detector_urban.pt",
        "labelformer",
        "models/labelformer_urban.pt",
    ],
    [
        "strong detector + LabelFormer cpu",
        "models/detector_urban_strong.pt",
        "labelformer",
        "models/labelformer_urban.pt",
    ],
]
STAGES = ("seconds_detect", "seconds_refine", "seconds_write")


def subset(data: str, n: int, out: Path) -> str:
    """The first ``n`` logs of ``data`` (links, not copies) so every setup sees the same snippets."""
    logs = list_logs(data)[:n]
    if len(logs) < n:
        raise SystemExit(f"{data} has {len(logs)} logs, --snippets asks for {n}")
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    for log_id in logs:
        (out / log_id).symlink_to(Path(data, log_id).resolve(), target_is_directory=True)
    return str(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="data/urban-val")
    ap.add_argument("--snippets", type=int, default=6)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--out", default="out/bench/speed_accuracy")
    ap.add_argument("--setup", nargs=4, action="append", metavar=("NAME", "DETECTOR", "METHOD", "REFINER"))
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(args.threads)
    data = subset(args.data, args.snippets, Path(args.out) / "input")
    resources = StageResources(threads_per_actor=args.threads)
    lines = [
        "| setup | detect + group s | refine s | write s | core-s | 2 + 1 actors on 2 cores, best s | mean IoU | RC@0.8 | AP@0.7 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, (name, detector, method, refiner) in enumerate(args.setup or DEFAULT_SETUPS):
        out = Path(args.out) / f"setup{k}"
        shutil.rmtree(out, ignore_errors=True)  # a fresh output: nothing skipped as already committed
        cfg = AutolabelConfig(
            input=data,
            output=str(out),
            detector=DetectorChoice(checkpoint=detector),
            refiner=RefinerChoice(method, checkpoint=refiner),
            detect=resources,
            refine=resources,
        )
        manifest = autolabel_in_process(cfg)
        failed = [r.log_id for r in manifest if not r.ok]
        if failed:
            raise SystemExit(f"{name}: snippets failed: {failed}")
        sec = {s: float(np.mean([getattr(r, s) for r in manifest])) for s in STAGES}
        total = sum(sec.values())
        pipeline = max(total / 2, sec["seconds_refine"] + sec["seconds_write"])
        report = evaluate(str(out), args.data)
        o, ap = report["overall"], report["detection_ap"]
        lines.append(
            f"| {name} | {sec['seconds_detect']:.2f} | {sec['seconds_refine']:.2f} | {sec['seconds_write']:.2f} | "
            f"{total:.2f} | {pipeline:.2f} | {100 * o['mean_iou']:.2f} | {100 * o['rc@0.8']:.2f} | {100 * ap['ap@0.7']:.2f} |"
        )
        print(lines[-1], flush=True)
    print(f"\n{args.snippets} snippets of {args.data}, {args.threads} torch thread(s), per snippet:\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
