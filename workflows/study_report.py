"""The downstream study's report: Table 4's layout (mean +- std over seeds), LabelFormer against each
other row seed by seed, the ceiling row, the replay of real logs, the learning curve, the labels'
own quality and each step's wall time; the JSON beside it holds every number and the exact config."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from labelformer_core.config import to_dict
from labelformer_core.evaluation.tables import table_header
from labelformer_core.io.fs import write_text_atomic

if TYPE_CHECKING:  # the config's module imports this one
    from workflows.study import StudyConfig, StudyData

logger = logging.getLogger(__name__)

AP_KEYS = ("ap@0.5", "ap@0.7", "ap@0.8", "mean_ap")
LABELLED_ONLY = "labelled only"
TRUTH = "truth"  # the ceiling: the unlabelled set with its own ground truth
NAMES = {
    "none": "init (no refinement)",
    "auto4d": "Auto4D",
    "3dal": "3DAL",
    "labelformer": "LabelFormer",
    TRUTH: "ground truth (the ceiling)",
}
SET_TITLES = {"val": "the held-back validation set", "replay": "the replay of real AV2 logs"}


def _describe(spec: int | str, d: StudyData, what: str) -> str:
    if isinstance(spec, str):
        return f"the {what} AV2 logs of `{spec}`"
    return f"{spec} {what} simulated {d.preset} snippets of {d.duration_s:g} s"


def _mean_std(values: list[float]) -> tuple[float, float]:
    v = np.asarray(values, dtype=np.float64)
    return float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0


def _cell(values: list[float]) -> str:
    m, s = _mean_std(values)
    return f"{100 * m:.2f}" if len(values) == 1 else f"{100 * m:.2f} +- {100 * s:.2f}"  # one seed: no spread


def paired_differences(results: dict[str, list[dict]], a: str, b: str, key: str = "ap@0.7") -> list[float]:
    """Per seed, ``a``'s ``key`` minus ``b``'s (both rows hold one result per seed, in seed order)."""
    if len(results[a]) != len(results[b]):
        raise ValueError(f"{a} has {len(results[a])} seeds, {b} {len(results[b])}")
    return [ra[key] - rb[key] for ra, rb in zip(results[a], results[b])]


def beyond_noise(differences: list[float]) -> bool:
    """A paired difference is beyond the seed noise when its mean exceeds twice its (sample) std."""
    m, s = _mean_std(differences)
    return len(differences) > 1 and abs(m) > 2 * s


def _row_name(variant: str) -> str:
    return LABELLED_ONLY if variant == LABELLED_ONLY else f"labelled + {NAMES.get(variant, variant)}"


def ap_tables(results: dict[str, list[dict]]) -> list[str]:
    """One evaluation set: the AP table, then LabelFormer minus each other row, paired by seed."""
    lines = table_header(
        ["training labels", "AP@0.5", "AP@0.7", "AP@0.8", "mean AP", "AP@0.7 - labelled only, per seed"]
    )
    for variant, runs in results.items():
        cells = [_cell([r[k] for r in runs]) for k in AP_KEYS]
        delta = "" if variant == LABELLED_ONLY else _cell(paired_differences(results, variant, LABELLED_ONLY))
        lines.append(f"| {_row_name(variant)} | " + " | ".join(cells) + f" | {delta} |")
    if "labelformer" not in results:
        return lines
    lines += [
        "",
        "Paired by seed (the same seed trains every row, so the difference of each seed's pair cancels "
        "what the seeds share): LabelFormer's AP minus each other row's, mean +- std over seeds; a "
        "difference is beyond the seed noise when its mean exceeds twice its std.",
        "",
        *table_header(
            ["LabelFormer minus", "AP@0.7", "AP@0.8", "mean AP", "beyond the noise (AP@0.7 / AP@0.8)"]
        ),
    ]
    for other in [v for v in results if v != "labelformer"]:
        diffs = {
            k: paired_differences(results, "labelformer", other, k) for k in ("ap@0.7", "ap@0.8", "mean_ap")
        }
        verdict = " / ".join("yes" if beyond_noise(diffs[k]) else "no" for k in ("ap@0.7", "ap@0.8"))
        lines.append(
            f"| {_row_name(other)} | " + " | ".join(_cell(v) for v in diffs.values()) + f" | {verdict} |"
        )
    return lines


def curve_table(curve: dict[int, dict[str, dict]]) -> list[str]:
    """The labelled-only detector (the first seed) by its schedule's length: AP on each set."""
    sets = list(next(iter(curve.values())))
    columns = ["steps"] + [f"{name}: AP@0.5 / AP@0.7 / AP@0.8" for name in sets]
    lines = table_header(columns)
    for steps in sorted(curve):
        cells = [" / ".join(f"{100 * curve[steps][s][k]:.2f}" for k in AP_KEYS[:3]) for s in sets]
        lines.append(f"| {steps} | " + " | ".join(cells) + " |")
    return lines


