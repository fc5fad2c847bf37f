"""``labelformer study-refiners``: the paper's comparison (Table 1, supp. Table 2, Fig. 3) on fresh
validation logs: for each domain x first-stage detector, the initialisation and every refiner
(refined with ``labelformer refine``, scored with ``labelformer evaluate``), and each refiner's
time per track measured in this process, one track at a time, on the same tracks for every method.

Each finished (setting, method, seed) leaves ``<out>/<domain>-<first_stage>/<method>[-seed<k>].result.json``
with its report and the settings it ran with (the checkpoint's digest among them); a rerun with the
same settings reuses it, so adding a method, a seed or retraining one checkpoint redoes only what
changed. The timing is always remeasured (it is meaningful only within one run).

Training seeds: ``models_dir`` holds one seed's checkpoints, each of ``seed_models_dirs`` the same
names trained with another seed (a directory without a method's checkpoint leaves that method with
fewer seeds). With two or more, a cell is the mean over seeds +- half their range,
and LabelFormer is above a baseline beyond the seed noise only when every LabelFormer seed's gain
exceeds every seed's gain of that baseline.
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
    seed_models_dirs: tuple[str, ...] = ()  # the same checkpoint names, each directory another training seed
    output: str = "out/study_refiners"
    moved_keys: ClassVar[dict[str, str]] = {"out": "output"}
    report: str = "reports/refiners.md"
    timing_tracks: int = 40  # the first tracks of the first setting of each domain, for every method
    timing_threads: int = 2
    ray: RayConfig = field(default_factory=RayConfig)


def _spread(values: list[float], sign: bool = False) -> str:
    """Points (x100): one seed as is, several as mean +- half their range."""
    mean = f"{100 * sum(values) / len(values):{'+' if sign else ''}.2f}"
    return mean if len(values) == 1 else f"{mean} ± {50 * (max(values) - min(values)):.2f}"


def _row(name: str, seeds: list[dict], init: dict | None) -> str:
    """One method's row of a part (overall / static / dynamic): ``seeds`` holds its per-seed metrics."""
    cells = [_spread([s["mean_iou"] for s in seeds])]
    cells += [f"{100 * sum(s[f'rc@{t}'] for s in seeds) / len(seeds):.2f}" for t in RECALL_THRESHOLDS]
    gain = "" if init is None else _spread([s["mean_iou"] - init["mean_iou"] for s in seeds], sign=True)
    per_seed = ", ".join(f"{100 * s['mean_iou']:.2f}" for s in seeds) if len(seeds) > 1 else ""
    return f"| {name} | {seeds[0]['n_tracks']} | " + " | ".join(cells) + f" | {gain} | {per_seed} |"


def gain_verdicts(init: float, by_method: dict[str, list[float]]) -> str:
    """LabelFormer's mean-IoU gain against the best baseline's (means over seeds), and against each
    baseline whether it is above it beyond the seed noise: every LabelFormer seed's gain exceeds every
    seed's gain of the baseline (below it: the reverse; otherwise within the noise)."""
    gains = {m: [v - init for v in values] for m, values in by_method.items() if m != "none"}
    mean = {m: sum(g) / len(g) for m, g in gains.items()}
    lf = gains["labelformer"]
    baselines = [m for m in gains if m != "labelformer"]
    best = max(baselines, key=mean.__getitem__, default=None)
    if best is None:
        return f"LabelFormer {100 * mean['labelformer']:+.2f}, no baseline"
    ratio = (
        f"ratio {mean['labelformer'] / mean[best]:.2f}x" if mean[best] > 0 else "no ratio (no baseline gains)"
    )
    text = f"LabelFormer {100 * mean['labelformer']:+.2f}, best baseline ({best}) {100 * mean[best]:+.2f}, {ratio}"
    if len(lf) < 2:
        return text + " (one seed: no noise estimate)"
    verdicts = []
    for m in baselines:
        if min(lf) > max(gains[m]):
            verdicts.append(f"above {m} beyond the seed noise")
        elif max(lf) < min(gains[m]):
            verdicts.append(f"below {m} beyond the seed noise")
        else:
            verdicts.append(f"within the seed noise of {m}")
    return text + "; " + ", ".join(verdicts)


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


