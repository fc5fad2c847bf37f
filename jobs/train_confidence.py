"""``labelformer train-confidence "train_data=[DIR,...]" output=models/<method>_<domain>_confidence.json``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.train_confidence import TrainConfidenceConfig, run_train_confidence


def _run(cfg: TrainConfidenceConfig) -> int:
    run_train_confidence(cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("train-confidence", TrainConfidenceConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
