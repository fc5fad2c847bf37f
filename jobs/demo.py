"""``labelformer demo [out=DIR] [domain=urban|highway] [num_snippets=N]``: simulate -> autolabel ->
evaluate -> plots, on local Ray with the shipped checkpoints (``make demo``)."""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.demo import DemoConfig, run_demo


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("demo", DemoConfig, argv)
    sys.stdout.write(run_demo(cfg))
    return 0


if __name__ == "__main__":
    sys.exit(main())
