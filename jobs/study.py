"""``labelformer study [--config configs/study_small.yaml] [seeds=[0,1,2]] [out=...] [report=...]``"""

from __future__ import annotations

import sys

from jobs._entry import parse_job_args
from workflows.study import StudyConfig, run_study


def main(argv: list[str] | None = None) -> int:
    cfg = parse_job_args("study", StudyConfig, argv)
    sys.stdout.write(run_study(cfg).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
