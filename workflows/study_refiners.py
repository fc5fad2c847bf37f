"""``labelformer study-refiners``: the paper's comparison (Table 1, supp. Table 2, Fig. 3) on fresh
validation logs: for each domain x first-stage detector, the initialisation and every refiner
(refined with ``labelformer refine``, scored with ``labelformer evaluate``), and each refiner's
time per track measured in this process, one track at a time, on the same tracks for every method.

Each finished (setting, method) leaves ``<out>/<domain>-<first_stage>/<method>.result.json`` with its
report and the settings it ran with (the checkpoint's digest among them); a rerun with the same
settings reuses it, so adding a method or retraining one checkpoint redoes only what changed.
The timing is always remeasured (it is meaningful only within one run).
"""

from __future__ import annotations

import json
import logging
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

import torch

from labelformer_core.evaluation.evaluate import EvalConfig, evaluate
from labelformer_core.evaluation.metrics import RECALL_THRESHOLDS
from labelformer_core.evaluation.tables import table_header
from labelformer_core.io.fs import write_text_atomic
from labelformer_core.provenance import file_digest
from labelformer_core.refinement.refine import RefinerChoice, time_per_track_ms
from labelformer_core.tracks import list_track_logs, read_track_rows
from workflows.ray_env import RayConfig
from workflows.refine import RefineConfig, run_refine
from workflows.study_results import store_report, stored_report

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Setting:
    """One validation setting: a domain's validation logs refined from one first stage."""

    domain: Literal["urban", "highway"] = "urban"  # picks the shipped checkpoints <method>_<domain>.pt
    first_stage: str = "weak"  # a name for the first stage (detector) that made val_tracks
    val_tracks: str = ""  # `labelformer first-stage track_rows=true` output of the validation logs
    truth: str = ""  # the validation logs
    moved_keys: ClassVar[dict[str, str]] = {"detector": "first_stage"}


@dataclass(frozen=True)
class StudyRefinersConfig:
    """Compare init / Auto4D / 3DAL / LabelFormer on each setting; write the tables to ``report``."""

    settings: tuple[Setting, ...] = ()
    methods: tuple[str, ...] = ("none", "auto4d", "3dal", "labelformer")
    models_dir: str = ""  # "": the shipped checkpoints
    output: str = "out/study_refiners"
    moved_keys: ClassVar[dict[str, str]] = {"out": "output"}
    report: str = "reports/refiners.md"
    timing_tracks: int = 40  # the first tracks of the first setting of each domain, for every method
    timing_threads: int = 2
    ray: RayConfig = field(default_factory=RayConfig)


def _row(name: str, s: dict, init: dict | None) -> str:
    cells = [f"{100 * s['mean_iou']:.2f}"] + [f"{100 * s[f'rc@{t}']:.2f}" for t in RECALL_THRESHOLDS]
    gain = "" if init is None else f"{100 * (s['mean_iou'] - init['mean_iou']):+.2f}"
    return f"| {name} | {s['n_tracks']} | " + " | ".join(cells) + f" | {gain} |"


def _timing(cfg: StudyRefinersConfig, setting: Setting) -> dict[str, float]:
    rows = []
    for log_id in list_track_logs(setting.val_tracks):
        rows += read_track_rows(setting.val_tracks, log_id)
        if len(rows) >= cfg.timing_tracks:
            break
    rows = rows[: cfg.timing_tracks]
    torch.set_num_threads(cfg.timing_threads)
    out = {}
    for method in cfg.methods:
        model = RefinerChoice(method, models_dir=cfg.models_dir).load(setting.domain)
        if model is not None:
            out[method] = time_per_track_ms(model, rows)
            logger.info("%s %s: %.1f ms per track", setting.domain, method, out[method])
    return out


def _refine_and_evaluate(cfg: StudyRefinersConfig, s: Setting, method: str) -> dict:
    """One method's evaluation report on one setting, or the stored one when nothing changed."""
    refiner = RefinerChoice(method, models_dir=cfg.models_dir, confidence="none")  # boxes compared
    settings = {
        "val_tracks": s.val_tracks,
        "truth": s.truth,
        "method": method,
        "checkpoint": None if method == "none" else file_digest(refiner.path(s.domain)),
        "static_max_travel_m": refiner.static_max_travel_m,
    }
    labels = Path(cfg.output) / f"{s.domain}-{s.first_stage}" / method
    result_path = labels.parent / f"{method}.result.json"
    done = stored_report(result_path, settings)
    if done is not None:
        logger.info("%s / %s %s: reusing %s", s.domain, s.first_stage, method, result_path)
        return done
    shutil.rmtree(labels, ignore_errors=True)
    run_refine(
        RefineConfig(input=s.val_tracks, output=str(labels), domain=s.domain, refiner=refiner, ray=cfg.ray)
    )
    report = evaluate(str(labels), s.truth, EvalConfig())
    store_report(result_path, settings, report)
    logger.info("%s / %s %s: mean IoU %.4f", s.domain, s.first_stage, method, report["overall"]["mean_iou"])
    return report


