"""``labelformer train-refiner "train_data=[DIR,...]" model=cpu|paper output=models/x.pt [train.max_steps=N ...]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.train_refiner import TrainRefinerConfig, run_train_refiner


def _run(cfg: TrainRefinerConfig) -> int:
    run_train_refiner(cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("train-refiner", TrainRefinerConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
