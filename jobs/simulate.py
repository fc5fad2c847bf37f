"""``labelformer simulate [--config FILE] [output=URL preset=urban|highway num_snippets=N seed=S ...]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.simulate import SimulateConfig, run_simulate


def _run(cfg: SimulateConfig) -> int:
    run_simulate(cfg)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("simulate", SimulateConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