def run_study_refiners(cfg: StudyRefinersConfig) -> Path:
    if not cfg.settings:
        raise ValueError("study-refiners needs settings=[{domain, first_stage, val_tracks, truth}, ...]")
    for method in cfg.methods:
        RefinerChoice(method)  # an unknown method fails before any work
    results: dict[str, dict[str, dict]] = {}
    for s in cfg.settings:
        key = f"{s.domain} / {s.first_stage}"
        results[key] = {m: _refine_and_evaluate(cfg, s, m) for m in cfg.methods}
    timing = {}
    for s in cfg.settings:
        if s.domain not in timing:
            timing[s.domain] = _timing(cfg, s)
    path = Path(cfg.report)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(str(path), _tables(cfg, results, timing))
    write_text_atomic(
        str(path.with_suffix(".json")), json.dumps({"results": results, "ms_per_track": timing}, indent=1)
    )
    return path


def _tables(cfg: StudyRefinersConfig, results: dict, timing: dict) -> str:
    head = table_header(["method", "tracks", "mean IoU", *(f"RC@{t}" for t in RECALL_THRESHOLDS), "gain"])
    lines = [
        "# Refiners compared (paper Table 1, supp. Table 2, Fig. 3)",
        "",
        f"Reproduce: `labelformer study-refiners` with `configs/study_refiners.yaml` (checkpoints from `{cfg.models_dir or 'the shipped models/'}`)",
        "and, where they differ from its list, these settings (`settings=[...]`):",
        "",
        *(
            f"- `{{domain: {s.domain}, first_stage: {s.first_stage}, val_tracks: {s.val_tracks}, truth: {s.truth}}}`"
            for s in cfg.settings
        ),
        "",
        "Gain: mean IoU minus the initialisation's (points). Percentages. Every refiner as `labelformer autolabel`",
        f"runs it (a static track keeps one pose: `refiner.static_max_travel_m={RefinerChoice().static_max_travel_m:g}`), boxes scored by the tracker.",
    ]
    for part in ("overall", "static", "dynamic"):
        lines += ["", f"## {part}" + (" (Table 1)" if part == "overall" else " (supp. Table 2)")]
        for key, by_method in results.items():
            init = by_method.get("none", {}).get(part)
            lines += ["", f"### {key}", "", *head]
            lines += [_row(m, r[part], None if m == "none" else init) for m, r in by_method.items()]
    lines += ["", "## gain ratio: LabelFormer's mean-IoU gain over the best baseline's", ""]
    for key, by_method in results.items():
        if "none" in by_method and "labelformer" in by_method:
            init = by_method["none"]["overall"]["mean_iou"]
            gains = {m: r["overall"]["mean_iou"] - init for m, r in by_method.items() if m != "none"}
            base = max((g for m, g in gains.items() if m != "labelformer"), default=float("nan"))
            ratio = gains["labelformer"] / base if base > 0 else float("nan")
            lines.append(
                f"- {key}: LabelFormer {100 * gains['labelformer']:+.2f}, best baseline {100 * base:+.2f}, ratio {ratio:.2f}x"
            )
    lines += ["", f"## time per track (Fig. 3; one track at a time, {cfg.timing_threads} threads)", ""]
    lines += table_header(["domain", "method", "ms per track", "LabelFormer speed-up", "mean IoU"])
    for domain, ms in timing.items():
        key = next(k for k in results if k.startswith(f"{domain} /"))
        for method, t in ms.items():
            speed = f"{t / ms['labelformer']:.2f}x" if "labelformer" in ms else ""
            miou = 100 * results[key][method]["overall"]["mean_iou"]
            lines.append(f"| {domain} | {method} | {t:.1f} | {speed} | {miou:.2f} |")
    return "\n".join(lines) + "\n"
