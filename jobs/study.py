"""``labelformer study [--config configs/study_small.yaml] [seeds=[0,1,2]] [output=...] [report=...]``"""

from __future__ import annotations

import sys

from jobs._entry import run_job
from workflows.study import StudyConfig, run_study


def _run(cfg: StudyConfig) -> int:
    sys.stdout.write(run_study(cfg).read_text())
    return 0


def main(argv: list[str] | None = None) -> int:
    return run_job("study", StudyConfig, argv, _run)


if __name__ == "__main__":
    sys.exit(main())
