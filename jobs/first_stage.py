"""``labelformer first-stage input=<dir> output=<dir> [domain=urban|highway] [detector.checkpoint=<file.pt>]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.first_stage import FirstStageConfig, run_first_stage


def _run(cfg: FirstStageConfig) -> int:
    run_first_stage(cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("first-stage", FirstStageConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