def _refine_and_evaluate(cfg: StudyRefinersConfig, s: Setting, method: str, seed: int) -> dict:
    """One method's evaluation report on one setting with the checkpoints of training seed ``seed``
    (an index into the study's checkpoint directories), or the stored one when nothing changed."""
    models_dir = (cfg.models_dir, *cfg.seed_models_dirs)[seed]
    refiner = RefinerChoice(method, models_dir=models_dir, confidence="none")  # boxes compared
    settings = {
        "val_tracks": s.val_tracks,
        "truth": s.truth,
        "method": method,
        "checkpoint": None if method == "none" else file_digest(refiner.path(s.domain)),
        "static_max_travel_m": refiner.static_max_travel_m,
    }
    labels = Path(cfg.output) / f"{s.domain}-{s.first_stage}" / (f"{method}-seed{seed}" if seed else method)
    result_path = labels.parent / f"{labels.name}.result.json"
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
    miou = report["overall"]["mean_iou"]
    logger.info("%s / %s %s (seed %d): mean IoU %.4f", s.domain, s.first_stage, method, seed, miou)
    return report


def trained_seeds(cfg: StudyRefinersConfig, method: str, domain: str) -> list[int]:
    """The training seeds (indices into the study's checkpoint directories) that hold ``method``'s
    checkpoint for ``domain``. The first directory must hold it; a seed directory without it leaves
    that method with fewer seeds (a warning, and the report's seed counts say so)."""
    if method == "none":
        return [0]
    seeds = [0]
    for k, models_dir in enumerate(cfg.seed_models_dirs, start=1):
        path = Path(RefinerChoice(method, models_dir=models_dir).path(domain))
        if path.is_file():
            seeds.append(k)
        else:
            logger.warning("%s is missing: %s on %s has one seed fewer", path, method, domain)
    return seeds


def run_study_refiners(cfg: StudyRefinersConfig) -> Path:
    if not cfg.settings:
        raise ValueError("study-refiners needs settings=[{domain, first_stage, val_tracks, truth}, ...]")
    for method in cfg.methods:
        RefinerChoice(method)  # an unknown method fails before any work
    results: dict[str, dict[str, list[dict]]] = {}  # setting -> method -> one report per training seed
    for s in cfg.settings:
        key = f"{s.domain} / {s.first_stage}"
        results[key] = {
            m: [_refine_and_evaluate(cfg, s, m, seed) for seed in trained_seeds(cfg, m, s.domain)]
            for m in cfg.methods
        }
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
    cols = ["method", "tracks", "mean IoU", *(f"RC@{t}" for t in RECALL_THRESHOLDS), "gain", "per seed"]
    head = table_header(cols)
    first = f"`{cfg.models_dir}`" if cfg.models_dir else "the shipped `models/`"
    seeds = first + "".join(f", `{d}`" for d in cfg.seed_models_dirs)
    lines = [
        "# Refiners compared (paper Table 1, supp. Table 2, Fig. 3)",
        "",
        f"Reproduce: `labelformer study-refiners` with `configs/study_refiners.yaml` (checkpoints, one directory per training seed: {seeds})",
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
    counts = {m: len(runs) for by_m in results.values() for m, runs in by_m.items() if m != "none"}
    if max(counts.values(), default=1) > 1:
        if len(set(counts.values())) == 1:
            seed_text = f"{max(counts.values())} training seeds per refiner"
        else:
            seed_text = "Training seeds per refiner: " + ", ".join(f"{m} {n}" for m, n in counts.items())
        lines += [
            f"{seed_text}: mean IoU and gain are the mean over seeds ± half their range,",
            "the recall columns the mean; `per seed` lists each seed's mean IoU.",
        ]
    for part in ("overall", "static", "dynamic"):
        lines += ["", f"## {part}" + (" (Table 1)" if part == "overall" else " (supp. Table 2)")]
        for key, by_method in results.items():
            init = by_method["none"][0][part] if "none" in by_method else None
            lines += ["", f"### {key}", "", *head]
            lines += [
                _row(m, [r[part] for r in runs], None if m == "none" else init)
                for m, runs in by_method.items()
            ]
    lines += ["", "## gain ratio: LabelFormer's mean-IoU gain over the best baseline's", ""]
    for key, by_method in results.items():
        if "none" in by_method and "labelformer" in by_method:
            miou = {m: [r["overall"]["mean_iou"] for r in runs] for m, runs in by_method.items()}
            lines.append(f"- {key}: " + gain_verdicts(miou["none"][0], miou))
    lines += [
        "",
        f"## time per track (Fig. 3; one track at a time, {cfg.timing_threads} threads, the first seed)",
        "",
    ]
    lines += table_header(["domain", "method", "ms per track", "LabelFormer speed-up", "mean IoU"])
    for domain, ms in timing.items():
        key = next(k for k in results if k.startswith(f"{domain} /"))
        for method, t in ms.items():
            speed = f"{t / ms['labelformer']:.2f}x" if "labelformer" in ms else ""
            miou = _spread([r["overall"]["mean_iou"] for r in results[key][method]])
            lines.append(f"| {domain} | {method} | {t:.1f} | {speed} | {miou} |")
    return "\n".join(lines) + "\n"
