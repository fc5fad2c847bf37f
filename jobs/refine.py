"""``labelformer refine input=<first-stage dir> output=<dir> domain=urban refiner.method=labelformer``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.refine import RefineConfig, run_refine


def _run(cfg: RefineConfig) -> int:
    run_refine(cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("refine", RefineConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
