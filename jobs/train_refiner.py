"""``labelformer train-refiner "data=[DIR,...]" model=cpu|paper out=models/x.pt [train.max_steps=N ...]``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.train_refiner import TrainRefinerConfig, run_train_refiner


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("train-refiner", TrainRefinerConfig, argv)
    run_train_refiner(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
