"""``labelformer evaluate labels=<dir> truth=<dir> report=<file.json>``: the single evaluator."""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field

import fsspec

from jobs._entry import run_job
from labelformer_core.evaluation.evaluate import EvalConfig, evaluate, format_report


@dataclass(frozen=True)
class EvaluateJobConfig:
    """Evaluate auto-label logs against ground-truth logs: track metrics and detection AP."""

    labels: str = ""
    truth: str = ""
    report: str = "reports/evaluation.json"
    name: str = "labels"  # the row name in the printed table
    eval: EvalConfig = field(default_factory=EvalConfig)


def _nan_to_none(value):
    if isinstance(value, dict):
        return {k: _nan_to_none(v) for k, v in value.items()}
    if isinstance(value, float) and math.isnan(value):
        return None
    return value


def _run(cfg: EvaluateJobConfig) -> int:
    if not cfg.labels or not cfg.truth:
        sys.stderr.write("labelformer evaluate: labels=<dir> and truth=<dir> are required\n")
        return 2
    report = evaluate(cfg.labels, cfg.truth, cfg.eval)
    fs, path = fsspec.core.url_to_fs(cfg.report)
    parent = path.rsplit("/", 1)[0] if "/" in path else ""
    if parent:
        fs.makedirs(parent, exist_ok=True)
    with fs.open(path, "w") as f:
        json.dump(_nan_to_none(report), f, indent=2)  # strict JSON: an empty split's metrics are null
    sys.stdout.write(format_report(report, cfg.name) + f"written: {cfg.report}\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("evaluate", EvaluateJobConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
