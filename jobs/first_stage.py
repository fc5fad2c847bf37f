"""``labelformer first-stage input=<dir> output=<dir> detector=models/detector_urban.pt``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.first_stage import FirstStageConfig, run_first_stage


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("first-stage", FirstStageConfig, argv)
    run_first_stage(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
