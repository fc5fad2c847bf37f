"""``labelformer demo [output=DIR] [domain=urban|highway] [num_snippets=N]``: simulate -> autolabel ->
evaluate -> plots, on local Ray with the shipped checkpoints (``make demo``)."""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.demo import DemoConfig, run_demo


def _run(cfg: DemoConfig) -> int:
    sys.stdout.write(run_demo(cfg))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("demo", DemoConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
