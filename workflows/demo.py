"""``labelformer demo`` (``make demo``): the product end to end on the embedded default.

simulate   a few fresh labelled snippets (seeds never used in training)
autolabel  the shipped CPU checkpoints of the domain on local Ray (the labels ignored),
           the first stage's boxes committed beside the refined ones
evaluate   both against the simulator's ground truth -> the table init vs refined
plots      per plotted snippet one whole sweep from above (all points, ground truth, initial and
           refined boxes) and close-ups of a few tracks; report.md shows them inline
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

from labelformer_core.evaluation.evaluate import EvalConfig, evaluate, format_report
from labelformer_core.evaluation.plots import plot_scene_bev, plot_tracks_bev
from labelformer_core.io.labelled_dataset import labelled_logs
from labelformer_core.refinement.refine import RefinerChoice
from workflows.autolabel import AutolabelConfig, run_autolabel
from workflows.ray_env import RayConfig, StageResources
from workflows.simulate import SimulateConfig, run_simulate

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DemoConfig:
    """Simulate fresh snippets, auto-label them with the shipped checkpoints, evaluate, plot."""

    output: str = "demo_out"
    moved_keys: ClassVar[dict[str, str]] = {"out": "output"}
    domain: Literal["urban", "highway"] = "urban"
    num_snippets: int = 4
    duration_s: float = 15.0
    seed: int = 7000  # training used 100-119, validation 900-905
    refiner: RefinerChoice = field(default_factory=RefinerChoice)
    detect: StageResources = field(default_factory=lambda: StageResources(num_actors=2))
    plots: int = 2  # snippets to plot
    ray: RayConfig = field(default_factory=RayConfig)


def run_demo(cfg: DemoConfig) -> str:
    out = Path(cfg.output).resolve()
    raw, labels, initial = str(out / "snippets"), str(out / "labels"), str(out / "initial")
    run_simulate(
        SimulateConfig(
            output=raw,
            preset=cfg.domain,
            num_snippets=cfg.num_snippets,
            seed=cfg.seed,
            duration_s=cfg.duration_s,
            ray=cfg.ray,
        )
    )
    manifest = run_autolabel(
        AutolabelConfig(
            input=raw,
            output=labels,
            initial_output=initial,
            domain=cfg.domain,
            refiner=cfg.refiner,
            detect=cfg.detect,
            ray=cfg.ray,
        )
    )
    failed = [r.log_id for r in manifest if not r.ok]
    if failed:
        raise RuntimeError(f"autolabel failed on {failed}: see {labels}/manifest.parquet")
    report = [
        f"# Demo: {cfg.num_snippets} fresh simulated {cfg.domain} snippets, auto-labelled with "
        f"`{cfg.refiner.path(cfg.domain) if cfg.refiner.method != 'none' else 'no refiner'}`",
        "",
        format_report(evaluate(initial, raw, EvalConfig()), "initial (first stage)"),
        format_report(evaluate(labels, raw, EvalConfig()), f"refined ({cfg.refiner.method})"),
    ]
    sets = {"initial": initial, "refined": labels}
    for log_id in labelled_logs(labels).logs[: cfg.plots]:
        scene = plot_scene_bev(raw, sets, log_id, out / "plots" / f"{log_id}_scene.png")
        tracks = plot_tracks_bev(raw, sets, log_id, out / "plots" / f"{log_id}.png")
        report += ["", f"## {log_id}", ""]
        report += [f"![{png.stem}]({png.relative_to(out)})" for png in (scene, tracks)]
    text = "\n".join(report) + "\n"
    (out / "report.md").write_text(text)
    return text
