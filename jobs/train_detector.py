"""``labelformer train-detector train_data=[DIR,...] detector.config=weak|strong output=models/x.pt [train.epochs=N ...]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.train_detector import TrainDetectorConfig, run_train_detector


def _run(cfg: TrainDetectorConfig) -> int:
    run_train_detector(cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("train-detector", TrainDetectorConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
