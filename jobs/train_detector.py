"""``labelformer train-detector data=[DIR,...] detector=weak|strong out=models/x.pt [train.epochs=N ...]``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.train_detector import TrainDetectorConfig, run_train_detector


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("train-detector", TrainDetectorConfig, argv)
    run_train_detector(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