def write_report(
    cfg: StudyConfig,
    results: dict[str, dict[str, list[dict]]],
    quality: dict[str, dict],
    seconds: dict[str, float | None],
    curve: dict[int, dict[str, dict]] | None = None,
) -> Path:
    """``cfg.report`` (markdown) and the JSON beside it. ``results``: {evaluation set: {row: one AP
    dict per seed}}; ``curve``: {steps: {evaluation set: AP dict}}; ``seconds``: each step's wall time."""
    d = cfg.data
    lines = [
        "# Downstream study: a detector trained on labelled + auto-labelled data (paper Table 4)",
        "",
        f"Reproduce: `labelformer study` with this config (the JSON beside this file holds it whole). "
        f"{_describe(d.labelled_train, d, 'labelled')} for training (and for every refiner), "
        f"{_describe(d.unlabelled, d, 'unlabelled')} auto-labelled by each labeller, "
        f"{_describe(d.labelled_val, d, 'held-back labelled')} for evaluation. The `{cfg.detector.preset}` detector, "
        f"{cfg.downstream_train.max_steps} steps, seeds {list(cfg.seeds)}"
        + (": mean +- std (sample) over seeds. " if len(cfg.seeds) > 1 else " (one seed: no spread). ")
        + f"AP at BEV IoU, percent, in the detector's region {list(cfg.eval.roi_x_m)} x "
        f"{list(cfg.eval.roi_y_m)} m"
        + ("." if cfg.eval_frame_stride == 1 else f", on one evaluation sweep in {cfg.eval_frame_stride}."),
    ]
    for name, rows in results.items():
        what = SET_TITLES.get(name, name)
        if name == "replay":
            what += (
                f" (`labelformer simulate replay_from={d.replay_from}`: their layouts, the project's LiDAR)"
            )
        lines += ["", f"## AP on {what}", "", *ap_tables(rows)]
    if curve:
        lines += [
            "",
            "## The labelled-only detector by schedule length (the first seed)",
            "",
            "A schedule has converged where a longer one no longer raises AP.",
            "",
            *curve_table(curve),
        ]
    scored = {method: q for method, q in quality.items() if q is not None}
    if scored:
        lines += [
            "",
            "## The auto-labels themselves, against the truth of the unlabelled set",
            "",
            *table_header(["labeller", "tracks", "mean IoU", "RC@0.5", "RC@0.7", "RC@0.8", "label AP@0.7"]),
        ]
    elif quality:  # labellers ran, but nothing to score their labels against
        lines += ["", "The unlabelled set holds no ground truth: the labels' own quality is not measured."]
    for method, q in scored.items():
        o = q["overall"]
        lines.append(
            f"| {NAMES.get(method, method)} | {o['n_tracks']} | {100 * o['mean_iou']:.2f} | {100 * o['rc@0.5']:.2f} | "
            f"{100 * o['rc@0.7']:.2f} | {100 * o['rc@0.8']:.2f} | {100 * q['detection_ap']['ap@0.7']:.2f} |"
        )
    known = [s for s in seconds.values() if s is not None]
    lines += [
        "",
        f"## Wall time per step: {sum(known) / 60:.1f} min in all",
        "",
        *table_header(["step", "min"]),
    ]
    lines += [f"| {name} | {'' if s is None else f'{s / 60:.1f}'} |" for name, s in seconds.items()]
    path = Path(cfg.report)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(str(path), "\n".join(lines) + "\n")
    payload = {
        "config": to_dict(cfg),
        "results": results,
        "curve": {str(k): v for k, v in (curve or {}).items()},
        "label_quality": quality,
        "seconds": seconds,
    }
    write_text_atomic(str(path.with_suffix(".json")), json.dumps(payload, indent=1))
    logger.info("study: wrote %s", path)
    return path
