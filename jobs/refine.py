"""``labelformer refine input=<first-stage dir> output=<dir> domain=urban refiner.method=labelformer``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.refine import RefineConfig, run_refine


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("refine", RefineConfig, argv)
    run_refine(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
