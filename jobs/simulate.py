"""``labelformer simulate [--config FILE] [out=URL preset=urban|highway num_snippets=N seed=S ...]``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.simulate import SimulateConfig, run_simulate


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("simulate", SimulateConfig, argv)
    run_simulate(cfg)
    return 0


if __name__ == "__main__":
    sys.exit(main())
